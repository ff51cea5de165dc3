//! Route geometry against analytic answers: a turn changes the azimuth by its angle, a lane
//! change returns to the original heading displaced by its offset, a hill gains the height its
//! grade implies, stop-and-go stops as often as asked, and a drive can start anywhere (southern
//! hemisphere, across the antimeridian).

use canav::sim::geo;
use canav::sim::scenario::Scenario;
use canav::sim::simulate;
use canav::sim::trajectory::TruthSample;

fn drive(segments: &str, start: &str) -> Vec<TruthSample> {
    let text = format!(
        "seed = 1\n[start]\n{start}\n[route]\ninitial_stop_s = 2.0\nfinal_stop_s = 2.0\n{segments}"
    );
    simulate(&Scenario::parse(&text).unwrap(), None, None)
        .unwrap()
        .truth
}

fn seg(kind: &str, body: &str) -> String {
    format!("[[route.segment]]\nkind = \"{kind}\"\n{body}\n")
}

fn en(t: &[TruthSample], s: &TruthSample) -> (f64, f64) {
    geo::en_offset_m(
        t[0].lat_rad.to_degrees(),
        t[0].lon_rad.to_degrees(),
        t[0].h_m,
        s.lat_rad.to_degrees(),
        s.lon_rad.to_degrees(),
    )
}

#[test]
fn left_turn_changes_azimuth_by_its_angle() {
    let segs = seg("straight", "length_m = 100.0\nspeed_kph = 36.0")
        + &seg("turn", "angle_deg = 90.0\nradius_m = 20.0")
        + &seg("straight", "length_m = 100.0\nspeed_kph = 36.0");
    let t = drive(&segs, "lat_deg = 44.0\nlon_deg = -76.0\nazimuth_deg = 0.0");
    let end = t.last().unwrap();
    assert!(
        geo::wrap_180(end.azimuth.to_degrees() - 270.0).abs() < 0.05,
        "{}",
        end.azimuth.to_degrees()
    );
    let arc = 20.0 * std::f64::consts::FRAC_PI_2;
    // The transition curves (linear curvature ramps) lengthen the path by up to a quarter arc.
    assert!(
        end.dist_m > 200.0 + arc && end.dist_m < 200.0 + 1.3 * arc,
        "{}",
        end.dist_m
    );
    // North then west: ~ (−120, 120) m; the transition curves shift the corner slightly.
    let (e, n) = en(&t, end);
    assert!(
        (e + 120.0).abs() < 5.0 && (n - 120.0).abs() < 5.0,
        "({e}, {n})"
    );
    // Left turn: the yaw rate is positive and reaches about v/R (capped by the lateral limit).
    let max_w = t.iter().map(|s| s.omega_ib_b[2]).fold(f64::MIN, f64::max);
    let v_turn = t
        .iter()
        .filter(|s| s.kappa > 0.049)
        .map(|s| s.speed_mps)
        .fold(0.0, f64::max);
    assert!(
        (max_w - v_turn / 20.0).abs() < 0.02,
        "{max_w} vs {}",
        v_turn / 20.0
    );
}

#[test]
fn lane_change_returns_to_heading_with_lateral_offset() {
    let segs = seg("straight", "length_m = 50.0\nspeed_kph = 50.0")
        + &seg(
            "lane_change",
            "offset_m = 3.5\nlength_m = 100.0\nspeed_kph = 50.0",
        )
        + &seg("straight", "length_m = 50.0\nspeed_kph = 50.0");
    let t = drive(&segs, "lat_deg = 10.0\nlon_deg = 20.0\nazimuth_deg = 0.0");
    let end = t.last().unwrap();
    assert!(geo::wrap_180(end.azimuth.to_degrees()).abs() < 0.05);
    let (e, _) = en(&t, end);
    // Heading north, offset to the left = west.
    assert!((e + 3.5).abs() < 0.15, "{e}");
}

#[test]
fn hill_gains_the_height_of_its_grade() {
    let segs = seg(
        "hill",
        "length_m = 300.0\ngrade_pct = 5.0\nspeed_kph = 40.0\nramp_m = 30.0",
    );
    let t = drive(&segs, "lat_deg = 50.0\nlon_deg = 5.0\nheight_m = 100.0");
    // Full grade over 300 − 30 m on average (two linear ramps of 30 m each count half).
    let expect = 0.05 / (1.0f64 + 0.05 * 0.05).sqrt() * 270.0;
    let gain = t.last().unwrap().h_m - 100.0;
    assert!((gain - expect).abs() < 0.3, "{gain} vs {expect}");
    let max_pitch = t.iter().map(|s| s.pitch).fold(f64::MIN, f64::max);
    assert!(max_pitch > 0.045 && max_pitch < 0.06, "{max_pitch}");
}

#[test]
fn stop_and_go_stops_each_cycle() {
    let segs = seg(
        "stop_and_go",
        "cycles = 3\ngo_m = 20.0\nstop_s = 5.0\nspeed_kph = 20.0",
    ) + &seg("straight", "length_m = 20.0\nspeed_kph = 20.0");
    let t = drive(&segs, "lat_deg = 44.0\nlon_deg = -76.0");
    // Count standstill periods longer than 4 s after the vehicle first moved.
    let mut stops = 0;
    let mut run = 0;
    let mut moved = false;
    for s in &t {
        if s.speed_mps > 0.0 {
            moved = true;
            if run >= 800 {
                stops += 1;
            }
            run = 0;
        } else if moved {
            run += 1;
        }
    }
    assert_eq!(stops, 3);
    assert!((t.last().unwrap().dist_m - 80.0).abs() < 0.5);
}

#[test]
fn starts_anywhere_including_the_antimeridian_and_the_south() {
    let segs = seg("straight", "length_m = 400.0\nspeed_kph = 50.0");
    let t = drive(
        &segs,
        "lat_deg = -45.0\nlon_deg = 179.999\nazimuth_deg = 90.0",
    );
    let end = t.last().unwrap();
    let lon = end.lon_rad.to_degrees();
    assert!(lon < -179.99 && lon > -180.0, "{lon}");
    let (e, n) = en(&t, end);
    assert!((e - 400.0).abs() < 0.5 && n.abs() < 0.5, "({e}, {n})");
    // Southern hemisphere: the Earth-rate part of the gyro output is negative at rest.
    let rest = t[10].omega_ib_b[2];
    assert!((rest - geo::OMEGA_IE * (-45f64).to_radians().sin()).abs() < 1e-9);
}
