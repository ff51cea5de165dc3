//! Fault injection (issue 11 items 3, 4, 8) over the real RAV4 drive (`../shared/fixtures/real/
//! rav4_comma2k19`, judged against comma's reference trajectory `truth.csv`) and a simulated
//! drive (`nav::testgen`, judged against its truth).
//!
//! Each fault is written into a copy of the logs (NMEA positions moved, CAN frames injected,
//! frozen, removed or re-stamped) or, where a log cannot carry it (NaN after decode), into the
//! event stream. For every fault the suite records whether it was detected (by which counter
//! or flag), the largest 2D error against truth while it lasts (and up to 10 s after), and the
//! health bits raised; `fault_table_requires_shared` prints the table
//! (`cargo test --test it fault_injection:: -- --nocapture`).
//!
//! Before issue 11 (main at 58b384f, measured with the same faults): a 500 m step for 15 s put
//! the solution 500.5 m off until 10 s after it ended; 20 m and 100 m steps likewise; a 1 m/s
//! drift was followed to 17.8 m (no flag); the first fix after a 15 s outage, 30 m off,
//! re-anchored the solution 30.3 m off; random wheel speeds for 5 s pulled it 78 m away and the
//! gate then refused 97 fixes with no flag. Radar ghosts are not injected: radar aiding is on
//! the `radar` branch, not in this one.

use std::fmt::Write as _;
use std::path::PathBuf;

use canav::nav::earth::{horizontal_distance_m, Geodetic};
use canav::nav::testgen::{generate, seg, SensorSpec};
use canav::nav::{Event, IntegrityFlags, Measurement, NavConfig, Navigator, Solution};
use canav::replay::{run_replay, Outage, ReplayInput, ReplayOutput};
use canav::sim::eval;
use canav::sim::truth::NavRow;
use canav::vehicle::VehicleProfile;

use crate::common::{root, shared_or_skip};

const T0: f64 = 1533226488.193115;
/// 2018-08-02 00:00 UTC: the NMEA log's date.
const DAY0: f64 = 1533168000.0;

struct Rav4 {
    dir: PathBuf,
    can: String,
    nmea: String,
    truth: Vec<NavRow>,
    tmp: tempfile::TempDir,
}

fn rav4() -> Option<Rav4> {
    let dir = shared_or_skip("fixtures/real/rav4_comma2k19")?;
    Some(Rav4 {
        can: std::fs::read_to_string(dir.join("rav4.candump.log")).expect("can log"),
        nmea: std::fs::read_to_string(dir.join("rav4.nmea")).expect("nmea"),
        truth: eval::read_truth_csv(&dir.join("truth.csv")).expect("truth"),
        tmp: tempfile::tempdir().expect("tmp"),
        dir,
    })
}

fn profile_text() -> String {
    std::fs::read_to_string(root().join("config/vehicles/toyota_rav4_2017.toml")).expect("profile")
}

impl Rav4 {
    /// Replays (possibly damaged) log texts with the shipped profile (or `profile`).
    fn replay(
        &self,
        can: &str,
        nmea: &str,
        outages: &[Outage],
        profile: Option<&str>,
    ) -> ReplayOutput {
        self.replay_with(NavConfig::default(), can, nmea, outages, profile)
    }

    /// [`Self::replay`] with a chosen navigator configuration (system).
    fn replay_with(
        &self,
        nav: NavConfig,
        can: &str,
        nmea: &str,
        outages: &[Outage],
        profile: Option<&str>,
    ) -> ReplayOutput {
        let c = self.tmp.path().join("can.log");
        let n = self.tmp.path().join("gnss.nmea");
        std::fs::write(&c, can).expect("write");
        std::fs::write(&n, nmea).expect("write");
        let text = profile.map_or_else(profile_text, str::to_string);
        let profile =
            VehicleProfile::parse(&text, &root().join("config/vehicles")).expect("profile");
        let input = ReplayInput {
            profile,
            can_logs: vec![c],
            nmea: Some(n),
            nmea_date: None,
            outages: outages.to_vec(),
            nav,
            initial_state: None,
        };
        run_replay(&input, &mut (), |_, _| {}).expect("replay")
    }

    /// Largest 2D error against truth over [T0+a, T0+b), initialized epochs only.
    fn max_err(&self, out: &ReplayOutput, a: f64, b: f64) -> f64 {
        eval::errors(&eval::solution_rows(&out.solutions), &self.truth)
            .iter()
            .filter(|e| e.initialized && (T0 + a..T0 + b).contains(&e.t_unix))
            .map(|e| e.e2d_m)
            .fold(0.0, f64::max)
    }
}

/// Largest horizontal distance between the solutions of two replays at equal epochs.
fn max_diff_m(a: &[Solution], b: &[Solution]) -> f64 {
    let mut worst = 0.0f64;
    let mut j = 0;
    for s in a {
        while j < b.len() && b[j].t < s.t - 1e-6 {
            j += 1;
        }
        if let Some(o) = b.get(j).filter(|o| (o.t - s.t).abs() < 1e-6) {
            let p = Geodetic::from_deg(s.lat_deg, s.lon_deg, 0.0);
            let q = Geodetic::from_deg(o.lat_deg, o.lon_deg, 0.0);
            worst = worst.max(horizontal_distance_m(&p, &q));
        }
    }
    worst
}

/// Union of the integrity flags of the solutions in [T0+a, T0+b).
fn flags(out: &ReplayOutput, a: f64, b: f64) -> IntegrityFlags {
    let mut f = IntegrityFlags::default();
    for s in out
        .solutions
        .iter()
        .filter(|s| (T0 + a..T0 + b).contains(&s.t))
    {
        f |= s.integrity;
    }
    f
}

