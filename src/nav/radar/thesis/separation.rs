//! ACC separation-time positioning (spec §5.3, thesis Eqs. 4.15-4.18, L3244-3334): the host's
//! travelled distance from the range to the lead vehicle under the ACC's constant time gap.
//!
//! - Concrete reading (default, spec §5.3 \[D\] / §8 row 22): Eq. 4.17 with `t = T_gap` solved for
//!   the host speed, `v_host = (R − d0)/T_gap − ½ v_rel`, and `Δd = v_host · Δt`. The thesis has
//!   `d0 = 0`; a real ACC keeps a standstill gap, so `d0` is a parameter (0 by default).
//! - Literal reading (option): Eq. 4.18, `Δd = v_rel · Δt`, the change of the gap itself.
//!
//! \[D\] Gap calibration (beyond the thesis, which assumes T_gap = 1 s, §8 row 24): while GNSS is
//! valid the filter's speed is known, so `R = d0 + T_gap · (v + ½ v_rel)` is a straight line
//! whose intercept and slope are fitted by exponentially-forgetting least squares with a weak
//! prior on the thesis values (T_gap = 1 s ± 0.5 s, d0 = 0 ± 5 m) that keeps the fit defined
//! while the speed barely varies. Its residual spread gives the radar speed's noise, which the
//! pipeline turns into the position update's uncertainty.

/// Which reading of Eqs. 4.17-4.18 turns the range into travelled distance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SeparationModel {
    /// `v_host = (R − d0)/T_gap − ½ v_rel`, `Δd = v_host·Δt`.
    #[default]
    Concrete,
    /// `Δd = v_rel·Δt` (Eq. 4.18 as printed).
    Literal,
}

/// The ACC spacing policy `R = d0 + T_gap · v`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GapModel {
    pub time_gap_s: f64,
    pub standstill_gap_m: f64,
}

impl Default for GapModel {
    fn default() -> Self {
        // Thesis L3269-3287: 1 s in urban congestion; no standstill gap.
        Self {
            time_gap_s: 1.0,
            standstill_gap_m: 0.0,
        }
    }
}

/// Host speed from the range and relative speed (concrete reading), m/s. `None` for a
/// non-positive time gap or non-finite input.
pub fn host_speed_mps(range_m: f64, rel_speed_mps: f64, gap: &GapModel) -> Option<f64> {
    let v = (range_m - gap.standstill_gap_m) / gap.time_gap_s - 0.5 * rel_speed_mps;
    (gap.time_gap_s > 0.0 && v.is_finite()).then_some(v)
}

/// Distance travelled over `dt_s` by the chosen reading, m.
pub fn step_distance_m(
    model: SeparationModel,
    range_m: f64,
    rel_speed_mps: f64,
    gap: &GapModel,
    dt_s: f64,
) -> Option<f64> {
    let d = match model {
        SeparationModel::Concrete => host_speed_mps(range_m, rel_speed_mps, gap)? * dt_s,
        SeparationModel::Literal => rel_speed_mps * dt_s,
    };
    d.is_finite().then_some(d)
}

/// Online fit of the spacing policy against the filter's speed (GNSS valid).
#[derive(Debug, Clone)]
pub struct GapCalibration {
    prior: GapModel,
    /// Forgetting time constant, s.
    tau_s: f64,
    // Weighted sums of 1, u, u², R, uR, R² (u = v + ½ v_rel).
    s: [f64; 6],
}

const PRIOR_SIGMA_T_S: f64 = 0.5;
const PRIOR_SIGMA_D0_M: f64 = 5.0;

impl GapCalibration {
    pub fn new(prior: GapModel, tau_s: f64) -> Self {
        Self {
            prior,
            tau_s: tau_s.max(1.0),
            s: [0.0; 6],
        }
    }

    /// Samples in the fit (effective, after forgetting).
    pub fn weight(&self) -> f64 {
        self.s[0]
    }

