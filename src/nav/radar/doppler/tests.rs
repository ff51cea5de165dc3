//! Stationary-world fit on synthesized radar cycles: the truth is generated from the exact
//! kinematics of each object (stationary, moving with its own velocity, or a ghost with an
//! arbitrary Doppler), independently of the fit's linear model.

use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Host at the origin heading +x (forward), left +y; radar at (xs, ys) in the body frame.
/// Returns the reported (range, right, range rate) of an object at world position `p` with
/// world velocity `u`, for a host moving at `v` along x with yaw rate `w`.
fn observe(p: [f64; 2], u: [f64; 2], v: f64, w: f64, xs: f64, ys: f64) -> (f64, f64, f64) {
    let rel = [p[0] - xs, p[1] - ys];
    // Velocity of the object relative to the radar, in the rotating body frame.
    let vs = [v - w * ys, w * xs];
    let vr = [u[0] - vs[0] + w * rel[1], u[1] - vs[1] - w * rel[0]];
    let r = rel[0].hypot(rel[1]);
    let rr = (rel[0] * vr[0] + rel[1] * vr[1]) / r;
    (rel[0], -rel[1], rr)
}

struct Cycle {
    targets: Vec<RadarTarget>,
    /// Truth: stationary object.
    stationary: Vec<bool>,
}

/// One cycle: `n` objects, 30 % moving, 10 % ghosts, the rest stationary, in a field of view
/// of ±`fov_deg`, relative-speed noise `noise` m/s.
fn cycle(rng: &mut ChaCha8Rng, n: usize, v: f64, w: f64, fov_deg: f64, noise: f64) -> Cycle {
    let (xs, ys) = (3.6, -0.3);
    let nz = Normal::new(0.0, noise).expect("sigma");
    let mut targets = Vec::new();
    let mut stationary = Vec::new();
    for i in 0..n {
        let r = rng.gen_range(5.0..95.0);
        let th = rng.gen_range(-fov_deg..fov_deg).to_radians();
        let p = [xs + r * th.cos(), ys + r * th.sin()];
        let kind = i * 10 / n; // 0..5 stationary(6), 6..8 moving(3), 9 ghost(1)
        let (rr, st) = if kind < 6 {
            (observe(p, [0.0, 0.0], v, w, xs, ys).2, true)
        } else if kind < 9 {
            // Traffic: same direction or oncoming, 5..35 m/s, slight heading spread.
            let speed = rng.gen_range(5.0..35.0) * if rng.gen_bool(0.7) { 1.0 } else { -1.0 };
            let h: f64 = rng.gen_range(-0.1..0.1);
            (
                observe(p, [speed * h.cos(), speed * h.sin()], v, w, xs, ys).2,
                false,
            )
        } else {
            (rng.gen_range(-40.0..40.0), false)
        };
        let rel = p;
        let _ = rel;
        let (range_m, right_m) = (p[0] - xs, -(p[1] - ys));
        targets.push(RadarTarget {
            id: i as u16,
            range_m,
            lateral_m: right_m,
            rel_speed_mps: Some(rr + nz.sample(rng)),
            valid: true,
            score: None,
        });
        stationary.push(st);
    }
    Cycle {
        targets,
        stationary,
    }
}

fn geo() -> Geometry {
    Geometry {
        x_fwd_m: 3.6,
        y_left_m: -0.3,
        yaw_left_rad: 0.0,
        kind: RelSpeedKind::RangeRate,
    }
}

#[test]
fn observe_matches_the_closed_form_for_stationary_objects() {
    // The closed form of the module doc: ṙ = −(v − ω y_s) cos θ − ω x_s sin θ.
    let (v, w, xs, ys) = (15.0, 0.1, 3.6, -0.3);
    let p = [40.0, 8.0];
    let (l, right, rr) = observe(p, [0.0, 0.0], v, w, xs, ys);
    let th = (-right).atan2(l);
    let want = -(v - w * ys) * th.cos() - w * xs * th.sin();
    assert!((rr - want).abs() < 1e-12, "{rr} vs {want}");
    let (a, b) = geo().coefficients(l, right);
    assert!((a * v + b * w - want).abs() < 1e-12);
}

