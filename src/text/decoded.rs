//! The lines of `canav dbc decode`: one JSON object or one CSV row per decoded frame, appended
//! into one buffer that is handed to the output in writes of 1 MiB.
//!
//! jsonl: `{"t":1436509052.249713,"bus":"can0","id":464,"message":"WHEEL_SPEEDS","signals":{"WHEEL_SPEED_FL":28.86,...}}`
//! (t with 6 decimals, id in decimal, signal values as `Display` prints them, non-finite as
//! `null`, value-table names as strings with `--choices`).
//! csv: `1436509052.249713,can0,1D0,WHEEL_SPEEDS,WHEEL_SPEED_FL=28.86,...` under the header
//! `t,bus,id,message,signals` (id in hex as candump writes it; a value-table name is quoted,
//! `"NAME=text"`, because it may hold commas).
//!
//! Everything in a line but the timestamp and the values is fixed per bus, message and
//! signal, so it is rendered (and JSON-escaped) once, when the writer is made or a bus is
//! first seen, into [`Piece`]s: a line is the timestamp, the piece of its bus and message,
//! and a signal piece before each value. A piece of up to N bytes (64 for the bus and
//! message, 32 for a signal) is copied as all N and the buffer cut back, one fixed-size move
//! where a `memcpy` call for a name of a few bytes cost more than the copy. candump's timestamp digits are copied as they are
//! ([`push_candump_stamp`]). `tests::rows_match_the_format_reference` checks the lines
//! against a `format!` rendering of the formats above.

use std::io::{self, Write};

use super::num::{push_candump_stamp, push_fixed6, F64TextMemo};
use super::row_buf::{Line, RowBuf};
use crate::bus::plain_line::same_name;
use crate::bus::CanFrame;
use crate::dbc::{Dbc, DecodeError, Message};

/// Output format of [`DecodedWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Jsonl,
    Csv,
}

/// Header line of the CSV format.
pub const CSV_HEADER: &[u8] = b"t,bus,id,message,signals\n";

/// Size of the writes to the output. Writing a file costs the kernel per write as well as per
/// byte (ext4 here: the inode's time update, the page-cache folios sized by the write), and
/// on the ×10 RAV4 log (37 MB of CSV, 60 MB of JSONL) 1 MiB writes take the decode's CPU
/// time ≈ 10 % (CSV) and 13 % (JSONL) below 64 KiB writes, 2 MiB no further (interleaved
/// runs, first quartiles; docs/performance.md, "Tenth round"). To `/dev/null` or tmpfs the
/// size makes no difference. The buffer is twice this, so that the line that crosses it
/// fits.
const FLUSH_AT: usize = 1 << 20;

/// A frame's timestamp as the writer is given it.
#[derive(Debug, Clone, Copy)]
pub enum Stamp {
    /// The 16 digits of candump's `%010lu.%06lu` as two words of 8 (see
    /// [`push_candump_stamp`]).
    Candump([u64; 2]),
    /// Seconds, printed as `{:.6}`.
    Seconds(f64),
}

/// One decoded frame: timestamp, bus (an index from [`DecodedWriter::bus`]), message (an
/// index into [`Dbc::messages`]) and payload.
#[derive(Debug, Clone, Copy)]
pub struct Row<'a> {
    pub t: Stamp,
    pub bus: usize,
    pub message: usize,
    pub data: &'a [u8],
}

