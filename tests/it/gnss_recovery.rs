//! GNSS is taken back after every outage. The simulated real-car urban drive (gravity-free
//! longitudinal accelerometer, hills) used to leave the filter with a height run off by 18 m
//! after its fifth 60 s outage. The fixes that followed were horizontally consistent (0.4–6 m
//! off), but the joint position gate rejected them on the height. The integrity monitor widened
//! only the horizontal, so every later fix was refused: 36.9 m RMSE and a 99.7 m end error
//! while GNSS was there. The expected values are the truth file's, written by the simulator.

use std::path::Path;
use std::process::Command;

fn canav(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run canav");
    assert!(
        out.status.success(),
        "canav {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn gnss_is_taken_back_after_every_outage_of_the_real_car_urban_drive() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = |p: &Path| p.to_str().expect("utf-8 path").to_string();
    let d = dir.path().join("drive");
    canav(&[
        "sim",
        "--scenario",
        "config/scenarios/urban_6x60.toml",
        "--preset",
        "real-car",
        "--seed",
        "1",
        "--out",
        &s(&d),
    ]);
    let outages: Vec<String> = std::fs::read_to_string(d.join("outages.txt"))
        .expect("outages.txt")
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| l.trim().to_string())
        .collect();
    assert_eq!(outages.len(), 6);
    // The same outages go to replay (GNSS withheld) and to eval (errors split by outage).
    let outage_args: Vec<String> = outages
        .iter()
        .flat_map(|o| ["--outage".to_string(), o.clone()])
        .collect();
    let sol = dir.path().join("riss");
    let mut args = vec![
        "replay".to_string(),
        "--vehicle".into(),
        "config/vehicles/reference.toml".into(),
        "--can".into(),
        s(&d.join("can.candump.log")),
        "--nmea".into(),
        s(&d.join("gnss.nmea")),
        "--system".into(),
        "riss-gnss".into(),
        "--out".into(),
        s(&sol),
    ];
    args.extend(outage_args.iter().cloned());
    canav(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let mut eval = vec![
        "eval".to_string(),
        "--json".into(),
        "--solution".into(),
        s(&sol.join("solution.csv")),
        "--truth".into(),
        s(&d.join("truth.csv")),
    ];
    eval.extend(outage_args);
    let json = canav(&eval.iter().map(String::as_str).collect::<Vec<_>>());
    let v: serde_json::Value = serde_json::from_str(&json).expect("eval json");
    let g = &v[0]["with_gnss"];
    let rmse = g["rmse_2d_m"].as_f64().expect("rmse");
    let up = g["up_rms_m"].as_f64().expect("up rms");
    let end = g["end_2d_m"].as_f64().expect("end");
    // Measured with the fix: 0.51 m RMSE, 1.44 m up RMS, 0.33 m at the end (0.45 m RMSE when
    // the same drive has no outages at all).
    assert!(rmse < 0.6, "2D RMSE while GNSS is there: {rmse} m");
    assert!(up < 1.8, "up RMS while GNSS is there: {up} m");
    assert!(end < 0.6, "2D error at the end of the drive: {end} m");
    // Every outage stays at dead-reckoning size (measured 0.35–2.0 m RMSE).
    for (k, o) in v[0]["outages"]
        .as_array()
        .expect("outages")
        .iter()
        .enumerate()
    {
        let r = o["metrics"]["rmse_2d_m"].as_f64().expect("outage rmse");
        assert!(r < 2.5, "outage {}: {r} m", k + 1);
    }
}
