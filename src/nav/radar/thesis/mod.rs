//! The thesis's ACC-radar positioning (spec §5.2-5.5, thesis Chapter 4), adapted to a radar that
//! reports an object list (a production car's ACC tracks) instead of the development kit's RSS
//! image. One [`ThesisRadar`] consumes every radar cycle and, during GNSS outages only, produces
//! position updates for the EKF (Table 4.1):
//!
//! 1. [`ground`]: each track's range/level history; steady, weak returns at the fixed
//!    ground-reflection range R2 = h_r / sin(θ_3dB/2) are removed.
//! 2. [`outlier`]: a range-jump gate per track (oncoming cars, strong reflectors, slot reuse).
//! 3. [`denoise`]: DCT-IDCT low-pass of each track's range series on a sliding window (rustdct)
//!    and the range rate from the de-noised series (the thesis's radar ran in distance mode).
//! 4. [`lead`]: the nearest in-lane object moving with the traffic is the ACC lead.
//! 5. [`separation`]: the ACC separation-time model turns the lead's range into the host's
//!    travelled distance (concrete reading by default, Eq. 4.18 literally behind an option),
//!    with the spacing policy calibrated against the filter while GNSS is valid.
//! 6. [`dead_reckoning`] + [`lever_arm`]: the radar position is integrated from the last
//!    RISS/GNSS solution at the outage start along the filter (or Eq. 4.21 gyro) azimuth and
//!    moved to the IMU with Eq. 4.23; one position update per `update_interval_s`.
//!
//! When the lead is lost (turns, empty road: spec §8 row 28) the radar position advances with
//! the filter's own speed so the track stays continuous, and no update is produced until the
//! lead has been tracked again.

pub mod aiding;
pub mod dead_reckoning;
pub mod denoise;
pub mod ground;
pub mod lead;
pub mod lever_arm;
pub mod outlier;
pub mod separation;

use std::collections::BTreeMap;

pub use aiding::ThesisAiding;

use crate::nav::RadarTarget;

use dead_reckoning::{AzimuthSource, RadarDr};
use denoise::{DctBank, DenoiseConfig, RangeSeries};
use ground::{ClutterHistory, GroundConfig};
use lead::{Candidate, LeadConfig, LeadSelector};
use lever_arm::{imu_from_radar, radar_from_imu, LatLonH};
use outlier::{Jump, JumpConfig, JumpGate};
use separation::{step_distance_m, GapCalibration, GapModel, SeparationModel};

/// All parameters of the thesis method.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ThesisConfig {
    pub ground: GroundConfig,
    pub denoise: DenoiseConfig,
    pub jump: JumpConfig,
    pub lead: LeadConfig,
    pub separation: SeparationModel,
    /// Spacing policy prior (thesis: T_gap = 1 s, no standstill gap).
    pub gap: GapModel,
    /// Fit the spacing policy against the filter's speed while GNSS is valid.
    pub calibrate_gap: bool,
    /// Forgetting time of that fit, s.
    pub gap_tau_s: f64,
    pub azimuth: AzimuthSource,
    /// Radar position in the body frame ΔP^b, m (thesis: [0.005, 1.82, 0.01]).
    pub lever_arm_m: [f64; 3],
    /// Interval between position updates, s (spec §8 row 10: 1 Hz).
    pub update_interval_s: f64,
    /// Horizontal 1σ of a radar position update at the outage start, m (spec §8 row 29: 5 m).
    pub sigma_h_m: f64,
    /// Growth of that σ per second of outage from the radar speed's noise (the integrated speed
    /// error is a random walk): σ² = σ0² + (σ_v² · τ_c) · t, σ_v from the gap fit, τ_c = the
    /// correlation time of the gap variation. 0 disables the growth (the thesis's constant R).
    pub speed_corr_s: f64,
    /// The lead must have been tracked this long before its distance makes a fix, s.
    pub min_lead_s: f64,
    /// A track missing from the list for longer than this is forgotten, s.
    pub track_timeout_s: f64,
    /// A lead missing for up to this long keeps its last radar speed (a dropped cycle, a
    /// rejected spike), s.
    pub hold_s: f64,
    /// When the lead is lost for longer, advance with the filter's speed (else the radar
    /// position stops).
    pub fallback_filter_speed: bool,
}

