//! Radar dead reckoning during a GNSS outage (spec §5.3 Eqs. 4.19-4.22 and §5.5 Table 4.1):
//! the radar's position starts from the last integrated RISS/GNSS solution (moved to the radar
//! by the lever arm) and advances by the radar-derived distance along the azimuth,
//! `ΔE = Δd sin A`, `ΔN = Δd cos A`, `φ += ΔN/(R_M+h)`, `λ += ΔE/((R_N+h) cos φ)`.
//!
//! \[D\] (spec §8 row 25) The azimuth is the EKF-corrected filter azimuth by default; the
//! thesis's Eq. 4.21 variant integrates `dA/dt = −(ω_z − ω_ie sin φ)` from the azimuth at the
//! outage start (gyro only, no bias or transport term).

use crate::nav::earth::OMEGA_IE;

use super::lever_arm::{offset, LatLonH};

/// Where the azimuth of the radar positioning comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AzimuthSource {
    /// The navigator's corrected azimuth (with magnetic updates in Mag/Rad/RISS/GNSS).
    #[default]
    Filter,
    /// Eq. 4.21: the heading gyro integrated from the outage start.
    Gyro,
}

/// The radar position being integrated through one outage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadarDr {
    /// Radar position.
    pub p_rad: LatLonH,
    /// Eq. 4.21 azimuth, rad.
    pub azimuth_gyro: f64,
    /// Outage start time, s.
    pub t_start: f64,
    /// Distance integrated so far, m.
    pub distance_m: f64,
}

impl RadarDr {
    /// Table 4.1 step 3a: start at the radar position `p_rad` with azimuth `azimuth`.
    pub fn start(t: f64, p_rad: LatLonH, azimuth: f64) -> Self {
        Self {
            p_rad,
            azimuth_gyro: azimuth,
            t_start: t,
            distance_m: 0.0,
        }
    }

    /// Advances the gyro azimuth over `dt_s` with the yaw rate ω_z (rad/s, left positive).
    pub fn turn(&mut self, yaw_rate_rps: f64, dt_s: f64) {
        if yaw_rate_rps.is_finite() && dt_s.is_finite() {
            let rate = -(yaw_rate_rps - OMEGA_IE * self.p_rad.lat_rad.sin());
            self.azimuth_gyro = (self.azimuth_gyro + rate * dt_s).rem_euclid(std::f64::consts::TAU);
        }
    }

    /// Moves the radar by `d_m` along `azimuth` (Eqs. 4.19-4.20, 4.22); the height follows
    /// `h_m` (the RISS height: the radar gives none).
    pub fn advance(&mut self, d_m: f64, azimuth: f64, h_m: f64) {
        if !(d_m.is_finite() && azimuth.is_finite()) {
            return;
        }
        let (s, c) = azimuth.sin_cos();
        let mut p = offset(self.p_rad, [d_m * s, d_m * c, 0.0], 1.0);
        if h_m.is_finite() {
            p.h_m = h_m;
        }
        self.p_rad = p;
        self.distance_m += d_m.abs();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::earth::{r_m, r_n};

    #[test]
    fn a_quarter_circle_at_constant_speed_ends_where_geometry_says() {
        // 10 m/s, left turn of radius 100 m for a quarter turn (π/2 · 100 m = 157 m), from
        // heading north: the end point is 100 m north and 100 m west of the start.
        let p0 = LatLonH {
            lat_rad: 0.5,
            lon_rad: 0.1,
            h_m: 0.0,
        };
        let mut dr = RadarDr::start(0.0, p0, 0.0);
        let (v, w, dt) = (10.0, 0.1, 0.001);
        let n = ((std::f64::consts::FRAC_PI_2 / w) / dt).round() as usize;
        for _ in 0..n {
            // Midpoint azimuth: the heading changes along the step.
            let a0 = dr.azimuth_gyro;
            dr.turn(w + OMEGA_IE * p0.lat_rad.sin(), dt);
            let mut da = dr.azimuth_gyro - a0;
            if da > std::f64::consts::PI {
                da -= std::f64::consts::TAU;
            }
            dr.advance(v * dt, a0 + 0.5 * da, 0.0);
        }
        let north = (dr.p_rad.lat_rad - p0.lat_rad) * r_m(p0.lat_rad);
        let east = (dr.p_rad.lon_rad - p0.lon_rad) * r_n(p0.lat_rad) * p0.lat_rad.cos();
        assert!((north - 100.0).abs() < 0.05, "north {north}");
        assert!((east + 100.0).abs() < 0.05, "east {east}");
        assert!((dr.azimuth_gyro - 1.5 * std::f64::consts::PI).abs() < 1e-3);
        assert!((dr.distance_m - 157.08).abs() < 0.01);
    }

    #[test]
    fn non_finite_steps_are_ignored() {
        let p0 = LatLonH {
            lat_rad: 0.5,
            lon_rad: 0.1,
            h_m: 3.0,
        };
        let mut dr = RadarDr::start(0.0, p0, 1.0);
        dr.advance(f64::NAN, 0.0, 0.0);
        dr.turn(f64::INFINITY, 0.1);
        assert_eq!(dr.p_rad, p0);
        assert_eq!(dr.azimuth_gyro, 1.0);
    }
}
