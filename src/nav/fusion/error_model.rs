//! The FOS model of EKF2's position error (spec §6.5, "P − δP"): a sliding training window
//! while GNSS is good, periodic refits validated on held-back samples, and the free-run
//! prediction ΔP* during an outage.
//!
//! Per axis c ∈ {N, E}, ΔP_c(n) = P2_c(n) − P1_c(n) (metres). Two \[D\] departures from the
//! spec's literal form, both because of what EKF2 is here (Mag/Rad/RISS whose radar aids are
//! Doppler velocity and landmark heading, so no position updates after its start):
//! - inputs: EKF2's own displacement over the last FOS step, x1 = dN2(n), x2 = dE2(n), not δP2
//!   (EKF2's a-posteriori position correction, identically zero without position updates).
//!   A heading error ψ and a scale error s of EKF2 make ΔP grow by s·dN2 − ψ·dE2 (north) and
//!   s·dE2 + ψ·dN2 (east) per step: FOS terms x1(n), x2(n).
//! - target: the increment y(n) = ΔP_c(n) − ΔP_c(n−1), so the MSE criterion and the stopping
//!   rules work on the scale of the error *growth*, not of EKF2's accumulated offset (hundreds
//!   of metres after a long drive, which would make every rule-2 threshold meaningless). The
//!   outage prediction sums the predicted increments from the last good ΔP; delayed
//!   increments y(n−k), products and a constant (a drift rate) remain candidates.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::nav::fos::{fos_search, CandidateSpec, FosModel, FosOptions};

/// Which formulation of the pipeline runs (`fos.anchor`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FosAnchor {
    /// The thesis's: EKF2 anchored once at its start, FOS models its error against EKF1 on a
    /// sliding window ([`ErrorModel`], spec §6.5).
    Once,
    /// EKF2 re-anchored to EKF1 for repeated shadow outages while GNSS is good; FOS learns the
    /// dead-reckoning drift (`super::shadow`).
    Shadow,
}

/// Settings of the FOS error model (`[fos]` in the navigator TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FosConfig {
    /// Training window, s (thesis: 1 min).
    pub window_s: f64,
    /// FOS sample rate, Hz (GNSS epochs; ΔP is only defined while GNSS is good).
    pub rate_hz: f64,
    /// Refit interval while GNSS is good, s.
    pub refit_s: f64,
    /// Held-back end of the window used to choose the delay model and to validate, s.
    pub holdout_s: f64,
    /// Delay models (l, k) tried: input delays 0..l, output delays 1..k (k = 0: no
    /// autoregressive terms). \[D\] The default starts with the input-only models: an AR model
    /// of smooth increments fits a 40 s window as well but extrapolates over minutes far worse
    /// than the physical terms (heading and scale error times EKF2's displacement), and on a
    /// tie the earlier model wins.
    pub delay_models: Vec<(usize, usize)>,
    /// Largest product order of the candidates.
    pub max_order: usize,
    /// Largest number of terms per axis, the constant included.
    pub max_terms: usize,
    /// Stopping rule 2 (MSE / mean(y²)).
    pub mse_ratio_threshold: f64,
    /// Stopping rule 3 factor (0 disables).
    pub noise_factor: f64,
    /// Guard: the prediction may move away from its start by at most `guard_factor` × the
    /// largest ΔP change over the window, extended linearly in time (× (1 + τ/window)), plus
    /// `guard_m_per_min` per minute of outage.
    pub guard_factor: f64,
    pub guard_m_per_min: f64,
    /// GNSS updates EKF2 still receives after its initialization, s (it is then left alone,
    /// so FOS learns its drift).
    pub ekf2_gnss_s: f64,
    /// EKF2 uses the magnetometer (Mag/Rad/RISS) or not (Rad/RISS).
    pub ekf2_mag: bool,
    /// The formulation (see [`FosAnchor`]).
    pub anchor: FosAnchor,
    /// `shadow`: length of one shadow outage, s, and the interval between their starts (they
    /// overlap when shorter than the length).
    pub shadow_s: f64,
    pub shadow_every_s: f64,
    /// `shadow`: contiguous GNSS time before the first shadow of a segment, s (EKF1's biases
    /// settle after a start or an outage).
    pub shadow_warmup_s: f64,
    /// `shadow`: completed shadows pooled for a fit, and needed before the first one.
    pub shadow_pool: usize,
    pub shadow_min: usize,
    /// `shadow`: a model is kept only if it cuts the held-back shadows' RMS drift to this
    /// fraction of no correction.
    pub shadow_accept_ratio: f64,
}

