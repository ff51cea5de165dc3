//! Receive batching: what a CAN receive task takes from its socket per wake-up, and how it
//! reaches the navigator's queue.
//!
//! Owns the drain after a wake-up and the one-send-per-batch hand-over. A receive task that
//! woke for one frame does not go back to the runtime after it: it takes every frame the kernel
//! queue already holds ([`drain_ready`], at most [`RX_BATCH_MAX`]) and sends them as one
//! [`Input::Frames`] ([`RxBatch`]). At the radar's bursts (32 track frames at once) and on a
//! busy bus that turns one epoll round, one channel send and one cross-thread wake of the
//! navigator task per frame into one per burst; under the VM's emulation those were most of
//! canav's CPU per frame (docs/performance.md, section (d)).
//!
//! The drain polls the socket's read future once with a no-op waker ([`poll_now`]): tokio's
//! `AsyncFd` read resolves at once while the kernel queue holds a frame, and when the queue is
//! empty it gets EAGAIN, clears the socket's readiness and is pending, so the next `.await`
//! really waits. This needs no `unsafe` (the crate forbids it) and no second path around
//! socketcan's receive (timestamps, error frames stay as they are). Frames keep their kernel
//! order; a batch is sent before the next read is awaited.
//!
//! No silent loss: a frame handed to [`RxBatch::push`] is either delivered in its batch or, when
//! the queue is full (the navigator lags), counted in `canav_channel_dropped_total{channel=
//! "input"}` and `Readiness::input_drops` (the INPUT_DROPS health flag) with all the frames of
//! its batch. The queue bounds items, not frames: at most `[channels] input_capacity` batches of
//! at most [`RX_BATCH_MAX`] frames, and each batch is allocated at its own length.

use std::future::Future;
use std::io;
use std::pin::pin;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::task::{Context, Poll, Waker};

use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::histogram::Histogram;
use tokio::sync::mpsc::{self, error::TrySendError};

use super::http::Readiness;
use super::Input;
use crate::bus::CanFrame;

/// Most reads one receive task does per wake-up before it hands over its batch and yields. It
/// bounds a batch (memory per queue item, and how long the other bus's task and the navigator
/// wait behind this one) and is above the bursts seen on the real drive (the radar's 32 tracks).
pub const RX_BATCH_MAX: usize = 64;

/// Polls `f` once without waiting: `Some(output)` when it is ready now. A pending future is
/// dropped here, so the no-op waker it saw is never needed: the next `.await` on the same
/// source registers the task's own waker.
pub fn poll_now<F: Future>(f: F) -> Option<F::Output> {
    let mut f = pin!(f);
    match f.as_mut().poll(&mut Context::from_waker(Waker::noop())) {
        Poll::Ready(v) => Some(v),
        Poll::Pending => None,
    }
}

/// One wake-up's reads: `first` (what the awaited read returned), then whatever `read()` has
/// ready without waiting, until it is pending, fails, or `max` reads were done. Every item goes
/// to `take` in order. EINTR / EAGAIN results are skipped; any other error ends the drain and
/// is returned (the caller reopens after handing over what was taken).
pub fn drain_ready<T, Fut>(
    first: io::Result<T>,
    mut read: impl FnMut() -> Fut,
    max: usize,
    mut take: impl FnMut(T),
) -> Option<io::Error>
where
    Fut: Future<Output = io::Result<T>>,
{
    let mut next = Some(first);
    let mut reads = 0;
    while let Some(r) = next.take() {
        reads += 1;
        match r {
            Ok(item) => take(item),
            Err(e)
                if e.kind() == io::ErrorKind::Interrupted
                    || e.kind() == io::ErrorKind::WouldBlock => {}
            Err(e) => return Some(e),
        }
        if reads < max {
            next = poll_now(read());
        }
    }
    None
}

/// The frames of one wake-up on their way to the navigator's queue (see the module text).
pub struct RxBatch {
    frames: Vec<CanFrame>,
    tx: mpsc::Sender<Input>,
    dropped: Counter,
    ready: Arc<Readiness>,
    sizes: Histogram,
}

impl RxBatch {
    /// `dropped`: this source's `channel_dropped{channel="input"}` counter; `sizes`: the
    /// frames-per-send histogram (`canav_can_rx_batch_frames`).
    pub fn new(
        tx: mpsc::Sender<Input>,
        dropped: Counter,
        ready: Arc<Readiness>,
        sizes: Histogram,
    ) -> Self {
        Self {
            frames: Vec::with_capacity(RX_BATCH_MAX),
            tx,
            dropped,
            ready,
            sizes,
        }
    }