/// Why [`DecodedWriter::row`] wrote no line.
#[derive(Debug, thiserror::Error)]
pub enum RowError {
    /// The frame does not decode (shorter than its message): nothing was written.
    #[error(transparent)]
    Decode(#[from] DecodeError),
    #[error(transparent)]
    Io(#[from] io::Error),
}

/// Fixed text of a line, padded to `N` bytes for [`push_piece`] when it fits.
#[derive(Debug, Clone)]
enum Piece<const N: usize> {
    Short([u8; N], u8),
    Long(Box<[u8]>),
}

/// The text of a bus and a message (csv `,can0,1D0,WHEEL_SPEEDS` is 22 bytes, jsonl's
/// `,"bus":"can0","id":464,"message":"WHEEL_SPEEDS","signals":` 57).
const HEAD_PIECE: usize = 64;
/// The text before a signal's value (csv `,WHEEL_SPEED_FL=`).
const SIGNAL_PIECE: usize = 32;

impl<const N: usize> Piece<N> {
    fn new(text: &[u8]) -> Self {
        if text.len() <= N {
            let mut padded = [0; N];
            padded[..text.len()].copy_from_slice(text);
            Piece::Short(padded, text.len() as u8)
        } else {
            Piece::Long(text.into())
        }
    }
}

#[inline]
fn push_piece<const N: usize>(buf: &mut Line<'_>, p: &Piece<N>) {
    match p {
        Piece::Short(padded, len) => buf.put_padded(padded, usize::from(*len)),
        Piece::Long(text) => buf.put(text),
    }
}

/// A signal's piece and then its value `v` (by the memo, which copies both at once when the
/// piece is short).
#[inline(always)]
fn push_named_value(
    buf: &mut Line<'_>,
    values: &mut F64TextMemo,
    name: &Piece<SIGNAL_PIECE>,
    v: f64,
) {
    match name {
        Piece::Short(padded, len) => values.push_after(buf, padded, usize::from(*len), v),
        Piece::Long(text) => {
            buf.put(text);
            values.push(buf, v);
        }
    }
}

/// A message, the fixed text of its lines and its last payload.
struct MessageText<'d> {
    message: &'d Message,
    /// csv `,1D0,WHEEL_SPEEDS`; jsonl `,"id":464,"message":"WHEEL_SPEEDS","signals":`
    /// (what follows the bus in [`BusText::heads`]).
    head: Box<[u8]>,
    /// Before each signal's value: csv `,NAME=`; jsonl `,"NAME":` (the first `,` becomes
    /// the object's `{`).
    signals: Vec<Piece<SIGNAL_PIECE>>,
    last: LastPayload,
}

/// A bus name and, per message, the text of both: csv `,can0,1D0,WHEEL_SPEEDS`; jsonl
/// `,"bus":"can0","id":464,"message":"WHEEL_SPEEDS","signals":`.
struct BusText {
    name: Box<[u8]>,
    /// By message (index into [`Dbc::messages`]).
    heads: Vec<Piece<HEAD_PIECE>>,
}

/// Writes decoded frames as JSONL or CSV lines.
pub struct DecodedWriter<'d, W: Write> {
    out: W,
    buf: RowBuf,
    format: Format,
    choices: bool,
    /// By message (index into [`Dbc::messages`]).
    messages: Vec<MessageText<'d>>,
    buses: Vec<BusText>,
    values: F64TextMemo,
}

/// A message's last payload, and the text of its signals once that payload has come twice in
/// a row.
///
/// Many frames repeat their message's previous payload (28.8 % of the decoded frames of the
/// RAV4 drive, one copy of it: status messages that do not change, slow signals between
/// steps). Everything a line has after its message piece is a function of the payload alone
/// (the format and `--choices` are fixed per writer), so a repeat copies that text instead
/// of decoding and formatting the signals again. The text is kept only when a payload comes
/// a second time, so a frame that differs from its predecessor costs a compare and a store,
/// not a copy. Payloads longer than 8 bytes are not kept.
#[derive(Default)]
struct LastPayload {
    /// The payload's bytes, zero-padded, and its length.
    word: u64,
    len: usize,
    /// The signals' text of that payload (valid when `has_text`).
    text: Vec<u8>,
    has_text: bool,
}

/// What [`LastPayload::lookup`] found for a frame.
enum Repeat<'a> {
    /// The payload is the last one: its signals' text.
    Text(&'a [u8]),
    /// The payload is the last one, and its text is not kept yet: keep what is written now.
    Keep,
    /// Another payload (now the last one).
    New,
}