impl Default for FosConfig {
    fn default() -> Self {
        FosConfig {
            window_s: 60.0,
            rate_hz: 1.0,
            refit_s: 10.0,
            holdout_s: 20.0,
            delay_models: vec![(0, 0), (1, 0), (1, 1), (2, 2)],
            max_order: 2,
            max_terms: 8,
            mse_ratio_threshold: 1e-6,
            noise_factor: 4.0,
            guard_factor: 3.0,
            guard_m_per_min: 10.0,
            ekf2_gnss_s: 120.0,
            ekf2_mag: true,
            anchor: FosAnchor::Shadow,
            shadow_s: 120.0,
            shadow_every_s: 30.0,
            shadow_warmup_s: 60.0,
            shadow_pool: 16,
            shadow_min: 4,
            shadow_accept_ratio: 0.9,
        }
    }
}

impl FosConfig {
    pub fn validate(&self) -> Result<(), crate::nav::NavConfigError> {
        use crate::nav::NavConfigError::Invalid;
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Invalid(name, v))
            }
        };
        pos("fos.window_s", self.window_s)?;
        pos("fos.rate_hz", self.rate_hz)?;
        pos("fos.refit_s", self.refit_s)?;
        pos("fos.holdout_s", self.holdout_s)?;
        pos("fos.guard_factor", self.guard_factor)?;
        pos("fos.guard_m_per_min", self.guard_m_per_min)?;
        if self.holdout_s >= self.window_s {
            return Err(Invalid("fos.holdout_s", self.holdout_s));
        }
        if self.delay_models.is_empty() {
            return Err(Invalid("fos.delay_models (count)", 0.0));
        }
        if self.max_terms == 0 || self.max_order == 0 {
            return Err(Invalid("fos.max_terms / fos.max_order", 0.0));
        }
        if self.ekf2_gnss_s.is_nan() || self.ekf2_gnss_s < 0.0 {
            return Err(Invalid("fos.ekf2_gnss_s", self.ekf2_gnss_s));
        }
        pos("fos.shadow_s", self.shadow_s)?;
        pos("fos.shadow_every_s", self.shadow_every_s)?;
        if self.shadow_s / self.shadow_every_s > 16.0 {
            // Each running shadow is a full navigator.
            return Err(Invalid(
                "fos.shadow_s / fos.shadow_every_s",
                self.shadow_s / self.shadow_every_s,
            ));
        }
        if self.shadow_warmup_s.is_nan() || self.shadow_warmup_s < 0.0 {
            return Err(Invalid("fos.shadow_warmup_s", self.shadow_warmup_s));
        }
        if self.shadow_min < 2 || self.shadow_pool < self.shadow_min {
            return Err(Invalid(
                "fos.shadow_min / fos.shadow_pool",
                self.shadow_min as f64,
            ));
        }
        if !(self.shadow_accept_ratio > 0.0 && self.shadow_accept_ratio <= 1.0) {
            return Err(Invalid("fos.shadow_accept_ratio", self.shadow_accept_ratio));
        }
        Ok(())
    }

    /// EKF1's system in the `shadow` formulation: every sensor (the fallback is then the best
    /// single EKF); a car without a magnetometer or radar runs it with what it has.
    pub fn ekf1_system(&self) -> crate::nav::SystemKind {
        if self.ekf2_mag {
            crate::nav::SystemKind::MagRadRissGnss
        } else {
            crate::nav::SystemKind::RadRissGnss
        }
    }

    pub fn window_samples(&self) -> usize {
        (self.window_s * self.rate_hz).round().max(4.0) as usize
    }
    fn holdout_samples(&self) -> usize {
        (self.holdout_s * self.rate_hz).round().max(2.0) as usize
    }
}

/// One training sample: ΔP = P2 − P1 and EKF2's displacement since the previous sample,
/// both (north, east) metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub t: f64,
    pub dp_ne_m: [f64; 2],
    pub d2_ne_m: [f64; 2],
}

