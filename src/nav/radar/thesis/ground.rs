//! Ground-reflection rejection (spec §5.2 step 1, thesis Eqs. 4.33-4.34, L3638-3713).
//!
//! The road surface under the main lobe returns at an almost fixed range
//! `R2 = h_r / sin(θ_3dB / 2)`, with a nearly constant, weak level. The thesis masks that range
//! bin in its RSS image; an object-list radar reports the same return as a track. \[D\] (spec §8
//! row 26) A track is ground clutter when, over a window of cycles, it stays within `2 δR` of R2,
//! its range does not change while the host moves (a real stationary object would close at the
//! host speed, a lead vehicle's range follows the traffic), and its level (the track score, the
//! object list's RSS proxy) is both steady (spread below `level_std_max`) and below the lead
//! level. Mounting height and beamwidth are configurable because the thesis gives no h_r.

use std::collections::VecDeque;

/// The ground-reflection range R2 = h_r / sin(θ_3dB / 2), metres (Eq. 4.34). `None` for a
/// non-physical geometry (height ≤ 0, beamwidth outside (0°, 180°)).
pub fn ground_clutter_range_m(mount_height_m: f64, beamwidth_deg: f64) -> Option<f64> {
    let half = 0.5 * beamwidth_deg.to_radians();
    let ok = mount_height_m > 0.0
        && mount_height_m.is_finite()
        && half > 0.0
        && half < std::f64::consts::FRAC_PI_2;
    ok.then(|| mount_height_m / half.sin())
}

/// Parameters of the clutter test.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundConfig {
    /// Radar mounting height above the road, m.
    pub mount_height_m: f64,
    /// 3-dB elevation beamwidth, deg (thesis: 8.5°).
    pub beamwidth_deg: f64,
    /// Range resolution δR, m (thesis: c/2B = 1.2 m).
    pub range_resolution_m: f64,
    /// Cycles a track must be seen before it can be called clutter (the "persistent" test).
    pub window_cycles: usize,
    /// Largest spread (standard deviation) of the level over the window for clutter.
    pub level_std_max: f64,
    /// Clutter is weaker than this level (the lead-target level; thesis detection 60 dB).
    pub lead_level: f64,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            mount_height_m: 0.5,
            beamwidth_deg: 8.5,
            range_resolution_m: 1.2,
            // 1 s at the RAV4's 20 Hz.
            window_cycles: 20,
            level_std_max: 3.0,
            lead_level: 60.0,
        }
    }
}

/// Per-track history of (range, level) for the clutter test.
#[derive(Debug, Clone, Default)]
pub struct ClutterHistory {
    samples: VecDeque<(f64, f64)>,
    travelled_m: f64,
}

fn mean_std(xs: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = xs.clone().count().max(1) as f64;
    let m = xs.clone().sum::<f64>() / n;
    let v = xs.map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, v.sqrt())
}

impl ClutterHistory {
    /// Adds one cycle: the track's range and level, and how far the host moved since the last
    /// cycle (m). Returns whether the track is ground clutter now.
    pub fn push(&mut self, cfg: &GroundConfig, range_m: f64, level: f64, host_step_m: f64) -> bool {
        let window = cfg.window_cycles.max(2);
        if self.samples.len() == window {
            self.samples.pop_front();
        }
        self.samples.push_back((range_m, level));
        self.travelled_m = if self.samples.len() == 1 {
            0.0
        } else {
            self.travelled_m + host_step_m.abs()
        };
        self.is_clutter(cfg)
    }

