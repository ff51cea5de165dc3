//! Radar aiding on the real RAV4 drive (comma2k19, `../shared/fixtures/real/rav4_comma2k19`,
//! ACC radar on can1). The references are recorded data that share no code with the radar
//! method: the u-blox's own speed (RMC), comma's reference trajectory (`truth.csv`), and
//! `canav eval`-style 2D errors of whole replays against it.
//!
//! Figures measured when these tests were written (t0 = first truth row):
//! - Radar speed (Doppler fit, 0.5 s aids) against the u-blox speed: raw (scale 1) median
//!   −0.62 %; scale calibrated against GNSS over the first 15 s, then held: median +0.32 %,
//!   median |deviation| 0.40 % over the remaining 45 s (44 aids).
//! - 30 s outages from t0+15/20/25, 2D RMSE / max in m, with the profile's GNSS antenna lever
//!   arm (0.38 m left, 1.06 m up: the u-blox fixes' mean offset from the reference track):
//!   riss-gnss 1.84/4.00, 0.44/1.25, 1.73/3.99; rad-riss-gnss (Doppler + chained key-frame
//!   landmark heading changes, whole scans grouped by COUNTER, each window ended where its
//!   information T·I is largest) 1.08/1.63, 0.55/0.86, 0.89/1.86 (one replay each; over nine
//!   clock seeds the medians are 1.01/1.50, 0.53/0.83, 0.95/2.01 and a single replay's max
//!   moves by ±0.3 m: `common::CLOCK_SEEDS_S`, docs/results.md). Without the lever arm
//!   (the filter tracked the antenna) they were riss-gnss 1.57/3.63, 0.50/0.89, 1.47/3.62 and
//!   rad-riss-gnss 0.84/1.34, 0.86/1.20, 0.68/1.62: the filter entered every outage ≈ 0.4 m
//!   left of the track, which over t0+15/25 cancelled part of the drift to the right and over
//!   t0+20 was the error the radar held. With the lever arm the cross-track error at entry is
//!   0.1–0.2 m and what is left is the azimuth drifting right by 0.3–0.45° over the outage
//!   (t0+25: +0.07° at t0+35, +0.44° at t0+50), in the stretches without landmarks and through
//!   the boresight misalignment, learned from GNSS as 0.30 ± 0.15°: fixing it at 0°, 0.3° or
//!   0.6° moves the t0+25 max from 3.6 m to 2.1 m to 0.9 m but t0+20's from 1.6 to 0.5 to
//!   1.9 m, so no single boresight fits all windows. On this highway the radar rarely holds
//!   more than one landmark (20 windows in 60 s, 1.15 landmarks per window); one landmark's
//!   heading change scatters by about 0.2° per window against the reference course (the
//!   radar's ~0.1° bearing error, its tracker's smoothing), about the RAV4's
//!   quantized-yaw-rate random walk over the same window, so the radar narrows the heading
//!   random walk rather than stopping it.

use std::path::{Path, PathBuf};

use canav::nav::radar::{self, RadarAid, RadarConfig, RadarContext};
use canav::nav::{Event, Measurement, NavConfig, SystemKind};
use canav::replay::{run_replay, Outage, ReplayInput, ReplayOutput};
use canav::sim::eval;
use canav::sim::truth::NavRow;
use canav::vehicle::{VehicleDecoder, VehicleProfile};

use crate::common::{median, root, shared_or_skip, CLOCK_SEEDS_S};

const T0: f64 = 1533226488.193115;
const DIR: &str = "fixtures/real/rav4_comma2k19";
/// Logger clock minus GNSS time (the fixture README; bench/real/measure.py: −85 ms).
const GNSS_CLOCK_S: f64 = -0.085;

fn fixture() -> Option<PathBuf> {
    shared_or_skip(&format!("{DIR}/truth.csv")).and_then(|p| p.parent().map(Path::to_path_buf))
}

fn profile() -> VehicleProfile {
    VehicleProfile::from_file(&root().join("config/vehicles/toyota_rav4_2017.toml"))
        .expect("RAV4 profile")
}

/// Every decoded event of the drive, in time order.
fn events(dir: &Path) -> Vec<Event> {
    let (frames, _) =
        canav::bus::candump::read_candump_file(&dir.join("rav4.candump.log")).expect("candump log");
    let mut dec = VehicleDecoder::new(&profile()).expect("decoder");
    let mut out = Vec::new();
    for f in &frames {
        dec.decode(f, &mut out);
    }
    dec.finish(&mut out);
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    out
}

