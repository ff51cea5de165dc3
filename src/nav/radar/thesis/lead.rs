//! In-lane lead selection (spec §5.2 step 3 for an object list; thesis L3752-3770, L4079-4084).
//!
//! The thesis takes the strongest return above its 60 dB threshold inside [0.5 m, 30 m]. An
//! object list reports every object, so the ACC's own rule applies: the lead is the nearest
//! object in the host's lane that moves with the traffic. \[D\] In the lane means the lateral
//! offset lies within `lateral_gate_m` of the predicted path (curvature from the yaw rate,
//! lateral = −κ·x²/2 with κ = ω/v, x right-positive); "moves with the traffic" means its ground
//! speed along the range, `v_host + v_rel`, is above `moving_min_mps` (stationary poles, parked
//! cars and oncoming cars are excluded), except near standstill, where a stopped lead is kept.
//! The score (the list's RSS proxy) must reach `min_score`. The current lead is kept while it
//! qualifies unless another candidate is nearer by more than `switch_margin_m` (no flicker
//! between two cars side by side).

/// Selection parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeadConfig {
    /// Valid range window, m (thesis: [0.5, 30] m for a 1 s gap in congestion; highway gaps are
    /// longer, so the default upper end is wider).
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Half-width of the lane gate around the predicted path, m.
    pub lateral_gate_m: f64,
    /// Least ground speed of a lead (along the range), m/s.
    pub moving_min_mps: f64,
    /// Below this host speed a stopped lead is accepted, m/s.
    pub standstill_mps: f64,
    /// Least score (RSS proxy; the thesis's detection threshold is 60 dB).
    pub min_score: f64,
    /// A new candidate must be this much nearer to replace the current lead, m.
    pub switch_margin_m: f64,
}

impl Default for LeadConfig {
    fn default() -> Self {
        Self {
            min_range_m: 0.5,
            max_range_m: 80.0,
            lateral_gate_m: 1.6,
            moving_min_mps: 2.0,
            standstill_mps: 3.0,
            min_score: 30.0,
            switch_margin_m: 5.0,
        }
    }
}

/// One track as the selector sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub id: u16,
    /// De-noised range, m.
    pub range_m: f64,
    pub lateral_m: f64,
    /// Relative speed, m/s, + = opening.
    pub rel_speed_mps: f64,
    pub score: Option<f64>,
}

/// Why a candidate is not the lead (counted by the pipeline).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NotLead {
    Range,
    Lane,
    Stationary,
    Oncoming,
    Score,
}

/// Lateral offset of the host's predicted path at range `x_m`, right-positive.
pub fn path_lateral_m(x_m: f64, speed_mps: f64, yaw_rate_rps: f64) -> f64 {
    if speed_mps.abs() < 1.0 || !yaw_rate_rps.is_finite() {
        return 0.0;
    }
    let kappa = yaw_rate_rps / speed_mps;
    -0.5 * kappa * x_m * x_m
}

impl LeadConfig {
    /// Whether `c` can be the lead, given the host's speed and yaw rate.
    pub fn qualifies(
        &self,
        c: &Candidate,
        speed_mps: f64,
        yaw_rate_rps: f64,
    ) -> Result<(), NotLead> {
        if !(self.min_range_m..=self.max_range_m).contains(&c.range_m) {
            return Err(NotLead::Range);
        }
        if c.score.is_some_and(|s| s < self.min_score) {
            return Err(NotLead::Score);
        }
        let path = path_lateral_m(c.range_m, speed_mps, yaw_rate_rps);
        let off = (c.lateral_m - path).abs();
        if off.is_nan() || off > self.lateral_gate_m {
            return Err(NotLead::Lane);
        }
        let ground = speed_mps + c.rel_speed_mps;
        if speed_mps >= self.standstill_mps {
            if ground < -self.moving_min_mps {
                return Err(NotLead::Oncoming);
            }
            if ground < self.moving_min_mps {
                return Err(NotLead::Stationary);
            }
        }
        Ok(())
    }
}

/// Keeps the identity of the lead across cycles.
#[derive(Debug, Clone, Default)]
pub struct LeadSelector {
    current: Option<u16>,
}

impl LeadSelector {
    pub fn current(&self) -> Option<u16> {
        self.current
    }

