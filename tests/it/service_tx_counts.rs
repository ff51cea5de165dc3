//! The shutdown summary and the Prometheus counters tell the same story about CAN output:
//! `frames_out` is what was written to the socket (`canav_can_tx_frames_total`), and every
//! frame encoded but not written is in `frames_not_sent`, counted once per frame by reason
//! (`canav_can_tx_errors_total`) or as an output-queue drop. Here the output interface does
//! not exist, so nothing can be sent: frames_out must be 0 while status frames pile up unsent.

use std::path::Path;
use std::time::{Duration, Instant};

use canav::bus::CanFrame;
use canav::canout::{CanOutConfig, CanOutput};
use canav::config::ServiceConfig;
use canav::dbc::Dbc;
use canav::nav::{Event, Solution};
use canav::service::metrics::{BusReasonLabel, ChannelLabel, Metrics};
use canav::service::pipeline::{BusCounts, FrameDecoder, NavEngine, UpdateCount};
use canav::service::{self, Parts};

use crate::common::root;

const OUT: &str = "canavnone1";

struct NoNav;
impl NavEngine for NoNav {
    type State = ();
    fn push(&mut self, _ev: &Event, _out: &mut Vec<Solution>) {}
    fn persistent_state(&self) {}
    fn restore(&mut self, _s: ()) {}
    fn update_counts(&self, out: &mut Vec<UpdateCount>) {
        out.clear();
    }
}

struct NoFrames;
impl FrameDecoder for NoFrames {
    fn decode(&mut self, _f: &CanFrame, _out: &mut Vec<Event>) {}
    fn counts(&self, out: &mut Vec<BusCounts>) {
        out.clear();
    }
}

fn tx_errors(m: &Metrics, reason: &str) -> u64 {
    m.can_tx_errors
        .get_or_create(&BusReasonLabel {
            bus: OUT.into(),
            reason: reason.into(),
        })
        .get()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_frames_out_matches_the_tx_counter() {
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        r#"
vehicle = "unused.toml"
# An input that never opens keeps the navigator task running (it ends with its inputs).
[[can]]
iface = "canavnone0"
[output]
enabled = true
iface = "{OUT}"
[state]
dir = "{}"
[metrics]
bind = "127.0.0.1:0"
[faults]
reopen_min_s = 0.05
reopen_max_s = 0.2
"#,
        dir.path().display()
    );
    let cfg = ServiceConfig::parse(&text, Path::new(".")).unwrap();
    let canout = CanOutput::new(
        Dbc::from_file(&root().join("dbc/canav.dbc")).unwrap(),
        CanOutConfig {
            bus: OUT.into(),
            ..CanOutConfig::default()
        },
    )
    .unwrap();
    let run = service::start(
        &cfg,
        Parts {
            nav: NoNav,
            decoder: NoFrames,
            parser: canav::gnss::NmeaParser::new(None),
            canout: Some(canout),
        },
    )
    .await
    .unwrap();
    let metrics = run.metrics.clone();
    // The status heartbeat is encoded every tick whether or not a solution exists.
    let t0 = Instant::now();
    while tx_errors(&metrics, "interface_down") < 20 {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no status frames reached the transmitter"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    run.shutdown();
    let summary = tokio::time::timeout(Duration::from_secs(10), run.wait())
        .await
        .unwrap()
        .unwrap();

    let sent = metrics
        .can_tx_frames
        .get_or_create(&Metrics::bus(OUT))
        .get();
    assert_eq!(sent, 0, "{OUT} does not exist, nothing can have been sent");
    assert_eq!(summary.frames_out, sent, "{summary:?}");
    let errors: u64 = [
        "interface_down",
        "unsupported_frame",
        "no_buffer_space",
        "io",
    ]
    .iter()
    .map(|r| tx_errors(&metrics, r))
    .sum();
    let queue_drops = metrics
        .channel_dropped
        .get_or_create(&ChannelLabel {
            channel: "output".into(),
            source: "nav".into(),
        })
        .get();
    assert!(errors >= 20);
    assert_eq!(summary.frames_not_sent, errors + queue_drops, "{summary:?}");
}
