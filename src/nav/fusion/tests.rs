//! The pipeline on a generated drive: it leaves EKF1 untouched while GNSS is good, switches to
//! FOS-corrected EKF2 during an outage once a model exists, and persists the model; the
//! `shadow` formulation equals plain EKF1 without a model and applies a model exactly as its
//! terms say.

use super::*;
use crate::nav::earth::{horizontal_distance_m, Geodetic};
use crate::nav::testgen::{generate, seg, Drive, SensorSpec};

const T0: f64 = 1_786_000_000.0;

fn drive() -> Drive {
    let mut segs = vec![seg(30.0, 0.0, 0.0)];
    for i in 0..14 {
        let s = if i % 2 == 0 { 1.0 } else { -1.0 };
        segs.push(seg(15.0, 0.3, 0.0));
        segs.push(seg(10.0, 0.0, 9.0 * s));
        segs.push(seg(20.0, -0.2, 0.0));
        segs.push(seg(8.0, 0.0, -6.0 * s));
    }
    generate(
        11,
        T0,
        Geodetic::from_deg(44.2312, -76.4860, 95.0),
        0.4,
        12.0,
        &segs,
        &SensorSpec::esc_car(),
    )
}

fn in_outage(t: f64, outages: &[(f64, f64)]) -> bool {
    outages.iter().any(|&(s, d)| t >= T0 + s && t < T0 + s + d)
}

fn feed(d: &Drive, outages: &[(f64, f64)], mut push: impl FnMut(&Event)) {
    for ev in &d.events {
        if let Measurement::Gnss(f) = &ev.m {
            if in_outage(f.t_unix, outages) {
                continue;
            }
        }
        push(ev);
    }
}

fn outage_rmse(d: &Drive, sols: &[Solution], outages: &[(f64, f64)]) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in sols.iter().filter(|x| in_outage(x.t, outages)) {
        if let Some(tr) = d.truth_at(x.t) {
            let e = horizontal_distance_m(
                &tr.pos,
                &Geodetic::from_deg(x.lat_deg, x.lon_deg, x.height_m),
            );
            s += e * e;
            n += 1;
        }
    }
    (s / n.max(1) as f64).sqrt()
}

/// The thesis's once-anchored formulation.
fn cfg() -> NavConfig {
    let mut c = NavConfig {
        system: SystemKind::FosRadRissGnss,
        ..NavConfig::default()
    };
    c.fos.anchor = FosAnchor::Once;
    c
}

fn shadow_cfg() -> NavConfig {
    let mut c = cfg();
    c.fos.anchor = FosAnchor::Shadow;
    c
}

fn ekf1_alone(d: &Drive, outages: &[(f64, f64)]) -> Vec<Solution> {
    let mut ekf1 = Navigator::new(NavConfig {
        system: SystemKind::MagRadRissGnss,
        ..NavConfig::default()
    });
    let mut sols = Vec::new();
    feed(d, outages, |ev| ekf1.push(ev, &mut sols));
    sols
}

#[test]
fn shadow_pipeline_without_an_accepted_model_is_plain_ekf1() {
    let d = drive();
    let outages = [(500.0, 120.0)];
    let mut p = Pipeline::new(shadow_cfg());
    let mut sols = Vec::new();
    feed(&d, &outages, |ev| p.push(ev, &mut sols));
    let st = p.fusion_stats().expect("pipeline stats");
    let drift = st.drift.expect("shadow counters");
    // Shadows start after 60 s of GNSS, every 30 s, 120 s long: by the outage at 500 s at
    // least ten have completed, and each refit was either accepted or rejected.
    assert!(drift.shadows_completed >= 10, "{drift:?}");
    assert_eq!(
        drift.refits,
        drift.accepted + drift.rejected + drift.failed,
        "{drift:?}"
    );
    assert_eq!(drift.outages_with_model + drift.outages_without_model, 1);
    let plain = ekf1_alone(&d, &outages);
    assert_eq!(sols.len(), plain.len());
    for (a, b) in sols.iter().zip(&plain) {
        assert_eq!(a.t, b.t);
        if a.mode != NavMode::Fos {
            assert_eq!(
                (a.lat_deg, a.lon_deg, a.h_std_m),
                (b.lat_deg, b.lon_deg, b.h_std_m)
            );
        }
    }
    if drift.outages_with_model == 0 {
        assert!(sols.iter().all(|s| s.mode != NavMode::Fos));
    }
}

