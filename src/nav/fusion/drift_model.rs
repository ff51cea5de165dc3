//! The learned dead-reckoning drift of the `shadow` pipeline: FOS over physically motivated
//! candidate functions of the dead-reckoned track, fitted on repeated shadow outages, validated
//! on the most recent ones, and run forward from the anchor during a real outage.
//!
//! One FOS sample is one tick (1 Hz) of a dead-reckoned track started at an anchor: the output
//! is the increment of the DR error vector e = P_DR − P_ref over the tick, north and east
//! stacked as two samples of one record, and every candidate is a 2-vector regressor r_j(n),
//! so one coefficient describes one physical error for both axes. With d the DR displacement
//! over the tick (N, E), J·d = (−d_E, d_N) its left-perpendicular, τ the time since the anchor,
//! ψ the DR heading and Δψ its change since the anchor, an error growth
//! de ≈ s·d + φ·J·d (scale error s, heading error φ) makes the candidates
//! - s constant: d; s heading-dependent: cos ψ·d, sin ψ·d; Δψ·d;
//! - φ constant: J·d; with a residual gyro scale factor: Δψ·J·d; with a magnetic-calibration
//!   residual (a function of heading with one and two cycles per turn): cos ψ·J·d, sin ψ·J·d,
//!   cos 2ψ·J·d, sin 2ψ·J·d; a turn-rate-dependent slip or mounting term: δψ·J·d (δψ the
//!   heading change over the tick).
//!
//! \[D\] No candidate grows with the time since the anchor (a residual rate bias τ·J·d, a
//! drift velocity): learned on 2-min shadows they extrapolate quadratically or linearly over a
//! 10-min outage, and on the simulated drives such terms, fitted to the reference's own
//! correlated error, made long outages several times worse.
//!
//! A model is only kept when, fitted on the older shadows, it predicts the newer ones better
//! than no correction; the prediction then starts at zero at the anchor.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::nav::fos::{fos_search, Factor, FosModel, FosOptions, Term};

/// Number of candidate regressors (see the module documentation for the list).
pub const N_REG: usize = 11;

/// What the candidates are built from at one tick of a dead-reckoned track.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// DR displacement over the tick, (north, east) m.
    pub d_ne_m: [f64; 2],
    /// Time since the anchor, s.
    pub tau_s: f64,
    /// Heading change since the anchor (unwrapped), rad.
    pub dpsi_rad: f64,
    /// Heading at the tick (clockwise from north), rad.
    pub psi_rad: f64,
    /// Heading change over the tick, rad.
    pub step_dpsi_rad: f64,
    /// Tick length, s.
    pub dt_s: f64,
}

impl Step {
    /// The candidate regressors (each a (north, east) vector).
    pub fn regressors(&self) -> [[f64; 2]; N_REG] {
        let d = self.d_ne_m;
        let jd = [-d[1], d[0]];
        let sc = |k: f64, v: [f64; 2]| [k * v[0], k * v[1]];
        let (s1, c1) = self.psi_rad.sin_cos();
        let (s2, c2) = (2.0 * self.psi_rad).sin_cos();
        [
            d,
            jd,
            sc(self.dpsi_rad, jd),
            sc(c1, jd),
            sc(s1, jd),
            sc(c2, jd),
            sc(s2, jd),
            sc(self.dpsi_rad, d),
            sc(c1, d),
            sc(s1, d),
            sc(self.step_dpsi_rad, jd),
        ]
    }
}

/// One tick of a shadow outage: the candidates' source and the observed error increment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriftSample {
    pub step: Step,
    /// Increment of P_DR − P_ref over the tick, (north, east) m.
    pub de_ne_m: [f64; 2],
}

/// Settings of the drift learner (part of `[fos]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriftConfig {
    /// Completed shadow outages kept for fitting.
    pub pool: usize,
    /// Shadows needed before the first fit (a quarter of them, at least one, is held back).
    pub min_shadows: usize,
    pub max_terms: usize,
    pub noise_factor: f64,
    /// A model must cut the held-back RMS drift to at most this fraction of no correction.
    pub accept_ratio: f64,
}

