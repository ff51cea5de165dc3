//! `canav replay --state-in` (issue 11 item 5) on the bundled sample drive: an out-of-range
//! field is refused with the field named (a gyro bias of 1e308 rad/s used to be accepted, and
//! the run then wrote a state back); the file `canav run` keeps (wrapped in its format
//! envelope) is read, not silently ignored; and what a replay writes reads back.

use std::process::Command;

use crate::common::root;

fn replay(state_in: Option<&std::path::Path>, out: &std::path::Path) -> std::process::Output {
    let s = root().join("data/sample");
    let mut c = Command::new(env!("CARGO_BIN_EXE_canav"));
    c.arg("replay")
        .arg("--vehicle")
        .arg(root().join("config/vehicles/reference.toml"))
        .arg("--can")
        .arg(s.join("can.candump.log"))
        .arg("--nmea")
        .arg(s.join("gnss.nmea"))
        .arg("--out")
        .arg(out);
    if let Some(p) = state_in {
        c.arg("--state-in").arg(p);
    }
    c.output().unwrap()
}

#[test]
fn state_in_refuses_out_of_range_and_reads_the_run_wrapper() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"gyro_bias_rps": 1e308}"#).unwrap();
    let o = replay(Some(&bad), &dir.path().join("bad_out"));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{e}");
    assert!(
        e.contains("gyro_bias_rps = 1e308 is outside [-0.1, 0.1] rad/s"),
        "{e}"
    );
    assert!(!dir.path().join("bad_out/nav_state.json").exists());

    // A clean run's state, then the same state as `canav run` wraps it.
    let first = dir.path().join("first");
    assert!(replay(None, &first).status.success());
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(first.join("nav_state.json")).unwrap())
            .unwrap();
    let bias = state["gyro_bias_rps"].as_f64().unwrap();
    let wrapped = dir.path().join("nav.json");
    let env = serde_json::json!({"format": "canav-state", "version": 1, "saved_unix": 1.7e9, "state": state});
    std::fs::write(&wrapped, env.to_string()).unwrap();
    let second = dir.path().join("second");
    let o = replay(Some(&wrapped), &second);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Started from the learned bias, the second run ends near it (not from zero again).
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(second.join("nav_state.json")).unwrap())
            .unwrap();
    let bias2 = again["gyro_bias_rps"].as_f64().unwrap();
    assert!(
        (bias2 - bias).abs() < 0.2 * bias.abs().max(1e-4),
        "{bias} then {bias2}"
    );
    // A wrapper of another format is an error, not an empty state.
    std::fs::write(&wrapped, r#"{"format":"other","version":1,"state":{}}"#).unwrap();
    assert!(!replay(Some(&wrapped), &dir.path().join("third"))
        .status
        .success());
}