impl LastPayload {
    #[inline]
    fn lookup(&mut self, data: &[u8]) -> Repeat<'_> {
        let Some(word) = padded_word(data) else {
            self.len = usize::MAX;
            self.has_text = false;
            return Repeat::New;
        };
        if word == self.word && data.len() == self.len {
            if self.has_text {
                return Repeat::Text(&self.text);
            }
            return Repeat::Keep;
        }
        (self.word, self.len, self.has_text) = (word, data.len(), false);
        Repeat::New
    }

    fn keep(&mut self, text: Option<&[u8]>) {
        if let Some(text) = text {
            self.text.clear();
            self.text.extend_from_slice(text);
            self.has_text = true;
        }
    }
}

/// The bytes of a payload of at most 8 bytes as one zero-padded word.
#[inline]
fn padded_word(data: &[u8]) -> Option<u64> {
    if let Some(head) = data.first_chunk::<8>() {
        return (data.len() == 8).then(|| u64::from_le_bytes(*head));
    }
    let mut word = [0u8; 8];
    for (w, &d) in word.iter_mut().zip(data) {
        *w = d;
    }
    Some(u64::from_le_bytes(word))
}

impl<'d, W: Write> DecodedWriter<'d, W> {
    /// A writer for frames of the messages of `dbc`. `choices`: print value-table (`VAL_`)
    /// names instead of numbers where the DBC has one. The CSV header is written first.
    pub fn new(out: W, dbc: &'d Dbc, format: Format, choices: bool) -> Self {
        // Room for the lines that end past the flush threshold without growing.
        Self::with_buffer(out, dbc, format, choices, 2 * FLUSH_AT)
    }

    /// [`Self::new`] with a buffer of `capacity` bytes to start with (small in tests, so
    /// that lines overflow it and are written again).
    fn with_buffer(out: W, dbc: &'d Dbc, format: Format, choices: bool, capacity: usize) -> Self {
        let mut buf = RowBuf::with_capacity(capacity);
        if format == Format::Csv {
            buf.put_line(CSV_HEADER);
        }
        let messages = dbc
            .messages()
            .iter()
            .map(|m| message_text(m, format))
            .collect();
        Self {
            out,
            buf,
            format,
            choices,
            messages,
            buses: Vec::new(),
            values: F64TextMemo::default(),
        }
    }

    /// The index of bus `name` for [`Row::bus`] (its text is made on first sight).
    #[inline]
    pub fn bus(&mut self, name: &[u8]) -> usize {
        match self.buses.iter().position(|b| same_name(&b.name, name)) {
            Some(i) => i,
            None => self.new_bus(name),
        }
    }

    #[cold]
    #[inline(never)]
    fn new_bus(&mut self, name: &[u8]) -> usize {
        let mut text = Vec::new();
        match self.format {
            Format::Csv => {
                text.push(b',');
                text.extend_from_slice(name);
            }
            Format::Jsonl => {
                text.extend_from_slice(b",\"bus\":");
                push_json_str(&mut text, &String::from_utf8_lossy(name));
            }
        }
        let bus = text.len();
        let heads = self
            .messages
            .iter()
            .map(|m| {
                text.truncate(bus);
                text.extend_from_slice(&m.head);
                Piece::new(&text)
            })
            .collect();
        self.buses.push(BusText {
            name: name.into(),
            heads,
        });
        self.buses.len() - 1
    }

