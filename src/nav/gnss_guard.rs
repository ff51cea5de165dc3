//! GNSS self-consistency (issue 11 item 3): is the receiver's track consistent with itself?
//!
//! A receiver reports position and, independently (Doppler), velocity. Between two fixes
//! `dt` apart the position must move by about the mean of the two velocities times `dt`; a
//! step (multipath lock, a spoofer's jump, a receiver reset) breaks that at one epoch, and a
//! slow spoofing drift that moves the position without the Doppler velocity breaks it a little
//! at every epoch. [`GnssGuard`] measures the residual `e = Δp − v̄·dt` of consecutive fixes:
//!
//! - **jump**: |e| above `jump_m` at one pair (on the real RAV4 drive |e| ≤ 0.20 m, the NMEA
//!   position resolution of 0.0001′);
//! - **drift**: |Σe| over the last `drift_window_s` above `drift_m` (on the real drive ≤ 1.0 m
//!   over 10 s). White position noise telescopes out of the sum, so the test sees the rate at
//!   which the position leaves its own velocity, not the noise.
//!
//! The guard never looks at the navigator's state: it judges the receiver alone, so a bad
//! dead-reckoning input cannot make GNSS look guilty. The navigator uses its verdict to decide
//! whom to believe when the gate rejects fixes (see [`super::integrity`]): after a jump or
//! during a drift GNSS is the suspect, and the filter re-anchors to it only once its track has
//! been self-consistent for `reanchor_min_s` while the gate kept rejecting it. A spoofer that
//! steers position and Doppler velocity consistently is not detected here (that needs the
//! odometer against GNSS speed over a long baseline).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::earth::{self, r_m, r_n};

/// Tuning of the GNSS consistency tests and of re-anchoring.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GuardConfig {
    /// A pair residual |Δp − v̄·dt| above this is a jump, m.
    pub jump_m: f64,
    /// Consecutive fixes further apart than this are not compared, s.
    pub max_pair_gap_s: f64,
    /// Window of the drift sum, s.
    pub drift_window_s: f64,
    /// |Σ residual| over the window above this flags a drift, m (cleared below half of it).
    pub drift_m: f64,
    /// The gate must have rejected a self-consistent GNSS track for this long after a jump or
    /// drift before the filter re-anchors to it, s.
    pub reanchor_min_s: f64,
}

impl Default for GuardConfig {
    fn default() -> Self {
        GuardConfig {
            jump_m: 3.0,
            max_pair_gap_s: 1.5,
            drift_window_s: 10.0,
            drift_m: 4.0,
            reanchor_min_s: 30.0,
        }
    }
}

impl GuardConfig {
    pub(super) fn validate(&self) -> Result<(), (&'static str, f64)> {
        for (name, v) in [
            ("guard.jump_m", self.jump_m),
            ("guard.max_pair_gap_s", self.max_pair_gap_s),
            ("guard.drift_window_s", self.drift_window_s),
            ("guard.drift_m", self.drift_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err((name, v));
            }
        }
        // "Re-anchor only on sustained evidence": a minimum below 30 s is refused.
        if !(self.reanchor_min_s.is_finite() && self.reanchor_min_s >= 30.0) {
            return Err(("guard.reanchor_min_s", self.reanchor_min_s));
        }
        Ok(())
    }
}

/// The verdict on one fix.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FixCheck {
    /// Pair residual against the previous fix, m (None: no comparable previous fix).
    pub residual_m: Option<f64>,
    pub jump: bool,
    /// |Σ residual| / window length, m/s, once the window holds at least half its length.
    pub drift_mps: Option<f64>,
    pub drifting: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Prev {
    t: f64,
    t_tag: f64,
    lat_rad: f64,
    lon_rad: f64,
    vel: Option<(f64, f64)>,
}

/// Counters (`summary.json` under `navigator.integrity.guard`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct GuardStats {
    pub pairs: u64,
    pub jumps: u64,
    /// Fixes checked while the drift flag was up.
    pub drift_fixes: u64,
    pub max_residual_m: f64,
    pub max_drift_mps: f64,
}

/// See the module docs.
#[derive(Debug, Clone)]
pub struct GnssGuard {
    cfg: GuardConfig,
    prev: Option<Prev>,
    /// (t, e_north, e_east) of the pairs inside the drift window.
    window: VecDeque<(f64, f64, f64)>,
    sum: (f64, f64),
    drifting: bool,
    last_jump_t: Option<f64>,
    last_drift_t: Option<f64>,
    stats: GuardStats,
}

