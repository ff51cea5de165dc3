//! Solution output of the [`Navigator`]: epochs at multiples of 1/`output_rate_hz` on the event
//! time base, interpolated between the mechanization epochs that bracket them (so the output
//! does not depend on how events are batched), none inside an IMU gap (see `emit`),
//! and the last fix reported before initialization.

use super::{earth, Navigator, RissState, Solution, Stamped};
use crate::nav::{gnss_update, NavMode};

pub(super) fn lerp_state(a: &Stamped, b: &Stamped, t: f64) -> RissState {
    let span = b.t - a.t;
    let w = if span > 0.0 {
        ((t - a.t) / span).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let l = |x: f64, y: f64| x + w * (y - x);
    let (sa, sb) = (&a.s, &b.s);
    RissState {
        lat_rad: l(sa.lat_rad, sb.lat_rad),
        lon_rad: sa.lon_rad + w * earth::wrap_pi(sb.lon_rad - sa.lon_rad),
        height_m: l(sa.height_m, sb.height_m),
        v_e: l(sa.v_e, sb.v_e),
        v_n: l(sa.v_n, sb.v_n),
        v_u: l(sa.v_u, sb.v_u),
        azimuth_rad: earth::wrap_2pi(
            sa.azimuth_rad + w * earth::wrap_pi(sb.azimuth_rad - sa.azimuth_rad),
        ),
        pitch_rad: l(sa.pitch_rad, sb.pitch_rad),
        roll_rad: l(sa.roll_rad, sb.roll_rad),
        v_od: l(sa.v_od, sb.v_od),
        a_od: l(sa.a_od, sb.a_od),
        azimuth_rate_rps: l(sa.azimuth_rate_rps, sb.azimuth_rate_rps),
        yaw_rate_corr_rps: l(sa.yaw_rate_corr_rps, sb.yaw_rate_corr_rps),
    }
}

impl Navigator {
    pub(super) fn period(&self) -> f64 {
        let r = self.cfg.output_rate_hz;
        1.0 / if r.is_finite() {
            r.clamp(1e-3, 1e3)
        } else {
            10.0
        }
    }

    /// Before initialization: report the last GNSS fix (mode `init`) so the output has no hole.
    pub(super) fn emit_uninitialized(&mut self, t: f64, out: &mut Vec<Solution>) {
        let Some(fix) = self.last_fix.clone() else {
            return;
        };
        let period = self.period();
        let mut n = self.next_out.unwrap_or_else(|| (t / period).ceil() as i64);
        while (n as f64) * period <= t {
            let course = fix.course_deg.unwrap_or(0.0).to_radians();
            let sp = fix.speed_mps.unwrap_or(0.0);
            let (s_n, s_e, s_u) = gnss_update::sigmas(&self.cfg.gnss, &fix);
            let sigma = s_n;
            out.push(Solution {
                t: n as f64 * period,
                lat_deg: fix.lat_deg,
                lon_deg: fix.lon_deg,
                height_m: fix.alt_hae_m.or(fix.alt_msl_m).unwrap_or(0.0),
                vel_e_mps: sp * course.sin(),
                vel_n_mps: sp * course.cos(),
                vel_u_mps: 0.0,
                azimuth_deg: earth::wrap_2pi(course).to_degrees(),
                pitch_deg: 0.0,
                roll_deg: 0.0,
                h_std_m: sigma * std::f64::consts::SQRT_2,
                std_n_m: s_n,
                std_e_m: s_e,
                std_u_m: s_u,
                mode: NavMode::Init,
                system: self.cfg.system,
                integrity: Default::default(),
            });
            self.stats.solutions += 1;
            n += 1;
        }
        self.next_out = Some(n);
    }

    pub(super) fn emit(&mut self, prev: &Stamped, cur: &Stamped, out: &mut Vec<Solution>) {
        let period = self.period();
        let mut n = self
            .next_out
            .unwrap_or_else(|| (cur.t / period).ceil() as i64);
        // Across an IMU gap (no yaw rate for longer than `max_imu_gap_s`: a silent bus) the
        // epochs inside it would be interpolated towards the state after it, which did not
        // exist until the gap ended: a non-causal guess, and live a burst of stale solutions
        // (280 of them after 28 s of silence) sent all at once. The output has a hole there
        // instead, and resumes on the grid with the first epoch after the gap.
        let gap = cur.t - prev.t > self.cfg.max_imu_gap_s;
        while (n as f64) * period <= cur.t {
            let te = n as f64 * period;
            if gap && te > prev.t && te < cur.t {
                self.stats.solutions_skipped_in_gaps += 1;
                n += 1;
                continue;
            }
            let s = if te <= prev.t {
                prev.s
            } else {
                lerp_state(prev, cur, te)
            };
            let std_neu = self.ekf.position_std_m(&s);
            out.push(Solution {
                t: te,
                lat_deg: s.lat_rad.to_degrees(),
                lon_deg: s.lon_rad.to_degrees(),
                height_m: s.height_m,
                vel_e_mps: s.v_e,
                vel_n_mps: s.v_n,
                vel_u_mps: s.v_u,
                azimuth_deg: earth::wrap_2pi(s.azimuth_rad).to_degrees() % 360.0,
                pitch_deg: s.pitch_rad.to_degrees(),
                roll_deg: s.roll_rad.to_degrees(),
                h_std_m: self.ekf.horizontal_std_m(&s),
                std_n_m: std_neu[0],
                std_e_m: std_neu[1],
                std_u_m: std_neu[2],
                mode: self.mode(te),
                system: self.cfg.system,
                integrity: self.integrity.flags(te),
            });
            self.stats.solutions += 1;
            n += 1;
        }
        self.next_out = Some(n);
    }
}
