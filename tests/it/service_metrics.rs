//! The service's plumbing on the host (no CAN needed): NMEA over a pty through the serial task
//! and the real NMEA parser, a stand-in navigator that echoes fixes as solutions, the metrics
//! endpoint on an ephemeral port, readiness, a missing CAN interface retried without stopping
//! anything, state persisted at shutdown and restored at the next start, and the Grafana
//! dashboard's queries checked against the live /metrics output.

use std::path::Path;
use std::time::{Duration, Instant};

use crate::support::{declared_families, epoch, http_get, sample, Pty};
use canav::bus::CanFrame;
use canav::config::ServiceConfig;
use canav::nav::{Event, Measurement, NavMode, Solution, SystemKind};
use canav::service::pipeline::{BusCounts, FrameDecoder, NavEngine, UpdateCount};
use canav::service::{self, Parts};
use serde::{Deserialize, Serialize};

/// Echoes every GNSS fix as a solution; its "calibration" is the number of fixes seen, so a
/// restart that restores state continues counting.
struct EchoNav {
    fixes: u64,
}

#[derive(Serialize, Deserialize)]
struct EchoState {
    fixes: u64,
}

impl NavEngine for EchoNav {
    type State = EchoState;
    fn push(&mut self, ev: &Event, out: &mut Vec<Solution>) {
        if let Measurement::Gnss(f) = &ev.m {
            self.fixes += 1;
            out.push(Solution {
                t: ev.t,
                lat_deg: f.lat_deg,
                lon_deg: f.lon_deg,
                height_m: 0.0,
                vel_e_mps: 0.0,
                vel_n_mps: 0.0,
                vel_u_mps: 0.0,
                azimuth_deg: 0.0,
                pitch_deg: 0.0,
                roll_deg: 0.0,
                h_std_m: 1.5,
                std_n_m: 1.0,
                std_e_m: 1.0,
                std_u_m: 2.0,
                mode: NavMode::Gnss,
                system: SystemKind::RissGnss,
                integrity: Default::default(),
            });
        }
    }
    fn persistent_state(&self) -> EchoState {
        EchoState { fixes: self.fixes }
    }
    fn restore(&mut self, s: EchoState) {
        self.fixes = s.fixes;
    }
    fn update_counts(&self, out: &mut Vec<UpdateCount>) {
        out.clear();
        out.push(UpdateCount {
            source: "gnss".into(),
            accepted: self.fixes,
            rejected: 0,
        });
    }
}

struct NoFrames;
impl FrameDecoder for NoFrames {
    fn decode(&mut self, _f: &CanFrame, _out: &mut Vec<Event>) {}
    fn counts(&self, out: &mut Vec<BusCounts>) {
        out.clear();
    }
}

fn config(pty: &Path, state_dir: &Path) -> ServiceConfig {
    let text = format!(
        r#"
vehicle = "unused.toml"
[[can]]
iface = "canavnone0"
[gnss]
device = "{}"
baud = 115200
[output]
enabled = false
[state]
dir = "{}"
[metrics]
bind = "127.0.0.1:0"
[faults]
reopen_min_s = 0.05
reopen_max_s = 0.2
"#,
        pty.display(),
        state_dir.display()
    );
    ServiceConfig::parse(&text, Path::new(".")).unwrap()
}