#[test]
fn moving_targets_and_ghosts_removed_speed_and_yaw_recovered() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    // Relative-speed noise twice the quantization noise of a 0.025 m/s signal (0.007 m/s).
    let noise = 0.015;
    let cfg = DopplerConfig {
        max_yaw_sigma_rps: 1f64.to_radians(),
        rel_speed_sigma_mps: noise,
        ..DopplerConfig::default()
    };
    let (mut max_dv, mut max_dw, mut n_yaw) = (0.0f64, 0.0f64, 0);
    let (mut missed_stationary, mut kept_moving, mut moving_total) = (0, 0, 0);
    for k in 0..200 {
        let v = rng.gen_range(5.0..30.0);
        let w = rng.gen_range(-10.0f64..10.0).to_radians();
        // A wide-angle radar with 60 detections: the bearing spread makes ω observable.
        let c = cycle(&mut rng, 60, v, w, 70.0, noise);
        // The gyro reads 0.5°/s off and the odometer 2 % off (inside the 3 % + 0.3 m/s
        // hypothesis gate): the fit does not follow them.
        let fit = fit_cycle(
            &c.targets,
            &geo(),
            1.0,
            w + 0.5f64.to_radians(),
            v * 1.02,
            &cfg,
        )
        .unwrap_or_else(|| panic!("cycle {k}: no fit"));
        max_dv = max_dv.max((fit.v_mps - v).abs());
        if let Some((w_fit, var)) = fit.yaw {
            n_yaw += 1;
            max_dw = max_dw.max((w_fit - w).abs());
            assert!(var.sqrt() < 0.3f64.to_radians());
        }
        for (i, st) in c.stationary.iter().enumerate() {
            let tg = &c.targets[i];
            let (a, b) = geo().coefficients(tg.range_m, tg.lateral_m);
            let pred = a * v + b * w;
            // Within the inlier threshold (0.35 m/s) plus margin of the truth: no method could
            // tell these from the roadside.
            let indistinguishable = (tg.rel_speed_mps.unwrap_or(0.0) - pred).abs() < 0.45;
            if *st && !fit.stationary[i] {
                missed_stationary += 1;
            }
            if !*st && !indistinguishable {
                moving_total += 1;
                if fit.stationary[i] {
                    kept_moving += 1;
                }
            }
        }
    }
    // The speed fit fixes ω at the gyro's value: 0.5°/s × b (≤ 3.6 m) ≈ 0.03 m/s at most.
    assert!(max_dv < 0.05, "max speed error {max_dv}");
    assert!(n_yaw >= 190, "yaw observable in {n_yaw} of 200 cycles");
    assert!(
        max_dw < 0.3f64.to_radians(),
        "max yaw error {}°/s",
        max_dw.to_degrees()
    );
    assert_eq!(kept_moving, 0, "of {moving_total} moving/ghost targets");
    assert!(
        missed_stationary <= 2,
        "{missed_stationary} stationary labelled moving"
    );
}

#[test]
fn narrow_acc_field_of_view_leaves_yaw_unobservable_but_speed_exact() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let cfg = DopplerConfig {
        max_yaw_sigma_rps: 0.3f64.to_radians(),
        ..DopplerConfig::default()
    };
    for _ in 0..50 {
        let (v, w) = (20.0, 2f64.to_radians());
        let c = cycle(&mut rng, 12, v, w, 18.0, 0.025);
        let fit = fit_cycle(&c.targets, &geo(), 1.0, w, v, &cfg).expect("fit");
        assert!(fit.yaw.is_none());
        assert!((fit.v_mps - v).abs() < 0.05, "{}", fit.v_mps);
    }
}

