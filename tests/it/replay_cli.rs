//! `canav replay` through the binary: the README demo, byte-identical reruns, garbage
//! arguments, and a log without GNSS (the Honda fixture).

use crate::common::{root, shared_or_skip};

use std::path::Path;
use std::process::Command;

fn canav() -> Command {
    Command::new(env!("CARGO_BIN_EXE_canav"))
}

fn sample_replay(out: &Path, system: &str) -> std::process::Output {
    let sample = root().join("data/sample");
    let outage = std::fs::read_to_string(sample.join("outages.txt")).unwrap();
    let mut cmd = canav();
    cmd.arg("replay")
        .arg("--vehicle")
        .arg(root().join("config/vehicles/reference.toml"))
        .arg("--can")
        .arg(sample.join("can.candump.log"))
        .arg("--nmea")
        .arg(sample.join("gnss.nmea"))
        .arg("--system")
        .arg(system)
        .arg("--out")
        .arg(out)
        .arg("--can-out")
        .arg(out.join("canav-out.log"));
    for line in outage
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty())
    {
        cmd.arg("--outage").arg(line);
    }
    cmd.output().unwrap()
}

#[test]
fn replay_is_byte_identical_across_runs() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for d in [&a, &b] {
        let o = sample_replay(d, "mag-riss-gnss");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let ca = std::fs::read(a.join("solution.csv")).unwrap();
    let cb = std::fs::read(b.join("solution.csv")).unwrap();
    assert!(ca.len() > 100_000, "solution.csv has {} bytes", ca.len());
    assert!(ca == cb, "solution.csv differs between identical runs");
    let fa = std::fs::read(a.join("canav-out.log")).unwrap();
    let fb = std::fs::read(b.join("canav-out.log")).unwrap();
    assert!(
        !fa.is_empty() && fa == fb,
        "--can-out differs between identical runs"
    );
    // summary.json is identical but for the measured run time.
    let strip = |p: &Path| {
        let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
        v.as_object_mut()
            .unwrap()
            .remove("run_time_s")
            .expect("run_time_s present");
        v
    };
    assert_eq!(
        strip(&a.join("summary.json")),
        strip(&b.join("summary.json"))
    );

    let csv = String::from_utf8(ca).unwrap();
    let header = csv.lines().next().unwrap();
    assert_eq!(
        header,
        "t_unix,lat_deg,lon_deg,height_m,vel_e_mps,vel_n_mps,vel_u_mps,azimuth_deg,pitch_deg,roll_deg,h_std_m,mode,system,integrity"
    );
    let modes: std::collections::BTreeSet<&str> = csv
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(11))
        .collect();
    assert!(
        modes.contains("gnss") && modes.contains("dead-reckoning"),
        "modes seen: {modes:?}"
    );
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        s["gnss"]["fixes_in_outages"].as_u64(),
        Some(60),
        "{}",
        s["gnss"]
    );
    assert!(s["decoder"]["buses"]["can0"]["decoded"].as_u64().unwrap() > 50_000);
    assert!(
        s["navigator"]["mag"]["accepted"].as_u64().unwrap() > 0,
        "mag updates: {}",
        s["navigator"]["mag"]
    );
}

#[test]
fn learned_state_is_saved_and_seeds_the_next_replay() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let o = sample_replay(&a, "riss-gnss");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let st: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("nav_state.json")).unwrap()).unwrap();
    let bias = st["gyro_bias_rps"].as_f64().expect("gyro bias learned");
    assert!(bias.is_finite() && bias.abs() < 0.2, "bias {bias}");
    let sample = root().join("data/sample");
    let run = |state: &Path| {
        canav()
            .arg("replay")
            .arg("--vehicle")
            .arg(root().join("config/vehicles/reference.toml"))
            .arg("--can")
            .arg(sample.join("can.candump.log"))
            .arg("--nmea")
            .arg(sample.join("gnss.nmea"))
            .arg("--state-in")
            .arg(state)
            .arg("--out")
            .arg(dir.path().join("b"))
            .output()
            .unwrap()
    };
    let o = run(&a.join("nav_state.json"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let corrupt = dir.path().join("corrupt.json");
    std::fs::write(&corrupt, "{ not json").unwrap();
    let o = run(&corrupt);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("not a saved navigator state"),
        "{err}"
    );
}

#[test]
fn demo_prints_the_evaluation_table() {
    let dir = tempfile::tempdir().unwrap();
    let o = canav()
        .arg("replay")
        .current_dir(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("Outage 1"), "{stdout}");
    assert!(
        stdout.contains("riss-gnss") && stdout.contains("mag-riss-gnss"),
        "{stdout}"
    );
    assert!(dir
        .path()
        .join("out/sample/mag-riss-gnss/solution.csv")
        .exists());
}