    /// Decodes the frame and writes its line; a frame shorter than its message writes
    /// nothing ([`RowError::Decode`]).
    ///
    /// The values are printed as [`Message::decode_each`] reads them, into a [`Line`] whose
    /// cursor stays in registers (see [`super::row_buf`]); a line that does not fit the
    /// buffer's free part is written again after the buffer grows.
    #[inline]
    pub fn row(&mut self, r: &Row<'_>) -> Result<(), RowError> {
        let (Some(text), Some(head)) = (
            self.messages.get_mut(r.message),
            self.buses.get(r.bus).and_then(|b| b.heads.get(r.message)),
        ) else {
            return Err(io::Error::other("row of an unknown message or bus").into());
        };
        let (m, last) = (text.message, &mut text.last);
        let signals = &text.signals;
        let (format, choices) = (self.format, self.choices);
        let values = &mut self.values;
        loop {
            let mut line = self.buf.line();
            match format {
                Format::Jsonl => {
                    line.put_padded(b"{\"t\":", 5);
                    push_stamp(&mut line, r.t);
                    push_piece(&mut line, head);
                    let open = line.len();
                    let repeat = last.lookup(r.data);
                    if let Repeat::Text(t) = repeat {
                        line.put(t);
                    } else {
                        m.decode_each(r.data, |i, v| {
                            let Some(name) = signals.get(i) else {
                                return;
                            };
                            match choices.then(|| choice(m, r.data, i)).flatten() {
                                Some(t) => {
                                    push_piece(&mut line, name);
                                    line.put_with(|b| push_json_str(b, t));
                                }
                                None if v.is_finite() => {
                                    push_named_value(&mut line, values, name, v)
                                }
                                None => {
                                    push_piece(&mut line, name);
                                    line.put_padded(b"null", 4);
                                }
                            }
                        })?;
                        // The first signal's `,` opens the object.
                        if !line.set(open, b'{') {
                            line.push(b'{');
                        }
                        if let Repeat::Keep = repeat {
                            last.keep(line.written_since(open));
                        }
                    }
                    line.put_padded(b"}}\n", 3);
                }
                Format::Csv => {
                    push_stamp(&mut line, r.t);
                    push_piece(&mut line, head);
                    let open = line.len();
                    let repeat = last.lookup(r.data);
                    if let Repeat::Text(t) = repeat {
                        line.put(t);
                    } else {
                        m.decode_each(r.data, |i, v| {
                            let Some(name) = signals.get(i) else {
                                return;
                            };
                            match choices.then(|| choice(m, r.data, i)).flatten() {
                                Some(t) => {
                                    line.put_with(|b| push_csv_choice(b, m, i, t));
                                }
                                None => push_named_value(&mut line, values, name, v),
                            }
                        })?;
                        if let Repeat::Keep = repeat {
                            last.keep(line.written_since(open));
                        }
                    }
                    line.push(b'\n');
                }
            }
            let end = line.end();
            if self.buf.end_line(end) {
                break;
            }
            self.buf.grow();
        }
        if self.buf.len() >= FLUSH_AT {
            self.buf.write_to(&mut self.out)?;
        }
        Ok(())
    }

    /// [`Self::row`] for a frame of message `message` (an index into [`Dbc::messages`]).
    pub fn frame(&mut self, f: &CanFrame, message: usize) -> Result<(), RowError> {
        let bus = self.bus(f.bus.as_bytes());
        let row = Row {
            t: Stamp::Seconds(f.t),
            bus,
            message,
            data: f.data(),
        };
        self.row(&row)
    }

    /// Writes what is buffered and flushes the output; returns it.
    pub fn finish(mut self) -> io::Result<W> {
        self.buf.write_to(&mut self.out)?;
        self.out.flush()?;
        Ok(self.out)
    }
}

fn message_text(m: &Message, format: Format) -> MessageText<'_> {
    let mut head = Vec::new();
    let signals = match format {
        Format::Csv => {
            // Hex as candump writes ids: 3 digits for 11-bit ids, 8 for 29-bit ones.
            if m.extended() {
                head.extend_from_slice(format!(",{:08X},", m.id()).as_bytes());
            } else {
                head.extend_from_slice(format!(",{:03X},", m.id()).as_bytes());
            }
            head.extend_from_slice(m.name().as_bytes());
            m.signals()
                .iter()
                .map(|s| Piece::new(format!(",{}=", s.name()).as_bytes()))
                .collect()
        }
        Format::Jsonl => {
            head.extend_from_slice(format!(",\"id\":{},\"message\":", m.id()).as_bytes());
            push_json_str(&mut head, m.name());
            head.extend_from_slice(b",\"signals\":");
            m.signals()
                .iter()
                .map(|s| {
                    let mut t = vec![b','];
                    push_json_str(&mut t, s.name());
                    t.push(b':');
                    Piece::new(&t)
                })
                .collect()
        }
    };
    MessageText {
        message: m,
        head: head.into(),
        signals,
        last: LastPayload::default(),
    }
}

