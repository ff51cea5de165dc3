//! NMEA 0183 output of the fused solution: a TCP server (one stream of sentences to every
//! client, as `gpsd -N tcp://HOST:PORT`, OpenCPN or `nc` read it) and optionally a
//! pseudo-terminal whose slave is linked at a configured path, for software that only opens
//! serial devices.
//!
//! Owns the transports only; sentences come from [`super::nmea_codec`]. One epoch's sentences
//! are formatted once and fanned out; a client (or the pty) that does not keep up loses whole
//! epochs, never parts of one, and never slows the others.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use serde::Deserialize;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpListener;
use tokio::sync::{broadcast, watch};
use tokio::task::JoinHandle;

use super::{nmea_codec, Feed, OutputError, RateGate};
use crate::service::metrics::Metrics;

const WRITE_TIMEOUT: Duration = Duration::from_secs(5);
/// Epochs buffered per client before it starts losing them.
const CLIENT_BACKLOG: usize = 64;
const MAX_CLIENTS: usize = 64;

/// `[nmea_out]` in canav.toml.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NmeaOutConfig {
    /// TCP address to serve the sentences on (10110 is the customary NMEA-over-TCP port).
    pub bind: Option<SocketAddr>,
    /// Path of a symlink to the slave side of a pty carrying the same sentences.
    pub pty: Option<PathBuf>,
    /// Epochs per second (GGA+RMC+VTG+GST each), on the solution time base.
    #[serde(default = "one")]
    pub rate_hz: f64,
}

fn one() -> f64 {
    1.0
}

impl NmeaOutConfig {
    pub fn validate(&self) -> Result<(), String> {
        if self.bind.is_none() && self.pty.is_none() {
            return Err("needs `bind` (TCP), `pty`, or both".into());
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 100.0) {
            return Err(format!("rate_hz = {} must be in (0, 100]", self.rate_hz));
        }
        Ok(())
    }
}

/// Binds the TCP listener and creates the pty, then starts the formatter and the transports.
pub async fn start(
    cfg: &NmeaOutConfig,
    feed: &Feed,
    metrics: &Metrics,
    shutdown: watch::Receiver<bool>,
) -> Result<(Option<SocketAddr>, Vec<JoinHandle<()>>), OutputError> {
    let (text_tx, _) = broadcast::channel::<Arc<str>>(CLIENT_BACKLOG);
    let mut tasks = Vec::new();
    let mut addr = None;
    if let Some(bind) = cfg.bind {
        let err = |source| OutputError::Bind {
            what: "NMEA",
            addr: bind,
            source,
        };
        let listener = TcpListener::bind(bind).await.map_err(err)?;
        let local = listener.local_addr().map_err(err)?;
        tracing::info!(addr = %local, "serving NMEA 0183 over TCP");
        addr = Some(local);
        tasks.push(tokio::spawn(tcp_accept(
            listener,
            text_tx.clone(),
            metrics.clone(),
            shutdown.clone(),
        )));
    }
    if let Some(path) = &cfg.pty {
        let pty = Pty::create(path).map_err(|source| OutputError::Pty {
            path: path.clone(),
            source,
        })?;
        tracing::info!(path = %path.display(), slave = %pty.slave_name, "serving NMEA 0183 on a pty");
        tasks.push(tokio::spawn(pty_task(
            pty,
            text_tx.subscribe(),
            metrics.clone(),
            shutdown.clone(),
        )));
    }
    tasks.push(tokio::spawn(format_task(
        feed.subscribe(),
        RateGate::new(cfg.rate_hz),
        text_tx,
        metrics.clone(),
        shutdown,
    )));
    Ok((addr, tasks))
}

async fn format_task(
    mut rx: broadcast::Receiver<crate::nav::Solution>,
    mut gate: RateGate,
    tx: broadcast::Sender<Arc<str>>,
    metrics: Metrics,
    mut shutdown: watch::Receiver<bool>,
) {
    let dropped = metrics.drop_counter("output", "nmea");
    loop {
        tokio::select! {
            _ = shutdown.changed() => break,
            s = super::next_solution(&mut rx, &dropped) => {
                let Some(s) = s else { break };
                if !gate.pass(s.t) {
                    continue;
                }
                if let Some(text) = nmea_codec::epoch_sentences(&s) {
                    let _ = tx.send(Arc::from(text));
                }
            }
        }
    }
    // Keeps `tx` (so transports stay up) until shutdown.
    let _ = shutdown.wait_for(|v| *v).await;
    drop(tx);
}

