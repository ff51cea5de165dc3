//! Bus load for the live-path benchmark (included with `#[path]` by tests/vcan.rs): a paced
//! CAN generator that plays a drive's frames on several vcan interfaces at their recorded
//! times and tops every bus up with filler frames to a target rate, and a plain reader that
//! measures what a trivial program gets from the same sockets (kernel receive timestamp ->
//! user space) as the reference for canav's loop latency.
//!
//! Why a generator and not canplayer: canplayer sleeps between frames (one nanosleep and one
//! write per frame); under software emulation its timer wake-ups alone cap it far below
//! 8.9k frames/s per bus. This one wakes once per millisecond and writes every frame that is
//! due, with one sendmmsg per bus for the filler and one for the drive's frames (one write per
//! frame, the emulated system call entries capped two buses at ≈ 7.9k frames/s each). Frames
//! due in one tick go out as one burst (filler first, then the drive's frames): the triggering
//! frame of a solution then waits behind up to a tick's worth of filler, which is harsher than
//! a real bus, where frames arrive evenly spaced.
#![allow(dead_code)]

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use socketcan::{CanFrame, EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions, StandardId};

/// One frame of the drive, `t` seconds after the drive's first frame.
#[derive(Debug, Clone, Copy)]
pub struct LoadFrame {
    pub t: f64,
    pub bus: usize,
    pub id: u32,
    pub extended: bool,
    pub len: u8,
    pub data: [u8; 8],
    /// The profile reads this id (canav's kernel filter lets it through; it can trigger a
    /// solution).
    pub routed: bool,
}

/// An id the filler sends on one bus, with its payload length.
#[derive(Debug, Clone, Copy)]
pub struct FillerId {
    pub id: u32,
    pub extended: bool,
    pub len: u8,
}

/// What the generator did.
#[derive(Debug, Clone, Default)]
pub struct GenReport {
    /// Frames written per bus (drive + filler).
    pub sent: Vec<u64>,
    /// Of those, the drive's own frames.
    pub drive_sent: Vec<u64>,
    /// Of those, frames of ids the profile reads (all that canav's socket should deliver).
    pub routed_sent: Vec<u64>,
    /// Unix time right before and right after each write of a routed drive frame, in write
    /// order: the start of the end-to-end latency.
    pub routed_writes: Vec<(f64, f64)>,
    /// Writes that returned ENOBUFS and were retried.
    pub retries: u64,
    /// Wall seconds from the first to the last write.
    pub wall_s: f64,
    /// Largest lag of a drive frame behind its due time, ms.
    pub max_lag_ms: f64,
}

pub fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

fn frame(id: u32, extended: bool, data: &[u8]) -> Option<CanFrame> {
    let id: Id = if extended {
        ExtendedId::new(id)?.into()
    } else {
        StandardId::new(u16::try_from(id).ok()?)?.into()
    };
    CanFrame::new(id, data)
}

/// Writes `frames` to `sock` with as few sendmmsg calls as the kernel allows (one, unless a
/// queue is momentarily full). Under emulation the system call entry, not the kernel's work
/// per frame, is what limits a one-write-per-frame generator.
fn write_batch(
    sock: &socketcan::CanSocket,
    frames: &[CanFrame],
    retries: &mut u64,
) -> io::Result<()> {
    use socketcan::frame::AsPtr;
    use std::os::fd::AsRawFd;
    let mut done = 0;
    while done < frames.len() {
        let mut iov: Vec<libc::iovec> = frames[done..]
            .iter()
            .map(|f| libc::iovec {
                iov_base: f.as_ptr() as *mut libc::c_void,
                iov_len: f.size(),
            })
            .collect();
        let mut msgs: Vec<libc::mmsghdr> = iov
            .iter_mut()
            .map(|v| {
                // SAFETY: mmsghdr is plain old data; zeroed is its empty value.
                let mut h: libc::mmsghdr = unsafe { std::mem::zeroed() };
                h.msg_hdr.msg_iov = v;
                h.msg_hdr.msg_iovlen = 1;
                h
            })
            .collect();
        // SAFETY: every header points at one iovec of `iov`, each at a live frame of `frames`,
        // all of which outlive the call.
        let n = unsafe {
            libc::sendmmsg(
                sock.as_raw_fd(),
                msgs.as_mut_ptr(),
                msgs.len() as libc::c_uint,
                0,
            )
        };
        if n < 0 {
            let e = io::Error::last_os_error();
            // The interface queue is momentarily full: a real controller would wait for the
            // bus too.
            if e.raw_os_error() == Some(libc::ENOBUFS) || e.kind() == io::ErrorKind::Interrupted {
                *retries += 1;
                std::thread::yield_now();
                continue;
            }
            return Err(e);
        }
        done += n as usize;
    }
    Ok(())
}

