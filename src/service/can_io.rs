//! SocketCAN tasks: one receive task per input interface and the transmit task.
//! A receive task hands its frames over in batches, one per wake-up ([`super::rx_batch`]).
//!
//! Owns sockets, kernel receive timestamps, error-frame accounting and the reopen loop. A
//! receive task never ends on a fault: when the interface goes down (ENETDOWN), disappears
//! (ENODEV: `ip link del`) or cannot be opened, it marks the bus down and reopens by name with
//! exponential backoff, so a recreated interface (new ifindex) is picked up again.
//!
//! Kernel filter: given the ids the profile reads on the bus, the socket gets a CAN_RAW_FILTER
//! of exactly those (error frames still pass). On a busy bus most frames are ids nobody reads;
//! dropped in the kernel's receive hash they cost no wake-up, copy or decode here. The kernel
//! takes at most CAN_RAW_FILTER_MAX (512) entries; a longer list falls back to every frame.
//!
//! Timestamps: SO_TIMESTAMPNS (socketcan's `set_recv_timestamp`) gives the time the frame
//! entered the socket layer, on CLOCK_REALTIME, which is the time base of the whole live
//! pipeline (GNSS lines are stamped on the same clock). A frame that arrives without the
//! control message is stamped with the user-space receive time and counted in
//! `canav_can_rx_timestamp_fallback_total`.
//!
//! A kernel without SocketCAN at all (socket(PF_CAN) fails with EAFNOSUPPORT) is reported once
//! per process with what to do about it, instead of one "cannot open" line per interface; the
//! tasks keep retrying quietly, so loading the modules later still brings the buses up.

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use socketcan::tokio::{CanFdSocket, CanSocket};
use socketcan::{
    CanAnyFrame, CanTimestamps, EmbeddedFrame, ExtendedId, Frame, Id, Socket, SocketOptions,
    StandardId,
};
use tokio::sync::{mpsc, watch};

use super::http::Readiness;
use super::metrics::{BusClassLabel, BusReasonLabel, Metrics};
use super::rx_batch::{self, RxBatch, RX_BATCH_MAX};
use super::{Input, OutBatch};
use crate::bus::{CanFrame, FrameKind};

/// Exponential reopen delay.
#[derive(Debug, Clone)]
pub struct Backoff {
    min: Duration,
    max: Duration,
    next: Duration,
}

impl Backoff {
    pub fn new(min_s: f64, max_s: f64) -> Self {
        let min = Duration::from_secs_f64(min_s);
        Self {
            min,
            max: Duration::from_secs_f64(max_s),
            next: min,
        }
    }

    /// The delay to wait now; doubles the following one up to `max`.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(self.max);
        d
    }

    pub fn reset(&mut self) {
        self.next = self.min;
    }
}

/// Error classes of a SocketCAN error frame (linux/can/error.h, bits of can_id).
pub fn error_classes(bits: u32) -> impl Iterator<Item = &'static str> {
    const CLASSES: [(u32, &str); 10] = [
        (0x001, "tx_timeout"),
        (0x002, "lost_arbitration"),
        (0x004, "controller"),
        (0x008, "protocol"),
        (0x010, "transceiver"),
        (0x020, "no_ack"),
        (0x040, "bus_off"),
        (0x080, "bus_error"),
        (0x100, "restarted"),
        (0x200, "counters"),
    ];
    CLASSES
        .into_iter()
        .filter(move |(b, _)| bits & b != 0)
        .map(|(_, n)| n)
}

/// Whether the interface exists and is administratively up (IFF_UP in sysfs flags).
pub fn iface_up(iface: &str) -> io::Result<bool> {
    let flags = std::fs::read_to_string(format!("/sys/class/net/{iface}/flags"))?;
    let v = u32::from_str_radix(flags.trim().trim_start_matches("0x"), 16)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))?;
    Ok(v & 0x1 != 0)
}