    /// The clutter decision on the current window.
    pub fn is_clutter(&self, cfg: &GroundConfig) -> bool {
        let Some(r2) = ground_clutter_range_m(cfg.mount_height_m, cfg.beamwidth_deg) else {
            return false;
        };
        let window = cfg.window_cycles.max(2);
        if self.samples.len() < window {
            return false;
        }
        let dr = cfg.range_resolution_m;
        let (r_mean, r_std) = mean_std(self.samples.iter().map(|s| s.0));
        let (l_mean, l_std) = mean_std(self.samples.iter().map(|s| s.1));
        // A real object at R2 would have closed by the distance travelled; the clutter ring
        // moves with the car. Require at least one resolution cell of host travel so that a
        // standstill (everything constant) does not turn every near object into clutter.
        let range_fixed = r_std < 0.5 * dr && self.travelled_m > dr;
        (r_mean - r2).abs() <= 2.0 * dr
            && range_fixed
            && l_std <= cfg.level_std_max
            && l_mean < cfg.lead_level
    }

    pub fn clear(&mut self) {
        self.samples.clear();
        self.travelled_m = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn r2_matches_the_thesis_geometry() {
        // Spec §5.2: θ_3dB = 8.5° gives R2 ≈ 13.5·h_r; h_r = 0.5 m gives 6.7 m.
        let r2 = ground_clutter_range_m(0.5, 8.5).unwrap();
        assert!((r2 - 0.5 / (4.25f64.to_radians()).sin()).abs() < 1e-12);
        assert!((r2 - 6.745).abs() < 0.01, "{r2}");
        assert!((r2 / 0.5 - 13.49).abs() < 0.01);
        // Eq. 4.33 inverts it.
        assert!((2.0 * (0.5 / r2).asin() - 8.5f64.to_radians()).abs() < 1e-12);
        assert!(ground_clutter_range_m(0.0, 8.5).is_none());
        assert!(ground_clutter_range_m(0.5, 0.0).is_none());
        assert!(ground_clutter_range_m(0.5, 180.0).is_none());
        assert!(ground_clutter_range_m(f64::NAN, 8.5).is_none());
    }

    #[test]
    fn steady_weak_return_at_r2_is_clutter_while_a_lead_or_a_pole_is_not() {
        let cfg = GroundConfig::default();
        let r2 = ground_clutter_range_m(cfg.mount_height_m, cfg.beamwidth_deg).unwrap();
        let step = 15.0 / 20.0; // 15 m/s at 20 Hz
        let (mut clutter, mut lead, mut pole) = (
            ClutterHistory::default(),
            ClutterHistory::default(),
            ClutterHistory::default(),
        );
        let (mut c_flag, mut l_flag, mut p_flag) = (false, false, false);
        for i in 0..40 {
            let wiggle = 0.05 * ((i as f64) * 1.3).sin();
            c_flag = clutter.push(&cfg, r2 + wiggle, 25.0 + wiggle, step);
            // A lead vehicle at the same range but at the strong lead level.
            l_flag = lead.push(&cfg, r2 + wiggle, 90.0, step);
            // A pole passing through R2: closes at the host speed.
            pole.push(&cfg, 30.0 - step * i as f64, 25.0, step);
            if (30.0 - step * i as f64 - r2).abs() < 1.0 {
                p_flag |= pole.is_clutter(&cfg);
            }
        }
        assert!(c_flag, "steady weak return at R2 not flagged");
        assert!(!l_flag, "strong lead at R2 flagged as clutter");
        assert!(!p_flag, "a pole passing R2 flagged as clutter");
    }

    #[test]
    fn flickering_level_or_standstill_is_not_clutter() {
        let cfg = GroundConfig::default();
        let r2 = ground_clutter_range_m(cfg.mount_height_m, cfg.beamwidth_deg).unwrap();
        let mut h = ClutterHistory::default();
        let mut flag = false;
        for i in 0..40 {
            let level = if i % 2 == 0 { 10.0 } else { 40.0 };
            flag = h.push(&cfg, r2, level, 0.75);
        }
        assert!(!flag, "level spread 15 is not 'equal level'");
        let mut s = ClutterHistory::default();
        for _ in 0..40 {
            flag = s.push(&cfg, r2, 25.0, 0.0);
        }
        assert!(!flag, "at standstill a fixed range proves nothing");
    }
}
