//! End-to-end tests of `canav::nav::mag` on simulated drives with an analytic field: the WMM field
//! at Kingston, ON, rotated into the body frame by the known heading, pitch and roll (elementary
//! rotations written out here, independent of the library), distorted by a known hard/soft iron and
//! white sensor noise, sampled at 50 Hz.

use std::f64::consts::{PI, TAU};

use canav::nav::mag::{
    decimal_year_from_unix, declination_rad, wmm_field, AxisCheck, MagAzimuth, MagCalibration,
    MagConfig, MagContext, MagMounting, MagProcessor,
};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const FS: f64 = 50.0;
/// 2026-06-01T00:00:00Z.
const T0: f64 = 1_780_272_000.0;
const LAT_DEG: f64 = 44.2312;
const LON_DEG: f64 = -76.4860;
const HARD_NT: [f64; 3] = [6_000.0, -3_500.0, 2_000.0];
const GAIN: [f64; 3] = [1.15, 0.9, 1.0];

fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI {
        w - TAU
    } else {
        w
    }
}

/// v_b = (R_z(−A) R_x(p) R_y(r))ᵀ v_enu.
fn to_body(v: [f64; 3], a: f64, p: f64, r: f64) -> [f64; 3] {
    type M = [[f64; 3]; 3];
    fn mul(a: &M, b: &M) -> M {
        let mut c = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                for (k, bk) in b.iter().enumerate() {
                    c[i][j] += a[i][k] * bk[j];
                }
            }
        }
        c
    }
    let (sa, ca) = (-a).sin_cos();
    let rz = [[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]];
    let (sp, cp) = p.sin_cos();
    let rx = [[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]];
    let (sr, cr) = r.sin_cos();
    let ry = [[cr, 0.0, sr], [0.0, 1.0, 0.0], [-sr, 0.0, cr]];
    let m = mul(&rz, &mul(&rx, &ry));
    let mut out = [0.0; 3];
    for (j, o) in out.iter_mut().enumerate() {
        *o = (0..3).map(|i| m[i][j] * v[i]).sum();
    }
    out
}

struct Drive {
    t: Vec<f64>,
    azimuth: Vec<f64>, // unwrapped true azimuth
    pitch: Vec<f64>,
    roll: Vec<f64>,
    yaw_rate: Vec<f64>,
}

/// Yaw-rate segments (duration s, ω_z °/s, positive left) → a drive starting at `a0_deg`.
fn drive(a0_deg: f64, segments: &[(f64, f64)]) -> Drive {
    let mut d = Drive {
        t: vec![],
        azimuth: vec![],
        pitch: vec![],
        roll: vec![],
        yaw_rate: vec![],
    };
    let mut a = a0_deg.to_radians();
    let mut k = 0usize;
    for &(dur, w_dps) in segments {
        let w = w_dps.to_radians();
        for _ in 0..(dur * FS).round() as usize {
            let t = k as f64 / FS;
            d.t.push(T0 + t);
            d.azimuth.push(a);
            // Gentle grades and a 1.5° crossfall (right side down) plus the turn's body roll.
            d.pitch.push(1.5f64.to_radians() * (0.05 * t).sin());
            d.roll.push(1.5f64.to_radians() + 0.05 * w);
            d.yaw_rate.push(w);
            a -= w / FS; // azimuth clockwise, ω_z counter-clockwise
            k += 1;
        }
    }
    d
}

fn truth_at(d: &Drive, t: f64) -> f64 {
    let x = (t - d.t[0]) * FS;
    let i = (x.floor().max(0.0) as usize).min(d.t.len() - 2);
    let f = x - i as f64;
    d.azimuth[i] + f * (d.azimuth[i + 1] - d.azimuth[i])
}

struct Env {
    enu_nt: [f64; 3],
    decl: f64,
}

fn env() -> Env {
    let f = wmm_field(
        LAT_DEG.to_radians(),
        LON_DEG.to_radians(),
        90.0,
        decimal_year_from_unix(T0),
    )
    .unwrap();
    let (sd, cd) = f.declination_rad.sin_cos();
    Env {
        enu_nt: [f.h_nt * sd, f.h_nt * cd, -f.z_nt],
        decl: f.declination_rad,
    }
}