/// Plays `frames` (sorted by `t`) on `ifaces` starting at unix time `start`, topping bus `b`
/// up with `filler[b]` ids so that it carries `rate_fps` frames per second in total (no filler
/// when `rate_fps` is None or `filler[b]` is empty). Returns when the last drive frame is sent.
/// Per 1 ms tick and bus, the filler that is due goes out in one batch and then the drive's
/// frames that are due in another (their write start is the end-to-end latency's start).
pub fn generate(
    ifaces: &[&str],
    frames: &[LoadFrame],
    rate_fps: Option<f64>,
    filler: &[Vec<FillerId>],
    start: f64,
) -> io::Result<GenReport> {
    let socks: Vec<socketcan::CanSocket> = ifaces
        .iter()
        .map(|i| socketcan::CanSocket::open(i))
        .collect::<io::Result<_>>()?;
    for s in &socks {
        // The generator's own copies would only cost time.
        s.set_loopback(true)?;
        s.set_recv_own_msgs(false)?;
        s.set_filter_drop_all()?;
        // Room for a tick's burst of two batches even when the reader side is slow.
        let _ = s.set_socket_option_int(libc::SOL_SOCKET, libc::SO_SNDBUFFORCE, 4 << 20);
    }
    let n = ifaces.len();
    let mut rep = GenReport {
        sent: vec![0; n],
        drive_sent: vec![0; n],
        routed_sent: vec![0; n],
        routed_writes: Vec::with_capacity(frames.iter().filter(|f| f.routed).count()),
        ..Default::default()
    };
    let mut fill_next = vec![0usize; n];
    let mut counter: u64 = 0;
    let wait = start - unix_now();
    if wait > 0.0 {
        std::thread::sleep(Duration::from_secs_f64(wait));
    }
    let t_first = unix_now();
    let mut next = 0usize;
    let tick = Duration::from_micros(1000);
    let mut k: u64 = 0;
    let mut fill_batch: Vec<CanFrame> = Vec::new();
    let mut drive_batch: Vec<Vec<CanFrame>> = vec![Vec::new(); n];
    let mut drive_routed = vec![0u64; n];
    while next < frames.len() {
        let el = unix_now() - start;
        if let Some(rate) = rate_fps {
            for b in 0..n {
                if filler.get(b).is_none_or(|f| f.is_empty()) {
                    continue;
                }
                let due = (rate * el) as u64;
                fill_batch.clear();
                while rep.sent[b] + (fill_batch.len() as u64) < due {
                    let ids = &filler[b];
                    let fid = ids[fill_next[b] % ids.len()];
                    fill_next[b] += 1;
                    counter = counter.wrapping_add(1);
                    let bytes = counter.to_le_bytes();
                    if let Some(f) = frame(fid.id, fid.extended, &bytes[..usize::from(fid.len)]) {
                        fill_batch.push(f);
                    }
                }
                write_batch(&socks[b], &fill_batch, &mut rep.retries)?;
                rep.sent[b] += fill_batch.len() as u64;
            }
        }
        while next < frames.len() && frames[next].t <= el {
            let lf = &frames[next];
            next += 1;
            let Some(f) = frame(lf.id, lf.extended, &lf.data[..usize::from(lf.len)]) else {
                continue;
            };
            rep.max_lag_ms = rep.max_lag_ms.max((el - lf.t) * 1e3);
            drive_batch[lf.bus].push(f);
            if lf.routed {
                drive_routed[lf.bus] += 1;
            }
        }
        for b in 0..n {
            if drive_batch[b].is_empty() {
                continue;
            }
            let before = unix_now();
            write_batch(&socks[b], &drive_batch[b], &mut rep.retries)?;
            let after = unix_now();
            for _ in 0..drive_routed[b] {
                rep.routed_writes.push((before, after));
            }
            rep.routed_sent[b] += drive_routed[b];
            rep.sent[b] += drive_batch[b].len() as u64;
            rep.drive_sent[b] += drive_batch[b].len() as u64;
            drive_batch[b].clear();
            drive_routed[b] = 0;
        }
        // Absolute ticks: a late wake-up is caught up at the next one, not accumulated.
        k += 1;
        let due = start + k as f64 * tick.as_secs_f64();
        let now = unix_now();
        if due > now {
            std::thread::sleep(Duration::from_secs_f64(due - now));
        } else {
            k = ((now - start) / tick.as_secs_f64()) as u64;
        }
    }
    rep.wall_s = unix_now() - t_first;
    // end_to_end_us searches by write end.
    rep.routed_writes.sort_by(|a, b| a.1.total_cmp(&b.1));
    Ok(rep)
}

