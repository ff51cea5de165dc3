//! The decentralized EKF/FOS pipeline (spec §6.5, `--system fos`): two navigators on the same
//! events — EKF1 with GNSS, EKF2 without it after a short start — and a FOS model of EKF2's
//! position error against EKF1, trained while GNSS is good and applied during outages.
//!
//! This module owns the composition only: it feeds both [`Navigator`]s from the outside (no
//! navigator internals), pairs their solutions by epoch, samples ΔP at the FOS rate, and
//! switches the output: EKF1 while GNSS is good (mode `gnss`), FOS-corrected EKF2 during an
//! outage when a validated model exists (mode `fos`), EKF1 dead reckoning otherwise (no model
//! yet, or the prediction guard tripped). [`error_model`] owns the window, refits, validation
//! and prediction.

pub mod drift_model;
pub mod error_model;
pub mod shadow;

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::earth::{dlatlon_to_en_m, r_m, r_n};
use super::{Event, Measurement, NavConfig, NavMode, NavState, Navigator, Solution, SystemKind};
pub use drift_model::{DriftModel, DriftStats};
pub use error_model::{
    AxisModels, ErrorModel, FosAnchor, FosConfig, FosStats, OutagePredictor, Sample,
};
pub use shadow::ShadowFusion;

/// What the pipeline persists: EKF1's learned sensor errors (flattened, so a plain
/// `nav_state.json` restores EKF1), EKF2's, and the last validated FOS model.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FusionState {
    #[serde(flatten)]
    pub ekf1: NavState,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ekf2: Option<NavState>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fos_model: Option<AxisModels>,
    /// The drift model of the `shadow` pipeline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drift_model: Option<DriftModel>,
}

/// The navigation engine a configuration asks for: one navigator, or the EKF/FOS pipeline
/// for `fos-rad-riss-gnss` (`fos.anchor` picks the formulation). Replay and the live service
/// run this, so no path can run a plain navigator under the FOS label.
pub enum Pipeline {
    Single(Box<Navigator>),
    Fos(Box<Fusion>),
    Shadow(Box<ShadowFusion>),
}

impl Pipeline {
    pub fn new(cfg: NavConfig) -> Pipeline {
        if cfg.system == SystemKind::FosRadRissGnss {
            match cfg.fos.anchor {
                FosAnchor::Once => Pipeline::Fos(Box::new(Fusion::new(cfg))),
                FosAnchor::Shadow => Pipeline::Shadow(Box::new(ShadowFusion::new(cfg))),
            }
        } else {
            Pipeline::Single(Box::new(Navigator::new(cfg)))
        }
    }

    pub fn push(&mut self, ev: &Event, out: &mut Vec<Solution>) {
        match self {
            Pipeline::Single(n) => n.push(ev, out),
            Pipeline::Fos(f) => f.push(ev, out),
            Pipeline::Shadow(f) => f.push(ev, out),
        }
    }

    /// The navigator whose counters describe the run (EKF1 for the pipeline).
    pub fn navigator(&self) -> &Navigator {
        match self {
            Pipeline::Single(n) => n,
            Pipeline::Fos(f) => f.ekf1(),
            Pipeline::Shadow(f) => f.ekf1(),
        }
    }

    pub fn fusion_stats(&self) -> Option<FusionStats> {
        match self {
            Pipeline::Single(_) => None,
            Pipeline::Fos(f) => Some(f.stats()),
            Pipeline::Shadow(f) => Some(f.stats()),
        }
    }

    /// For a single navigator this serializes exactly as its `NavState`.
    pub fn persistent_state(&self) -> FusionState {
        match self {
            Pipeline::Single(n) => FusionState {
                ekf1: n.persistent_state(),
                ..FusionState::default()
            },
            Pipeline::Fos(f) => f.persistent_state(),
            Pipeline::Shadow(f) => f.persistent_state(),
        }
    }

    pub fn restore(&mut self, st: FusionState) {
        match self {
            Pipeline::Single(n) => n.restore(st.ekf1),
            Pipeline::Fos(f) => f.restore(st),
            Pipeline::Shadow(f) => f.restore(st),
        }
    }
}

