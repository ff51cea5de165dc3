//! Range-jump outlier removal (spec §5.2 step 3 \[D\], §8 row 27; thesis L3714-3750,
//! L4155-4161).
//!
//! Outliers are sudden returns that do not belong to the tracked object: an oncoming car or a
//! strong reflector taking over the track, a slot re-used for another object, or the false
//! ranges the thesis sees when the lead is lost in a turn. A sample is accepted when it lies
//! within `k · δR` (plus what the tracked rate can explain) of the prediction from the last
//! accepted sample; after `reset_after` consecutive rejections the track is taken to be a new
//! object and the gate restarts from the new range.

/// Gate parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JumpConfig {
    /// Allowed jump in range resolutions δR.
    pub k: f64,
    /// Range resolution δR, m.
    pub range_resolution_m: f64,
    /// Consecutive rejections after which the gate accepts the new level.
    pub reset_after: u32,
}

impl Default for JumpConfig {
    fn default() -> Self {
        Self {
            k: 2.0,
            range_resolution_m: 1.2,
            reset_after: 5,
        }
    }
}

/// The verdict on one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Jump {
    Accepted,
    /// Rejected as an outlier.
    Rejected,
    /// Too many rejections in a row: the track restarted at this sample.
    Restarted,
}

/// Per-track gate state.
#[derive(Debug, Clone, Default)]
pub struct JumpGate {
    last: Option<(f64, f64)>,
    rejected_run: u32,
}

impl JumpGate {
    /// Tests the range `range_m` at time `t` given the tracked range rate `rate_mps`.
    pub fn check(&mut self, cfg: &JumpConfig, t: f64, range_m: f64, rate_mps: f64) -> Jump {
        let Some((t0, r0)) = self.last else {
            self.last = Some((t, range_m));
            return Jump::Accepted;
        };
        let dt = (t - t0).max(0.0);
        let pred = r0
            + if rate_mps.is_finite() {
                rate_mps * dt
            } else {
                0.0
            };
        let tol = cfg.k * cfg.range_resolution_m;
        if (range_m - pred).abs() <= tol {
            self.last = Some((t, range_m));
            self.rejected_run = 0;
            return Jump::Accepted;
        }
        self.rejected_run += 1;
        if self.rejected_run >= cfg.reset_after.max(1) {
            self.last = Some((t, range_m));
            self.rejected_run = 0;
            return Jump::Restarted;
        }
        Jump::Rejected
    }

    pub fn clear(&mut self) {
        *self = Self::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn injected_spikes_are_rejected_and_a_lasting_change_restarts_the_track() {
        let cfg = JumpConfig::default();
        let mut g = JumpGate::default();
        let mut rejected = Vec::new();
        for i in 0..100 {
            let t = i as f64 * 0.05;
            let truth = 25.0 - 1.0 * t;
            // Spikes at i = 20, 21 (an oncoming car, +12 m) and 50 (a strong reflector, −8 m).
            let r = match i {
                20 | 21 => truth + 12.0,
                50 => truth - 8.0,
                _ => truth + 0.2 * ((i as f64) * 2.1).sin(),
            };
            if g.check(&cfg, t, r, -1.0) == Jump::Rejected {
                rejected.push(i);
            }
        }
        assert_eq!(rejected, vec![20, 21, 50]);
        // A slot handed to another object 30 m further: 4 rejections, then the new level.
        let mut out = Vec::new();
        for i in 100..110 {
            out.push(g.check(&cfg, i as f64 * 0.05, 45.0, 0.0));
        }
        assert_eq!(&out[..4], &[Jump::Rejected; 4]);
        assert_eq!(out[4], Jump::Restarted);
        assert!(out[5..].iter().all(|j| *j == Jump::Accepted));
    }

    #[test]
    fn non_finite_rate_does_not_poison_the_gate() {
        let cfg = JumpConfig::default();
        let mut g = JumpGate::default();
        assert_eq!(g.check(&cfg, 0.0, 10.0, f64::NAN), Jump::Accepted);
        assert_eq!(g.check(&cfg, 0.05, 10.1, f64::NAN), Jump::Accepted);
        assert_eq!(g.check(&cfg, 0.10, 30.0, f64::INFINITY), Jump::Rejected);
    }
}