/// A reader's end: 300 ms after `stop` is set (what was already queued is still read). Checked
/// on every frame, not only on a quiet socket: canav's 10 Hz status frames never let the
/// output bus go quiet for a read timeout.
#[derive(Default)]
struct Stopping(Option<std::time::Instant>);

impl Stopping {
    fn done(&mut self, stop: &AtomicBool) -> bool {
        if !stop.load(Ordering::Relaxed) {
            return false;
        }
        self.0.get_or_insert_with(std::time::Instant::now).elapsed() > Duration::from_millis(300)
    }
}

/// What the plain reader saw on one interface.
#[derive(Debug, Clone, Default)]
pub struct ReadReport {
    pub frames: u64,
    /// Kernel receive timestamp -> read() returned, µs, one per frame.
    pub latency_us: Vec<u32>,
    /// Frames per whole second since `start` (by kernel timestamp).
    pub per_second: Vec<u64>,
    /// Frames without a timestamp control message.
    pub no_timestamp: u64,
}

/// Reads `iface` until `stop` is set (see [`Stopping`]), one frame per read, as candump does. `filter`: the same exact-id kernel filter canav sets (None: every
/// frame), so that the reference does the same work per delivered frame.
pub fn read_plain(
    iface: &str,
    filter: Option<Vec<(u32, bool)>>,
    start: f64,
    stop: Arc<AtomicBool>,
) -> io::Result<ReadReport> {
    let s = socketcan::CanSocket::open(iface)?;
    s.set_recv_timestamp(true)?;
    if let Some(ids) = filter {
        let f: Vec<socketcan::CanFilter> = ids
            .iter()
            .map(|&(id, ext)| {
                if ext {
                    socketcan::CanFilter::new(
                        id | libc::CAN_EFF_FLAG,
                        libc::CAN_EFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG,
                    )
                } else {
                    socketcan::CanFilter::new(
                        id,
                        libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG,
                    )
                }
            })
            .collect();
        s.set_filters(&f)?;
    }
    s.set_read_timeout(Duration::from_millis(200))?;
    // Under emulation the reader is descheduled for long stretches; a large queue keeps it
    // from dropping what it is there to count (root may exceed rmem_max).
    let _ = s.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, 8 << 20);
    let mut rep = ReadReport::default();
    let mut stopping = Stopping::default();
    loop {
        if stopping.done(&stop) {
            return Ok(rep);
        }
        match s.read_frame_with_timestamps() {
            Ok((_, ts)) => {
                let now = unix_now();
                rep.frames += 1;
                let Some(t) = ts.socket else {
                    rep.no_timestamp += 1;
                    continue;
                };
                let t = t
                    .duration_since(UNIX_EPOCH)
                    .map(|d| d.as_secs_f64())
                    .unwrap_or(0.0);
                rep.latency_us
                    .push(((now - t) * 1e6).clamp(0.0, u32::MAX as f64) as u32);
                let sec = (t - start).max(0.0) as usize;
                if rep.per_second.len() <= sec {
                    rep.per_second.resize(sec + 1, 0);
                }
                rep.per_second[sec] += 1;
            }
            Err(e)
                if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::TimedOut => {
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
}

/// One solution as a client on the output bus saw it.
#[derive(Debug, Clone, Copy)]
pub struct SolutionSeen {
    /// The solution's epoch (CANAV_Time SolutionTime), unix s.
    pub epoch: f64,
    /// Unix time when read() of its CANAV_Position frame returned.
    pub read_at: f64,
}

/// Reads the solution frames on `iface` until `stop` is set: the client end of the
/// end-to-end latency. `time_id`/`position_id` are CANAV_Time and CANAV_Position
/// (dbc/canav.dbc); SolutionTime is the first 48 bits little-endian, 1 ms resolution.
pub fn read_solutions(
    iface: &str,
    time_id: u32,
    position_id: u32,
    stop: Arc<AtomicBool>,
) -> io::Result<Vec<SolutionSeen>> {
    let s = socketcan::CanSocket::open(iface)?;
    s.set_read_timeout(Duration::from_millis(200))?;
    let _ = s.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, 1 << 20);
    let mut out = Vec::new();
    let mut epoch: Option<f64> = None;
    let mut stopping = Stopping::default();
    loop {
        if stopping.done(&stop) {
            return Ok(out);
        }
        match s.read_frame() {
            Ok(f) => {
                let now = unix_now();
                let id = match f.id() {
                    Id::Standard(i) => u32::from(i.as_raw()),
                    Id::Extended(i) => i.as_raw(),
                };
                let d = f.data();
                if id == time_id && d.len() >= 6 {
                    let mut b = [0u8; 8];
                    b[..6].copy_from_slice(&d[..6]);
                    epoch = Some(u64::from_le_bytes(b) as f64 * 1e-3);
                } else if id == position_id {
                    if let Some(epoch) = epoch.take() {
                        out.push(SolutionSeen {
                            epoch,
                            read_at: now,
                        });
                    }
                }
            }
            Err(e)
                if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::TimedOut => {
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
}

/// End-to-end latencies, µs: for each solution, the first routed drive frame whose write had
/// returned by the epoch's time is taken as its trigger (canav emits the epoch's solution
/// on the first event at or after it; a frame whose write returned before the epoch may
/// still carry a kernel timestamp past it, so that choice is the later-or-equal candidate,
/// the latency the earlier, i.e. an upper bound) and the latency is the solution's read time
/// minus the trigger's write start. Solutions read before any such write (triggered by a
/// GNSS epoch, not a CAN frame) are counted in the second value and left out.
pub fn end_to_end_us(writes: &[(f64, f64)], seen: &[SolutionSeen]) -> (Vec<u32>, u64) {
    let mut lat = Vec::with_capacity(seen.len());
    let mut other = 0u64;
    for s in seen {
        // Epochs are exact to 1 ms in CANAV_Time; 0.5 ms of slack keeps a frame stamped at
        // the epoch itself from being skipped by the rounding.
        let i = writes.partition_point(|w| w.1 < s.epoch - 5e-4);
        match writes.get(i) {
            Some(w) if w.0 <= s.read_at => {
                lat.push(((s.read_at - w.0) * 1e6).clamp(0.0, u32::MAX as f64) as u32)
            }
            _ => other += 1,
        }
    }
    (lat, other)
}

/// The `q` quantile (0..1) of a sample, nearest rank; NaN when empty.
pub fn quantile(sorted: &[u32], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    f64::from(sorted[i])
}
