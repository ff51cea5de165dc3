//! candump `-L` text format reader and writer.
//!
//! One frame per line: `(<seconds>.<micros>) <interface> <frame>`, where `<frame>` is
//! - `123#DEADBEEF` classic data frame (3 hex digits = 11-bit id, 8 hex digits = 29-bit id),
//!   bytes optionally separated by `.`, an optional `_<dlc>` suffix for 8-byte frames with a raw
//!   DLC of 9..15 (accepted, not kept);
//! - `123##<flags><data>` CAN FD (flags nibble: 1 = BRS, 2 = ESI, 4 = FDF);
//! - `123#R` / `123#R8` remote request, optionally with its DLC;
//! - an 8-digit id carrying `CAN_ERR_FLAG` (0x20000000): an error frame, counted and skipped.
//!
//! This follows `parse_canframe()`/`sprint_canframe()` of can-utils' `lib.c`. The reader never
//! panics: malformed lines are counted with their line number and reason, and blank lines and
//! `#`/`;` comment lines are ignored. It knows nothing of DBC semantics or of SocketCAN.
//!
//! The writer emits BRS/ESI in the CAN FD flags nibble (not FDF, which newer kernels add and
//! the reader accepts), so its output parses back to the same frame.

use std::fmt;
use std::io::{self, BufRead, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::frame::{CanFrame, FrameKind, MAX_DATA_LEN};
use super::plain_line::{self, First};
use crate::aligned_reader::AlignedReader;
use crate::bounded_line::{read_bounded_line, LineRead};

/// Linux `CAN_ERR_FLAG`: set in the id of error frames.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;
const CANFD_BRS: u8 = 0x01;
const CANFD_ESI: u8 = 0x02;
/// How many malformed lines [`CandumpStats`] keeps the details of.
pub const MAX_KEPT_MALFORMED: usize = 100;
/// Longest line kept: a CAN FD frame with a 64-byte payload and a 15-character interface name
/// is about 170 bytes; anything far longer is junk and is skipped without being held in memory.
pub const MAX_LINE_LEN: usize = 1024;

/// One error frame (controller/bus error report), with its error class bits.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorFrame {
    pub t: f64,
    pub bus: Arc<str>,
    /// Error class (id without `CAN_ERR_FLAG`), see linux/can/error.h.
    pub class: u32,
    pub data: Vec<u8>,
}

/// What one line of a candump log holds.
#[derive(Debug, Clone, PartialEq)]
pub enum Line {
    Frame(CanFrame),
    Error(ErrorFrame),
    /// Blank or comment line.
    Empty,
}

/// Why a line is not a candump `-L` line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    #[error("line is not valid UTF-8")]
    NotUtf8,
    #[error("missing '(' timestamp ')'")]
    NoTimestamp,
    #[error("bad timestamp {0:?}")]
    BadTimestamp(String),
    #[error("missing interface name")]
    NoInterface,
    #[error("missing frame after interface")]
    NoFrame,
    #[error("missing '#' between id and data")]
    NoSeparator,
    #[error("id {0:?} is neither 3 nor 8 hex digits")]
    BadId(String),
    #[error("standard id {0:#X} is above 0x7FF")]
    StdIdTooLarge(u32),
    #[error("extended id {0:#010X} carries flag bits")]
    IdFlags(u32),
    #[error("bad hex data: {0}")]
    BadData(&'static str),
    #[error("payload of {0} bytes is too long for this frame kind")]
    TooLong(usize),
    #[error("CAN FD payload of {0} bytes is not a valid CAN FD length")]
    BadFdLength(usize),
    #[error("bad remote-frame DLC {0:?}")]
    BadRemoteDlc(String),
    #[error("unexpected text after the frame: {0:?}")]
    Trailing(String),
    #[error("line of {0} bytes is longer than any candump line ({MAX_LINE_LEN}); skipped")]
    LineTooLong(u64),
}

/// A malformed line: its 1-based number and what was wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Malformed {
    pub line: usize,
    pub reason: LineError,
}

impl fmt::Display for Malformed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}", self.line, self.reason)
    }
}

/// Counters of a candump reader.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CandumpStats {
    /// Lines read (including blank, comment and malformed ones).
    pub lines: usize,
    /// Data and remote frames returned.
    pub frames: usize,
    /// Error frames seen and skipped.
    pub error_frames: usize,
    /// Blank and comment lines.
    pub empty: usize,
    /// Malformed lines skipped.
    pub malformed: usize,
    /// The first [`MAX_KEPT_MALFORMED`] malformed lines.
    pub malformed_lines: Vec<Malformed>,
    /// Lines of another interface than [`CandumpReader::only_interface`]'s, skipped once
    /// their interface was read (not counted in any other counter but `lines`).
    pub other_interface: usize,
    /// An I/O error that ended reading early.
    pub io_error: Option<String>,
}

/// Failure to read a candump file at all.
#[derive(Debug, thiserror::Error)]
pub enum CandumpError {
    #[error("cannot read candump log {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// Hands out one shared `Arc<str>` per interface name, so a log of a million frames on two
/// buses allocates two names.
#[derive(Debug, Default, Clone)]
pub struct BusNames {
    names: Vec<Arc<str>>,
}

impl BusNames {
    /// [`Self::intern`] for a name given as bytes; `None` when they are not UTF-8.
    pub fn intern_bytes(&mut self, name: &[u8]) -> Option<Arc<str>> {
        match self.find_bytes(name) {
            Some(n) => Some(n),
            None => Some(self.intern(std::str::from_utf8(name).ok()?)),
        }
    }