    /// Adds one cycle: range, relative speed, the host speed from the filter, cycle length.
    pub fn push(&mut self, range_m: f64, rel_speed_mps: f64, host_speed_mps: f64, dt_s: f64) {
        let u = host_speed_mps + 0.5 * rel_speed_mps;
        if !(u.is_finite() && range_m.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let f = (-dt_s / self.tau_s).exp();
        for v in self.s.iter_mut() {
            *v *= f;
        }
        let r = range_m;
        let add = [1.0, u, u * u, r, u * r, r * r];
        for (v, a) in self.s.iter_mut().zip(add) {
            *v += a;
        }
    }

    /// Residual spread of the range about the fitted line, m (prior-free; `None` before
    /// a handful of samples).
    fn fit(&self) -> (GapModel, Option<f64>) {
        let [n, su, suu, sr, sur, srr] = self.s;
        // Normal equations for (d0, T) with the prior as pseudo-observations, in units where
        // the measurement sigma is 1 m: the prior weights are 1/σ² relative to it.
        let (wd, wt) = (
            1.0 / PRIOR_SIGMA_D0_M.powi(2),
            1.0 / PRIOR_SIGMA_T_S.powi(2),
        );
        let a11 = n + wd;
        let a12 = su;
        let a22 = suu + wt;
        let b1 = sr + wd * self.prior.standstill_gap_m;
        let b2 = sur + wt * self.prior.time_gap_s;
        let det = a11 * a22 - a12 * a12;
        if !(det.is_finite() && det > 1e-12) {
            return (self.prior, None);
        }
        let d0 = (a22 * b1 - a12 * b2) / det;
        let t = (a11 * b2 - a12 * b1) / det;
        if !(t.is_finite() && t > 0.1 && d0.is_finite()) {
            return (self.prior, None);
        }
        let model = GapModel {
            time_gap_s: t,
            standstill_gap_m: d0,
        };
        let sigma = (n > 10.0).then(|| {
            // Σ(R − d0 − T u)² from the sums.
            let ss =
                srr - 2.0 * d0 * sr - 2.0 * t * sur + n * d0 * d0 + 2.0 * d0 * t * su + t * t * suu;
            (ss.max(0.0) / n).sqrt()
        });
        (model, sigma)
    }

    /// The calibrated spacing policy (the prior until data arrive).
    pub fn model(&self) -> GapModel {
        self.fit().0
    }

    /// Noise of the radar-derived host speed, m/s: the range residual over T_gap.
    pub fn speed_sigma_mps(&self) -> Option<f64> {
        let (m, s) = self.fit();
        s.map(|s| s / m.time_gap_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_gap_lead_at_known_speed_gives_the_host_speed() {
        // Both cars at 15 m/s, 1 s gap: R = 15 m, v_rel = 0 → v_host = 15 m/s; over 0.05 s
        // the host travels 0.75 m.
        let gap = GapModel::default();
        assert_eq!(host_speed_mps(15.0, 0.0, &gap), Some(15.0));
        let d = step_distance_m(SeparationModel::Concrete, 15.0, 0.0, &gap, 0.05).unwrap();
        assert!((d - 0.75).abs() < 1e-12);
        // The literal reading moves the host by the gap change only: nothing at v_rel = 0.
        assert_eq!(
            step_distance_m(SeparationModel::Literal, 15.0, 0.0, &gap, 0.05),
            Some(0.0)
        );
        // Eq. 4.17 check: with the lead pulling away at 2 m/s, d = v0 t + ½ v_r t, so at
        // d = 16 m, t = 1 s, v0 = 15 m/s.
        assert!((host_speed_mps(16.0, 2.0, &gap).unwrap() - 15.0).abs() < 1e-12);
        // A 2 s gap with a 3 m standstill gap: R = 3 + 2·20 = 43 m → 20 m/s.
        let acc = GapModel {
            time_gap_s: 2.0,
            standstill_gap_m: 3.0,
        };
        assert!((host_speed_mps(43.0, 0.0, &acc).unwrap() - 20.0).abs() < 1e-12);
        assert!(host_speed_mps(
            10.0,
            0.0,
            &GapModel {
                time_gap_s: 0.0,
                standstill_gap_m: 0.0
            }
        )
        .is_none());
        assert!(host_speed_mps(f64::NAN, 0.0, &gap).is_none());
    }

    #[test]
    fn calibration_recovers_the_spacing_policy_from_a_speed_profile() {
        // The lead follows R = 3 m + 1.4 s·(v + ½ v_rel) while the host's speed ramps 8 → 20 m/s
        // (a highway on-ramp); a deterministic ±0.2 m wiggle stands in for range noise.
        let mut cal = GapCalibration::new(GapModel::default(), 120.0);
        for i in 0..1200 {
            let t = i as f64 * 0.05;
            let v = 8.0 + 12.0 * (t / 60.0);
            let rel = 0.3 * (t * 0.7).sin();
            let r = 3.0 + 1.4 * (v + 0.5 * rel) + 0.2 * (t * 5.3).sin();
            cal.push(r, rel, v, 0.05);
        }
        let m = cal.model();
        assert!((m.time_gap_s - 1.4).abs() < 0.01, "{m:?}");
        assert!((m.standstill_gap_m - 3.0).abs() < 0.15, "{m:?}");
        // The residual is the 0.2 m sine: rms 0.2/√2 m → speed noise 0.101 m/s.
        let s = cal.speed_sigma_mps().unwrap();
        assert!((s - 0.2 / 2f64.sqrt() / 1.4).abs() < 0.01, "{s}");
        // Without data the prior (the thesis's 1 s, no standstill gap) is returned.
        let empty = GapCalibration::new(GapModel::default(), 120.0);
        assert_eq!(empty.model(), GapModel::default());
        assert!(empty.speed_sigma_mps().is_none());
    }

    #[test]
    fn constant_speed_calibration_stays_near_the_prior_slope() {
        // At one constant speed T and d0 cannot be separated: R = 21 m at 15 m/s fits T = 1.4,
        // d0 = 0 as well as T = 1, d0 = 6. The prior resolves it smoothly (no blow-up) and the
        // predicted range at that speed is right.
        let mut cal = GapCalibration::new(GapModel::default(), 120.0);
        for _ in 0..2000 {
            cal.push(21.0, 0.0, 15.0, 0.05);
        }
        let m = cal.model();
        let pred = m.standstill_gap_m + m.time_gap_s * 15.0;
        assert!((pred - 21.0).abs() < 0.05, "{m:?}");
        assert!(m.time_gap_s > 0.5 && m.time_gap_s < 1.6, "{m:?}");
    }
}