impl Default for ThesisConfig {
    fn default() -> Self {
        Self {
            ground: GroundConfig::default(),
            denoise: DenoiseConfig::default(),
            jump: JumpConfig::default(),
            lead: LeadConfig::default(),
            separation: SeparationModel::Concrete,
            gap: GapModel::default(),
            calibrate_gap: true,
            gap_tau_s: 300.0,
            azimuth: AzimuthSource::Filter,
            lever_arm_m: [0.005, 1.82, 0.01],
            update_interval_s: 1.0,
            sigma_h_m: 5.0,
            speed_corr_s: 20.0,
            min_lead_s: 0.5,
            track_timeout_s: 0.3,
            hold_s: 0.5,
            fallback_filter_speed: true,
        }
    }
}

impl ThesisConfig {
    /// Rejects parameters that would make the method meaningless.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let checks = [
            (
                pos(self.ground.range_resolution_m),
                "ground.range_resolution_m > 0",
            ),
            (
                pos(self.jump.range_resolution_m) && pos(self.jump.k),
                "jump: k, range_resolution_m > 0",
            ),
            (
                self.denoise.window_cycles >= 4,
                "denoise.window_cycles >= 4",
            ),
            (
                self.denoise.keep_fraction > 0.0 && self.denoise.keep_fraction <= 1.0,
                "denoise.keep_fraction in (0, 1]",
            ),
            (pos(self.denoise.rate_window_s), "denoise.rate_window_s > 0"),
            (
                self.lead.min_range_m < self.lead.max_range_m && pos(self.lead.lateral_gate_m),
                "lead: min_range_m < max_range_m, lateral_gate_m > 0",
            ),
            (pos(self.gap.time_gap_s), "gap.time_gap_s > 0"),
            (pos(self.update_interval_s), "update_interval_s > 0"),
            (pos(self.sigma_h_m), "sigma_h_m > 0"),
            (
                self.lever_arm_m.iter().all(|x| x.is_finite()),
                "lever_arm_m finite",
            ),
        ];
        match checks.iter().find(|c| !c.0) {
            Some((_, what)) => Err(format!("thesis: {what}")),
            None => Ok(()),
        }
    }
}

/// What the navigator knows about the host at the radar cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HostState {
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub height_m: f64,
    /// Corrected azimuth, rad clockwise from north.
    pub azimuth_rad: f64,
    pub pitch_rad: f64,
    pub roll_rad: f64,
    /// Forward speed of the filter, m/s.
    pub speed_mps: f64,
    /// Yaw rate ω_z (bias-corrected), rad/s, left positive.
    pub yaw_rate_rps: f64,
    /// GNSS valid at this epoch (Table 4.1 step 2).
    pub gnss_valid: bool,
}

/// A radar-derived IMU position for the EKF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadarPositionFix {
    pub t: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub sigma_h_m: f64,
    /// Host speed the radar gave over the last cycle, m/s.
    pub host_speed_mps: f64,
}

/// Counters (reported in summary.json by the navigator hook).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ThesisStats {
    pub cycles: u64,
    pub targets: u64,
    pub clutter_removed: u64,
    pub jumps_removed: u64,
    pub lead_cycles: u64,
    pub no_lead_cycles: u64,
    pub outage_cycles: u64,
    pub fixes: u64,
}

#[derive(Debug, Clone, Default)]
struct TrackState {
    last_seen: f64,
    /// This track's revisit interval (EMA), s.
    period_s: f64,
    clutter: ClutterHistory,
    gate: JumpGate,
    series: RangeSeries,
    rate_mps: f64,
}

/// The thesis's radar positioning, one instance per radar.
#[derive(Debug, Clone)]
pub struct ThesisRadar {
    cfg: ThesisConfig,
    tracks: BTreeMap<u16, TrackState>,
    bank: DctBank,
    selector: LeadSelector,
    cal: GapCalibration,
    dr: Option<RadarDr>,
    last_t: Option<f64>,
    last_fix_t: f64,
    /// Since when the lead has been tracked, and when it was last seen.
    lead_since: Option<f64>,
    last_lead_t: f64,
    /// Last radar-derived speed and when the lead gave it.
    last_radar: Option<(f64, f64)>,
    stats: ThesisStats,
}