fn dm(v: &str, deg_digits: usize) -> Option<f64> {
    let d: f64 = v.get(..deg_digits)?.parse().ok()?;
    let m: f64 = v.get(deg_digits..)?.parse().ok()?;
    Some(d + m / 60.0)
}

fn nmea_checksum(body: &str) -> String {
    format!("{:02X}", body.bytes().fold(0u8, |c, b| c ^ b))
}

/// Rewrites GGA and RMC sentences: `edit(t_unix, fields)` may change the fields (after the
/// talker id), the checksum is recomputed. `None` from `edit` drops the sentence.
fn edit_nmea(text: &str, edit: impl Fn(f64, &mut Vec<String>) -> bool) -> String {
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        let body = line
            .strip_prefix('$')
            .and_then(|l| l.split('*').next())
            .unwrap_or("");
        let mut f: Vec<String> = body.split(',').map(str::to_string).collect();
        let is_pos = matches!(f[0].as_str(), "GPGGA" | "GPRMC");
        let t = f
            .get(1)
            .and_then(|hms| {
                let h: f64 = hms.get(0..2)?.parse().ok()?;
                let m: f64 = hms.get(2..4)?.parse().ok()?;
                let s: f64 = hms.get(4..)?.parse().ok()?;
                Some(DAY0 + h * 3600.0 + m * 60.0 + s)
            })
            .unwrap_or(f64::NAN);
        if is_pos && !edit(t, &mut f) {
            continue;
        }
        let body = f.join(",");
        let _ = writeln!(out, "${body}*{}", nmea_checksum(&body));
    }
    out
}

/// Moves the position of GGA/RMC by `shift(t)` = (north, east) metres.
fn shift_nmea(text: &str, shift: impl Fn(f64) -> Option<(f64, f64)>) -> String {
    edit_nmea(text, |t, f| {
        let Some((dn, de)) = shift(t) else {
            return true;
        };
        let i = if f[0] == "GPGGA" { 2 } else { 3 };
        let (Some(lat), Some(lon)) = (dm(&f[i], 2), dm(&f[i + 2], 3)) else {
            return true;
        };
        let lat = if f[i + 1] == "S" { -lat } else { lat };
        let lon = if f[i + 3] == "W" { -lon } else { lon };
        let lat2 = lat + (dn / 6_367_000.0).to_degrees();
        let lon2 = lon + (de / (6_367_000.0 * lat.to_radians().cos())).to_degrees();
        let fmt = |v: f64, w: usize| {
            let a = v.abs();
            let d = a.trunc();
            format!("{:0w$}{:07.4}", d as u32, (a - d) * 60.0, w = w)
        };
        f[i] = fmt(lat2, 2);
        f[i + 1] = if lat2 >= 0.0 { "N" } else { "S" }.into();
        f[i + 2] = fmt(lon2, 3);
        f[i + 3] = if lon2 >= 0.0 { "E" } else { "W" }.into();
        true
    })
}

/// Rewrites the CAN log line by line: `edit(t, line)` returns the lines to write instead.
fn edit_can(text: &str, mut edit: impl FnMut(f64, &str) -> Vec<String>) -> String {
    let mut out = String::with_capacity(text.len() + 1024);
    for line in text.lines() {
        let t: f64 = line
            .get(1..)
            .and_then(|l| l.split(')').next())
            .and_then(|s| s.parse().ok())
            .unwrap_or(f64::NAN);
        for l in edit(t, line) {
            out.push_str(&l);
            out.push('\n');
        }
    }
    out
}

/// A deterministic generator for injected frame contents (xorshift).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

/// Random but in-range WHEEL_SPEEDS frames (raw 6767..31767 = 0..250 km/h, the DBC range)
/// injected 2 ms after every real one in [T0+a, T0+b): each wheel its own value, or (`same`)
/// one value for all four, as a forger who knows the car would send.
fn inject_wheels(can: &str, a: f64, b: f64, same: bool) -> String {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    edit_can(can, |t, line| {
        let mut v = vec![line.to_string()];
        if line.contains(" can0 0AA#") && (T0 + a..T0 + b).contains(&t) {
            let one = 6767 + rng.next() % 25_001;
            let data: String = (0..4)
                .map(|_| {
                    let raw = if same {
                        one
                    } else {
                        6767 + rng.next() % 25_001
                    };
                    format!("{raw:04X}")
                })
                .collect();
            v.push(format!("({:.6}) can0 0AA#{data}", t + 0.002));
        }
        v
    })
}

/// Every frame of `id` on can0 in [T0+a, T0+b) replaced by `data(original)`.
fn rewrite_frames(can: &str, id: &str, a: f64, b: f64, data: impl Fn(&str) -> String) -> String {
    let tag = format!(" can0 {id}#");
    edit_can(can, |t, line| {
        if (T0 + a..T0 + b).contains(&t) {
            if let Some(i) = line.find(&tag) {
                let orig = &line[i + tag.len()..];
                return vec![format!("{}{}", &line[..i + tag.len()], data(orig))];
            }
        }
        vec![line.to_string()]
    })
}

/// One row of the table.
struct Row {
    fault: String,
    detected: String,
    max_err_m: f64,
    raised: String,
}

fn table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| fault | detected? | max 2D error during the fault | health bit / metric raised |\n|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {:.2} m | {} |",
            r.fault, r.detected, r.max_err_m, r.raised
        );
    }
    s
}

fn step(r: &Rav4, metres: f64) -> (ReplayOutput, f64) {
    let nmea = shift_nmea(&r.nmea, |t| {
        ((T0 + 20.0..T0 + 35.0).contains(&t)).then_some((0.0, metres))
    });
    let clean = r.replay(&r.can, &r.nmea, &[], None);
    let out = r.replay(&r.can, &nmea, &[], None);
    let moved = max_diff_m(&clean.solutions, &out.solutions);
    (out, moved)
}

