//! The simulated NMEA log parses back through `canav::gnss` into the fixes the simulator wrote:
//! same epochs, positions to the printed precision, ellipsoidal height through MSL + N, GST
//! sigmas, speed and course; no-fix epochs of a blackout give no fix.

use canav::gnss::log::read_nmea_file;
use canav::sim::output::write_text_outputs;
use canav::sim::scenario::Scenario;
use canav::sim::simulate;

#[test]
fn nmea_round_trip_through_the_gnss_parser() {
    let s = Scenario::parse(
        "seed = 8\n[route]\ninitial_stop_s = 20.0\n[route.urban_grid]\nblocks = 6\n[gnss]\nrate_hz = 5.0\n[[gnss.blackout]]\nstart_s = 50.0\nduration_s = 4.0\n",
    )
    .unwrap();
    let sim = simulate(&s, None, None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    write_text_outputs(&sim, dir.path()).unwrap();
    let (fixes, stats) = read_nmea_file(&dir.path().join("gnss.nmea"), None).unwrap();
    let written: Vec<_> = sim
        .gnss
        .iter()
        .filter_map(|e| e.fix.map(|f| (e.t_unix, f)))
        .collect();
    assert_eq!(
        sim.gnss.len() - written.len(),
        20,
        "4 s of blackout at 5 Hz"
    );
    let valid: Vec<_> = fixes.iter().filter(|f| f.quality > 0).collect();
    assert_eq!(valid.len(), written.len(), "stats {stats:?}");
    for (f, (t, w)) in valid.iter().zip(&written) {
        assert!((f.t_unix - t).abs() < 1e-3, "{} vs {t}", f.t_unix);
        assert!((f.lat_deg - w.lat_deg).abs() < 1e-8 && (f.lon_deg - w.lon_deg).abs() < 1e-8);
        let hae = f
            .alt_hae_m
            .or_else(|| Some(f.alt_msl_m? + f.geoid_sep_m?))
            .unwrap();
        assert!((hae - w.h_m).abs() < 2e-3, "{hae} vs {}", w.h_m);
        assert!((f.sigma_lat_m.unwrap() - w.sigma_lat_m).abs() < 1e-3);
        assert!((f.sigma_alt_m.unwrap() - w.sigma_alt_m).abs() < 1e-3);
        assert!((f.speed_mps.unwrap() - w.speed_mps).abs() < 1e-3);
        if w.speed_mps > 1.0 {
            assert!((f.course_deg.unwrap() - w.course_deg).abs() < 0.01);
        }
        assert_eq!(
            f.sats,
            Some(sim.gnss.iter().find(|e| e.t_unix == *t).unwrap().sats)
        );
    }
}
