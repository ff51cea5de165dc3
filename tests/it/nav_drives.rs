//! Navigator on simulated drives (`canav::nav::testgen`): the real-car target (30 s outage
//! after 25 s of GNSS), bias and odometer-scale convergence, GNSS latency handling, covariance
//! health over an hour, standstill start, determinism, garbage input, and Mag/RISS/GNSS versus
//! RISS/GNSS through 60 s and 10 min outages.

use canav::gnss::{FixMode, GnssFix};
use canav::nav::earth::{horizontal_distance_m, Geodetic};
use canav::nav::ekf::ErrorModel;
use canav::nav::testgen::{generate, seg, Drive, Segment, SensorSpec};
use canav::nav::{Event, Measurement, NavConfig, NavMode, Navigator, Solution, SystemKind};

struct RunResult {
    sols: Vec<Solution>,
    /// (rmse, max) of the 2D error inside each outage.
    outages: Vec<(f64, f64)>,
    /// RMSE and max while GNSS is present (mode gnss, after the first 10 s).
    gnss_rmse: f64,
    gnss_max: f64,
    nav: Navigator,
}

fn in_outage(t: f64, t0: f64, outages: &[(f64, f64)]) -> Option<usize> {
    outages
        .iter()
        .position(|&(s, d)| t >= t0 + s && t < t0 + s + d)
}

/// Replays a drive, dropping GNSS fixes whose epoch falls in an outage (as `canav replay
/// --outage` does), and optionally feeding the simulated magnetic azimuth.
fn run_with(
    drive: &Drive,
    mut nav: Navigator,
    outages: &[(f64, f64)],
    mut probe: impl FnMut(&Navigator, f64),
) -> RunResult {
    let use_mag = nav.config().uses_mag();
    let mut sols = Vec::new();
    let mut mi = 0;
    for ev in &drive.events {
        if use_mag {
            while mi < drive.mag.len() && drive.mag[mi].0 <= ev.t {
                let (t, a, s) = drive.mag[mi];
                nav.push_azimuth(t, a, s);
                mi += 1;
            }
        }
        if let Measurement::Gnss(f) = &ev.m {
            if in_outage(f.t_unix, drive.t0, outages).is_some() {
                continue;
            }
        }
        nav.push(ev, &mut sols);
        probe(&nav, ev.t);
    }
    let mut acc = vec![(0.0, 0.0, 0usize); outages.len()];
    let (mut g_sum, mut g_max, mut g_n) = (0.0, 0.0f64, 0usize);
    for s in &sols {
        let Some(tr) = drive.truth_at(s.t) else {
            continue;
        };
        let p = Geodetic::from_deg(s.lat_deg, s.lon_deg, s.height_m);
        let e = horizontal_distance_m(&tr.pos, &p);
        match in_outage(s.t, drive.t0, outages) {
            Some(i) => {
                acc[i].0 += e * e;
                acc[i].1 = f64::max(acc[i].1, e);
                acc[i].2 += 1;
            }
            None if s.mode == NavMode::Gnss && s.t > drive.t0 + 10.0 => {
                g_sum += e * e;
                g_max = g_max.max(e);
                g_n += 1;
            }
            None => {}
        }
    }
    RunResult {
        outages: acc
            .iter()
            .map(|&(s, m, n)| ((s / n.max(1) as f64).sqrt(), m))
            .collect(),
        gnss_rmse: (g_sum / g_n.max(1) as f64).sqrt(),
        gnss_max: g_max,
        sols,
        nav,
    }
}

fn run(drive: &Drive, cfg: NavConfig, outages: &[(f64, f64)]) -> RunResult {
    run_with(drive, Navigator::new(cfg), outages, |_, _| {})
}

fn start() -> Geodetic {
    Geodetic::from_deg(44.2312, -76.4860, 95.0)
}

const T0: f64 = 1_786_000_000.0;