impl GnssGuard {
    pub fn new(cfg: GuardConfig) -> Self {
        GnssGuard {
            cfg,
            prev: None,
            window: VecDeque::new(),
            sum: (0.0, 0.0),
            drifting: false,
            last_jump_t: None,
            last_drift_t: None,
            stats: GuardStats::default(),
        }
    }

    pub fn config(&self) -> &GuardConfig {
        &self.cfg
    }

    pub fn stats(&self) -> &GuardStats {
        &self.stats
    }

    pub fn drifting(&self) -> bool {
        self.drifting
    }

    pub fn last_jump_t(&self) -> Option<f64> {
        self.last_jump_t
    }

    /// Time of the latest evidence against the receiver (a jump, or a fix while drifting).
    pub fn last_inconsistent_t(&self) -> Option<f64> {
        match (self.last_jump_t, self.last_drift_t) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }

    /// Whether the receiver's track has been self-consistent for `reanchor_min_s` at `t`.
    pub fn consistent_long_enough(&self, t: f64) -> bool {
        self.last_inconsistent_t()
            .is_none_or(|ti| t - ti >= self.cfg.reanchor_min_s)
    }

    /// Checks one valid fix at bus time `t` with GNSS time tag `t_tag` (the pair interval is
    /// taken from the tags: the receiver's track is judged on its own clock, untouched by the
    /// bus-clock offset estimate): position (rad) and ENU velocity (E, N) if known.
    pub fn check(
        &mut self,
        t: f64,
        t_tag: f64,
        lat_rad: f64,
        lon_rad: f64,
        vel: Option<(f64, f64)>,
    ) -> FixCheck {
        let cur = Prev {
            t,
            t_tag,
            lat_rad,
            lon_rad,
            vel,
        };
        let prev = self.prev.replace(cur);
        let mut out = FixCheck::default();
        let Some(p) = prev else {
            return out;
        };
        let dt_tag = t_tag - p.t_tag;
        let dt = if dt_tag.is_finite() && (dt_tag - (t - p.t)).abs() < 0.5 {
            dt_tag
        } else {
            t - p.t
        };
        if !(dt > 0.0 && dt <= self.cfg.max_pair_gap_s) {
            // A gap (outage, reordering): the window no longer describes a continuous track.
            self.clear_window();
            return out;
        }
        let (Some((ve0, vn0)), Some((ve1, vn1))) = (p.vel, vel) else {
            return out;
        };
        let rm = r_m(p.lat_rad);
        let rn = r_n(p.lat_rad) * p.lat_rad.cos();
        let d_n = (lat_rad - p.lat_rad) * rm;
        let d_e = earth::wrap_pi(lon_rad - p.lon_rad) * rn;
        let e_n = d_n - 0.5 * (vn0 + vn1) * dt;
        let e_e = d_e - 0.5 * (ve0 + ve1) * dt;
        let r = e_n.hypot(e_e);
        if !r.is_finite() {
            return out;
        }
        self.stats.pairs += 1;
        self.stats.max_residual_m = self.stats.max_residual_m.max(r);
        out.residual_m = Some(r);
        if r > self.cfg.jump_m {
            // A step is one event: it must not also read as a drift for the next window.
            out.jump = true;
            self.stats.jumps += 1;
            self.last_jump_t = Some(t);
            self.clear_window();
            return out;
        }
        self.window.push_back((t, e_n, e_e));
        self.sum.0 += e_n;
        self.sum.1 += e_e;
        while self
            .window
            .front()
            .is_some_and(|w| t - w.0 > self.cfg.drift_window_s)
        {
            if let Some((_, a, b)) = self.window.pop_front() {
                self.sum.0 -= a;
                self.sum.1 -= b;
            }
        }
        let span = self.window.front().map_or(0.0, |w| t - w.0);
        if span >= 0.5 * self.cfg.drift_window_s {
            let s = self.sum.0.hypot(self.sum.1);
            let rate = s / span.max(1e-3);
            out.drift_mps = Some(rate);
            self.stats.max_drift_mps = self.stats.max_drift_mps.max(rate);
            if s > self.cfg.drift_m {
                self.drifting = true;
            } else if s < 0.5 * self.cfg.drift_m {
                self.drifting = false;
            }
        }
        if self.drifting {
            self.stats.drift_fixes += 1;
            self.last_drift_t = Some(t);
        }
        out.drifting = self.drifting;
        out
    }