/// Pipeline counters (the navigators keep their own).
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct FusionStats {
    pub fos: FosStats,
    /// Output epochs per source.
    pub epochs_ekf1: u64,
    pub epochs_fos: u64,
    /// GNSS epochs withheld from EKF2 (from the shadow copies).
    pub gnss_withheld_from_ekf2: u64,
    /// The drift learner's counters (`shadow` pipeline).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub drift: Option<DriftStats>,
}

struct Outage {
    predictor: Option<OutagePredictor>,
    start_t: f64,
    sigma0_m: f64,
}

/// EKF1 + EKF2 + FOS.
pub struct Fusion {
    cfg: FosConfig,
    system: SystemKind,
    ekf1: Navigator,
    ekf2: Navigator,
    em: ErrorModel,
    ekf2_init_t: Option<f64>,
    buf1: VecDeque<Solution>,
    buf2: VecDeque<Solution>,
    tmp: Vec<Solution>,
    last_tick: Option<i64>,
    /// EKF2 (lat, lon, h) at the previous FOS tick.
    prev2: Option<(f64, f64, f64)>,
    outage: Option<Outage>,
    stats: FusionStats,
}

/// (north, east) metres from a to b (small offsets, at a's latitude).
fn ne_m(a: (f64, f64, f64), b: (f64, f64, f64)) -> [f64; 2] {
    let lat = a.0.to_radians();
    let (e, n) = dlatlon_to_en_m(
        lat,
        a.2,
        (b.0 - a.0).to_radians(),
        super::earth::wrap_pi((b.1 - a.1).to_radians()),
    );
    [n, e]
}

fn pos(s: &Solution) -> (f64, f64, f64) {
    (s.lat_deg, s.lon_deg, s.height_m)
}

impl Fusion {
    /// `cfg.system` labels the output; EKF1 runs Mag/RISS/GNSS, EKF2 Mag/Rad/RISS (or Rad/RISS
    /// when `cfg.fos.ekf2_mag` is false; the thesis's pair), both with the rest of `cfg`. A
    /// car without a magnetometer or radar runs them with the sensors it has.
    pub fn new(cfg: NavConfig) -> Fusion {
        let fos = cfg.fos.clone();
        let mut c1 = cfg.clone();
        c1.system = SystemKind::MagRissGnss;
        let mut c2 = cfg.clone();
        c2.system = if fos.ekf2_mag {
            SystemKind::MagRadRissGnss
        } else {
            SystemKind::RadRissGnss
        };
        Fusion {
            em: ErrorModel::new(fos.clone()),
            cfg: fos,
            system: cfg.system,
            ekf1: Navigator::new(c1),
            ekf2: Navigator::new(c2),
            ekf2_init_t: None,
            buf1: VecDeque::new(),
            buf2: VecDeque::new(),
            tmp: Vec::new(),
            last_tick: None,
            prev2: None,
            outage: None,
            stats: FusionStats::default(),
        }
    }

    pub fn ekf1(&self) -> &Navigator {
        &self.ekf1
    }

    pub fn ekf2(&self) -> &Navigator {
        &self.ekf2
    }

    pub fn stats(&self) -> FusionStats {
        FusionStats {
            fos: self.em.stats,
            ..self.stats.clone()
        }
    }

    pub fn error_model(&self) -> &ErrorModel {
        &self.em
    }

    pub fn persistent_state(&self) -> FusionState {
        FusionState {
            ekf1: self.ekf1.persistent_state(),
            ekf2: Some(self.ekf2.persistent_state()),
            fos_model: self.em.model().cloned(),
            drift_model: None,
        }
    }

    pub fn restore(&mut self, st: FusionState) {
        self.ekf2
            .restore(st.ekf2.clone().unwrap_or_else(|| st.ekf1.clone()));
        self.ekf1.restore(st.ekf1);
        if st.fos_model.is_some() {
            self.em.set_model(st.fos_model);
        }
    }