/// A validated drift model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriftModel {
    pub model: FosModel,
    /// Time the last shadow used for the fit ended.
    pub fitted_at: f64,
    pub shadows: usize,
    /// Held-back RMS horizontal error with the model and with no correction, m.
    pub holdout_rms_m: f64,
    pub none_rms_m: f64,
    /// Held-back residual growth, m per second since the anchor (RMS of |residual|/τ).
    pub growth_mps: f64,
}

/// Counters for the summary.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct DriftStats {
    pub shadows_completed: u64,
    pub shadows_cut: u64,
    pub refits: u64,
    pub accepted: u64,
    /// Refits whose held-back drift prediction was not better than no correction.
    pub rejected: u64,
    pub failed: u64,
    /// Real outages that started with a model / without one (plain EKF1).
    pub outages_with_model: u64,
    pub outages_without_model: u64,
    /// Corrections abandoned by the guard.
    pub guard_trips: u64,
    /// The last refit's held-back RMS drift with its model and with no correction, m.
    pub last_holdout_rms_m: f64,
    pub last_none_rms_m: f64,
}

impl DriftStats {
    pub fn count_outage(&mut self, with_model: bool) {
        if with_model {
            self.outages_with_model += 1;
        } else {
            self.outages_without_model += 1;
        }
    }
}

/// Pool of completed shadow outages and the current model.
#[derive(Debug, Clone)]
pub struct DriftLearner {
    cfg: DriftConfig,
    pool: VecDeque<(f64, Vec<DriftSample>)>,
    model: Option<DriftModel>,
    pub stats: DriftStats,
}

fn fit(cfg: &DriftConfig, shadows: &[&[DriftSample]]) -> Option<FosModel> {
    let n: usize = shadows.iter().map(|s| s.len()).sum();
    let mut cols: Vec<Vec<f64>> = (0..N_REG).map(|_| Vec::with_capacity(2 * n)).collect();
    let mut y = Vec::with_capacity(2 * n);
    for s in shadows.iter().flat_map(|s| s.iter()) {
        let r = s.step.regressors();
        for (axis, de) in s.de_ne_m.iter().enumerate() {
            for (c, rj) in cols.iter_mut().zip(&r) {
                c.push(rj[axis]);
            }
            y.push(*de);
        }
    }
    if y.len() < 4 * N_REG
        || y.iter()
            .chain(cols.iter().flatten())
            .any(|v| !v.is_finite())
    {
        return None;
    }
    let cands: Vec<Term> = (0..N_REG)
        .map(|input| Term::product(vec![Factor::Input { input, lag: 0 }]))
        .collect();
    let inputs: Vec<&[f64]> = cols.iter().map(Vec::as_slice).collect();
    let opts = FosOptions {
        max_terms: cfg.max_terms,
        mse_ratio_threshold: None,
        noise_factor: (cfg.noise_factor > 0.0).then_some(cfg.noise_factor),
        force_constant: false,
        ..FosOptions::default()
    };
    fos_search(&cands, &inputs, &y, 0..y.len(), &opts)
        .ok()
        .map(|f| f.model)
        .filter(|m| !m.terms.is_empty() && m.coefs.iter().all(|c| c.is_finite()))
}

/// Per-tick horizontal error of the cumulative prediction on one shadow, and of no correction.
fn shadow_errors(model: &FosModel, s: &[DriftSample]) -> Vec<(f64, f64, f64)> {
    let mut p = DriftPredictor::new(model.clone());
    let mut e = [0.0; 2];
    s.iter()
        .map(|x| {
            e[0] += x.de_ne_m[0];
            e[1] += x.de_ne_m[1];
            let d = p.step(&x.step);
            (
                x.step.tau_s,
                (d[0] - e[0]).hypot(d[1] - e[1]),
                e[0].hypot(e[1]),
            )
        })
        .collect()
}

impl DriftLearner {
    pub fn new(cfg: DriftConfig) -> Self {
        DriftLearner {
            cfg,
            pool: VecDeque::new(),
            model: None,
            stats: DriftStats::default(),
        }
    }

    pub fn model(&self) -> Option<&DriftModel> {
        self.model.as_ref()
    }

