//! A small deterministic drive generator for the navigator's own tests (the full simulator is
//! `crate::sim`). It integrates a truth trajectory on the ellipsoid from piecewise-constant
//! longitudinal acceleration and turn rate, and synthesizes ESC-grade sensors: a quantized,
//! biased yaw rate, quantized wheel speeds with a scale error, noisy accelerations, 10 Hz GNSS
//! with correlated position error and delivery latency, and a 1 Hz magnetic-azimuth stream.
//!
//! The truth does not reuse the navigator's kinematics (`nav::earth`'s radii of curvature and
//! the §2.6 position equations): the position is integrated in Earth-centred Cartesian
//! coordinates, converted to latitude/longitude/height by this module's own WGS84 routines,
//! and the transport rate the gyro sees is the east velocity over the distance to the Earth's
//! axis. The tests below check it against closed-form trajectories (a circle closes, a meridian
//! arc has the length of its series expansion, a parallel keeps its latitude).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::earth::{self, Geodetic};

/// WGS84, from the standard (NIMA TR8350.2), independent of `nav::earth`.
const WGS84_A: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;
const WGS84_OMEGA: f64 = 7.292_115e-5;

fn wgs84_e2() -> f64 {
    WGS84_F * (2.0 - WGS84_F)
}

/// Earth-centred Earth-fixed position of a geodetic point.
fn ecef_of(lat: f64, lon: f64, h: f64) -> [f64; 3] {
    let e2 = wgs84_e2();
    let n = WGS84_A / (1.0 - e2 * lat.sin().powi(2)).sqrt();
    [
        (n + h) * lat.cos() * lon.cos(),
        (n + h) * lat.cos() * lon.sin(),
        (n * (1.0 - e2) + h) * lat.sin(),
    ]
}

/// Geodetic latitude, longitude, height of an ECEF point (fixed-point iteration on the
/// latitude; converges to < 1e-12 rad within a few steps near the surface).
fn geodetic_of(r: [f64; 3]) -> (f64, f64, f64) {
    let e2 = wgs84_e2();
    let p = r[0].hypot(r[1]);
    let lon = r[1].atan2(r[0]);
    let mut lat = r[2].atan2(p * (1.0 - e2));
    let mut h = 0.0;
    for _ in 0..8 {
        let n = WGS84_A / (1.0 - e2 * lat.sin().powi(2)).sqrt();
        h = p / lat.cos() - n;
        lat = r[2].atan2(p * (1.0 - e2 * n / (n + h)));
    }
    (lat, lon, h)
}

/// ENU vector at (lat, lon) expressed in ECEF.
fn enu_to_ecef(lat: f64, lon: f64, v: [f64; 3]) -> [f64; 3] {
    let (sl, cl, so, co) = (lat.sin(), lat.cos(), lon.sin(), lon.cos());
    [
        -so * v[0] - sl * co * v[1] + cl * co * v[2],
        co * v[0] - sl * so * v[1] + cl * so * v[2],
        cl * v[1] + sl * v[2],
    ]
}

/// Somigliana normal gravity with the free-air gradient, m/s².
fn normal_gravity(lat: f64, h: f64) -> f64 {
    let s2 = lat.sin().powi(2);
    9.780_325_335_9 * (1.0 + 0.001_931_852_652_41 * s2) / (1.0 - wgs84_e2() * s2).sqrt()
        - 3.086e-6 * h
}
use super::{Event, Measurement};
use crate::gnss::{FixMode, GnssFix};

/// One piece of the trajectory: hold a longitudinal acceleration and a turn rate (relative to
/// the local level, positive left) for a duration. Speed is clamped at zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub dur_s: f64,
    pub accel_mps2: f64,
    pub turn_rate_rps: f64,
}

pub fn seg(dur_s: f64, accel_mps2: f64, turn_rate_dps: f64) -> Segment {
    Segment {
        dur_s,
        accel_mps2,
        turn_rate_rps: turn_rate_dps.to_radians(),
    }
}

