//! Tilt compensation and magnetic heading (spec §4.2 steps 3-4, \[T-fix\] for thesis Eqs. 3.5, 3.9,
//! 3.10; spec §8 rows 17-18).
//!
//! The thesis's "leveling matrix" (Eq. 3.5) is the ECEF→ENU rotation with renamed angles; we use the
//! first two rows of the body-to-level rotation R_b^l at A = 0 instead (body x right, y forward,
//! z up; pitch p nose-up positive, roll r right-side-down positive, as in the RISS of spec §2.4):
//!
//! ```text
//! h_right = cos r·u_x + sin r·u_z
//! h_fwd   = sin p sin r·u_x + cos p·u_y − sin p cos r·u_z
//! A_m     = atan2(−h_right, h_fwd)      (clockwise from magnetic north, continuous, all quadrants)
//! ```
//!
//! which replaces the discontinuous quadrant rules of Eq. 3.10.

use std::f64::consts::{PI, TAU};

/// Level a normalised body-frame field `u = [u_x, u_y, u_z]`; returns `(h_right, h_fwd)`.
pub fn level(u: [f64; 3], pitch_rad: f64, roll_rad: f64) -> (f64, f64) {
    let (sp, cp) = pitch_rad.sin_cos();
    let (sr, cr) = roll_rad.sin_cos();
    let h_right = cr * u[0] + sr * u[2];
    let h_fwd = sp * sr * u[0] + cp * u[1] - sp * cr * u[2];
    (h_right, h_fwd)
}

/// Body-frame components of a level-frame (ENU) vector for a vehicle at azimuth `azimuth_rad`
/// (clockwise from north), pitch and roll: `v_b = R_b^lᵀ v_l` with `R_b^l = R_z(−A) R_x(p) R_y(r)`,
/// applied as three elementary rotations.
pub fn body_from_level(v: [f64; 3], azimuth_rad: f64, pitch_rad: f64, roll_rad: f64) -> [f64; 3] {
    // R_z(−A)ᵀ = R_z(A).
    let (sa, ca) = azimuth_rad.sin_cos();
    let a = [ca * v[0] - sa * v[1], sa * v[0] + ca * v[1], v[2]];
    // R_x(p)ᵀ = R_x(−p).
    let (sp, cp) = pitch_rad.sin_cos();
    let b = [a[0], cp * a[1] + sp * a[2], -sp * a[1] + cp * a[2]];
    // R_y(r)ᵀ = R_y(−r).
    let (sr, cr) = roll_rad.sin_cos();
    [cr * b[0] - sr * b[2], b[1], sr * b[0] + cr * b[2]]
}

/// Magnetic heading from the levelled field, radians clockwise from magnetic north, [0, 2π).
pub fn magnetic_heading(h_right: f64, h_fwd: f64) -> f64 {
    wrap_2pi((-h_right).atan2(h_fwd))
}

/// Wrap to [0, 2π).
pub fn wrap_2pi(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    // rem_euclid can return TAU itself for tiny negative inputs.
    if w >= TAU {
        0.0
    } else {
        w
    }
}

/// Wrap to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let w = wrap_2pi(a);
    if w > PI {
        w - TAU
    } else {
        w
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    type M3 = [[f64; 3]; 3];

    fn mul(a: &M3, b: &M3) -> M3 {
        let mut c = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        c
    }

    /// Elementary right-handed rotations (independent of the closed form under test).
    fn rx(a: f64) -> M3 {
        let (s, c) = a.sin_cos();
        [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
    }
    fn ry(a: f64) -> M3 {
        let (s, c) = a.sin_cos();
        [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    }
    fn rz(a: f64) -> M3 {
        let (s, c) = a.sin_cos();
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    }

    /// Body-frame field of a level-frame (ENU) field for a vehicle at true azimuth `azimuth`
    /// (clockwise from north), pitch and roll: v_b = (R_z(−A) R_x(p) R_y(r))ᵀ v_enu.
    pub(crate) fn body_field(enu: [f64; 3], azimuth: f64, pitch: f64, roll: f64) -> [f64; 3] {
        let r_bl = mul(&rz(-azimuth), &mul(&rx(pitch), &ry(roll)));
        let mut v = [0.0; 3];
        for (j, vj) in v.iter_mut().enumerate() {
            *vj = (0..3).map(|i| r_bl[i][j] * enu[i]).sum();
        }
        v
    }

    /// ENU field vector from WMM-style north X, east Y, down Z.
    pub(crate) fn enu_from_xyz(x_north: f64, y_east: f64, z_down: f64) -> [f64; 3] {
        [y_east, x_north, -z_down]
    }

    #[test]
    fn heading_recovered_for_any_attitude() {
        // Field with zero declination (magnetic north = true north), dip ≈ 73° like Kingston.
        let enu = enu_from_xyz(15_000.0, 0.0, 50_000.0);
        let h = 15_000.0;
        for a_deg in (0..360).step_by(15) {
            for (p_deg, r_deg) in [
                (0.0f64, 0.0f64),
                (5.0, 0.0),
                (0.0, -7.0),
                (8.0, 6.0),
                (-10.0, 4.0),
            ] {
                let a = (a_deg as f64).to_radians();
                let b = body_field(enu, a, p_deg.to_radians(), r_deg.to_radians());
                let u = [b[0] / h, b[1] / h, b[2] / h];
                let (hr, hf) = level(u, p_deg.to_radians(), r_deg.to_radians());
                assert!((hr.hypot(hf) - 1.0).abs() < 1e-12);
                let got = magnetic_heading(hr, hf);
                assert!(
                    wrap_pi(got - a).abs() < 1e-12,
                    "A {a_deg} p {p_deg} r {r_deg}: {}",
                    got.to_degrees()
                );
            }
        }
    }

    #[test]
    fn reduces_to_thesis_form_for_x_forward_sensor() {
        // Spec §4.2 check: a sensor with x forward and y right, level, gives −atan(ĥ_y/ĥ_x).
        for a_deg in [-60.0f64, -20.0, 0.0, 30.0, 75.0] {
            let a = a_deg.to_radians();
            let sensor_x_fwd = a.cos();
            let sensor_y_right = -a.sin();
            // body: x right = sensor y, y forward = sensor x.
            let (hr, hf) = level([sensor_y_right, sensor_x_fwd, 0.0], 0.0, 0.0);
            let ours = wrap_pi(magnetic_heading(hr, hf));
            let thesis = -(sensor_y_right / sensor_x_fwd).atan();
            assert!((ours - thesis).abs() < 1e-12);
        }
    }

    #[test]
    fn body_from_level_matches_matrix_product() {
        let v = [0.3, -1.2, 2.5];
        for (a, p, r) in [
            (0.0, 0.0, 0.0),
            (1.0, 0.1, -0.2),
            (-2.5, -0.3, 0.05),
            (4.0, 0.2, 0.3),
        ] {
            let want = body_field(v, a, p, r);
            let got = body_from_level(v, a, p, r);
            for i in 0..3 {
                assert!((want[i] - got[i]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn wraps() {
        assert_eq!(wrap_2pi(-1e-18), 0.0);
        assert!((wrap_2pi(-0.5) - (TAU - 0.5)).abs() < 1e-15);
        assert!((wrap_2pi(7.0) - (7.0 - TAU)).abs() < 1e-15);
        assert_eq!(wrap_pi(PI), PI);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-15);
        assert!((wrap_pi(3.5 * PI) + 0.5 * PI).abs() < 1e-12);
    }
}