/// The interface's current ifindex (changes when it is deleted and recreated).
pub fn iface_index(iface: &str) -> io::Result<u32> {
    let s = std::fs::read_to_string(format!("/sys/class/net/{iface}/ifindex"))?;
    s.trim()
        .parse()
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))
}

/// Still the same interface, and up? A socket stays bound to the ifindex it was opened on, and
/// whether epoll wakes a reader for the socket error of a deleted device depends on the
/// kernel, so the receive loop also polls this and reopens when it turns false.
fn same_and_up(iface: &str, ifindex: u32) -> bool {
    iface_index(iface).ok() == Some(ifindex) && iface_up(iface).unwrap_or(false)
}

/// EAFNOSUPPORT on Linux (asm-generic/errno.h): the kernel has no such address family.
const EAFNOSUPPORT: i32 = 97;

/// Why this kernel cannot do SocketCAN at all, or None when it can (or cannot tell). Probes
/// with a raw CAN socket bound to "any interface": it fails with EAFNOSUPPORT exactly when CAN
/// is neither built in nor loadable as a module (the kernel autoloads can.ko on socket()).
pub fn kernel_without_can() -> Option<String> {
    match socketcan::CanSocket::open_iface(0) {
        Err(e) if e.raw_os_error() == Some(EAFNOSUPPORT) => {
            Some(format!("socket(PF_CAN) fails: {e}"))
        }
        _ => None,
    }
}

/// The message for a kernel without CAN (see [`report_kernel_without_can`]).
pub fn kernel_without_can_message(reason: &str) -> String {
    format!(
        "this kernel has no SocketCAN support ({reason}), so no CAN interface can be opened. \
         On a car: use a kernel with CAN and your adapter's driver, then bring the interfaces \
         up with deploy/can-setup.sh (`deploy/can-setup.sh can can0 can1`, or \
         `deploy/can-setup.sh vcan` for virtual buses). Without CAN: replay a candump log \
         with `[[can]] log = \"FILE\"` in canav.toml (log-input mode), or use `canav replay`. \
         canav keeps running and retries the interfaces quietly."
    )
}

/// Logs "this kernel has no CAN" once per process, whichever task notices first. Returns true
/// when the kernel has no CAN, so the caller skips its own per-interface warning.
fn report_kernel_without_can() -> bool {
    static REPORTED: AtomicBool = AtomicBool::new(false);
    let Some(reason) = kernel_without_can() else {
        return false;
    };
    if !REPORTED.swap(true, Ordering::Relaxed) {
        tracing::error!("{}", kernel_without_can_message(&reason));
    }
    true
}

/// How often a receive task re-checks its interface (see [`same_and_up`]).
const LINK_CHECK: Duration = Duration::from_millis(250);

fn to_unix(t: SystemTime) -> f64 {
    t.duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

enum RxSocket {
    Classic(CanSocket),
    Fd(CanFdSocket),
}

/// linux/can/raw.h: the most filters one socket takes.
const CAN_RAW_FILTER_MAX: usize = 512;

/// Exact-match filters for `ids` (the RTR bit in the mask: remote frames carry no data to
/// decode), or None when there are none or too many for the kernel.
fn exact_filters(ids: &[(u32, bool)]) -> Option<Vec<socketcan::CanFilter>> {
    if ids.is_empty() || ids.len() > CAN_RAW_FILTER_MAX {
        return None;
    }
    let eff = libc::CAN_EFF_FLAG;
    let rtr = libc::CAN_RTR_FLAG;
    Some(
        ids.iter()
            .map(|&(id, ext)| {
                if ext {
                    socketcan::CanFilter::new(
                        (id & libc::CAN_EFF_MASK) | eff,
                        libc::CAN_EFF_MASK | eff | rtr,
                    )
                } else {
                    socketcan::CanFilter::new(
                        id & libc::CAN_SFF_MASK,
                        libc::CAN_SFF_MASK | eff | rtr,
                    )
                }
            })
            .collect(),
    )
}

/// Sets the receive queue limit to `bytes` (as getsockopt reports it: the kernel doubles what
/// setsockopt asks for, to cover its bookkeeping) and returns the limit obtained. SO_RCVBUFFORCE
/// may exceed net.core.rmem_max but needs CAP_NET_ADMIN; without it SO_RCVBUF is capped there.
fn set_rx_buffer(s: &impl SocketOptions, bytes: usize) -> io::Result<usize> {
    let half = i32::try_from(bytes / 2).unwrap_or(i32::MAX);
    if s.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, half)
        .is_err()
    {
        s.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF, half)?;
    }
    let got = s.get_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF)?;
    Ok(usize::try_from(got).unwrap_or(0))
}

