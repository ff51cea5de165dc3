//! The CAN output written to a candump `-L` log instead of a SocketCAN interface
//! (`[output] log = "FILE"`), so the gateway's CAN side can be inspected on any laptop, or fed
//! to `canplayer`/`canav dbc decode` later.
//!
//! Owns the file only: frames arrive from the navigator task in the same batches the transmit
//! task would send, stamped with their solution time (log time when replaying logs), and are
//! written with [`crate::bus::candump::write_frame`]. Each batch is flushed, so a reader that
//! follows the file sees whole frames. A write error is logged once and counted; the gateway
//! keeps running.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use tokio::sync::mpsc;

use crate::service::can_io::TxTotals;
use crate::service::http::Readiness;
use crate::service::metrics::{BusReasonLabel, Metrics};
use crate::service::OutBatch;

/// Creates (truncates) the file now, so a bad path fails at start.
pub fn open(path: &PathBuf) -> std::io::Result<std::io::BufWriter<std::fs::File>> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    Ok(std::io::BufWriter::new(std::fs::File::create(path)?))
}

/// Writes batches until the navigator drops its sender.
pub async fn task(
    path: PathBuf,
    mut file: std::io::BufWriter<std::fs::File>,
    bus: String,
    mut rx: mpsc::Receiver<OutBatch>,
    metrics: Metrics,
    ready: Arc<Readiness>,
) -> TxTotals {
    let mut totals = TxTotals::default();
    let label = Metrics::bus(&bus);
    let sent = metrics.can_tx_frames.get_or_create(&label).clone();
    let errors = metrics
        .can_tx_errors
        .get_or_create(&BusReasonLabel {
            bus: bus.clone(),
            reason: "io".into(),
        })
        .clone();
    ready.output_up.store(true, Ordering::Relaxed);
    let mut failed = false;
    while let Some(batch) = rx.recv().await {
        let mut r = Ok(());
        let mut written = 0u64;
        for f in &batch.frames {
            r = crate::bus::candump::write_frame(&mut file, f);
            if r.is_err() {
                break;
            }
            written += 1;
        }
        let r = r.and_then(|()| file.flush());
        match r {
            Ok(()) => {
                failed = false;
                sent.inc_by(written);
                totals.sent += written;
            }
            Err(e) => {
                // As the SocketCAN transmitter counts: per frame, sent + errors = frames given.
                // A failed flush may have lost any frame of the batch, so none counts as sent.
                let n = batch.frames.len() as u64;
                errors.inc_by(n);
                totals.dropped += n;
                if !failed {
                    tracing::error!(path = %path.display(), error = %e, "writing the CAN output log failed");
                }
                failed = true;
            }
        }
        ready.output_up.store(!failed, Ordering::Relaxed);
    }
    totals
}
