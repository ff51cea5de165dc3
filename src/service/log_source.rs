//! Log files as live inputs: a candump log or an NMEA log replayed at `speed` × the pace it
//! was recorded at, so `canav run` (metrics, CAN output, gpsd, NMEA, MQTT) works without a car.
//!
//! Owns the pacing and the bus renaming. Events keep the log's timestamps (the navigator sees
//! the drive's real time steps); each is sent when the service [`Clock`] reaches it. A log
//! input never drops: when the navigator lags, the replay waits (`send().await`), which only
//! delays it. At the end of a log the task reports its counts (frames, malformed lines,
//! out-of-order timestamps), marks the input down and waits for shutdown, like a parked car:
//! the gateway keeps serving clients and its status shows the stale inputs.
//!
//! [`Clock`]: super::clock::Clock

use std::collections::HashMap;
use std::io::BufRead;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use prometheus_client::metrics::counter::Counter;

use super::metrics::{Metrics, SourceLabel};
use super::pipeline::LineParser;
use super::source::SourceCtx;
use super::Input;
use crate::bus::candump::CandumpReader;
use crate::config::CanBusConfig;
use crate::nav::{Event, Measurement};

/// A logged GNSS epoch is sent this much log time before its own time. The navigator task
/// holds GNSS until the CAN stream reaches the epoch (at most 0.2 s), so the epoch then goes in
/// exactly where the offline replay puts it, instead of racing the CAN log's task.
const GNSS_LEAD_S: f64 = 0.1;

/// Events due within this much of now are sent without sleeping (timer granularity).
const EARLY: Duration = Duration::from_millis(1);

/// Waits until the clock reaches `t`; false on shutdown.
async fn wait_until(ctx: &mut SourceCtx, t: f64) -> bool {
    let due = ctx.clock.due(t);
    if due > tokio::time::Instant::now() + EARLY {
        tokio::select! {
            _ = ctx.shutdown.changed() => return false,
            _ = tokio::time::sleep_until(due) => {}
        }
    }
    !*ctx.shutdown.borrow()
}

async fn send(ctx: &mut SourceCtx, input: Input) -> bool {
    tokio::select! {
        _ = ctx.shutdown.changed() => false,
        r = ctx.tx.send(input) => r.is_ok(),
    }
}

async fn park(mut ctx: SourceCtx) {
    let _ = ctx.shutdown.wait_for(|v| *v).await;
}

/// Replays one candump log; `cfg.bus` renames its interfaces to the profile's bus names.
pub async fn can_log_task<R: BufRead + Send + 'static>(
    index: usize,
    path: PathBuf,
    mut reader: CandumpReader<R>,
    cfg: CanBusConfig,
    mut ctx: SourceCtx,
) {
    let set_up = |ctx: &SourceCtx, v: bool| {
        if let Some(flag) = ctx.ready.inputs.get(index) {
            flag.store(v, Ordering::Relaxed);
        }
    };
    set_up(&ctx, true);
    tracing::info!(log = %path.display(), "replaying CAN log");
    // Log interface -> (profile bus name, its received counter).
    let mut buses: HashMap<Arc<str>, (Arc<str>, Counter)> = HashMap::new();
    let mut last_t = f64::NEG_INFINITY;
    let mut out_of_order = 0u64;
    let mut stopped = false;
    while let Some(mut f) = reader.next_frame() {
        if f.t < last_t {
            out_of_order += 1;
        } else {
            last_t = f.t;
        }
        if !wait_until(&mut ctx, f.t).await {
            stopped = true;
            break;
        }
        let (bus, received) = buses.entry(f.bus.clone()).or_insert_with(|| {
            let bus: Arc<str> = Arc::from(cfg.bus_name_for(&f.bus));
            let c = ctx
                .metrics
                .can_frames_received
                .get_or_create(&Metrics::bus(&bus))
                .clone();
            ctx.metrics
                .can_bus_up
                .get_or_create(&Metrics::bus(&bus))
                .set(1);
            (bus, c)
        });
        f.bus = bus.clone();
        received.inc();
        if !send(&mut ctx, Input::Frame(f)).await {
            stopped = true;
            break;
        }
    }
    let st = reader.stats();
    for (bus, _) in buses.values() {
        ctx.metrics
            .can_bus_up
            .get_or_create(&Metrics::bus(bus))
            .set(0);
    }
    set_up(&ctx, false);
    if !stopped {
        tracing::info!(
            log = %path.display(),
            frames = st.frames,
            malformed = st.malformed,
            error_frames = st.error_frames,
            out_of_order,
            io_error = st.io_error.as_deref().unwrap_or("none"),
            "end of CAN log; the input stays silent until shutdown"
        );
        park(ctx).await;
    }
}

/// Replays an NMEA log: each epoch is a GNSS event at its own UTC time (sent slightly ahead,
/// see [`GNSS_LEAD_S`]).
pub async fn gnss_log_task<R: BufRead + Send + 'static, P: LineParser>(
    path: PathBuf,
    mut reader: R,
    mut parser: P,
    mut ctx: SourceCtx,
) {
    let fixes = ctx
        .metrics
        .gnss_fixes
        .get_or_create(&SourceLabel {
            source: "log".into(),
        })
        .clone();
    let set_up = |ctx: &SourceCtx, v: bool| {
        ctx.metrics.gnss_serial_up.set(i64::from(v));
        ctx.ready.serial_up.store(v, Ordering::Relaxed);
    };
    set_up(&ctx, true);
    tracing::info!(log = %path.display(), "replaying NMEA log");
    let mut buf = Vec::with_capacity(128);
    let (mut lines, mut n_fixes, mut out_of_order) = (0u64, 0u64, 0u64);
    let mut last_t = f64::NEG_INFINITY;
    let mut eof = false;
    while !eof {
        buf.clear();
        let fix = match reader.read_until(b'\n', &mut buf) {
            Ok(0) => {
                eof = true;
                parser.flush()
            }
            Ok(_) => {
                lines += 1;
                ctx.metrics.gnss_lines.inc();
                let line = String::from_utf8_lossy(&buf);
                parser.push_line(line.trim_end_matches(['\r', '\n']))
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => {
                tracing::warn!(log = %path.display(), error = %e, "reading the NMEA log failed");
                eof = true;
                parser.flush()
            }
        };
        let Some(fix) = fix else { continue };
        if !fix.t_unix.is_finite() {
            continue;
        }
        if fix.t_unix < last_t {
            out_of_order += 1;
        }
        last_t = last_t.max(fix.t_unix);
        if !wait_until(&mut ctx, fix.t_unix - GNSS_LEAD_S).await {
            set_up(&ctx, false);
            return;
        }
        fixes.inc();
        n_fixes += 1;
        let ev = Event {
            t: fix.t_unix,
            m: Measurement::gnss(fix),
        };
        if !send(&mut ctx, Input::Gnss(ev)).await {
            set_up(&ctx, false);
            return;
        }
    }
    set_up(&ctx, false);
    tracing::info!(
        log = %path.display(),
        lines,
        fixes = n_fixes,
        out_of_order,
        "end of NMEA log; GNSS stays silent until shutdown"
    );
    park(ctx).await;
}
