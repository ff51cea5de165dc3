//! 3D-RISS mechanization (spec §2.4–2.8): attitude from two accelerometers and the odometer,
//! azimuth from the vertical gyro, velocity from the odometer speed, position by integration.
//!
//! One [`Riss::step`] is one IMU epoch. The caller (the navigator) decides the IMU clock and
//! hands in conditioned inputs: the yaw rate of this epoch (and the previous one, for the
//! trapezoidal azimuth), held/smoothed accelerations and the odometer speed with its smoothed
//! derivative a_od. Corrections from the EKF (gyro bias, a_od bias, odometer scale) are applied
//! here so the mechanization always runs on the best estimate (closed loop, spec §3.7).

use serde::{Deserialize, Serialize};

use super::earth::{self, gravity_of_sin, r_m_of_sin, r_n_of_sin, OMEGA_IE};

/// Sign of the centripetal compensation in the roll equation (spec §2.4, §8 #5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RollCompensation {
    /// \[T-fix\] r = −asin((f_x + v_od(ω_z − b_z)) / (g cos p)), correct for x-right/y-forward/z-up
    /// with ω_z positive counter-clockwise: in a left turn the centripetal specific force is
    /// −v ω_z along x.
    #[default]
    Add,
    /// \[T\] as printed in the thesis: r = −asin((f_x − v_od(ω_z − b_z)) / (g cos p)). Only right
    /// for sensors whose x or z axis sign is flipped.
    Subtract,
    /// No compensation (roll then spikes with turn rate; for diagnosis).
    None,
}

/// Mechanization options.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RissConfig {
    pub roll_compensation: RollCompensation,
    /// Clamp for |pitch| and |roll| (rad): sin arguments beyond ±1 from noisy accelerations are
    /// clipped and attitude is limited to what a road vehicle can physically reach.
    pub max_tilt_rad: f64,
}

impl Default for RissConfig {
    fn default() -> Self {
        RissConfig {
            roll_compensation: RollCompensation::Add,
            max_tilt_rad: 0.35,
        }
    }
}

/// Position, velocity and attitude of the mechanization.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct RissState {
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub height_m: f64,
    pub v_e: f64,
    pub v_n: f64,
    pub v_u: f64,
    /// Clockwise from true north, [0, 2π).
    pub azimuth_rad: f64,
    pub pitch_rad: f64,
    pub roll_rad: f64,
    /// Corrected odometer speed used in this epoch (scale applied), m/s.
    pub v_od: f64,
    /// Corrected odometer acceleration used for pitch (a_od bias removed), m/s².
    pub a_od: f64,
    /// Azimuth rate dA/dt of this epoch (rad/s), needed by the EKF's F matrix.
    pub azimuth_rate_rps: f64,
    /// Bias- and scale-corrected yaw rate ω_c of this epoch (rad/s).
    pub yaw_rate_corr_rps: f64,
}

/// Sensor inputs of one IMU epoch, already on the IMU clock.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RissInput {
    /// ω_z at this epoch, rad/s (raw, bias not removed).
    pub yaw_rate_rps: f64,
    /// ω_z at the previous epoch (for the trapezoidal azimuth increment).
    pub yaw_rate_prev_rps: f64,
    /// Transversal (right) specific force f_x, m/s².
    pub f_x: f64,
    /// Forward specific force f_y, m/s².
    pub f_y: f64,
    /// Raw odometer speed v_od, m/s.
    pub v_od: f64,
    /// Raw odometer-derived forward acceleration a_od (smoothed derivative), m/s².
    pub a_od: f64,
    /// Pitch from elsewhere (GNSS grade) when the forward accelerometer does not measure
    /// gravity; Eq. 2.5 is then not used.
    pub pitch_rad: Option<f64>,
}

/// Sensor-error estimates fed back from the EKF (spec §3.7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RissCorrections {
    /// Vertical-gyro bias b_z, rad/s.
    pub gyro_bias_rps: f64,
    /// Bias of the odometer-derived acceleration b_aod, m/s².
    pub a_od_bias_mps2: f64,
    /// Odometer scale k: v = k · v_od,raw.
    pub odo_scale: f64,
    /// Yaw-rate scale g: ω_c = g · (ω_z − b_z).
    pub gyro_scale: f64,
}

impl Default for RissCorrections {
    fn default() -> Self {
        RissCorrections {
            gyro_bias_rps: 0.0,
            a_od_bias_mps2: 0.0,
            odo_scale: 1.0,
            gyro_scale: 1.0,
        }
    }
}

