//! Where canav's own CAN frames go: the SocketCAN transmit task on `[output] iface`, or a
//! candump file (`[output] log`) when the gateway runs without a bus.
//!
//! Owns only the choice and the bounded channel between the navigator task and the sink.

use std::sync::Arc;

use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use super::http::Readiness;
use super::metrics::Metrics;
use super::{can_io, OutBatch, ServiceError};
use crate::config::ServiceConfig;
use crate::output::candump_file;

/// Opens the sink (a bad file path fails here, at start) and spawns its task.
pub fn spawn(
    cfg: &ServiceConfig,
    metrics: Metrics,
    ready: Arc<Readiness>,
) -> Result<(mpsc::Sender<OutBatch>, JoinHandle<can_io::TxTotals>), ServiceError> {
    let (tx, rx) = mpsc::channel(cfg.channels.output_capacity);
    let join = match &cfg.output.log {
        Some(path) => {
            let file = candump_file::open(path).map_err(|source| ServiceError::OutputLog {
                path: path.clone(),
                source,
            })?;
            tokio::spawn(candump_file::task(
                path.clone(),
                file,
                cfg.output.iface.clone(),
                rx,
                metrics,
                ready,
            ))
        }
        None => tokio::spawn(can_io::tx_task(
            cfg.output.iface.clone(),
            rx,
            metrics,
            ready,
            can_io::Backoff::new(cfg.faults.reopen_min_s, cfg.faults.reopen_max_s),
            cfg.output.max_frames_per_s,
        )),
    };
    Ok((tx, join))
}
