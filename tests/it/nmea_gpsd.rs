//! gpsd regression parity: canav's NMEA fixes against the TPV reports gpsd recorded for the same
//! logs (`tests/data/gpsd/*.log` + `.chk`, copied from gpsd's test/daemon, BSD-2-Clause, see
//! `tests/data/gpsd/COPYING`).
//!
//! What is compared, exactly:
//! - A `.chk` file interleaves the input sentences with the JSON gpsd emitted after each one.
//!   gpsd emits a TPV whenever a sentence completes part of its fix, so one time of day can have
//!   several TPVs whose mode rises as sentences arrive (u-blox at 22:37:45: RMC gives mode 2,
//!   the following GGA gives 3). canav emits one fix per time of day after the whole cycle, so
//!   each canav fix is compared with the LAST TPV gpsd reported for that `time`.
//! - TPVs without `time` (gpsd's report of a GGA before any RMC supplied a date) cannot be
//!   placed on an epoch; they are counted and skipped.
//! - For every time whose last TPV has mode 2 or 3: canav must have a fix at the same time
//!   (millisecond), lat and lon within 1e-6 deg, the same mode; the GGA quality must map to
//!   gpsd's `status` (1 GPS, 2 DGPS, 4 RTK fixed -> 3, 5 RTK float -> 4, 6 DR -> 5); altMSL within 1e-4 m when gpsd
//!   reports it; altHAE within 1e-4 m when gpsd reports it; speed within 6e-4 m/s and course
//!   within 1e-4 deg when the TPV has `track` (i.e. gpsd took them from RMC/VTG rather than
//!   differencing positions); gpsd prints 3-4 decimals, hence the tolerances.
//! - For a last TPV with mode 1, canav must have no fix at that time.
//! - GST records: canav's sigma_lat/lon/alt within 1e-3 m of gpsd's `lat`/`lon`/`alt`. ATT
//!   records (from HDT): canav's heading within 1e-3 deg of the TPV time they follow.
//! - Reverse direction: canav fixes at a time for which gpsd reported no TPV at all.
//!
//! Every deviation must be listed in [`EXCEPTIONS`] by log, kind and time; the test fails both on
//! an unlisted deviation and on a listed exception that did not occur.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use canav::gnss::{read_nmea_file, FixMode, GnssFix};

const LOGS: &[&str] = &[
    "nmea-fuzzy-cases.log",
    "nmea-rtk.log",
    "quectel-l76k-nmea.log",
    "rst39.log",
    "ublox-neo-m9n-nmea.log",
];

/// 1024 GPS weeks in seconds.
const GPS_WEEK_ROLLOVER_S: i64 = 1024 * 7 * 86_400;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    /// gpsd's time = canav's time + 1024 weeks (canav's time is compared after the shift).
    GpsdWeekRollover,
    /// gpsd reports altHAE, canav does not (and all other fields still match).
    AltHaeFromGpsdGeoidModel,
    /// canav has a fix at a time for which gpsd reported no TPV.
    CanavOnlyEpoch,
}

struct Exception {
    log: &'static str,
    kind: Kind,
    /// UTC times as canav reports them (before any rollover shift).
    times: Times,
    why: &'static str,
}

enum Times {
    List(&'static [&'static str]),
    /// Inclusive range with a fixed step.
    Every {
        from: &'static str,
        to: &'static str,
        step_ms: i64,
    },
}

