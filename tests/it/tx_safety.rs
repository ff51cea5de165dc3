//! Transmit safety at start-up (issue 11 item 7): `canav run --check` (the same code path as
//! `canav run`, which stops before opening any socket) refuses output ids that collide with
//! each other or with an input DBC's message, an output interface that is also an input, an
//! output DBC with another layout than canav.dbc, and rates above the hard ceiling. Each of
//! these used to pass `--check`.

use std::process::Output;

use crate::common::root;

/// A config on vcan0 (input) → vcan1 (output) for `vehicle`, with `extra` appended.
fn check(vehicle: &str, output: &str, extra_args: &[&str]) -> Output {
    let dir = tempfile::tempdir().unwrap();
    let cfg = format!(
        "vehicle = {:?}\n[[can]]\niface = \"vcan0\"\nbus = \"can0\"\n[state]\ndir = {:?}\n[output]\ndbc = {:?}\n{output}\n",
        root().join("config/vehicles").join(vehicle).display().to_string(),
        dir.path().join("state").display().to_string(),
        root().join("dbc/canav.dbc").display().to_string(),
    );
    let path = dir.path().join("canav.toml");
    std::fs::write(&path, cfg).unwrap();
    std::process::Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["run", "--check", "--config"])
        .arg(&path)
        .args(extra_args)
        .output()
        .unwrap()
}

fn refused(o: &Output, why: &str) {
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "accepted; stderr: {e}");
    assert!(e.contains(why), "expected {why:?} in: {e}");
}

#[test]
fn the_shipped_output_set_up_passes() {
    for vehicle in [
        "reference.toml",
        "toyota_rav4_2017.toml",
        "honda_civic_hatchback_2017.toml",
    ] {
        let o = check(vehicle, "iface = \"vcan1\"", &[]);
        assert!(
            o.status.success(),
            "{vehicle}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(out.contains("output ceiling 200 frames/s"), "{out}");
    }
}

#[test]
fn colliding_output_ids_are_refused() {
    // CANAV_Position onto CANAV_Velocity's id.
    let o = check(
        "reference.toml",
        "iface = \"vcan1\"\n[output.ids]\nCANAV_Position = 0x4A1",
        &[],
    );
    refused(&o, "CANAV_Position and CANAV_Velocity are both on id 0x4A1");
    // CANAV_Time onto the RAV4's WHEEL_SPEEDS.
    let o = check(
        "toyota_rav4_2017.toml",
        "iface = \"vcan1\"\n[output.ids]\nCANAV_Time = 0x0AA",
        &[],
    );
    refused(&o, "collides with WHEEL_SPEEDS of input bus can0");
}

#[test]
fn transmitting_on_an_input_interface_is_refused() {
    let o = check("reference.toml", "iface = \"vcan0\"", &[]);
    refused(&o, "output.iface \"vcan0\" is also an input");
    // Listen-only never transmits, so it may share the name (and says so).
    let o = check("reference.toml", "iface = \"vcan0\"", &["--listen-only"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("listen-only (nothing is transmitted)"));
}

#[test]
fn an_output_dbc_other_than_canav_dbc_is_refused() {
    let rav4 = root().join("dbc/opendbc/toyota_rav4_2017_pt_generated.dbc");
    let o = check(
        "reference.toml",
        &format!("iface = \"vcan1\"\ndbc = {:?}", rav4.display().to_string()),
        &[],
    );
    // `dbc` given twice in [output] is a TOML error; the test writes its own line instead.
    assert!(!o.status.success());
    let dir = tempfile::tempdir().unwrap();
    let edited = std::fs::read_to_string(root().join("dbc/canav.dbc"))
        .unwrap()
        .replacen(
            "SG_ Latitude : 0|32@1- (1E-007,0)",
            "SG_ Latitude : 0|32@1- (1E-005,0)",
            1,
        );
    let path = dir.path().join("other.dbc");
    std::fs::write(&path, edited).unwrap();
    let cfg = format!(
        "vehicle = {:?}\n[[can]]\niface = \"vcan0\"\n[state]\ndir = {:?}\n[output]\niface = \"vcan1\"\ndbc = {:?}\n",
        root().join("config/vehicles/reference.toml").display().to_string(),
        dir.path().join("state").display().to_string(),
        path.display().to_string(),
    );
    let cfg_path = dir.path().join("canav.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["run", "--check", "--config"])
        .arg(&cfg_path)
        .output()
        .unwrap();
    refused(&o, "CANAV_Position.Latitude differs from canav.dbc's");
}

#[test]
fn rates_above_the_ceiling_are_refused() {
    let o = check(
        "reference.toml",
        "iface = \"vcan1\"\nmax_frames_per_s = 5000",
        &[],
    );
    refused(&o, "output.max_frames_per_s = 5000 must be in (0, 1000]");
    let o = check(
        "reference.toml",
        "iface = \"vcan1\"\nmax_frames_per_s = 30\n[output.rates]\nposition_hz = 10",
        &[],
    );
    refused(&o, "output.rates ask for 50 frames/s");
}