fn ctx(d: &Drive, i: usize, reference: bool) -> MagContext {
    MagContext {
        pitch_rad: d.pitch[i],
        roll_rad: d.roll[i],
        lat_rad: LAT_DEG.to_radians(),
        lon_rad: LON_DEG.to_radians(),
        height_m: 90.0,
        decimal_year: decimal_year_from_unix(d.t[i]),
        yaw_rate_rps: d.yaw_rate[i],
        reference_azimuth_rad: reference.then(|| d.azimuth[i].rem_euclid(TAU)),
    }
}

/// Run a drive; GNSS reference while `t − T0 < ref_until_s`; `disturb(t)` adds a body-frame field.
fn run(
    p: &mut MagProcessor,
    d: &Drive,
    env: &Env,
    ref_until_s: f64,
    noise_nt: f64,
    map: fn([f64; 3]) -> [f64; 3],
    disturb: impl Fn(f64) -> [f64; 3],
) -> Vec<(f64, MagAzimuth)> {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let nd = Normal::new(0.0, noise_nt.max(1e-9)).unwrap();
    let mut out = vec![];
    for i in 0..d.t.len() {
        let b = to_body(env.enu_nt, d.azimuth[i], d.pitch[i], d.roll[i]);
        let dist = disturb(d.t[i] - T0);
        let mut h = [0.0; 3];
        for k in 0..3 {
            h[k] = HARD_NT[k] + GAIN[k] * (b[k] + dist[k]) + nd.sample(&mut rng);
        }
        let c = ctx(d, i, d.t[i] - T0 < ref_until_s);
        if let Some(m) = p.push_raw(d.t[i], map(h), &c) {
            out.push((d.t[i], m));
        }
    }
    out
}

fn town_drive() -> Drive {
    drive(
        30.0,
        &[
            (10.0, 0.0),
            (30.0, 12.0), // a full left loop: 360°
            (10.0, 0.0),
            (7.5, -12.0), // right 90°
            (20.0, 0.0),
            (6.0, 15.0),
            (15.0, 0.0),
            (9.0, -10.0),
            (30.0, 0.0),
            (12.0, 5.0),
            (30.0, 0.0),
        ],
    )
}

fn errors_deg(d: &Drive, out: &[(f64, MagAzimuth)], after_s: f64) -> Vec<f64> {
    out.iter()
        .filter(|(_, m)| m.t - T0 > after_s)
        .map(|(_, m)| wrap_pi(m.azimuth_rad - truth_at(d, m.t)).to_degrees())
        .collect()
}

#[test]
fn learns_during_a_loop_then_tracks_the_true_azimuth() {
    let d = town_drive();
    let e = env();
    let mut p = MagProcessor::new(MagConfig::default());
    // GNSS reference for the first 70 s (covers the loop), none afterwards.
    let out = run(&mut p, &d, &e, 70.0, 200.0, |h| h, |_| [0.0; 3]);
    let s = p.stats().clone();
    assert!(s.calibrations_learned >= 1, "{s:?}");
    assert!(
        matches!(s.axis_check, Some(AxisCheck::Consistent { .. })),
        "{s:?}"
    );
    let cal = p.calibration().unwrap().clone();
    for k in 0..2 {
        let s_true = GAIN[k] * e.enu_nt[0].hypot(e.enu_nt[1]);
        let ec = (cal.center[k] - HARD_NT[k]).abs() / s_true;
        let es = (cal.half_range[k] / s_true - 1.0).abs();
        eprintln!(
            "axis {k}: centre error {:.3} %, half-range error {:.3} %",
            100.0 * ec,
            100.0 * es
        );
        assert!(ec < 0.01 && es < 0.01);
    }
    // Nothing is emitted before the calibration exists.
    let first = out.first().unwrap().1.t - T0;
    assert!(first > 35.0, "first emission at {first} s");
    let errs = errors_deg(&d, &out, 0.0);
    let rms = (errs.iter().map(|x| x * x).sum::<f64>() / errs.len() as f64).sqrt();
    let max = errs.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    eprintln!(
        "{} azimuths, RMS error {rms:.3}°, max {max:.3}°, D = {:.2}°",
        errs.len(),
        e.decl.to_degrees()
    );
    assert!(rms < 1.0 && max < 3.0, "rms {rms} max {max}");
    // ≈ 1 Hz output, timestamps in the past by at most latency + one interval.
    assert!(errs.len() as f64 > 0.8 * (d.t.len() as f64 / FS - first - 5.0));
    for (t_emit, m) in &out {
        assert!(
            m.t <= *t_emit && *t_emit - m.t < 2.0,
            "latency {}",
            t_emit - m.t
        );
        assert!((0.0..TAU).contains(&m.azimuth_rad));
        assert!(m.sigma_rad > 2f64.to_radians() && m.sigma_rad < 15f64.to_radians());
    }
    // The azimuth is TRUE: without the declination it would be off by |D| ≈ 13°.
    assert!(e.decl.to_degrees() < -10.0);
}

