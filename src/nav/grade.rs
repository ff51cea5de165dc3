//! Road grade (pitch) from GNSS height change over odometer distance, for cars whose
//! longitudinal accelerometer does not include gravity (`gravity = false` in the profile, or
//! detected by [`super::selfcal`]). Eq. 2.5, p = asin((f_y − a_od)/g), needs a specific-force
//! sensor; a kinematic acceleration (Toyota's ACCEL_X) gives p ≈ 0 on every hill, so the height
//! would not follow the road. Such a sensor must never be read for pitch.
//!
//! The grade is dh/ds over GNSS epochs at least [`MIN_BASE_M`] apart (10 Hz heights differ by
//! centimetres, so shorter bases are noise), low-passed with time constant `tau_s`. Without
//! GNSS it is held, relaxing towards level with `hold_tau_s`: a road keeps its grade for a few
//! hundred metres, not forever.

use serde::{Deserialize, Serialize};

/// Shortest distance between the two heights of one grade sample, m.
pub const MIN_BASE_M: f64 = 10.0;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GradeConfig {
    /// Low-pass time constant of the GNSS grade, s.
    pub tau_s: f64,
    /// Relaxation to level without GNSS, s.
    pub hold_tau_s: f64,
    /// |grade| is bounded to this (road vehicles), rad.
    pub max_pitch_rad: f64,
}

impl Default for GradeConfig {
    fn default() -> Self {
        GradeConfig {
            tau_s: 2.0,
            hold_tau_s: 30.0,
            max_pitch_rad: 0.25,
        }
    }
}

/// The grade estimator.
#[derive(Debug, Clone, PartialEq)]
pub struct Grade {
    cfg: GradeConfig,
    pitch_rad: f64,
    /// (bus time, height, odometer distance) of the base point.
    base: Option<(f64, f64, f64)>,
    t_last: Option<f64>,
    pub samples: u64,
}

impl Grade {
    pub fn new(cfg: GradeConfig) -> Self {
        Grade {
            cfg,
            pitch_rad: 0.0,
            base: None,
            t_last: None,
            samples: 0,
        }
    }

    /// A GNSS height at bus time `t` with the odometer distance travelled so far.
    pub fn push_height(&mut self, t: f64, h_m: f64, dist_m: f64) {
        if !h_m.is_finite() || !dist_m.is_finite() {
            return;
        }
        let Some((t0, h0, s0)) = self.base else {
            self.base = Some((t, h_m, dist_m));
            return;
        };
        let ds = dist_m - s0;
        if t - t0 > 5.0 || ds < 0.0 {
            // Stale base (outage, standstill) or reversing: start a new one.
            self.base = Some((t, h_m, dist_m));
            return;
        }
        if ds < MIN_BASE_M {
            return;
        }
        let p = ((h_m - h0) / ds)
            .atan()
            .clamp(-self.cfg.max_pitch_rad, self.cfg.max_pitch_rad);
        let dt = (t - t0).max(0.0);
        let alpha = if self.samples == 0 {
            1.0
        } else {
            1.0 - (-dt / self.cfg.tau_s.max(1e-3)).exp()
        };
        self.pitch_rad += alpha * (p - self.pitch_rad);
        self.samples += 1;
        self.base = Some((t, h_m, dist_m));
        self.t_last = Some(t);
    }

    /// Pitch at bus time `t`, rad (relaxed towards 0 since the last GNSS grade).
    pub fn pitch_rad(&self, t: f64) -> f64 {
        match self.t_last {
            Some(tl) if t > tl => {
                self.pitch_rad * (-(t - tl) / self.cfg.hold_tau_s.max(1e-3)).exp()
            }
            _ => self.pitch_rad,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grade_follows_a_climb_and_relaxes_without_gnss() {
        let mut g = Grade::new(GradeConfig::default());
        // 20 m/s up a 5 % grade, heights at 10 Hz with ±2 cm noise.
        for k in 0..200 {
            let t = k as f64 * 0.1;
            let s = 20.0 * t;
            let noise = 0.02 * if k % 2 == 0 { 1.0 } else { -1.0 };
            g.push_height(t, 100.0 + 0.05 * s + noise, s);
        }
        let p = g.pitch_rad(19.9);
        assert!((p - 0.05f64.atan()).abs() < 0.003, "{p}");
        let later = g.pitch_rad(19.9 + 30.0);
        assert!((later - p * (-1f64).exp()).abs() < 1e-9);
    }
}
