//! Time-ordered merge of several candump logs (one per bus, or any mix).
//!
//! Each log is streamed, never loaded whole, so hour-long drives replay in constant memory.
//! The merge is a k-way pick of the earliest pending frame; ties go to the log given first,
//! which keeps the order deterministic. Each log's timestamps pass its own
//! [`TimeGuard`] first, so one frame stamped in the future cannot hold the merge back.

use std::cell::Cell;
use std::collections::VecDeque;
use std::fs::File;
use std::io::Read;
use std::path::PathBuf;
use std::rc::Rc;

use super::time_guard::TimeGuard;
use super::{CanLogSummary, ReplayError};
use crate::aligned_reader::AlignedReader;
use crate::bus::candump::CandumpReader;
use crate::bus::CanFrame;

/// Counts bytes pulled through a reader (for the progress bar).
struct Counting<R> {
    inner: R,
    count: Rc<Cell<u64>>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.set(self.count.get() + n as u64);
        Ok(n)
    }
}

/// Largest lag behind the log's own time accepted as logger reordering, seconds.
const BACK_TOL_S: f64 = 0.25;
/// Largest forward gap accepted without confirmation, seconds. A bus stays silent this long
/// only when the logger stops; +5 s on one line must be caught (it cost 10 m).
const JUMP_S: f64 = 1.0;

struct Source {
    path: PathBuf,
    reader: CandumpReader<AlignedReader<Counting<File>>>,
    guard: TimeGuard,
    /// Frames the guard released, in log order.
    queue: VecDeque<CanFrame>,
    scratch: Vec<CanFrame>,
    done: bool,
    /// The frame this log offers the merge next, when `ready`. It is refilled in place (the
    /// reader writes a common line's fields over it, keeping the bus name) and handed out by
    /// reference: a frame moved through the reader's, the guard's and the merge's returns
    /// was copied four times, ~10 % of the merge's instructions (callgrind).
    head: CanFrame,
    ready: bool,
    count: Rc<Cell<u64>>,
}

impl Source {
    /// Puts the next frame the guard lets through in `head`; `false` when there is none.
    fn refill(&mut self) -> bool {
        loop {
            if let Some(f) = self.queue.pop_front() {
                self.head = f;
                return true;
            }
            if self.done {
                return false;
            }
            self.scratch.clear();
            if self.reader.next_frame_into(&mut self.head) {
                // Nearly every frame fits the source's time: it stays where it is, not
                // through the guard's vector and the queue (the queue is empty, so the order
                // is the same).
                if let Some(t) = self.guard.pass_time(self.head.t) {
                    self.head.t = t;
                    return true;
                }
                self.guard.push(self.head.clone(), &mut self.scratch);
            } else {
                self.guard.finish(&mut self.scratch);
                self.done = true;
            }
            self.queue.extend(self.scratch.drain(..));
        }
    }

    fn advance(&mut self) {
        self.ready = self.refill();
    }
}

/// Merges candump logs into one stream ordered by timestamp.
pub struct FrameMerger {
    sources: Vec<Source>,
    total_bytes: u64,
    /// The source whose frame [`Self::next_frame`] handed out last: it moves on at the next
    /// call, once that frame is no longer borrowed.
    taken: Option<usize>,
}

impl FrameMerger {
    pub fn open(paths: &[PathBuf]) -> Result<Self, ReplayError> {
        let mut sources = Vec::with_capacity(paths.len());
        let mut total_bytes = 0;
        for path in paths {
            let file = File::open(path).map_err(|source| ReplayError::Candump {
                path: path.clone(),
                source,
            })?;
            let meta = file.metadata().ok();
            if meta.as_ref().is_some_and(|m| m.is_dir()) {
                // Opening a directory succeeds; only the first read fails.
                return Err(ReplayError::Candump {
                    path: path.clone(),
                    source: std::io::Error::other("is a directory, not a candump log"),
                });
            }
            total_bytes += meta.map(|m| m.len()).unwrap_or(0);
            let count = Rc::new(Cell::new(0));
            let counting = Counting {
                inner: file,
                count: count.clone(),
            };
            let reader = CandumpReader::new(AlignedReader::with_capacity(1 << 16, counting));
            let mut source = Source {
                path: path.clone(),
                reader,
                guard: TimeGuard::new(BACK_TOL_S, JUMP_S),
                queue: VecDeque::new(),
                scratch: Vec::new(),
                done: false,
                head: CanFrame::default(),
                ready: false,
                count,
            };
            source.advance();
            sources.push(source);
        }
        Ok(Self {
            sources,
            total_bytes,
            taken: None,
        })
    }

    /// The next frame in time order across all logs.
    pub fn next_frame(&mut self) -> Option<&CanFrame> {
        if let Some(i) = self.taken.take() {
            self.sources[i].advance();
        }
        // One log (both buses in one file, the common case) needs no pick.
        if let [s] = &self.sources[..] {
            if !s.ready {
                return None;
            }
            self.taken = Some(0);
            return Some(&s.head);
        }
        let mut best: Option<usize> = None;
        for (i, s) in self.sources.iter().enumerate() {
            if s.ready && best.is_none_or(|b| s.head.t < self.sources[b].head.t) {
                best = Some(i);
            }
        }
        let b = best?;
        self.taken = Some(b);
        Some(&self.sources[b].head)
    }

    pub fn bytes_read(&self) -> u64 {
        self.sources.iter().map(|s| s.count.get()).sum()
    }

    pub fn total_bytes(&self) -> u64 {
        self.total_bytes
    }

    pub fn summaries(&self) -> Vec<CanLogSummary> {
        self.sources
            .iter()
            .map(|s| {
                CanLogSummary::new(
                    s.path.display().to_string(),
                    s.reader.stats(),
                    s.guard.stats(),
                )
            })
            .collect()
    }
}