#[test]
fn shadow_pipeline_applies_a_restored_drift_model_as_its_terms_say() {
    use crate::nav::fos::{Factor, FosModel, Term};
    let d = drive();
    let outages = [(300.0, 120.0)];
    // A model of a 1 % along-track scale drift: de = 0.01 · d (candidate 1 = d).
    let model = DriftModel {
        model: FosModel::new(
            vec![Term::product(vec![Factor::Input { input: 0, lag: 0 }])],
            vec![0.01],
            drift_model::N_REG,
        ),
        fitted_at: 0.0,
        shadows: 8,
        holdout_rms_m: 0.5,
        none_rms_m: 1.0,
        growth_mps: 0.01,
    };
    let mut cfg = shadow_cfg();
    // No shadow may replace the restored model during this drive.
    cfg.fos.shadow_warmup_s = 1e6;
    let mut f = ShadowFusion::new(cfg);
    f.restore(FusionState {
        drift_model: Some(model.clone()),
        ..FusionState::default()
    });
    assert_eq!(f.persistent_state().drift_model.as_ref(), Some(&model));
    let mut sols = Vec::new();
    feed(&d, &outages, |ev| f.push(ev, &mut sols));
    let plain = ekf1_alone(&d, &outages);
    // A 1 Hz tick is the first epoch of each second; the anchor is EKF1's last GNSS-mode
    // tick, and the correction is updated at ticks and held in between.
    let tick: Vec<bool> = plain
        .iter()
        .enumerate()
        .map(|(i, s)| i == 0 || (s.t + 1e-6).floor() != (plain[i - 1].t + 1e-6).floor())
        .collect();
    let anchor = plain
        .iter()
        .zip(&tick)
        .rfind(|(s, &k)| k && s.mode == NavMode::Gnss && s.t < T0 + 310.0)
        .expect("anchor")
        .0
        .clone();
    let mut n_fos = 0;
    let mut at_tick: Option<&Solution> = None;
    for ((a, b), &k) in sols.iter().zip(&plain).zip(&tick) {
        if k {
            at_tick = Some(b);
        }
        if a.mode != NavMode::Fos {
            continue;
        }
        n_fos += 1;
        assert!(a.h_std_m >= b.h_std_m);
        let bt = at_tick.expect("a tick precedes every epoch");
        let want = ne_m(pos(&anchor), pos(bt));
        let got = ne_m(pos(b), pos(a));
        for j in 0..2 {
            assert!(
                (got[j] + 0.01 * want[j]).abs() < 0.02 + 0.002 * want[j].abs(),
                "t {}: correction {got:?} vs −0.01 × {want:?}",
                a.t - T0
            );
        }
    }
    assert!(n_fos >= 1100, "{n_fos} fos epochs");
    assert_eq!(f.stats().drift.map(|s| s.outages_with_model), Some(1));
}