    pub fn set_model(&mut self, m: Option<DriftModel>) {
        self.model = m;
    }

    /// A completed shadow outage (ending at `t_end`); refits once enough are pooled.
    pub fn push_shadow(&mut self, t_end: f64, samples: Vec<DriftSample>) {
        self.stats.shadows_completed += 1;
        self.pool.push_back((t_end, samples));
        while self.pool.len() > self.cfg.pool {
            self.pool.pop_front();
        }
        if self.pool.len() >= self.cfg.min_shadows.max(2) {
            self.refit();
        }
    }

    fn refit(&mut self) {
        self.stats.refits += 1;
        let all: Vec<&[DriftSample]> = self.pool.iter().map(|(_, s)| s.as_slice()).collect();
        let h = (all.len() / 4).max(1);
        let test = &all[all.len() - h..];
        // Shadows overlap in time: train only on those that ended before the first held-back
        // one started, so the validation sees drift the fit has not.
        let test_start = self.pool[all.len() - h].0
            - self.pool[all.len() - h]
                .1
                .last()
                .map_or(0.0, |s| s.step.tau_s);
        let n_train = self
            .pool
            .iter()
            .take(all.len() - h)
            .filter(|(t_end, _)| *t_end <= test_start + 1e-6)
            .count();
        if n_train < 2 {
            self.stats.failed += 1;
            return;
        }
        let train = &all[..n_train];
        let Some(m) = fit(&self.cfg, train) else {
            self.stats.failed += 1;
            return;
        };
        let errs: Vec<(f64, f64, f64)> = test.iter().flat_map(|s| shadow_errors(&m, s)).collect();
        let rms = |f: &dyn Fn(&(f64, f64, f64)) -> f64| {
            (errs.iter().map(|e| f(e).powi(2)).sum::<f64>() / errs.len().max(1) as f64).sqrt()
        };
        let (with, none) = (rms(&|e| e.1), rms(&|e| e.2));
        self.stats.last_holdout_rms_m = with;
        self.stats.last_none_rms_m = none;
        if !(with.is_finite() && with < self.cfg.accept_ratio * none) {
            self.stats.rejected += 1;
            return;
        }
        let Some(full) = fit(&self.cfg, &all) else {
            self.stats.failed += 1;
            return;
        };
        let growth = rms(&|e| e.1 / e.0.max(1.0));
        self.model = Some(DriftModel {
            model: full,
            fitted_at: self.pool.back().map_or(f64::NAN, |p| p.0),
            shadows: all.len(),
            holdout_rms_m: with,
            none_rms_m: none,
            growth_mps: growth.max(0.005),
        });
        self.stats.accepted += 1;
    }
}

/// The cumulative drift prediction from an anchor.
#[derive(Debug, Clone)]
pub struct DriftPredictor {
    model: FosModel,
    cum: [f64; 2],
    cols: Vec<[f64; 1]>,
}

impl DriftPredictor {
    pub fn new(model: FosModel) -> Self {
        DriftPredictor {
            model,
            cum: [0.0; 2],
            cols: vec![[0.0]; N_REG],
        }
    }

    /// Predicted e = P_DR − P_ref after this tick, (north, east) m.
    pub fn step(&mut self, s: &Step) -> [f64; 2] {
        let r = s.regressors();
        for (axis, cum) in self.cum.iter_mut().enumerate() {
            for (c, rj) in self.cols.iter_mut().zip(&r) {
                c[0] = rj[axis];
            }
            let inputs: Vec<&[f64]> = self.cols.iter().map(|c| c.as_slice()).collect();
            *cum += self.model.predict_at(&inputs, &[0.0], 0);
        }
        self.cum
    }