    /// Consume one event; append the pipeline's solutions.
    pub fn push(&mut self, ev: &Event, out: &mut Vec<Solution>) {
        self.tmp.clear();
        self.ekf1.push(ev, &mut self.tmp);
        self.buf1.extend(self.tmp.drain(..));
        if self.ekf2_init_t.is_none() && self.ekf2.state().is_some() {
            self.ekf2_init_t = Some(ev.t);
        }
        let withhold = matches!(ev.m, Measurement::Gnss(_))
            && self
                .ekf2_init_t
                .is_some_and(|t0| ev.t - t0 > self.cfg.ekf2_gnss_s);
        if withhold {
            self.stats.gnss_withheld_from_ekf2 += 1;
        } else {
            self.ekf2.push(ev, &mut self.tmp);
            self.buf2.extend(self.tmp.drain(..));
        }
        // Both navigators have now seen the same time: pair their epochs; an EKF1 epoch
        // EKF2 did not produce is output alone.
        while let Some(s1) = self.buf1.pop_front() {
            while self.buf2.front().is_some_and(|s2| s2.t < s1.t - 1e-6) {
                self.buf2.pop_front();
            }
            let s2 = self
                .buf2
                .front()
                .filter(|s2| (s2.t - s1.t).abs() <= 1e-6)
                .cloned();
            if s2.is_some() {
                self.buf2.pop_front();
            }
            let s = self.epoch(s1, s2.as_ref());
            out.push(s);
        }
        self.buf2.clear();
    }

    fn epoch(&mut self, s1: Solution, s2: Option<&Solution>) -> Solution {
        let tick = (s1.t * self.cfg.rate_hz + 1e-6).floor() as i64;
        let new_tick = self.last_tick != Some(tick);
        self.last_tick = Some(tick);
        let s2 = s2.filter(|s| s.mode != NavMode::Init);
        let d2 = match (s2, new_tick) {
            (Some(s2), true) => {
                let p2 = pos(s2);
                let d = self.prev2.map(|p| ne_m(p, p2));
                self.prev2 = Some(p2);
                d
            }
            (None, _) => {
                self.prev2 = None;
                None
            }
            _ => None,
        };
        let mut s = s1.clone();
        s.system = self.system;
        match (s1.mode, s2) {
            (NavMode::Gnss, Some(s2)) => {
                if self.outage.take().is_some() {
                    self.em.break_window();
                }
                if let Some(d2) = d2 {
                    self.em.push_good(Sample {
                        t: s1.t,
                        dp_ne_m: ne_m(pos(&s1), pos(s2)),
                        d2_ne_m: d2,
                    });
                }
            }
            (NavMode::DeadReckoning, Some(s2)) => {
                if self.outage.is_none() {
                    let predictor = self.em.start_outage();
                    self.em.break_window();
                    self.outage = Some(Outage {
                        predictor,
                        start_t: s1.t,
                        sigma0_m: s1.h_std_m,
                    });
                }
                let o = self.outage.as_mut().expect("outage set above");
                if let (Some(p), Some(d2)) = (o.predictor.as_mut(), d2) {
                    let was = p.tripped();
                    if p.step(d2).is_none() && !was {
                        self.em.stats.guard_trips += 1;
                    }
                }
                if let Some(p) = o.predictor.as_ref().filter(|p| !p.tripped()) {
                    let dp = p.current();
                    let lat = s2.lat_deg.to_radians();
                    let h = s2.height_m;
                    s = s2.clone();
                    s.system = self.system;
                    s.lat_deg = s2.lat_deg - (dp[0] / (r_m(lat) + h)).to_degrees();
                    s.lon_deg = s2.lon_deg - (dp[1] / ((r_n(lat) + h) * lat.cos())).to_degrees();
                    s.mode = NavMode::Fos;
                    let tau = (s1.t - o.start_t).max(0.0);
                    s.h_std_m = o.sigma0_m.hypot(p.sigma_m(tau));
                    self.stats.epochs_fos += 1;
                    return s;
                }
            }
            (_, _) => {
                if s1.mode != NavMode::DeadReckoning {
                    self.outage = None;
                }
            }
        }
        self.stats.epochs_ekf1 += 1;
        s
    }
}

#[cfg(test)]
mod tests;
