//! The serial NMEA task: reads sentences from the GNSS receiver's device (or a pty), completes
//! epochs through a [`LineParser`], and sends them to the navigator as GNSS events.
//!
//! Owns the device, line framing and the reopen loop: EOF or an I/O error (USB receiver
//! unplugged, pty master closed) marks the serial source down and reopens the same path with
//! backoff, so a re-plugged receiver is picked up. Lines longer than any NMEA sentence are cut
//! and counted as malformed by the parser, so garbage without newlines cannot grow memory.
//!
//! Epochs: a receiver sends each epoch as a burst of sentences. The parser only knows an epoch
//! is complete when the next one starts, a full GNSS period later; so after `epoch_gap` of
//! silence the task flushes the parser and the epoch is delivered right after its burst.
//!
//! Time: an epoch's event time is the receive time of its last line (minus the configured
//! receiver latency), on CLOCK_REALTIME like the CAN kernel timestamps. The fix keeps its own
//! UTC epoch in `GnssFix::t_unix`.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use tokio::io::AsyncReadExt;
use tokio::sync::{mpsc, watch};
use tokio_serial::SerialPortBuilderExt;

use super::can_io::Backoff;
use super::http::Readiness;
use super::metrics::{Metrics, SourceLabel};
use super::pipeline::LineParser;
use super::Input;
use crate::nav::{Event, Measurement};

/// Longest line kept (NMEA 0183 allows 82 characters; proprietary sentences run longer).
const MAX_LINE: usize = 512;

/// Splits a byte stream into lines, bounding the partial line.
#[derive(Debug, Default)]
pub struct LineSplitter {
    buf: Vec<u8>,
    overflow: bool,
}

impl LineSplitter {
    /// Feeds bytes, calling `f` for every complete line (without CR/LF; lossy UTF-8).
    pub fn push(&mut self, bytes: &[u8], mut f: impl FnMut(&str)) {
        for &b in bytes {
            if b == b'\n' {
                if !self.overflow {
                    let line = String::from_utf8_lossy(&self.buf);
                    let line = line.trim_end_matches('\r');
                    if !line.is_empty() {
                        f(line);
                    }
                }
                self.buf.clear();
                self.overflow = false;
            } else if self.buf.len() < MAX_LINE {
                self.buf.push(b);
            } else {
                self.overflow = true;
            }
        }
    }

    pub fn reset(&mut self) {
        self.buf.clear();
        self.overflow = false;
    }
}

#[allow(clippy::too_many_arguments)]
pub async fn serial_task<P: LineParser>(
    device: PathBuf,
    baud: u32,
    latency_s: f64,
    epoch_gap: std::time::Duration,
    mut parser: P,
    tx: mpsc::Sender<Input>,
    metrics: Metrics,
    ready: Arc<Readiness>,
    mut backoff: Backoff,
    mut shutdown: watch::Receiver<bool>,
) {
    let fixes = metrics
        .gnss_fixes
        .get_or_create(&SourceLabel {
            source: "serial".into(),
        })
        .clone();
    let dropped = metrics.drop_counter("input", "gnss");
    let set_up = |v: bool| {
        metrics.gnss_serial_up.set(i64::from(v));
        ready.serial_up.store(v, Ordering::Relaxed);
    };
    set_up(false);
    let path = device.to_string_lossy().into_owned();
    let mut last_err: Option<String> = None;
    let mut first = true;
    let mut lines = LineSplitter::default();
    let mut buf = vec![0u8; 1024];
    while !*shutdown.borrow() {
        if !first {
            metrics.gnss_reopens.inc();
        }
        first = false;
        match tokio_serial::new(&path, baud).open_native_async() {
            Ok(mut port) => {
                tracing::info!(device = %path, baud, "GNSS serial device open");
                last_err = None;
                set_up(true);
                backoff.reset();
                lines.reset();
                // Receive time of the last line of the open epoch; Some = a flush is pending.
                let mut open_epoch_t: Option<f64> = None;
                let send = |fix, t: f64| {
                    fixes.inc();
                    let ev = Event {
                        t: t - latency_s,
                        m: Measurement::gnss(fix),
                    };
                    if tx.try_send(Input::Gnss(ev)).is_err() {
                        dropped.inc();
                        ready.input_drops.fetch_add(1, Ordering::Relaxed);
                    }
                };
                loop {
                    let gap = async {
                        match open_epoch_t {
                            Some(_) => tokio::time::sleep(epoch_gap).await,
                            None => std::future::pending().await,
                        }
                    };
                    let r = tokio::select! {
                        _ = shutdown.changed() => break,
                        _ = gap => {
                            if let (Some(t), Some(fix)) = (open_epoch_t.take(), parser.flush()) {
                                send(fix, t);
                            }
                            continue;
                        }
                        r = port.read(&mut buf) => r,
                    };
                    match r {
                        Ok(0) => {
                            tracing::warn!(device = %path, "GNSS serial device closed (EOF); reopening");
                            break;
                        }
                        Ok(n) => {
                            let now = super::now_unix();
                            let prev_t = open_epoch_t;
                            lines.push(&buf[..n], |line| {
                                metrics.gnss_lines.inc();
                                // A fix closed by this line belongs to the previous burst.
                                if let Some(fix) = parser.push_line(line) {
                                    send(fix, prev_t.unwrap_or(now));
                                }
                                open_epoch_t = Some(now);
                            });
                        }
                        Err(e)
                            if e.kind() == std::io::ErrorKind::Interrupted
                                || e.kind() == std::io::ErrorKind::WouldBlock => {}
                        Err(e) => {
                            tracing::warn!(device = %path, error = %e, "GNSS serial read failed; reopening");
                            break;
                        }
                    }
                }
                set_up(false);
            }
            Err(e) => {
                let msg = e.to_string();
                if last_err.as_deref() != Some(&msg) {
                    tracing::warn!(device = %path, error = %msg, "cannot open GNSS serial device; retrying with backoff");
                    last_err = Some(msg);
                }
            }
        }
        if *shutdown.borrow() {
            break;
        }
        let delay = backoff.next_delay();
        tokio::select! {
            _ = shutdown.changed() => {}
            _ = tokio::time::sleep(delay) => {}
        }
    }
    set_up(false);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitter_handles_crlf_chunks_and_overlong_garbage() {
        let mut s = LineSplitter::default();
        let mut got = Vec::new();
        s.push(b"$GPGGA,1*00\r\n$GPR", |l| got.push(l.to_string()));
        s.push(b"MC,2*00\r\n\r\n", |l| got.push(l.to_string()));
        assert_eq!(got, vec!["$GPGGA,1*00", "$GPRMC,2*00"]);
        got.clear();
        s.push(&vec![b'x'; 10_000], |l| got.push(l.to_string()));
        s.push(b"\n$OK\n", |l| got.push(l.to_string()));
        assert_eq!(got, vec!["$OK"]);
        assert!(s.buf.capacity() <= 4 * MAX_LINE);
    }
}