async fn wait_for(addr: std::net::SocketAddr, what: &str, ok: impl Fn(&str) -> bool) -> String {
    let t0 = Instant::now();
    loop {
        let (code, body) = tokio::task::spawn_blocking(move || http_get(addr, "/metrics"))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(code, 200);
        if ok(&body) {
            return body;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "timed out waiting for {what}:\n{body}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_readiness_state_and_dashboard() {
    let dir = tempfile::tempdir().unwrap();
    let mut pty = Pty::open().unwrap();
    let cfg = config(&pty.slave_path, dir.path());

    // Run 1: 6 epochs (12 lines). The parser alone closes an epoch only when the next one
    // starts; the serial task's quiet-gap flush must deliver the 6th one too.
    let run = service::start(
        &cfg,
        Parts {
            nav: EchoNav { fixes: 0 },
            decoder: NoFrames,
            parser: canav::gnss::NmeaParser::new(None),
            canout: None,
        },
    )
    .await
    .unwrap();
    let addr = run.http_addr;
    assert_ne!(addr.port(), 0);
    let (code, body) = http_get(addr, "/healthz").unwrap();
    assert_eq!((code, body.as_str()), (200, "ok\n"));
    let (code, body) = http_get(addr, "/readyz").unwrap();
    assert_eq!(code, 503, "{body}");
    assert!(body.contains("no navigation solution yet"), "{body}");

    // Give the serial task a moment to open the pty before writing.
    wait_for(addr, "serial open", |m| {
        sample(m, "canav_gnss_serial_up") == Some(1.0)
    })
    .await;
    for k in 0..6 {
        for line in epoch(43200.0 + f64::from(k), 45.5 + f64::from(k) * 1e-5, -73.6) {
            pty.write_line(&line).unwrap();
        }
    }
    let m = wait_for(addr, "6 fixes", |m| {
        sample(m, "canav_nav_solutions_total").unwrap_or(0.0) >= 6.0
    })
    .await;
    assert_eq!(sample(&m, "canav_gnss_lines_total"), Some(12.0));
    let fixes = sample(&m, "canav_gnss_fixes_total{source=\"serial\"}").unwrap();
    assert_eq!(fixes, 6.0);
    assert_eq!(sample(&m, "canav_nav_solutions_total"), Some(fixes));
    assert!(sample(&m, "canav_nav_horizontal_std_meters") == Some(1.5));
    // The missing interface is retried with backoff and reported down; nothing stops.
    assert_eq!(
        sample(&m, "canav_can_bus_up{bus=\"canavnone0\"}"),
        Some(0.0)
    );
    let m = wait_for(addr, "reopens", |m| {
        sample(m, "canav_can_reopens_total{bus=\"canavnone0\"}").unwrap_or(0.0) >= 2.0
    })
    .await;
    assert_eq!(sample(&m, "canav_state_restored"), Some(0.0));
    // Readiness: a solution exists now, but no input bus is up.
    let (code, body) = http_get(addr, "/readyz").unwrap();
    assert_eq!(code, 503);
    assert!(
        body.contains("no input CAN interface up") && !body.contains("no navigation solution"),
        "{body}"
    );

    // Every metric the Grafana dashboard queries is declared in this output.
    let dash: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/grafana/canav-dashboard.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let mut exprs = Vec::new();
    collect_exprs(&dash, &mut exprs);
    assert!(
        exprs.len() >= 15,
        "dashboard has too few queries: {}",
        exprs.len()
    );
    let families = declared_families(&m);
    for e in &exprs {
        for name in metric_names(e) {
            let base = ["_total", "_bucket", "_sum", "_count"]
                .iter()
                .find_map(|s| name.strip_suffix(s))
                .filter(|b| families.iter().any(|f| f == b))
                .unwrap_or(&name);
            assert!(
                families.iter().any(|f| f == base),
                "dashboard queries {name} which /metrics does not declare"
            );
        }
    }
    let titles: Vec<String> = dash["panels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["title"].as_str().unwrap().to_lowercase())
        .collect();
    for want in [
        "mode",
        "accuracy",
        "outage",
        "frame rates",
        "rejected",
        "latency",
    ] {
        assert!(
            titles.iter().any(|t| t.contains(want)),
            "no panel for {want}: {titles:?}"
        );
    }

    run.shutdown();
    let summary = tokio::time::timeout(Duration::from_secs(10), run.wait())
        .await
        .unwrap()
        .unwrap();
    assert!(summary.state_saves >= 1);
    assert_eq!(summary.solutions as f64, fixes);
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("nav.json")).unwrap())
            .unwrap();
    assert_eq!(saved["state"]["fixes"].as_f64(), Some(fixes));

    // Run 2 on the same state dir: restored, and counting continues from the saved value.
    let run = service::start(
        &cfg,
        Parts {
            nav: EchoNav { fixes: 0 },
            decoder: NoFrames,
            parser: canav::gnss::NmeaParser::new(None),
            canout: None,
        },
    )
    .await
    .unwrap();
    let m = wait_for(run.http_addr, "serial open", |m| {
        sample(m, "canav_gnss_serial_up") == Some(1.0)
    })
    .await;
    assert_eq!(sample(&m, "canav_state_restored"), Some(1.0));
    for k in 10..13 {
        for line in epoch(43200.0 + f64::from(k), 45.5, -73.6) {
            pty.write_line(&line).unwrap();
        }
    }
    let m = wait_for(run.http_addr, "new fixes", |m| {
        sample(
            m,
            "canav_nav_updates_total{source=\"gnss\",result=\"accepted\"}",
        )
        .unwrap_or(0.0)
            > fixes
    })
    .await;
    // Accepted updates are the navigator's cumulative count, which resumed from the state.
    assert!(
        sample(
            &m,
            "canav_nav_updates_total{source=\"gnss\",result=\"accepted\"}"
        )
        .unwrap()
            >= fixes + 2.0
    );
    run.shutdown();
    tokio::time::timeout(Duration::from_secs(10), run.wait())
        .await
        .unwrap()
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn corrupt_state_is_reported_and_ignored() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("nav.json"),
        b"{\"format\":\"canav-state\",\"version\":1,\"sta",
    )
    .unwrap();
    let pty = Pty::open().unwrap();
    let cfg = config(&pty.slave_path, dir.path());
    let run = service::start(
        &cfg,
        Parts {
            nav: EchoNav { fixes: 7 },
            decoder: NoFrames,
            parser: canav::gnss::NmeaParser::new(None),
            canout: None,
        },
    )
    .await
    .unwrap();
    let (code, m) = http_get(run.http_addr, "/metrics").unwrap();
    assert_eq!(code, 200);
    assert_eq!(sample(&m, "canav_state_restored"), Some(0.0));
    assert!(dir.path().join("nav.json.corrupt").exists());
    run.shutdown();
    run.wait().await.unwrap();
    // The fresh state (not the corrupt bytes) is what got saved.
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("nav.json")).unwrap())
            .unwrap();
    assert_eq!(saved["state"]["fixes"].as_u64(), Some(7));
}