#[inline]
fn push_stamp(buf: &mut Line<'_>, t: Stamp) {
    match t {
        Stamp::Candump(digits) => push_candump_stamp(buf, digits),
        Stamp::Seconds(t) => {
            buf.put_with(|b| push_fixed6(b, t));
        }
    }
}

/// The value-table name of signal `i` in `data`, when it has one (asked only with
/// `--choices`: the test of the flag stays in the writer's loop, without a call per value).
fn choice<'m>(m: &'m Message, data: &[u8], i: usize) -> Option<&'m str> {
    let s = m.signals().get(i)?;
    if s.value_names().is_empty() {
        return None;
    }
    s.raw_bits(data).and_then(|b| s.value_name(s.raw_value(b)))
}

/// `,"NAME=text"` with the text's quotes doubled.
fn push_csv_choice(buf: &mut Vec<u8>, m: &Message, i: usize, text: &str) {
    let name = m.signals().get(i).map_or("", |s| s.name());
    buf.extend_from_slice(b",\"");
    buf.extend_from_slice(name.as_bytes());
    buf.push(b'=');
    for (k, part) in text.split('"').enumerate() {
        if k > 0 {
            buf.extend_from_slice(b"\"\"");
        }
        buf.extend_from_slice(part.as_bytes());
    }
    buf.push(b'"');
}

/// Appends `s` as a JSON string: `"` and `\` escaped, control characters as `\n`, `\r`, `\t`
/// or `\u00XX`, everything else (including non-ASCII) as is.
pub fn push_json_str(buf: &mut Vec<u8>, s: &str) {
    buf.push(b'"');
    let bytes = s.as_bytes();
    let mut start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        let esc: &[u8] = match b {
            b'"' => b"\\\"",
            b'\\' => b"\\\\",
            b'\n' => b"\\n",
            b'\r' => b"\\r",
            b'\t' => b"\\t",
            0..=0x1F => b"",
            _ => continue,
        };
        buf.extend_from_slice(&bytes[start..i]);
        if esc.is_empty() {
            const HEX: &[u8; 16] = b"0123456789abcdef";
            buf.extend_from_slice(b"\\u00");
            buf.push(HEX[usize::from(b >> 4)]);
            buf.push(HEX[usize::from(b & 0xF)]);
        } else {
            buf.extend_from_slice(esc);
        }
        start = i + 1;
    }
    buf.extend_from_slice(&bytes[start..]);
    buf.push(b'"');
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Short and long (> 32-byte pieces) names, an extended id, a multiplexed message, signed,
    /// scaled and IEEE signals, value tables.
    const DBC: &str = r#"VERSION ""

BU_: A

BO_ 464 WHEEL_SPEEDS: 8 A
 SG_ WHEEL_SPEED_FR : 7|16@0+ (0.01,-67.67) [0|250] "kph" A
 SG_ WHEEL_SPEED_FL : 23|16@0+ (0.01,-67.67) [0|250] "kph" A
 SG_ GEAR : 32|3@1+ (1,0) [0|7] "" A

BO_ 2566844926 A_MESSAGE_WITH_A_RATHER_LONG_NAME_FOR_ITS_PIECE: 8 A
 SG_ A_SIGNAL_NAME_LONGER_THAN_THIRTY_TWO_BYTES : 0|12@1- (0.5,0) [-1024|1023] "" A
 SG_ F : 32|32@1- (1,0) [0|0] "" A

BO_ 2 MUXED: 3 A
 SG_ S M : 0|2@1+ (1,0) [0|3] "" A
 SG_ P0 m0 : 8|8@1- (0.1,0) [0|0] "" A
 SG_ P1 m1 : 8|16@1+ (1,0) [0|0] "" A