/// (t on the bus clock, speed m/s) of the u-blox fixes.
fn gnss_speeds(dir: &Path) -> Vec<(f64, f64)> {
    let (fixes, _) =
        canav::gnss::log::read_nmea_file(&dir.join("rav4.nmea"), None).expect("NMEA log");
    fixes
        .iter()
        .filter_map(|f| f.speed_mps.map(|v| (f.t_unix + GNSS_CLOCK_S, v)))
        .collect()
}

fn interp(series: &[(f64, f64)], t: f64) -> Option<f64> {
    let i = series.partition_point(|(ts, _)| *ts <= t);
    let (a, b) = (series.get(i.checked_sub(1)?)?, series.get(i)?);
    (b.0 - a.0 < 0.5).then(|| a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0))
}

/// Runs the Doppler method alone over the drive with a dead-reckoning context from the raw
/// wheel speeds and yaw rate (the hypothesis gate's prior, the track-continuity prediction).
/// `calibrate_until`: the scale is calibrated against GNSS speed before this time, then held.
fn doppler_over_drive(dir: &Path, cfg: RadarConfig, calibrate_until: f64) -> Vec<RadarAid> {
    let mut a = radar::new_aiding(&cfg).expect("doppler");
    let gnss = gnss_speeds(dir);
    let (mut v, mut w) = (0.0, 0.0);
    let mut aids = Vec::new();
    for ev in events(dir) {
        match &ev.m {
            Measurement::WheelSpeeds(ws) => {
                let s: Vec<f64> = ws.iter().flatten().copied().collect();
                if !s.is_empty() {
                    v = s.iter().sum::<f64>() / s.len() as f64;
                }
            }
            // The car's zero-rate offset, bench/real/measured.json.
            Measurement::YawRate(y) => w = y + 0.403f64.to_radians(),
            Measurement::Radar(targets) => {
                let cal = ev.t < calibrate_until;
                let ctx = RadarContext {
                    t: ev.t,
                    speed_mps: if cal {
                        interp(&gnss, ev.t).unwrap_or(v)
                    } else {
                        v
                    },
                    yaw_rate_rps: w,
                    gnss_valid: cal && interp(&gnss, ev.t).is_some(),
                    ..RadarContext::default()
                };
                a.cycle(targets.as_slice(), &ctx, &mut aids);
            }
            _ => {}
        }
    }
    aids
}

fn rav4_radar_config() -> RadarConfig {
    let mut c = NavConfig::default().radar;
    profile().apply_radar_geometry(&mut c);
    c
}

/// The RAV4 sends the 16 TRACK_A slots of a scan out of slot order (0-7 then 15..8, sometimes
/// shuffled) with the scan's COUNTER in byte 0; the decoder groups by that counter
/// (`cycle_counter`). Expected from the log itself, parsed independently (a Python reading of
/// the raw frames, grouping by byte 0): 1200 scans of 16 frames at 20 Hz, 10100 valid tracks
/// (VALID = 1, LONG_DIST < 255 m) of which 131 carry NEW_TRACK, which the decoder hands over
/// as not valid — 9969 targets.
#[test]
fn real_drive_radar_scans_are_whole_requires_shared() {
    let Some(dir) = fixture() else { return };
    let scans: Vec<(f64, usize)> = events(&dir)
        .iter()
        .filter_map(|e| match &e.m {
            Measurement::Radar(r) => Some((e.t, r.len())),
            _ => None,
        })
        .collect();
    assert_eq!(scans.len(), 1200, "one event per scan");
    let targets: usize = scans.iter().map(|s| s.1).sum();
    assert_eq!(targets, 9969);
    let gaps: Vec<f64> = scans.windows(2).map(|w| w[1].0 - w[0].0).collect();
    let (lo, hi) = gaps
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), g| (a.min(*g), b.max(*g)));
    assert!(lo > 0.035 && hi < 0.065, "scan spacing {lo}..{hi} s");
}