/// Highway at 8–20 m/s with gentle curves and speed changes.
fn highway(variant: u64) -> Vec<Segment> {
    let s = if variant.is_multiple_of(2) { 1.0 } else { -1.0 };
    vec![
        seg(20.0, 0.0, 0.0),
        seg(10.0, 0.5, 0.3 * s),
        seg(30.0, 0.0, 1.0 * s),
        seg(20.0, -0.2, 0.0),
        seg(15.0, -0.6, -1.5 * s),
        seg(40.0, 0.0, 0.0),
        seg(20.0, 0.4, 2.0 * s),
        seg(30.0, 0.0, -s),
        seg(25.0, -0.3, 0.0),
        seg(40.0, 0.2, 0.5 * s),
    ]
}

#[test]
fn highway_30s_outage_after_25s_of_gnss_meets_real_car_target() {
    let mut sp = SensorSpec::esc_car();
    // The brief's ESC characteristics: bias and quantization, no yaw-rate scale error. (With
    // an unknown 1 % scale error a cold start cannot learn it before the first curve; seed 4
    // then reaches 2.3 m. The learned scale persists through `NavState` for warm starts.)
    for seed in 1..=4u64 {
        // Fixes delivered 0.1 s late (a live receiver) or at their epoch (as `canav replay`
        // orders them).
        sp.gnss_latency_s = if seed % 2 == 0 { 0.1 } else { 0.0 };
        let d = generate(
            seed,
            T0,
            start(),
            0.3 * seed as f64,
            15.0,
            &highway(seed),
            &sp,
        );
        // The outage starts 25 s after the first fix (cold start: no learned bias or scale),
        // and a second one later in the drive.
        let r = run(&d, NavConfig::default(), &[(25.0, 30.0), (150.0, 30.0)]);
        eprintln!(
            "seed {seed}: outage1 rmse/max {:.2}/{:.2} m, outage2 {:.2}/{:.2} m, gnss rmse {:.2} max {:.2} m",
            r.outages[0].0, r.outages[0].1, r.outages[1].0, r.outages[1].1, r.gnss_rmse, r.gnss_max
        );
        assert!(
            r.outages[0].1 <= 2.0,
            "seed {seed}: outage 1 max {}",
            r.outages[0].1
        );
        assert!(
            r.outages[1].1 <= 2.0,
            "seed {seed}: outage 2 max {}",
            r.outages[1].1
        );
        assert!(r.gnss_rmse <= 1.0, "seed {seed}: gnss rmse {}", r.gnss_rmse);
        assert_eq!(r.nav.stats().gnss.rejected_gate, 0);
    }
}

#[test]
fn gyro_bias_and_odometer_scale_converge() {
    let mut sp = SensorSpec::esc_car();
    sp.yaw_scale_error = 0.02;
    let d = generate(7, T0, start(), 1.0, 15.0, &highway(0), &sp);
    let mut bias_err_at_60 = f64::NAN;
    let r = run_with(&d, Navigator::new(NavConfig::default()), &[], |nav, t| {
        if bias_err_at_60.is_nan() && t >= T0 + 60.0 {
            bias_err_at_60 = nav.corrections().gyro_bias_rps - sp.yaw_bias_rps;
        }
    });
    let c = r.nav.corrections();
    let bias_err = (c.gyro_bias_rps - sp.yaw_bias_rps).to_degrees();
    // Wheel speeds read 1 % high, so the learned scale must be 1/1.01.
    let scale_err = c.odo_scale * (1.0 + sp.wheel_scale_error) - 1.0;
    eprintln!(
        "bias error {:.4} °/s at 60 s, {bias_err:.4} °/s at end (true 0.3 °/s); scale error {:.5}",
        bias_err_at_60.to_degrees(),
        scale_err
    );
    assert!(bias_err_at_60.to_degrees().abs() < 0.02);
    assert!(bias_err.abs() < 0.01);
    assert!(scale_err.abs() < 1e-3);
    // The yaw-rate reads 2 % high; turns make its scale observable.
    let gyro_scale_err = c.gyro_scale * (1.0 + sp.yaw_scale_error) - 1.0;
    eprintln!("gyro scale error {gyro_scale_err:.4}");
    assert!(gyro_scale_err.abs() < 3e-3);

    // The thesis's 9-state model also converges to the bias (no scale state).
    let r9 = run(&d, NavConfig::thesis_literal(SystemKind::RissGnss), &[]);
    let bias_err9 = (r9.nav.corrections().gyro_bias_rps - sp.yaw_bias_rps).to_degrees();
    eprintln!("thesis9 bias error {bias_err9:.4} °/s");
    // Its δA reaches velocity only through a_od and the derivative terms (and the δv reset
    // discards part of that), so it converges more loosely than the extended model.
    assert!(bias_err9.abs() < 0.03, "thesis9 bias error {bias_err9}");
}