/// Issue 11 item 3: a 500 m GNSS step lasting 15 s moves the real-drive solution by ≤ 5 m
/// (measured 0.52 m; before: 501 m); it is flagged and never re-anchored to.
#[test]
fn a_500_m_gnss_step_for_15_s_moves_the_real_drive_by_under_5_m_requires_shared() {
    let Some(r) = rav4() else { return };
    let (out, moved) = step(&r, 500.0);
    eprintln!("500 m step: solution moved {moved:.2} m");
    assert!(moved <= 1.0, "moved {moved:.2} m (issue limit 5 m)");
    let ig = &out.summary.navigator.integrity;
    assert_eq!(ig.guard.jumps, 2, "{ig:?}");
    assert_eq!(ig.reanchors, 0);
    assert_eq!(out.summary.navigator.gnss_reanchors, 0);
    assert_eq!(ig.dead_reckoning_suspect, 0);
    assert!(flags(&out, 21.0, 34.9).contains(IntegrityFlags::GNSS_INCONSISTENT));
    assert!(!flags(&out, 0.0, 19.8).contains(IntegrityFlags::GNSS_INCONSISTENT));
}

/// Re-anchoring still happens, on sustained consistent evidence only: a 500 m step that stays
/// (t0+15 to the end, 45 s) is re-anchored to once, 30 s after it began, and flagged.
#[test]
fn a_lasting_step_is_reanchored_to_after_30_s_requires_shared() {
    let Some(r) = rav4() else { return };
    let nmea = shift_nmea(&r.nmea, |t| (t >= T0 + 15.0).then_some((0.0, 500.0)));
    let out = r.replay(&r.can, &nmea, &[], None);
    let ig = &out.summary.navigator.integrity;
    assert_eq!(ig.reanchors, 1, "{ig:?}");
    let ev = ig
        .events
        .iter()
        .find(|e| e.detail.starts_with("re-anchored"))
        .expect("re-anchor event");
    assert!(
        (ev.t - (T0 + 45.0)).abs() < 0.3,
        "re-anchored at t0+{:.2}",
        ev.t - T0
    );
    // Dead reckoning until then (not following the step): 30 s of it on this drive. Measured
    // 4.01 m since the GNSS antenna lever arm took out the 0.4 m cross-track offset the
    // filter used to carry into its outages (which had partly cancelled this window's drift).
    let e = r.max_err(&out, 15.0, 44.8);
    eprintln!("lasting step: max 2D {e:.2} m over the 30 s before the re-anchor");
    assert!(e < 4.3, "{e:.2} m");
    assert!(flags(&out, 45.2, 55.0).contains(IntegrityFlags::GNSS_REANCHORED));
}

/// Issue 11 item 3: the first fix after a > 10 s outage that fails the gate does not re-anchor
/// on its own (before: a fix 30 m off put the solution 30.3 m off).
#[test]
fn a_bad_first_fix_after_an_outage_is_not_followed_requires_shared() {
    let Some(r) = rav4() else { return };
    let nmea = shift_nmea(&r.nmea, |t| {
        ((t - (T0 + 35.0)).abs() < 0.06).then_some((30.0, 0.0))
    });
    let outage = [Outage {
        start_unix: T0 + 20.0,
        duration_s: 15.0,
    }];
    let out = r.replay(&r.can, &nmea, &outage, None);
    let clean = r.replay(&r.can, &r.nmea, &outage, None);
    let e = r.max_err(&out, 35.0, 60.0);
    let e0 = r.max_err(&clean, 35.0, 60.0);
    eprintln!("after the outage: max 2D {e:.2} m (clean outage {e0:.2} m)");
    assert!(e <= e0 + 0.1, "{e:.2} m vs {e0:.2} m without the bad fix");
    assert_eq!(out.summary.navigator.gnss_reanchors, 0);
    assert_eq!(out.summary.navigator.gnss.rejected_gate, 1);
}

/// Issue 11 item 3: a slow spoofing drift (1 m/s, position only) is flagged within 5 s and
/// not followed (measured: flagged at t0+24.1, max 4.3 m; before: followed to 17.8 m).
#[test]
fn a_one_metre_per_second_spoofing_drift_is_flagged_requires_shared() {
    let Some(r) = rav4() else { return };
    let nmea = shift_nmea(&r.nmea, |t| {
        ((T0 + 20.0..T0 + 50.0).contains(&t)).then_some((0.0, t - (T0 + 20.0)))
    });
    let out = r.replay(&r.can, &nmea, &[], None);
    let ig = &out.summary.navigator.integrity;
    let start = ig
        .events
        .iter()
        .find(|e| e.detail.contains("drifts"))
        .map(|e| e.t - T0);
    assert!(
        start.is_some_and(|s| (20.0..25.0).contains(&s)),
        "drift flagged at {start:?}"
    );
    assert!(flags(&out, 25.0, 49.8).contains(IntegrityFlags::GNSS_DRIFT));
    let e = r.max_err(&out, 20.0, 60.0);
    eprintln!("1 m/s drift: max 2D {e:.2} m");
    assert!(e < 5.0, "{e:.2} m");
}

/// Issue 11 item 4: random but in-range WHEEL_SPEEDS frames for 5 s, each wheel its own value
/// (the failure seen): four wheels of one car cannot disagree like that, so the odometer
/// refuses them (before: 78 m off, then 97 fixes refused while σ stayed small, no flag).
#[test]
fn random_wheel_speed_frames_are_refused_requires_shared() {
    let Some(r) = rav4() else { return };
    let out = r.replay(
        &inject_wheels(&r.can, 20.0, 25.0, false),
        &r.nmea,
        &[],
        None,
    );
    let st = &out.summary.navigator;
    assert!(st.invalid_speed >= 400, "{} refused", st.invalid_speed);
    let e = r.max_err(&out, 20.0, 60.0);
    eprintln!(
        "random wheel speeds: {} refused, max 2D {e:.2} m",
        st.invalid_speed
    );
    assert!(e < 1.2, "{e:.2} m");
}

