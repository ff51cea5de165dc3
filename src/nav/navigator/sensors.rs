//! Sensor glue of the [`Navigator`]: the mechanization inputs of an epoch (stale streams
//! replaced, pitch from the GNSS grade for gravity-free accelerometers), the GNSS epoch's
//! side inputs (self-calibration, grade, clock offset), and the corrections self-calibration
//! decides (see [`crate::nav::selfcal`]).

use super::{idx, r_m, r_n, Navigator, RissInput, OMEGA_IE};
use crate::gnss::GnssFix;
use crate::nav::gnss_update;
use crate::nav::selfcal::Action;

impl Navigator {
    /// Act on a self-calibration decision (the profile's convention was wrong).
    pub(super) fn apply(&mut self, a: Action) {
        match a {
            Action::FlipYawRate { bias_rps } => {
                self.yaw.flip_sign();
                self.stand.flip();
                if let Some((t, w)) = self.last_yaw {
                    self.last_yaw = Some((t, -w));
                }
                let lat = self.riss.as_ref().map_or(0.0, |r| r.state.lat_rad);
                // The bias the sign test's winning fit found (its course slope includes the
                // Earth-rate projection that b_z excludes).
                self.corr.gyro_bias_rps = bias_rps - OMEGA_IE * lat.sin();
                if self.riss.is_some() {
                    // Heading and bias were learned on the inverted signal: start them over
                    // from the GNSS-held heading and the test's bias.
                    let p_az = self.ekf.p()[(idx::AZ, idx::AZ)];
                    self.ekf
                        .reset_state_variance(idx::AZ, p_az.max(1f64.to_radians().powi(2)));
                    self.ekf
                        .reset_state_variance(idx::BZ, 0.03f64.to_radians().powi(2));
                }
            }
            Action::FlipAccelLat => {
                self.lat_sign = -self.lat_sign;
                if let Some(v) = self.f_x.value.as_mut() {
                    *v = -*v;
                }
            }
            Action::SetAccelLonGravity(g) => self.accel_lon_gravity = g,
        }
    }

    /// The mechanization inputs of one epoch, with stale streams replaced (see
    /// `SensorConfig::input_timeout_s`) and pitch from the GNSS grade when the forward
    /// accelerometer does not measure gravity.
    pub(super) fn riss_input(&mut self, t: f64, dt: f64, w: f64, w_prev: f64) -> RissInput {
        let timeout = self.cfg.sensors.input_timeout_s;
        self.stale_speed_var = None;
        let v_od = match self.odo.speed_at(t, timeout) {
            Some(v) => v,
            None => {
                self.stats.stale_speed_epochs += 1;
                // A fresh GNSS speed (raw odometer scale, since the mechanization applies it).
                let k = self.corr.odo_scale.max(0.5);
                match self.gnss_speed.filter(|(tg, _)| t - tg <= 1.0) {
                    Some((_, v)) => {
                        self.stale_speed_var = Some(self.cfg.gnss.velocity_sigma_mps.powi(2));
                        v / k
                    }
                    None => {
                        self.stale_speed_var = Some(self.cfg.sensors.stale_speed_sigma_mps.powi(2));
                        self.odo.v_mps.unwrap_or(0.0)
                    }
                }
            }
        };
        let lat_fresh = t - self.t_accel.0 <= timeout;
        let lon_fresh = t - self.t_accel.1 <= timeout;
        if !(lat_fresh && lon_fresh) && dt > 0.0 {
            self.stats.stale_accel_epochs += 1;
        }
        let pitch = (!self.accel_lon_gravity || !lon_fresh).then(|| self.grade.pitch_rad(t));
        let v_corr = v_od * self.corr.odo_scale;
        let w_corr = (w - self.corr.gyro_bias_rps) * self.corr.gyro_scale;
        RissInput {
            yaw_rate_rps: w,
            yaw_rate_prev_rps: w_prev,
            // A stale lateral accelerometer: assume a level car (f_x = −v·ω, roll 0).
            f_x: if lat_fresh {
                self.f_x.get()
            } else {
                -v_corr * w_corr
            },
            f_y: if lon_fresh { self.f_y.get() } else { 0.0 },
            v_od,
            a_od: self.odo.a_od(),
            pitch_rad: pitch,
        }
    }

    /// The applied clock offset moved by `d_tau` (new − old): the position followed fixes that
    /// were compared with the state `d_tau` too late (or early), so it sits `v·d_tau` behind (or
    /// ahead of) where those fixes put the car. Move it along the velocity, and widen its
    /// uncertainty by the same amount, since the filter had not necessarily converged.
    pub(super) fn shift_for_clock_change(&mut self, d_tau: f64) {
        let Some(r) = self.riss.as_mut() else {
            return;
        };
        let s = r.state;
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
        let (d_lat, d_lon) = (-d_tau * s.v_n / rm_h, -d_tau * s.v_e / rn_h);
        r.state.lat_rad += d_lat;
        r.state.lon_rad += d_lon;
        self.history
            .correct(super::Correction::Shift { d_lat, d_lon });
        let var = (s.v_od * d_tau).powi(2);
        self.ekf.add_variance(idx::LAT, var / (rm_h * rm_h));
        self.ekf.add_variance(idx::LON, var / (rn_h * rn_h));
    }