fn collect_exprs(v: &serde_json::Value, out: &mut Vec<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                if (k == "expr" || k == "query") && x.is_string() {
                    out.push(x.as_str().unwrap().to_string());
                } else {
                    collect_exprs(x, out);
                }
            }
        }
        serde_json::Value::Array(a) => a.iter().for_each(|x| collect_exprs(x, out)),
        _ => {}
    }
}

fn metric_names(expr: &str) -> Vec<String> {
    let mut names = Vec::new();
    let b = expr.as_bytes();
    let mut i = 0;
    while let Some(p) = expr[i..].find("canav_") {
        let start = i + p;
        let mut end = start;
        while end < b.len() && (b[end].is_ascii_alphanumeric() || b[end] == b'_') {
            end += 1;
        }
        names.push(expr[start..end].to_string());
        i = end;
    }
    names
}

/// The race behind the old flaky `metrics_readiness_state_and_dashboard`: ptys opened by
/// parallel tests must each get the path of their own slave. Checked against the kernel: the
/// device number behind the returned path equals the one of the slave fd.
#[test]
fn ptys_opened_in_parallel_get_their_own_paths() {
    use std::os::unix::fs::MetadataExt;
    let threads: Vec<_> = (0..8)
        .map(|_| {
            std::thread::spawn(|| {
                let mut bad = 0;
                for _ in 0..50 {
                    let pty = Pty::open().unwrap();
                    let by_path = std::fs::metadata(&pty.slave_path).unwrap().rdev();
                    let by_fd = pty.slave_rdev().unwrap();
                    bad += usize::from(by_path != by_fd);
                }
                bad
            })
        })
        .collect();
    let bad: usize = threads.into_iter().map(|t| t.join().unwrap()).sum();
    assert_eq!(bad, 0, "{bad} of 400 ptys were given another pty's path");
}