#[test]
fn gnss_latency_is_compensated() {
    // Fixes arrive 0.1 s after their epoch; comparing them with the state at arrival instead
    // of at the epoch costs ~2 m at 20 m/s.
    let sp = SensorSpec::esc_car();
    let d = generate(3, T0, start(), 0.5, 15.0, &highway(0), &sp);
    let good = run(&d, NavConfig::default(), &[(150.0, 30.0)]);
    let mut naive_cfg = NavConfig::default();
    naive_cfg.gnss.max_clock_skew_s = 0.0; // treat every fix as belonging to its arrival time
    naive_cfg.gnss.latency_s = 0.0;
    let naive = run(&d, naive_cfg, &[(150.0, 30.0)]);
    eprintln!(
        "latency-aware gnss rmse {:.2} m, outage max {:.2}; naive {:.2} m, {:.2}",
        good.gnss_rmse, good.outages[0].1, naive.gnss_rmse, naive.outages[0].1
    );
    assert!(good.gnss_rmse < 0.7 * naive.gnss_rmse);
}

#[test]
fn covariance_stays_symmetric_positive_definite_over_an_hour() {
    let mut sp = SensorSpec::esc_car();
    sp.yaw_bias_rw_rps_per_sqrt_s = 0.0005f64.to_radians();
    let mut segs = Vec::new();
    for i in 0..60 {
        let s = if i % 2 == 0 { 1.0 } else { -1.0 };
        segs.extend([
            seg(15.0, 0.3 * s, 0.0),
            seg(20.0, 0.0, 3.0 * s),
            seg(10.0, -0.5 * s.max(0.0), 0.0),
            seg(15.0, 0.0, -2.0 * s),
        ]);
    }
    let d = generate(11, T0, start(), 0.2, 12.0, &segs, &sp);
    let outages: Vec<(f64, f64)> = (1..6).map(|k| (k as f64 * 600.0, 60.0)).collect();
    for model in [ErrorModel::Extended, ErrorModel::Thesis9] {
        let cfg = NavConfig {
            model,
            ..NavConfig::default()
        };
        let mut next = T0 + 5.0;
        let mut checks = 0;
        let mut min_eig = f64::INFINITY;
        let r = run_with(&d, Navigator::new(cfg), &outages, |nav, t| {
            if t >= next && nav.state().is_some() {
                next += 10.0;
                let p = nav.ekf().covariance();
                assert_eq!(p, p.transpose(), "P not symmetric at {t}");
                let e = nav.ekf().min_eigenvalue();
                assert!(e > 0.0, "P not positive definite at {t}: {e}");
                min_eig = min_eig.min(e);
                checks += 1;
            }
        });
        assert!(checks >= 350, "{checks}");
        assert!(r.nav.stats().solutions >= 35_000);
        eprintln!("{model:?}: {checks} checks, min eigenvalue {min_eig:e}");
    }
}

