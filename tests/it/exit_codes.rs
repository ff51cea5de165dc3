//! Exit codes and messages where nothing useful comes out (issue 11 item 6): each of these used
//! to exit 0, with the reason at best in `summary.json`.

use std::process::{Command, Output};

use crate::common::{rav4_replay, root, shared_or_skip};

fn canav(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn sample(rel: &str) -> String {
    root().join("data/sample").join(rel).display().to_string()
}

fn reference() -> String {
    root()
        .join("config/vehicles/reference.toml")
        .display()
        .to_string()
}

#[test]
fn replay_of_a_directory_fails_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let d = dir.path().display().to_string();
    let o = canav(&[
        "replay",
        "--vehicle",
        &reference(),
        "--can",
        &d,
        "--out",
        &out.display().to_string(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("is a directory"), "{}", stderr(&o));
}

#[test]
fn an_all_garbage_log_fails_and_says_what_it_saw() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("junk.log");
    let junk: String = (0..500)
        .map(|k| format!("garbage line {k} ## ((\n"))
        .collect();
    std::fs::write(&log, junk).unwrap();
    let out = dir.path().join("out").display().to_string();
    let log = log.display().to_string();
    let o = canav(&[
        "replay",
        "--vehicle",
        &reference(),
        "--can",
        &log,
        "--out",
        &out,
    ]);
    let e = stderr(&o);
    assert!(!o.status.success(), "{e}");
    assert!(
        e.contains("no CAN frames") && e.contains("500 lines, 500 malformed"),
        "{e}"
    );
    assert!(e.contains("(first: line 1:"), "{e}");
    let o = canav(&[
        "dbc",
        "decode",
        "--dbc",
        &root()
            .join("dbc/reference_vehicle.dbc")
            .display()
            .to_string(),
        "--log",
        &log,
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("all 500 non-empty lines malformed"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn an_outage_outside_the_drive_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out").display().to_string();
    // Seconds into the drive instead of a unix time: the classic mistake.
    let o = canav(&[
        "replay",
        "--vehicle",
        &reference(),
        "--can",
        &sample("can.candump.log"),
        "--nmea",
        &sample("gnss.nmea"),
        "--outage",
        "100:60",
        "--out",
        &out,
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("removes no GNSS"), "{}", stderr(&o));
    let o = canav(&[
        "replay",
        "--vehicle",
        &reference(),
        "--can",
        &sample("can.candump.log"),
        "--outage",
        "1700000000:60",
        "--out",
        &out,
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--outage needs GNSS"), "{}", stderr(&o));
}

/// A 400-digit timestamp used to come out as `"t":inf`, which no JSON reader accepts.
#[test]
fn dbc_decode_jsonl_is_valid_json_after_a_bad_timestamp() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("data/sample/can.candump.log")).unwrap();
    let mut lines: Vec<String> = text.lines().take(200).map(str::to_string).collect();
    let (_, rest) = lines[100].split_once(')').unwrap();
    lines[100] = format!("({}){rest}", "9".repeat(400));
    let log = dir.path().join("bad_t.log");
    std::fs::write(&log, lines.join("\n") + "\n").unwrap();
    let o = canav(&[
        "dbc",
        "decode",
        "--dbc",
        &root()
            .join("dbc/reference_vehicle.dbc")
            .display()
            .to_string(),
        "--log",
        &log.display().to_string(),
        "--format",
        "jsonl",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8(o.stdout.clone()).unwrap();
    let mut n = 0;
    for l in out.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}"));
        assert!(v["t"].as_f64().is_some_and(f64::is_finite), "{l}");
        n += 1;
    }
    assert!(n > 100, "{n} lines");
    assert!(stderr(&o).contains("1 malformed lines"), "{}", stderr(&o));
}

/// The RAV4 drive with the NMEA dated a day late: no epoch overlaps the CAN log. It used to
/// print "579 epochs read, 0 used", 0 solutions, and exit 0.
#[test]
fn nmea_a_day_off_fails_with_the_clock_hint_requires_shared() {
    let Some(d) = shared_or_skip("fixtures/real/rav4_comma2k19") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(d.join("rav4.nmea")).unwrap();
    let shifted: Vec<String> = text
        .lines()
        .map(|l| {
            if !l.starts_with("$GPRMC") {
                return l.to_string();
            }
            let body = l[1..].split('*').next().unwrap();
            let mut f: Vec<&str> = body.split(',').collect();
            assert_eq!(f[9], "020818");
            f[9] = "030818";
            let b = f.join(",");
            let x = b.bytes().fold(0u8, |a, c| a ^ c);
            format!("${b}*{x:02X}")
        })
        .collect();
    let nmea = dir.path().join("day_late.nmea");
    std::fs::write(&nmea, shifted.join("\n") + "\n").unwrap();
    let o = rav4_replay(&d.join("rav4.candump.log"), &nmea, &dir.path().join("out"))
        .output()
        .unwrap();
    let e = stderr(&o);
    assert!(!o.status.success(), "{e}");
    assert!(e.contains("579 epochs read, 0 used"), "{e}");
    assert!(
        e.contains("no solution: the GNSS epochs") && e.contains("about +1 day(s)"),
        "{e}"
    );
    // The stderr summary carries the malformed and out-of-order counts.
    assert!(
        e.contains("0 malformed") && e.contains("out of order"),
        "{e}"
    );
}