/// A validated model: one FOS model per axis plus what the outage needs to start and to state
/// its uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxisModels {
    pub models: [FosModel; 2],
    /// Time of the last training sample.
    pub fitted_at: f64,
    /// Last training samples (seeds for the output delays; oldest first).
    pub seed: Vec<Sample>,
    /// Largest |ΔP − ΔP_first| over the window, per axis (for the guard).
    pub window_span_m: [f64; 2],
    /// Horizontal error growth on the held-back samples, m per second of prediction.
    pub growth_mps: f64,
    /// Held-back RMS of the model and of holding ΔP constant, m.
    pub holdout_rms_m: f64,
    pub hold_rms_m: f64,
}

/// Why the last refit did (not) produce a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RefitOutcome {
    Accepted,
    /// The model predicted the held-back samples no better than holding ΔP constant.
    WorseThanHold,
    /// FOS failed on the window (too few distinct samples, non-finite data).
    Failed,
}

/// Counters for the summary.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct FosStats {
    pub refits: u64,
    pub accepted: u64,
    pub worse_than_hold: u64,
    pub failed: u64,
    /// Outages that started with a model / without one (fell back to EKF1).
    pub outages_with_model: u64,
    pub outages_without_model: u64,
    /// Predictions abandoned by the guard.
    pub guard_trips: u64,
}