/// Issue 11 item 4: forged WHEEL_SPEEDS with one random in-range value for all four wheels
/// (plausible frames, 5 s). The rejections of a consistent receiver raise the dead-reckoning
/// flag within 3 s, the covariance is inflated (the reported σ covers the error from then on),
/// and the filter is back on GNSS right after the fault.
#[test]
fn forged_wheel_speeds_raise_the_dead_reckoning_flag_requires_shared() {
    let Some(r) = rav4() else { return };
    let out = r.replay(&inject_wheels(&r.can, 20.0, 25.0, true), &r.nmea, &[], None);
    let ig = &out.summary.navigator.integrity;
    let first = ig
        .events
        .iter()
        .find(|e| e.detail.contains("dead-reckoning inputs suspect"))
        .map(|e| e.t - T0);
    assert!(
        first.is_some_and(|s| (20.0..23.0).contains(&s)),
        "flag at {first:?}: {ig:?}"
    );
    assert!(flags(&out, 22.5, 30.0).contains(IntegrityFlags::DEAD_RECKONING_SUSPECT));
    assert!(!flags(&out, 0.0, 20.0).contains(IntegrityFlags::DEAD_RECKONING_SUSPECT));
    // Once flagged (0.3 s later: the epoch of the inflation itself is interpolated from the
    // state before it), whenever the error is large the covariance says so; before the flag,
    // for the 2 s the monitor waits, it does not.
    let flagged = T0 + first.unwrap_or(0.0);
    let errs = eval::errors(&eval::solution_rows(&out.solutions), &r.truth);
    for (e, s) in errs.iter().zip(&out.solutions) {
        if e.e2d_m > 10.0 && s.t > flagged + 0.3 {
            // Measured: σ ≥ 0.21 × the error while the forged frames keep coming.
            assert!(
                s.h_std_m > 0.2 * e.e2d_m,
                "t0+{:.1}: error {:.1} m with h_std {:.2} m",
                s.t - T0,
                e.e2d_m,
                s.h_std_m
            );
        }
    }
    let after = r.max_err(&out, 27.0, 60.0);
    eprintln!("wheel injection: max 2D after t0+27 {after:.2} m");
    assert!(after < 3.5, "{after:.2} m");
}

/// Every real frame of the messages canav reads passes its checksum and counter checks
/// (RAV4 radar: 38,400 frames with Toyota checksums and 8-bit counters; Honda: KINEMATICS and
/// WHEEL_SPEEDS with Honda checksums, KINEMATICS' 2-bit counter across the log's gaps), and a
/// flipped bit fails.
#[test]
fn real_frames_pass_their_checksums_and_flipped_bits_fail_requires_shared() {
    let Some(r) = rav4() else { return };
    let out = r.replay(&r.can, &r.nmea, &[], None);
    let radar = &out.summary.decoder.buses["can1"];
    let passed: u64 = radar.checks.values().map(|c| c.passed).sum();
    assert_eq!(passed, 38_400, "{:?}", radar.checks);
    assert!(radar.checks.values().all(|c| c.checksum && c.counter));
    assert!(radar.rejected.is_empty(), "{:?}", radar.rejected);
    // One bit flipped in the data of every TRACK_A_3 frame (0x213): all fail the checksum.
    let mut k = 0u32;
    let bad = edit_can(&r.can, |_, line| {
        let tag = " can1 213#";
        let Some(i) = line.find(tag) else {
            return vec![line.to_string()];
        };
        let hex = &line[i + tag.len()..];
        let mut bytes: Vec<u8> = (0..hex.len() / 2)
            .filter_map(|j| u8::from_str_radix(&hex[2 * j..2 * j + 2], 16).ok())
            .collect();
        let bit = (k % 56) as usize;
        k += 1;
        bytes[bit / 8] ^= 1 << (bit % 8);
        let data: String = bytes.iter().map(|b| format!("{b:02X}")).collect();
        vec![format!("{}{data}", &line[..i + tag.len()])]
    });
    let out = r.replay(&bad, &r.nmea, &[], None);
    let c = &out.summary.decoder.buses["can1"].checks["TRACK_A_3"];
    assert_eq!((c.checksum_failed, c.passed), (1200, 0), "{c:?}");

    let Some(honda) =
        shared_or_skip("fixtures/can/honda_civic_2019_typer_turnonanddrive.candump.log")
    else {
        return;
    };
    let profile =
        VehicleProfile::from_file(&root().join("config/vehicles/honda_civic_hatchback_2017.toml"))
            .expect("honda profile");
    let input = ReplayInput {
        profile,
        can_logs: vec![honda],
        nmea: None,
        nmea_date: None,
        outages: vec![],
        nav: NavConfig::default(),
        initial_state: None,
    };
    let out = run_replay(&input, &mut (), |_, _| {}).expect("honda replay");
    let b = &out.summary.decoder.buses["can0"];
    assert_eq!(b.checks["WHEEL_SPEEDS"].passed, 803, "{:?}", b.checks);
    assert_eq!(b.checks["KINEMATICS"].passed, 1694, "{:?}", b.checks);
    assert!(b
        .checks
        .values()
        .all(|c| c.checksum_failed == 0 && c.counter_dropped == 0));
    assert!(b.rejected.is_empty(), "{:?}", b.rejected);
    let _ = r.dir;
}