const EXCEPTIONS: &[Exception] = &[
    Exception {
        log: "rst39.log",
        kind: Kind::GpsdWeekRollover,
        times: Times::List(&["2014-02-19T20:41:32.000Z"]),
        why: "the RMC date is 190214 (2014-02-19; ZDA agrees). gpsd's timebase treats a \
              date this far before its build-time leap-second epoch as a receiver whose 10-bit \
              GPS week counter wrapped, and adds 1024 weeks (reporting 2033-10-05). canav keeps the receiver's date. Listed \
              once by its first time; the test asserts the shift is exactly 1024 weeks for every \
              TPV of this log and for no other log.",
    },
    Exception {
        log: "rst39.log",
        kind: Kind::AltHaeFromGpsdGeoidModel,
        times: Times::Every {
            from: "2014-02-19T20:41:32.200Z",
            to: "2014-02-19T20:41:36.000Z",
            step_ms: 100,
        },
        why: "the GGAs leave the geoid separation empty ('221.921,M,,,'); gpsd fills in -33.830 \
              from its built-in geoid grid and reports altHAE = altMSL - 33.830. canav reports an \
              ellipsoidal height only where the receiver gives the separation, so alt_hae is \
              absent (altMSL is still compared and matches).",
    },
    Exception {
        log: "rst39.log",
        kind: Kind::CanavOnlyEpoch,
        times: Times::List(&["2014-02-19T20:41:32.100Z"]),
        why: "gpsd emitted only SKY for the first GGA after the initial RMC (its end-of-cycle \
              detection was still learning this receiver's cycle); canav reports the GGA epoch.",
    },
    Exception {
        log: "quectel-l76k-nmea.log",
        kind: Kind::CanavOnlyEpoch,
        times: Times::List(&["2026-08-05T05:53:04.000Z"]),
        why: "the log ends mid-cycle (GGA GLL GSA.. without the RMC/ZDA that end this \
              receiver's cycle), so gpsd never reported it; canav's finish() closes the last \
              epoch at end of input.",
    },
];

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/gpsd")
        .join(name)
}

fn ms(t: &str) -> i64 {
    chrono::DateTime::parse_from_rfc3339(t)
        .unwrap_or_else(|e| panic!("bad time {t}: {e}"))
        .timestamp_millis()
}

fn iso(t_ms: i64) -> String {
    chrono::DateTime::from_timestamp_millis(t_ms)
        .unwrap()
        .format("%Y-%m-%dT%H:%M:%S%.3fZ")
        .to_string()
}

fn listed(log: &str, kind: Kind) -> BTreeSet<i64> {
    let mut out = BTreeSet::new();
    for e in EXCEPTIONS.iter().filter(|e| e.log == log && e.kind == kind) {
        match e.times {
            Times::List(ts) => out.extend(ts.iter().map(|t| ms(t))),
            Times::Every { from, to, step_ms } => {
                out.extend((ms(from)..=ms(to)).step_by(step_ms as usize))
            }
        }
    }
    out
}

#[derive(Debug, Clone)]
struct Tpv {
    mode: u64,
    /// gpsd omits `status` for a plain GPS fix (1).
    status: u64,
    lat: Option<f64>,
    lon: Option<f64>,
    alt_hae: Option<f64>,
    alt_msl: Option<f64>,
    speed: Option<f64>,
    track: Option<f64>,
}

#[derive(Default)]
struct Chk {
    tpvs: usize,
    untimed: usize,
    /// Last TPV per time (ms).
    last: BTreeMap<i64, Tpv>,
    /// GST (time ms -> lat, lon, alt sigma).
    gst: BTreeMap<i64, (f64, f64, f64)>,
    /// ATT heading keyed by the time of the TPV it follows.
    att: BTreeMap<i64, f64>,
}

fn read_chk(log: &str) -> Chk {
    let text = std::fs::read_to_string(data(&format!("{log}.chk"))).unwrap();
    let mut chk = Chk::default();
    let mut last_time = None;
    for line in text.lines().filter(|l| l.starts_with('{')) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        match v["class"].as_str() {
            Some("TPV") => {
                chk.tpvs += 1;
                let Some(t) = v["time"].as_str() else {
                    chk.untimed += 1;
                    continue;
                };
                let t = ms(t);
                last_time = Some(t);
                chk.last.insert(
                    t,
                    Tpv {
                        mode: v["mode"].as_u64().unwrap(),
                        status: v["status"].as_u64().unwrap_or(1),
                        lat: v["lat"].as_f64(),
                        lon: v["lon"].as_f64(),
                        alt_hae: v["altHAE"].as_f64(),
                        alt_msl: v["altMSL"].as_f64(),
                        speed: v["speed"].as_f64(),
                        track: v["track"].as_f64(),
                    },
                );
            }
            Some("GST") => {
                let t = ms(v["time"].as_str().unwrap());
                let g = |k: &str| v[k].as_f64().unwrap();
                chk.gst.insert(t, (g("lat"), g("lon"), g("alt")));
            }
            Some("ATT") => {
                if let (Some(t), Some(h)) = (last_time, v["heading"].as_f64()) {
                    chk.att.insert(t, h);
                }
            }
            _ => {}
        }
    }
    chk
}