    pub fn push(&mut self, f: CanFrame) {
        self.frames.push(f);
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Hands the collected frames to the queue as one item (nothing when empty). Returns the
    /// frames dropped because the queue was full or closed: 0, or all of this batch.
    pub fn send(&mut self) -> u64 {
        if self.frames.is_empty() {
            return 0;
        }
        self.sizes.observe(self.frames.len() as f64);
        // Collected into the reused buffer, sent at exact length: a queued batch holds no slack.
        let frames: Vec<CanFrame> = self.frames.drain(..).collect();
        match self.tx.try_send(Input::Frames(frames)) {
            Ok(()) => 0,
            Err(TrySendError::Full(item) | TrySendError::Closed(item)) => {
                let n = match item {
                    Input::Frames(f) => f.len() as u64,
                    _ => 1,
                };
                self.dropped.inc_by(n);
                self.ready.input_drops.fetch_add(n, Ordering::Relaxed);
                n
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::FrameKind;
    use std::cell::RefCell;
    use std::collections::VecDeque;

    fn frame(k: u32, bus: &Arc<str>) -> CanFrame {
        let b = k.to_le_bytes();
        CanFrame::new(
            f64::from(k),
            bus.clone(),
            0x100,
            false,
            FrameKind::Classic,
            &b,
        )
        .unwrap()
    }

    /// A kernel receive queue stand-in: its read is ready while it holds items and pending
    /// when it is empty, as the socket's read future is.
    struct Queue(RefCell<VecDeque<io::Result<u32>>>);

    impl Queue {
        fn new(items: impl IntoIterator<Item = io::Result<u32>>) -> Self {
            Queue(RefCell::new(items.into_iter().collect()))
        }
        fn read(&self) -> impl Future<Output = io::Result<u32>> + '_ {
            std::future::poll_fn(|_| match self.0.borrow_mut().pop_front() {
                Some(r) => Poll::Ready(r),
                None => Poll::Pending,
            })
        }
    }

    /// Wake-ups until the queue is empty; each returns the items taken.
    fn wakeups(q: &Queue, max: usize) -> Vec<Vec<u32>> {
        let mut out = Vec::new();
        while let Some(first) = poll_now(q.read()) {
            let mut got = Vec::new();
            let end = drain_ready(first, || q.read(), max, |k| got.push(k));
            assert!(end.is_none());
            out.push(got);
        }
        out
    }

    #[test]
    fn drain_takes_what_is_ready_in_order_and_splits_at_the_bound() {
        let q = Queue::new((0..150).map(Ok));
        let got = wakeups(&q, RX_BATCH_MAX);
        let sizes: Vec<usize> = got.iter().map(Vec::len).collect();
        assert_eq!(sizes, vec![64, 64, 22]);
        assert_eq!(got.concat(), (0..150).collect::<Vec<_>>());
        // Nothing else ready: the awaited read alone.
        assert_eq!(wakeups(&Queue::new([Ok(7)]), RX_BATCH_MAX), vec![vec![7]]);
    }

    #[test]
    fn drain_stops_at_a_fault_and_keeps_what_came_before() {
        let q = Queue::new([
            Ok(1),
            Err(io::Error::from(io::ErrorKind::Interrupted)),
            Ok(2),
            Err(io::Error::from_raw_os_error(19)), // ENODEV: the interface was deleted
            Ok(3),
        ]);
        let mut got = Vec::new();
        let end = drain_ready(Ok(0), || q.read(), RX_BATCH_MAX, |k| got.push(k));
        assert_eq!(got, vec![0, 1, 2]);
        assert_eq!(end.and_then(|e| e.raw_os_error()), Some(19));
        // What follows the fault stays queued for the reader of the reopened socket.
        assert_eq!(poll_now(q.read()).map(|r| r.unwrap()), Some(3));
    }

    #[test]
    fn batches_arrive_whole_and_in_order_and_a_full_queue_counts_every_frame() {
        let bus: Arc<str> = Arc::from("can0");
        let (tx, mut rx) = mpsc::channel(1);
        let ready = Arc::new(Readiness::new(1, false));
        let dropped = Counter::default();
        let sizes = Histogram::new([1.0, 64.0]);
        let mut b = RxBatch::new(tx, dropped.clone(), ready.clone(), sizes);
        assert_eq!(b.send(), 0, "an empty batch is not sent");
        for k in 0..3 {
            b.push(frame(k, &bus));
        }
        assert_eq!(b.send(), 0);
        assert!(b.is_empty());
        // The queue (capacity 1) is full: this batch is dropped, every frame of it counted.
        for k in 3..8 {
            b.push(frame(k, &bus));
        }
        assert_eq!(b.send(), 5);
        assert_eq!(dropped.get(), 5);
        assert_eq!(ready.input_drops.load(Ordering::Relaxed), 5);
        let Some(Input::Frames(first)) = rx.try_recv().ok() else {
            panic!("expected the first batch");
        };
        let ts: Vec<f64> = first.iter().map(|f| f.t).collect();
        assert_eq!(ts, vec![0.0, 1.0, 2.0]);
        assert_eq!(first[2].data(), &2u32.to_le_bytes());
        // Room again: the next batch goes through; delivered + dropped = pushed.
        b.push(frame(8, &bus));
        assert_eq!(b.send(), 0);
        let Some(Input::Frames(next)) = rx.try_recv().ok() else {
            panic!("expected the next batch");
        };
        assert_eq!(next.len(), 1);
        assert_eq!(first.len() + next.len() + dropped.get() as usize, 9);
        // The navigator gone (shutdown): frames are counted, not lost silently.
        drop(rx);
        b.push(frame(9, &bus));
        assert_eq!(b.send(), 1);
        assert_eq!(dropped.get(), 6);
    }
}
