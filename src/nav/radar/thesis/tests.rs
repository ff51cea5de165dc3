//! End-to-end tests of the thesis pipeline on a synthetic object list with analytic answers.

use super::lever_arm::offset;
use super::*;
use crate::nav::earth::{r_m, r_n};

const LAT0: f64 = 0.7;
const LON0: f64 = -1.3;
const AZ: f64 = 0.5;
const V: f64 = 15.0;
const HZ: f64 = 20.0;

/// IMU position after `d` metres along AZ.
fn imu_at(d: f64) -> LatLonH {
    offset(
        LatLonH {
            lat_rad: LAT0,
            lon_rad: LON0,
            h_m: 50.0,
        },
        [d * AZ.sin(), d * AZ.cos(), 0.0],
        1.0,
    )
}

fn host(d: f64, gnss: bool) -> HostState {
    let p = imu_at(d);
    HostState {
        lat_rad: p.lat_rad,
        lon_rad: p.lon_rad,
        height_m: p.h_m,
        azimuth_rad: AZ,
        pitch_rad: 0.0,
        roll_rad: 0.0,
        speed_mps: V,
        yaw_rate_rps: 0.0,
        gnss_valid: gnss,
    }
}

fn target(id: u16, range_m: f64, lateral_m: f64, rel: f64, score: f64) -> RadarTarget {
    RadarTarget {
        id,
        range_m,
        lateral_m,
        rel_speed_mps: Some(rel),
        valid: true,
        score: Some(score),
    }
}

/// Horizontal distance between two positions, m.
fn dist_m(a: LatLonH, lat_deg: f64, lon_deg: f64) -> f64 {
    let dn = (lat_deg.to_radians() - a.lat_rad) * r_m(a.lat_rad);
    let de = (lon_deg.to_radians() - a.lon_rad) * r_n(a.lat_rad) * a.lat_rad.cos();
    (dn * dn + de * de).sqrt()
}

/// The world of one cycle `i`: a lead at R = d0 + T·v with a slow ±0.3 m wiggle (no net
/// speed change), poles every 40 m at ±6 m, a ground return at R2, a spike every 97 cycles.
fn world(i: usize, d0: f64, t_gap: f64) -> Vec<RadarTarget> {
    let t = i as f64 / HZ;
    let d = V * t;
    let mut v = vec![target(
        3,
        d0 + t_gap * V + 0.3 * (t * 0.9).sin() + 0.05 * ((i * 7919 % 13) as f64 / 6.0 - 1.0),
        0.2,
        0.27 * (t * 0.9).cos(),
        90.0,
    )];
    // Poles: each visible from 100 m to 5 m ahead of the radar.
    for k in 0..200usize {
        let x = 40.0 * k as f64 - d;
        if (5.0..100.0).contains(&x) {
            let side = if k % 2 == 0 { 6.0 } else { -6.0 };
            v.push(target(20 + (k % 8) as u16, x, side, -V, 50.0));
        }
    }
    let r2 = ground::ground_clutter_range_m(0.5, 8.5).unwrap_or(0.0);
    v.push(target(1, r2 + 0.02 * ((i % 3) as f64 - 1.0), 0.0, -V, 25.0));
    if i % 97 == 50 {
        // The lead's slot momentarily reports a strong reflector 15 m further.
        v[0].range_m += 15.0;
    }
    v
}

/// Runs GNSS-valid for `calib_s` then an outage of `outage_s`; returns (fixes with the truth
/// distance at their time, the pipeline).
fn run(
    cfg: ThesisConfig,
    d0: f64,
    t_gap: f64,
    calib_s: f64,
    outage_s: f64,
) -> (Vec<(RadarPositionFix, f64)>, ThesisRadar) {
    let mut p = ThesisRadar::new(cfg);
    let mut fixes = Vec::new();
    let n = ((calib_s + outage_s) * HZ) as usize;
    for i in 0..n {
        let t = i as f64 / HZ;
        let d = V * t;
        if let Some(f) = p.cycle(t, &world(i, d0, t_gap), &host(d, t < calib_s)) {
            fixes.push((f, d));
        }
    }
    (fixes, p)
}