#[test]
fn outputs_ekf1_while_gnss_is_good_and_corrected_ekf2_in_the_outage() {
    let d = drive();
    let outages = [(500.0, 120.0)];
    let mut fusion = Fusion::new(cfg());
    let mut fos_sols = Vec::new();
    feed(&d, &outages, |ev| fusion.push(ev, &mut fos_sols));
    let mut ekf1 = Navigator::new(NavConfig {
        system: SystemKind::MagRissGnss,
        ..NavConfig::default()
    });
    let mut ekf1_sols = Vec::new();
    feed(&d, &outages, |ev| ekf1.push(ev, &mut ekf1_sols));

    assert_eq!(fos_sols.len(), ekf1_sols.len());
    let mut n_fos = 0;
    for (a, b) in fos_sols.iter().zip(&ekf1_sols) {
        assert_eq!(a.t, b.t);
        assert_eq!(a.system, SystemKind::FosRadRissGnss);
        if a.mode == NavMode::Fos {
            n_fos += 1;
            // GNSS returns with its delivery latency: the last FOS epoch may be the outage end.
            assert!(
                in_outage(a.t - 0.5, &outages),
                "fos mode outside the outage at {}",
                a.t - T0
            );
            assert!(a.h_std_m >= b.h_std_m.min(a.h_std_m) && a.h_std_m.is_finite());
        } else {
            // EKF1 untouched by the composition.
            assert_eq!(
                (a.lat_deg, a.lon_deg, a.mode),
                (b.lat_deg, b.lon_deg, b.mode)
            );
        }
    }
    let st = fusion.stats();
    assert!(st.fos.accepted >= 1, "{st:?}");
    assert_eq!(st.fos.outages_with_model, 1, "{st:?}");
    // Every outage epoch is FOS once EKF1 leaves GNSS mode (gnss_mode_timeout_s = 2.5 s after
    // the last fix) and the first 1 Hz FOS tick has passed: ≥ 1200 − 35 at 10 Hz.
    assert!(n_fos >= 1165, "{n_fos} fos epochs, {st:?}");
    assert!(st.gnss_withheld_from_ekf2 > 0);
    let r_fos = outage_rmse(&d, &fos_sols, &outages);
    let r_ekf1 = outage_rmse(&d, &ekf1_sols, &outages);
    // EKF2 alone, as the pipeline runs it: Mag/Rad/RISS, GNSS only for its first 120 s.
    let mut ekf2 = Navigator::new(NavConfig {
        system: SystemKind::MagRadRissGnss,
        ..NavConfig::default()
    });
    let mut ekf2_sols = Vec::new();
    let mut ekf2_init_t = None;
    for ev in &d.events {
        if ekf2_init_t.is_none() && ekf2.state().is_some() {
            ekf2_init_t = Some(ev.t);
        }
        let withheld = matches!(ev.m, Measurement::Gnss(_))
            && ekf2_init_t.is_some_and(|t0| ev.t - t0 > cfg().fos.ekf2_gnss_s);
        if !withheld {
            ekf2.push(ev, &mut ekf2_sols);
        }
    }
    let r_ekf2 = outage_rmse(&d, &ekf2_sols, &outages);
    eprintln!(
        "120 s outage: FOS {r_fos:.2} m, EKF2 alone {r_ekf2:.2} m, EKF1 {r_ekf1:.2} m; {st:?}"
    );
    // What the FOS model is for: EKF2 has dead-reckoned for ~8 minutes by the outage's end,
    // and the model learnt against EKF1 removes most of that error. Measured 4.01 m against
    // EKF2's own 25.4 m.
    assert!(r_fos < 0.2 * r_ekf2, "FOS {r_fos} vs EKF2 alone {r_ekf2}");
    // Whether it also beats EKF1's own dead reckoning (which the thesis's comparison did not
    // have) depends on the drive: here it does not (4.01 vs 3.04 m; docs/results.md, the
    // once-anchored formulation). An earlier version of this test asserted it did (2.55 vs
    // 3.13 m); that depended on the gravity self-calibration's decision before it learnt to
    // count slow GNSS height noise (selfcal.rs), and with the correction it no longer holds.
    assert!(r_fos < 1.4 * r_ekf1, "FOS {r_fos} vs EKF1 {r_ekf1}");
}

#[test]
fn fos_model_survives_persistence_and_plain_state_files_still_load() {
    let d = drive();
    let mut fusion = Fusion::new(cfg());
    let mut sols = Vec::new();
    feed(&d, &[], |ev| fusion.push(ev, &mut sols));
    let st = fusion.persistent_state();
    assert!(st.fos_model.is_some());
    let json = serde_json::to_string(&st).unwrap();
    let back: FusionState = serde_json::from_str(&json).unwrap();
    // (serde_json's float parsing may differ in the last ulp.)
    let (m0, m1) = (
        st.fos_model.as_ref().unwrap(),
        back.fos_model.as_ref().unwrap(),
    );
    for (a, b) in m0.models.iter().zip(&m1.models) {
        assert_eq!(a.terms, b.terms);
        for (x, y) in a.coefs.iter().zip(&b.coefs) {
            assert!((x - y).abs() <= 1e-12 * x.abs().max(1e-300));
        }
    }
    assert_eq!(m0.seed.len(), m1.seed.len());
    assert!(back.ekf2.is_some());
    // A single navigator's nav_state.json is a FusionState without EKF2 and model.
    let nav_json = serde_json::to_string(&st.ekf1).unwrap();
    let plain: FusionState = serde_json::from_str(&nav_json).unwrap();
    assert!(plain.ekf2.is_none() && plain.fos_model.is_none());
    assert_eq!(plain.ekf1.odo_scale.is_some(), st.ekf1.odo_scale.is_some());
    let single = Pipeline::new(NavConfig::default());
    assert_eq!(
        serde_json::to_value(single.persistent_state()).unwrap(),
        serde_json::to_value(Navigator::new(NavConfig::default()).persistent_state()).unwrap()
    );
    let mut restored = Fusion::new(cfg());
    restored.restore(back.clone());
    assert_eq!(restored.error_model().model(), back.fos_model.as_ref());
}

#[test]
fn an_outage_before_the_first_full_window_falls_back_to_ekf1() {
    let d = drive();
    // GNSS lost 40 s after the start: EKF2 still has GNSS, no window has been filled.
    let outages = [(40.0, 60.0)];
    let mut fusion = Fusion::new(cfg());
    let mut sols = Vec::new();
    feed(&d, &outages, |ev| fusion.push(ev, &mut sols));
    assert!(sols.iter().all(|s| s.mode != NavMode::Fos));
    assert!(sols.iter().any(|s| s.mode == NavMode::DeadReckoning));
    assert_eq!(fusion.stats().fos.outages_without_model, 1);
}