#[test]
fn standstill_start_learns_bias_then_initializes_when_moving() {
    let sp = SensorSpec::esc_car();
    let segs = [
        seg(30.0, 0.0, 0.0),
        seg(10.0, 1.5, 0.0),
        seg(60.0, 0.0, 1.0),
    ];
    let d = generate(5, T0, start(), 2.0, 0.0, &segs, &sp);
    let mut bias_at_init = None;
    let r = run_with(&d, Navigator::new(NavConfig::default()), &[], |nav, _| {
        if bias_at_init.is_none() && nav.state().is_some() {
            bias_at_init = Some(nav.corrections().gyro_bias_rps);
        }
    });
    let t_init = r.nav.stats().initialized_at.expect("initialized");
    // Moving faster than 2 m/s happens 30 + 2/1.5 s after the start.
    assert!(
        (T0 + 31.3..T0 + 32.5).contains(&t_init),
        "init at {}",
        t_init - T0
    );
    let b0 = bias_at_init.expect("bias");
    eprintln!("standstill bias {:.4} °/s (true 0.3)", b0.to_degrees());
    // Quantized at 0.25 °/s with 0.1 °/s noise: the mean is good to a few hundredths.
    assert!((b0 - sp.yaw_bias_rps).abs().to_degrees() < 0.03);
    assert!(r
        .sols
        .iter()
        .take_while(|s| s.t < T0 + 31.0)
        .all(|s| s.mode == NavMode::Init));
    assert!(r.sols.iter().any(|s| s.mode == NavMode::Gnss));
}

#[test]
fn output_is_deterministic_on_fixed_epochs() {
    let sp = SensorSpec::esc_car();
    let segs = [seg(40.0, 0.0, 2.0), seg(20.0, 0.0, 0.0)];
    let d = generate(9, T0 + 0.037, start(), 0.0, 10.0, &segs, &sp);
    let a = run(&d, NavConfig::default(), &[(30.0, 10.0)]);
    let b = run(&d, NavConfig::default(), &[(30.0, 10.0)]);
    assert_eq!(a.sols, b.sols);
    for w in a.sols.windows(2) {
        assert!((w[1].t - w[0].t - 0.1).abs() < 1e-6);
    }
    for s in &a.sols {
        assert!((s.t * 10.0 - (s.t * 10.0).round()).abs() < 1e-4, "{}", s.t);
    }
    assert!(a.sols.iter().any(|s| s.mode == NavMode::DeadReckoning));
    let dr: Vec<_> = a
        .sols
        .iter()
        .filter(|s| s.mode == NavMode::DeadReckoning)
        .collect();
    // Covariance grows through the outage.
    assert!(dr.last().map(|s| s.h_std_m) > dr.first().map(|s| s.h_std_m));
}

#[test]
fn garbage_inputs_are_counted_not_fatal() {
    let sp = SensorSpec::esc_car();
    let segs = [seg(30.0, 0.0, 1.0)];
    let d = generate(2, T0, start(), 0.0, 10.0, &segs, &sp);
    let mut nav = Navigator::new(NavConfig::default());
    let mut out = Vec::new();
    let bad_fix = GnssFix {
        t_unix: T0 + 10.0,
        lat_deg: f64::NAN,
        lon_deg: 500.0,
        alt_msl_m: None,
        alt_hae_m: None,
        geoid_sep_m: None,
        mode: FixMode::Fix3d,
        quality: 1,
        sats: Some(8),
        hdop: Some(1.0),
        speed_mps: Some(f64::INFINITY),
        course_deg: Some(f64::NAN),
        heading_deg: None,
        sigma_lat_m: None,
        sigma_lon_m: None,
        sigma_alt_m: None,
    };
    for (i, ev) in d.events.iter().enumerate() {
        nav.push(ev, &mut out);
        if i % 500 == 250 {
            for m in [
                Measurement::YawRate(f64::NAN),
                Measurement::AccelLon(f64::INFINITY),
                Measurement::WheelSpeeds([Some(f64::NAN), Some(1e9), None, None]),
                Measurement::VehicleSpeed(-f64::NAN),
                Measurement::gnss(bad_fix.clone()),
            ] {
                nav.push(&Event { t: ev.t, m }, &mut out);
            }
            // Out of order and non-finite times.
            nav.push(
                &Event {
                    t: ev.t - 5.0,
                    m: Measurement::YawRate(0.0),
                },
                &mut out,
            );
            nav.push(
                &Event {
                    t: f64::NAN,
                    m: Measurement::YawRate(0.0),
                },
                &mut out,
            );
        }
    }
    let st = nav.stats();
    assert!(st.invalid_yaw_rate > 0 && st.invalid_accel > 0 && st.invalid_speed > 0);
    assert!(st.gnss.rejected_invalid > 0 && st.out_of_order > 0);
    assert!(out
        .iter()
        .all(|s| s.lat_deg.is_finite() && s.h_std_m.is_finite()));
    assert!(out.iter().any(|s| s.mode == NavMode::Gnss));
}

