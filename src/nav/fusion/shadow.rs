//! The `shadow` formulation of the EKF/FOS pipeline (`fos.anchor = "shadow"`): EKF2 is EKF1
//! re-anchored — a copy of EKF1 taken while GNSS is good, then run on the same events with GNSS
//! withheld (a shadow outage). Over repeated shadow outages FOS learns the dead-reckoning drift
//! increment as a function of the dead-reckoned track ([`super::drift_model`]); in a real outage
//! EKF1 is itself that dead reckoning from the outage start (same sensors, same state), so the
//! output is EKF1 corrected by the drift predicted since the anchor.
//!
//! Why not the thesis's once-anchored EKF2: without an aiding source EKF1 lacks, a free-running
//! EKF2's error after many minutes says little about EKF1's dead reckoning from fresh,
//! GNSS-calibrated biases; what carries over from one outage to the next is the systematic
//! part of the drift (a residual scale, heading or mounting error), which is what the shadows
//! measure. With no validated model the output is plain EKF1 — the best single system when
//! EKF1 runs every sensor the car has.

use super::drift_model::{
    DriftConfig, DriftLearner, DriftModel, DriftPredictor, DriftSample, Step,
};
use super::{ne_m, pos, FosConfig, FusionState, FusionStats};
use crate::nav::earth::{r_m, r_n, wrap_pi};
use crate::nav::{Event, Measurement, NavConfig, NavMode, Navigator, Solution, SystemKind};

/// The dead-reckoned track since an anchor, as the candidates need it.
#[derive(Debug, Clone)]
struct Track {
    anchor_t: f64,
    prev_t: f64,
    prev_pos: (f64, f64, f64),
    prev_psi: f64,
    dpsi: f64,
}

impl Track {
    fn new(s: &Solution) -> Self {
        Track {
            anchor_t: s.t,
            prev_t: s.t,
            prev_pos: pos(s),
            prev_psi: s.azimuth_deg.to_radians(),
            dpsi: 0.0,
        }
    }

    fn step(&mut self, s: &Solution) -> Step {
        let p = pos(s);
        let psi = s.azimuth_deg.to_radians();
        let step_dpsi = wrap_pi(psi - self.prev_psi);
        self.dpsi += step_dpsi;
        let st = Step {
            d_ne_m: ne_m(self.prev_pos, p),
            tau_s: s.t - self.anchor_t,
            dpsi_rad: self.dpsi,
            psi_rad: psi,
            step_dpsi_rad: step_dpsi,
            dt_s: s.t - self.prev_t,
        };
        self.prev_t = s.t;
        self.prev_pos = p;
        self.prev_psi = psi;
        st
    }
}

/// One running shadow outage.
struct Shadow {
    nav: Navigator,
    track: Track,
    prev_err: [f64; 2],
    samples: Vec<DriftSample>,
    out: Vec<Solution>,
}

struct RealOutage {
    track: Track,
    predictor: Option<DriftPredictor>,
    tripped: bool,
    dist_m: f64,
}

/// EKF1 + shadow copies + the drift model.
pub struct ShadowFusion {
    cfg: FosConfig,
    system: SystemKind,
    ekf1: Navigator,
    learner: DriftLearner,
    shadows: Vec<Shadow>,
    tmp: Vec<Solution>,
    last_tick: Option<i64>,
    /// EKF1 in GNSS mode since (contiguously).
    gnss_since: Option<f64>,
    last_spawn_t: f64,
    /// EKF1's latest GNSS-mode tick: the anchor of a real outage.
    anchor: Option<Solution>,
    outage: Option<RealOutage>,
    stats: FusionStats,
}

impl ShadowFusion {
    /// EKF1 runs `cfg.fos.ekf1_system` (every sensor by default); `cfg.system` labels the output.
    pub fn new(cfg: NavConfig) -> ShadowFusion {
        let fos = cfg.fos.clone();
        let mut c1 = cfg.clone();
        c1.system = fos.ekf1_system();
        ShadowFusion {
            learner: DriftLearner::new(DriftConfig {
                pool: fos.shadow_pool,
                min_shadows: fos.shadow_min,
                max_terms: fos.max_terms,
                noise_factor: fos.noise_factor,
                accept_ratio: fos.shadow_accept_ratio,
            }),
            cfg: fos,
            system: cfg.system,
            ekf1: Navigator::new(c1),
            shadows: Vec::new(),
            tmp: Vec::new(),
            last_tick: None,
            gnss_since: None,
            last_spawn_t: f64::NEG_INFINITY,
            anchor: None,
            outage: None,
            stats: FusionStats::default(),
        }
    }

    pub fn ekf1(&self) -> &Navigator {
        &self.ekf1
    }

    pub fn drift_model(&self) -> Option<&DriftModel> {
        self.learner.model()
    }

    pub fn stats(&self) -> FusionStats {
        FusionStats {
            drift: Some(self.learner.stats),
            ..self.stats.clone()
        }
    }

    pub fn persistent_state(&self) -> FusionState {
        FusionState {
            ekf1: self.ekf1.persistent_state(),
            drift_model: self.learner.model().cloned(),
            ..FusionState::default()
        }
    }

    pub fn restore(&mut self, st: FusionState) {
        self.ekf1.restore(st.ekf1);
        if st.drift_model.is_some() {
            self.learner.set_model(st.drift_model);
        }
    }

