//! The GNSS time offset τ: how far the bus clock (CAN timestamps, the navigator's time base) is
//! from the GNSS time tag of a fix, so a fix tagged `t_fix` describes the car at bus time
//! `t_fix + τ`.
//!
//! Loggers and gateways stamp CAN frames with the host clock. When that clock is disciplined by
//! the NMEA stream (as on the comma2k19 logger), it runs behind GNSS time by the receiver's output
//! latency, typically 50–150 ms; a mis-set clock can be any value. At 20 m/s 85 ms is 1.7 m of
//! along-track error on every fix, which no position noise model absorbs honestly.
//!
//! τ is estimated online as an error state of the EKF (`idx::TAU`, a random constant with a
//! small random walk). A fix compared with the mechanization at `t_fix + τ̂` has the innovation
//! `v·δτ + δp`, so the position rows carry `H = v` (ENU, in the filter's angular units): a
//! constant position error and an odometer scale error look different from `v(t)·δτ` as soon
//! as the speed changes. Only the position rows observe τ: a receiver's Doppler velocity has its
//! own, different latency (measured on the RAV4 drive: −140 ms for speed vs −85 ms for
//! position), and using it would bias τ toward the velocity latency.
//!
//! The estimate is seeded from the persisted state when present, otherwise from the configured
//! `gnss.time_offset_s`; with `gnss.estimate_time_offset = false` the configured value is used
//! as is.

use serde::{Deserialize, Serialize};

use super::config::GnssConfig;
use super::earth::{r_m, r_n};
use super::riss::RissState;

/// Where the current offset came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OffsetSource {
    /// `gnss.time_offset_s`, held fixed.
    Configured,
    /// Estimated online, started from the configured value.
    Estimated,
    /// Estimated online, started from a persisted estimate.
    EstimatedFromState,
}

/// What `summary.json`, `nav_state.json` and `/metrics` report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClockOffsetReport {
    /// τ: bus time − GNSS time tag of a fix, s.
    pub offset_s: f64,
    /// 1-sigma of the estimate, s (the configured σ when held fixed).
    pub sigma_s: f64,
    pub source: OffsetSource,
    /// Fixes that contributed (accepted GNSS position updates while estimating).
    pub updates: u64,
}

/// The offset and its bookkeeping; its uncertainty lives in the EKF.
#[derive(Debug, Clone, PartialEq)]
pub struct ClockOffset {
    offset_s: f64,
    initial_sigma_s: f64,
    max_abs_s: f64,
    source: OffsetSource,
    updates: u64,
}

impl ClockOffset {
    pub fn new(cfg: &GnssConfig) -> Self {
        let offset_s = if cfg.time_offset_s.is_finite() {
            cfg.time_offset_s
        } else {
            0.0
        };
        ClockOffset {
            offset_s,
            initial_sigma_s: cfg.time_offset_sigma_s,
            max_abs_s: cfg.max_time_offset_s,
            source: if cfg.estimate_time_offset {
                OffsetSource::Estimated
            } else {
                OffsetSource::Configured
            },
            updates: 0,
        }
    }

    pub fn estimating(&self) -> bool {
        self.source != OffsetSource::Configured
    }

    /// Seed from a persisted estimate (ignored when the offset is configured, or implausible).
    pub fn seed(&mut self, offset_s: Option<f64>, sigma_s: Option<f64>) {
        if !self.estimating() {
            return;
        }
        if let Some(o) = offset_s.filter(|o| o.is_finite() && o.abs() <= self.max_abs_s) {
            self.offset_s = o;
            self.source = OffsetSource::EstimatedFromState;
            if let Some(s) = sigma_s.filter(|s| s.is_finite() && *s > 0.0) {
                // A restart may come with a different logger or receiver load: never trust a
                // persisted value to better than 5 ms.
                self.initial_sigma_s = s.max(0.005).min(self.initial_sigma_s);
            }
        }
    }

    pub fn offset_s(&self) -> f64 {
        self.offset_s
    }

    /// Initial variance of the EKF state (0 when the offset is held fixed).
    pub fn initial_variance(&self) -> f64 {
        if self.estimating() {
            self.initial_sigma_s * self.initial_sigma_s
        } else {
            0.0
        }
    }

    /// Bus time of a fix tagged `t_tag` (GNSS time or the fallback base).
    pub fn bus_time(&self, t_tag: f64) -> f64 {
        t_tag + self.offset_s
    }

    /// ∂δz/∂δτ of the (lat, lon, h) rows of a GNSS position update at state `s`.
    pub fn position_jacobian(s: &RissState) -> [f64; 3] {
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
        [s.v_n / rm_h, s.v_e / rn_h, s.v_u]
    }

    /// Closed-loop feedback of the δτ estimate (τ ← τ − δτ̂), bounded to the plausible range.
    pub fn feedback(&mut self, d_tau_s: f64, from_gnss: bool) {
        if !self.estimating() || !d_tau_s.is_finite() {
            return;
        }
        self.offset_s = (self.offset_s - d_tau_s).clamp(-self.max_abs_s, self.max_abs_s);
        if from_gnss {
            self.updates += 1;
        }
    }

    pub fn report(&self, sigma_s: Option<f64>) -> ClockOffsetReport {
        ClockOffsetReport {
            offset_s: self.offset_s,
            sigma_s: sigma_s.unwrap_or(self.initial_sigma_s),
            source: self.source,
            updates: self.updates,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configured_offset_is_held_and_not_seeded() {
        let cfg = GnssConfig {
            time_offset_s: -0.08,
            estimate_time_offset: false,
            ..GnssConfig::default()
        };
        let mut c = ClockOffset::new(&cfg);
        c.seed(Some(0.2), Some(0.01));
        c.feedback(0.05, true);
        assert_eq!(c.offset_s(), -0.08);
        assert_eq!(c.initial_variance(), 0.0);
        assert_eq!(c.bus_time(100.0), 100.0 - 0.08);
    }

    #[test]
    fn estimate_is_seeded_corrected_and_bounded() {
        let cfg = GnssConfig::default();
        let mut c = ClockOffset::new(&cfg);
        c.seed(Some(-0.09), Some(0.002));
        assert_eq!(c.report(None).source, OffsetSource::EstimatedFromState);
        assert!((c.initial_variance() - 0.005f64.powi(2)).abs() < 1e-12);
        // δτ = τ_est − τ_true = +0.01 → τ decreases.
        c.feedback(0.01, true);
        assert!((c.offset_s() + 0.10).abs() < 1e-12);
        c.feedback(-10.0, true);
        assert_eq!(c.offset_s(), cfg.max_time_offset_s);
        // An implausible persisted value is ignored.
        let mut d = ClockOffset::new(&cfg);
        d.seed(Some(7.0), None);
        assert_eq!(d.report(None).source, OffsetSource::Estimated);
    }

    #[test]
    fn jacobian_is_the_velocity_in_filter_units() {
        let s = RissState {
            lat_rad: 0.6,
            v_e: 3.0,
            v_n: 4.0,
            v_u: 0.5,
            ..RissState::default()
        };
        let j = ClockOffset::position_jacobian(&s);
        let rm = r_m(0.6);
        let rn = r_n(0.6) * 0.6f64.cos();
        assert!((j[0] * rm - 4.0).abs() < 1e-9);
        assert!((j[1] * rn - 3.0).abs() < 1e-9);
        assert_eq!(j[2], 0.5);
    }
}