/// Sensor characteristics.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorSpec {
    pub yaw_rate_hz: f64,
    pub yaw_bias_rps: f64,
    /// Yaw-rate scale error: the sensor reads (1 + e)·ω_true + bias.
    pub yaw_scale_error: f64,
    /// Random walk of the yaw-rate bias, rad/s/√s (temperature drift).
    pub yaw_bias_rw_rps_per_sqrt_s: f64,
    pub yaw_noise_rps: f64,
    /// Quantization step of the yaw rate (0 = none), rad/s.
    pub yaw_quantum_rps: f64,
    pub wheel_hz: f64,
    /// Wheel speeds read (1 + scale_error) × true.
    pub wheel_scale_error: f64,
    pub wheel_quantum_mps: f64,
    pub wheel_noise_mps: f64,
    pub track_m: f64,
    pub accel_hz: f64,
    pub accel_noise_mps2: f64,
    pub gnss_hz: f64,
    /// GNSS delivery delay after the fix epoch, s.
    pub gnss_latency_s: f64,
    /// White + first-order GM horizontal position error, m (per axis), and GM time constant.
    pub gnss_white_m: f64,
    pub gnss_gm_m: f64,
    pub gnss_gm_tau_s: f64,
    pub gnss_vel_noise_mps: f64,
    pub gnss_hdop: f64,
    /// Magnetic azimuth: white σ and slowly varying (GM, 20 s) error σ, rad; rate Hz.
    pub mag_hz: f64,
    pub mag_white_rad: f64,
    pub mag_gm_rad: f64,
    /// Road grade amplitude (rad) and period (s) of a sinusoidal pitch profile.
    pub grade_rad: f64,
    pub grade_period_s: f64,
}

impl SensorSpec {
    /// A production car's ESC sensors and a 10 Hz consumer GNSS.
    pub fn esc_car() -> Self {
        SensorSpec {
            yaw_rate_hz: 50.0,
            yaw_bias_rps: 0.3f64.to_radians(),
            yaw_scale_error: 0.0,
            yaw_bias_rw_rps_per_sqrt_s: 0.0,
            yaw_noise_rps: 0.1f64.to_radians(),
            yaw_quantum_rps: 0.25f64.to_radians(),
            wheel_hz: 50.0,
            wheel_scale_error: 0.01,
            wheel_quantum_mps: 0.01 / 3.6,
            wheel_noise_mps: 0.005,
            track_m: 1.55,
            accel_hz: 50.0,
            accel_noise_mps2: 0.05,
            gnss_hz: 10.0,
            gnss_latency_s: 0.1,
            gnss_white_m: 0.3,
            gnss_gm_m: 0.5,
            gnss_gm_tau_s: 60.0,
            gnss_vel_noise_mps: 0.05,
            gnss_hdop: 0.9,
            mag_hz: 1.0,
            mag_white_rad: 3f64.to_radians(),
            mag_gm_rad: 1f64.to_radians(),
            grade_rad: 0.02,
            grade_period_s: 120.0,
        }
    }

    /// Perfect sensors (no bias, noise, quantization, latency).
    pub fn perfect() -> Self {
        SensorSpec {
            yaw_bias_rps: 0.0,
            yaw_scale_error: 0.0,
            yaw_bias_rw_rps_per_sqrt_s: 0.0,
            yaw_noise_rps: 0.0,
            yaw_quantum_rps: 0.0,
            wheel_scale_error: 0.0,
            wheel_quantum_mps: 0.0,
            wheel_noise_mps: 0.0,
            accel_noise_mps2: 0.0,
            gnss_latency_s: 0.0,
            gnss_white_m: 0.0,
            gnss_gm_m: 0.0,
            gnss_vel_noise_mps: 0.0,
            mag_white_rad: 0.0,
            mag_gm_rad: 0.0,
            grade_rad: 0.0,
            ..SensorSpec::esc_car()
        }
    }
}