    /// Picks the lead among `cands`; returns it (and remembers its id).
    pub fn select(
        &mut self,
        cfg: &LeadConfig,
        cands: &[Candidate],
        speed_mps: f64,
        yaw_rate_rps: f64,
    ) -> Option<Candidate> {
        let ok: Vec<&Candidate> = cands
            .iter()
            .filter(|c| cfg.qualifies(c, speed_mps, yaw_rate_rps).is_ok())
            .collect();
        let nearest = ok
            .iter()
            .min_by(|a, b| a.range_m.total_cmp(&b.range_m))
            .copied();
        let kept = self
            .current
            .and_then(|id| ok.iter().find(|c| c.id == id).copied());
        let pick = match (kept, nearest) {
            (Some(k), Some(n)) if n.range_m < k.range_m - cfg.switch_margin_m => Some(n),
            (Some(k), _) => Some(k),
            (None, n) => n,
        };
        self.current = pick.map(|c| c.id);
        pick.copied()
    }

    pub fn clear(&mut self) {
        self.current = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(id: u16, range_m: f64, lateral_m: f64, rel: f64) -> Candidate {
        Candidate {
            id,
            range_m,
            lateral_m,
            rel_speed_mps: rel,
            score: Some(80.0),
        }
    }

    #[test]
    fn picks_the_nearest_moving_in_lane_object() {
        let cfg = LeadConfig::default();
        let v = 20.0;
        let cands = [
            c(1, 12.0, 6.1, -20.0), // pole on the right: ground speed 0
            c(2, 35.0, 0.3, -0.5),  // lead, 19.5 m/s
            c(3, 20.0, -3.6, 1.0),  // car in the left lane
            c(4, 50.0, 0.0, -40.0), // oncoming in our lane (ghost/overtaking): −20 m/s
            c(5, 60.0, 0.2, 0.0),   // a second car ahead of the lead
        ];
        let mut s = LeadSelector::default();
        assert_eq!(s.select(&cfg, &cands, v, 0.0).map(|c| c.id), Some(2));
        assert_eq!(cfg.qualifies(&cands[0], v, 0.0), Err(NotLead::Lane));
        assert_eq!(
            cfg.qualifies(&c(9, 30.0, 0.0, -20.0), v, 0.0),
            Err(NotLead::Stationary)
        );
        assert_eq!(cfg.qualifies(&cands[3], v, 0.0), Err(NotLead::Oncoming));
        assert_eq!(cfg.qualifies(&cands[2], v, 0.0), Err(NotLead::Lane));
        assert_eq!(
            cfg.qualifies(&c(9, 100.0, 0.0, 0.0), v, 0.0),
            Err(NotLead::Range)
        );
    }

    #[test]
    fn lane_gate_follows_the_curve() {
        // Left turn of radius 400 m at 20 m/s: ω = 0.05 rad/s. At 40 m the lane centre is
        // x²/(2R) = 2 m to the left (lateral −2 m).
        let (v, w) = (20.0, 0.05);
        assert!((path_lateral_m(40.0, v, w) + 2.0).abs() < 1e-12);
        let cfg = LeadConfig::default();
        let lead_in_curve = c(1, 40.0, -2.0, 0.0);
        assert!(cfg.qualifies(&lead_in_curve, v, w).is_ok());
        assert_eq!(cfg.qualifies(&lead_in_curve, v, 0.0), Err(NotLead::Lane));
    }

    #[test]
    fn keeps_the_lead_unless_another_is_clearly_nearer_and_stops_with_it() {
        let cfg = LeadConfig::default();
        let mut s = LeadSelector::default();
        assert_eq!(
            s.select(&cfg, &[c(1, 30.0, 0.0, 0.0)], 15.0, 0.0)
                .unwrap()
                .id,
            1
        );
        // A car cuts in 3 m nearer: not enough to switch.
        let two = [c(1, 30.0, 0.0, 0.0), c(2, 27.0, 0.5, 0.0)];
        assert_eq!(s.select(&cfg, &two, 15.0, 0.0).unwrap().id, 1);
        // 10 m nearer: switch.
        let two = [c(1, 30.0, 0.0, 0.0), c(2, 20.0, 0.5, 0.0)];
        assert_eq!(s.select(&cfg, &two, 15.0, 0.0).unwrap().id, 2);
        // Both stopped at a light, host at 1 m/s: the stopped lead is still the lead.
        assert_eq!(
            s.select(&cfg, &[c(2, 5.0, 0.0, -1.0)], 1.0, 0.0)
                .unwrap()
                .id,
            2
        );
        assert!(s.select(&cfg, &[], 1.0, 0.0).is_none());
        assert_eq!(s.current(), None);
        // Weak score.
        let mut weak = c(3, 20.0, 0.0, 0.0);
        weak.score = Some(10.0);
        assert_eq!(cfg.qualifies(&weak, 15.0, 0.0), Err(NotLead::Score));
    }
}
