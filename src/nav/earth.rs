//! WGS84 Earth model: constants, radii of curvature, normal gravity, and the geodetic <-> local
//! ENU conversions everyone uses to express errors in metres.
//!
//! Spec §2.3. Gravity is the \[T-fix\] form (sin²φ, √(1 − e² sin²φ), and the 0.072e-12·h² term);
//! R_M is used for latitude terms and R_N for longitude and transport-rate terms (spec §8 #2).

/// WGS84 semi-major axis a, metres [D: not printed in the thesis].
pub const A_M: f64 = 6_378_137.0;
/// WGS84 flattening f.
pub const FLATTENING: f64 = 1.0 / 298.257_223_563;
/// First eccentricity squared e² (the thesis prints e = 0.0818… and calls it "E2").
pub const E2: f64 = 0.006_694_379_990_14;
/// Earth rotation rate ω_ie, rad/s.
pub const OMEGA_IE: f64 = 7.292_115e-5;
/// Normal gravity at the equator used by the thesis form ("g_WGS0"), m/s².
pub const G0: f64 = 9.780_326_77;
/// Dimensionless gravity coefficient ("g_WGS1"; printed with units in the thesis).
pub const G1: f64 = 0.001_931_851_3;

/// Meridian radius of curvature R_M(φ), metres.
pub fn r_m(lat_rad: f64) -> f64 {
    r_m_of_sin(lat_rad.sin())
}

/// R_M from sin φ (callers that already have it: the EKF time update shares one sine among
/// R_M, R_N and gravity).
pub fn r_m_of_sin(s: f64) -> f64 {
    // w^1.5 as w·√w: two correctly rounded operations (≤ 1.5 ulp) where `powf` cost ≈ 250
    // instructions, and R_M is needed at every time update.
    let w = 1.0 - E2 * s * s;
    A_M * (1.0 - E2) / (w * w.sqrt())
}

/// Prime-vertical radius of curvature R_N(φ), metres.
pub fn r_n(lat_rad: f64) -> f64 {
    r_n_of_sin(lat_rad.sin())
}

/// R_N from sin φ.
pub fn r_n_of_sin(s: f64) -> f64 {
    A_M / (1.0 - E2 * s * s).sqrt()
}

/// Normal gravity magnitude g(φ, h), m/s² (spec §2.3 \[T-fix\]).
pub fn gravity(lat_rad: f64, height_m: f64) -> f64 {
    gravity_of_sin(lat_rad.sin(), height_m)
}

/// Normal gravity from sin φ.
pub fn gravity_of_sin(sin_lat: f64, height_m: f64) -> f64 {
    let s2 = sin_lat.powi(2);
    G0 * (1.0 + G1 * s2) / (1.0 - E2 * s2).sqrt() - (3.0877e-6 - 0.0044e-6 * s2) * height_m
        + 0.072e-12 * height_m * height_m
}

/// A geodetic position (radians, ellipsoidal height in metres).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Geodetic {
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub height_m: f64,
}

impl Geodetic {
    pub fn from_deg(lat_deg: f64, lon_deg: f64, height_m: f64) -> Self {
        Geodetic {
            lat_rad: lat_deg.to_radians(),
            lon_rad: lon_deg.to_radians(),
            height_m,
        }
    }
}

/// Earth-centred, Earth-fixed coordinates of a geodetic point, metres.
pub fn geodetic_to_ecef(p: &Geodetic) -> [f64; 3] {
    let (sl, cl) = p.lat_rad.sin_cos();
    let (so, co) = p.lon_rad.sin_cos();
    let n = r_n(p.lat_rad);
    [
        (n + p.height_m) * cl * co,
        (n + p.height_m) * cl * so,
        (n * (1.0 - E2) + p.height_m) * sl,
    ]
}

/// ECEF to geodetic by Bowring's initial guess plus Newton-style fixed-point iterations
/// (converges to well below a millimetre for terrestrial points in 4 iterations).
pub fn ecef_to_geodetic(x: [f64; 3]) -> Geodetic {
    let p = (x[0] * x[0] + x[1] * x[1]).sqrt();
    let lon = x[1].atan2(x[0]);
    let mut lat = x[2].atan2(p * (1.0 - E2));
    let mut h = 0.0;
    for _ in 0..6 {
        let n = r_n(lat);
        let (s, c) = lat.sin_cos();
        h = if c.abs() > 1e-9 {
            p / c - n
        } else {
            x[2].abs() / s.abs() - n * (1.0 - E2)
        };
        lat = x[2].atan2(p * (1.0 - E2 * n / (n + h)));
    }
    Geodetic {
        lat_rad: lat,
        lon_rad: lon,
        height_m: h,
    }
}

/// East/North/Up offset of `p` from `origin` in the origin's local-level frame, metres (exact,
/// through ECEF).
pub fn enu_from_geodetic(origin: &Geodetic, p: &Geodetic) -> [f64; 3] {
    let o = geodetic_to_ecef(origin);
    let q = geodetic_to_ecef(p);
    let d = [q[0] - o[0], q[1] - o[1], q[2] - o[2]];
    let (sl, cl) = origin.lat_rad.sin_cos();
    let (so, co) = origin.lon_rad.sin_cos();
    [
        -so * d[0] + co * d[1],
        -sl * co * d[0] - sl * so * d[1] + cl * d[2],
        cl * co * d[0] + cl * so * d[1] + sl * d[2],
    ]
}