#[test]
fn bad_arguments_are_clear_errors() {
    let cases: &[(&[&str], &str)] = &[
        (
            &["replay", "--vehicle", "config/vehicles/reference.toml"],
            "--can",
        ),
        (&["replay", "--can", "x.log"], "--vehicle"),
        (
            &[
                "replay",
                "--vehicle",
                "config/vehicles/reference.toml",
                "--can",
                "data/sample/can.candump.log",
                "--outage",
                "12:abc",
            ],
            "--outage",
        ),
        (
            &[
                "replay",
                "--vehicle",
                "config/vehicles/reference.toml",
                "--can",
                "data/sample/can.candump.log",
                "--system",
                "warp",
            ],
            "unknown --system",
        ),
        (
            &[
                "replay",
                "--vehicle",
                "config/vehicles/reference.toml",
                "--can",
                "/nonexistent.log",
            ],
            "cannot read CAN log",
        ),
        (
            &["replay", "--vehicle", "/nonexistent.toml", "--can", "x.log"],
            "cannot read vehicle profile",
        ),
    ];
    for (args, want) in cases {
        let o = canav().args(*args).current_dir(root()).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} should fail");
        assert!(
            err.contains(want),
            "{args:?}: stderr {err:?} should mention {want:?}"
        );
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}

#[test]
fn honda_without_gnss_says_so_and_still_decodes_requires_shared() {
    let Some(log) =
        shared_or_skip("fixtures/can/honda_civic_2019_typer_turnonanddrive.candump.log")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let o = canav()
        .arg("replay")
        .arg("--vehicle")
        .arg(root().join("config/vehicles/honda_civic_hatchback_2017.toml"))
        .arg("--can")
        .arg(&log)
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("no GNSS input"), "{err}");
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        s["decoder"]["buses"]["can0"]["decoded"].as_u64(),
        Some(16_032)
    );
    assert!(s["decoder"]["events"]["wheel_speeds"].as_u64().unwrap() > 700);
    assert!(
        s["decoder"]["events"]["yaw_rate"].as_u64().unwrap() > 700,
        "wheel-differential yaw rate"
    );
    assert_eq!(
        s["conventions"]["accel_lat_sign"]["verdict"], "consistent",
        "{}",
        s["conventions"]
    );
    let csv = std::fs::read_to_string(dir.path().join("solution.csv")).unwrap();
    assert!(csv.starts_with("t_unix,lat_deg"));
    // Nothing navigated without a fix: every row (if any) is still in init mode.
    assert!(
        csv.lines().skip(1).all(|l| l.contains(",init,")),
        "solutions without GNSS must be mode init"
    );
}

/// `--drives`: two copies of the sample drive and a drive whose CAN log cannot be read, on two
/// threads. Each good drive's solution must be byte-identical to a single replay of it (the
/// batch shares nothing between drives), the table has one row per drive plus a total, and
/// the broken drive is a FAILED row with a non-zero exit status.
#[test]
fn batch_replay_matches_single_replays_and_reports_failures() {
    let tmp = tempfile::tempdir().unwrap();
    let sample = root().join("data/sample");
    let fleet = tmp.path().join("fleet");
    for d in ["a", "b"] {
        std::fs::create_dir_all(fleet.join(d)).unwrap();
        for f in ["can.candump.log", "gnss.nmea"] {
            std::fs::copy(sample.join(f), fleet.join(d).join(f)).unwrap();
        }
    }
    // A CAN log that cannot be read: /proc/self/mem is a regular file whose first page
    // is unmapped, so reading it fails with EIO.
    std::fs::create_dir_all(fleet.join("c")).unwrap();
    std::os::unix::fs::symlink("/proc/self/mem", fleet.join("c/can.candump.log")).unwrap();
    let single = tmp.path().join("single");
    let out = canav()
        .args(["replay", "--vehicle"])
        .arg(root().join("config/vehicles/reference.toml"))
        .arg("--can")
        .arg(sample.join("can.candump.log"))
        .arg("--nmea")
        .arg(sample.join("gnss.nmea"))
        .arg("--out")
        .arg(&single)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let batch = tmp.path().join("batch");
    let out = canav()
        .args(["replay", "--vehicle"])
        .arg(root().join("config/vehicles/reference.toml"))
        .arg("--drives")
        .arg(&fleet)
        .args(["--jobs", "2", "--out"])
        .arg(&batch)
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        !out.status.success(),
        "a failed drive must fail the batch:\n{table}"
    );
    let want = std::fs::read(single.join("solution.csv")).unwrap();
    for d in ["a", "b"] {
        assert_eq!(
            std::fs::read(batch.join(d).join("solution.csv")).unwrap(),
            want,
            "drive {d}"
        );
    }
    let rows: Vec<&str> = table.lines().collect();
    assert_eq!(rows.len(), 5, "{table}");
    assert!(
        rows[1].starts_with("a ") && rows[1].ends_with(" ok"),
        "{table}"
    );
    assert!(
        rows[2].starts_with("b ") && rows[2].ends_with(" ok"),
        "{table}"
    );
    assert!(
        rows[3].starts_with("c ") && rows[3].contains("FAILED"),
        "{table}"
    );
    assert!(
        rows[4].starts_with("total") && rows[4].contains("2 ok, 1 failed"),
        "{table}"
    );
    let csv = std::fs::read_to_string(batch.join("drives.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("1 of 3 drives failed"), "{err}");
}