/// Training window and the current model.
#[derive(Debug, Clone)]
pub struct ErrorModel {
    cfg: FosConfig,
    window: VecDeque<Sample>,
    model: Option<AxisModels>,
    last_refit_t: f64,
    pub stats: FosStats,
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), e| (s + e * e, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

impl ErrorModel {
    pub fn new(cfg: FosConfig) -> Self {
        ErrorModel {
            cfg,
            window: VecDeque::new(),
            model: None,
            last_refit_t: f64::NEG_INFINITY,
            stats: FosStats::default(),
        }
    }

    pub fn model(&self) -> Option<&AxisModels> {
        self.model.as_ref()
    }

    pub fn set_model(&mut self, m: Option<AxisModels>) {
        self.model = m;
    }

    /// A sample while GNSS is good. A gap (an outage, a dropout) starts a new window: a model
    /// needs a full contiguous window (spec §6.5), otherwise the previous one is kept.
    pub fn push_good(&mut self, s: Sample) {
        let step = 1.0 / self.cfg.rate_hz;
        if self.window.back().is_some_and(|b| s.t - b.t > 1.5 * step) {
            self.window.clear();
        }
        self.window.push_back(s);
        let n_w = self.cfg.window_samples();
        while self.window.len() > n_w {
            self.window.pop_front();
        }
        if self.window.len() == n_w && s.t - self.last_refit_t >= self.cfg.refit_s - 1e-6 {
            self.last_refit_t = s.t;
            self.refit();
        }
    }

    /// Ends the current training segment (an outage begins).
    pub fn break_window(&mut self) {
        self.window.clear();
    }

    fn fit_axis(&self, samples: &[Sample], axis: usize, l: usize, k: usize) -> Option<FosModel> {
        let y: Vec<f64> = samples
            .windows(2)
            .map(|w| w[1].dp_ne_m[axis] - w[0].dp_ne_m[axis])
            .collect();
        let x1: Vec<f64> = samples[1..].iter().map(|s| s.d2_ne_m[0]).collect();
        let x2: Vec<f64> = samples[1..].iter().map(|s| s.d2_ne_m[1]).collect();
        let spec = CandidateSpec {
            n_inputs: 2,
            min_lag_in: 0,
            max_lag_in: l,
            max_lag_out: k,
            max_order: self.cfg.max_order,
            constant: true,
            sinusoids_rad_per_sample: Vec::new(),
            time_term: false,
        };
        let opts = FosOptions {
            max_terms: self.cfg.max_terms,
            mse_ratio_threshold: (self.cfg.mse_ratio_threshold > 0.0)
                .then_some(self.cfg.mse_ratio_threshold),
            noise_factor: (self.cfg.noise_factor > 0.0).then_some(self.cfg.noise_factor),
            ..FosOptions::default()
        };
        fos_search(&spec.terms(), &[&x1, &x2], &y, 0..y.len(), &opts)
            .ok()
            .map(|f| f.model)
            .filter(|m| m.coefs.iter().all(|c| c.is_finite()))
    }

    /// Free-run prediction errors of `models` on `test`, seeded with `seed` (per-sample
    /// horizontal error, metres).
    fn free_run_errors(models: &[FosModel; 2], seed: &[Sample], test: &[Sample]) -> Vec<f64> {
        let mut p = Predictor::new(models.clone(), seed);
        test.iter()
            .map(|s| {
                let d = p.step(s.d2_ne_m);
                (d[0] - s.dp_ne_m[0]).hypot(d[1] - s.dp_ne_m[1])
            })
            .collect()
    }

    fn refit(&mut self) {
        self.stats.refits += 1;
        let all: Vec<Sample> = self.window.iter().copied().collect();
        let h = self.cfg.holdout_samples().min(all.len() / 2);
        let (train, test) = all.split_at(all.len() - h);
        let hold_rms = rms(test.iter().map(|s| {
            let b = train[train.len() - 1].dp_ne_m;
            (s.dp_ne_m[0] - b[0]).hypot(s.dp_ne_m[1] - b[1])
        }));
        // Choose the delay model on the held-back end, as the thesis chooses on its second third.
        let mut best: Option<((usize, usize), f64, Vec<f64>)> = None;
        for &(l, k) in &self.cfg.delay_models {
            let (Some(mn), Some(me)) =
                (self.fit_axis(train, 0, l, k), self.fit_axis(train, 1, l, k))
            else {
                continue;
            };
            let models = [mn, me];
            let lag = models.iter().map(FosModel::max_lag).max().unwrap_or(0);
            if train.len() <= lag + 1 {
                continue;
            }
            let errs = Self::free_run_errors(&models, train, test);
            let r = rms(errs.iter().copied());
            if r.is_finite() && best.as_ref().is_none_or(|b| r < b.1) {
                best = Some(((l, k), r, errs));
            }
        }
        let Some(((l, k), holdout_rms, errs)) = best else {
            self.stats.failed += 1;
            return;
        };
        if holdout_rms >= hold_rms {
            self.stats.worse_than_hold += 1;
            return;
        }
        // Refit the chosen structure on the whole window.
        let (Some(mn), Some(me)) = (self.fit_axis(&all, 0, l, k), self.fit_axis(&all, 1, l, k))
        else {
            self.stats.failed += 1;
            return;
        };
        let growth = rms(errs
            .iter()
            .enumerate()
            .map(|(j, e)| e / (j + 1) as f64 * self.cfg.rate_hz));
        let first = all[0].dp_ne_m;
        let span = |a: usize| {
            all.iter()
                .map(|s| (s.dp_ne_m[a] - first[a]).abs())
                .fold(0.0, f64::max)
        };
        let keep = 16.min(all.len());
        self.model = Some(AxisModels {
            models: [mn, me],
            fitted_at: all[all.len() - 1].t,
            seed: all[all.len() - keep..].to_vec(),
            window_span_m: [span(0), span(1)],
            growth_mps: growth.max(0.01),
            holdout_rms_m: holdout_rms,
            hold_rms_m: hold_rms,
        });
        self.stats.accepted += 1;
    }

    /// Starts the outage prediction from the last good model, seeded with the latest training
    /// samples (those of the window that just ended when it is newer than the model).
    pub fn start_outage(&mut self) -> Option<OutagePredictor> {
        let Some(m) = self.model.as_ref() else {
            self.stats.outages_without_model += 1;
            return None;
        };
        self.stats.outages_with_model += 1;
        let recent: Vec<Sample> = self.window.iter().copied().collect();
        let lag = m.models.iter().map(FosModel::max_lag).max().unwrap_or(0);
        let seed = if recent.len() > lag + 1 {
            recent
        } else {
            m.seed.clone()
        };
        let start = seed[seed.len() - 1].dp_ne_m;
        Some(OutagePredictor {
            p: Predictor::new(m.models.clone(), &seed),
            start_dp: start,
            span_m: m.window_span_m,
            growth_mps: m.growth_mps,
            cfg_guard: (self.cfg.guard_factor, self.cfg.guard_m_per_min),
            window_s: self.cfg.window_s,
            steps: 0,
            rate_hz: self.cfg.rate_hz,
            tripped: false,
            last: start,
        })
    }
}

/// Free-run state of the two axis models: input and increment histories, and the running
/// ΔP level.
#[derive(Debug, Clone)]
struct Predictor {
    models: [FosModel; 2],
    x1: Vec<f64>,
    x2: Vec<f64>,
    inc: [Vec<f64>; 2],
    level: [f64; 2],
}

impl Predictor {
    fn new(models: [FosModel; 2], seed: &[Sample]) -> Self {
        let lag = models.iter().map(FosModel::max_lag).max().unwrap_or(0);
        let from = seed.len().saturating_sub(lag + 1);
        let s = &seed[from..];
        let inc = |a: usize| {
            s.windows(2)
                .map(|w| w[1].dp_ne_m[a] - w[0].dp_ne_m[a])
                .collect()
        };
        Predictor {
            models,
            x1: s.iter().skip(1).map(|v| v.d2_ne_m[0]).collect(),
            x2: s.iter().skip(1).map(|v| v.d2_ne_m[1]).collect(),
            inc: [inc(0), inc(1)],
            level: s.last().map_or([0.0; 2], |v| v.dp_ne_m),
        }
    }

    /// ΔP* for the next sample given EKF2's displacement over it.
    fn step(&mut self, d2_ne_m: [f64; 2]) -> [f64; 2] {
        self.x1.push(d2_ne_m[0]);
        self.x2.push(d2_ne_m[1]);
        let n = self.x1.len() - 1;
        for a in 0..2 {
            self.inc[a].push(0.0);
            let m = &self.models[a];
            let d = if n >= m.max_lag() {
                m.predict_at(&[&self.x1, &self.x2], &self.inc[a], n)
            } else {
                0.0
            };
            self.inc[a][n] = d;
            self.level[a] += d;
        }
        self.level
    }
}

/// The running prediction during one outage.
#[derive(Debug, Clone)]
pub struct OutagePredictor {
    p: Predictor,
    start_dp: [f64; 2],
    span_m: [f64; 2],
    growth_mps: f64,
    cfg_guard: (f64, f64),
    window_s: f64,
    steps: u64,
    rate_hz: f64,
    tripped: bool,
    last: [f64; 2],
}

impl OutagePredictor {
    /// Advances one FOS step; `None` once the guard has tripped (NaN, or ΔP* running away).
    pub fn step(&mut self, d2_ne_m: [f64; 2]) -> Option<[f64; 2]> {
        if self.tripped {
            return None;
        }
        self.steps += 1;
        let d = self.p.step(d2_ne_m);
        let tau_s = self.steps as f64 / self.rate_hz;
        // The window's change extended linearly over the outage, times the factor, plus a
        // margin per minute: a prediction beyond that is a runaway, not an error model.
        let ok = (0..2).all(|a| {
            let bound = self.cfg_guard.0 * self.span_m[a] * (1.0 + tau_s / self.window_s)
                + self.cfg_guard.1 * (tau_s / 60.0).max(1.0 / 60.0);
            d[a].is_finite() && (d[a] - self.start_dp[a]).abs() <= bound
        });
        if !ok {
            self.tripped = true;
            return None;
        }
        self.last = d;
        Some(d)
    }

    pub fn tripped(&self) -> bool {
        self.tripped
    }

    /// The latest ΔP* (north, east), metres.
    pub fn current(&self) -> [f64; 2] {
        self.last
    }

    /// Seconds of prediction so far.
    pub fn elapsed_s(&self) -> f64 {
        self.steps as f64 / self.rate_hz
    }

    /// 1-σ horizontal uncertainty the correction adds after `tau_s` of prediction, from the
    /// error growth measured on the held-back samples.
    pub fn sigma_m(&self, tau_s: f64) -> f64 {
        self.growth_mps * tau_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// EKF2 with a 2° heading error and a 1 % scale error driving a curvy path: ΔP follows
    /// the linear error model, so the fitted model must extrapolate it far past the window.
    fn drive(n: usize, psi: f64, s: f64) -> Vec<Sample> {
        let mut dp = [5.0, -3.0];
        (0..n)
            .map(|i| {
                let hdg = 0.02 * i as f64 + (0.05 * i as f64).sin();
                let v = 10.0;
                let d2 = [v * hdg.cos(), v * hdg.sin()];
                dp[0] += s * d2[0] - psi * d2[1];
                dp[1] += s * d2[1] + psi * d2[0];
                Sample {
                    t: i as f64,
                    dp_ne_m: dp,
                    d2_ne_m: d2,
                }
            })
            .collect()
    }

    #[test]
    fn learns_heading_and_scale_error_and_extrapolates_a_ten_minute_outage() {
        let data = drive(60 + 600, 2f64.to_radians(), 0.01);
        let mut em = ErrorModel::new(FosConfig::default());
        for s in &data[..60] {
            em.push_good(*s);
        }
        assert_eq!(em.stats.accepted, 1, "{:?}", em.stats);
        let mut p = em.start_outage().expect("model");
        let mut worst: f64 = 0.0;
        for s in &data[60..] {
            let d = p.step(s.d2_ne_m).expect("guard must not trip");
            worst = worst.max((d[0] - s.dp_ne_m[0]).hypot(d[1] - s.dp_ne_m[1]));
        }
        // 6 km driven: holding ΔP would be off by ~0.035·6000 ≈ 200 m.
        assert!(worst < 0.5, "worst {worst} m");
    }

    #[test]
    fn a_gap_shorter_than_the_window_keeps_the_previous_model() {
        let data = drive(200, 1f64.to_radians(), 0.0);
        let mut em = ErrorModel::new(FosConfig::default());
        for s in &data[..60] {
            em.push_good(*s);
        }
        let fitted = em.model().unwrap().fitted_at;
        // Outage, then only 30 s of GNSS before the next outage.
        em.break_window();
        for s in &data[100..130] {
            em.push_good(*s);
        }
        assert_eq!(em.model().unwrap().fitted_at, fitted);
        assert_eq!(em.stats.refits, 1);
        // The next outage is seeded from the fresh 30 s (not the stale window).
        let mut p = em.start_outage().unwrap();
        let d = p.step(data[130].d2_ne_m).unwrap();
        assert!(
            (d[0] - data[130].dp_ne_m[0]).abs() < 0.1,
            "{d:?} vs {:?}",
            data[130].dp_ne_m
        );
    }

    #[test]
    fn noise_only_windows_are_not_trusted_over_holding() {
        // ΔP is pure noise around a constant: no model beats holding on the held-back part
        // by construction often enough to be accepted every time; whatever is accepted must
        // have beaten holding.
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let nd = Normal::new(0.0, 1.0).unwrap();
        let mut em = ErrorModel::new(FosConfig::default());
        for i in 0..300 {
            em.push_good(Sample {
                t: i as f64,
                dp_ne_m: [nd.sample(&mut rng), nd.sample(&mut rng)],
                d2_ne_m: [10.0, 0.0],
            });
        }
        assert!(em.stats.refits >= 20);
        if let Some(m) = em.model() {
            assert!(m.holdout_rms_m < m.hold_rms_m);
        }
        assert_eq!(
            em.stats.refits,
            em.stats.accepted + em.stats.worse_than_hold + em.stats.failed
        );
    }

    #[test]
    fn guard_trips_on_a_runaway_prediction() {
        let data = drive(60, 1f64.to_radians(), 0.0);
        let mut em = ErrorModel::new(FosConfig::default());
        for s in &data {
            em.push_good(*s);
        }
        let mut m = em
            .model()
            .cloned()
            .unwrap_or_else(|| panic!("{:?}", em.stats));
        // An unstable model: increments doubling every step.
        for fm in &mut m.models {
            fm.terms = vec!["1".parse().unwrap(), "y(n-1)".parse().unwrap()];
            fm.coefs = vec![0.1, 2.0];
        }
        em.set_model(Some(m));
        em.break_window();
        let mut p = em.start_outage().unwrap();
        let mut tripped = false;
        for _ in 0..100 {
            if p.step([10.0, 0.0]).is_none() {
                tripped = true;
                break;
            }
        }
        assert!(tripped && p.tripped());
    }
}