    pub(super) fn find_bytes(&self, name: &[u8]) -> Option<Arc<str>> {
        self.names
            .iter()
            .find(|n| plain_line::same_name(n.as_bytes(), name))
            .cloned()
    }

    pub fn intern(&mut self, name: &str) -> Arc<str> {
        if let Some(n) = self.names.iter().find(|n| &***n == name) {
            return n.clone();
        }
        let n: Arc<str> = Arc::from(name);
        self.names.push(n.clone());
        n
    }
}

/// Streaming reader of a candump `-L` log.
pub struct CandumpReader<R> {
    input: R,
    buf: Vec<u8>,
    names: BusNames,
    stats: CandumpStats,
    done: bool,
    only: Option<Box<[u8]>>,
}

impl<R: BufRead> CandumpReader<R> {
    pub fn new(input: R) -> Self {
        Self {
            input,
            buf: Vec::with_capacity(128),
            names: BusNames::default(),
            stats: CandumpStats::default(),
            done: false,
            only: None,
        }
    }

    /// A reader that reads only the lines of interface `name`: a line that begins as a
    /// frame line does, `(<timestamp>) <interface> `, with another interface is counted in
    /// [`CandumpStats::other_interface`] and skipped without reading further (its id and
    /// payload are not checked, and a malformed one is not reported). Every other line is
    /// read as by [`Self::new`]'s reader. For `dbc decode --bus`, where most of a two-bus
    /// log is the other bus.
    pub fn only_interface(mut self, name: &[u8]) -> Self {
        self.only = Some(name.into());
        self
    }

    /// The next data or remote frame; `None` at end of input (or after an I/O error, which
    /// is recorded in [`CandumpStats::io_error`]). Error frames and bad lines are counted and
    /// skipped.
    pub fn next_frame(&mut self) -> Option<CanFrame> {
        self.next_selected(|_, _, _| true)
    }

    /// [`Self::next_frame`] written over `slot`: `false` (and `slot` as it was) at end of
    /// input. A line of the common shape is written field by field into `slot`, keeping its
    /// bus name when it is the same, instead of being built and returned (the merge of a replay
    /// keeps one frame per log this way and hands it on by reference).
    #[inline]
    pub fn next_frame_into(&mut self, slot: &mut CanFrame) -> bool {
        self.for_each_selected(
            |_, _, _| Some(()),
            |(), found| {
                match found {
                    Found::Plain(p, names) => p.fill(slot, names),
                    Found::Frame(f) => *slot = f,
                }
                ControlFlow::Break(())
            },
        )
        .is_some()
    }

    /// The next frame that `keep(interface, id, extended)` accepts. Every data and remote
    /// frame is shown to `keep` once; a refused one is skipped, and on lines of the common
    /// shape (see [`plain_line`]) it is never built. Refused frames count in
    /// [`CandumpStats::frames`] like returned ones, and a line is refused only once it is known
    /// to be a valid frame line, so every counter is that of [`Self::next_frame`].
    pub fn next_selected(
        &mut self,
        mut keep: impl FnMut(&[u8], u32, bool) -> bool,
    ) -> Option<CanFrame> {
        self.for_each_selected(
            |iface, id, extended| keep(iface, id, extended).then_some(()),
            |(), found| {
                ControlFlow::Break(match found {
                    Found::Plain(p, names) => p.frame(names),
                    Found::Frame(f) => f,
                })
            },
        )
    }

