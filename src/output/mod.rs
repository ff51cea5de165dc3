//! Client-facing outputs: sinks on the one `Solution` stream the navigator task publishes.
//!
//! Owns the [`Feed`] (a bounded broadcast of solutions plus a watch of the gateway's health)
//! and the wiring of the sinks, one module and one task each: [`gpsd`] (gpsd JSON protocol
//! server), [`nmea_out`] (NMEA 0183 over TCP and a pty, sentences from [`nmea_codec`]),
//! [`mqtt`] (JSON to a broker) and [`candump_file`] (the CAN output frames into a candump
//! log). A sink that lags loses the oldest solutions (counted in
//! `canav_channel_dropped_total{channel="output"}`); it never slows the navigator.

pub mod candump_file;
pub mod gpsd;
pub mod mqtt;
pub mod nmea_codec;
pub mod nmea_out;

use std::net::SocketAddr;

use serde::Serialize;
use tokio::sync::{broadcast, watch};
use tokio::task::JoinHandle;

use crate::nav::{NavMode, Solution};
use crate::service::metrics::Metrics;

/// Solutions waiting for the slowest sink (at 10 Hz, 25 s).
const FEED_CAPACITY: usize = 256;

/// The gateway's state between solutions, refreshed every navigator tick.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Health {
    /// Event time of the snapshot (unix seconds; log time when replaying logs).
    pub t: f64,
    pub mode: Option<NavMode>,
    pub system: String,
    pub gnss_age_s: Option<f64>,
    pub outage_s: f64,
    /// Names of the health flags that are set (as in `canav_health_flag`).
    pub flags: Vec<&'static str>,
    pub frames_in: u64,
    pub solutions: u64,
    pub h_std_m: Option<f64>,
}

/// The publishing side, owned by the navigator task.
#[derive(Clone)]
pub struct Feed {
    solutions: broadcast::Sender<Solution>,
    health: watch::Sender<Health>,
}

impl Default for Feed {
    fn default() -> Self {
        Self::new()
    }
}

impl Feed {
    pub fn new() -> Self {
        let (solutions, _) = broadcast::channel(FEED_CAPACITY);
        let (health, _) = watch::channel(Health::default());
        Self { solutions, health }
    }

    pub fn publish(&self, s: &Solution) {
        // No receiver (no sink configured) is not an error.
        let _ = self.solutions.send(s.clone());
    }

    pub fn set_health(&self, h: Health) {
        self.health.send_replace(h);
    }

    pub fn subscribe(&self) -> broadcast::Receiver<Solution> {
        self.solutions.subscribe()
    }

    pub fn health(&self) -> watch::Receiver<Health> {
        self.health.subscribe()
    }
}

/// Receives the next solution; a lag is counted as dropped and skipped. `None` when the
/// navigator is gone.
pub async fn next_solution(
    rx: &mut broadcast::Receiver<Solution>,
    dropped: &prometheus_client::metrics::counter::Counter,
) -> Option<Solution> {
    loop {
        match rx.recv().await {
            Ok(s) => return Some(s),
            Err(broadcast::error::RecvError::Lagged(n)) => {
                dropped.inc_by(n);
            }
            Err(broadcast::error::RecvError::Closed) => return None,
        }
    }
}

/// Thins the solution stream to `rate_hz` on the solution time base: the first solution of
/// each period slot, so a 10 Hz navigator feeds a 1 Hz client exactly on whole seconds and
/// replays give the same selection as live runs. A stream (or a client) that starts in the
/// middle of a slot waits for the next one, unless its first solution is on the grid.
#[derive(Debug, Clone)]
pub struct RateGate {
    period_s: f64,
    last_slot: Option<i64>,
}

impl RateGate {
    /// `rate_hz <= 0` or not finite passes everything.
    pub fn new(rate_hz: f64) -> Self {
        let period_s = if rate_hz.is_finite() && rate_hz > 0.0 {
            1.0 / rate_hz
        } else {
            0.0
        };
        Self {
            period_s,
            last_slot: None,
        }
    }

