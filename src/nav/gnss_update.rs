//! The GNSS measurement of the EKF (spec §3.5 (a), §8 #41): fix validity, the position and
//! velocity sigmas (GST, else HDOP × UERE by fix quality), the ENU velocity from speed and
//! course, and the gated position(+velocity) update.
//!
//! The navigator decides *when* a fix is used and at which mechanized state it is compared; this
//! module owns *what* the measurement is.

use nalgebra::{SMatrix, SVector};

use super::config::GnssConfig;
use super::earth::{self, r_m, r_n};
use super::ekf::{idx, Ekf, ErrorModel, UpdateOutcome, N};
use super::riss::RissState;
use crate::gnss::{FixMode, GnssFix};

/// Whether a fix may be used at all (fix quality, HDOP, satellites, finite coordinates).
pub fn fix_valid(g: &GnssConfig, fix: &GnssFix) -> bool {
    fix.quality > 0
        && fix.mode >= FixMode::Fix2d
        && fix.lat_deg.is_finite()
        && fix.lon_deg.is_finite()
        && fix.lat_deg.abs() <= 90.0
        && fix.lon_deg.abs() <= 180.0
        && fix.hdop.is_none_or(|h| h.is_finite() && h <= g.max_hdop)
        && fix.sats.is_none_or(|n| n >= g.min_sats)
}

/// North, east and vertical 1-sigma of a fix: GST sigmas where present, else HDOP × UERE
/// scaled by fix quality.
pub fn sigmas(g: &GnssConfig, fix: &GnssFix) -> (f64, f64, f64) {
    let pos = |v: Option<f64>| v.filter(|x| x.is_finite() && *x > 0.0);
    let hdop_sigma = {
        let hdop = pos(fix.hdop).unwrap_or(g.default_hdop);
        match fix.quality {
            4 => g.rtk_fixed_sigma_m,
            5 => g.rtk_float_sigma_m,
            2 | 9 => hdop * g.uere_m * g.dgps_factor,
            _ => hdop * g.uere_m,
        }
    };
    let s_n = pos(fix.sigma_lat_m)
        .unwrap_or(hdop_sigma)
        .max(g.min_sigma_m);
    let s_e = pos(fix.sigma_lon_m)
        .unwrap_or(hdop_sigma)
        .max(g.min_sigma_m);
    let s_h = pos(fix.sigma_alt_m)
        .unwrap_or(g.vertical_factor * s_n.max(s_e))
        .max(g.min_sigma_m);
    (s_n, s_e, s_h)
}

/// GNSS ENU velocity (E, N) from speed and course, when meaningful.
pub fn velocity(g: &GnssConfig, fix: &GnssFix) -> Option<(f64, f64)> {
    let sp = fix
        .speed_mps
        .filter(|v| v.is_finite() && *v >= 0.0 && *v < 150.0)?;
    if sp < g.standstill_speed_mps {
        return Some((0.0, 0.0));
    }
    if sp < g.min_course_speed_mps {
        return None;
    }
    let c = fix.course_deg.filter(|c| c.is_finite())?.to_radians();
    Some((sp * c.sin(), sp * c.cos()))
}

/// The fix's height (ellipsoidal, else MSL).
pub fn height(fix: &GnssFix) -> Option<f64> {
    fix.alt_hae_m.or(fix.alt_msl_m).filter(|h| h.is_finite())
}

/// The antenna's offset from the navigation reference point in ENU metres at attitude `s`
/// (R_b^l of spec §2.7 applied to the body lever arm `antenna_m`, right/forward/up).
pub fn antenna_enu(g: &GnssConfig, s: &RissState) -> [f64; 3] {
    let l = g.antenna_m;
    if l == [0.0; 3] {
        return l;
    }
    let (sa, ca) = s.azimuth_rad.sin_cos();
    let (sp, cp) = s.pitch_rad.sin_cos();
    let (sr, cr) = s.roll_rad.sin_cos();
    let c = [
        [ca * cr + sa * sp * sr, sa * cp, ca * sr - sa * sp * cr],
        [-sa * cr + ca * sp * sr, ca * cp, -sa * sr - ca * sp * cr],
        [-cp * sr, sp, cp * cr],
    ];
    std::array::from_fn(|i| c[i][0] * l[0] + c[i][1] * l[1] + c[i][2] * l[2])
}

/// A fix moved from the antenna to the navigation reference point: where the reference point
/// was when the antenna was at the fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferencePoint {
    pub lat_rad: f64,
    pub lon_rad: f64,
    /// `None` when the fix has no height.
    pub height_m: Option<f64>,
}

