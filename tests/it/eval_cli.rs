//! `canav eval` end to end on analytic cases: a solution displaced 3 m east of the truth gives
//! RMSE = max = end = 3 m per outage, outages come from `outages.txt` when not given, JSON and
//! PNG outputs are produced, and bad input fails with an error instead of a panic.

use std::process::Command;

fn write(path: &std::path::Path, text: &str) {
    std::fs::write(path, text).unwrap();
}

fn fixture(dir: &std::path::Path) {
    // Truth: driving north along the meridian 10°E at 10 m/s from the equator.
    let m_per_deg_lat = canav::sim::geo::r_m(0.0).to_radians();
    let m_per_deg_lon = canav::sim::geo::r_n(0.0).to_radians();
    let mut truth = String::from(canav::sim::truth::TRUTH_HEADER);
    truth.push('\n');
    let mut sol = String::from(
        "t_unix,lat_deg,lon_deg,height_m,vel_e_mps,vel_n_mps,vel_u_mps,azimuth_deg,pitch_deg,roll_deg,h_std_m,mode,system\n",
    );
    for i in 0..=1000 {
        let t = 1000.0 + i as f64 * 0.1;
        let lat = 10.0 * (t - 1000.0) / m_per_deg_lat;
        truth.push_str(&format!("{t:.3},{lat:.10},10.0000000000,0,0,10,0,0,0,0\n"));
        sol.push_str(&format!(
            "{t:.3},{lat:.10},{:.10},0,0,10,0,0,0,0,1.0,{},riss-gnss\n",
            10.0 + 3.0 / m_per_deg_lon,
            if i < 5 { "init" } else { "gnss" }
        ));
    }
    write(&dir.join("truth.csv"), &truth);
    write(&dir.join("solution.csv"), &sol);
    write(&dir.join("outages.txt"), "# test\n1020:30\n1050.5:10\n");
}

#[test]
fn eval_json_on_constant_offset() {
    let d = tempfile::tempdir().unwrap();
    fixture(d.path());
    let out = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["eval", "--json", "--solution"])
        .arg(d.path().join("solution.csv"))
        .arg("--truth")
        .arg(d.path().join("truth.csv"))
        .arg("--plot")
        .arg(d.path().join("plots"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let r = &v[0];
    assert_eq!(r["system"], "riss-gnss");
    assert_eq!(r["outages"].as_array().unwrap().len(), 2);
    for o in r["outages"].as_array().unwrap() {
        for k in ["rmse_2d_m", "max_2d_m", "end_2d_m", "cross_rms_m"] {
            assert!(
                (o["metrics"][k].as_f64().unwrap() - 3.0).abs() < 1e-4,
                "{k}: {o}"
            );
        }
        assert!(o["metrics"]["along_rms_m"].as_f64().unwrap() < 1e-4);
    }
    assert_eq!(r["outages"][0]["metrics"]["n"], 300);
    // The five "init" epochs are excluded from the whole-run figures.
    assert_eq!(r["whole"]["n"], 996);
    for f in ["track.png", "error.png"] {
        let bytes = std::fs::read(d.path().join("plots").join(f)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    }
}

#[test]
fn eval_table_with_explicit_outage_and_bad_input() {
    let d = tempfile::tempdir().unwrap();
    fixture(d.path());
    let out = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["eval", "--outage", "1010:5", "--solution"])
        .arg(d.path().join("solution.csv"))
        .arg("--truth")
        .arg(d.path().join("truth.csv"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("Outage 1 (t0+10 s, 5 s)"), "{text}");
    assert!(
        !text.contains("Outage 2"),
        "explicit --outage replaces outages.txt"
    );
    write(&d.path().join("bad.csv"), "t_unix,lat_deg\n1,abc\n");
    let out = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["eval", "--solution"])
        .arg(d.path().join("bad.csv"))
        .arg("--truth")
        .arg(d.path().join("truth.csv"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.csv"));
}

/// The real RAV4 reference (`t_unix,lat_deg,lon_deg,height_m,speed_mps`: no velocity or
/// attitude columns) is accepted; the replay's stderr summary carries the malformed and
/// out-of-order counts.
#[test]
fn eval_accepts_the_real_rav4_truth_without_velocities_requires_shared() {
    let base = "fixtures/real/rav4_comma2k19";
    let files = ["rav4.candump.log", "rav4.nmea", "truth.csv"]
        .map(|f| crate::common::shared_file(&format!("{base}/{f}")));
    let [Some(can), Some(nmea), Some(truth)] = files else {
        let msg = format!("SKIPPED eval_accepts_the_real_rav4_truth_without_velocities_requires_shared: shared/{base} missing");
        assert!(std::env::var("CI").as_deref() != Ok("true"), "{msg}");
        eprintln!("{msg}");
        return;
    };
    let d = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["replay", "--vehicle"])
        .arg(crate::common::root().join("config/vehicles/toyota_rav4_2017.toml"))
        .arg("--can")
        .arg(&can)
        .arg("--nmea")
        .arg(&nmea)
        .arg("--out")
        .arg(d.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("0 malformed"), "{err}");
    assert!(err.contains("out of order"), "{err}");
    let out = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["eval", "--json", "--solution"])
        .arg(d.path().join("solution.csv"))
        .arg("--truth")
        .arg(&truth)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let whole = &v[0]["whole"];
    let rmse = whole["rmse_2d_m"].as_f64().unwrap();
    eprintln!("RAV4 replay vs reference: {whole}");
    // GNSS throughout, with the clock offset estimated: about the u-blox fixes' own error once
    // re-timed (0.41 m), worse during the first seconds before calibration (tests/it/real_rav4).
    assert!(whole["n"].as_u64().unwrap() > 500, "{whole}");
    assert!(rmse < 0.8, "{whole}");
    // No azimuth in this truth: it is derived from the reference track (a car's course is its
    // heading to within the sideslip), so the heading error is a number, and small.
    let az = whole["azimuth_rms_deg"].as_f64().unwrap();
    assert!(az < 0.5, "{whole}");
}