    fn clear_window(&mut self) {
        self.window.clear();
        self.sum = (0.0, 0.0);
        self.drifting = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LAT0: f64 = 0.65;

    /// A straight track north-east at `v` m/s sampled at 10 Hz, position shifted by `shift(t)`
    /// (metres north) while the velocity stays the true one.
    fn run(v: f64, secs: f64, shift: impl Fn(f64) -> f64) -> (GnssGuard, Vec<FixCheck>) {
        let mut g = GnssGuard::new(GuardConfig::default());
        let (ve, vn) = (v * 0.6, v * 0.8);
        let rm = r_m(LAT0);
        let rn = r_n(LAT0) * LAT0.cos();
        let mut out = Vec::new();
        for k in 0..(secs * 10.0) as usize {
            let t = k as f64 * 0.1;
            let lat = LAT0 + (vn * t + shift(t)) / rm;
            let lon = 0.1 + ve * t / rn;
            out.push(g.check(t, t, lat, lon, Some((ve, vn))));
        }
        (g, out)
    }

    #[test]
    fn a_consistent_track_raises_nothing() {
        let (g, checks) = run(25.0, 60.0, |_| 0.0);
        assert_eq!(g.stats().jumps, 0);
        assert!(checks.iter().all(|c| !c.drifting));
        // Exact data: what remains is the test track's fixed east radius against the guard's
        // radius at each latitude (1.5 km of northing: < 1 mm).
        assert!(g.stats().max_residual_m < 1e-3, "{:?}", g.stats());
    }

    #[test]
    fn a_step_is_one_jump_at_each_edge() {
        let (g, checks) = run(25.0, 60.0, |t| {
            if (20.0..35.0).contains(&t) {
                20.0
            } else {
                0.0
            }
        });
        assert_eq!(g.stats().jumps, 2);
        let jumps: Vec<usize> = (0..checks.len()).filter(|&i| checks[i].jump).collect();
        assert_eq!(jumps, vec![200, 350]);
        assert!((checks[200].residual_m.unwrap_or(0.0) - 20.0).abs() < 1e-3);
        // Re-anchoring needs reanchor_min_s of consistency after the last jump.
        assert!(!g.consistent_long_enough(35.0 + 29.9));
        assert!(g.consistent_long_enough(35.0 + 30.0));
    }

    #[test]
    fn a_one_metre_per_second_drift_is_flagged_within_five_seconds() {
        let (g, checks) = run(25.0, 60.0, |t| (t - 20.0).max(0.0));
        assert_eq!(g.stats().jumps, 0, "1 m/s is no step");
        let first = checks
            .iter()
            .position(|c| c.drifting)
            .map(|i| i as f64 * 0.1);
        // Σe over the window reaches drift_m = 4 m 4 s after the drift starts.
        let first = first.unwrap_or(f64::NAN);
        assert!((24.0..24.3).contains(&first), "flagged at {first}");
        let rate = checks.last().and_then(|c| c.drift_mps).unwrap_or(0.0);
        assert!((rate - 1.0).abs() < 0.02, "rate {rate}");
    }

    #[test]
    fn gaps_and_missing_velocity_are_not_judged() {
        let mut g = GnssGuard::new(GuardConfig::default());
        assert_eq!(
            g.check(0.0, 0.0, LAT0, 0.1, Some((0.0, 20.0))),
            FixCheck::default()
        );
        // 5 s later, 100 m away: an outage, not a jump.
        let c = g.check(5.0, 5.0, LAT0 + 100.0 / r_m(LAT0), 0.1, Some((0.0, 20.0)));
        assert!(!c.jump && c.residual_m.is_none());
        let c = g.check(5.1, 5.1, LAT0 + 150.0 / r_m(LAT0), 0.1, None);
        assert!(!c.jump && c.residual_m.is_none());
        let c = g.check(5.2, 5.2, f64::NAN, 0.1, Some((0.0, 20.0)));
        assert!(!c.jump);
    }

    #[test]
    fn a_short_reanchor_minimum_is_refused() {
        let c = GuardConfig {
            reanchor_min_s: 10.0,
            ..GuardConfig::default()
        };
        assert_eq!(c.validate(), Err(("guard.reanchor_min_s", 10.0)));
        assert!(GuardConfig::default().validate().is_ok());
    }
}