    /// Every frame to the end of the input, or until `sink` breaks (its value is returned):
    /// `keep(interface, id, extended)` sees each data and remote frame once, as in
    /// [`Self::next_selected`], and what it returns for a kept one goes to
    /// `sink(kept, found)` with the frame (see [`Found`]): a line of the common shape as its
    /// fields, without building a frame (no bus-name reference count, no 64-byte payload
    /// copy). Counters are those of [`Self::next_frame`].
    ///
    /// Inlined into its caller, so that `keep` and `sink` run inside the loop over a buffer's
    /// lines: a reader that handles each frame where it is read (`dbc decode`) pays no return
    /// from the reader, no re-entry into the input's `fill_buf`/`consume` (dynamic calls
    /// behind a `Box<dyn BufRead>`) and no move of the kept value through memory (≈ 90
    /// instructions a kept line on the ×10 RAV4 log, callgrind).
    #[inline(always)]
    pub fn for_each_selected<K, B>(
        &mut self,
        mut keep: impl FnMut(&[u8], u32, bool) -> Option<K>,
        mut sink: impl FnMut(K, Found<'_, '_>) -> ControlFlow<B>,
    ) -> Option<B> {
        while !self.done {
            // Whole lines inside the input's buffer are parsed where they are, common ones
            // without even a search for their newline; a line across the buffer's end, a last
            // line without newline and an over-long line are copied out by
            // `read_bounded_line`, as every line was before.
            let chunk = match self.input.fill_buf() {
                Ok(c) => c,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    self.stats.io_error = Some(e.to_string());
                    self.done = true;
                    break;
                }
            };
            let mut used = 0;
            let mut got = None;
            let only = self.only.as_deref();
            while let Some(first) = plain_line::split_first_of(&chunk[used..], MAX_LINE_LEN, only) {
                self.stats.lines += 1;
                let (p, len) = match first {
                    First::Line(p, len) => (p, len),
                    First::Skipped(len) => {
                        used += len;
                        self.stats.other_interface += 1;
                        continue;
                    }
                };
                used += len;
                self.stats.frames += 1;
                if let Some(k) = keep(p.iface, p.id, p.extended) {
                    if let ControlFlow::Break(b) = sink(k, Found::Plain(&p, &mut self.names)) {
                        got = Some(b);
                        break;
                    }
                }
            }
            if got.is_none() && used == 0 {
                if let Some(nl) = memchr::memchr(b'\n', chunk).filter(|&nl| nl <= MAX_LINE_LEN) {
                    self.stats.lines += 1;
                    got = take_line(
                        &chunk[..nl],
                        only,
                        &mut self.names,
                        &mut self.stats,
                        &mut keep,
                    )
                    .and_then(|(k, f)| sink(k, Found::Frame(f)).break_value());
                    used = nl + 1;
                }
            }
            if used > 0 {
                self.input.consume(used);
                if got.is_some() {
                    return got;
                }
                continue;
            }
            match read_bounded_line(&mut self.input, &mut self.buf, MAX_LINE_LEN) {
                Ok(LineRead::Eof) => self.done = true,
                Ok(LineRead::TooLong(len)) => {
                    self.stats.lines += 1;
                    record_malformed(&mut self.stats, LineError::LineTooLong(len));
                }
                Ok(LineRead::Line) => {
                    self.stats.lines += 1;
                    let got = take_line(
                        &self.buf,
                        self.only.as_deref(),
                        &mut self.names,
                        &mut self.stats,
                        &mut keep,
                    );
                    if let Some(b) = got.and_then(|(k, f)| sink(k, Found::Frame(f)).break_value()) {
                        return Some(b);
                    }
                }
                Err(e) => {
                    self.stats.io_error = Some(e.to_string());
                    self.done = true;
                }
            }
        }
        None
    }

    pub fn stats(&self) -> &CandumpStats {
        &self.stats
    }
}

/// A kept frame as [`CandumpReader::for_each_selected`] gives it.
pub enum Found<'a, 'l> {
    /// The fields of a line of the common shape (see [`plain_line`]), not built into a
    /// frame, and the reader's interned bus names for building it.
    Plain(&'a plain_line::PlainLine<'l>, &'a mut BusNames),
    /// Any other frame line.
    Frame(CanFrame),
}

/// One line (numbered `stats.lines`): the frame on it, with what `keep` returned, when `keep`
/// accepts it; `None` for a refused frame and for a line without data or remote frame
/// (counted as error frame, empty or malformed).
fn take_line<K>(
    line: &[u8],
    only: Option<&[u8]>,
    names: &mut BusNames,
    stats: &mut CandumpStats,
    keep: &mut impl FnMut(&[u8], u32, bool) -> Option<K>,
) -> Option<(K, CanFrame)> {
    if let Some(only) = only {
        if plain_line::line_iface(line).is_some_and(|iface| !plain_line::same_name(only, iface)) {
            stats.other_interface += 1;
            return None;
        }
    }
    let parsed = match plain_line::split(line) {
        Some(p) => Ok(Line::Frame(p.frame(names))),
        None => match std::str::from_utf8(line) {
            Ok(text) => parse_line_with(text, names),
            Err(_) => Err(LineError::NotUtf8),
        },
    };
    match parsed {
        Ok(Line::Frame(f)) => {
            stats.frames += 1;
            keep(f.bus.as_bytes(), f.id, f.extended).map(|k| (k, f))
        }
        Ok(Line::Error(_)) => {
            stats.error_frames += 1;
            None
        }
        Ok(Line::Empty) => {
            stats.empty += 1;
            None
        }
        Err(reason) => {
            record_malformed(stats, reason);
            None
        }
    }
}

fn record_malformed(stats: &mut CandumpStats, reason: LineError) {
    stats.malformed += 1;
    if stats.malformed_lines.len() < MAX_KEPT_MALFORMED {
        stats.malformed_lines.push(Malformed {
            line: stats.lines,
            reason,
        });
    }
}

impl<R: BufRead> Iterator for CandumpReader<R> {
    type Item = CanFrame;
    fn next(&mut self) -> Option<CanFrame> {
        self.next_frame()
    }
}

/// Reads a whole candump log into memory.
pub fn read_candump_file(path: &Path) -> Result<(Vec<CanFrame>, CandumpStats), CandumpError> {
    let io_err = |source| CandumpError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io_err)?;
    let mut reader = CandumpReader::new(AlignedReader::with_capacity(1 << 16, file));
    let mut frames = Vec::new();
    while let Some(f) = reader.next_frame() {
        frames.push(f);
    }
    let stats = reader.stats.clone();
    if let Some(e) = &stats.io_error {
        return Err(io_err(io::Error::other(e.clone())));
    }
    Ok((frames, stats))
}

/// Parses one line (a fresh bus name allocation per call; readers intern instead).
pub fn parse_line(line: &str) -> Result<Line, LineError> {
    parse_line_with(line, &mut BusNames::default())
}

