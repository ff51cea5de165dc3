//! `canav nmea decode` end to end: the binary's JSON lines and CSV rows for gpsd's u-blox log
//! agree with the TPVs gpsd itself recorded (`.chk`), `--date` dates a GGA-only log, and a
//! closed stdout ends the command without a panic.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/gpsd")
        .join(name)
}

fn canav() -> Command {
    Command::new(env!("CARGO_BIN_EXE_canav"))
}

/// Last TPV per time, as in `nmea_gpsd.rs`: time -> (lat, lon, mode).
fn gpsd_tpvs(log: &str) -> BTreeMap<String, (f64, f64, u64)> {
    let chk = std::fs::read_to_string(data(&format!("{log}.chk"))).unwrap();
    let mut out = BTreeMap::new();
    for line in chk.lines().filter(|l| l.starts_with('{')) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        if v["class"] == "TPV" {
            if let Some(t) = v["time"].as_str() {
                out.insert(
                    t.to_string(),
                    (
                        v["lat"].as_f64().unwrap(),
                        v["lon"].as_f64().unwrap(),
                        v["mode"].as_u64().unwrap(),
                    ),
                );
            }
        }
    }
    out
}

#[test]
fn jsonl_output_matches_gpsd() {
    let log = "ublox-neo-m9n-nmea.log";
    let out = canav()
        .args(["nmea", "decode", "--format", "jsonl", "--log"])
        .arg(data(log))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.contains("61 fixes"), "{stderr}");
    let gpsd = gpsd_tpvs(log);
    let lines: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
    assert_eq!(lines.len(), gpsd.len());
    for line in lines {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let t = v["time"].as_str().unwrap();
        // Millisecond precision, UTC designator.
        assert_eq!(t.len(), "2020-07-11T22:37:45.000Z".len(), "{t}");
        let (lat, lon, mode) = gpsd[t];
        assert!((v["lat"].as_f64().unwrap() - lat).abs() < 1e-6, "{line}");
        assert!((v["lon"].as_f64().unwrap() - lon).abs() < 1e-6, "{line}");
        assert_eq!(v["mode"].as_u64().unwrap(), mode, "{line}");
        // Sent by this receiver in every cycle.
        for key in [
            "alt_hae",
            "quality",
            "sats",
            "hdop",
            "speed_mps",
            "sigma_lat_m",
        ] {
            assert!(v.get(key).is_some(), "{key} missing in {line}");
        }
        // Never sent by this receiver: omitted, not null.
        assert!(v.get("heading_deg").is_none(), "{line}");
        assert!(!line.contains("null"), "{line}");
    }
}

#[test]
fn csv_output_has_one_row_per_fix() {
    let out = canav()
        .args(["nmea", "decode", "--format", "csv", "--log"])
        .arg(data("rst39.log"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let mut rows = text.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    assert_eq!(&header[..4], &["time", "t_unix", "lat", "lon"]);
    let rows: Vec<Vec<&str>> = rows.map(|r| r.split(',').collect()).collect();
    assert_eq!(rows.len(), 41);
    let heading = header.iter().position(|h| *h == "heading_deg").unwrap();
    for r in &rows {
        assert_eq!(r.len(), header.len());
    }
    // HDT 25.50 belongs to the 20:41:33.000 epoch (GGA, HDT, ZDA, RMC of one cycle).
    let r = rows
        .iter()
        .find(|r| r[0] == "2014-02-19T20:41:33.000Z")
        .unwrap();
    assert_eq!(r[heading], "25.5000");
}

#[test]
fn date_option_dates_a_gga_only_log() {
    let gga_only: String = std::fs::read_to_string(data("rst39.log"))
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("$GPGGA"))
        .map(|l| format!("{l}\n"))
        .collect();
    let mut file = tempfile::NamedTempFile::new().unwrap();
    file.write_all(gga_only.as_bytes()).unwrap();
    let undated = canav()
        .args(["nmea", "decode", "--log"])
        .arg(file.path())
        .output()
        .unwrap();
    assert!(undated.status.success());
    assert!(undated.stdout.is_empty());
    assert!(String::from_utf8_lossy(&undated.stderr).contains("40 undated"));
    let dated = canav()
        .args(["nmea", "decode", "--date", "2014-02-19", "--log"])
        .arg(file.path())
        .output()
        .unwrap();
    let text = String::from_utf8(dated.stdout).unwrap();
    assert_eq!(text.lines().count(), 40);
    assert!(
        text.starts_with("{\"time\":\"2014-02-19T20:41:32.100Z\""),
        "{text}"
    );
}

#[test]
fn closed_stdout_ends_quietly() {
    // Enough fixes to overflow the pipe and the output buffer many times over.
    let log: String = std::fs::read_to_string(data("nmea-rtk.log"))
        .unwrap()
        .repeat(400);
    let mut child = canav()
        .args(["nmea", "decode", "--log", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        // The child may stop reading once its stdout is gone; ignore our own broken pipe.
        let _ = stdin.write_all(log.as_bytes());
    });
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.starts_with("{\"time\":"), "{first}");
    // stdout dropped here: the child's next writes hit a closed pipe.
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(out.status.success(), "{stderr}");
}
