//! The bundled sample drive (`data/sample/`) is exactly what `config/scenarios/sample.toml`
//! produces: regenerating it gives byte-identical files (determinism across runs and a guard
//! against a stale sample), and it stays small enough to ship.

use std::path::Path;

use canav::sim::output::{write_can, write_text_outputs};
use canav::sim::scenario::Scenario;
use canav::sim::simulate;

#[test]
fn bundled_sample_is_reproducible_from_its_scenario() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scn = Scenario::from_file(&root.join("config/scenarios/sample.toml")).unwrap();
    let sim = simulate(&scn, None, None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    write_text_outputs(&sim, dir.path()).unwrap();
    write_can(
        &sim,
        &root.join("dbc/reference_vehicle.dbc"),
        &dir.path().join("can.candump.log"),
    )
    .unwrap();
    let mut total = 0;
    for f in [
        "can.candump.log",
        "gnss.nmea",
        "truth.csv",
        "outages.txt",
        "sim.json",
        "scenario.toml",
    ] {
        let want = std::fs::read(root.join("data/sample").join(f)).unwrap();
        let got = std::fs::read(dir.path().join(f)).unwrap();
        assert!(
            want == got,
            "data/sample/{f} differs from a fresh run of sample.toml (regenerate it)"
        );
        total += want.len();
    }
    assert!(total < 5 << 20, "sample is {total} bytes");
    // It has what the README promises: radar, magnetometer, an outage.
    assert_eq!(sim.scenario.outages.len(), 1);
    assert!(sim.scenario.radar.enabled);
}
