//! Lever-arm correction between the radar and the IMU (spec §5.4, thesis Eq. 4.23,
//! L3385-3433): `P_IMU = P_Rad − D⁻¹ R_b^l ΔP^b`, with `D⁻¹ = diag(1/((R_N+h) cos φ), 1/(R_M+h), 1)`
//! acting on the ENU vector (position ordered [λ, φ, h]) and R_b^l the body-to-local-level
//! rotation of spec §2.7 (body x right, y forward, z up; ENU local level).

use crate::nav::earth::{r_m, r_n};

/// R_b^l of spec §2.7 for azimuth A (clockwise from north), pitch p, roll r (rad).
pub fn r_b_l(azimuth: f64, pitch: f64, roll: f64) -> [[f64; 3]; 3] {
    let (sa, ca) = azimuth.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sr, cr) = roll.sin_cos();
    [
        [ca * cr + sa * sp * sr, sa * cp, ca * sr - sa * sp * cr],
        [-sa * cr + ca * sp * sr, ca * cp, -sa * sr - ca * sp * cr],
        [-cp * sr, sp, cp * cr],
    ]
}

/// The body vector `v_b` in ENU metres.
pub fn body_to_enu(azimuth: f64, pitch: f64, roll: f64, v_b: [f64; 3]) -> [f64; 3] {
    let c = r_b_l(azimuth, pitch, roll);
    std::array::from_fn(|i| c[i][0] * v_b[0] + c[i][1] * v_b[1] + c[i][2] * v_b[2])
}

/// A geodetic position, radians and metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatLonH {
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub h_m: f64,
}

/// Moves `p` by the ENU offset `enu` (m) with the D⁻¹ of Eq. 4.23 (`sign` = +1 adds, −1 removes).
pub fn offset(p: LatLonH, enu: [f64; 3], sign: f64) -> LatLonH {
    let rn = (r_n(p.lat_rad) + p.h_m) * p.lat_rad.cos();
    let rm = r_m(p.lat_rad) + p.h_m;
    LatLonH {
        lat_rad: p.lat_rad + sign * enu[1] / rm,
        lon_rad: p.lon_rad + sign * enu[0] / rn,
        h_m: p.h_m + sign * enu[2],
    }
}

/// Eq. 4.23: the IMU position from the radar position, the attitude and the radar's body
/// offset ΔP^b (thesis: [0.005, 1.82, 0.01] m).
pub fn imu_from_radar(
    p_rad: LatLonH,
    azimuth: f64,
    pitch: f64,
    roll: f64,
    dp_b: [f64; 3],
) -> LatLonH {
    offset(p_rad, body_to_enu(azimuth, pitch, roll, dp_b), -1.0)
}

/// The inverse: where the radar is when the IMU is at `p_imu`.
pub fn radar_from_imu(
    p_imu: LatLonH,
    azimuth: f64,
    pitch: f64,
    roll: f64,
    dp_b: [f64; 3],
) -> LatLonH {
    offset(p_imu, body_to_enu(azimuth, pitch, roll, dp_b), 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: LatLonH = LatLonH {
        lat_rad: 0.8,
        lon_rad: -1.3,
        h_m: 100.0,
    };

    #[test]
    fn radar_ahead_of_the_imu_heading_east_sits_east_of_it() {
        // Heading east (A = 90°), level: the radar 1.82 m forward is 1.82 m east, 0.005 m right
        // (= south), 0.01 m up.
        let dp = [0.005, 1.82, 0.01];
        let enu = body_to_enu(90f64.to_radians(), 0.0, 0.0, dp);
        assert!((enu[0] - 1.82).abs() < 1e-12);
        assert!((enu[1] + 0.005).abs() < 1e-12);
        assert!((enu[2] - 0.01).abs() < 1e-12);
        let rad = radar_from_imu(P, 90f64.to_radians(), 0.0, 0.0, dp);
        let rn = (r_n(P.lat_rad) + P.h_m) * P.lat_rad.cos();
        assert!(((rad.lon_rad - P.lon_rad) * rn - 1.82).abs() < 1e-9);
        // Eq. 4.23 brings it back exactly.
        let back = imu_from_radar(rad, 90f64.to_radians(), 0.0, 0.0, dp);
        // Exact up to the latitude change inside D⁻¹ (µm).
        assert!((back.lat_rad - P.lat_rad).abs() < 1e-13);
        assert!((back.lon_rad - P.lon_rad).abs() < 1e-13);
        assert!((back.h_m - P.h_m).abs() < 1e-12);
    }

    #[test]
    fn rotation_is_orthonormal_and_its_forward_column_matches_eq_2_9() {
        let (a, p, r) = (0.7, 0.05, -0.03);
        let c = r_b_l(a, p, r);
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| c[k][i] * c[k][j]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-12);
            }
        }
        let f = body_to_enu(a, p, r, [0.0, 1.0, 0.0]);
        assert!((f[0] - a.sin() * p.cos()).abs() < 1e-15);
        assert!((f[1] - a.cos() * p.cos()).abs() < 1e-15);
        assert!((f[2] - p.sin()).abs() < 1e-15);
    }
}