/// Urban drive: turns every few seconds at 5–12 m/s, stops, a gyro whose bias also drifts.
fn urban() -> Vec<Segment> {
    let mut v = vec![seg(20.0, 0.4, 0.0)];
    for i in 0..40 {
        let s = if i % 3 == 0 { -1.0 } else { 1.0 };
        v.extend([
            seg(12.0, 0.0, 0.0),
            seg(6.0, -0.8, 0.0),
            seg(9.0, 0.0, 10.0 * s),
            seg(6.0, 0.8, 0.0),
            seg(15.0, 0.0, -1.5 * s),
        ]);
    }
    v
}

/// Runs RISS/GNSS and Mag/RISS/GNSS (both error models) through 4 × 60 s and one 10 min outage
/// and returns the markdown rows plus, per model, whether Mag/RISS/GNSS won (avg 60 s RMSE,
/// 10 min RMSE, 10 min max).
/// Per model: Mag/RISS/GNSS better in (avg 60 s RMSE, 10 min RMSE, 10 min max).
type Verdict = (ErrorModel, bool, bool, bool);

fn compare_mag(label: &str, sp: &SensorSpec) -> (Vec<String>, Vec<Verdict>) {
    let d = generate(21, T0, start(), 0.8, 0.0, &urban(), sp);
    let outages = [
        (120.0, 60.0),
        (300.0, 60.0),
        (480.0, 60.0),
        (660.0, 60.0),
        (900.0, 600.0),
    ];
    let mut table = Vec::new();
    let mut verdicts = Vec::new();
    for model in [ErrorModel::Extended, ErrorModel::Thesis9] {
        let base = match model {
            ErrorModel::Extended => NavConfig::default(),
            ErrorModel::Thesis9 => NavConfig::thesis_literal(SystemKind::RissGnss),
        };
        let riss = run(
            &d,
            NavConfig {
                system: SystemKind::RissGnss,
                ..base.clone()
            },
            &outages,
        );
        let mag = run(
            &d,
            NavConfig {
                system: SystemKind::MagRissGnss,
                ..base
            },
            &outages,
        );
        assert!(mag.nav.stats().mag.accepted > 500);
        assert_eq!(riss.nav.stats().mag.accepted, 0);
        for (i, &(s, dur)) in outages.iter().enumerate() {
            table.push(format!(
                "| {label} | {model:?} | {} | {:.0} s @ {:.0} s | {:.2} | {:.2} | {:.2} | {:.2} |",
                i + 1,
                dur,
                s,
                riss.outages[i].0,
                riss.outages[i].1,
                mag.outages[i].0,
                mag.outages[i].1
            ));
        }
        let avg = |r: &RunResult, k: usize| {
            r.outages[..4]
                .iter()
                .map(|o| if k == 0 { o.0 } else { o.1 })
                .sum::<f64>()
                / 4.0
        };
        table.push(format!(
            "| {label} | {model:?} | avg of 1-4 | 60 s | {:.2} | {:.2} | {:.2} | {:.2} |",
            avg(&riss, 0),
            avg(&riss, 1),
            avg(&mag, 0),
            avg(&mag, 1)
        ));
        verdicts.push((
            model,
            avg(&mag, 0) < avg(&riss, 0),
            mag.outages[4].0 < riss.outages[4].0,
            mag.outages[4].1 < riss.outages[4].1,
        ));
    }
    eprintln!("| gyro | model | outage | duration @ start | RISS/GNSS RMSE | RISS/GNSS max | Mag/RISS/GNSS RMSE | Mag/RISS/GNSS max |");
    for l in &table {
        eprintln!("{l}");
    }
    (table, verdicts)
}

