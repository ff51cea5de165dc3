//! `canav dbc decode` / `canav dbc check` run as a binary: the jsonl line format, the CSV
//! format, bus filtering, skip counters, and a closed pipe (`| head`) ending without a panic.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_canav");

fn test_dbc() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/cantools/canav_test.dbc")
}

/// Frames of `canav_test.dbc` whose decodes are worked out by hand in `tests/dbc_codec.rs`.
const LOG: &str = "\
(1436509052.249713) can0 200#1112345678000080
(1436509052.300000) can1 200#05123400F6000000
(1436509052.400000) can0 18FEF1FE#112233445566
(1436509052.500000) can0 7FF#00
(1436509052.600000) can0 064#AB12
this line is not candump
(1436509052.700000) can0 064#AB12FF
";

fn write_log(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("test.log");
    std::fs::write(&p, text).unwrap();
    p
}

fn run(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(BIN).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn jsonl_lines_are_exact() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(dir.path(), LOG);
    let (ok, stdout, stderr) = run(&[
        "dbc",
        "decode",
        "--dbc",
        test_dbc().to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
        "--bus",
        "can0",
        "--format",
        "jsonl",
    ]);
    assert!(ok, "{stderr}");
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(
        lines,
        [
            r#"{"t":1436509052.249713,"bus":"can0","id":512,"message":"MUXED","signals":{"PAGE":1,"COUNTER":1,"P1_YAW":29.1,"P1_FLAG":0,"ALWAYS":256}}"#,
            r#"{"t":1436509052.400000,"bus":"can0","id":419361278,"message":"EXT_29BIT","signals":{"EXT_A":32.25,"EXT_B":818,"EXT_C":-2739}}"#,
            r#"{"t":1436509052.700000,"bus":"can0","id":100,"message":"SHORT3","signals":{"S_MOTO_ODD":-67,"S_GEAR":7}}"#,
        ]
    );
    for l in &lines {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        assert!(v.is_object());
    }
    assert!(stderr.contains("5 frames, 3 decoded, 1 unknown id (skipped), 1 shorter than their message; 1 on other buses (skipped)"), "{stderr}");
    assert!(
        stderr.contains("1 malformed lines") && stderr.contains("line 6:"),
        "{stderr}"
    );
}

/// With `--bus`, another interface's line is skipped at its interface, malformed or not, and
/// counted as another bus's; a malformed line of the bus asked for is still reported, and
/// without `--bus` both are.
#[test]
fn bus_filter_skips_other_interfaces_lines_unread() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(
        dir.path(),
        "(1436509052.100000) can1 2G0#zz\n\
         (1436509052.200000) can0 2G0#zz\n\
         (1436509052.249713) can0 200#1112345678000080\n",
    );
    let decode = |bus: &[&str]| {
        let mut args = vec!["dbc", "decode", "--dbc"];
        let (dbc, log) = (test_dbc(), log.to_str().unwrap().to_string());
        args.push(dbc.to_str().unwrap());
        args.extend(["--log", &log]);
        args.extend(bus);
        run(&args)
    };
    let (ok, stdout, stderr) = decode(&["--bus", "can0"]);
    assert!(ok, "{stderr}");
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(stderr.contains("1 frames, 1 decoded"), "{stderr}");
    assert!(stderr.contains("1 on other buses (skipped)"), "{stderr}");
    assert!(
        stderr.contains("1 malformed lines") && stderr.contains("line 2:"),
        "{stderr}"
    );
    assert!(!stderr.contains("line 1:"), "{stderr}");
    let (ok, _, stderr) = decode(&[]);
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("2 malformed lines") && stderr.contains("line 1:"),
        "{stderr}"
    );
}