/// Parses one line, taking the interface name from `names`.
pub fn parse_line_with(line: &str, names: &mut BusNames) -> Result<Line, LineError> {
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
        return Ok(Line::Empty);
    }
    let rest = line.strip_prefix('(').ok_or(LineError::NoTimestamp)?;
    let (ts, rest) = rest.split_once(')').ok_or(LineError::NoTimestamp)?;
    let t = parse_timestamp(ts)
        .ok_or_else(|| LineError::BadTimestamp(ts.chars().take(40).collect()))?;
    let mut tokens = rest.split_ascii_whitespace();
    let iface = tokens.next().ok_or(LineError::NoInterface)?;
    let frame = tokens.next().ok_or(LineError::NoFrame)?;
    // Newer can-utils may append the direction (R = received, T = transmitted).
    if let Some(extra) = tokens.next() {
        if !matches!(extra, "R" | "T") || tokens.next().is_some() {
            return Err(LineError::Trailing(extra.chars().take(40).collect()));
        }
    }
    let (id_text, payload) = frame.split_once('#').ok_or(LineError::NoSeparator)?;
    let (id, extended) = match id_text.len() {
        3 | 8 => {
            let id = u32::from_str_radix(id_text, 16)
                .map_err(|_| LineError::BadId(id_text.chars().take(12).collect()))?;
            (id, id_text.len() == 8)
        }
        _ => return Err(LineError::BadId(id_text.chars().take(12).collect())),
    };
    if !id_text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(LineError::BadId(id_text.chars().take(12).collect()));
    }
    let bus = names.intern(iface);

    if extended && id & CAN_ERR_FLAG != 0 {
        let mut data = [0u8; MAX_DATA_LEN];
        let n = parse_hex_bytes(payload, &mut data[..8])?;
        return Ok(Line::Error(ErrorFrame {
            t,
            bus,
            class: id & !CAN_ERR_FLAG & CAN_EFF_MASK,
            data: data[..n].to_vec(),
        }));
    }
    if extended && id > CAN_EFF_MASK {
        return Err(LineError::IdFlags(id));
    }
    if !extended && id > 0x7FF {
        return Err(LineError::StdIdTooLarge(id));
    }

    let frame = if let Some(fd) = payload.strip_prefix('#') {
        let mut chars = fd.chars();
        let flags = chars
            .next()
            .and_then(|c| c.to_digit(16))
            .ok_or(LineError::BadData("missing CAN FD flags nibble"))? as u8;
        let mut data = [0u8; MAX_DATA_LEN];
        let n = parse_hex_bytes(chars.as_str(), &mut data)?;
        if !is_fd_length(n) {
            return Err(LineError::BadFdLength(n));
        }
        let kind = FrameKind::Fd {
            brs: flags & CANFD_BRS != 0,
            esi: flags & CANFD_ESI != 0,
        };
        CanFrame::new(t, bus, id, extended, kind, &data[..n])
    } else if let Some(dlc) = payload.strip_prefix(['R', 'r']) {
        let len = match dlc {
            "" => 0,
            d if d.len() == 1 => d
                .parse::<u8>()
                .ok()
                .filter(|l| *l <= 8)
                .ok_or_else(|| LineError::BadRemoteDlc(d.into()))?,
            // `R8_<raw dlc>` form for raw DLCs above 8: keep the length 8.
            d => match d.split_once('_') {
                Some(("8", raw))
                    if raw.len() == 1 && raw.chars().all(|c| c.is_ascii_hexdigit()) =>
                {
                    8
                }
                _ => return Err(LineError::BadRemoteDlc(d.chars().take(12).collect())),
            },
        };
        CanFrame::remote(t, bus, id, extended, len)
    } else {
        let (hex, raw_dlc) = match payload.split_once('_') {
            Some((hex, dlc)) => (hex, Some(dlc)),
            None => (payload, None),
        };
        let mut data = [0u8; 8];
        let n = parse_hex_bytes(hex, &mut data)?;
        if let Some(dlc) = raw_dlc {
            let ok = n == 8 && dlc.len() == 1 && u8::from_str_radix(dlc, 16).is_ok_and(|d| d > 8);
            if !ok {
                return Err(LineError::BadData(
                    "bad _<dlc> suffix (only 8-byte frames with DLC 9..F)",
                ));
            }
        }
        CanFrame::new(t, bus, id, extended, FrameKind::Classic, &data[..n])
    };
    frame
        .map(Line::Frame)
        .ok_or(LineError::TooLong(payload.len() / 2))
}

/// `seconds.fraction`, digits only (no sign, exponent, inf or nan).
fn parse_timestamp(ts: &str) -> Option<f64> {
    parse_timestamp_bytes(ts.as_bytes())
}

