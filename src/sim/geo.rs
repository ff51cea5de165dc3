//! WGS84 helpers the simulator and the evaluator need: radii of curvature, normal gravity,
//! Earth rate, and small local-tangent-plane conversions (spec §2.3). Kept local to `sim` so the
//! simulator does not depend on the navigator it is used to test.

/// WGS84 semi-major axis, m.
pub const A_M: f64 = 6_378_137.0;
/// WGS84 first eccentricity squared.
pub const E2: f64 = 0.006_694_379_990_14;
/// Earth rotation rate, rad/s.
pub const OMEGA_IE: f64 = 7.292_115e-5;

/// Meridian radius of curvature R_M, m.
pub fn r_m(lat_rad: f64) -> f64 {
    let s = lat_rad.sin();
    A_M * (1.0 - E2) / (1.0 - E2 * s * s).powf(1.5)
}

/// Prime-vertical radius of curvature R_N, m.
pub fn r_n(lat_rad: f64) -> f64 {
    let s = lat_rad.sin();
    A_M / (1.0 - E2 * s * s).sqrt()
}

/// Normal gravity magnitude (spec §2.3 [T-fix] form), m/s².
pub fn gravity(lat_rad: f64, h_m: f64) -> f64 {
    let s2 = lat_rad.sin().powi(2);
    9.780_326_77 * (1.0 + 0.001_931_851_3 * s2) / (1.0 - E2 * s2).sqrt()
        - (3.0877e-6 - 0.0044e-6 * s2) * h_m
        + 0.072e-12 * h_m * h_m
}

/// Horizontal offset (east, north) in metres of `(lat, lon)` from a reference point, using the
/// radii at the reference (accurate to mm over the few-hundred-metre errors we evaluate).
pub fn en_offset_m(
    lat_ref_deg: f64,
    lon_ref_deg: f64,
    h_ref_m: f64,
    lat_deg: f64,
    lon_deg: f64,
) -> (f64, f64) {
    let lat0 = lat_ref_deg.to_radians();
    let mut dlon = lon_deg - lon_ref_deg;
    if dlon > 180.0 {
        dlon -= 360.0;
    } else if dlon < -180.0 {
        dlon += 360.0;
    }
    let de = dlon.to_radians() * (r_n(lat0) + h_ref_m) * lat0.cos();
    let dn = (lat_deg - lat_ref_deg).to_radians() * (r_m(lat0) + h_ref_m);
    (de, dn)
}

/// Wraps an angle in degrees to [0, 360).
pub fn wrap_360(deg: f64) -> f64 {
    let w = deg.rem_euclid(360.0);
    if w >= 360.0 {
        0.0
    } else {
        w
    }
}

/// Wraps an angle difference in degrees to (-180, 180].
pub fn wrap_180(deg: f64) -> f64 {
    let w = wrap_360(deg);
    if w > 180.0 {
        w - 360.0
    } else {
        w
    }
}

/// Body-to-local-level (ENU) rotation R_b^l of spec §2.7, row-major, for azimuth `a`, pitch `p`,
/// roll `r` in radians (body x right, y forward, z up).
pub fn r_b_l(a: f64, p: f64, r: f64) -> [[f64; 3]; 3] {
    let (sa, ca) = a.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sr, cr) = r.sin_cos();
    [
        [ca * cr + sa * sp * sr, sa * cp, ca * sr - sa * sp * cr],
        [-sa * cr + ca * sp * sr, ca * cp, -sa * sr - ca * sp * cr],
        [-cp * sr, sp, cp * cr],
    ]
}

/// `m * v`.
pub fn mat_vec(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

/// `mᵀ * v`.
pub fn mat_t_vec(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}

/// Cross product.
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radii_at_equator_and_pole() {
        assert!((r_n(0.0) - A_M).abs() < 1e-6);
        assert!((r_m(0.0) - A_M * (1.0 - E2)).abs() < 1e-6);
        // At the pole both radii equal a / sqrt(1 - e²).
        let pole = std::f64::consts::FRAC_PI_2;
        assert!((r_n(pole) - r_m(pole)).abs() < 1e-3);
    }

    #[test]
    fn gravity_matches_somigliana_values() {
        assert!((gravity(0.0, 0.0) - 9.780_326_77).abs() < 1e-8);
        // Normal gravity at 45° is about 9.80620 m/s².
        assert!((gravity(45f64.to_radians(), 0.0) - 9.806_20).abs() < 1e-4);
    }

    #[test]
    fn rotation_forward_column_is_velocity_direction() {
        let (a, p, r) = (0.7, 0.05, -0.02);
        let m = r_b_l(a, p, r);
        let fwd = mat_vec(&m, [0.0, 1.0, 0.0]);
        assert!((fwd[0] - a.sin() * p.cos()).abs() < 1e-12);
        assert!((fwd[1] - a.cos() * p.cos()).abs() < 1e-12);
        assert!((fwd[2] - p.sin()).abs() < 1e-12);
        // Orthonormal: Mᵀ M v = v.
        let v = [0.3, -1.2, 2.0];
        let back = mat_t_vec(&m, mat_vec(&m, v));
        for i in 0..3 {
            assert!((back[i] - v[i]).abs() < 1e-12);
        }
    }
}
