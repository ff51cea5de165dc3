//! Input sources behind one interface: every `[[can]]` and the `[gnss]` entry becomes one
//! task that sends [`Input`]s into the navigator's queue, whether it reads SocketCAN, a serial
//! device, or a log file replayed in real time ([`super::log_source`]).
//!
//! Owns the choice of task per entry and the service [`Clock`]: with log inputs the clock
//! starts at the earliest timestamp of all logs (read here, before any task starts, so every
//! log is paced against the same origin and a missing file fails at start).

use std::fs::File;
use std::io::BufReader;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

use super::can_io::{self, Backoff};
use super::clock::Clock;
use super::http::Readiness;
use super::log_source;
use super::metrics::Metrics;
use super::pipeline::LineParser;
use super::{serial, Input, ServiceError};
use crate::aligned_reader::AlignedReader;
use crate::bus::candump::CandumpReader;
use crate::config::{InputTiming, ServiceConfig};

/// What every source task gets.
#[derive(Clone)]
pub struct SourceCtx {
    pub tx: mpsc::Sender<Input>,
    pub metrics: Metrics,
    pub ready: Arc<Readiness>,
    pub shutdown: watch::Receiver<bool>,
    pub clock: Clock,
    pub reopen_min_s: f64,
    pub reopen_max_s: f64,
}

impl SourceCtx {
    pub fn backoff(&self) -> Backoff {
        Backoff::new(self.reopen_min_s, self.reopen_max_s)
    }
}

/// The clock of the configured inputs (wall, or a log clock at the logs' earliest time).
pub fn clock_for(cfg: &ServiceConfig) -> Result<Clock, ServiceError> {
    let speed = match cfg.input_timing().map_err(ServiceError::Input)? {
        InputTiming::Live => return Ok(Clock::Wall),
        InputTiming::Logs { speed } => speed,
    };
    let mut t0 = f64::INFINITY;
    for c in &cfg.can {
        if let Some(p) = &c.log {
            let mut r = CandumpReader::new(BufReader::new(open(p)?));
            if let Some(f) = r.next_frame() {
                t0 = t0.min(f.t);
            }
        }
    }
    if let Some(p) = cfg.gnss.as_ref().and_then(|g| g.log.as_ref()) {
        let date = cfg.gnss.as_ref().and_then(|g| g.date());
        let mut r = crate::gnss::NmeaLogReader::new(BufReader::new(open(p)?), date);
        if let Ok(Some(fix)) = r.next_fix() {
            t0 = t0.min(fix.t_unix);
        }
    }
    if !t0.is_finite() {
        return Err(ServiceError::Input(
            "the input logs contain no frame and no GNSS fix".into(),
        ));
    }
    Ok(Clock::log(t0, speed))
}

fn open(p: &Path) -> Result<File, ServiceError> {
    File::open(p).map_err(|e| ServiceError::Input(format!("cannot open {}: {e}", p.display())))
}

/// Started inputs: their clock, the navigator's end of the input queue, the tasks.
pub struct Started {
    pub clock: Clock,
    pub rx: mpsc::Receiver<Input>,
    pub tasks: Vec<JoinHandle<()>>,
}

/// The clock, the navigator's input queue, and one task per configured input.
pub fn start<P: LineParser>(
    cfg: &ServiceConfig,
    parser: P,
    filters: &[Option<Vec<(u32, bool)>>],
    metrics: &Metrics,
    ready: &Arc<Readiness>,
    shutdown: &watch::Receiver<bool>,
) -> Result<Started, ServiceError> {
    let clock = clock_for(cfg)?;
    let (tx, rx) = mpsc::channel(cfg.channels.input_capacity);
    let ctx = SourceCtx {
        tx,
        metrics: metrics.clone(),
        ready: ready.clone(),
        shutdown: shutdown.clone(),
        clock,
        reopen_min_s: cfg.faults.reopen_min_s,
        reopen_max_s: cfg.faults.reopen_max_s,
    };
    let tasks = spawn_all(cfg, parser, filters, &ctx)?;
    Ok(Started { clock, rx, tasks })
}

/// Starts one task per configured input; `filters[i]` is the kernel filter of `cfg.can[i]`
/// (see [`can_io::rx_task`]).
pub fn spawn_all<P: LineParser>(
    cfg: &ServiceConfig,
    parser: P,
    filters: &[Option<Vec<(u32, bool)>>],
    ctx: &SourceCtx,
) -> Result<Vec<JoinHandle<()>>, ServiceError> {
    let mut tasks = Vec::new();
    for (i, c) in cfg.can.iter().enumerate() {
        match (&c.iface, &c.log) {
            (Some(iface), _) => tasks.push(tokio::spawn(can_io::rx_task(
                i,
                iface.clone(),
                Arc::from(c.bus_name()),
                can_io::RxOptions {
                    fd: c.fd,
                    filter: filters.get(i).cloned().flatten(),
                    rx_buffer_bytes: c.rx_buffer_bytes,
                },
                ctx.tx.clone(),
                ctx.metrics.clone(),
                ctx.ready.clone(),
                ctx.backoff(),
                ctx.shutdown.clone(),
            ))),
            (None, Some(path)) => {
                let reader = CandumpReader::new(AlignedReader::with_capacity(1 << 16, open(path)?));
                tasks.push(tokio::spawn(log_source::can_log_task(
                    i,
                    path.clone(),
                    reader,
                    c.clone(),
                    ctx.clone(),
                )));
            }
            (None, None) => return Err(ServiceError::Input("[[can]] without iface or log".into())),
        }
    }
    if let Some(g) = &cfg.gnss {
        match (&g.device, &g.log) {
            (Some(device), _) => tasks.push(tokio::spawn(serial::serial_task(
                device.clone(),
                g.baud,
                g.latency_s,
                Duration::from_secs_f64(g.epoch_gap_s),
                parser,
                ctx.tx.clone(),
                ctx.metrics.clone(),
                ctx.ready.clone(),
                ctx.backoff(),
                ctx.shutdown.clone(),
            ))),
            (None, Some(path)) => {
                let file = open(path)?;
                tasks.push(tokio::spawn(log_source::gnss_log_task(
                    path.clone(),
                    BufReader::new(file),
                    parser,
                    ctx.clone(),
                )));
            }
            (None, None) => return Err(ServiceError::Input("[gnss] without device or log".into())),
        }
    }
    Ok(tasks)
}