#[test]
fn platoon_at_host_speed_does_not_outvote_the_roadside() {
    // Eight cars keep pace (ṙ ≈ 0), three poles are stationary: v ≈ 0 is refused by the
    // hypothesis gate around the filter speed, the poles win.
    let v = 25.0;
    let mut targets = Vec::new();
    for i in 0..8 {
        targets.push(RadarTarget {
            id: i,
            range_m: 20.0 + 10.0 * i as f64,
            lateral_m: if i % 2 == 0 { 3.5 } else { 0.0 },
            rel_speed_mps: Some(0.0),
            valid: true,
            score: None,
        });
    }
    for (i, (r, y)) in [(30.0, 6.0), (55.0, -6.5), (80.0, 7.0)].iter().enumerate() {
        let (_, _, rr) = observe([3.6 + r, -0.3 - y], [0.0, 0.0], v, 0.0, 3.6, -0.3);
        targets.push(RadarTarget {
            id: 10 + i as u16,
            range_m: *r,
            lateral_m: *y,
            rel_speed_mps: Some(rr),
            valid: true,
            score: None,
        });
    }
    let fit = fit_cycle(&targets, &geo(), 1.0, 0.0, 24.5, &DopplerConfig::default()).expect("fit");
    assert!((fit.v_mps - v).abs() < 0.01, "{}", fit.v_mps);
    assert_eq!(fit.n_inliers, 3);
}

#[test]
fn bad_input_gives_no_fit_and_no_panic() {
    let junk = [
        RadarTarget {
            id: 0,
            range_m: f64::NAN,
            lateral_m: 0.0,
            rel_speed_mps: Some(1.0),
            valid: true,
            score: None,
        },
        RadarTarget {
            id: 1,
            range_m: 10.0,
            lateral_m: f64::INFINITY,
            rel_speed_mps: Some(f64::NAN),
            valid: true,
            score: None,
        },
        RadarTarget {
            id: 2,
            range_m: 10.0,
            lateral_m: 0.0,
            rel_speed_mps: None,
            valid: true,
            score: None,
        },
    ];
    let cfg = DopplerConfig::default();
    assert!(fit_cycle(&junk, &geo(), 1.0, 0.0, 10.0, &cfg).is_none());
    assert!(fit_cycle(&[], &geo(), 1.0, f64::NAN, 10.0, &cfg).is_none());
    let mut a = DopplerAiding::new(&RadarConfig::default());
    let mut out = Vec::new();
    let ctx = RadarContext {
        t: f64::NAN,
        speed_mps: f64::NAN,
        ..RadarContext::default()
    };
    a.cycle(&junk, &ctx, &mut out);
    assert!(out.is_empty());
}

#[test]
fn speed_aids_are_averaged_and_the_scale_calibrates_against_the_filter() {
    // Radar reports relative speeds 1 % low; the GNSS-calibrated filter speed is right.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let rc = RadarConfig {
        mount_forward_m: 3.6,
        mount_right_m: 0.3,
        ..RadarConfig::default()
    };
    let mut a = DopplerAiding::new(&rc);
    let mut out = Vec::new();
    let v = 18.0;
    for k in 0..2400 {
        let mut c = cycle(&mut rng, 12, v, 0.0, 18.0, 0.025);
        for t in &mut c.targets {
            t.rel_speed_mps = t.rel_speed_mps.map(|r| r * 0.99);
        }
        let ctx = RadarContext {
            t: k as f64 * 0.05,
            speed_mps: v,
            gnss_valid: true,
            ..RadarContext::default()
        };
        a.cycle(&c.targets, &ctx, &mut out);
    }
    let (k, sk) = a.scale();
    assert!((k - 1.0 / 0.99).abs() < 0.002, "scale {k} ± {sk}");
    let speeds: Vec<f64> = out
        .iter()
        .filter_map(|m| match m {
            RadarAid::Speed { v_mps, .. } => Some(*v_mps),
            _ => None,
        })
        .collect();
    // One aid per 0.5 s over 120 s.
    assert!((235..=241).contains(&speeds.len()), "{}", speeds.len());
    let last = &speeds[speeds.len() - 20..];
    for s in last {
        assert!((s - v).abs() < 0.05, "{s}");
    }
}
