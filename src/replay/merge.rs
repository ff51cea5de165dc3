//! Time-ordered merge of several candump logs (one per bus, or any mix).
//!
//! Each log is streamed, never loaded whole, so hour-long drives replay in constant memory.
//! The merge is a k-way pick of the earliest pending frame; ties go to the log given first,
//! which keeps the order deterministic. Each log's timestamps pass its own
//! [`TimeGuard`] first, so one frame stamped in the future cannot hold the merge back.

use std::cell::Cell;
use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::PathBuf;
use std::rc::Rc;

use super::time_guard::TimeGuard;
use super::{CanLogSummary, ReplayError};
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
    reader: CandumpReader<BufReader<Counting<File>>>,
    guard: TimeGuard,
    /// Frames the guard released, in log order.
    queue: VecDeque<CanFrame>,
    scratch: Vec<CanFrame>,
    done: bool,
    pending: Option<CanFrame>,
    count: Rc<Cell<u64>>,
}

impl Source {
    /// The next frame the guard lets through.
    fn next_guarded(&mut self) -> Option<CanFrame> {
        while self.queue.is_empty() && !self.done {
            self.scratch.clear();
            match self.reader.next_frame() {
                // Nearly every frame fits the source's time: it goes out directly, not
                // through the guard's vector and the queue (the queue is empty, so the order
                // is the same).
                Some(f) => match self.guard.pass(f) {
                    Ok(f) => return Some(f),
                    Err(f) => self.guard.push(f, &mut self.scratch),
                },
                None => {
                    self.guard.finish(&mut self.scratch);
                    self.done = true;
                }
            }
            self.queue.extend(self.scratch.drain(..));
        }
        self.queue.pop_front()
    }
}

/// Merges candump logs into one stream ordered by timestamp.
pub struct FrameMerger {
    sources: Vec<Source>,
    total_bytes: u64,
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
            let reader = CandumpReader::new(BufReader::with_capacity(1 << 16, counting));
            let mut source = Source {
                path: path.clone(),
                reader,
                guard: TimeGuard::new(BACK_TOL_S, JUMP_S),
                queue: VecDeque::new(),
                scratch: Vec::new(),
                done: false,
                pending: None,
                count,
            };
            source.pending = source.next_guarded();
            sources.push(source);
        }
        Ok(Self {
            sources,
            total_bytes,
        })
    }

    /// The next frame in time order across all logs.
    pub fn next_frame(&mut self) -> Option<CanFrame> {
        let mut best: Option<usize> = None;
        for (i, s) in self.sources.iter().enumerate() {
            if let Some(f) = &s.pending {
                if best.is_none_or(|b| {
                    f.t < self.sources[b]
                        .pending
                        .as_ref()
                        .map_or(f64::INFINITY, |p| p.t)
                }) {
                    best = Some(i);
                }
            }
        }
        let s = &mut self.sources[best?];
        let next = s.next_guarded();
        std::mem::replace(&mut s.pending, next)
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