#[test]
fn passing_truck_is_gated() {
    let d = drive(100.0, &[(5.0, 0.0), (30.0, 12.0), (80.0, 0.0)]);
    let e = env();
    let h = e.enu_nt[0].hypot(e.enu_nt[1]);
    // A truck passing at t = 60 s: a 1.5 s bump of 0.6 H on the right-hand axis (a 30° heading
    // error if it got through).
    let truck = move |t: f64| {
        let b = if (60.0..61.5).contains(&t) {
            0.6 * h * (PI * (t - 60.0) / 1.5).sin().powi(2)
        } else {
            0.0
        };
        [b, 0.0, 0.0]
    };
    let mut p = MagProcessor::new(MagConfig::default());
    let out = run(&mut p, &d, &e, 40.0, 150.0, |x| x, truck);
    let s = p.stats();
    assert!(s.rejected_field_rate > 0, "{s:?}");
    let errs = errors_deg(&d, &out, 40.0);
    let max = errs.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(max < 3.0, "max error {max}° with the truck");
    // The same drive with the field-rate gate disabled lets the truck through.
    let mut ungated = MagProcessor::new(MagConfig {
        max_heading_rate_mismatch_dps: 1e9,
        max_norm_rate_per_s: 1e9,
        norm_gate: [0.0, 10.0],
        ..Default::default()
    });
    let out = run(&mut ungated, &d, &e, 40.0, 150.0, |x| x, truck);
    let max_ungated = errors_deg(&d, &out, 40.0)
        .iter()
        .fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(max_ungated > 5.0, "ungated max {max_ungated}°");
}

#[test]
fn steel_bridge_edges_are_gated_and_flagged() {
    let d = drive(100.0, &[(5.0, 0.0), (30.0, 12.0), (80.0, 0.0)]);
    let e = env();
    let h = e.enu_nt[0].hypot(e.enu_nt[1]);
    // From 80 to 86 s a static offset of 0.22 H (≈ 12° of heading at this azimuth, inside the norm
    // gate) with sharp (0.1 s) edges: its flat middle looks like a
    // genuine field to the magnetometer alone (the navigator's innovation gate has to catch it),
    // but entering and leaving are field changes the gyro does not confirm.
    let bridge = move |t: f64| {
        let ramp = ((t - 80.0) / 0.1).clamp(0.0, 1.0) * ((86.0 - t) / 0.1).clamp(0.0, 1.0);
        [0.1 * h * ramp, 0.2 * h * ramp, 0.0]
    };
    let mut p = MagProcessor::new(MagConfig::default());
    let before = {
        let mut q = MagProcessor::new(MagConfig::default());
        run(&mut q, &d, &e, 40.0, 150.0, |x| x, |_| [0.0; 3]);
        q.stats().rejected_field_rate
    };
    let out = run(&mut p, &d, &e, 40.0, 150.0, |x| x, bridge);
    assert!(
        p.stats().rejected_field_rate >= before + 20,
        "{:?}",
        p.stats()
    );
    // No measurement from the second after either edge.
    for (_, m) in &out {
        let t = m.t - T0;
        assert!(
            !(80.0..80.9).contains(&t) && !(86.0..86.9).contains(&t),
            "emitted at {t}"
        );
    }
}