/// Pitch from Eq. 2.5: p = asin((f_y − a_od)/g).
pub fn pitch_from_accel(f_y: f64, a_od: f64, g: f64, max_tilt_rad: f64) -> f64 {
    ((f_y - a_od) / g)
        .clamp(-1.0, 1.0)
        .asin()
        .clamp(-max_tilt_rad, max_tilt_rad)
}

/// Roll from Eq. 2.7 with the configured centripetal compensation.
pub fn roll_from_accel(
    f_x: f64,
    v_od: f64,
    yaw_rate_corr_rps: f64,
    pitch_rad: f64,
    g: f64,
    comp: RollCompensation,
    max_tilt_rad: f64,
) -> f64 {
    let centripetal = v_od * yaw_rate_corr_rps;
    let num = match comp {
        RollCompensation::Add => f_x + centripetal,
        RollCompensation::Subtract => f_x - centripetal,
        RollCompensation::None => f_x,
    };
    -(num / (g * pitch_rad.cos()))
        .clamp(-1.0, 1.0)
        .asin()
        .clamp(-max_tilt_rad, max_tilt_rad)
}

/// Azimuth rate of Eq. 2.8: dA/dt = −(ω_z − b_z − ω_ie sin φ − v_E tan φ/(R_N + h)).
pub fn azimuth_rate(omega_corr_rps: f64, lat_rad: f64, height_m: f64, v_e: f64) -> f64 {
    azimuth_rate_of_sin(omega_corr_rps, lat_rad.sin(), lat_rad, height_m, v_e)
}

/// [`azimuth_rate`] with sin φ given (the step shares one sine of the latitude among gravity,
/// the radii and this rate).
fn azimuth_rate_of_sin(
    omega_corr_rps: f64,
    sin_lat: f64,
    lat_rad: f64,
    height_m: f64,
    v_e: f64,
) -> f64 {
    -(omega_corr_rps - OMEGA_IE * sin_lat - v_e * lat_rad.tan() / (r_n_of_sin(sin_lat) + height_m))
}

/// The mechanization.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Riss {
    pub state: RissState,
    pub cfg: RissConfig,
}

impl Riss {
    pub fn new(state: RissState, cfg: RissConfig) -> Self {
        Riss { state, cfg }
    }

    /// Recompute attitude-dependent velocity from the current azimuth/pitch and speed (after an
    /// azimuth correction, so the output epoch is consistent).
    pub fn refresh_velocity(&mut self) {
        let s = &mut self.state;
        let (sa, ca) = s.azimuth_rad.sin_cos();
        let (sp, cp) = s.pitch_rad.sin_cos();
        s.v_e = s.v_od * sa * cp;
        s.v_n = s.v_od * ca * cp;
        s.v_u = s.v_od * sp;
    }

