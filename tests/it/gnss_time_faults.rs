//! GNSS epoch times that lie (issue 11 item 1, the NMEA side), on the real RAV4 drive: one RMC
//! with a date a year off (valid checksum), one epoch whose time of day is 4 h off, and a block
//! of 100 epochs written 2 s early. Each is counted in `summary.json` (`gnss.time`) and on
//! stderr, and the solution stays within 0.5 m of the clean replay's.
//!
//! Before the guard, the first two held every later fix back (a fix is fed once the CAN stream
//! passes its time, and the one bad epoch never was passed): the rest of the drive ran without
//! GNSS.

use crate::common::{max_diff_m, rav4_replay_outputs as replay, shared_or_skip};

/// The sentence with its checksum recomputed (a corrupt field that the receiver checksummed).
fn with_checksum(body: &str) -> String {
    let x = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{x:02X}")
}

/// `f` applied to the body (between `$` and `*`) of one sentence, checksum recomputed.
fn edit(line: &str, f: impl Fn(&mut Vec<String>)) -> String {
    let body = line[1..].split('*').next().unwrap();
    let mut fields: Vec<String> = body.split(',').map(str::to_string).collect();
    f(&mut fields);
    with_checksum(&fields.join(","))
}

/// hhmmss.ss shifted by `ds` seconds (within the day).
fn shift_tod(tod: &str, ds: f64) -> String {
    let h: f64 = tod[0..2].parse().unwrap();
    let m: f64 = tod[2..4].parse().unwrap();
    let s: f64 = tod[4..].parse().unwrap();
    let t = (h * 3600.0 + m * 60.0 + s + ds).rem_euclid(86400.0);
    let (h, rest) = ((t / 3600.0).floor(), t % 3600.0);
    let (m, s) = ((rest / 60.0).floor(), rest % 60.0);
    format!("{:02}{:02}{:05.2}", h as u32, m as u32, s)
}

fn is_timed(l: &str) -> bool {
    l.starts_with("$GPGGA") || l.starts_with("$GPRMC")
}

#[test]
fn lying_gnss_epoch_times_cost_at_most_half_a_metre_requires_shared() {
    let Some(d) = shared_or_skip("fixtures/real/rav4_comma2k19") else {
        return;
    };
    let (can, nmea) = (d.join("rav4.candump.log"), d.join("rav4.nmea"));
    let dir = tempfile::tempdir().unwrap();
    let (clean_summary, clean, _) = replay(&can, &nmea, &dir.path().join("clean"));
    assert!(clean.len() > 500);
    assert_eq!(clean_summary["gnss"]["time"]["bad_timestamps"], 0);
    assert_eq!(clean_summary["gnss"]["time"]["clock_steps"], 0);
    let text = std::fs::read_to_string(&nmea).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    // Index of the RMC of the middle epoch, and of the GGA before it (u-blox order: GGA RMC VTG).
    let mid_rmc = (lines.len() / 2..)
        .find(|&k| lines[k].starts_with("$GPRMC"))
        .unwrap();
    let mid_gga = mid_rmc - 1;
    assert!(lines[mid_gga].starts_with("$GPGGA"));

    let mut next_year: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    next_year[mid_rmc] = edit(lines[mid_rmc], |f| f[9] = "020819".into());

    let mut four_hours: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    for k in [mid_gga, mid_rmc] {
        four_hours[k] = edit(lines[k], |f| f[1] = shift_tod(&f[1], 4.0 * 3600.0));
    }

    // 100 epochs (GGA + RMC + VTG each) stamped 2 s early.
    let mut block: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    for k in mid_gga..mid_gga + 300 {
        if is_timed(lines[k]) {
            block[k] = edit(lines[k], |f| f[1] = shift_tod(&f[1], -2.0));
        }
    }

    // (name, log, bad epoch times, clock steps)
    for (name, log, bad, steps) in [
        ("one RMC dated a year ahead", next_year, 1, 0),
        ("one epoch 4 h ahead", four_hours, 1, 0),
        ("100 epochs 2 s early", block, 0, 2),
    ] {
        let path = dir.path().join("faulty.nmea");
        std::fs::write(&path, log.join("\n") + "\n").unwrap();
        let out = dir.path().join("faulty");
        let (summary, rows, stderr) = replay(&can, &path, &out);
        let t = &summary["gnss"]["time"];
        assert_eq!(t["bad_timestamps"], bad, "{name}: {t}");
        assert_eq!(t["clock_steps"], steps, "{name}: {t}");
        assert!(
            stderr.contains(&format!(
                "{bad} bad epoch times dropped, {steps} clock steps"
            )),
            "{name}: {stderr}"
        );
        let (worst, matched) = max_diff_m(&clean, &rows);
        eprintln!(
            "{name}: max 2D difference {worst:.3} m over {:.1}% of epochs, {} GNSS used",
            matched * 100.0,
            summary["gnss"]["fixes_used"]
        );
        assert!(
            matched > 0.95,
            "{name}: only {matched} of the epochs came out"
        );
        // Measured: 0.04 m for each (the dropped epoch; the block re-stamped exactly).
        assert!(worst <= 0.1, "{name}: solution moved {worst:.2} m");
    }
}