/// Longest cycle interval integrated in one step, s (a gap in the radar stream beyond this is
/// not bridged with a stale range).
const MAX_DT_S: f64 = 0.5;

impl ThesisRadar {
    pub fn new(cfg: ThesisConfig) -> Self {
        let cal = GapCalibration::new(cfg.gap, cfg.gap_tau_s);
        Self {
            cfg,
            tracks: BTreeMap::new(),
            bank: DctBank::default(),
            selector: LeadSelector::default(),
            cal,
            dr: None,
            last_t: None,
            last_fix_t: f64::NEG_INFINITY,
            lead_since: None,
            last_lead_t: f64::NEG_INFINITY,
            last_radar: None,
            stats: ThesisStats::default(),
        }
    }

    pub fn config(&self) -> &ThesisConfig {
        &self.cfg
    }

    pub fn stats(&self) -> ThesisStats {
        self.stats
    }

    /// The spacing policy in use (calibrated or the prior).
    pub fn gap_model(&self) -> GapModel {
        if self.cfg.calibrate_gap {
            self.cal.model()
        } else {
            self.cfg.gap
        }
    }

    /// The current lead's track id.
    pub fn lead_id(&self) -> Option<u16> {
        self.selector.current()
    }

    /// One radar cycle at time `t`. Returns a position update when one is due (outages only).
    pub fn cycle(
        &mut self,
        t: f64,
        targets: &[RadarTarget],
        host: &HostState,
    ) -> Option<RadarPositionFix> {
        if !t.is_finite() {
            return None;
        }
        let dt = match self.last_t {
            Some(lt) if t > lt => (t - lt).min(MAX_DT_S),
            Some(_) => return None,
            None => 0.0,
        };
        self.last_t = Some(t);
        self.stats.cycles += 1;
        let speed = if host.speed_mps.is_finite() {
            host.speed_mps
        } else {
            0.0
        };
        // Tracks missing for longer than `track_timeout_s` lose their history (the slot is
        // re-used for a new object); a single missed cycle does not.
        let timeout = self.cfg.track_timeout_s;
        self.tracks.retain(|id, st| {
            targets.iter().any(|x| x.valid && x.id == *id) || t - st.last_seen <= timeout
        });
        let mut cands = Vec::new();
        for x in targets.iter().filter(|x| x.valid) {
            if !(x.range_m.is_finite() && x.lateral_m.is_finite()) {
                continue;
            }
            self.stats.targets += 1;
            let st = self.tracks.entry(x.id).or_default();
            // Back after a missed cycle (longer than 1.8 × this track's own revisit interval,
            // which stays right when a bus splits one scan into several events): the radar may
            // have given the slot to another object.
            let gap = t - st.last_seen;
            if st.period_s > 0.0 && gap > 1.8 * st.period_s {
                *st = TrackState::default();
            } else if st.last_seen > 0.0 && gap > 0.0 {
                st.period_s = if st.period_s > 0.0 {
                    0.8 * st.period_s + 0.2 * gap
                } else {
                    gap
                };
            }
            st.last_seen = t;
            let level = x.score.filter(|s| s.is_finite()).unwrap_or(0.0);
            if st
                .clutter
                .push(&self.cfg.ground, x.range_m, level, speed * dt)
            {
                self.stats.clutter_removed += 1;
                continue;
            }
            // Until the series gives a rate, the radar's own relative speed predicts the range.
            let gate_rate = if st.series.len() >= self.cfg.denoise.min_cycles {
                st.rate_mps
            } else {
                x.rel_speed_mps.filter(|v| v.is_finite()).unwrap_or(0.0)
            };
            match st.gate.check(&self.cfg.jump, t, x.range_m, gate_rate) {
                Jump::Rejected => {
                    self.stats.jumps_removed += 1;
                    continue;
                }
                Jump::Restarted => st.series.clear(),
                Jump::Accepted => {}
            }
            st.series.push(&self.cfg.denoise, t, x.range_m);
            let Some(sm) = st.series.smoothed(&self.cfg.denoise, &mut self.bank) else {
                continue;
            };
            st.rate_mps = sm.rate_mps;
            // Classification uses the radar's own relative speed where it reports one; the
            // positioning uses the de-noised range and its rate (distance mode, as the thesis).
            let rel = x
                .rel_speed_mps
                .filter(|v| v.is_finite())
                .unwrap_or(sm.rate_mps);
            cands.push((
                Candidate {
                    id: x.id,
                    range_m: sm.range_m,
                    lateral_m: x.lateral_m,
                    rel_speed_mps: rel,
                    score: x.score,
                },
                sm,
            ));
        }
        let plain: Vec<Candidate> = cands.iter().map(|c| c.0).collect();
        let lead = self
            .selector
            .select(&self.cfg.lead, &plain, speed, host.yaw_rate_rps)
            .and_then(|l| cands.iter().find(|c| c.0.id == l.id).map(|c| c.1));
        if lead.is_some() {
            self.stats.lead_cycles += 1;
            self.lead_since.get_or_insert(t);
            self.last_lead_t = t;
        } else {
            self.stats.no_lead_cycles += 1;
            // An event without the lead (a dropped cycle, a scan split into several events)
            // ends the lead only after `hold_s`.
            if t - self.last_lead_t > self.cfg.hold_s {
                self.lead_since = None;
            }
        }
        if host.gnss_valid {
            // Table 4.1 step 2: GNSS drives the filter; the radar only learns its spacing policy.
            if let (Some(sm), true) = (lead, self.cfg.calibrate_gap) {
                self.cal.push(sm.range_m, sm.rate_mps, speed, dt);
            }
            self.dr = None;
            self.last_radar = None;
            return None;
        }
        self.stats.outage_cycles += 1;
        let dp = self.cfg.lever_arm_m;
        let p_imu = LatLonH {
            lat_rad: host.lat_rad,
            lon_rad: host.lon_rad,
            h_m: host.height_m,
        };
        let gap = self.gap_model();
        let dr = self.dr.get_or_insert_with(|| {
            // Step 3a: the last integrated solution, moved to the radar.
            let p_rad = radar_from_imu(p_imu, host.azimuth_rad, host.pitch_rad, host.roll_rad, dp);
            RadarDr::start(t, p_rad, host.azimuth_rad)
        });
        dr.turn(host.yaw_rate_rps, dt);
        let azimuth = match self.cfg.azimuth {
            AzimuthSource::Filter => host.azimuth_rad,
            AzimuthSource::Gyro => dr.azimuth_gyro,
        };
        let radar_step = lead
            .and_then(|sm| step_distance_m(self.cfg.separation, sm.range_m, sm.rate_mps, &gap, dt));
        let held = self
            .last_radar
            .filter(|(t_l, _)| t - t_l <= self.cfg.hold_s)
            .map(|(_, v)| v * dt);
        let (step, from_radar) = match (radar_step, held) {
            (Some(d), _) => {
                if dt > 0.0 {
                    self.last_radar = Some((t, d / dt));
                }
                (d, true)
            }
            (None, Some(d)) => (d, false),
            (None, None) if self.cfg.fallback_filter_speed => (speed * dt, false),
            (None, None) => (0.0, false),
        };
        let h_rad = host.height_m
            + lever_arm::body_to_enu(host.azimuth_rad, host.pitch_rad, host.roll_rad, dp)[2];
        dr.advance(step, azimuth, h_rad);
        let tracked = self
            .lead_since
            .is_some_and(|t0| t - t0 >= self.cfg.min_lead_s);
        if !(from_radar && tracked && t - self.last_fix_t >= self.cfg.update_interval_s - 1e-6) {
            return None;
        }
        self.last_fix_t = t;
        let p = imu_from_radar(dr.p_rad, azimuth, host.pitch_rad, host.roll_rad, dp);
        let elapsed = (t - dr.t_start).max(0.0);
        let sigma_v = self.cal.speed_sigma_mps().unwrap_or(0.0);
        let var = self.cfg.sigma_h_m.powi(2)
            + sigma_v * sigma_v * self.cfg.speed_corr_s.max(0.0) * elapsed;
        self.stats.fixes += 1;
        let fix = RadarPositionFix {
            t,
            lat_deg: p.lat_rad.to_degrees(),
            lon_deg: p.lon_rad.to_degrees(),
            sigma_h_m: var.sqrt(),
            host_speed_mps: if dt > 0.0 { step / dt } else { 0.0 },
        };
        (fix.lat_deg.is_finite() && fix.lon_deg.is_finite() && fix.sigma_h_m > 0.0).then_some(fix)
    }
}

#[cfg(test)]
mod tests;
