//! The live gateway: tokio tasks for the inputs, navigation, CAN output, client outputs and
//! metrics.
//!
//! Task and channel structure (all channels bounded; a full channel drops and counts, it never
//! grows):
//!
//! ```text
//!  source: one task per [[can]] and [gnss]   ┌─> can_io::tx_task ─> SocketCAN
//!  (SocketCAN, serial, or a log replayed  ──> mpsc(input) ─> nav_task ─ mpsc(output) ─┤   or candump_file
//!   in real time: source.rs, log_source.rs)     (decoder, Navigator,         └─> output::Feed ─> gpsd,
//!                                                CanOutput, state)                NMEA TCP/pty, MQTT
//!  http::serve (/metrics /healthz /readyz) reads metrics::Metrics + http::Readiness
//! ```
//!
//! Faults never stop the process: inputs and the output reopen with backoff, stale inputs only
//! change status bits. SIGINT/SIGTERM (or [`Running::shutdown`]) stops the sources, lets the
//! navigator drain its queue and save state, lets the transmitter flush, then returns.

pub mod can_io;
mod can_sink;
pub mod clock;
pub mod http;
mod log_source;
pub mod metrics;
mod nav_task;
pub mod pipeline;
pub mod rx_batch;
pub mod serial;
pub mod source;
pub mod state;
mod state_saver;
pub mod tx_safety;

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;
use tokio::task::JoinHandle;

use crate::bus::CanFrame;
use crate::canout::CanOutput;
use crate::config::ServiceConfig;
use crate::nav::Event;
use crate::output;
pub use nav_task::NAV_STATE;
use pipeline::{FrameDecoder, LineParser, NavEngine};

/// What the sources send the navigator task.
#[derive(Debug)]
pub enum Input {
    /// A received CAN frame (`t` = kernel receive timestamp, unix seconds).
    Frame(CanFrame),
    /// The frames one receive task took from its socket in one wake-up, in kernel order
    /// ([`rx_batch`]).
    Frames(Vec<CanFrame>),
    /// A completed GNSS epoch (`t` = receive time of its last sentence).
    Gnss(Event),
}

/// Frames of one or more solutions for the transmit task; `t_in` = kernel timestamp of the
/// frame that triggered them (for the loop latency histogram), None for heartbeats/GNSS.
#[derive(Debug)]
pub struct OutBatch {
    pub frames: Vec<CanFrame>,
    pub t_in: Option<f64>,
}

