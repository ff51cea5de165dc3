//! `canav sim` → `canav replay` → `canav eval` through the binary, as the README runs them:
//! the simulated drive replays without decode errors, the outage list written by the simulator
//! drives both replay and eval, and the navigator's errors against the truth are of the
//! expected size (metres while GNSS is there, bounded over a short outage).

use std::path::Path;
use std::process::Command;

fn canav(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "canav {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn sim_replay_eval_pipeline() {
    let dir = tempfile::tempdir().unwrap();
    let scn = dir.path().join("scn.toml");
    std::fs::write(
        &scn,
        "name = \"e2e\"\nseed = 4\n[route]\ninitial_stop_s = 40.0\n[route.urban_grid]\nblocks = 10\n\
         [[outage]]\nstart_s = 100.0\nduration_s = 30.0\n",
    )
    .unwrap();
    let d = dir.path().join("drive");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    canav(&["sim", "--scenario", &s(&scn), "--out", &s(&d)]);
    let outage = std::fs::read_to_string(d.join("outages.txt")).unwrap();
    let outage = outage
        .lines()
        .find(|l| !l.starts_with('#'))
        .unwrap()
        .trim()
        .to_string();
    let sol = dir.path().join("riss");
    let out = canav(&[
        "replay",
        "--vehicle",
        "config/vehicles/reference.toml",
        "--can",
        &s(&d.join("can.candump.log")),
        "--nmea",
        &s(&d.join("gnss.nmea")),
        "--system",
        "riss-gnss",
        "--outage",
        &outage,
        "--out",
        &s(&sol),
    ]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains(" 0 unknown id, 0 rejected"), "{log}");
    let out = canav(&[
        "eval",
        "--json",
        "--solution",
        &s(&sol.join("solution.csv")),
        "--truth",
        &s(&d.join("truth.csv")),
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let r = &v[0];
    assert_eq!(r["system"], "riss-gnss");
    let m = &r["outages"][0]["metrics"];
    assert_eq!(m["n"], 300, "30 s at 10 Hz");
    let rmse = m["rmse_2d_m"].as_f64().unwrap();
    assert!(rmse.is_finite() && rmse < 30.0, "outage RMSE {rmse}");
    let g = r["with_gnss"]["rmse_2d_m"].as_f64().unwrap();
    assert!(g < 5.0, "while-GNSS RMSE {g}");
}