    /// One IMU epoch of length `dt` seconds (spec §2.8 steps 2–6).
    pub fn step(&mut self, dt: f64, u: &RissInput, c: &RissCorrections) {
        let prev = self.state;
        let s = &mut self.state;
        let v = u.v_od * c.odo_scale;
        let a = u.a_od * c.odo_scale - c.a_od_bias_mps2;
        // One sine of the start latitude serves gravity, the azimuth rate and R_M below (the
        // same doubles as each function taking its own).
        let sin_lat = prev.lat_rad.sin();
        let g = gravity_of_sin(sin_lat, prev.height_m);

        // Attitude (Eqs. 2.5, 2.7).
        s.pitch_rad = match u.pitch_rad {
            Some(p) if p.is_finite() => p.clamp(-self.cfg.max_tilt_rad, self.cfg.max_tilt_rad),
            _ => pitch_from_accel(u.f_y, a, g, self.cfg.max_tilt_rad),
        };
        let omega_now = (u.yaw_rate_rps - c.gyro_bias_rps) * c.gyro_scale;
        s.roll_rad = roll_from_accel(
            u.f_x,
            v,
            omega_now,
            s.pitch_rad,
            g,
            self.cfg.roll_compensation,
            self.cfg.max_tilt_rad,
        );

        // Azimuth (Eq. 2.8): trapezoid of the two gyro samples bounding the interval; the
        // Earth- and transport-rate terms are evaluated at the start of the interval.
        let omega_mean =
            (0.5 * (u.yaw_rate_rps + u.yaw_rate_prev_rps) - c.gyro_bias_rps) * c.gyro_scale;
        s.yaw_rate_corr_rps = omega_mean;
        let a_dot = azimuth_rate_of_sin(omega_mean, sin_lat, prev.lat_rad, prev.height_m, prev.v_e);
        s.azimuth_rate_rps = a_dot;
        s.azimuth_rad = earth::wrap_2pi(prev.azimuth_rad + dt * a_dot);

        // Velocity (Eq. 2.9).
        s.v_od = v;
        s.a_od = a;
        let (sa, ca) = s.azimuth_rad.sin_cos();
        let (sp, cp) = s.pitch_rad.sin_cos();
        s.v_e = v * sa * cp;
        s.v_n = v * ca * cp;
        s.v_u = v * sp;

        // Position (Eq. 2.10), trapezoidal in velocity, radii at the mid-point.
        let v_n_mean = 0.5 * (prev.v_n + s.v_n);
        let v_e_mean = 0.5 * (prev.v_e + s.v_e);
        let v_u_mean = 0.5 * (prev.v_u + s.v_u);
        let h_mid = prev.height_m + 0.5 * dt * v_u_mean;
        let lat_mid = prev.lat_rad + 0.5 * dt * v_n_mean / (r_m_of_sin(sin_lat) + h_mid);
        let (sin_mid, cos_mid) = lat_mid.sin_cos();
        s.lat_rad = prev.lat_rad + dt * v_n_mean / (r_m_of_sin(sin_mid) + h_mid);
        s.lon_rad = prev.lon_rad + dt * v_e_mean / ((r_n_of_sin(sin_mid) + h_mid) * cos_mid);
        s.height_m = prev.height_m + dt * v_u_mean;
        if s.lon_rad > std::f64::consts::PI {
            s.lon_rad -= std::f64::consts::TAU;
        } else if s.lon_rad < -std::f64::consts::PI {
            s.lon_rad += std::f64::consts::TAU;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::earth::{enu_from_geodetic, geodetic_from_enu, r_m, r_n, Geodetic};

    fn start(lat_deg: f64, lon_deg: f64, az: f64, v: f64) -> Riss {
        let mut r = Riss::new(
            RissState {
                lat_rad: lat_deg.to_radians(),
                lon_rad: lon_deg.to_radians(),
                height_m: 100.0,
                azimuth_rad: az,
                v_od: v,
                ..Default::default()
            },
            RissConfig::default(),
        );
        r.refresh_velocity();
        r
    }

    /// Meridian arc length between two latitudes at height h by composite Simpson's rule.
    fn meridian_arc(lat0: f64, lat1: f64, h: f64) -> f64 {
        let n = 20_000;
        let dl = (lat1 - lat0) / n as f64;
        let mut s = 0.0;
        for i in 0..=n {
            let w = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            s += w * (r_m(lat0 + i as f64 * dl) + h);
        }
        s * dl / 3.0
    }

    #[test]
    fn straight_along_meridian_reproduces_arc_length() {
        let v = 20.0;
        let dt = 0.01;
        let mut r = start(44.0, -76.0, 0.0, v);
        // Truth latitude for the perfect gyro (which senses the Earth-rate projection).
        let mut lat_true = r.state.lat_rad;
        let mut w_prev = OMEGA_IE * lat_true.sin();
        let c = RissCorrections::default();
        let steps = 60_000;
        for _ in 0..steps {
            // RK4 of dφ/dt = v/(R_M+h) for the truth.
            let f = |l: f64| v / (r_m(l) + 100.0);
            let k1 = f(lat_true);
            let k2 = f(lat_true + 0.5 * dt * k1);
            let k3 = f(lat_true + 0.5 * dt * k2);
            let k4 = f(lat_true + dt * k3);
            lat_true += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            let w = OMEGA_IE * lat_true.sin();
            r.step(
                dt,
                &RissInput {
                    yaw_rate_rps: w,
                    yaw_rate_prev_rps: w_prev,
                    v_od: v,
                    ..Default::default()
                },
                &c,
            );
            w_prev = w;
        }
        let arc = meridian_arc(44f64.to_radians(), r.state.lat_rad, 100.0);
        assert!(
            (arc - v * dt * steps as f64).abs() < 0.01,
            "along-track {arc}"
        );
        let (e, _) = earth::dlatlon_to_en_m(
            r.state.lat_rad,
            100.0,
            0.0,
            r.state.lon_rad - (-76f64).to_radians(),
        );
        assert!(e.abs() < 0.01, "cross-track {e}");
        assert!((r.state.height_m - 100.0).abs() < 1e-9);
    }

    #[test]
    fn straight_along_parallel_reproduces_longitude() {
        let v = 20.0;
        let dt = 0.01;
        let lat = 44f64.to_radians();
        let h = 100.0;
        let mut r = start(44.0, -76.0, std::f64::consts::FRAC_PI_2, v);
        // Following a parallel needs the vehicle to turn left at the transport rate, plus the
        // Earth-rate projection a strapdown gyro senses.
        let w = OMEGA_IE * lat.sin() + v * lat.tan() / (r_n(lat) + h);
        let c = RissCorrections::default();
        let steps = 60_000;
        for _ in 0..steps {
            let u = RissInput {
                yaw_rate_rps: w,
                yaw_rate_prev_rps: w,
                v_od: v,
                ..Default::default()
            };
            r.step(dt, &u, &c);
        }
        let t = dt * steps as f64;
        let lon_true = (-76f64).to_radians() + v * t / ((r_n(lat) + h) * lat.cos());
        let (de, dn) =
            earth::dlatlon_to_en_m(lat, h, r.state.lat_rad - lat, r.state.lon_rad - lon_true);
        assert!(de.abs() < 0.01 && dn.abs() < 0.01, "de {de} dn {dn}");
    }

    #[test]
    fn constant_rate_circle_closes() {
        let v = 10.0;
        let omega_c = 0.1; // left turn, radius 100 m
        let radius = v / omega_c;
        let dt = 0.01;
        let o = Geodetic::from_deg(45.0, 7.0, 200.0);
        // Start heading north at the circle's east-most point; centre is 100 m west.
        let centre = [-radius, 0.0];
        let mut r = Riss::new(
            RissState {
                lat_rad: o.lat_rad,
                lon_rad: o.lon_rad,
                height_m: o.height_m,
                azimuth_rad: 0.0,
                v_od: v,
                ..Default::default()
            },
            RissConfig::default(),
        );
        r.refresh_velocity();
        let truth = |t: f64| {
            let th = omega_c * t; // angle swept counter-clockwise
            geodetic_from_enu(
                &o,
                [
                    centre[0] + radius * th.cos(),
                    centre[1] + radius * th.sin(),
                    0.0,
                ],
            )
        };
        let gyro = |t: f64| omega_c + OMEGA_IE * truth(t).lat_rad.sin();
        let c = RissCorrections::default();
        let steps = 60_000;
        let mut max_roll: f64 = 0.0;
        let mut max_err: f64 = 0.0;
        for k in 0..steps {
            let t0 = k as f64 * dt;
            let u = RissInput {
                yaw_rate_rps: gyro(t0 + dt),
                yaw_rate_prev_rps: gyro(t0),
                f_x: -v * omega_c,
                f_y: 0.0,
                v_od: v,
                a_od: 0.0,
                pitch_rad: None,
            };
            r.step(dt, &u, &c);
            max_roll = max_roll.max(r.state.roll_rad.abs());
            if k % 100 == 99 {
                let p = Geodetic {
                    lat_rad: r.state.lat_rad,
                    lon_rad: r.state.lon_rad,
                    height_m: r.state.height_m,
                };
                let d = enu_from_geodetic(&truth(t0 + dt), &p);
                max_err = max_err.max(d[0].hypot(d[1]));
            }
        }
        assert!(max_err < 0.01, "max 2D error {max_err} m");
        // Flat turn: the [T-fix] centripetal compensation keeps roll at zero, up to the
        // v·ω_ie·sin φ / g ≈ 5e-5 rad the Eq. 2.7 form leaves because the gyro also senses the
        // Earth rate (uncompensated, the turn alone would give ≈ 0.1 rad).
        assert!(max_roll < 1e-4, "roll {max_roll}");
    }

    #[test]
    fn thesis_roll_sign_spikes_in_a_flat_turn() {
        let g = 9.8;
        let r_fix = roll_from_accel(-2.0, 20.0, 0.1, 0.0, g, RollCompensation::Add, 1.0);
        let r_lit = roll_from_accel(-2.0, 20.0, 0.1, 0.0, g, RollCompensation::Subtract, 1.0);
        assert!(r_fix.abs() < 1e-12);
        assert!(r_lit.abs() > 0.3);
    }

    #[test]
    fn pitch_from_uphill_specific_force() {
        let g = 9.8;
        let p = 0.05f64;
        // Constant speed uphill: the accelerometer senses g sin p only.
        let est = pitch_from_accel(g * p.sin() + 0.7, 0.7, g, 0.35);
        assert!((est - p).abs() < 1e-12);
        // Garbage is clipped, not NaN.
        assert!(pitch_from_accel(1e9, 0.0, g, 0.35).is_finite());
    }
}