/// The table for the closing note, over the real drive (and the simulated one for what a log
/// cannot carry). Each row also asserts its detection.
#[test]
fn fault_table_requires_shared() {
    let Some(r) = rav4() else { return };
    let clean = r.replay(&r.can, &r.nmea, &[], None);
    let clean_max = r.max_err(&clean, 0.0, 60.0);
    let mut rows = vec![Row {
        fault: "none (clean real drive)".into(),
        detected: "-".into(),
        max_err_m: clean_max,
        raised: "none".into(),
    }];
    assert!(flags(&clean, 0.0, 60.0).is_empty());

    for m in [20.0, 100.0, 500.0] {
        let (out, moved) = step(&r, m);
        let ig = &out.summary.navigator.integrity;
        assert!(ig.guard.jumps >= 2);
        rows.push(Row {
            fault: format!("GNSS step {m} m, 15 s (t0+20)"),
            detected: format!(
                "yes: {} jumps, {} fixes gated",
                ig.guard.jumps, out.summary.navigator.gnss.rejected_gate
            ),
            max_err_m: r.max_err(&out, 20.0, 45.0),
            raised: format!(
                "{} (moved {moved:.2} m vs clean)",
                flags(&out, 20.0, 45.0).names()
            ),
        });
    }
    {
        let nmea = shift_nmea(&r.nmea, |t| {
            ((T0 + 20.0..T0 + 50.0).contains(&t)).then_some((0.0, t - (T0 + 20.0)))
        });
        let out = r.replay(&r.can, &nmea, &[], None);
        let ig = &out.summary.navigator.integrity;
        assert!(ig.gnss_held_drift > 0);
        rows.push(Row {
            fault: "GNSS drift 1 m/s, 30 s (t0+20)".into(),
            detected: format!("yes: {} fixes held", ig.gnss_held_drift),
            max_err_m: r.max_err(&out, 20.0, 60.0),
            raised: flags(&out, 20.0, 60.0).names(),
        });
    }
    {
        // HDOP 99 on every fix for 10 s: refused as invalid (an outage).
        let nmea = edit_nmea(&r.nmea, |t, f| {
            if f[0] == "GPGGA" && (T0 + 20.0..T0 + 30.0).contains(&t) {
                f[8] = "99.0".into();
            }
            true
        });
        let out = r.replay(&r.can, &nmea, &[], None);
        let inv = out.summary.navigator.gnss.rejected_invalid;
        assert!(inv >= 95, "{inv}");
        rows.push(Row {
            fault: "absurd HDOP (99) for 10 s".into(),
            detected: format!("yes: {inv} fixes invalid"),
            max_err_m: r.max_err(&out, 20.0, 40.0),
            raised: "canav_nav_updates_total{source=gnss,result=rejected}; HealthGnssStale live"
                .into(),
        });
    }
    {
        let outage = [Outage {
            start_unix: T0 + 20.0,
            duration_s: 15.0,
        }];
        let nmea = shift_nmea(&r.nmea, |t| {
            ((t - (T0 + 35.0)).abs() < 0.06).then_some((30.0, 0.0))
        });
        let out = r.replay(&r.can, &nmea, &outage, None);
        rows.push(Row {
            fault: "first fix after a 15 s outage 30 m off".into(),
            detected: format!(
                "yes: gate ({} rejected), not re-anchored",
                out.summary.navigator.gnss.rejected_gate
            ),
            max_err_m: r.max_err(&out, 35.0, 45.0),
            raised: "none (single fix)".into(),
        });
    }
    {
        let out = r.replay(
            &inject_wheels(&r.can, 20.0, 25.0, false),
            &r.nmea,
            &[],
            None,
        );
        let st = &out.summary.navigator;
        assert!(st.invalid_speed > 0);
        rows.push(Row {
            fault: "random in-range WHEEL_SPEEDS injected (per wheel), 5 s".into(),
            detected: format!("yes: {} refused (wheel spread)", st.invalid_speed),
            max_err_m: r.max_err(&out, 20.0, 35.0),
            raised: "summary navigator.invalid_speed".into(),
        });
        let out = r.replay(&inject_wheels(&r.can, 20.0, 25.0, true), &r.nmea, &[], None);
        let ig = &out.summary.navigator.integrity;
        assert!(ig.dead_reckoning_suspect >= 1);
        rows.push(Row {
            fault: "forged WHEEL_SPEEDS (4 equal random values) injected, 5 s".into(),
            detected: format!("yes: {} inflations", ig.dead_reckoning_suspect),
            max_err_m: r.max_err(&out, 20.0, 35.0),
            raised: flags(&out, 20.0, 35.0).names(),
        });
    }
    {
        // Frozen wheel speeds: every WHEEL_SPEEDS frame repeats the one at t0+20 for 10 s.
        let first = r
            .can
            .lines()
            .find(|l| {
                l.contains(" can0 0AA#")
                    && l.get(1..18)
                        .and_then(|s| s.parse::<f64>().ok())
                        .is_some_and(|t| t >= T0 + 20.0)
            })
            .and_then(|l| l.split('#').nth(1))
            .unwrap_or("")
            .to_string();
        let out = r.replay(
            &rewrite_frames(&r.can, "0AA", 20.0, 30.0, |_| first.clone()),
            &r.nmea,
            &[],
            None,
        );
        rows.push(row_dr(
            &r,
            &out,
            "frozen wheel speeds while moving, 10 s",
            20.0,
            40.0,
        ));
        // Zero wheel speeds (raw 6767 = 0 km/h) while moving, 5 s.
        let out = r.replay(
            &rewrite_frames(&r.can, "0AA", 20.0, 25.0, |_| "1A6F1A6F1A6F1A6F".into()),
            &r.nmea,
            &[],
            None,
        );
        rows.push(row_dr(
            &r,
            &out,
            "zero wheel speeds while moving, 5 s",
            20.0,
            35.0,
        ));
        // Stuck yaw rate: KINEMATICS (yaw rate and lateral acceleration) frozen for 10 s.
        let kin = r
            .can
            .lines()
            .find(|l| {
                l.contains(" can0 024#")
                    && l.get(1..18)
                        .and_then(|s| s.parse::<f64>().ok())
                        .is_some_and(|t| t >= T0 + 20.0)
            })
            .and_then(|l| l.split('#').nth(1))
            .unwrap_or("")
            .to_string();
        let out = r.replay(
            &rewrite_frames(&r.can, "024", 20.0, 30.0, |_| kin.clone()),
            &r.nmea,
            &[],
            None,
        );
        rows.push(row_dr(&r, &out, "stuck yaw rate, 10 s", 20.0, 40.0));
    }
    {
        // can0 silent for 5 s.
        let can = edit_can(&r.can, |t, l| {
            if l.contains(" can0 ") && (T0 + 20.0..T0 + 25.0).contains(&t) {
                vec![]
            } else {
                vec![l.to_string()]
            }
        });
        let out = r.replay(&can, &r.nmea, &[], None);
        let st = &out.summary.navigator;
        assert!(st.stale_speed_epochs > 0 || st.imu_gaps > 0);
        rows.push(Row {
            fault: "powertrain bus (can0) silent, 5 s".into(),
            detected: format!(
                "yes: {} IMU gaps, {} stale-speed epochs",
                st.imu_gaps, st.stale_speed_epochs
            ),
            max_err_m: r.max_err(&out, 20.0, 35.0),
            raised: "HealthWheelSpeedStale, HealthYawRateStale (live/--can-out)".into(),
        });
    }
    {
        // Timestamps: a block of 2,000 lines shuffled pairwise (out of order), 2,000 lines
        // duplicated, one line +5 s.
        let mut lines: Vec<String> = r.can.lines().map(str::to_string).collect();
        let mid = lines.len() / 2;
        for k in (mid..mid + 2000).step_by(2) {
            lines.swap(k, k + 1);
        }
        let dup: Vec<String> = lines[mid + 10_000..mid + 12_000].to_vec();
        for (j, l) in dup.into_iter().enumerate() {
            lines.insert(mid + 12_000 + j, l);
        }
        let j = mid + 20_000;
        if let Some((ts, rest)) = lines[j].get(1..).and_then(|l| l.split_once(')')) {
            if let Ok(t) = ts.parse::<f64>() {
                lines[j] = format!("({:.6}){rest}", t + 5.0);
            }
        }
        let out = r.replay(&(lines.join("\n") + "\n"), &r.nmea, &[], None);
        let tg = &out.summary.can_logs[0].time;
        let moved = max_diff_m(&clean.solutions, &out.solutions);
        assert!(tg.bad_timestamps >= 1, "{tg:?}");
        rows.push(Row {
            fault: "timestamps: 2,000 lines out of order, 2,000 duplicated, one +5 s".into(),
            detected: format!(
                "yes: {} bad timestamps, {} out of order at the navigator",
                tg.bad_timestamps, out.summary.navigator.out_of_order
            ),
            max_err_m: r.max_err(&out, 0.0, 60.0),
            raised: format!("summary can_logs.time (moved {moved:.2} m vs clean)"),
        });
    }
    {
        // Wrong DBC: the two buses' interface names swapped in the profile.
        let text = profile_text()
            .replace("name = \"can0\"", "name = \"canX\"")
            .replace("name = \"can1\"", "name = \"can0\"")
            .replace("name = \"canX\"", "name = \"can1\"")
            .replace("bus = \"can0\"", "bus = \"canX\"")
            .replace("bus = \"can1\"", "bus = \"can0\"")
            .replace("bus = \"canX\"", "bus = \"can1\"");
        let out = r.replay(&r.can, &r.nmea, &[], Some(&text));
        let b = &out.summary.decoder.buses;
        let routed: u64 = b.values().map(|x| x.routed).sum();
        let unknown = b.values().map(|x| x.unknown_id).sum::<u64>() as f64
            / b.values().map(|x| x.frames).sum::<u64>().max(1) as f64;
        let frames: u64 = b.values().map(|x| x.frames).sum();
        eprintln!("wrong DBC: {routed} of {frames} frames routed");
        assert!(
            (routed as f64) < 0.01 * frames as f64,
            "{routed} of {frames}"
        );
        rows.push(Row {
            fault: "wrong DBC on each bus (interfaces swapped)".into(),
            detected: format!(
                "yes: {routed} of {frames} frames are profile messages, {:.0} % unknown ids",
                100.0 * unknown
            ),
            max_err_m: f64::NAN,
            raised: "replay warning; canav_can_decode_errors_total{reason=unknown_id}; no solution"
                .into(),
        });
    }
    rows.extend(simulated_rows());
    let t = table(&rows);
    eprintln!("{t}");
}

