//! A log with a 200 MB line of junk in front (a corrupted capture, a logger that wrote binary
//! into the text file) replays in bounded memory and loses none of the real data behind it
//! (issue 11 item 2), on the real RAV4 drive: the solution is byte-identical to the clean
//! replay's, the junk is one malformed line, and the replay's peak RSS stays far below the
//! junk's size.

use std::io::Write;
use std::path::Path;

use crate::common::{rav4_replay, shared_or_skip};

const JUNK_BYTES: usize = 200 << 20;

/// Copies `src` to `dst` with one `JUNK_BYTES` line of non-newline bytes in front.
fn with_junk_line(src: &Path, dst: &Path) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(dst).unwrap());
    let chunk: Vec<u8> = (0..1 << 20)
        .map(|i| b"(1533226488.19) can0 2B0#"[i % 25])
        .collect();
    for _ in 0..JUNK_BYTES / chunk.len() {
        f.write_all(&chunk).unwrap();
    }
    f.write_all(b"\n").unwrap();
    f.write_all(&std::fs::read(src).unwrap()).unwrap();
}

/// Runs the replay and returns (exit ok, stderr, peak RSS of that process in MiB).
///
/// The peak is VmHWM of the child's own address space, polled from /proc while it runs (it only
/// grows). `getrusage`/`wait4` would not do: a child spawned with vfork starts in the parent's
/// address space, and its `ru_maxrss` includes the test binary's own memory.
fn replay(can: &Path, nmea: &Path, out: &Path) -> (bool, String, f64) {
    let mut child = rav4_replay(can, nmea, out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut stderr, &mut s).unwrap();
        s
    });
    let status_path = format!("/proc/{}/status", child.id());
    let mut hwm_kib = 0u64;
    let status = loop {
        if let Ok(text) = std::fs::read_to_string(&status_path) {
            if let Some(v) = text
                .lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            {
                hwm_kib = hwm_kib.max(v);
            }
        }
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    assert!(hwm_kib > 0, "never read the child's VmHWM");
    (
        status.success(),
        reader.join().unwrap(),
        hwm_kib as f64 / 1024.0,
    )
}

#[test]
fn a_200_mb_junk_line_costs_no_memory_and_no_data_requires_shared() {
    let Some(d) = shared_or_skip("fixtures/real/rav4_comma2k19") else {
        return;
    };
    let (can, nmea) = (d.join("rav4.candump.log"), d.join("rav4.nmea"));
    let dir = tempfile::tempdir().unwrap();
    let (ok, err, clean_rss) = replay(&can, &nmea, &dir.path().join("clean"));
    assert!(ok, "{err}");
    let clean = std::fs::read(dir.path().join("clean/solution.csv")).unwrap();
    assert!(clean.len() > 10_000);

    let junk_can = dir.path().join("junk.candump.log");
    with_junk_line(&can, &junk_can);
    let (ok, err, rss) = replay(&junk_can, &nmea, &dir.path().join("junk_can"));
    assert!(ok, "{err}");
    assert!(
        rss < 100.0,
        "peak RSS {rss:.1} MiB with a 200 MB junk CAN line"
    );
    let got = std::fs::read(dir.path().join("junk_can/solution.csv")).unwrap();
    assert!(got == clean, "the junk line changed the solution");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("junk_can/summary.json")).unwrap(),
    )
    .unwrap();
    let text = summary.to_string();
    assert!(text.contains("longer than any candump line"), "{text}");
    std::fs::remove_file(&junk_can).unwrap();

    let junk_nmea = dir.path().join("junk.nmea");
    with_junk_line(&nmea, &junk_nmea);
    let (ok, err, rss) = replay(&can, &junk_nmea, &dir.path().join("junk_nmea"));
    assert!(ok, "{err}");
    assert!(
        rss < 100.0,
        "peak RSS {rss:.1} MiB with a 200 MB junk NMEA line"
    );
    let got = std::fs::read(dir.path().join("junk_nmea/solution.csv")).unwrap();
    assert!(got == clean, "the junk line changed the solution");
    eprintln!("peak RSS: clean {clean_rss:.1} MiB, junk {rss:.1} MiB");
}