#[test]
fn csv_rows_and_value_names() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(dir.path(), LOG);
    let (ok, stdout, stderr) = run(&[
        "dbc",
        "decode",
        "--dbc",
        test_dbc().to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
        "--format",
        "csv",
        "--choices",
    ]);
    assert!(ok, "{stderr}");
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines[0], "t,bus,id,message,signals");
    // Page 1 has the VAL_ name "yaw page"; page 0 on can1 is not filtered without --bus.
    assert_eq!(lines[1], "1436509052.249713,can0,200,MUXED,\"PAGE=yaw page\",COUNTER=1,P1_YAW=29.1,P1_FLAG=0,ALWAYS=256");
    assert_eq!(lines[2], "1436509052.300000,can1,200,MUXED,\"PAGE=speed page\",COUNTER=5,P0_SPEED=46.6,P0_TEMP=-50,ALWAYS=0");
    assert_eq!(
        lines[3],
        "1436509052.400000,can0,18FEF1FE,EXT_29BIT,EXT_A=32.25,EXT_B=818,EXT_C=-2739"
    );
    // Raw 7 of S_GEAR has no VAL_ entry (only 0..3 do): printed as a number.
    assert_eq!(
        lines[4],
        "1436509052.700000,can0,064,SHORT3,S_MOTO_ODD=-67,S_GEAR=7"
    );
    assert_eq!(lines.len(), 5);
}

#[test]
fn closed_pipe_ends_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::new();
    for i in 0..200_000 {
        text.push_str(&format!(
            "({}.000000) can0 200#1112345678000080\n",
            1_000_000 + i
        ));
    }
    let log = write_log(dir.path(), &text);
    let mut child = Command::new(BIN)
        .args([
            "dbc",
            "decode",
            "--dbc",
            test_dbc().to_str().unwrap(),
            "--log",
            log.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(
        first.starts_with(r#"{"t":1000000.000000,"bus":"can0","id":512,"#),
        "{first}"
    );
    // Dropping our end of the pipe makes the next write fail with EPIPE.
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn check_lists_signals_and_rejects_bad_files() {
    let (ok, stdout, stderr) = run(&["dbc", "check", test_dbc().to_str().unwrap()]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains(
            "8 messages (1 with 29-bit ids, 1 multiplexed, 1 longer than 8 bytes), 21 signals"
        ),
        "{stdout}"
    );
    assert!(
        stdout.contains("MUXED id 0x200, 8 bytes, from ECU, multiplexed by PAGE"),
        "{stdout}"
    );
    assert!(
        stdout.contains("EXT_29BIT id 0x18FEF1FE (29-bit)"),
        "{stdout}"
    );

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.dbc");
    let mut f = std::fs::File::create(&bad).unwrap();
    writeln!(
        f,
        "VERSION \"\"\n\nBU_: A\n\nBO_ 1 M: 1 A\n SG_ S : 7|16@1+ (1,0) [0|0] \"\" A\n"
    )
    .unwrap();
    let (ok, _, stderr) = run(&["dbc", "check", bad.to_str().unwrap()]);
    assert!(!ok);
    assert!(stderr.contains("do not fit in 1 bytes"), "{stderr}");
}

#[test]
fn honda_log_wheel_speeds_in_dbc_order_requires_shared() {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let Some(log) = crate::common::shared_or_skip(
        "fixtures/can/honda_civic_2019_typer_turnonanddrive.candump.log",
    ) else {
        return;
    };
    let dbc = manifest.join("tests/data/opendbc/honda_civic_hatchback_ex_2017_can_generated.dbc");
    let (ok, stdout, stderr) = run(&[
        "dbc",
        "decode",
        "--dbc",
        dbc.to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let wheel = stdout
        .lines()
        .find(|l| l.contains(r#""message":"WHEEL_SPEEDS""#))
        .unwrap();
    let keys = [
        "WHEEL_SPEED_FL",
        "WHEEL_SPEED_FR",
        "WHEEL_SPEED_RL",
        "WHEEL_SPEED_RR",
        "CHECKSUM",
    ];
    let pos: Vec<usize> = keys
        .iter()
        .map(|k| wheel.find(&format!("\"{k}\":")).unwrap())
        .collect();
    assert!(pos.windows(2).all(|w| w[0] < w[1]), "{wheel}");
    assert!(
        wheel.starts_with(r#"{"t":1674148739."#) && wheel.contains(r#","bus":"can0","id":464,"#),
        "{wheel}"
    );
    assert_eq!(stdout.lines().count(), 16032);
    assert!(stderr.contains("12803 unknown id (skipped)"), "{stderr}");
}
