//! The navigator's radar hook: one radar cycle goes to the configured [`RadarAiding`] method
//! with the corrected state, and each aid it returns becomes an EKF update
//! ([`crate::nav::radar::update`]), counted per kind in `NavStats::radar`.

use super::{Navigator, UpdateOutcome};
use crate::nav::radar::{self, RadarAid, RadarContext};
use crate::nav::RadarTarget;

/// A radar aid accepted this recently (and no GNSS) makes the mode `radar`, s.
pub(super) const RADAR_MODE_TIMEOUT_S: f64 = 2.5;

/// Variance of one gyro sample in a yaw-rate comparison: the noise density over one 20 Hz cycle.
const GYRO_SAMPLE_S: f64 = 0.05;

/// Which radar counter an outcome goes to.
#[derive(Debug, Clone, Copy)]
enum SourceCount {
    Speed,
    YawRate,
    Heading,
    Position,
}

impl Navigator {
    pub(super) fn on_radar(&mut self, t: f64, targets: &[RadarTarget]) {
        let Some(r) = self.riss.as_ref().filter(|_| self.radar.is_some()) else {
            self.stats.radar.ignored += 1;
            return;
        };
        let s = r.state;
        let gnss_valid = self.gnss_mode(t);
        let ctx = RadarContext {
            t,
            lat_rad: s.lat_rad,
            lon_rad: s.lon_rad,
            height_m: s.height_m,
            azimuth_rad: s.azimuth_rad,
            pitch_rad: s.pitch_rad,
            roll_rad: s.roll_rad,
            speed_mps: s.v_od,
            yaw_rate_rps: s.yaw_rate_corr_rps,
            gnss_valid,
            gnss_speed_mps: self.gnss_speed.filter(|_| gnss_valid).map(|(_, v)| v),
        };
        let Some(mut aiding) = self.radar.take() else {
            return;
        };
        self.stats.radar.cycles += 1;
        let mut aids = std::mem::take(&mut self.radar_aids);
        aids.clear();
        aiding.cycle(targets, &ctx, &mut aids);
        self.radar = Some(aiding);
        for aid in &aids {
            self.apply_radar_aid(aid);
        }
        self.radar_aids = aids;
    }

    fn apply_radar_aid(&mut self, aid: &RadarAid) {
        let gate = self.gate_radar;
        let arw = self.ekf.noise().gyro_arw_rad_per_sqrt_s;
        let t_now = self.last_t;
        let (outcome, count): (UpdateOutcome, SourceCount) = match *aid {
            RadarAid::Speed { t, v_mps, var } => {
                let o = match self.state_at(t.min(t_now)) {
                    Some(s) => radar::update::speed(&mut self.ekf, &s, v_mps, var, gate),
                    None => UpdateOutcome::Invalid,
                };
                (o, SourceCount::Speed)
            }
            RadarAid::YawRate { t, w_rps, var } => {
                let o = match self.state_at(t.min(t_now)) {
                    Some(s) => radar::update::yaw_rate(
                        &mut self.ekf,
                        &s,
                        w_rps,
                        var,
                        arw * arw / GYRO_SAMPLE_S,
                        gate,
                    ),
                    None => UpdateOutcome::Invalid,
                };
                (o, SourceCount::YawRate)
            }
            RadarAid::HeadingChange {
                t0,
                t1,
                d_azimuth_rad,
                var,
            } => {
                // Both ends must lie in the state history (no clamping to its start).
                let covered =
                    self.history.first_t().is_some_and(|t_first| t_first <= t0) && t1 > t0;
                let o = match (covered, self.state_at(t0), self.state_at(t1.min(t_now))) {
                    (true, Some(s0), Some(s1)) => radar::update::heading_change(
                        &mut self.ekf,
                        &s0,
                        &s1,
                        t1 - t0,
                        d_azimuth_rad,
                        var,
                        arw,
                        gate,
                    ),
                    _ => UpdateOutcome::Invalid,
                };
                (o, SourceCount::Heading)
            }
            RadarAid::Position {
                t,
                lat_deg,
                lon_deg,
                sigma_h_m,
            } => {
                let before = self.stats.position;
                let ok = self.push_position(t, lat_deg, lon_deg, None, sigma_h_m, 0.0);
                let after = self.stats.position;
                let o = if ok {
                    UpdateOutcome::Accepted { nis: 0.0 }
                } else if after.rejected_gate > before.rejected_gate {
                    UpdateOutcome::Rejected { nis: f64::NAN }
                } else {
                    UpdateOutcome::Invalid
                };
                // push_position already fed the correction back.
                self.count_radar(SourceCount::Position, o, false);
                return;
            }
        };
        self.count_radar(count, outcome, true);
    }

    fn count_radar(&mut self, which: SourceCount, o: UpdateOutcome, feedback: bool) {
        let st = &mut self.stats.radar;
        let c = match which {
            SourceCount::Speed => &mut st.speed,
            SourceCount::YawRate => &mut st.yaw_rate,
            SourceCount::Heading => &mut st.heading_change,
            SourceCount::Position => &mut st.position,
        };
        match o {
            UpdateOutcome::Accepted { .. } => {
                c.accepted += 1;
                self.last_radar_accept_t = Some(self.last_t);
                if feedback {
                    self.feedback();
                }
            }
            UpdateOutcome::Rejected { .. } => c.rejected_gate += 1,
            UpdateOutcome::Invalid => c.rejected_invalid += 1,
        }
    }

    /// The radar method's counters and estimates with the update counters (None without a
    /// radar system).
    pub fn radar_summary(&self) -> Option<radar::RadarSummary> {
        self.radar.as_ref().map(|r| radar::RadarSummary {
            method: r.report(),
            updates: self.stats.radar,
        })
    }
}