/// Inverse of [`enu_from_geodetic`]: the geodetic point at an ENU offset from `origin`.
pub fn geodetic_from_enu(origin: &Geodetic, enu: [f64; 3]) -> Geodetic {
    let o = geodetic_to_ecef(origin);
    let (sl, cl) = origin.lat_rad.sin_cos();
    let (so, co) = origin.lon_rad.sin_cos();
    let [e, n, u] = enu;
    let d = [
        -so * e - sl * co * n + cl * co * u,
        co * e - sl * so * n + cl * so * u,
        cl * n + sl * u,
    ];
    ecef_to_geodetic([o[0] + d[0], o[1] + d[1], o[2] + d[2]])
}

/// Horizontal (2D) distance between two geodetic points, metres, in the local frame of `a`.
pub fn horizontal_distance_m(a: &Geodetic, b: &Geodetic) -> f64 {
    let d = enu_from_geodetic(a, b);
    d[0].hypot(d[1])
}

/// Small-offset conversion (δφ, δλ) in radians to (east, north) metres at latitude φ, height h.
/// This is the linearization the EKF uses (σ_φ = σ_N/(R_M+h), σ_λ = σ_E/((R_N+h) cos φ)).
pub fn dlatlon_to_en_m(lat_rad: f64, height_m: f64, dlat_rad: f64, dlon_rad: f64) -> (f64, f64) {
    (
        dlon_rad * (r_n(lat_rad) + height_m) * lat_rad.cos(),
        dlat_rad * (r_m(lat_rad) + height_m),
    )
}

/// Wrap an angle to [0, 2π).
pub fn wrap_2pi(a: f64) -> f64 {
    // Already in range: `rem_euclid` would return `a` itself, at the cost of an fmod.
    if (0.0..std::f64::consts::TAU).contains(&a) {
        return a;
    }
    let t = a.rem_euclid(std::f64::consts::TAU);
    if t >= std::f64::consts::TAU {
        0.0
    } else {
        t
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let t = wrap_2pi(a);
    if t > std::f64::consts::PI {
        t - std::f64::consts::TAU
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_gravity_matches_somigliana_at_sea_level() {
        // Somigliana closed form with WGS84 constants (NIMA TR8350.2): equator, 45°, pole.
        assert!((gravity(0.0, 0.0) - 9.780_325_335_9).abs() < 2e-5);
        assert!((gravity(45f64.to_radians(), 0.0) - 9.806_199_2).abs() < 2e-5);
        assert!((gravity(90f64.to_radians(), 0.0) - 9.832_184_937_8).abs() < 2e-5);
    }

    #[test]
    fn gravity_decreases_with_height_by_free_air_gradient() {
        let dg = gravity(0.5, 0.0) - gravity(0.5, 1000.0);
        // ≈ 3.086e-3 m/s² per km (free-air gradient).
        assert!((dg - 3.086e-3).abs() < 2e-5, "{dg}");
    }

    #[test]
    fn radii_at_equator_and_pole() {
        assert!((r_n(0.0) - A_M).abs() < 1e-6);
        assert!((r_m(0.0) - A_M * (1.0 - E2)).abs() < 1e-6);
        // At the pole both equal a / sqrt(1-e²) = a²/b.
        let b = A_M * (1.0 - FLATTENING);
        let pole = std::f64::consts::FRAC_PI_2;
        assert!((r_n(pole) - A_M * A_M / b).abs() < 1e-3);
        assert!((r_m(pole) - A_M * A_M / b).abs() < 1e-3);
        // e² consistent with the flattening.
        assert!((E2 - FLATTENING * (2.0 - FLATTENING)).abs() < 1e-12);
    }

    #[test]
    fn ecef_roundtrip_and_known_point() {
        // Equator / prime meridian on the ellipsoid is (a, 0, 0).
        let x = geodetic_to_ecef(&Geodetic::from_deg(0.0, 0.0, 0.0));
        assert!((x[0] - A_M).abs() < 1e-6 && x[1].abs() < 1e-6 && x[2].abs() < 1e-6);
        for &(lat, lon, h) in &[
            (44.23, -76.48, 95.0),
            (-33.9, 151.2, 10.0),
            (89.9, 10.0, 0.0),
        ] {
            let g = Geodetic::from_deg(lat, lon, h);
            let back = ecef_to_geodetic(geodetic_to_ecef(&g));
            assert!((back.lat_rad - g.lat_rad).abs() < 1e-11);
            assert!((back.lon_rad - g.lon_rad).abs() < 1e-11);
            assert!((back.height_m - g.height_m).abs() < 1e-5);
        }
    }

    #[test]
    fn enu_offsets_match_radii_for_small_steps() {
        let o = Geodetic::from_deg(44.0, -76.0, 100.0);
        let dlat = 1e-5;
        let p = Geodetic {
            lat_rad: o.lat_rad + dlat,
            ..o
        };
        let d = enu_from_geodetic(&o, &p);
        assert!((d[1] - dlat * (r_m(o.lat_rad) + o.height_m)).abs() < 1e-3);
        assert!(d[0].abs() < 1e-6);
        let q = geodetic_from_enu(&o, [120.0, -35.0, 2.0]);
        let back = enu_from_geodetic(&o, &q);
        assert!((back[0] - 120.0).abs() < 1e-6);
        assert!((back[1] + 35.0).abs() < 1e-6);
        assert!((back[2] - 2.0).abs() < 1e-6);
    }

    #[test]
    fn wraps() {
        assert!(
            (wrap_pi(3.0 * std::f64::consts::PI / 2.0) + std::f64::consts::FRAC_PI_2).abs() < 1e-12
        );
        assert!((wrap_2pi(-0.1) - (std::f64::consts::TAU - 0.1)).abs() < 1e-12);
    }
}