#[test]
fn mag_riss_gnss_beats_riss_gnss_in_60s_and_10min_outages_with_mems_gyro() {
    // The thesis's setting: a MEMS gyro whose bias wanders (0.01 °/s/√s random walk), so the
    // bias learned before an outage goes stale within it; magnetic azimuth 3 ° white + 1 ° slow.
    let mut sp = SensorSpec::esc_car();
    sp.yaw_bias_rw_rps_per_sqrt_s = 0.01f64.to_radians();
    let (_, verdicts) = compare_mag("MEMS", &sp);
    for (model, avg60, rmse10, max10) in verdicts {
        assert!(avg60, "{model:?} 60 s rmse");
        assert!(rmse10, "{model:?} 10 min rmse");
        assert!(max10, "{model:?} 10 min max");
    }
}

#[test]
fn mag_riss_gnss_bounds_10min_outage_with_esc_gyro() {
    // A production ESC yaw-rate sensor with a slowly drifting bias: its learned bias keeps
    // 60 s outages near a metre, where a 3 ° magnetic azimuth cannot help (it adds a few
    // decimetres); over 10 min the bias drift dominates and the magnetometer wins.
    let mut sp = SensorSpec::esc_car();
    sp.yaw_bias_rw_rps_per_sqrt_s = 0.002f64.to_radians();
    let (_, verdicts) = compare_mag("ESC", &sp);
    for (model, _avg60, rmse10, max10) in verdicts {
        assert!(rmse10, "{model:?} 10 min rmse");
        assert!(max10, "{model:?} 10 min max");
    }
}

#[test]
fn persistent_state_roundtrips_and_seeds_the_next_run() {
    let sp = SensorSpec::esc_car();
    let first = generate(31, T0, start(), 0.4, 15.0, &highway(0), &sp);
    let r = run(&first, NavConfig::default(), &[]);
    let st = r.nav.persistent_state();
    let json = serde_json::to_string(&st).expect("serialize");
    let back: canav::nav::NavState = serde_json::from_str(&json).expect("deserialize");
    // serde_json's default float parsing may differ in the last ulp.
    let close = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => (a - b).abs() <= 1e-12 * a.abs().max(1e-300),
        (None, None) => true,
        _ => false,
    };
    assert!(close(back.gyro_bias_rps, st.gyro_bias_rps));
    assert!(close(back.gyro_bias_sigma_rps, st.gyro_bias_sigma_rps));
    assert!(close(back.odo_scale, st.odo_scale));
    assert!(close(back.odo_scale_sigma, st.odo_scale_sigma));
    let b = back.gyro_bias_rps.expect("bias");
    let k = back.odo_scale.expect("scale");
    assert!((b - sp.yaw_bias_rps).abs() < 0.01f64.to_radians());
    assert!((k * (1.0 + sp.wheel_scale_error) - 1.0).abs() < 1e-3);

    // Next drive starts with the learned bias and scale instead of zero and one.
    let second = generate(32, T0 + 5000.0, start(), 2.0, 18.0, &highway(1), &sp);
    let mut nav = Navigator::new(NavConfig::default());
    nav.restore(back);
    let mut at_init = None;
    let r2 = run_with(&second, nav, &[(25.0, 30.0)], |nav, _| {
        if at_init.is_none() && nav.state().is_some() {
            at_init = Some(*nav.corrections());
        }
    });
    let c = at_init.expect("initialized");
    assert_eq!(c.gyro_bias_rps, b);
    assert_eq!(c.odo_scale, k);
    eprintln!(
        "warm start: outage rmse/max {:.2}/{:.2} m",
        r2.outages[0].0, r2.outages[0].1
    );
    assert!(r2.outages[0].1 <= 2.0);
}