    pub fn pass(&mut self, t: f64) -> bool {
        if !t.is_finite() {
            return false;
        }
        if self.period_s == 0.0 {
            return true;
        }
        // The 1e-6 keeps 12.3000000001 / 0.1 from landing in the previous slot.
        let x = t / self.period_s;
        let slot = (x + 1e-6).floor() as i64;
        let Some(last) = self.last_slot else {
            self.last_slot = Some(slot);
            return (x - x.round()).abs() < 1e-6;
        };
        if slot <= last {
            return false;
        }
        self.last_slot = Some(slot);
        true
    }
}

/// The client outputs of `canav.toml` (each absent = off).
#[derive(Debug, Clone, Default)]
pub struct Outputs {
    pub gpsd: Option<gpsd::GpsdConfig>,
    pub nmea_out: Option<nmea_out::NmeaOutConfig>,
    pub mqtt: Option<mqtt::MqttConfig>,
}

/// Where the started outputs listen (the real ports when the config asked for port 0).
#[derive(Debug, Clone, Default)]
pub struct Bound {
    pub gpsd: Option<SocketAddr>,
    pub nmea_tcp: Option<SocketAddr>,
}

#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("cannot bind the {what} listener {addr}: {source}")]
    Bind {
        what: &'static str,
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("[nmea_out] pty {path}: {source}")]
    Pty {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("[mqtt] {0}")]
    Mqtt(String),
}

/// Binds every configured listener (so a bad address fails at start), then spawns one task
/// per sink. The tasks end on `shutdown` or when the feed closes.
pub async fn spawn(
    cfg: &Outputs,
    feed: &Feed,
    metrics: &Metrics,
    shutdown: watch::Receiver<bool>,
) -> Result<(Bound, Vec<JoinHandle<()>>), OutputError> {
    let mut bound = Bound::default();
    let mut tasks = Vec::new();
    if let Some(g) = &cfg.gpsd {
        let (addr, task) = gpsd::start(g, feed, metrics, shutdown.clone()).await?;
        bound.gpsd = Some(addr);
        tasks.push(task);
    }
    if let Some(n) = &cfg.nmea_out {
        let (addr, mut t) = nmea_out::start(n, feed, metrics, shutdown.clone()).await?;
        bound.nmea_tcp = addr;
        tasks.append(&mut t);
    }
    if let Some(m) = &cfg.mqtt {
        tasks.push(mqtt::start(m, feed, metrics, shutdown.clone())?);
    }
    Ok((bound, tasks))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_gate_keeps_one_solution_per_slot_on_the_solution_time_base() {
        let mut g = RateGate::new(1.0);
        let ts: Vec<f64> = (0..35).map(|i| 100.0 + i as f64 * 0.1).collect();
        let kept: Vec<f64> = ts.iter().copied().filter(|t| g.pass(*t)).collect();
        assert_eq!(kept.len(), 4);
        for (k, want) in kept.iter().zip([100.0, 101.0, 102.0, 103.0]) {
            assert!((k - want).abs() < 1e-9, "{kept:?}");
        }
        // Joining mid-slot: the first kept solution is the next whole second.
        let mut g = RateGate::new(1.0);
        let kept: Vec<f64> = ts[4..].iter().copied().filter(|t| g.pass(*t)).collect();
        assert!((kept[0] - 101.0).abs() < 1e-9, "{kept:?}");
        let mut all = RateGate::new(0.0);
        assert!(ts.iter().all(|t| all.pass(*t)));
        assert!(!all.pass(f64::NAN));
        // Going back in time (a restart of a log) never passes a duplicate slot.
        let mut g = RateGate::new(10.0);
        assert!(g.pass(5.0));
        assert!(!g.pass(4.0));
        assert!(g.pass(5.1));
    }
}