VAL_ 464 GEAR 0 "P" 1 "R, back" 2 "N" ;
SIG_VALTYPE_ 2566844926 F : 1;
"#;

    /// The 16 digits of `us` (`{us:016}`) as [`Stamp::Candump`] holds them.
    fn digit_words(us: u64) -> [u64; 2] {
        let digits = format!("{us:016}").into_bytes();
        let word = |k: usize| u64::from_le_bytes(digits[k..k + 8].try_into().unwrap());
        [word(0), word(8)]
    }

    /// The line by `format!` and serde_json, as the module doc describes it.
    fn reference(
        format: Format,
        choices: bool,
        t: f64,
        bus: &str,
        m: &Message,
        data: &[u8],
        values: &[(usize, f64)],
    ) -> String {
        let named = |i: usize| {
            let s = &m.signals()[i];
            choices
                .then(|| choice(m, data, i))
                .flatten()
                .map(|t| (s.name(), t))
        };
        match format {
            Format::Csv => {
                let id = if m.extended() {
                    format!("{:08X}", m.id())
                } else {
                    format!("{:03X}", m.id())
                };
                let mut line = format!("{t:.6},{bus},{id},{}", m.name());
                for &(i, v) in values {
                    match named(i) {
                        Some((name, text)) => {
                            line += &format!(",\"{name}={}\"", text.replace('"', "\"\""))
                        }
                        None => line += &format!(",{}={v}", m.signals()[i].name()),
                    }
                }
                line + "\n"
            }
            Format::Jsonl => {
                let json = |s: &str| serde_json::to_string(s).unwrap();
                let signals: Vec<String> = values
                    .iter()
                    .map(|&(i, v)| {
                        let value = match named(i) {
                            Some((_, text)) => json(text),
                            None if v.is_finite() => format!("{v}"),
                            None => "null".into(),
                        };
                        format!("{}:{value}", json(m.signals()[i].name()))
                    })
                    .collect();
                format!(
                    "{{\"t\":{t:.6},\"bus\":{},\"id\":{},\"message\":{},\"signals\":{{{}}}}}\n",
                    json(bus),
                    m.id(),
                    json(m.name()),
                    signals.join(",")
                )
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2_000))]

        /// Rows of random payloads on random buses, with candump-digit and plain timestamps,
        /// are the reference's lines, in both formats, with and without value names.
        #[test]
        fn rows_match_the_format_reference(
            frames in prop::collection::vec((0usize..3, any::<[u8; 8]>(), 0u64..4_000_000_000_000_000, any::<bool>(), 0usize..3, 0usize..12, 0u8..4), 1..30),
            csv in any::<bool>(),
            choices in any::<bool>(),
            small in any::<bool>(),
        ) {
            let dbc = Dbc::parse(DBC).unwrap();
            let format = if csv { Format::Csv } else { Format::Jsonl };
            let buses = ["can0", "vcan12", "a\"b\\c"];
            // A small buffer: lines overflow it, the buffer grows and they are written again.
            let capacity = if small { 7 } else { 2 * FLUSH_AT };
            let mut w = DecodedWriter::with_buffer(Vec::new(), &dbc, format, choices, capacity);
            let mut want = if csv { String::from_utf8(CSV_HEADER.to_vec()).unwrap() } else { String::new() };
            let mut values = Vec::new();
            // Each message's last payload: half of the frames repeat it (the writer copies
            // the text of a repeated payload, see `LastPayload`), some of them with
            // another length.
            let mut last: [Option<([u8; 8], usize)>; 3] = [None; 3];
            for (message, data, us, digits, bus, len, again) in frames {
                let m = &dbc.messages()[message];
                // Mostly whole payloads; lengths 0..=3 make some frames shorter than their
                // message (MUXED is 3 bytes, the others 8).
                let len = if len < 4 { len } else { 8 };
                let (data, len) = match (again, last[message]) {
                    (0 | 1, Some(prev)) => prev,
                    (2, Some((prev, _))) => (prev, len),
                    _ => (data, len),
                };
                last[message] = Some((data, len));
                let data = &data[..len];
                values.clear();
                let decodes = m.decode(data, &mut values).is_ok();
                let t = us as f64 / 1e6;
                let stamp = if digits {
                    Stamp::Candump(digit_words(us))
                } else {
                    Stamp::Seconds(t)
                };
                let b = w.bus(buses[bus].as_bytes());
                let got = w.row(&Row { t: stamp, bus: b, message, data });
                prop_assert_eq!(got.is_ok(), decodes);
                if decodes {
                    want += &reference(format, choices, t, buses[bus], m, data, &values);
                } else {
                    prop_assert!(matches!(got, Err(RowError::Decode(_))));
                }
            }
            prop_assert_eq!(String::from_utf8(w.finish().unwrap()).unwrap(), want);
        }
    }

    /// An output that keeps the size of every write it is given.
    struct Writes {
        bytes: Vec<u8>,
        sizes: Vec<usize>,
    }

    impl Write for Writes {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            self.bytes.extend_from_slice(buf);
            self.sizes.push(buf.len());
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    /// Across several flushes of the real threshold no line is lost, cut or repeated: the
    /// output is the reference's lines in order, handed over in writes of at least
    /// [`FLUSH_AT`] bytes each but the last, and each write ends at a line's end.
    #[test]
    fn lines_cross_the_flush_threshold_whole() {
        let dbc = Dbc::parse(DBC).unwrap();
        for format in [Format::Csv, Format::Jsonl] {
            let out = Writes {
                bytes: Vec::new(),
                sizes: Vec::new(),
            };
            let mut w = DecodedWriter::new(out, &dbc, format, false);
            let mut want = match format {
                Format::Csv => String::from_utf8(CSV_HEADER.to_vec()).unwrap(),
                Format::Jsonl => String::new(),
            };
            let bus = w.bus(b"can0");
            let m = &dbc.messages()[0];
            let mut values = Vec::new();
            // A few payloads in turn, none repeating the one before (see `LastPayload`).
            let mut x = 0x9E37_79B9_7F4A_7C15u64;
            let mut us = 1_533_226_488_193_115u64;
            while want.len() < 3 * FLUSH_AT + FLUSH_AT / 2 {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let data = x.to_le_bytes();
                us += 10_007;
                values.clear();
                m.decode(&data, &mut values).unwrap();
                w.row(&Row {
                    t: Stamp::Candump(digit_words(us)),
                    bus,
                    message: 0,
                    data: &data,
                })
                .unwrap();
                want += &reference(format, false, us as f64 / 1e6, "can0", m, &data, &values);
            }
            let out = w.finish().unwrap();
            assert_eq!(out.bytes.len(), want.len(), "{format:?}");
            assert!(
                out.bytes == want.as_bytes(),
                "{format:?}: output differs from the reference"
            );
            let (last, full) = out.sizes.split_last().unwrap();
            assert_eq!(full.len(), 3, "{format:?}: {:?}", out.sizes);
            assert!(
                full.iter()
                    .all(|&n| (FLUSH_AT..FLUSH_AT + 512).contains(&n)),
                "{:?}",
                out.sizes
            );
            assert!(*last > 0 && *last < FLUSH_AT);
            let mut at = 0;
            for n in &out.sizes {
                at += n;
                assert_eq!(out.bytes[at - 1], b'\n', "a write ends inside a line");
            }
        }
    }

    #[test]
    fn json_strings_escape_like_serde_json() {
        for s in [
            "WHEEL_SPEED_FL",
            "a\"b\\c",
            "line\nbreak\r\t",
            "\u{1}\u{1f}",
            "ünï €",
            "",
        ] {
            let mut b = Vec::new();
            push_json_str(&mut b, s);
            let text = String::from_utf8(b).unwrap();
            assert_eq!(serde_json::from_str::<String>(&text).unwrap(), s, "{text}");
        }
        let mut b = Vec::new();
        push_json_str(&mut b, "\u{1}");
        assert_eq!(b, b"\"\\u0001\"");
    }
}