/// [`parse_timestamp`] on bytes. The digits are read once, as integers: `N = seconds·10^f +
/// fraction` is exact below 2^53 (any microsecond timestamp before the year 2255), and then
/// `N / 10^f` is one correctly rounded IEEE division of two exact numbers, which is the very
/// double a decimal parser returns. Longer fields go through the decimal parser.
fn parse_timestamp_bytes(ts: &[u8]) -> Option<f64> {
    let mut n: u64 = 0;
    let mut n_digits = 0usize;
    let mut dot = None;
    for (i, &b) in ts.iter().enumerate() {
        match b {
            b'0'..=b'9' => {
                // At most 19 digits fit a u64; longer fields take the decimal parser below.
                if n_digits < 19 {
                    n = n * 10 + u64::from(b - b'0');
                }
                n_digits += 1;
            }
            b'.' if dot.is_none() => dot = Some(i),
            _ => return None,
        }
    }
    let secs_len = dot.unwrap_or(ts.len());
    let frac_len = ts.len() - secs_len - usize::from(dot.is_some());
    // 12 digits of seconds reach the year 33,658; a 400-digit field would parse as `inf`.
    if secs_len == 0 || secs_len > 12 {
        return None;
    }
    const EXACT: u64 = 1 << 53;
    if n_digits <= 19 && frac_len < POW10.len() && n < EXACT {
        return Some(n as f64 / POW10[frac_len]);
    }
    std::str::from_utf8(ts)
        .ok()?
        .parse::<f64>()
        .ok()
        .filter(|t| t.is_finite())
}

const POW10: [f64; 10] = [1.0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9];

fn is_fd_length(n: usize) -> bool {
    matches!(n, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64)
}

/// Hex byte pairs, optionally separated by single dots, into `out`; returns the byte count.
fn parse_hex_bytes(text: &str, out: &mut [u8]) -> Result<usize, LineError> {
    let b = text.as_bytes();
    let mut i = 0;
    let mut n = 0;
    while i < b.len() {
        if b[i] == b'.' {
            i += 1;
            continue;
        }
        let hi = hex_val(b[i]).ok_or(LineError::BadData("non-hex character"))?;
        let lo = b
            .get(i + 1)
            .copied()
            .and_then(hex_val)
            .ok_or(LineError::BadData("odd number of hex digits"))?;
        if n >= out.len() {
            return Err(LineError::TooLong(n + 1));
        }
        out[n] = (hi << 4) | lo;
        n += 1;
        i += 2;
    }
    Ok(n)
}