async fn tcp_accept(
    listener: TcpListener,
    tx: broadcast::Sender<Arc<str>>,
    metrics: Metrics,
    mut shutdown: watch::Receiver<bool>,
) {
    let clients = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let dropped = metrics.drop_counter("output", "nmea_tcp");
    loop {
        tokio::select! {
            _ = shutdown.changed() => break,
            r = listener.accept() => match r {
                Ok((mut sock, peer)) => {
                    use std::sync::atomic::Ordering::Relaxed;
                    if clients.load(Relaxed) >= MAX_CLIENTS {
                        tracing::warn!(%peer, "NMEA TCP: too many clients; refusing");
                        continue;
                    }
                    clients.fetch_add(1, Relaxed);
                    let _ = sock.set_nodelay(true);
                    let mut rx = tx.subscribe();
                    let c = clients.clone();
                    let dropped = dropped.clone();
                    let mut sd = shutdown.clone();
                    tokio::spawn(async move {
                        tracing::debug!(%peer, "NMEA TCP client connected");
                        loop {
                            let text = tokio::select! {
                                _ = sd.changed() => break,
                                t = rx.recv() => t,
                            };
                            match text {
                                Ok(t) => {
                                    let w = tokio::time::timeout(WRITE_TIMEOUT, sock.write_all(t.as_bytes())).await;
                                    if !matches!(w, Ok(Ok(()))) {
                                        break;
                                    }
                                }
                                Err(broadcast::error::RecvError::Lagged(n)) => {
                                    dropped.inc_by(n);
                                }
                                Err(broadcast::error::RecvError::Closed) => break,
                            }
                        }
                        c.fetch_sub(1, Relaxed);
                        tracing::debug!(%peer, "NMEA TCP client gone");
                    });
                }
                Err(e) => {
                    tracing::warn!(error = %e, "NMEA TCP: accept failed");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        }
    }
}

/// A pty pair; the slave stays open here so the device exists while canav runs, and the
/// configured path is a symlink to it (removed on drop).
struct Pty {
    master: tokio_serial::SerialStream,
    _slave: tokio_serial::SerialStream,
    slave_name: String,
    link: PathBuf,
}

impl Pty {
    fn create(link: &Path) -> std::io::Result<Pty> {
        use tokio_serial::SerialPort;
        let (master, slave) = tokio_serial::SerialStream::pair().map_err(std::io::Error::other)?;
        let slave_name = slave
            .name()
            .ok_or_else(|| std::io::Error::other("the pty slave has no name"))?;
        // Replace a stale link from an earlier run, never a regular file.
        if let Ok(m) = std::fs::symlink_metadata(link) {
            if m.file_type().is_symlink() {
                std::fs::remove_file(link)?;
            } else {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::AlreadyExists,
                    "exists and is not a symlink",
                ));
            }
        }
        std::os::unix::fs::symlink(&slave_name, link)?;
        Ok(Pty {
            master,
            _slave: slave,
            slave_name,
            link: link.to_path_buf(),
        })
    }
}

impl Drop for Pty {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.link);
    }
}

async fn pty_task(
    mut pty: Pty,
    mut rx: broadcast::Receiver<Arc<str>>,
    metrics: Metrics,
    mut shutdown: watch::Receiver<bool>,
) {
    let dropped = metrics.drop_counter("output", "nmea_pty");
    loop {
        let text = tokio::select! {
            _ = shutdown.changed() => break,
            t = rx.recv() => t,
        };
        match text {
            Ok(t) => {
                // No reader: the tty buffer fills and the write stalls; drop this epoch.
                match tokio::time::timeout(
                    Duration::from_millis(200),
                    pty.master.write_all(t.as_bytes()),
                )
                .await
                {
                    Ok(Ok(())) => {}
                    Ok(Err(e)) => {
                        tracing::warn!(error = %e, "NMEA pty write failed");
                        dropped.inc();
                    }
                    Err(_) => {
                        dropped.inc();
                    }
                }
            }
            Err(broadcast::error::RecvError::Lagged(n)) => {
                dropped.inc_by(n);
            }
            Err(broadcast::error::RecvError::Closed) => break,
        }
    }
}