/// Truth at one 100 Hz epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    pub t: f64,
    pub pos: Geodetic,
    pub azimuth_rad: f64,
    pub speed_mps: f64,
}

/// A generated drive.
#[derive(Debug, Clone)]
pub struct Drive {
    pub t0: f64,
    pub dt: f64,
    pub truth: Vec<Truth>,
    /// All measurement events in time order (GNSS at delivery time).
    pub events: Vec<Event>,
    /// Magnetic azimuth measurements (t, true azimuth, σ).
    pub mag: Vec<(f64, f64, f64)>,
    /// True yaw-rate bias at every truth epoch, rad/s.
    pub yaw_bias_rps: Vec<f64>,
}

impl Drive {
    /// Truth at time t (nearest 100 Hz sample).
    pub fn truth_at(&self, t: f64) -> Option<&Truth> {
        let i = ((t - self.t0) / self.dt).round();
        if i < 0.0 {
            return None;
        }
        self.truth.get(i as usize)
    }
}

fn quantize(x: f64, q: f64) -> f64 {
    if q > 0.0 {
        (x / q).round() * q
    } else {
        x
    }
}

/// Generate a drive starting at `t0` (unix seconds) from `start` heading `azimuth0`.
pub fn generate(
    seed: u64,
    t0: f64,
    start: Geodetic,
    azimuth0_rad: f64,
    speed0_mps: f64,
    segments: &[Segment],
    sp: &SensorSpec,
) -> Drive {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let std = Normal::new(0.0, 1.0).unwrap_or_else(|_| unreachable!());
    let mut n01 = move || std.sample(&mut rng);
    let dt = 0.01;
    let total: f64 = segments.iter().map(|s| s.dur_s).sum();
    let steps = (total / dt).round() as usize;
    let mut truth = Vec::with_capacity(steps + 1);
    let mut events = Vec::new();
    let mut mag = Vec::new();
    let mut r_ecef = ecef_of(start.lat_rad, start.lon_rad, start.height_m);
    let (mut lat, mut lon, mut h) = (start.lat_rad, start.lon_rad, start.height_m);
    let mut az = azimuth0_rad;
    let mut v = speed0_mps;
    let mut seg_i = 0;
    let mut seg_end = segments.first().map(|s| s.dur_s).unwrap_or(0.0);
    let (mut gm_n, mut gm_e, mut mag_gm) = (0.0, 0.0, 0.0);
    let every = |hz: f64| ((1.0 / (hz * dt)).round() as usize).max(1);
    let (k_yaw, k_wheel, k_acc, k_gnss, k_mag) = (
        every(sp.yaw_rate_hz),
        every(sp.wheel_hz),
        every(sp.accel_hz),
        every(sp.gnss_hz),
        every(sp.mag_hz),
    );
    let mut pending_gnss: Vec<Event> = Vec::new();
    let mut bias = sp.yaw_bias_rps;
    let mut bias_log = Vec::with_capacity(steps + 1);
    for k in 0..=steps {
        let tt = k as f64 * dt;
        while seg_i + 1 < segments.len() && tt >= seg_end - 1e-9 {
            seg_i += 1;
            seg_end += segments[seg_i].dur_s;
        }
        let sgm = segments.get(seg_i).copied().unwrap_or(seg(0.0, 0.0, 0.0));
        let accel = if v <= 0.0 && sgm.accel_mps2 < 0.0 {
            0.0
        } else {
            sgm.accel_mps2
        };
        let turn = if v > 0.1 { sgm.turn_rate_rps } else { 0.0 };
        let pitch = if sp.grade_rad > 0.0 {
            sp.grade_rad * (std::f64::consts::TAU * tt / sp.grade_period_s).sin()
        } else {
            0.0
        };
        let t = t0 + tt;
        truth.push(Truth {
            t,
            pos: Geodetic {
                lat_rad: lat,
                lon_rad: lon,
                height_m: h,
            },
            azimuth_rad: az,
            speed_mps: v,
        });
        let v_e = v * az.sin() * pitch.cos();
        let v_n = v * az.cos() * pitch.cos();
        bias += sp.yaw_bias_rw_rps_per_sqrt_s * dt.sqrt() * n01();
        bias_log.push(bias);
        // Sensors at this instant.
        if k % k_yaw == 0 {
            // The local-level frame turns about the vertical at (Ω + dλ/dt)·sin φ, and
            // dλ/dt = v_e / (distance to the Earth's axis).
            let lon_rate = v_e / r_ecef[0].hypot(r_ecef[1]);
            let w_true = turn + (WGS84_OMEGA + lon_rate) * lat.sin();
            let w = quantize(
                w_true * (1.0 + sp.yaw_scale_error) + bias + sp.yaw_noise_rps * n01(),
                sp.yaw_quantum_rps,
            );
            events.push(Event {
                t,
                m: Measurement::YawRate(w),
            });
        }
        if k % k_wheel == 0 {
            let s = 1.0 + sp.wheel_scale_error;
            let half = 0.5 * sp.track_m * turn;
            let mut wheel = |vw: f64| {
                Some(quantize(
                    (vw * s + sp.wheel_noise_mps * n01()).max(0.0),
                    sp.wheel_quantum_mps,
                ))
            };
            let ws = [
                wheel(v - half),
                wheel(v + half),
                wheel(v - half),
                wheel(v + half),
            ];
            events.push(Event {
                t,
                m: Measurement::WheelSpeeds(ws),
            });
        }
        if k % k_acc == 0 {
            let g = normal_gravity(lat, h);
            events.push(Event {
                t,
                m: Measurement::AccelLon(accel + g * pitch.sin() + sp.accel_noise_mps2 * n01()),
            });
            events.push(Event {
                t,
                m: Measurement::AccelLat(-v * turn + sp.accel_noise_mps2 * n01()),
            });
        }
        if k % k_gnss == 0 {
            let a = (-1.0 / (sp.gnss_hz * sp.gnss_gm_tau_s)).exp();
            let b = sp.gnss_gm_m * (1.0 - a * a).sqrt();
            gm_n = a * gm_n + b * n01();
            gm_e = a * gm_e + b * n01();
            let en = [
                gm_e + sp.gnss_white_m * n01(),
                gm_n + sp.gnss_white_m * n01(),
                0.0,
            ];
            let here = Geodetic {
                lat_rad: lat,
                lon_rad: lon,
                height_m: h,
            };
            let p = earth::geodetic_from_enu(&here, en);
            let ve = v_e + sp.gnss_vel_noise_mps * n01();
            let vn = v_n + sp.gnss_vel_noise_mps * n01();
            let fix = GnssFix {
                t_unix: t,
                lat_deg: p.lat_rad.to_degrees(),
                lon_deg: p.lon_rad.to_degrees(),
                alt_msl_m: Some(h + 0.5 * n01()),
                alt_hae_m: Some(h + 0.5 * n01()),
                geoid_sep_m: Some(0.0),
                mode: FixMode::Fix3d,
                quality: 1,
                sats: Some(10),
                hdop: Some(sp.gnss_hdop),
                speed_mps: Some(ve.hypot(vn)),
                course_deg: Some(earth::wrap_2pi(ve.atan2(vn)).to_degrees()),
                heading_deg: None,
                sigma_lat_m: None,
                sigma_lon_m: None,
                sigma_alt_m: None,
            };
            pending_gnss.push(Event {
                t: t + sp.gnss_latency_s,
                m: Measurement::gnss(fix),
            });
        }
        // Deliver GNSS whose delivery time has come (keeps events time-ordered).
        pending_gnss.retain(|e| {
            if e.t <= t + 1e-9 {
                events.push(e.clone());
                false
            } else {
                true
            }
        });
        if k % k_mag == 0 {
            let a = (-1.0 / (sp.mag_hz * 20.0)).exp();
            mag_gm = a * mag_gm + sp.mag_gm_rad * (1.0 - a * a).sqrt() * n01();
            let sigma = (sp.mag_white_rad.powi(2) + sp.mag_gm_rad.powi(2))
                .sqrt()
                .max(1e-3);
            mag.push((
                t,
                earth::wrap_2pi(az + mag_gm + sp.mag_white_rad * n01()),
                sigma,
            ));
        }
        // Truth propagation in ECEF (midpoint rule): the ENU velocity at the half step,
        // rotated at the half-step position.
        let v_new = (v + accel * dt).max(0.0);
        let v_mid = 0.5 * (v + v_new);
        let a_dot = -turn;
        let az_mid = az + 0.5 * dt * a_dot;
        let enu = |speed: f64, a: f64| {
            [
                speed * a.sin() * pitch.cos(),
                speed * a.cos() * pitch.cos(),
                speed * pitch.sin(),
            ]
        };
        let d0 = enu_to_ecef(lat, lon, enu(v, az));
        let r_half = [
            r_ecef[0] + 0.5 * dt * d0[0],
            r_ecef[1] + 0.5 * dt * d0[1],
            r_ecef[2] + 0.5 * dt * d0[2],
        ];
        let (lat_h, lon_h, _) = geodetic_of(r_half);
        let d = enu_to_ecef(lat_h, lon_h, enu(v_mid, az_mid));
        for i in 0..3 {
            r_ecef[i] += dt * d[i];
        }
        (lat, lon, h) = geodetic_of(r_ecef);
        az = earth::wrap_2pi(az + dt * a_dot);
        v = v_new;
    }
    events.sort_by(|a, b| a.t.total_cmp(&b.t));
    Drive {
        t0,
        dt,
        truth,
        events,
        mag,
        yaw_bias_rps: bias_log,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(lat_deg: f64, az_deg: f64, v: f64, segs: &[Segment]) -> Drive {
        let start = Geodetic {
            lat_rad: lat_deg.to_radians(),
            lon_rad: 0.3,
            height_m: 100.0,
        };
        generate(
            1,
            1000.0,
            start,
            az_deg.to_radians(),
            v,
            segs,
            &SensorSpec::perfect(),
        )
    }

    /// Metres between two truth points (chord through ECEF: equal to the arc within 1e-6 m
    /// over these distances).
    fn dist(a: &Truth, b: &Truth) -> f64 {
        let p = ecef_of(a.pos.lat_rad, a.pos.lon_rad, a.pos.height_m);
        let q = ecef_of(b.pos.lat_rad, b.pos.lon_rad, b.pos.height_m);
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    }

    #[test]
    fn geodetic_and_ecef_conversions_invert_each_other() {
        for (lat, h) in [
            (0.0, 0.0),
            (45.0f64.to_radians(), 100.0),
            (-80f64.to_radians(), 3000.0),
        ] {
            let (la, lo, hh) = geodetic_of(ecef_of(lat, 1.0, h));
            assert!((la - lat).abs() < 1e-12 && (lo - 1.0).abs() < 1e-12 && (hh - h).abs() < 1e-6);
        }
        // A point on the polar axis of the standard ellipsoid: b = a(1 − f).
        let pole = ecef_of(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        assert!((pole[2] - 6_356_752.314_245).abs() < 1e-3, "{}", pole[2]);
    }

    #[test]
    fn a_constant_turn_closes_its_circle() {
        // 10 m/s at 10 °/s: a circle of radius v/ω = 57.30 m, closed after 36 s. On the
        // equator local north does not rotate as the car moves east or west; elsewhere the
        // meridians converge (dA/dt picks up dλ/dt·sin φ), which opens the loop by ~1.6 mm at
        // 45° — the geometry, not an integration error.
        let d = run(0.0, 30.0, 10.0, &[seg(36.0, 0.0, 10.0)]);
        let (first, last) = (&d.truth[0], d.truth.last().unwrap());
        assert!(dist(first, last) < 1e-4, "gap {} m", dist(first, last));
        let d45 = run(45.0, 30.0, 10.0, &[seg(36.0, 0.0, 10.0)]);
        let gap45 = dist(&d45.truth[0], d45.truth.last().unwrap());
        assert!(gap45 < 3e-3, "gap at 45° {gap45} m");
        let far = d.truth.iter().map(|t| dist(first, t)).fold(0.0, f64::max);
        let r = 10.0 / 10f64.to_radians();
        assert!(
            (far - 2.0 * r).abs() < 1e-3,
            "diameter {far} vs {}",
            2.0 * r
        );
        assert!((last.pos.height_m - 100.0).abs() < 1e-6);
    }

    #[test]
    fn a_northward_drive_covers_its_meridian_arc() {
        // 20 m/s for 500 s due north from 45°: the meridian arc between the start and end
        // latitudes (its series expansion in e², to e⁶) is 10 km.
        let d = run(45.0, 0.0, 20.0, &[seg(500.0, 0.0, 0.0)]);
        let e2 = wgs84_e2();
        let arc = |phi: f64| {
            let (e4, e6) = (e2 * e2, e2 * e2 * e2);
            WGS84_A
                * ((1.0 - e2 / 4.0 - 3.0 * e4 / 64.0 - 5.0 * e6 / 256.0) * phi
                    - (3.0 * e2 / 8.0 + 3.0 * e4 / 32.0 + 45.0 * e6 / 1024.0) * (2.0 * phi).sin()
                    + (15.0 * e4 / 256.0 + 45.0 * e6 / 1024.0) * (4.0 * phi).sin()
                    - (35.0 * e6 / 3072.0) * (6.0 * phi).sin())
        };
        let (a, b) = (&d.truth[0], d.truth.last().unwrap());
        // At 100 m height the arc grows by h·Δφ.
        let along =
            arc(b.pos.lat_rad) - arc(a.pos.lat_rad) + 100.0 * (b.pos.lat_rad - a.pos.lat_rad);
        assert!((along - 10_000.0).abs() < 0.01, "arc {along} m");
        assert!((b.pos.lon_rad - a.pos.lon_rad).abs() < 1e-12);
        assert!((b.pos.height_m - 100.0).abs() < 1e-3);
    }

    #[test]
    fn an_eastward_drive_keeps_its_parallel() {
        // Constant azimuth 90° is a rhumb line along the parallel: latitude and height stay,
        // longitude advances by distance / ((N + h) cos φ).
        let d = run(50.0, 90.0, 25.0, &[seg(400.0, 0.0, 0.0)]);
        let (a, b) = (&d.truth[0], d.truth.last().unwrap());
        assert!((b.pos.lat_rad - a.pos.lat_rad).abs() < 1e-9);
        let lat = 50f64.to_radians();
        let n = WGS84_A / (1.0 - wgs84_e2() * lat.sin().powi(2)).sqrt();
        let dlon = 10_000.0 / ((n + 100.0) * lat.cos());
        assert!(((b.pos.lon_rad - a.pos.lon_rad) - dlon).abs() * n < 0.01);
        assert!((b.pos.height_m - 100.0).abs() < 1e-3);
    }

    #[test]
    fn the_gyro_sees_earth_rate_and_the_rotation_of_the_parallel() {
        // Eastward at 25 m/s on 50°N with perfect sensors: ω_z = (Ω + v/((N+h) cos φ))·sin φ.
        let d = run(50.0, 90.0, 25.0, &[seg(10.0, 0.0, 0.0)]);
        let lat = 50f64.to_radians();
        let n = WGS84_A / (1.0 - wgs84_e2() * lat.sin().powi(2)).sqrt();
        let expect = (WGS84_OMEGA + 25.0 / ((n + 100.0) * lat.cos())) * lat.sin();
        let w: Vec<f64> = d
            .events
            .iter()
            .filter_map(|e| match e.m {
                Measurement::YawRate(w) => Some(w),
                _ => None,
            })
            .collect();
        assert!(
            w.iter().all(|x| (x - expect).abs() < 1e-9),
            "{} vs {expect}",
            w[0]
        );
    }
}
