//! Decimation of per-sample azimuths into at most `update_rate_hz` measurements.
//!
//! Samples of one interval are averaged as unit vectors (azimuths wrap). During a turn the heading
//! changes within the interval, so each sample is first carried to the interval's mean time with its
//! own yaw rate (`dA/dt = −ω_z`: azimuth is clockwise, ω_z counter-clockwise); what spread remains
//! is noise or disturbance and enters the emitted σ:
//! `σ² = mean(σ_i²) + σ_spread²`, `σ_spread = √(−2 ln R̄)` (circular standard deviation). The
//! per-sample σ_i are not divided by √n: the dominant errors (calibration residual, local
//! disturbances, declination) are common to all samples of an interval.

use super::azimuth::wrap_2pi;
use super::MagAzimuth;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    t: f64,
    azimuth_rad: f64,
    sigma_rad: f64,
    yaw_rate_rps: f64,
}

/// Accumulates accepted samples of the current interval.
#[derive(Debug, Clone)]
pub struct Decimator {
    interval_s: f64,
    samples: Vec<Sample>,
}

impl Decimator {
    pub fn new(update_rate_hz: f64) -> Self {
        let interval_s = if update_rate_hz.is_finite() && update_rate_hz > 0.0 {
            1.0 / update_rate_hz
        } else {
            1.0
        };
        Decimator {
            interval_s,
            samples: Vec::new(),
        }
    }

    pub fn interval_s(&self) -> f64 {
        self.interval_s
    }

    /// True when a sample at `t` no longer belongs to the open interval.
    pub fn due(&self, t: f64) -> bool {
        self.samples
            .first()
            .is_some_and(|s| t - s.t >= self.interval_s)
    }

    pub fn add(&mut self, t: f64, azimuth_rad: f64, sigma_rad: f64, yaw_rate_rps: f64) {
        self.samples.push(Sample {
            t,
            azimuth_rad,
            sigma_rad,
            yaw_rate_rps,
        });
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    pub fn clear(&mut self) {
        self.samples.clear();
    }

    /// Close the interval; `None` (and the samples dropped) if it has fewer than `min_samples`.
    pub fn flush(&mut self, min_samples: usize) -> Option<MagAzimuth> {
        let n = self.samples.len();
        if n == 0 {
            return None;
        }
        if n < min_samples.max(1) {
            self.samples.clear();
            return None;
        }
        let t_ref = self.samples.iter().map(|s| s.t).sum::<f64>() / n as f64;
        let (mut s_sum, mut c_sum, mut var_sum) = (0.0, 0.0, 0.0);
        for s in &self.samples {
            let a = s.azimuth_rad - s.yaw_rate_rps * (t_ref - s.t);
            s_sum += a.sin();
            c_sum += a.cos();
            var_sum += s.sigma_rad * s.sigma_rad;
        }
        self.samples.clear();
        let r_bar = (s_sum.hypot(c_sum) / n as f64).clamp(1e-12, 1.0);
        let spread_var = -2.0 * r_bar.ln();
        Some(MagAzimuth {
            t: t_ref,
            azimuth_rad: wrap_2pi(s_sum.atan2(c_sum)),
            sigma_rad: (var_sum / n as f64 + spread_var).sqrt(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::mag::azimuth::wrap_pi;

    #[test]
    fn averages_across_north_and_through_turns() {
        let mut d = Decimator::new(1.0);
        // Headings around north: 359°, 1°, 359°, 1° → 0°.
        for (i, a) in [359.0f64, 1.0, 359.0, 1.0].iter().enumerate() {
            d.add(i as f64 * 0.1, a.to_radians(), 0.01, 0.0);
        }
        let m = d.flush(1).unwrap();
        assert!(wrap_pi(m.azimuth_rad).abs() < 1e-9);
        assert!((m.t - 0.15).abs() < 1e-12);
        // A turn left at 20°/s (ω_z = +20°/s, azimuth decreasing): exact samples give the azimuth
        // at the mean time with no spread.
        let w = 20f64.to_radians();
        for i in 0..50 {
            let t = 10.0 + i as f64 * 0.02;
            d.add(t, wrap_2pi(1.0 - w * (t - 10.0)), 0.02, w);
        }
        let m = d.flush(10).unwrap();
        let want = 1.0 - w * (m.t - 10.0);
        assert!(wrap_pi(m.azimuth_rad - want).abs() < 1e-9);
        assert!((m.sigma_rad - 0.02).abs() < 1e-6);
    }

    #[test]
    fn spread_inflates_sigma_and_sparse_intervals_are_dropped() {
        let mut d = Decimator::new(2.0);
        assert_eq!(d.interval_s(), 0.5);
        for (i, a) in [-10.0f64, 10.0].iter().enumerate() {
            d.add(i as f64 * 0.1, a.to_radians(), 0.0, 0.0);
        }
        assert!(!d.due(0.4));
        assert!(d.due(0.5));
        let m = d.flush(1).unwrap();
        // Circular sd of ±10°: √(−2 ln cos 10°) ≈ 10.0°.
        assert!((m.sigma_rad.to_degrees() - 10.0).abs() < 0.1);
        d.add(1.0, 0.0, 0.0, 0.0);
        assert!(d.flush(2).is_none());
        assert!(d.flush(1).is_none());
    }
}