    pub fn current(&self) -> [f64; 2] {
        self.cum
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> DriftConfig {
        DriftConfig {
            pool: 16,
            min_shadows: 4,
            max_terms: 6,
            noise_factor: 4.0,
            accept_ratio: 0.9,
        }
    }

    /// A dead-reckoned track whose error has a known systematic part: a 0.8 % scale error and a
    /// residual gyro scale factor of 1.5 % (heading error 0.015·Δψ), plus a random initial
    /// heading error per shadow and white reference noise.
    fn shadow(seed: u64, len: usize, psi_err0: f64, noise: f64) -> Vec<DriftSample> {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let nd = Normal::new(0.0, noise).unwrap();
        let mut psi = seed as f64;
        let psi0 = psi;
        let mut prev_noise = [0.0; 2];
        (0..len)
            .map(|i| {
                // Blocks of straight driving and 90° turns.
                let w = if (i / 12) % 2 == 1 { 0.13 } else { 0.0 };
                let w = if (i / 24 + seed as usize).is_multiple_of(2) {
                    w
                } else {
                    -w
                };
                psi += w;
                let v = 9.0;
                let d = [v * psi.cos(), v * psi.sin()];
                let phi = psi_err0 + 0.015 * (psi - psi0);
                let nz = [nd.sample(&mut rng), nd.sample(&mut rng)];
                let de = [
                    0.008 * d[0] - phi * d[1] + nz[0] - prev_noise[0],
                    0.008 * d[1] + phi * d[0] + nz[1] - prev_noise[1],
                ];
                prev_noise = nz;
                DriftSample {
                    step: Step {
                        d_ne_m: d,
                        tau_s: (i + 1) as f64,
                        dpsi_rad: psi - psi0,
                        psi_rad: psi,
                        step_dpsi_rad: w,
                        dt_s: 1.0,
                    },
                    de_ne_m: de,
                }
            })
            .collect()
    }

    #[test]
    fn learns_a_scale_and_gyro_scale_error_and_predicts_a_ten_minute_outage() {
        let mut l = DriftLearner::new(cfg());
        for k in 0..8u64 {
            let e0 = 0.002 * ((k % 3) as f64 - 1.0);
            l.push_shadow(k as f64 * 120.0, shadow(k + 1, 120, e0, 0.3));
        }
        let m = l
            .model()
            .cloned()
            .unwrap_or_else(|| panic!("{:?}", l.stats));
        let terms = m.model.term_strings();
        // x1 = d (scale), x3 = Δψ·J·d (gyro scale factor), in the module's 1-based names.
        let coef = |name: &str| {
            terms
                .iter()
                .position(|t| t == name)
                .map(|i| m.model.coefs[i])
                .unwrap_or_else(|| panic!("{name} not selected: {terms:?}"))
        };
        assert!(
            (coef("x1(n)") - 0.008).abs() < 5e-4,
            "{terms:?} {:?}",
            m.model.coefs
        );
        assert!(
            (coef("x3(n)") - 0.015).abs() < 1.5e-3,
            "{terms:?} {:?}",
            m.model.coefs
        );
        // A 10-min outage with no initial heading error: the uncorrected drift is tens of
        // metres; the prediction must remove nearly all of it.
        let test = shadow(99, 600, 0.0, 0.0);
        let errs = shadow_errors(&m.model, &test);
        let (_, with, none) = errs.last().copied().unwrap();
        assert!(none > 30.0, "uncorrected drift {none} m");
        assert!(with < 0.1 * none, "with {with} m vs none {none} m");
    }

    #[test]
    fn pure_noise_drift_is_not_modelled() {
        // The DR error is a random walk of the reference noise only: no candidate explains it,
        // and whatever is fitted must not be accepted unless it beat no correction.
        let mut l = DriftLearner::new(cfg());
        for k in 0..12u64 {
            let mut s = shadow(k + 1, 120, 0.0, 0.5);
            // Remove the systematic part: keep only the noise increments.
            for x in &mut s {
                let d = x.step.d_ne_m;
                let phi = 0.015 * x.step.dpsi_rad;
                x.de_ne_m[0] -= 0.008 * d[0] - phi * d[1];
                x.de_ne_m[1] -= 0.008 * d[1] + phi * d[0];
            }
            l.push_shadow(k as f64 * 120.0, s);
        }
        assert!(l.stats.refits > 0);
        if let Some(m) = l.model() {
            assert!(m.holdout_rms_m < 0.9 * m.none_rms_m, "{m:?}");
        }
        assert_eq!(
            l.stats.refits,
            l.stats.accepted + l.stats.rejected + l.stats.failed
        );
    }
}