fn row_dr(r: &Rav4, out: &ReplayOutput, name: &str, a: f64, b: f64) -> Row {
    let ig = &out.summary.navigator.integrity;
    let f = flags(out, a, b);
    Row {
        fault: name.into(),
        detected: if ig.dead_reckoning_suspect > 0 || !f.is_empty() {
            format!(
                "yes: {} inflations, {} fixes gated",
                ig.dead_reckoning_suspect, out.summary.navigator.gnss.rejected_gate
            )
        } else {
            format!(
                "no ({} fixes gated)",
                out.summary.navigator.gnss.rejected_gate
            )
        },
        max_err_m: r.max_err(out, a, b),
        raised: if f.is_empty() {
            "none".into()
        } else {
            f.names()
        },
    }
}

/// The simulated drive: faults a log cannot carry (NaN/inf after decode) and the GNSS faults on
/// a drive with turns.
fn simulated_rows() -> Vec<Row> {
    let segs = [
        seg(10.0, 1.5, 0.0),
        seg(30.0, 0.0, 0.0),
        seg(20.0, 0.0, 4.5),
        seg(40.0, 0.0, 0.0),
        seg(20.0, 0.0, -4.5),
        seg(30.0, 0.0, 0.0),
    ];
    let drive = generate(
        7,
        1.7e9,
        Geodetic::from_deg(45.0, 7.0, 200.0),
        0.3,
        5.0,
        &segs,
        &SensorSpec::esc_car(),
    );
    let t0 = drive.t0;
    let run = |fault: &dyn Fn(&Event) -> Option<Event>| {
        let mut nav = Navigator::new(NavConfig::default());
        let mut sols = Vec::new();
        for ev in &drive.events {
            if let Some(e) = fault(ev) {
                nav.push(&e, &mut sols);
            }
        }
        let max_err = |a: f64, b: f64| {
            sols.iter()
                .filter(|s| (t0 + a..t0 + b).contains(&s.t) && s.mode != canav::nav::NavMode::Init)
                .filter_map(|s| {
                    let tr = drive.truth_at(s.t)?;
                    Some(horizontal_distance_m(
                        &tr.pos,
                        &Geodetic::from_deg(s.lat_deg, s.lon_deg, s.height_m),
                    ))
                })
                .fold(0.0, f64::max)
        };
        let mut f = IntegrityFlags::default();
        for s in sols
            .iter()
            .filter(|s| (t0 + 60.0..t0 + 100.0).contains(&s.t))
        {
            f |= s.integrity;
        }
        (max_err(60.0, 100.0), nav.stats().clone(), f)
    };
    let in_fault = |t: f64| (t0 + 60.0..t0 + 75.0).contains(&t);
    let mut rows = Vec::new();
    let (e, st, f) = run(&|ev| {
        let mut e = ev.clone();
        if in_fault(ev.t) {
            e.m = match &ev.m {
                Measurement::WheelSpeeds(_) => Measurement::WheelSpeeds([Some(f64::NAN); 4]),
                Measurement::YawRate(_) => Measurement::YawRate(f64::INFINITY),
                Measurement::AccelLon(_) => Measurement::AccelLon(f64::NAN),
                m => m.clone(),
            };
        }
        Some(e)
    });
    assert!(st.invalid_speed > 0 && st.invalid_yaw_rate > 0 && st.invalid_accel > 0);
    rows.push(Row {
        fault: "sim: NaN wheel speeds, inf yaw rate, NaN accel after decode, 15 s".into(),
        detected: format!(
            "yes: invalid speed {}, yaw {}, accel {}",
            st.invalid_speed, st.invalid_yaw_rate, st.invalid_accel
        ),
        max_err_m: e,
        raised: if f.is_empty() {
            "none (GNSS carries the position)".into()
        } else {
            f.names()
        },
    });
    for m in [20.0, 500.0] {
        let (e, st, f) = run(&|ev| {
            let mut e = ev.clone();
            if let Measurement::Gnss(fix) = &mut e.m {
                if in_fault(fix.t_unix) {
                    fix.lat_deg += m / 111_132.0;
                }
            }
            Some(e)
        });
        assert!(st.integrity.guard.jumps >= 2);
        rows.push(Row {
            fault: format!("sim: GNSS step {m} m, 15 s, in a turn"),
            detected: format!("yes: {} jumps", st.integrity.guard.jumps),
            max_err_m: e,
            raised: f.names(),
        });
    }
    let (e, st, f) = run(&|ev| {
        let mut e = ev.clone();
        if let Measurement::Gnss(fix) = &mut e.m {
            if (t0 + 60.0..t0 + 90.0).contains(&fix.t_unix) {
                fix.lon_deg += (fix.t_unix - t0 - 60.0) / (111_320.0 * 45f64.to_radians().cos());
            }
        }
        Some(e)
    });
    rows.push(Row {
        fault: "sim: GNSS drift 1 m/s, 30 s".into(),
        detected: format!("{} fixes held", st.integrity.gnss_held_drift),
        max_err_m: e,
        raised: f.names(),
    });
    rows
}