#[test]
fn real_drive_radar_speed_matches_gnss_requires_shared() {
    let Some(dir) = fixture() else { return };
    let gnss = gnss_speeds(&dir);
    let ratios = |aids: &[RadarAid], from: f64| -> Vec<f64> {
        aids.iter()
            .filter_map(|a| match *a {
                RadarAid::Speed { t, v_mps, .. } if t >= from => interp(&gnss, t)
                    .filter(|g| *g > 5.0)
                    .map(|g| v_mps / g - 1.0),
                _ => None,
            })
            .collect()
    };
    // The profile's scale (1), no calibration: the raw radar.
    let raw_cfg = RadarConfig {
        calibrate_scale: false,
        ..rav4_radar_config()
    };
    let raw = ratios(&doppler_over_drive(&dir, raw_cfg, 0.0), 0.0);
    // Calibrated against GNSS over the first 15 s, judged on the remaining 45 s.
    let cal = ratios(
        &doppler_over_drive(&dir, rav4_radar_config(), T0 + 15.0),
        T0 + 15.0,
    );
    let (m_raw, m_cal) = (median(&raw), median(&cal));
    let abs_cal = median(&cal.iter().map(|r| r.abs()).collect::<Vec<_>>());
    eprintln!(
        "radar speed vs GNSS: raw n={} median {:+.4}; calibrated n={} median {:+.4}, median |dev| {:.4}",
        raw.len(),
        m_raw,
        cal.len(),
        m_cal,
        abs_cal
    );
    assert!(
        raw.len() >= 60 && cal.len() >= 40,
        "{} {}",
        raw.len(),
        cal.len()
    );
    // The raw radar reads low (also against comma's reference speed: scale 0.994).
    assert!((-0.009..-0.004).contains(&m_raw), "raw median {m_raw}");
    assert!(m_cal.abs() < 0.0045, "calibrated median {m_cal}");
    assert!(abs_cal < 0.0055, "calibrated median |deviation| {abs_cal}");
}

fn replay(dir: &Path, system: SystemKind, outage_from_t0: f64) -> ReplayOutput {
    let nav = NavConfig {
        system,
        ..NavConfig::default()
    };
    replay_with(dir, nav, outage_from_t0)
}

fn replay_with(dir: &Path, nav: NavConfig, outage_from_t0: f64) -> ReplayOutput {
    let input = ReplayInput {
        profile: profile(),
        can_logs: vec![dir.join("rav4.candump.log")],
        nmea: Some(dir.join("rav4.nmea")),
        nmea_date: None,
        outages: vec![Outage {
            start_unix: T0 + outage_from_t0,
            duration_s: 30.0,
        }],
        nav,
        initial_state: None,
    };
    run_replay(&input, &mut (), |_, _| {}).expect("replay")
}

/// (2D RMSE, max) over the outage, as `canav eval` scores it.
fn outage_errors(out: &ReplayOutput, truth: &[NavRow], from: f64) -> (f64, f64) {
    let o = eval::Outage {
        start_unix: T0 + from,
        duration_s: 30.0,
    };
    let errs = eval::errors(&eval::solution_rows(&out.solutions), truth);
    let m = eval::metrics(
        errs.iter()
            .filter(|e| e.initialized && o.contains(e.t_unix)),
    )
    .expect("epochs in the outage");
    (m.rmse_2d_m, m.max_2d_m)
}

#[test]
fn real_drive_radar_outages_against_riss_gnss_requires_shared() {
    let Some(dir) = fixture() else { return };
    let truth = eval::read_truth_csv(&dir.join("truth.csv")).expect("truth.csv");
    // Medians over the clock seeds (`common::CLOCK_SEEDS_S`, why: there), measured at b6aa43e
    // (the covariance every 0.05 s): rad-riss-gnss max 1.54 / 0.79 / 2.00 m, RMSE
    // 1.06 / 0.51 / 0.94 m (per sample before it: 1.50 / 0.83 / 2.01 and 1.01 / 0.53 / 0.95 m).
    // riss-gnss: 4.00 / 1.25 / 3.99 m max for every seed.
    let limits = [(15.0, 1.1, 1.6), (20.0, 0.6, 0.95), (25.0, 1.05, 2.15)];
    for (from, rmse_max, max_max) in limits {
        let base = outage_errors(&replay(&dir, SystemKind::RissGnss, from), &truth, from);
        let runs: Vec<(f64, f64, ReplayOutput)> = CLOCK_SEEDS_S
            .iter()
            .map(|&seed| {
                let mut nav = NavConfig {
                    system: SystemKind::RadRissGnss,
                    ..NavConfig::default()
                };
                nav.gnss.time_offset_s = seed;
                let out = replay_with(&dir, nav, from);
                let (rmse, max) = outage_errors(&out, &truth, from);
                (rmse, max, out)
            })
            .collect();
        let rmse = median(&runs.iter().map(|r| r.0).collect::<Vec<_>>());
        let max = median(&runs.iter().map(|r| r.1).collect::<Vec<_>>());
        eprintln!(
            "outage t0+{from}: riss-gnss {:.2}/{:.2} m, rad-riss-gnss median {rmse:.2}/{max:.2} m (max per seed {:.2?})",
            base.0,
            base.1,
            runs.iter().map(|r| r.1).collect::<Vec<_>>()
        );
        assert!(
            rmse <= rmse_max && max <= max_max,
            "t0+{from}: {rmse}/{max}"
        );
        for (_, seed_max, _) in &runs {
            // Never worse than riss-gnss, for any seed; clearly better where the gyro drifts
            // (t0+15, t0+25: 4.0 m max without radar).
            assert!(*seed_max <= base.1, "t0+{from}: {seed_max} vs {base:?}");
            if from != 20.0 {
                assert!(
                    *seed_max < 0.6 * base.1,
                    "t0+{from}: {seed_max} vs {base:?}"
                );
            }
        }
        for (_, _, out) in &runs {
            let r = out.summary.radar.as_ref().expect("radar summary");
            assert_eq!(r.method.method, "doppler");
            // About one window per 3 s of drive (19–20 in the t0+25 runs).
            assert!(r.updates.heading_change.accepted >= 15, "{:?}", r.updates);
            // One cycle per scan (1200 scans, the first before the filter is up).
            assert!((1150..=1200).contains(&r.updates.cycles), "{:?}", r.updates);
            // The wheel scale learned from GNSS is better than the radar's: no speed update.
            assert_eq!(r.updates.speed.accepted, 0, "{:?}", r.updates);
        }
    }
}