#[test]
fn time_jump_restarts_with_learned_errors() {
    // Two logs concatenated: the second starts 1000 s *before* the first one's time base.
    let sp = SensorSpec::esc_car();
    let a = generate(41, T0, start(), 0.2, 15.0, &highway(0)[..4], &sp);
    let b = generate(42, T0 - 1000.0, start(), 1.2, 12.0, &highway(1)[..3], &sp);
    let mut nav = Navigator::new(NavConfig::default());
    let mut out = Vec::new();
    for ev in &a.events {
        nav.push(ev, &mut out);
    }
    let learned = *nav.corrections();
    let n_a = out.len();
    let mut at_init = None;
    for ev in &b.events {
        nav.push(ev, &mut out);
        if at_init.is_none() && nav.state().is_some() {
            at_init = Some(*nav.corrections());
        }
    }
    let st = nav.stats();
    assert_eq!(st.time_restarts, 1);
    assert_eq!(st.out_of_order, 0);
    assert!(st.initialized_at.is_some_and(|t| t < T0 - 900.0));
    assert_eq!(
        at_init.map(|c| c.gyro_bias_rps),
        Some(learned.gyro_bias_rps)
    );
    let second = &out[n_a..];
    assert!(second.iter().any(|s| s.mode == NavMode::Gnss));
    // The second log's solutions track its own truth.
    let worst = second
        .iter()
        .filter(|s| s.mode == NavMode::Gnss)
        .filter_map(|s| {
            let tr = b.truth_at(s.t)?;
            Some(horizontal_distance_m(
                &tr.pos,
                &Geodetic::from_deg(s.lat_deg, s.lon_deg, s.height_m),
            ))
        })
        .fold(0.0, f64::max);
    assert!(worst < 3.0, "{worst}");
}

/// A silent bus (every input missing for 3.5 s, GNSS too) leaves a hole in the output: no
/// solution inside the gap, none interpolated towards the state after it and then sent in one
/// burst, and the 10 Hz grid resumes with its first epoch after the gap. The expectations are
/// computed from the event list and the grid alone.
#[test]
fn a_silent_bus_leaves_a_hole_in_the_output_not_a_burst() {
    let sp = SensorSpec::esc_car();
    let segs = [seg(40.0, 0.0, 1.0), seg(20.0, 0.0, 0.0)];
    let d = generate(17, T0, start(), 0.3, 12.0, &segs, &sp);
    let (g0, g1) = (T0 + 35.0, T0 + 38.5);
    let events: Vec<&Event> = d
        .events
        .iter()
        .filter(|e| !(g0..g1).contains(&e.t))
        .collect();
    let yaw_t = |e: &&&Event| matches!(e.m, Measurement::YawRate(_));
    let t_a = events
        .iter()
        .filter(yaw_t)
        .map(|e| e.t)
        .filter(|&t| t < g0)
        .fold(f64::MIN, f64::max);
    let t_b = events
        .iter()
        .filter(yaw_t)
        .map(|e| e.t)
        .find(|&t| t >= g1)
        .unwrap();
    let mut nav = Navigator::new(NavConfig::default());
    let (mut sols, mut out, mut most_at_once) = (Vec::new(), Vec::new(), 0);
    for ev in &events {
        out.clear();
        nav.push(ev, &mut out);
        most_at_once = most_at_once.max(out.len());
        sols.extend(out.iter().cloned());
    }
    assert!(sols.iter().any(|s| s.t < t_a) && sols.iter().any(|s| s.t > t_b));
    assert!(
        sols.iter().all(|s| !(s.t > t_a && s.t < t_b)),
        "a solution inside the gap ({t_a}, {t_b})"
    );
    assert!(most_at_once <= 1, "{most_at_once} solutions from one event");
    // The grid's epochs strictly inside the gap, counted on the grid itself.
    let inside = ((t_a * 10.0).floor() as i64 + 1..=(t_b * 10.0).ceil() as i64 - 1)
        .filter(|k| (*k as f64) / 10.0 > t_a && (*k as f64) / 10.0 < t_b)
        .count() as u64;
    assert!(inside >= 34, "{inside}");
    assert_eq!(nav.stats().solutions_skipped_in_gaps, inside);
    let first_after = sols.iter().find(|s| s.t >= t_b).unwrap();
    assert!(
        (first_after.t - (t_b * 10.0).ceil() / 10.0).abs() < 1e-6,
        "resumed at {} after the gap's end {t_b}",
        first_after.t
    );
    // Everywhere else the output is the unbroken 10 Hz grid.
    let holes = sols
        .windows(2)
        .filter(|w| w[1].t - w[0].t > 0.1 + 1e-6)
        .count();
    assert_eq!(holes, 1);
}
