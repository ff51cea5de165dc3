//! Initialization must not trust a single magnetic azimuth when the GNSS course is coming.
//!
//! Regression: on a simulated urban drive a passing truck had the compass 60° off at the moment
//! the car moved off, before the GNSS speed passed the course threshold; the filter started on
//! the compass heading and its gate then refused GNSS for ten seconds (90 m error).

use canav::gnss::{FixMode, GnssFix};
use canav::nav::{Event, Measurement, NavConfig, NavMode, Navigator, SystemKind};

fn fix(t: f64, north_m: f64, speed: f64) -> Event {
    let lat0: f64 = 44.0;
    Event {
        t,
        m: Measurement::gnss(GnssFix {
            t_unix: t,
            lat_deg: lat0 + north_m / 111_132.0,
            lon_deg: -76.0,
            alt_msl_m: Some(80.0),
            alt_hae_m: Some(45.0),
            geoid_sep_m: Some(-35.0),
            mode: FixMode::Fix3d,
            quality: 1,
            sats: Some(10),
            hdop: Some(0.8),
            speed_mps: Some(speed),
            course_deg: Some(0.0),
            heading_deg: None,
            sigma_lat_m: Some(0.5),
            sigma_lon_m: Some(0.5),
            sigma_alt_m: Some(1.0),
        }),
    }
}

/// Drives the scenario and returns (first initialized azimuth in (-180, 180], last mode,
/// accepted GNSS updates).
fn run(cfg: NavConfig) -> (f64, NavMode, u64) {
    let mut nav = Navigator::new(cfg);
    let mut out = Vec::new();
    let t0 = 1_700_000_000.0;
    // 10 s standstill, then accelerate north at 1 m/s² to 8 m/s; GNSS at 1 Hz lags the
    // odometer, so the first fixes after moving off are below the 2 m/s course threshold.
    let (mut north, mut v) = (0.0f64, 0.0f64);
    let dt = 0.01;
    for k in 0..4000 {
        let t = t0 + k as f64 * dt;
        let moving = t - t0 >= 10.0;
        if moving {
            v = (v + dt).min(8.0);
        }
        north += v * dt;
        let ev = |m| Event { t, m };
        nav.push(&ev(Measurement::YawRate(0.0)), &mut out);
        if k % 2 == 0 {
            nav.push(&ev(Measurement::WheelSpeeds([Some(v); 4])), &mut out);
            nav.push(
                &ev(Measurement::AccelLon(if moving && v < 8.0 {
                    1.0
                } else {
                    0.0
                })),
                &mut out,
            );
            nav.push(&ev(Measurement::AccelLat(0.0)), &mut out);
        }
        if k % 10 == 0 {
            // The compass, disturbed: 60° east of the true heading (north), magnetic = true here.
            nav.push(
                &ev(Measurement::CompassHeading {
                    heading_rad: 60f64.to_radians(),
                    is_true: true,
                }),
                &mut out,
            );
        }
        if k % 100 == 0 {
            // GNSS speed lags the odometer by 1.5 s (receiver filtering).
            let v_lag = (t - t0 - 11.5).clamp(0.0, 8.0);
            nav.push(&fix(t, north, v_lag), &mut out);
        }
    }
    let first = out
        .iter()
        .find(|s| s.mode != NavMode::Init)
        .expect("the filter started");
    let az = (first.azimuth_deg + 180.0).rem_euclid(360.0) - 180.0;
    (az, out.last().unwrap().mode, nav.stats().gnss.accepted)
}

#[test]
fn disturbed_compass_does_not_start_the_filter_when_gnss_course_follows() {
    let cfg = NavConfig {
        system: SystemKind::MagRissGnss,
        ..NavConfig::default()
    };
    let (az, mode, accepted) = run(cfg.clone());
    assert!(
        az.abs() < 5.0,
        "started on azimuth {az:.1}° (the compass said 60°, GNSS course 0°)"
    );
    assert_eq!(mode, NavMode::Gnss, "GNSS keeps being accepted");
    assert!(accepted >= 20, "{accepted} GNSS updates accepted");

    // The same drive with the fallback allowed at once starts on the compass: the scenario
    // really exercises the fallback rule.
    let mut eager = cfg;
    eager.init.mag_fallback_after_s = 0.0;
    let (az, _, _) = run(eager);
    assert!(
        (az - 60.0).abs() < 5.0,
        "with an immediate fallback the start is the compass's 60°, got {az:.1}°"
    );
}