#[inline]
fn hex_val(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

const HEX_UPPER: &[u8; 16] = b"0123456789ABCDEF";

/// Writes a frame as one candump `-L` line (with the trailing newline), byte for byte as
/// can-utils' `candump -L` does.
pub fn write_frame(w: &mut impl Write, frame: &CanFrame) -> io::Result<()> {
    write!(w, "({:.6}) {} ", frame.t, frame.bus)?;
    // Id and payload go through one stack buffer: one write call instead of one per byte.
    let mut line = [0u8; 16 + 2 * MAX_DATA_LEN];
    let mut n = 0;
    let mut push = |bytes: &[u8]| {
        line[n..n + bytes.len()].copy_from_slice(bytes);
        n += bytes.len();
    };
    let digits = if frame.extended { 8 } else { 3 };
    for k in (0..digits).rev() {
        push(&[HEX_UPPER[((frame.id >> (4 * k)) & 0xF) as usize]]);
    }
    push(b"#");
    match frame.kind {
        FrameKind::Remote => {
            push(b"R");
            if (1..=8).contains(&frame.len()) {
                push(&[HEX_UPPER[frame.len()]]);
            }
        }
        FrameKind::Fd { brs, esi } => {
            let flags = (u8::from(brs) * CANFD_BRS) | (u8::from(esi) * CANFD_ESI);
            push(&[b'#', HEX_UPPER[flags as usize]]);
        }
        FrameKind::Classic => {}
    }
    for &b in frame.data() {
        push(&[HEX_UPPER[(b >> 4) as usize], HEX_UPPER[(b & 0xF) as usize]]);
    }
    push(b"\n");
    w.write_all(&line[..n])
}

/// The candump `-L` line of a frame, without the newline.
pub fn format_frame(frame: &CanFrame) -> String {
    let mut out = Vec::with_capacity(48);
    // Writing into a Vec cannot fail.
    let _ = write_frame(&mut out, frame);
    out.pop();
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_plain_frame(line: &[u8], names: &mut BusNames) -> Option<CanFrame> {
        plain_line::split(line).map(|p| p.frame(names))
    }

    fn frame(line: &str) -> CanFrame {
        match parse_line(line) {
            Ok(Line::Frame(f)) => f,
            other => panic!("{line}: {other:?}"),
        }
    }

    #[test]
    fn classic_frame() {
        let f = frame("(1436509052.249713) can0 123#DEADBEEF");
        assert_eq!(f.id, 0x123);
        assert!(!f.extended);
        assert_eq!(&*f.bus, "can0");
        assert_eq!(f.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
        assert_eq!(format!("{:.6}", f.t), "1436509052.249713");
        assert_eq!(format_frame(&f), "(1436509052.249713) can0 123#DEADBEEF");
    }

    #[test]
    fn extended_fd_remote_and_empty() {
        let f = frame("(1.000000) vcan1 1ABCDEF0#0102");
        assert!(f.extended);
        assert_eq!(f.id, 0x1ABC_DEF0);
        let f = frame("(1.000000) can0 123##3001122334455667788990011");
        assert_eq!(
            f.kind,
            FrameKind::Fd {
                brs: true,
                esi: true
            }
        );
        assert_eq!(f.len(), 12);
        assert_eq!(
            format_frame(&f),
            "(1.000000) can0 123##3001122334455667788990011"
        );
        let f = frame("(1.000000) can0 123#R");
        assert_eq!((f.kind, f.len()), (FrameKind::Remote, 0));
        let f = frame("(1.000000) can0 123#R8");
        assert_eq!((f.kind, f.len()), (FrameKind::Remote, 8));
        assert_eq!(format_frame(&f), "(1.000000) can0 123#R8");
        let f = frame("(2.5) can0 7FF#");
        assert!(f.data().is_empty());
        assert_eq!(format_frame(&f), "(2.500000) can0 7FF#");
        let f = frame("(2.5) can0 100#11.22.33");
        assert_eq!(f.data(), &[0x11, 0x22, 0x33]);
    }

    #[test]
    fn error_frames_and_comments() {
        assert!(matches!(
            parse_line("(1.0) can0 20000080#0000000000000000"),
            Ok(Line::Error(ErrorFrame { class: 0x80, .. }))
        ));
        assert_eq!(parse_line("  "), Ok(Line::Empty));
        assert_eq!(parse_line("# comment"), Ok(Line::Empty));
    }

    #[test]
    fn malformed_lines_have_reasons() {
        assert_eq!(parse_line("can0 123#00"), Err(LineError::NoTimestamp));
        assert!(matches!(
            parse_line("(x) can0 123#00"),
            Err(LineError::BadTimestamp(_))
        ));
        assert!(matches!(
            parse_line("(1.0) can0 12#00"),
            Err(LineError::BadId(_))
        ));
        assert_eq!(
            parse_line("(1.0) can0 800#00"),
            Err(LineError::StdIdTooLarge(0x800))
        );
        assert!(matches!(
            parse_line("(1.0) can0 123#0"),
            Err(LineError::BadData(_))
        ));
        assert!(matches!(
            parse_line("(1.0) can0 123#001122334455667788"),
            Err(LineError::TooLong(_))
        ));
        assert_eq!(
            parse_line("(1.0) can0 123##0112233445566778899"),
            Err(LineError::BadFdLength(9))
        );
        assert!(matches!(
            parse_line("(1.0) can0 123#R9"),
            Err(LineError::BadRemoteDlc(_))
        ));
        assert_eq!(parse_line("(1.0) can0"), Err(LineError::NoFrame));
        assert_eq!(parse_line("(1.0) can0 12300"), Err(LineError::NoSeparator));
        assert!(matches!(
            parse_line("(1.0) can0 123#00 junk"),
            Err(LineError::Trailing(_))
        ));
    }

    /// Whether `line` begins `(<timestamp>) <interface> ` with an interface other than
    /// `only`, by string operations: the rule of [`CandumpReader::only_interface`] written
    /// out. The timestamp is one the integer reading takes: 1 to 12 digits of seconds,
    /// optionally a dot and up to 9 digits of fraction, at most 19 digits whose integer is
    /// below 2^53; the interface is printable ASCII without spaces, followed by one space.
    fn other_interface_prefix(line: &str, only: &str) -> bool {
        let Some((ts, rest)) = line.strip_prefix('(').and_then(|r| r.split_once(')')) else {
            return false;
        };
        let Some((iface, _)) = rest.strip_prefix(' ').and_then(|r| r.split_once(' ')) else {
            return false;
        };
        let (secs, frac) = ts.split_once('.').unwrap_or((ts, ""));
        let digits = format!("{secs}{frac}");
        let ts_ok = (1..=12).contains(&secs.len())
            && frac.len() <= 9
            && digits.len() <= 19
            && digits.bytes().all(|b| b.is_ascii_digit())
            && digits.parse::<u64>().is_ok_and(|n| n < 1 << 53);
        let iface_ok = !iface.is_empty() && iface.bytes().all(|b| b.is_ascii_graphic());
        ts_ok && iface_ok && iface != only
    }

    /// Lines built from fragments of valid and invalid candump syntax.
    fn arb_line() -> impl proptest::strategy::Strategy<Value = String> {
        use proptest::prelude::*;
        let ts = prop_oneof![
            (0u64..10_000_000_000_000, 0u32..7).prop_map(|(s, d)| {
                let s = s.to_string();
                let (a, b) = s.split_at(s.len().saturating_sub(d as usize));
                if d == 0 {
                    a.to_string()
                } else {
                    format!("{a}.{b}")
                }
            }),
            "[0-9]{0,14}\\.?[0-9]{0,12}",
            // candump's own `%010lu.%06lu`, around 2^53 microseconds too, and near misses.
            (0u64..9_999_999_999, 0u32..1_000_000).prop_map(|(s, f)| format!("{s:010}.{f:06}")),
            (9_007_199_254u64..9_007_199_255, 0u32..1_000_000)
                .prop_map(|(s, f)| format!("{s}.{f:06}")),
            "[0-9]{10}[.,][0-9a-f/:]{6}",
            Just("9999999999999.123456".to_string()),
            Just("12.".to_string()),
            Just("-1.0".to_string()),
        ];
        let iface = prop_oneof![
            Just("can0".to_string()),
            Just("vcan1".to_string()),
            "[a-z0-9\\t\u{a0}]{0,6}",
        ];
        let id = prop_oneof!["[0-9A-F]{3}", "[0-9a-f]{8}", "[0-9A-Fa-fxX+ ]{0,9}"];
        // The 16-digit payload is read 8 characters at a time: bytes at the edges of the
        // hex ranges in it.
        let data = prop_oneof![
            "([0-9A-Fa-f]{2}){0,9}",
            "[0-9A-Fa-f.#Rr_g ]{0,20}",
            "[0-9A-Fa-f/:@G`g\u{10}\u{7f}\u{b0}]{15,17}",
        ];
        let tail = prop_oneof![
            Just(String::new()),
            Just("\r".to_string()),
            Just(" ".to_string()),
            Just(" R".to_string()),
            Just("\u{a0}".to_string()),
        ];
        (ts, iface, id, data, tail, 0u8..4).prop_map(|(ts, iface, id, data, tail, sep)| {
            let sp = [" ", "  ", "\t", ""][sep as usize];
            format!("({ts}){sp}{iface} {id}#{data}{tail}")
        })
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(20_000))]

        /// The byte fast path accepts only lines the reference parser accepts, with the
        /// same frame (timestamps bit for bit).
        #[test]
        fn plain_fast_path_agrees(line in arb_line()) {
            let mut names = BusNames::default();
            if let Some(fast) = parse_plain_frame(line.as_bytes(), &mut names) {
                match parse_line_with(&line, &mut names) {
                    Ok(Line::Frame(slow)) => {
                        proptest::prop_assert_eq!(fast.t.to_bits(), slow.t.to_bits());
                        proptest::prop_assert_eq!(fast, slow);
                    }
                    other => proptest::prop_assert!(false, "{line:?}: fast path accepted, reference {other:?}"),
                }
            }
        }

        /// The reader's search-free path for a line followed by its newline takes exactly the
        /// lines (and fields) the per-line fast path takes.
        #[test]
        fn newline_fused_path_agrees(line in arb_line(), crlf in proptest::prelude::any::<bool>()) {
            let text = format!("{line}{}(1.0) can0 123#00\n", if crlf { "\r\n" } else { "\n" });
            if let Some((p, len)) = plain_line::split_first(text.as_bytes(), MAX_LINE_LEN) {
                proptest::prop_assert_eq!(Some(p), plain_line::split(line.as_bytes()), "{:?}", line);
                proptest::prop_assert_eq!(len, line.len() + if crlf { 2 } else { 1 });
            }
        }

        /// Reading a log through a filter drops exactly the frames the reference parser gives
        /// that the filter refuses, returns the others unchanged and keeps every counter and
        /// malformed-line report of the plain reader; small input buffers put lines across
        /// buffer ends.
        #[test]
        fn filtered_reader_agrees_with_reference(lines in proptest::collection::vec(arb_line(), 1..40), cap in 8usize..200) {
            let keep = |iface: &[u8], id: u32, ext: bool| iface == b"can0" && (!id.is_multiple_of(3) || ext);
            let log = lines.join("\n");
            let mut want = Vec::new();
            let (mut want_dropped, mut errors, mut empty, mut malformed) = (0, 0, 0, Vec::new());
            for (k, line) in lines.iter().enumerate() {
                match parse_line(line) {
                    Ok(Line::Frame(f)) if keep(f.bus.as_bytes(), f.id, f.extended) => want.push(f),
                    Ok(Line::Frame(_)) => want_dropped += 1,
                    Ok(Line::Error(_)) => errors += 1,
                    Ok(Line::Empty) => empty += 1,
                    Err(reason) => malformed.push(Malformed { line: k + 1, reason }),
                }
            }
            let mut r = CandumpReader::new(io::BufReader::with_capacity(cap, log.as_bytes()));
            let (mut got, mut calls) = (Vec::new(), 0);
            while let Some(f) = r.next_selected(|i, id, e| { calls += 1; keep(i, id, e) }) {
                got.push(f);
            }
            let s = r.stats();
            proptest::prop_assert_eq!(&got, &want);
            for (g, w) in got.iter().zip(&want) {
                proptest::prop_assert_eq!(g.t.to_bits(), w.t.to_bits());
            }
            proptest::prop_assert_eq!(calls, want.len() + want_dropped);
            proptest::prop_assert_eq!(
                (s.lines, s.frames, s.error_frames, s.empty),
                (lines.len(), want.len() + want_dropped, errors, empty)
            );
            proptest::prop_assert_eq!(&s.malformed_lines, &malformed);
        }

        /// A reader told to keep one interface returns exactly the reference parser's
        /// frames of that interface; a line that begins `(<timestamp>) <other interface> `
        /// (by the string rule of `other_interface_prefix`) is counted as another
        /// interface's and nothing else, and every other line is counted as the plain
        /// reader counts it. Small input buffers put lines across buffer ends, where the
        /// reader takes the copied-line path.
        #[test]
        fn one_interface_reader_skips_exactly_the_other_interfaces_lines(
            lines in proptest::collection::vec(
                proptest::prop_oneof![
                    3 => arb_line(),
                    1 => "\\(1533226487\\.[0-9]{6}\\) (can0|can1|vcan1) [0-7][0-9A-F]{2}#([0-9A-F]{2}){0,8}",
                    1 => "\\(1533226487\\.[0-9]{6}\\) (can1|vcan1) [^\n]{0,30}",
                ],
                1..40,
            ),
            cap in 8usize..200,
        ) {
            let only = "can0";
            let log = lines.join("\n");
            let (mut want, mut frames, mut errors, mut empty, mut skipped) = (Vec::new(), 0, 0, 0, 0);
            let mut malformed = Vec::new();
            for (k, line) in lines.iter().enumerate() {
                if other_interface_prefix(line, only) {
                    skipped += 1;
                    continue;
                }
                match parse_line(line) {
                    Ok(Line::Frame(f)) => {
                        frames += 1;
                        if &*f.bus == only {
                            want.push(f);
                        }
                    }
                    Ok(Line::Error(_)) => errors += 1,
                    Ok(Line::Empty) => empty += 1,
                    Err(reason) => malformed.push(Malformed { line: k + 1, reason }),
                }
            }
            let mut r = CandumpReader::new(io::BufReader::with_capacity(cap, log.as_bytes()))
                .only_interface(only.as_bytes());
            let mut got = Vec::new();
            while let Some(f) = r.next_selected(|i, _, _| i == only.as_bytes()) {
                got.push(f);
            }
            let s = r.stats();
            proptest::prop_assert_eq!(&got, &want);
            for (g, w) in got.iter().zip(&want) {
                proptest::prop_assert_eq!(g.t.to_bits(), w.t.to_bits());
            }
            proptest::prop_assert_eq!(
                (s.lines, s.frames, s.other_interface, s.error_frames, s.empty),
                (lines.len(), frames, skipped, errors, empty)
            );
            proptest::prop_assert_eq!(&s.malformed_lines, &malformed);
        }

        /// Refilling one frame in place reads the frames the returning reader reads (all
        /// 64 payload bytes, the bus name, timestamps bit for bit) with the same counters,
        /// also after CAN FD frames of up to 64 bytes and across interface names.
        #[test]
        fn in_place_reader_agrees(
            lines in proptest::collection::vec(
                proptest::prop_oneof![
                    4 => arb_line(),
                    1 => "\\(1533226487\\.[0-9]{6}\\) (can0|can1|vcan12) [0-7][0-9A-F]{2}##[0-3]([0-9A-F]{2}){0,64}",
                    1 => "\\(1533226487\\.[0-9]{6}\\) can[01] [0-7][0-9A-F]{2}#([0-9A-F]{2}){0,8}",
                ],
                1..40,
            ),
            cap in 8usize..200,
        ) {
            let log = lines.join("\n");
            let mut want = CandumpReader::new(io::BufReader::with_capacity(cap, log.as_bytes()));
            let mut got = CandumpReader::new(io::BufReader::with_capacity(cap, log.as_bytes()));
            let mut slot = CanFrame::default();
            loop {
                let w = want.next_frame();
                let filled = got.next_frame_into(&mut slot);
                proptest::prop_assert_eq!(filled, w.is_some());
                let Some(w) = w else { break };
                proptest::prop_assert_eq!(&slot, &w);
                proptest::prop_assert_eq!(slot.t.to_bits(), w.t.to_bits());
            }
            proptest::prop_assert_eq!(got.stats(), want.stats());
        }

        /// Integer timestamp reading gives the double the decimal parser gives.
        #[test]
        fn timestamp_digits_read_once_equal_decimal_parse(secs in 0u64..1_000_000_000_000, frac in "[0-9]{0,12}") {
            let ts = if frac.is_empty() { secs.to_string() } else { format!("{secs}.{frac}") };
            let want: f64 = ts.parse().unwrap();
            proptest::prop_assert_eq!(parse_timestamp(&ts).map(f64::to_bits), Some(want.to_bits()));
        }
    }

    #[test]
    fn fast_path_takes_the_common_lines() {
        let mut names = BusNames::default();
        for line in [
            "(1436509052.249713) can0 1D0#0102030405060708",
            "(1436509052.249713) vcan1 12345678#\r",
            "(1.5) can0 7FF#FF ",
        ] {
            assert!(
                parse_plain_frame(line.as_bytes(), &mut names).is_some(),
                "{line}"
            );
        }
        for line in [
            "(1.0) can0 123##1AA",
            "(1.0) can0 123#R",
            "(1.0) can0 123#01.02",
            "(1.0) can0 123#01 R",
            "(1.0) can0 20000080#0000000000000000",
            "(1.0) can0 800#00",
            "(1.0)  can0 123#00",
        ] {
            assert!(
                parse_plain_frame(line.as_bytes(), &mut names).is_none(),
                "{line}"
            );
        }
    }

    #[test]
    fn reader_counts_and_interns() {
        let log: &[u8] = b"(1.000000) can0 123#00\n\nbad line\n(2.000000) can0 20000004#0000000000000000\n(3.000000) can0 124#01\n\xff\xfe\n";
        let mut r = CandumpReader::new(log);
        let a = r.next_frame().unwrap();
        let b = r.next_frame().unwrap();
        assert!(r.next_frame().is_none());
        assert!(Arc::ptr_eq(&a.bus, &b.bus));
        let s = r.stats();
        assert_eq!(
            (s.lines, s.frames, s.error_frames, s.empty, s.malformed),
            (6, 2, 1, 1, 2)
        );
        assert_eq!(s.malformed_lines[0].line, 3);
        assert_eq!(
            s.malformed_lines[1],
            Malformed {
                line: 6,
                reason: LineError::NotUtf8
            }
        );
    }
}