fn mode_num(m: FixMode) -> u64 {
    m as u64
}

/// GGA quality -> gpsd TPV `status` (gpsd.h STATUS_*): GPS 1, DGPS 2, RTK fixed 3, RTK float 4,
/// dead reckoning 5. Other qualities have no fixed counterpart and are not compared.
fn gpsd_status(quality: u8) -> Option<u64> {
    match quality {
        1 => Some(1),
        2 => Some(2),
        4 => Some(3),
        5 => Some(4),
        6 => Some(5),
        _ => None,
    }
}

fn close(a: Option<f64>, b: Option<f64>, tol: f64) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => (a - b).abs() <= tol,
        _ => false,
    }
}

#[derive(Default, Debug)]
struct Figures {
    tpvs: usize,
    untimed: usize,
    times: usize,
    compared: usize,
    matched: usize,
    gst_compared: usize,
    att_compared: usize,
    canav_fixes: usize,
}

fn compare_log(log: &str, failures: &mut Vec<String>) -> Figures {
    let (fixes, stats) = read_nmea_file(&data(log), None).unwrap_or_else(|e| panic!("{log}: {e}"));
    let chk = read_chk(log);
    let shift_ms = if listed(log, Kind::GpsdWeekRollover).is_empty() {
        0
    } else {
        GPS_WEEK_ROLLOVER_S * 1000
    };
    let ours: BTreeMap<i64, &GnssFix> = fixes
        .iter()
        .map(|f| ((f.t_unix * 1000.0).round() as i64 + shift_ms, f))
        .collect();
    assert_eq!(
        ours.len(),
        fixes.len(),
        "{log}: two canav fixes share a time"
    );
    assert_eq!(stats.bad_checksum + stats.malformed, 0, "{log}: {stats:?}");

    let alt_hae_listed = listed(log, Kind::AltHaeFromGpsdGeoidModel);
    let mut alt_hae_seen = BTreeSet::new();
    let mut fig = Figures {
        tpvs: chk.tpvs,
        untimed: chk.untimed,
        times: chk.last.len(),
        canav_fixes: fixes.len(),
        ..Figures::default()
    };
    let mut fail = |t: i64, what: String| failures.push(format!("{log} {}: {what}", iso(t)));
    for (&t, g) in &chk.last {
        let ours_t = t - shift_ms;
        let Some(f) = ours.get(&t) else {
            if g.mode >= 2 {
                fail(ours_t, format!("no canav fix; gpsd {g:?}"));
            }
            continue;
        };
        if g.mode < 2 {
            fail(ours_t, format!("gpsd has no fix, canav has {f:?}"));
            continue;
        }
        fig.compared += 1;
        let mut ok = true;
        let mut check = |cond: bool, what: String| {
            if !cond {
                ok = false;
                fail(ours_t, what);
            }
        };
        check(
            ((f.t_unix * 1000.0).round() / 1000.0 - f.t_unix).abs() < 1e-6,
            format!("time not on a millisecond: {}", f.t_unix),
        );
        check(
            close(Some(f.lat_deg), g.lat, 1e-6) && close(Some(f.lon_deg), g.lon, 1e-6),
            format!(
                "position {} {} vs gpsd {:?} {:?}",
                f.lat_deg, f.lon_deg, g.lat, g.lon
            ),
        );
        check(
            mode_num(f.mode) == g.mode,
            format!("mode {:?} vs gpsd {}", f.mode, g.mode),
        );
        if let Some(status) = gpsd_status(f.quality) {
            check(
                status == g.status,
                format!("quality {} vs gpsd status {}", f.quality, g.status),
            );
        }
        if g.alt_msl.is_some() {
            check(
                close(f.alt_msl_m, g.alt_msl, 1e-4),
                format!("altMSL {:?} vs gpsd {:?}", f.alt_msl_m, g.alt_msl),
            );
        }
        if g.alt_hae.is_some() {
            if f.alt_hae_m.is_none() && f.geoid_sep_m.is_none() && alt_hae_listed.contains(&ours_t)
            {
                alt_hae_seen.insert(ours_t);
            } else {
                check(
                    close(f.alt_hae_m, g.alt_hae, 1e-4),
                    format!("altHAE {:?} vs gpsd {:?}", f.alt_hae_m, g.alt_hae),
                );
            }
        }
        if g.track.is_some() {
            check(
                close(f.speed_mps, g.speed, 6e-4) && close(f.course_deg, g.track, 1e-4),
                format!(
                    "speed/course {:?} {:?} vs gpsd {:?} {:?}",
                    f.speed_mps, f.course_deg, g.speed, g.track
                ),
            );
        }
        if ok {
            fig.matched += 1;
        }
    }
    // An exception that no longer happens must be removed from the list.
    if alt_hae_seen != alt_hae_listed {
        let d: Vec<String> = alt_hae_listed
            .symmetric_difference(&alt_hae_seen)
            .map(|&t| iso(t))
            .collect();
        failures.push(format!("{log}: listed altHAE exceptions differ at {d:?}"));
    }

    for (&t, &(lat, lon, alt)) in &chk.gst {
        if let Some(f) = ours.get(&t) {
            fig.gst_compared += 1;
            let ok = close(f.sigma_lat_m, Some(lat), 1e-3)
                && close(f.sigma_lon_m, Some(lon), 1e-3)
                && close(f.sigma_alt_m, Some(alt), 1e-3);
            if !ok {
                failures.push(format!("{log} {}: GST sigmas of {f:?}", iso(t - shift_ms)));
            }
        }
    }
    for (&t, &h) in &chk.att {
        fig.att_compared += 1;
        let ok = ours
            .get(&t)
            .is_some_and(|f| close(f.heading_deg, Some(h), 1e-3));
        if !ok {
            failures.push(format!("{log} {}: heading vs ATT {h}", iso(t - shift_ms)));
        }
    }

    let only: BTreeSet<i64> = ours
        .keys()
        .filter(|t| !chk.last.contains_key(t))
        .map(|t| t - shift_ms)
        .collect();
    let only_listed = listed(log, Kind::CanavOnlyEpoch);
    if only != only_listed {
        let d: Vec<String> = only
            .symmetric_difference(&only_listed)
            .map(|&t| iso(t))
            .collect();
        failures.push(format!(
            "{log}: canav-only epochs differ from the list at {d:?}"
        ));
    }
    fig
}

#[test]
fn gpsd_logs_match_gpsd_tpv_reports() {
    let mut failures = Vec::new();
    println!(
        "{:<24} {:>5} {:>7} {:>6} {:>8} {:>7} {:>4} {:>4} {:>6}",
        "log", "TPVs", "untimed", "times", "compared", "matched", "GST", "ATT", "fixes"
    );
    for log in LOGS {
        let f = compare_log(log, &mut failures);
        println!(
            "{:<24} {:>5} {:>7} {:>6} {:>8} {:>7} {:>4} {:>4} {:>6}",
            log,
            f.tpvs,
            f.untimed,
            f.times,
            f.compared,
            f.matched,
            f.gst_compared,
            f.att_compared,
            f.canav_fixes
        );
        assert!(f.compared > 0, "{log}: nothing compared");
    }
    println!("exceptions:");
    for e in EXCEPTIONS {
        let n = listed(e.log, e.kind).len();
        println!("  {} {:?} ({} times): {}", e.log, e.kind, n, e.why);
    }
    assert!(
        failures.is_empty(),
        "{} deviations:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