impl RxSocket {
    /// Opens and configures the socket; also returns its receive queue limit in bytes.
    fn open(
        iface: &str,
        fd: bool,
        filters: Option<&[socketcan::CanFilter]>,
        rx_buffer_bytes: usize,
    ) -> io::Result<(Self, usize)> {
        if !iface_up(iface)? {
            return Err(io::Error::new(
                io::ErrorKind::NotConnected,
                format!("{iface} is down"),
            ));
        }
        let s = if fd {
            RxSocket::Fd(CanFdSocket::open(iface)?)
        } else {
            RxSocket::Classic(CanSocket::open(iface)?)
        };
        match &s {
            RxSocket::Classic(x) => {
                x.set_recv_timestamp(true)?;
                x.set_error_filter_accept_all()?;
                if let Some(f) = filters {
                    x.set_filters(f)?;
                }
            }
            RxSocket::Fd(x) => {
                x.set_recv_timestamp(true)?;
                x.set_error_filter_accept_all()?;
                if let Some(f) = filters {
                    x.set_filters(f)?;
                }
            }
        }
        let rcvbuf = match &s {
            RxSocket::Classic(x) => set_rx_buffer(x, rx_buffer_bytes)?,
            RxSocket::Fd(x) => set_rx_buffer(x, rx_buffer_bytes)?,
        };
        Ok((s, rcvbuf))
    }

    async fn read(&self) -> io::Result<(CanAnyFrame, CanTimestamps)> {
        match self {
            RxSocket::Classic(s) => s
                .read_frame_with_timestamps()
                .await
                .map(|(f, t)| (CanAnyFrame::from(f), t)),
            RxSocket::Fd(s) => s.read_frame_with_timestamps().await,
        }
    }
}

/// Converts a received frame; `Err(bits)` for an error frame.
pub fn convert(frame: &CanAnyFrame, t: f64, bus: &Arc<str>) -> Result<Option<CanFrame>, u32> {
    match frame {
        CanAnyFrame::Normal(f) => Ok(CanFrame::new(
            t,
            bus.clone(),
            f.raw_id(),
            f.is_extended(),
            FrameKind::Classic,
            f.data(),
        )),
        CanAnyFrame::Remote(f) => Ok(CanFrame::remote(
            t,
            bus.clone(),
            f.raw_id(),
            f.is_extended(),
            f.dlc().min(8) as u8,
        )),
        CanAnyFrame::Fd(f) => Ok(CanFrame::new(
            t,
            bus.clone(),
            f.raw_id(),
            f.is_extended(),
            FrameKind::Fd {
                brs: f.is_brs(),
                esi: f.is_esi(),
            },
            f.data(),
        )),
        CanAnyFrame::Error(e) => Err(e.error_bits()),
    }
}

/// How a receive socket is opened.
#[derive(Debug, Clone, Default)]
pub struct RxOptions {
    /// CAN FD mode.
    pub fd: bool,
    /// The ids to ask the kernel for (None: every frame).
    pub filter: Option<Vec<(u32, bool)>>,
    /// Receive queue limit, bytes (`[[can]] rx_buffer_bytes`).
    pub rx_buffer_bytes: usize,
}