#[test]
fn wrong_axis_signs_are_detected_and_fixed_by_the_mounting_setting() {
    let d = drive(0.0, &[(5.0, 0.0), (32.0, 12.0), (20.0, 0.0)]);
    let e = env();
    let mut p = MagProcessor::new(MagConfig::default());
    let out = run(
        &mut p,
        &d,
        &e,
        60.0,
        150.0,
        |h| [-h[0], h[1], h[2]],
        |_| [0.0; 3],
    );
    assert!(out.is_empty());
    let s = p.stats();
    assert!(
        matches!(s.axis_check, Some(AxisCheck::Mirrored { .. })),
        "{s:?}"
    );
    assert!(s.calibrations_rejected_axis >= 1 && s.rejected_axis_mismatch > 0);
    assert!(p.calibration().is_none());

    let cfg = MagConfig {
        mounting: MagMounting {
            flip_x: true,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut p = MagProcessor::new(cfg);
    let out = run(
        &mut p,
        &d,
        &e,
        60.0,
        150.0,
        |h| [-h[0], h[1], h[2]],
        |_| [0.0; 3],
    );
    assert!(matches!(
        p.stats().axis_check,
        Some(AxisCheck::Consistent { .. })
    ));
    assert!(!out.is_empty());
    assert!(errors_deg(&d, &out, 0.0).iter().all(|e| e.abs() < 3.0));
}

#[test]
fn loaded_calibration_works_without_learning() {
    let d = town_drive();
    let e = env();
    let mut learner = MagProcessor::new(MagConfig::default());
    run(&mut learner, &d, &e, 70.0, 200.0, |h| h, |_| [0.0; 3]);
    let json = serde_json::to_string_pretty(learner.calibration().unwrap()).unwrap();
    let cal: MagCalibration = serde_json::from_str(&json).unwrap();

    let mut p = MagProcessor::new(MagConfig {
        learn_online: false,
        ..Default::default()
    });
    p.set_calibration(cal);
    let out = run(&mut p, &d, &e, 0.0, 200.0, |h| h, |_| [0.0; 3]);
    // Emits from the first second on (after the DCT latency), no reference needed.
    assert!(out.first().unwrap().1.t - T0 < 3.0);
    let errs = errors_deg(&d, &out, 0.0);
    assert!(errs.iter().all(|e| e.abs() < 3.0));

    // A garbage calibration is refused and counted.
    let mut q = MagProcessor::new(MagConfig::default());
    q.set_calibration(MagCalibration {
        half_range: [f64::NAN, 1.0],
        ..Default::default()
    });
    assert!(q.calibration().is_none());
    assert_eq!(q.stats().calibrations_refused, 1);
}

#[test]
fn compass_heading_gets_declination_and_decimation() {
    let lat = LAT_DEG.to_radians();
    let lon = LON_DEG.to_radians();
    let year = decimal_year_from_unix(T0);
    let decl = declination_rad(lat, lon, 90.0, year).unwrap();
    let mut p = MagProcessor::new(MagConfig::default());
    let c = MagContext {
        lat_rad: lat,
        lon_rad: lon,
        height_m: 90.0,
        decimal_year: year,
        ..Default::default()
    };
    // Magnetic heading 5° at 10 Hz for 5 s: true = 5° + D ≈ −8° → wraps to ≈ 352°.
    let mut out = vec![];
    for i in 0..50 {
        if let Some(m) = p.push_compass(T0 + i as f64 * 0.1, 5f64.to_radians(), false, &c) {
            out.push(m);
        }
    }
    p.flush();
    while let Some(m) = p.pop_pending() {
        out.push(m);
    }
    assert_eq!(out.len(), 5);
    for m in &out {
        let want = (5f64.to_radians() + decl).rem_euclid(TAU);
        assert!((m.azimuth_rad - want).abs() < 1e-9);
        assert!(m.azimuth_rad > PI);
        assert!((m.sigma_rad.to_degrees() - 5.0).abs() < 0.5);
    }
    // A true heading is passed through (wrapped), and sharp turns are gated.
    let mut p = MagProcessor::new(MagConfig::default());
    let turning = MagContext {
        yaw_rate_rps: 1.0,
        ..c
    };
    assert!(p.push_compass(T0, -0.1, true, &turning).is_none());
    assert_eq!(p.stats().rejected_turn_rate, 1);
    p.push_compass(T0 + 1.0, -0.1, true, &c);
    p.flush();
    let m = p.pop_pending().unwrap();
    assert!((m.azimuth_rad - (TAU - 0.1)).abs() < 1e-12);
    assert!(p.push_compass(T0 + 2.0, f64::NAN, true, &c).is_none());
    assert_eq!(p.stats().rejected_nan, 1);
}

#[test]
fn gaps_and_bad_samples_are_counted_not_fatal() {
    let mut p = MagProcessor::new(MagConfig::default());
    let c = MagContext {
        decimal_year: 2026.5,
        ..Default::default()
    };
    assert!(p.push_raw(T0, [f64::NAN, 0.0, 0.0], &c).is_none());
    p.push_raw(T0 + 0.02, [1.0, 2.0, 3.0], &c);
    p.push_raw(T0 + 0.02, [1.0, 2.0, 3.0], &c);
    p.push_raw(T0 + 5.0, [1.0, 2.0, 3.0], &c);
    let s = p.stats();
    assert_eq!(s.samples, 4);
    assert_eq!(s.rejected_nan, 1);
    assert_eq!(s.rejected_time_order, 1);
    assert_eq!(s.window_resets, 1);
    // Flushing with nothing accumulated neither emits nor counts a dropped interval.
    p.flush();
    assert!(p.pop_pending().is_none());
    assert_eq!(p.stats().intervals_dropped, 0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    #[test]
    fn arbitrary_input_never_panics_and_outputs_are_well_formed(
        samples in proptest::collection::vec(
            (0.0f64..0.1, prop::array::uniform3(prop_oneof![
                -1e6f64..1e6, Just(f64::NAN), Just(f64::INFINITY), Just(0.0)]),
             -0.5f64..0.5, -2.0f64..2.0, prop::option::of(-10.0f64..10.0),
             -100.0f64..100.0, -200.0f64..200.0, 2000.0f64..2040.0),
            1..600),
    ) {
        let mut p = MagProcessor::new(MagConfig { cal_min_samples_per_bin: 1, ..Default::default() });
        let mut t = T0;
        for (dt, xyz, tilt, w, reference, lat, lon, year) in samples {
            t += dt;
            let c = MagContext {
                pitch_rad: tilt,
                roll_rad: -tilt,
                lat_rad: lat.to_radians(),
                lon_rad: lon.to_radians(),
                height_m: 0.0,
                decimal_year: year,
                yaw_rate_rps: w,
                reference_azimuth_rad: reference,
            };
            let outs = [p.push_raw(t, xyz, &c), p.push_compass(t, xyz[0], false, &c)];
            for m in outs.into_iter().flatten() {
                prop_assert!((0.0..TAU).contains(&m.azimuth_rad));
                prop_assert!(m.sigma_rad.is_finite() && m.sigma_rad > 0.0);
                prop_assert!(m.t.is_finite());
            }
        }
    }
}

#[test]
fn mounting_yaw_is_learned_when_enabled() {
    // Sensor yawed by 4° in its mount: rotate the horizontal sensor axes.
    fn yawed(h: [f64; 3]) -> [f64; 3] {
        let (s, c) = 4f64.to_radians().sin_cos();
        [c * h[0] - s * h[1], s * h[0] + c * h[1], h[2]]
    }
    let d = town_drive();
    let e = env();
    let mean_abs = |cfg: MagConfig| {
        let mut p = MagProcessor::new(cfg);
        let out = run(&mut p, &d, &e, 70.0, 200.0, yawed, |_| [0.0; 3]);
        let errs = errors_deg(&d, &out, 0.0);
        assert!(!errs.is_empty());
        errs.iter().map(|x| x.abs()).sum::<f64>() / errs.len() as f64
    };
    let plain = mean_abs(MagConfig::default());
    let learned = mean_abs(MagConfig {
        cal_learn_heading_offset: true,
        ..Default::default()
    });
    eprintln!("mean |error|: {plain:.2}° fixed mount, {learned:.2}° with learned offset");
    assert!(plain > 2.5, "{plain}");
    assert!(learned < 1.0, "{learned}");
}

#[test]
fn broadband_interference_is_gated() {
    let d = drive(100.0, &[(5.0, 0.0), (30.0, 12.0), (60.0, 0.0)]);
    let e = env();
    let h = e.enu_nt[0].hypot(e.enu_nt[1]);
    // 50-70 s: white interference, uniform ±0.5 H per sample (an LCG on the sample index).
    let noise = move |t: f64| {
        if (50.0..70.0).contains(&t) {
            let k = (t * FS).round() as u64;
            let r = |salt: u64| {
                let x = (k ^ salt)
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                (x >> 33) as f64 / (1u64 << 31) as f64 - 0.5
            };
            [h * r(1), h * r(2), 0.0]
        } else {
            [0.0; 3]
        }
    };
    // With every gate, and with the noise gate alone (field-rate gate disabled).
    let only_noise_gate = MagConfig {
        max_heading_rate_mismatch_dps: 1e9,
        max_norm_rate_per_s: 1e9,
        ..Default::default()
    };
    for (cfg, noise_gate_alone) in [(MagConfig::default(), false), (only_noise_gate, true)] {
        let mut p = MagProcessor::new(cfg);
        let out = run(&mut p, &d, &e, 40.0, 150.0, |x| x, noise);
        let s = p.stats();
        if noise_gate_alone {
            assert!(s.rejected_noise > 800, "{s:?}");
        } else {
            assert!(s.rejected_noise + s.rejected_field_rate > 800, "{s:?}");
        }
        for (_, m) in &out {
            assert!(
                !(50.8..69.5).contains(&(m.t - T0)),
                "emitted at {}",
                m.t - T0
            );
        }
        // Emission resumes afterwards.
        assert!(out.iter().any(|(_, m)| m.t - T0 > 72.0));
    }
}

#[test]
fn relative_timestamps_use_the_date_override_or_a_clamped_date() {
    let lat = LAT_DEG.to_radians();
    let lon = LON_DEG.to_radians();
    // A candump without -L: t counts from 0, i.e. "1970".
    let c = MagContext {
        lat_rad: lat,
        lon_rad: lon,
        decimal_year: decimal_year_from_unix(12.0),
        ..Default::default()
    };
    let mut p = MagProcessor::new(MagConfig {
        decimal_year_override: Some(2026.5),
        ..Default::default()
    });
    p.push_compass(12.0, 0.0, false, &c);
    p.flush();
    let m = p.pop_pending().unwrap();
    let d2026 = declination_rad(lat, lon, 0.0, 2026.5).unwrap();
    assert!((wrap_pi(m.azimuth_rad - d2026)).abs() < 1e-9);
    assert_eq!(p.stats().declination_clamped, 0);

    let mut p = MagProcessor::new(MagConfig::default());
    p.push_compass(12.0, 0.0, false, &c);
    p.flush();
    let m = p.pop_pending().unwrap();
    let d2020 = declination_rad(lat, lon, 0.0, 2020.0).unwrap();
    assert!((wrap_pi(m.azimuth_rad - d2020)).abs() < 1e-9);
    assert_eq!(p.stats().declination_clamped, 1);
    // σ: compass 5° ⊕ WMM σ_D ⊕ the capped clamping inflation (2°).
    assert!(m.sigma_rad.to_degrees() > 5.3 && m.sigma_rad.to_degrees() < 5.8);

    let mut strict = MagProcessor::new(MagConfig {
        clamp_wmm_date: false,
        ..Default::default()
    });
    assert!(strict.push_compass(12.0, 0.0, false, &c).is_none());
    strict.flush();
    assert!(strict.pop_pending().is_none());
    assert_eq!(strict.stats().rejected_no_declination, 1);
}