/// Totals of one run, returned at shutdown.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunSummary {
    pub frames_in: u64,
    pub solutions: u64,
    /// Output frames written to the CAN socket (the sum of `canav_can_tx_frames_total`).
    pub frames_out: u64,
    /// Output frames encoded for the bus but not written: the output queue was full
    /// (`canav_channel_dropped_total{channel="output"}`) or the transmitter dropped them
    /// (`canav_can_tx_errors_total`: interface down, write error, ...). 0 with `[output]
    /// enabled = false`, where nothing is meant to be sent.
    pub frames_not_sent: u64,
    pub state_saves: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("cannot bind the metrics endpoint {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("a service task failed: {0}")]
    Task(String),
    #[error("inputs: {0}")]
    Input(String),
    #[error(transparent)]
    Output(#[from] output::OutputError),
    #[error("cannot create the CAN output log {path}: {source}")]
    OutputLog {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
}

/// Wall clock as unix seconds (CLOCK_REALTIME, the clock of SO_TIMESTAMPNS).
pub fn now_unix() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// The synchronous parts the service drives.
pub struct Parts<N, D, P> {
    pub nav: N,
    pub decoder: D,
    /// NMEA parser for `[gnss]`; ignored when the config has no `[gnss]`.
    pub parser: P,
    /// The CAN output encoder (also the status tracker behind the mode/outage/health gauges);
    /// frames are only transmitted when `[output] enabled`.
    pub canout: Option<CanOutput>,
}

/// A started service.
pub struct Running {
    /// Where /metrics is served (the real port when the config asked for port 0).
    pub http_addr: SocketAddr,
    /// Where the client outputs listen.
    pub outputs: output::Bound,
    pub metrics: metrics::Metrics,
    shutdown: watch::Sender<bool>,
    join: JoinHandle<Result<RunSummary, ServiceError>>,
}

impl Running {
    /// Asks every task to stop (idempotent).
    pub fn shutdown(&self) {
        let _ = self.shutdown.send(true);
    }

    /// Waits for the service to finish (after [`Running::shutdown`] or a signal).
    pub async fn wait(self) -> Result<RunSummary, ServiceError> {
        self.join
            .await
            .map_err(|e| ServiceError::Task(e.to_string()))?
    }
}

/// Per `[[can]]` entry, the ids its receive socket asks the kernel for (None: every frame).
fn kernel_filters<D: FrameDecoder>(
    cfg: &ServiceConfig,
    decoder: &D,
) -> Vec<Option<Vec<(u32, bool)>>> {
    cfg.can
        .iter()
        .map(|c| {
            c.kernel_filter
                .then(|| decoder.routed_ids(c.bus_name()))
                .flatten()
        })
        .collect()
}

/// Starts every task; returns once the HTTP endpoint is bound.
pub async fn start<N, D, P>(
    cfg: &ServiceConfig,
    parts: Parts<N, D, P>,
) -> Result<Running, ServiceError>
where
    N: NavEngine,
    D: FrameDecoder,
    P: LineParser,
{
    let (metrics, registry) = metrics::Metrics::new();
    let registry = Arc::new(registry);
    // Listen-only: nothing goes onto a bus (a candump-file output is no bus and stays).
    let output_on = cfg.output.enabled
        && (cfg.output.log.is_some() || !cfg.output.listen_only)
        && parts.canout.is_some();
    let ready = Arc::new(http::Readiness::new(cfg.can.len(), output_on));
    let (shutdown_tx, shutdown_rx) = watch::channel(false);

    let listener = http::bind(cfg.metrics.bind)
        .await
        .map_err(|source| ServiceError::Bind {
            addr: cfg.metrics.bind,
            source,
        })?;
    let http_addr = listener.local_addr().map_err(|source| ServiceError::Bind {
        addr: cfg.metrics.bind,
        source,
    })?;
    tracing::info!(%http_addr, "serving /metrics, /healthz, /readyz");

    let feed = output::Feed::new();
    let (outputs, output_tasks) = output::spawn(
        &output::Outputs {
            gpsd: cfg.gpsd.clone(),
            nmea_out: cfg.nmea_out.clone(),
            mqtt: cfg.mqtt.clone(),
        },
        &feed,
        &metrics,
        shutdown_rx.clone(),
    )
    .await?;

    let (out_tx, tx_join) = if output_on {
        let (tx, join) = can_sink::spawn(cfg, metrics.clone(), ready.clone())?;
        (Some(tx), Some(join))
    } else {
        (None, None)
    };

    let source::Started {
        clock,
        rx: in_rx,
        tasks: sources,
    } = source::start(
        cfg,
        parts.parser,
        &kernel_filters(cfg, &parts.decoder),
        &metrics,
        &ready,
        &shutdown_rx,
    )?;

    let mut nav = nav_task::NavLoop::new(
        parts.nav,
        parts.decoder,
        // Kept even when output is disabled: it also tracks staleness for the status gauges.
        parts.canout,
        metrics.clone(),
        ready.clone(),
        state_saver::StateSaver::new(
            state::StateStore::new(&cfg.state.dir),
            NAV_STATE,
            metrics.clone(),
        ),
        Duration::from_secs_f64(cfg.state.save_interval_s),
        out_tx,
        cfg.gnss.is_some(),
        clock,
        feed,
    );
    nav.restore_state();
    let nav_join = tokio::spawn(nav.run(in_rx, shutdown_rx.clone()));

    let mut http_shutdown = shutdown_rx.clone();
    let http_join = tokio::spawn(http::serve(listener, registry, ready, async move {
        let _ = http_shutdown.wait_for(|v| *v).await;
    }));

    let join = tokio::spawn(async move {
        let mut summary = nav_join
            .await
            .map_err(|e| ServiceError::Task(format!("navigator: {e}")))?;
        for s in sources.into_iter().chain(output_tasks) {
            let _ = s.await;
        }
        if let Some(t) = tx_join {
            let tx = t
                .await
                .map_err(|e| ServiceError::Task(format!("transmit: {e}")))?;
            summary.frames_out = tx.sent;
            summary.frames_not_sent += tx.dropped;
        }
        match http_join.await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!(error = %e, "metrics endpoint ended with an error"),
            Err(e) => return Err(ServiceError::Task(format!("http: {e}"))),
        }
        Ok(summary)
    });
    Ok(Running {
        http_addr,
        outputs,
        metrics,
        shutdown: shutdown_tx,
        join,
    })
}

/// Resolves on the first SIGINT or SIGTERM.
pub async fn termination_signal() {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = match signal(SignalKind::terminate()) {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!(error = %e, "cannot install a SIGTERM handler; only Ctrl-C stops the service");
            let _ = tokio::signal::ctrl_c().await;
            return;
        }
    };
    tokio::select! {
        _ = term.recv() => tracing::info!("SIGTERM: shutting down"),
        r = tokio::signal::ctrl_c() => {
            if r.is_ok() {
                tracing::info!("SIGINT: shutting down");
            }
        }
    }
}