/// Receive task of one interface. `bus` is the name frames carry (profile bus name).
#[allow(clippy::too_many_arguments)]
pub async fn rx_task(
    index: usize,
    iface: String,
    bus: Arc<str>,
    opts: RxOptions,
    tx: mpsc::Sender<Input>,
    metrics: Metrics,
    ready: Arc<Readiness>,
    mut backoff: Backoff,
    mut shutdown: watch::Receiver<bool>,
) {
    let label = Metrics::bus(&bus);
    let received = metrics.can_frames_received.get_or_create(&label).clone();
    let fallback = metrics
        .can_rx_timestamp_fallback
        .get_or_create(&label)
        .clone();
    let up = metrics.can_bus_up.get_or_create(&label).clone();
    let reopens = metrics.can_reopens.get_or_create(&label).clone();
    let bus_off = metrics.can_bus_off.get_or_create(&label).clone();
    let mut batch = RxBatch::new(
        tx,
        metrics.drop_counter("input", &bus),
        ready.clone(),
        metrics.can_rx_batch_frames.clone(),
    );
    let error_frame = |bits: u32| {
        for class in error_classes(bits) {
            metrics
                .can_error_frames
                .get_or_create(&BusClassLabel {
                    bus: bus.to_string(),
                    class: class.into(),
                })
                .inc();
            if class == "bus_off" {
                bus_off.inc();
                tracing::warn!(%iface, "CAN bus-off reported by the controller");
            }
        }
    };
    let rx_buffer = metrics.can_rx_buffer_bytes.get_or_create(&label).clone();
    let fd = opts.fd;
    let filters = opts.filter.as_deref().and_then(exact_filters);
    metrics
        .can_rx_filter_ids
        .get_or_create(&label)
        .set(filters.as_ref().map_or(0, |f| f.len() as i64));
    let set_up = |v: bool| {
        up.set(i64::from(v));
        if let Some(flag) = ready.inputs.get(index) {
            flag.store(v, Ordering::Relaxed);
        }
    };
    set_up(false);
    let mut last_err: Option<String> = None;
    let mut first = true;
    while !*shutdown.borrow() {
        if !first {
            reopens.inc();
        }
        first = false;
        match iface_index(&iface).and_then(|ix| {
            RxSocket::open(&iface, fd, filters.as_deref(), opts.rx_buffer_bytes).map(|s| (ix, s))
        }) {
            Ok((ifindex, (sock, rcvbuf))) => {
                tracing::info!(%iface, bus = %bus, fd, rcvbuf, "CAN interface open");
                rx_buffer.set(i64::try_from(rcvbuf).unwrap_or(i64::MAX));
                if rcvbuf < opts.rx_buffer_bytes {
                    tracing::warn!(%iface, asked = opts.rx_buffer_bytes, got = rcvbuf,
                        "smaller CAN receive queue than configured (no CAP_NET_ADMIN: raise net.core.rmem_max)");
                }
                last_err = None;
                set_up(true);
                backoff.reset();
                let mut check = tokio::time::interval(LINK_CHECK);
                loop {
                    let first = tokio::select! {
                        _ = shutdown.changed() => break,
                        _ = check.tick() => {
                            if same_and_up(&iface, ifindex) {
                                continue;
                            }
                            tracing::warn!(%iface, "CAN interface went down or was replaced; reopening");
                            break;
                        }
                        r = sock.read() => r,
                    };
                    // Woken for one frame: take what else the kernel queue holds, hand it over
                    // as one batch (service::rx_batch).
                    let fault = rx_batch::drain_ready(
                        first,
                        || sock.read(),
                        RX_BATCH_MAX,
                        |(frame, ts)| {
                            let t = match ts.socket {
                                Some(st) => to_unix(st),
                                None => {
                                    fallback.inc();
                                    super::now_unix()
                                }
                            };
                            match convert(&frame, t, &bus) {
                                Ok(Some(f)) => {
                                    received.inc();
                                    batch.push(f);
                                }
                                Ok(None) => {}
                                Err(bits) => error_frame(bits),
                            }
                        },
                    );
                    batch.send();
                    if let Some(e) = fault {
                        tracing::warn!(%iface, error = %e, "CAN receive failed; reopening");
                        break;
                    }
                }
                set_up(false);
            }
            Err(e) => {
                // Log a failure once per distinct error, not at every retry.
                let msg = e.to_string();
                if last_err.as_deref() != Some(&msg) {
                    if !report_kernel_without_can() {
                        tracing::warn!(%iface, error = %msg, "cannot open CAN interface; retrying with backoff");
                    }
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

fn to_socketcan(f: &CanFrame) -> Option<socketcan::CanFrame> {
    let id: Id = if f.extended {
        ExtendedId::new(f.id)?.into()
    } else {
        StandardId::new(f.id as u16)?.into()
    };
    match f.kind {
        FrameKind::Classic => socketcan::CanFrame::new(id, f.data()),
        FrameKind::Remote => socketcan::CanFrame::new_remote(id, f.len()),
        FrameKind::Fd { .. } => None,
    }
}

fn open_tx(iface: &str) -> io::Result<CanSocket> {
    if !iface_up(iface)? {
        return Err(io::Error::new(
            io::ErrorKind::NotConnected,
            format!("{iface} is down"),
        ));
    }
    CanSocket::open(iface)
}

/// What the transmit task did with the frames it was handed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TxTotals {
    /// Frames written to the socket (= `canav_can_tx_frames_total`).
    pub sent: u64,
    /// Frames dropped here (= the sum of `canav_can_tx_errors_total` over its reasons):
    /// interface down, not encodable as a classic frame, queue full, write error.
    pub dropped: u64,
}

/// Transmit task: writes solution frame batches; reopens the interface on ENODEV/ENETDOWN.
/// Ends when the navigator drops its sender (after draining what is queued).
pub async fn tx_task(
    iface: String,
    mut rx: mpsc::Receiver<OutBatch>,
    metrics: Metrics,
    ready: Arc<Readiness>,
    mut backoff: Backoff,
    max_frames_per_s: f64,
) -> TxTotals {
    let mut totals = TxTotals::default();
    let mut limit = super::tx_safety::RateLimit::new(max_frames_per_s);
    let t0 = tokio::time::Instant::now();
    let label = Metrics::bus(&iface);
    let sent = metrics.can_tx_frames.get_or_create(&label).clone();
    let up = metrics.can_bus_up.get_or_create(&label).clone();
    let reopens = metrics.can_reopens.get_or_create(&label).clone();
    // Every error is counted per frame, so sent + errors = frames handed to this task.
    let err = |totals: &mut TxTotals, reason: &str, frames: u64| {
        totals.dropped += frames;
        metrics
            .can_tx_errors
            .get_or_create(&BusReasonLabel {
                bus: iface.clone(),
                reason: reason.into(),
            })
            .inc_by(frames);
    };
    let mut sock: Option<CanSocket> = None;
    let mut retry_at = tokio::time::Instant::now();
    let mut last_err: Option<String> = None;
    while let Some(batch) = rx.recv().await {
        if sock.is_none() && tokio::time::Instant::now() >= retry_at {
            match open_tx(&iface) {
                Ok(s) => {
                    tracing::info!(%iface, "CAN output interface open");
                    sock = Some(s);
                    last_err = None;
                    backoff.reset();
                }
                Err(e) => {
                    reopens.inc();
                    let msg = e.to_string();
                    if last_err.as_deref() != Some(&msg) {
                        if !report_kernel_without_can() {
                            tracing::warn!(%iface, error = %msg, "cannot open CAN output interface; frames are dropped until it returns");
                        }
                        last_err = Some(msg);
                    }
                    retry_at = tokio::time::Instant::now() + backoff.next_delay();
                }
            }
        }
        up.set(i64::from(sock.is_some()));
        ready.output_up.store(sock.is_some(), Ordering::Relaxed);
        let Some(s) = sock.as_ref() else {
            err(&mut totals, "interface_down", batch.frames.len() as u64);
            continue;
        };
        let mut failed = false;
        for (k, f) in batch.frames.iter().enumerate() {
            let Some(frame) = to_socketcan(f) else {
                err(&mut totals, "unsupported_frame", 1);
                continue;
            };
            // A refused frame drops the rest of its batch with it: a solution's frames go out
            // as CANAV_Time first, and a receiver pairs each CANAV_Position with the Time
            // before it, so a Position whose Time was dropped would carry the previous
            // epoch's time. The next solution's batch replaces what is dropped.
            if !limit.allow(t0.elapsed().as_secs_f64()) {
                // The hard ceiling: whatever the schedule asks, the bus never sees more.
                err(&mut totals, "rate_limit", (batch.frames.len() - k) as u64);
                break;
            }
            match s.write_frame(frame).await {
                Ok(()) => {
                    sent.inc();
                    totals.sent += 1;
                }
                // Queue full (no ACK on a real bus, bus-off; on vcan, slow readers).
                Err(e) if e.raw_os_error() == Some(libc_enobufs()) => {
                    err(
                        &mut totals,
                        "no_buffer_space",
                        (batch.frames.len() - k) as u64,
                    );
                    break;
                }
                Err(e) => {
                    tracing::warn!(%iface, error = %e, "CAN transmit failed; reopening");
                    // This frame and the rest of the batch are lost.
                    err(&mut totals, "io", (batch.frames.len() - k) as u64);
                    failed = true;
                    break;
                }
            }
        }
        if failed {
            sock = None;
            up.set(0);
            ready.output_up.store(false, Ordering::Relaxed);
            retry_at = tokio::time::Instant::now() + backoff.next_delay();
        } else if let Some(t_in) = batch.t_in {
            metrics
                .loop_latency_seconds
                .observe((super::now_unix() - t_in).max(0.0));
        }
    }
    totals
}

/// ENOBUFS on Linux (asm-generic/errno.h).
const fn libc_enobufs() -> i32 {
    105
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_bits_map_to_classes() {
        let v: Vec<_> = error_classes(0x040 | 0x004).collect();
        assert_eq!(v, vec!["controller", "bus_off"]);
        assert_eq!(error_classes(0).count(), 0);
        assert_eq!(error_classes(0x3FF).count(), 10);
    }

    #[test]
    fn backoff_doubles_and_caps() {
        let mut b = Backoff::new(0.1, 0.5);
        let d: Vec<f64> = (0..5).map(|_| b.next_delay().as_secs_f64()).collect();
        assert_eq!(d, vec![0.1, 0.2, 0.4, 0.5, 0.5]);
        b.reset();
        assert_eq!(b.next_delay().as_secs_f64(), 0.1);
    }

    #[test]
    fn frames_convert_both_ways() {
        let bus: Arc<str> = Arc::from("can0");
        let f = CanFrame::new(
            1.5,
            bus.clone(),
            0x18DAF110,
            true,
            FrameKind::Classic,
            &[1, 2, 3],
        )
        .unwrap();
        let sc = to_socketcan(&f).unwrap();
        let back = convert(&CanAnyFrame::from(sc), 1.5, &bus).unwrap().unwrap();
        assert_eq!(back, f);
        let f = CanFrame::new(2.0, bus.clone(), 0x7FF, false, FrameKind::Classic, &[]).unwrap();
        let back = convert(&CanAnyFrame::from(to_socketcan(&f).unwrap()), 2.0, &bus)
            .unwrap()
            .unwrap();
        assert_eq!(back, f);
    }

    #[test]
    fn missing_interface_is_an_error_not_a_panic() {
        assert!(iface_up("canav-none0").is_err());
        assert!(RxSocket::open("canav-none0", false, None, 1 << 20).is_err());
    }
}