    /// Self-calibration and grade inputs of a valid fix at its bus time.
    pub(super) fn observe_fix(&mut self, t_meas: f64, fix: &GnssFix) {
        let speed = fix.speed_mps.filter(|v| v.is_finite() && *v >= 0.0);
        if let Some(v) = speed {
            self.gnss_speed = Some((t_meas, v));
        }
        let course = fix
            .course_deg
            .filter(|c| c.is_finite())
            .map(f64::to_radians);
        let h = gnss_update::height(fix);
        self.selfcal
            .observe_gnss(t_meas, course, speed.unwrap_or(0.0), h);
        if let Some(h) = h {
            self.grade
                .push_height(t_meas, h, self.selfcal.odo_distance_m());
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::gnss::{FixMode, GnssFix};
    use crate::nav::{Event, Measurement, NavConfig, Navigator};

    /// A car driving north at `speed(t)` from (45°, 7°): GNSS at 10 Hz, yaw rate at 100 Hz,
    /// wheel speeds at 50 Hz while `wheels(t)`.
    fn drive(
        nav: &mut Navigator,
        t_end: f64,
        speed: impl Fn(f64) -> f64,
        wheels: impl Fn(f64) -> bool,
        extra: impl Fn(f64) -> Option<Measurement>,
    ) {
        let mut out = Vec::new();
        let mut north_m = 0.0;
        let dt = 0.01;
        for k in 0..(t_end / dt) as usize {
            let t = 1000.0 + k as f64 * dt;
            let v = speed(t - 1000.0);
            north_m += v * dt;
            let mut push = |m: Measurement| nav.push(&Event { t, m }, &mut out);
            if let Some(m) = extra(t - 1000.0) {
                push(m);
            }
            if k % 2 == 0 && wheels(t - 1000.0) {
                push(Measurement::WheelSpeeds([Some(v.abs()); 4]));
            }
            push(Measurement::YawRate(0.0));
            if k % 10 == 0 {
                push(Measurement::gnss(GnssFix {
                    t_unix: t,
                    lat_deg: 45.0 + north_m / 111_132.0,
                    lon_deg: 7.0,
                    alt_msl_m: Some(100.0),
                    alt_hae_m: None,
                    geoid_sep_m: None,
                    mode: FixMode::Fix3d,
                    quality: 1,
                    sats: Some(9),
                    hdop: Some(0.8),
                    speed_mps: Some(v.abs()),
                    course_deg: Some(if v >= 0.0 { 0.0 } else { 180.0 }),
                    heading_deg: None,
                    sigma_lat_m: None,
                    sigma_lon_m: None,
                    sigma_alt_m: None,
                }));
            }
        }
    }

    #[test]
    fn a_stopped_wheel_stream_is_not_held_forever() {
        let mut nav = Navigator::new(NavConfig::default());
        // Wheels stop reporting at 20 s; the car then accelerates from 10 to 15 m/s.
        let speed = |t: f64| {
            if t < 20.0 {
                10.0
            } else {
                10.0 + (t - 20.0).min(5.0)
            }
        };
        drive(&mut nav, 30.0, speed, |t| t < 20.0, |_| None);
        assert!(nav.stats().initialized_at.is_some());
        // 10 s at 100 Hz minus the 0.5 s timeout.
        assert!(nav.stats().stale_speed_epochs > 900, "{:?}", nav.stats());
        // The fresh GNSS speed replaced the held 10 m/s.
        let v = nav.state().map(|s| s.v_od).unwrap_or(0.0);
        assert!((v - 15.0).abs() < 0.3, "v_od {v}");
    }

    #[test]
    fn reverse_gear_makes_the_speed_negative() {
        let mut nav = Navigator::new(NavConfig::default());
        // Forward at 5 m/s, stop, then reverse at 2 m/s from 20 s.
        let speed = |t: f64| {
            if t < 10.0 {
                5.0
            } else if t < 20.0 {
                (5.0 - (t - 10.0)).max(0.0)
            } else {
                -2.0
            }
        };
        let gear = |t: f64| ((t - 19.0).abs() < 0.005).then_some(Measurement::ReverseGear(true));
        drive(&mut nav, 25.0, speed, |_| true, gear);
        let v = nav.state().map(|s| s.v_od).unwrap_or(0.0);
        assert!(v < -1.9 && v > -2.2, "v_od {v}");
    }
}