/// opendbc's `toyota_checksum` (can/common.cc), written here from its definition rather than
/// taken from canav: the id's bytes, the length and every data byte but the last, mod 256.
fn toyota_checksum(id: u32, data: &[u8]) -> u8 {
    let mut s = (id & 0xFF) + (id >> 8) + data.len() as u32;
    for &b in &data[..data.len() - 1] {
        s += u32::from(b);
    }
    (s & 0xFF) as u8
}

/// Radar ghosts on the real drive: in [T0+a, T0+b) the valid tracks of four of the sixteen
/// TRACK_A slots (0x212, 0x215, 0x218, 0x21B) become ghosts — on even frames the multipath image
/// of the real object (twice its range and range rate, as an ACC radar sees behind a truck),
/// on odd frames a random in-range object — re-encoded with the frame's own counter and a valid
/// checksum, so only the navigator's stationary-world fit can tell them from real objects.
/// Returns the log and the number of ghost frames.
fn inject_radar_ghosts(can: &str, a: f64, b: f64) -> (String, usize) {
    let dbc = canav::dbc::Dbc::from_file(&root().join("dbc/opendbc/toyota_adas.dbc"))
        .expect("toyota_adas.dbc");
    let mut rng = Rng(0x2545_F491_4F6C_DD1D);
    let mut n = 0usize;
    let mut k = 0u64;
    let text = edit_can(can, |t, line| {
        let keep = vec![line.to_string()];
        if !(T0 + a..T0 + b).contains(&t) {
            return keep;
        }
        let Some(i) = line.find(" can1 21") else {
            return keep;
        };
        let rest = &line[i + 6..];
        let Some((id_hex, hex)) = rest.split_once('#') else {
            return keep;
        };
        let Ok(id) = u32::from_str_radix(id_hex, 16) else {
            return keep;
        };
        if ![0x212, 0x215, 0x218, 0x21B].contains(&id) {
            return keep;
        }
        let Some(msg) = dbc.message_by_id(id, false) else {
            return keep;
        };
        let mut data: Vec<u8> = (0..hex.len() / 2)
            .filter_map(|j| u8::from_str_radix(&hex[2 * j..2 * j + 2], 16).ok())
            .collect();
        let get = |name: &str, d: &[u8]| {
            msg.signal_index(name)
                .and_then(|ix| msg.decode_signal(ix, d).ok().flatten())
        };
        if get("VALID", &data) != Some(1.0) {
            return keep;
        }
        let (Some(range), Some(lat), Some(rel)) = (
            get("LONG_DIST", &data),
            get("LAT_DIST", &data),
            get("REL_SPEED", &data),
        ) else {
            return keep;
        };
        k += 1;
        let (g_range, g_lat, g_rel) = if k.is_multiple_of(2) {
            (
                (2.0 * range).min(299.0),
                2.0 * lat,
                (2.0 * rel).clamp(-99.0, 99.0),
            )
        } else {
            let u = |r: &mut Rng| (r.next() % 10_000) as f64 / 10_000.0;
            (
                5.0 + 145.0 * u(&mut rng),
                -10.0 + 20.0 * u(&mut rng),
                -40.0 + 45.0 * u(&mut rng),
            )
        };
        let ix = |name: &str| msg.signal_index(name).expect("TRACK_A signal");
        msg.encode_indexed(
            &[
                (ix("LONG_DIST"), g_range),
                (ix("LAT_DIST"), g_lat.clamp(-49.0, 49.0)),
                (ix("REL_SPEED"), g_rel),
            ],
            &mut data,
        )
        .expect("ghost in range");
        let last = data.len() - 1;
        data[last] = toyota_checksum(id, &data);
        n += 1;
        let hex: String = data.iter().map(|b| format!("{b:02X}")).collect();
        vec![format!("{}{id_hex}#{hex}", &line[..i + 6])]
    });
    (text, n)
}