    pub fn push(&mut self, ev: &Event, out: &mut Vec<Solution>) {
        // Shadows first: a copy taken at one of this event's epochs must not see it twice.
        if !matches!(ev.m, Measurement::Gnss(_)) {
            for sh in &mut self.shadows {
                sh.nav.push(ev, &mut sh.out);
            }
        } else if !self.shadows.is_empty() {
            self.stats.gnss_withheld_from_ekf2 += 1;
        }
        self.tmp.clear();
        self.ekf1.push(ev, &mut self.tmp);
        let sols = std::mem::take(&mut self.tmp);
        for s1 in &sols {
            out.push(self.epoch(s1));
        }
        self.tmp = sols;
        for sh in &mut self.shadows {
            sh.out.clear();
        }
    }

    fn cut_shadows(&mut self) {
        self.learner.stats.shadows_cut += self.shadows.len() as u64;
        self.shadows.clear();
    }

    fn shadow_tick(&mut self, s1: &Solution) {
        let mut done = Vec::new();
        for (i, sh) in self.shadows.iter_mut().enumerate() {
            let Some(s2) = sh.out.iter().rev().find(|s| (s.t - s1.t).abs() <= 1e-6) else {
                continue;
            };
            let err = ne_m(pos(s1), pos(s2));
            let step = sh.track.step(s2);
            sh.samples.push(DriftSample {
                step,
                de_ne_m: [err[0] - sh.prev_err[0], err[1] - sh.prev_err[1]],
            });
            sh.prev_err = err;
            if step.tau_s >= self.cfg.shadow_s - 1e-6 {
                done.push(i);
            }
        }
        for i in done.into_iter().rev() {
            let sh = self.shadows.swap_remove(i);
            self.learner.push_shadow(s1.t, sh.samples);
        }
        let settled = self
            .gnss_since
            .is_some_and(|t0| s1.t - t0 >= self.cfg.shadow_warmup_s);
        if settled && s1.t - self.last_spawn_t >= self.cfg.shadow_every_s - 1e-6 {
            self.last_spawn_t = s1.t;
            let nav = self.ekf1.clone();
            self.shadows.push(Shadow {
                nav,
                track: Track::new(s1),
                prev_err: [0.0; 2],
                samples: Vec::new(),
                out: Vec::new(),
            });
        }
    }

    fn epoch(&mut self, s1: &Solution) -> Solution {
        let tick = (s1.t * self.cfg.rate_hz + 1e-6).floor() as i64;
        let new_tick = self.last_tick != Some(tick);
        self.last_tick = Some(tick);
        let mut s = s1.clone();
        s.system = self.system;
        match s1.mode {
            NavMode::Gnss => {
                self.outage = None;
                self.gnss_since.get_or_insert(s1.t);
                if new_tick {
                    self.anchor = Some(s1.clone());
                    self.shadow_tick(s1);
                }
            }
            NavMode::DeadReckoning | NavMode::Radar => {
                self.gnss_since = None;
                if !self.shadows.is_empty() {
                    self.cut_shadows();
                }
                if self.outage.is_none() {
                    let Some(a) = self.anchor.take() else {
                        self.stats.epochs_ekf1 += 1;
                        return s;
                    };
                    let predictor = self
                        .learner
                        .model()
                        .map(|m| DriftPredictor::new(m.model.clone()));
                    self.learner.stats.count_outage(predictor.is_some());
                    self.outage = Some(RealOutage {
                        track: Track::new(&a),
                        predictor,
                        tripped: false,
                        dist_m: 0.0,
                    });
                }
                let growth = self.learner.model().map_or(0.0, |m| m.growth_mps);
                let o = self.outage.as_mut().expect("outage set above");
                if new_tick && !o.tripped {
                    let st = o.track.step(s1);
                    o.dist_m += st.d_ne_m[0].hypot(st.d_ne_m[1]);
                    if let Some(p) = o.predictor.as_mut() {
                        let d = p.step(&st);
                        // A correction beyond 3 % of the distance driven (plus 2 m) is no
                        // residual of a GNSS-calibrated scale or heading: a runaway.
                        let bound = 0.03 * o.dist_m + 2.0;
                        if !(d[0].is_finite() && d[1].is_finite() && d[0].hypot(d[1]) <= bound) {
                            o.tripped = true;
                            self.learner.stats.guard_trips += 1;
                        }
                    }
                }
                if let Some(p) = o.predictor.as_ref().filter(|_| !o.tripped) {
                    let dp = p.current();
                    let lat = s1.lat_deg.to_radians();
                    let h = s1.height_m;
                    s.lat_deg = s1.lat_deg - (dp[0] / (r_m(lat) + h)).to_degrees();
                    s.lon_deg = s1.lon_deg - (dp[1] / ((r_n(lat) + h) * lat.cos())).to_degrees();
                    s.mode = NavMode::Fos;
                    let tau = (s1.t - o.track.anchor_t).max(0.0);
                    // EKF1's σ covers the uncorrected error; the correction adds the residual
                    // growth measured on the held-back shadows, never less.
                    s.h_std_m = s1.h_std_m.hypot(growth * tau);
                    self.stats.epochs_fos += 1;
                    return s;
                }
            }
            NavMode::Init | NavMode::Fos => {
                self.gnss_since = None;
                self.anchor = None;
                self.outage = None;
                if !self.shadows.is_empty() {
                    self.cut_shadows();
                }
            }
        }
        self.stats.epochs_ekf1 += 1;
        s
    }
}