#[test]
fn calibrated_gap_gives_host_speed_and_position_through_a_minute_outage() {
    // ACC at 1.3 s with a 2.5 m standstill gap: R = 22 m at 15 m/s.
    let (fixes, p) = run(ThesisConfig::default(), 2.5, 1.3, 60.0, 60.0);
    let st = p.stats();
    // One fix a second during the outage (the first after the lead is re-tracked).
    assert!(
        fixes.len() >= 58 && fixes.len() <= 60,
        "{} fixes",
        fixes.len()
    );
    for (f, d) in &fixes {
        assert!(
            (f.host_speed_mps - V).abs() < 0.3,
            "speed {}",
            f.host_speed_mps
        );
        // The spacing fit at one constant speed cannot split d0 from T, but it predicts the
        // range at that speed, so the speed is right and the position stays within a metre.
        let e = dist_m(imu_at(*d), f.lat_deg, f.lon_deg);
        assert!(e < 1.0, "error {e} m after {} m", d - 900.0);
        assert!(f.sigma_h_m >= 5.0);
    }
    // Every ground return after its persistence window is removed (one per cycle); the spikes
    // are rejected by the jump gate (the lead's and the odd pole slot re-use).
    assert!(st.clutter_removed > 2300, "{st:?}");
    let spikes = (0..2400).filter(|i| i % 97 == 50).count() as u64;
    assert!(st.jumps_removed >= spikes, "{st:?}");
    assert_eq!(p.lead_id(), Some(3));
}

#[test]
fn thesis_gap_of_one_second_turns_the_range_into_speed_directly() {
    // Without calibration the thesis's T_gap = 1 s, d0 = 0 reads R = 22 m as 22 m/s: the
    // position runs ahead by (22 − 15)·t.
    let cfg = ThesisConfig {
        calibrate_gap: false,
        ..ThesisConfig::default()
    };
    let (fixes, _) = run(cfg, 2.5, 1.3, 10.0, 30.0);
    let (last, d) = fixes.last().copied().unwrap();
    assert!(
        (last.host_speed_mps - 22.0).abs() < 0.4,
        "{}",
        last.host_speed_mps
    );
    let along = dist_m(imu_at(d), last.lat_deg, last.lon_deg);
    let elapsed = last.t - 10.0;
    assert!(
        (along - 7.0 * elapsed).abs() < 0.04 * 7.0 * elapsed,
        "{along} after {elapsed} s"
    );
}

#[test]
fn literal_reading_moves_the_host_only_by_the_gap_change() {
    // Eq. 4.18 as printed: Δd = v_rel·Δt. The lead's gap only wiggles ±0.3 m, so the radar
    // position stays within that peak-to-peak (plus the range noise) of the outage start while the truth drives on.
    let cfg = ThesisConfig {
        separation: SeparationModel::Literal,
        ..ThesisConfig::default()
    };
    let (fixes, _) = run(cfg, 2.5, 1.3, 10.0, 20.0);
    let start = imu_at(V * 10.0);
    for (f, _) in &fixes {
        let e = dist_m(start, f.lat_deg, f.lon_deg);
        assert!(e < 1.0, "moved {e} m");
    }
    assert!(fixes.len() >= 18);
}

#[test]
fn no_fix_while_gnss_is_valid_or_without_a_lead_and_bad_input_is_ignored() {
    let mut p = ThesisRadar::new(ThesisConfig::default());
    for i in 0..200 {
        let t = i as f64 / HZ;
        assert!(p
            .cycle(t, &world(i, 2.0, 1.0), &host(V * t, true))
            .is_none());
    }
    // Outage with only poles and clutter: no lead, no update.
    for i in 200..400 {
        let t = i as f64 / HZ;
        let w: Vec<RadarTarget> = world(i, 2.0, 1.0)
            .into_iter()
            .filter(|x| x.id != 3)
            .collect();
        assert!(p.cycle(t, &w, &host(V * t, false)).is_none());
    }
    assert!(p.stats().no_lead_cycles >= 200);
    // Garbage: NaN ranges, a NaN time, time going backwards, NaN host state.
    let junk = [RadarTarget {
        id: 9,
        range_m: f64::NAN,
        lateral_m: f64::INFINITY,
        rel_speed_mps: Some(f64::NAN),
        valid: true,
        score: Some(f64::NAN),
    }];
    assert!(p.cycle(f64::NAN, &junk, &host(0.0, false)).is_none());
    assert!(p.cycle(1.0, &junk, &host(0.0, false)).is_none());
    let mut h = host(0.0, false);
    h.speed_mps = f64::NAN;
    h.yaw_rate_rps = f64::NAN;
    let _ = p.cycle(100.0, &world(2000, 2.0, 1.0), &h);
}