#[test]
fn thesis_method_on_the_real_drive_stays_with_riss_gnss_requires_shared() {
    // The thesis's separation-time positioning (`--radar-method thesis`) on the real drive: the
    // lead is tracked in nearly every cycle and position updates are made in each outage, but
    // the ACC gap is a coarse speed sensor next to the GNSS-calibrated wheels, so the updates
    // carry a large sigma. Measured max 2D: 3.70 / 0.93 / 3.62 m against riss-gnss 3.63 / 0.89 /
    // 3.62 m.
    let Some(dir) = fixture() else { return };
    let truth = eval::read_truth_csv(&dir.join("truth.csv")).expect("truth.csv");
    for from in [15.0, 20.0, 25.0] {
        let base = outage_errors(&replay(&dir, SystemKind::RissGnss, from), &truth, from);
        let mut nav = NavConfig {
            system: SystemKind::RadRissGnss,
            ..NavConfig::default()
        };
        nav.radar.method = canav::nav::radar::RadarMethod::Thesis;
        let out = replay_with(&dir, nav, from);
        let th = outage_errors(&out, &truth, from);
        eprintln!("outage t0+{from}: riss-gnss {base:?}, thesis {th:?}");
        assert!(th.1 <= base.1 + 0.1, "t0+{from}: {th:?} vs {base:?}");
        assert!(th.0 <= base.0 + 0.06, "t0+{from}: {th:?} vs {base:?}");
        let r = out.summary.radar.as_ref().expect("radar summary");
        assert_eq!(r.method.method, "thesis");
        assert!(r.method.counters["lead_cycles"] > 1150, "{:?}", r.method);
        assert!(r.updates.position.accepted >= 20, "{:?}", r.updates);
    }
}

/// `[radar] track_bearing_sigma_deg` of the profile reaches the landmark tracker in radians;
/// the shipped RAV4 value is 0 (measured: no per-track bias shown, `landmark` module doc), and a
/// value outside [0, 5)° is refused when the profile is read. Needs no fixture.
#[test]
fn profile_track_bearing_sigma_reaches_the_landmarks() {
    let path = root().join("config/vehicles/toyota_rav4_2017.toml");
    let text = std::fs::read_to_string(&path).expect("RAV4 profile");
    let base = path.parent().expect("profile dir");
    assert_eq!(rav4_radar_config().landmark.track_bearing_sigma_rad, 0.0);
    let line = "track_bearing_sigma_deg = 0.0\n";
    assert!(text.contains(line), "profile layout changed");
    let with = |v: &str| {
        VehicleProfile::parse(
            &text.replace(line, &format!("track_bearing_sigma_deg = {v}\n")),
            base,
        )
    };
    let mut c = NavConfig::default().radar;
    with("0.6").expect("0.6°").apply_radar_geometry(&mut c);
    assert!(
        (c.landmark.track_bearing_sigma_rad - 0.6 * std::f64::consts::PI / 180.0).abs() < 1e-15
    );
    assert!(with("7.0").is_err());
    assert!(with("-0.1").is_err());
}