/// The fix moved from the antenna to the navigation reference point with the attitude of `s`,
/// for the navigator's innovation checks, resets and initialization (one place, so the three
/// cannot disagree on the lever arm's sign or its height term).
pub fn reference_point(g: &GnssConfig, fix: &GnssFix, s: &RissState) -> ReferencePoint {
    let arm = antenna_enu(g, s);
    let lat = fix.lat_deg.to_radians();
    let fix_h = height(fix);
    let h = fix_h.unwrap_or(s.height_m);
    ReferencePoint {
        lat_rad: lat - arm[1] / (r_m(lat) + h),
        lon_rad: fix.lon_deg.to_radians() - arm[0] / ((r_n(lat) + h) * lat.cos()),
        height_m: fix_h.map(|h| h - arm[2]),
    }
}

/// Chi-square gates for 3 and 5 rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gates {
    pub pos3: f64,
    pub posvel5: f64,
}

/// One gated GNSS update against the mechanized state `s` at the fix's epoch (its GNSS time
/// tag put on the bus clock by [`super::clock_offset`]).
pub fn update(
    ekf: &mut Ekf,
    g: &GnssConfig,
    gates: Gates,
    fix: &GnssFix,
    s: &RissState,
) -> UpdateOutcome {
    let (s_n, s_e, s_h) = sigmas(g, fix);
    let rm_h = r_m(s.lat_rad) + s.height_m;
    let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
    // The fix is the antenna: predicted fix = reference point + R_b^l l. Its azimuth error
    // moves the predicted antenna by ∂(R l)/∂A δA = (a_N, −a_E) (level car), so the position
    // rows also observe the azimuth (a few cm per degree for a 0.4 m arm).
    let arm = antenna_enu(g, s);
    let (dh, var_h) = match (height(fix), g.use_height) {
        (Some(h), true) => (s.height_m + arm[2] - h, s_h * s_h),
        _ => (0.0, 1e8),
    };
    let d_lat = s.lat_rad + arm[1] / rm_h - fix.lat_deg.to_radians();
    let d_lon = earth::wrap_pi(s.lon_rad + arm[0] / rn_h - fix.lon_deg.to_radians());
    let vel = if g.use_velocity {
        velocity(g, fix)
    } else {
        None
    };
    let mut pos_rows = SMatrix::<f64, 3, N>::zeros();
    pos_rows[(0, idx::LAT)] = 1.0;
    pos_rows[(1, idx::LON)] = 1.0;
    pos_rows[(2, idx::H)] = 1.0;
    if ekf.model() == ErrorModel::Extended {
        pos_rows[(0, idx::AZ)] = -arm[0] / rm_h;
        pos_rows[(1, idx::AZ)] = arm[1] / rn_h;
    }
    if let Some((ve, vn)) = vel {
        // Antenna velocity = reference velocity + R_b^l (ω × l), ω = (0, 0, ω_z) (up, left
        // positive): ω × l = (−ω_z l_y, ω_z l_x, 0) in the body frame.
        let l = g.antenna_m;
        let w = s.yaw_rate_corr_rps;
        let rot = antenna_enu(
            &GnssConfig {
                antenna_m: [-w * l[1], w * l[0], 0.0],
                ..*g
            },
            s,
        );
        let dz = SVector::<f64, 5>::new(d_lat, d_lon, dh, s.v_e + rot[0] - ve, s.v_n + rot[1] - vn);
        let mut h = SMatrix::<f64, 5, N>::zeros();
        h.fixed_rows_mut::<3>(0).copy_from(&pos_rows);
        h[(3, idx::VE)] = 1.0;
        h[(4, idx::VN)] = 1.0;
        if ekf.model() == ErrorModel::Extended {
            h[(3, idx::AZ)] = s.v_n;
            h[(4, idx::AZ)] = -s.v_e;
            h[(3, idx::SCALE)] = s.v_e;
            h[(4, idx::SCALE)] = s.v_n;
        }
        let sv = g.velocity_sigma_mps.powi(2);
        let r = SMatrix::<f64, 5, 5>::from_diagonal(&SVector::<f64, 5>::new(
            (s_n / rm_h).powi(2),
            (s_e / rn_h).powi(2),
            var_h,
            sv,
            sv,
        ));
        ekf.update(&dz, &h, &r, gates.posvel5)
    } else {
        let dz = SVector::<f64, 3>::new(d_lat, d_lon, dh);
        let r = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::<f64, 3>::new(
            (s_n / rm_h).powi(2),
            (s_e / rn_h).powi(2),
            var_h,
        ));
        ekf.update(&dz, &pos_rows, &r, gates.pos3)
    }
}