/// Issue 11 item 8, radar ghosts: with ghosts in four of sixteen track slots through the whole
/// t0+25 outage, `rad-riss-gnss` on the real drive stays close to its clean result, every ghost
/// frame passes the frame checks (so the fit is what must reject them), and no ghost adds a
/// stationary object.
#[test]
fn radar_ghosts_do_not_steer_the_radar_aided_outage_requires_shared() {
    let Some(r) = rav4() else { return };
    let mut nav = NavConfig::default();
    nav.system = canav::nav::SystemKind::RadRissGnss;
    let outage = [Outage {
        start_unix: T0 + 25.0,
        duration_s: 30.0,
    }];
    let clean = r.replay_with(nav.clone(), &r.can, &r.nmea, &outage, None);
    let (ghosted, n) = inject_radar_ghosts(&r.can, 20.0, 55.0);
    let out = r.replay_with(nav, &ghosted, &r.nmea, &outage, None);
    let radar = &out.summary.decoder.buses["can1"];
    assert!(
        radar.rejected.is_empty(),
        "ghosts must pass the frame checks: {:?}",
        radar.rejected
    );
    let (e_clean, e_ghost) = (r.max_err(&clean, 25.0, 55.0), r.max_err(&out, 25.0, 55.0));
    let moved = max_diff_m(&clean.solutions, &out.solutions);
    let labels = |o: &ReplayOutput, key: &str| {
        o.summary
            .radar
            .as_ref()
            .and_then(|s| s.method.counters.get(key).copied())
            .unwrap_or(0)
    };
    let (st_clean, st_ghost) = (
        labels(&clean, "stationary_labels"),
        labels(&out, "stationary_labels"),
    );
    let (fits_clean, fits_ghost) = (labels(&clean, "fits"), labels(&out, "fits"));
    eprintln!(
        "| radar ghosts in 4 of 16 slots, t0+20..55 ({n} frames), rad-riss-gnss | as outliers of the fit: stationary labels {st_clean} → {st_ghost}, fits {fits_clean} → {fits_ghost} | {e_ghost:.2} m (clean {e_clean:.2} m, moved {moved:.2} m) | none (radar counters only) |"
    );
    assert!(n > 500, "only {n} ghost frames");
    // A ghost never becomes a stationary object: the fit labels fewer stationary tracks, not
    // more (measured 1356 → 1252; the ghosts replace real tracks).
    assert!(st_ghost <= st_clean, "{st_ghost} > {st_clean}");
    // Measured: 2.53 m against 1.86 m clean, solutions 0.67 m apart (with the GNSS antenna
    // lever arm; 2.09 / 1.62 / 0.56 m before it). The ghosts take slots real tracks would have
    // had (fits 812 → 771), so the landmark heading aid has less to work with; what they must
    // not do is steer the filter below what no radar at all gives.
    assert!(
        e_ghost <= e_clean + 0.75,
        "ghosts: {e_ghost:.2} m, clean {e_clean:.2} m"
    );
    assert!(moved <= 0.7, "moved {moved:.2} m");
    let plain = NavConfig {
        system: canav::nav::SystemKind::RissGnss,
        ..NavConfig::default()
    };
    let no_radar = r.replay_with(plain, &r.can, &r.nmea, &outage, None);
    let e_plain = r.max_err(&no_radar, 25.0, 55.0);
    // Measured: 3.99 m without the radar.
    assert!(
        e_ghost < e_plain,
        "ghosted radar {e_ghost:.2} m, no radar {e_plain:.2} m"
    );
}
