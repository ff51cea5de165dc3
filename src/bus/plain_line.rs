//! The common candump `-L` line, `(<secs>.<frac>) <iface> <id>#<hex pairs>`, split straight
//! from its bytes in one pass.
//!
//! Nearly every line of a real log has this shape: single spaces, a 3- or 8-digit id, a
//! classic payload of whole hex bytes, an ASCII interface name, optionally `\r` or spaces at
//! the end. [`split`] reads such a line without UTF-8 validation, `trim`, `split_once` or a
//! second pass of the timestamp through the decimal parser, and gives its fields *before* a
//! [`CanFrame`] is built, so that a reader can drop frames of other buses or unknown ids
//! without building them. Anything else (CAN FD, remote and error frames, dotted payloads, a
//! direction column, comments, non-ASCII names, timestamps the integer reading cannot do
//! exactly, malformed lines) gives `None` and is left to the reference parser
//! ([`super::candump::parse_line_with`]), which accepts every line [`split`] accepts, with
//! the same frame (`candump::tests::plain_fast_path_agrees` checks it on mutated lines).
//!
//! The two long fields, candump's 16-digit timestamp and an 8-byte payload, are checked 8
//! characters at a time in a u64 (bytewise range tests with carries kept inside each byte),
//! and their values are only computed for lines that are kept: on the ×10 RAV4 log 63 % of
//! the lines are another bus or an id the DBC lacks, and this reading takes the per-line cost
//! from ~1,200 to ~1,000 instructions (callgrind). `tests::hex8_matches_table` and
//! `tests::dec8_matches_parse` check the word reading against per-character reading.
//! Lines in candump's exact output shape are split first by [`super::fixed_line`], which
//! checks the fixed positions of that shape a word at a time and gives the same fields as the
//! scan here ([`general_fields`]) or leaves the line to it.

use std::sync::Arc;

use super::candump::BusNames;
use super::fixed_line;
use super::frame::CanFrame;

/// Value of each byte as a hex digit, or [`NOT_HEX`].
static HEX_VALUE: [u8; 256] = hex_table();
const NOT_HEX: u8 = 0xFF;

/// The value of hex digit `c`; above 0xF ([`NOT_HEX`]) for any other byte.
#[inline]
pub(super) fn hex_value(c: u8) -> u8 {
    HEX_VALUE[usize::from(c)]
}

const fn hex_table() -> [u8; 256] {
    let mut t = [NOT_HEX; 256];
    let mut i = 0;
    while i < 10 {
        t[b'0' as usize + i] = i as u8;
        i += 1;
    }
    let mut i = 0;
    while i < 6 {
        t[b'a' as usize + i] = 10 + i as u8;
        t[b'A' as usize + i] = 10 + i as u8;
        i += 1;
    }
    t
}

/// The fields of a line of the common shape. `iface` is ASCII (graphic characters only).
///
/// The timestamp and the payload are checked when the line is split but their values are
/// only computed when asked for: most lines of a two-bus log are dropped for their bus or id
/// and never need them.
#[derive(Debug, Clone)]
pub struct PlainLine<'a> {
    pub iface: &'a [u8],
    pub id: u32,
    pub extended: bool,
    pub(super) stamp: Stamp,
    pub(super) payload: Payload,
}

/// A checked timestamp.
#[derive(Debug, Clone, Copy)]
pub(super) enum Stamp {
    /// candump's `%010lu.%06lu` as two words of 8 digits ([`dec8`]) whose 16-digit number of
    /// microseconds is below [`EXACT`].
    Micros(u64, u64),
    Value(f64),
}

impl Stamp {
    /// The number of microseconds of a [`Stamp::Micros`].
    #[inline]
    pub(super) fn micros(self) -> Option<u64> {
        match self {
            Stamp::Micros(hi, lo) => Some(dec8_value(hi) * 100_000_000 + dec8_value(lo)),
            Stamp::Value(_) => None,
        }
    }
}

/// A checked payload.
#[derive(Debug, Clone, Copy)]
pub(super) enum Payload {
    /// `len` bytes (at most 8) as the hex digits of two words ([`hex8`]); the digits past
    /// `2 * len` are not hex digits and are ignored.
    Digits(u64, u64, u8),
    Bytes {
        len: u8,
        data: [u8; 8],
    },
}

impl PlainLine<'_> {
    pub fn t(&self) -> f64 {
        match self.stamp {
            // Below 2^53 the integer is exact and one correctly rounded division gives the
            // double the decimal parser returns.
            Stamp::Micros(hi, lo) => (dec8_value(hi) * 100_000_000 + dec8_value(lo)) as f64 / 1e6,
            Stamp::Value(t) => t,
        }
    }

    /// The 16 digits of a timestamp in candump's `%010lu.%06lu` (seconds and microseconds,
    /// without the dot) as two little-endian words of 8 digits, for printing it without
    /// arithmetic; `None` for other timestamps.
    #[inline]
    pub fn stamp_digits(&self) -> Option<[u64; 2]> {
        match self.stamp {
            Stamp::Micros(hi, lo) => Some([hi, lo]),
            Stamp::Value(_) => None,
        }
    }

    /// The payload bytes (the first `len` of `data`) as `(data, len)`.
    #[inline]
    pub fn data(&self) -> ([u8; 8], u8) {
        match self.payload {
            Payload::Digits(a, b, len) => {
                // Lanes past the digits hold other bytes, whose values are masked off.
                let word = u64::from(hex8_value(a)) | u64::from(hex8_value(b)) << 32;
                let mask = u64::MAX.checked_shr(64 - 8 * u32::from(len)).unwrap_or(0);
                ((word & mask).to_le_bytes(), len)
            }
            Payload::Bytes { len, data } => (data, len),
        }
    }

    /// Writes [`Self::frame`] over `frame`, whose bus name is kept when it is this line's
    /// (names are interned, so it is then the `Arc` `names` would give).
    #[inline]
    pub fn fill(&self, frame: &mut CanFrame, names: &mut BusNames) {
        if !same_name(frame.bus.as_bytes(), self.iface) {
            frame.bus = names.intern_ascii(self.iface);
        }
        let (data, len) = self.data();
        frame.set_classic(self.t(), self.id, self.extended, data, len);
    }

    /// The frame, with the interface name taken from `names`.
    pub fn frame(&self, names: &mut BusNames) -> CanFrame {
        let bus = names.intern_ascii(self.iface);
        let (data, len) = self.data();
        CanFrame::classic(self.t(), bus, self.id, self.extended, data, len)
    }
}

/// Lines are equal when their fields are, however they were checked.
impl PartialEq for PlainLine<'_> {
    fn eq(&self, other: &Self) -> bool {
        (
            self.iface,
            self.id,
            self.extended,
            self.t().to_bits(),
            self.data(),
        ) == (
            other.iface,
            other.id,
            other.extended,
            other.t().to_bits(),
            other.data(),
        )
    }
}

/// `a == b` for short names, which is every interface name: a call to `memcmp` (or a byte
/// loop, ~60 instructions a line in callgrind) costs more than the compare of a 4-byte name.
/// A name of 4 to 8 bytes is its first 4 and its last 4 bytes (overlapping when shorter than
/// 8), one of 1 to 3 bytes its first, middle and last byte; longer names go to `==`.
/// `tests::same_name_is_equality` compares with `==`.
#[inline]
pub fn same_name(a: &[u8], b: &[u8]) -> bool {
    let n = a.len();
    if n != b.len() {
        return false;
    }
    match (a, b) {
        (&[a0, .., an], &[b0, .., bn]) if n <= 3 => (a0, a[n / 2], an) == (b0, b[n / 2], bn),
        _ if (4..=8).contains(&n) => ends_u32(a) == ends_u32(b),
        _ => a == b,
    }
}

/// The first and the last 4 bytes of a name of at least 4 bytes, as two words.
#[inline]
fn ends_u32(s: &[u8]) -> (Option<[u8; 4]>, Option<[u8; 4]>) {
    let (first, last) = (s.first_chunk::<4>(), s.last_chunk::<4>());
    (first.copied(), last.copied())
}

/// Largest integer below which every integer is an exact double.
pub(super) const EXACT: u64 = 1 << 53;
const POW10: [f64; 10] = [1.0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9];

/// Splits one line (without its `\n`; trailing `\r` or spaces are allowed) of the common
/// shape; `None` for any other line.
pub fn split(line: &[u8]) -> Option<PlainLine<'_>> {
    match fields(line.trim_ascii_end())? {
        (p, []) => Some(p),
        _ => None,
    }
}

/// [`split`] for the line at the start of `text`, when the payload is followed by `\n` or
/// `\r\n` and the line is at most `max_len` bytes long (without the newline). Returns the
/// fields and the length of the line including its newline. This saves the reader a separate
/// search for the newline; a `None` sends the line to [`split`] or the reference parser.
#[inline(always)]
pub fn split_first(text: &[u8], max_len: usize) -> Option<(PlainLine<'_>, usize)> {
    match split_first_of(text, max_len, None)? {
        First::Line(p, len) => Some((p, len)),
        First::Skipped(_) => None,
    }
}

/// What [`split_first_of`] found at the start of a text.
pub enum First<'a> {
    /// A line of the common shape and its length with the newline, as [`split_first`].
    Line(PlainLine<'a>, usize),
    /// A line of another interface than the one asked for: its length with the newline.
    /// Only its timestamp and interface were checked.
    Skipped(usize),
}

/// [`split_first`], and with `only` a line that begins `(<timestamp>) <interface> ` with
/// another interface is skipped once its interface is read (by the template of
/// [`fixed_line`], or by the general scan for other shapes): its id and payload are not
/// checked.
#[inline(always)]
pub fn split_first_of<'a>(
    text: &'a [u8],
    max_len: usize,
    only: Option<&[u8]>,
) -> Option<First<'a>> {
    // Every line of the log passes here: inlined into the reader's loop, the ~80-byte fields
    // are not returned through memory twice (callgrind: ~60 instructions a line).
    let head = fixed_line::head(text);
    if let Some(only) = only {
        let nl = match &head {
            Some(h) if !same_name(only, h.iface) => Some(h.newline()),
            Some(_) => None,
            None => general_head(text)
                .filter(|(_, iface, _)| !same_name(only, iface))
                .map(|_| memchr::memchr(b'\n', text)),
        };
        if let Some(nl) = nl {
            let nl = nl?;
            return (nl <= max_len).then_some(First::Skipped(nl + 1));
        }
    }
    let (p, rest) = match head.and_then(fixed_line::rest) {
        Some(f) => f,
        None => general_fields(text)?,
    };
    let newline = match rest {
        [b'\n', ..] => 1,
        [b'\r', b'\n', ..] => 2,
        _ => return None,
    };
    let content_len = text.len() - rest.len() + newline - 1;
    (content_len <= max_len).then_some(First::Line(p, content_len + 1))
}

/// The fields of a line of the common shape at the start of `line`, and what follows the
/// payload (which ends at the first byte that does not continue it with a hex pair).
#[inline]
fn fields(line: &[u8]) -> Option<(PlainLine<'_>, &[u8])> {
    // candump's own shape by template words; every other shape by the scan below.
    fixed_line::fields(line).or_else(|| general_fields(line))
}

/// The timestamp and interface at the start of `line` (`(<secs>.<frac>) <iface> `), and
/// what follows the interface's space, by a scan of each field.
#[inline]
pub(super) fn general_head(line: &[u8]) -> Option<(Stamp, &[u8], &[u8])> {
    let rest = line.strip_prefix(b"(")?;
    let (stamp, close) = timestamp(rest)?;
    let rest = rest.get(close + 1..)?.strip_prefix(b" ")?;
    let sp = rest.iter().position(|&b| !b.is_ascii_graphic())?;
    let (iface, frame) = (&rest[..sp], rest[sp..].strip_prefix(b" ")?);
    if iface.is_empty() {
        return None;
    }
    Some((stamp, iface, frame))
}

/// The interface of a line that starts as the common shape does, `(<secs>.<frac>) <iface> `,
/// whatever follows it: what a reader told to keep one interface
/// ([`super::candump::CandumpReader::only_interface`]) reads of another interface's line.
#[inline(always)]
pub fn line_iface(line: &[u8]) -> Option<&[u8]> {
    match fixed_line::head(line) {
        Some(h) => Some(h.iface),
        None => general_head(line).map(|(_, iface, _)| iface),
    }
}

/// [`fields`] by a scan of each field in turn.
#[inline]
pub(super) fn general_fields(line: &[u8]) -> Option<(PlainLine<'_>, &[u8])> {
    let (stamp, iface, frame) = general_head(line)?;
    // No hex digit is a '#', so the first '#' is at 3 or 8 exactly when the id has 3 or 8
    // digits (the digits are checked below).
    let (id_text, hex) = if frame.get(3) == Some(&b'#') {
        (&frame[..3], &frame[4..])
    } else if frame.get(8) == Some(&b'#') {
        (&frame[..8], &frame[9..])
    } else {
        return None;
    };
    let extended = id_text.len() == 8;
    let mut id = 0u32;
    for &c in id_text {
        let v = HEX_VALUE[usize::from(c)];
        if v == NOT_HEX {
            return None;
        }
        id = (id << 4) | u32::from(v);
    }
    // Above these the reference parser sees an error frame (CAN_ERR_FLAG) or an error.
    let id_max = if extended { 0x1FFF_FFFF } else { 0x7FF };
    if id > id_max {
        return None;
    }
    let (payload, len) = payload(hex)?;
    let p = PlainLine {
        iface,
        id,
        extended,
        stamp,
        payload,
    };
    Some((p, &hex[2 * len..]))
}

/// The whole hex bytes at the start of `hex` (at most 8) and their count; `None` for a ninth.
#[inline]
fn payload(hex: &[u8]) -> Option<(Payload, usize)> {
    // Most frames carry 8 bytes: 16 digits checked as two words, 8 digits at a time.
    if let (Some(a), Some(b)) = (le_word(hex, 0), le_word(hex, 8)) {
        let ninth = hex
            .get(16)
            .is_some_and(|&c| HEX_VALUE[usize::from(c)] != NOT_HEX);
        if is_hex8(a) && is_hex8(b) && !ninth {
            return Some((Payload::Digits(a, b, 8), 8));
        }
    }
    let mut data = [0u8; 8];
    let mut len = 0;
    while let Some(&[a, b]) = hex.get(2 * len..2 * len + 2) {
        let (hi, lo) = (HEX_VALUE[usize::from(a)], HEX_VALUE[usize::from(b)]);
        if (hi | lo) > 0xF {
            break;
        }
        // A ninth byte: not a classic frame.
        *data.get_mut(len)? = (hi << 4) | lo;
        len += 1;
    }
    Some((
        Payload::Bytes {
            len: len as u8,
            data,
        },
        len,
    ))
}

// Eight characters at a time ("SWAR"): a u64 holds 8 text bytes, the first in its low byte.
pub(super) const ONES: u64 = 0x0101_0101_0101_0101;
pub(super) const HIGH: u64 = 0x8080_8080_8080_8080;

/// `text[at..at + 8]` as a little-endian word.
#[inline]
pub(super) fn le_word(text: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(text.get(at..at + 8)?.try_into().ok()?))
}

/// 0x80 in each byte of `x` that lies in `lo..=hi`, 0 in the others; every byte of `x` must
/// be below 0x80, so that no lane's sum carries into the next.
#[inline]
pub(super) fn lanes_in(x: u64, lo: u8, hi: u8) -> u64 {
    let at_least_lo = x.wrapping_add(ONES * u64::from(0x80 - lo));
    let above_hi = x.wrapping_add(ONES * u64::from(0x7F - hi));
    at_least_lo & !above_hi & HIGH
}

/// Whether the 8 characters in `x` are hex digits.
#[inline]
fn is_hex8(x: u64) -> bool {
    let digit = lanes_in(x, b'0', b'9');
    x & HIGH == 0 && digit | hex_letters(x) == HIGH
}

/// 0x80 in each byte of `x` (all below 0x80) that is a hex letter of either case.
#[inline]
fn hex_letters(x: u64) -> u64 {
    // `| 0x20` maps 'A'..='F' (and only them and 'a'..='f') onto 'a'..='f'.
    lanes_in(x | (ONES * 0x20), b'a', b'f')
}

/// The 8 hex digits in `x` (checked by [`is_hex8`]) as 4 bytes, the first pair in the low
/// byte. Lanes above the digits may hold any bytes: no lane's result reaches a lower one.
#[inline]
pub(super) fn hex8_value(x: u64) -> u32 {
    // A digit's low nibble is its value for '0'..'9' and its value - 9 for either case of
    // 'a'..'f', which (of the hex digits) alone have bit 6 set.
    let nibbles = (x & (ONES * 0x0F)) + ((x >> 6) & ONES) * 9;
    // `n + (n << 12)` puts each pair's first nibble above its second: byte 2k + 1 of the
    // product is byte k of the payload (a lane above 15, past the digits, only spills
    // upwards).
    let bytes = (nibbles.wrapping_mul(0x1001) >> 8) & 0x00FF_00FF_00FF_00FF;
    // The bytes (at every other lane) together.
    let bytes = (bytes | (bytes >> 8)) & 0x0000_FFFF_0000_FFFF;
    (bytes | (bytes >> 16)) as u32
}

/// [`hex8_value`] of `x` when [`is_hex8`].
#[cfg(test)]
fn hex8(x: u64) -> Option<u32> {
    is_hex8(x).then(|| hex8_value(x))
}

/// Whether the 8 characters in `x` are decimal digits.
#[inline]
fn is_dec8(x: u64) -> bool {
    x & HIGH == 0 && lanes_in(x, b'0', b'9') == HIGH
}

/// The value of the 8 decimal digits in `x` (checked by [`is_dec8`]), the first in the low
/// byte.
#[inline]
fn dec8_value(x: u64) -> u64 {
    // Neighbouring lanes combined: 2 digits per 16 bits, 4 per 32 bits, then all 8
    // (the multiply-and-shift of simdjson's `parse_eight_digits_unrolled`).
    let x = ((x & (ONES * 0x0F)).wrapping_mul((10 << 8) | 1)) >> 8;
    let x = ((x & 0x00FF_00FF_00FF_00FF).wrapping_mul((100 << 16) | 1)) >> 16;
    ((x & 0x0000_FFFF_0000_FFFF).wrapping_mul((10_000 << 32) | 1)) >> 32
}

/// [`dec8_value`] of `x` when [`is_dec8`].
#[cfg(test)]
fn dec8(x: u64) -> Option<u64> {
    is_dec8(x).then(|| dec8_value(x))
}

/// The timestamp at the start of `text` (after the `(`) and the index of its `)`.
///
/// The digits are read once as one integer `N = secs·10^f + frac`; below 2^53 it is exact, and
/// `N / 10^f` is one correctly rounded division of two exact numbers: the double the decimal
/// parser returns. Other timestamps go to the reference parser.
#[inline]
fn timestamp(text: &[u8]) -> Option<(Stamp, usize)> {
    // candump writes `%010lu.%06lu`: that shape is checked as two words of 8 digits, the
    // first 8 digits of the seconds and then their last 2 followed by the 6 of the fraction.
    if let (Some(b'.'), Some(b')'), Some(head), Some(frac)) = (
        text.get(10),
        text.get(17),
        le_word(text, 0),
        le_word(text, 10),
    ) {
        let s8_s9 = u64::from(u16::from_le_bytes([text[8], text[9]]));
        let tail = s8_s9 | ((frac >> 8) & 0xFFFF_FFFF_FFFF) << 16;
        // A first digit below 9 keeps the microseconds below 9·10^15 < 2^53; after a 9 the
        // value decides.
        if is_dec8(head)
            && is_dec8(tail)
            && (text[0] < b'9' || dec8_value(head) * 100_000_000 + dec8_value(tail) < EXACT)
        {
            return Some((Stamp::Micros(head, tail), 17));
        }
    }
    let mut n: u64 = 0;
    let mut n_digits = 0usize;
    let mut dot = None;
    let mut i = 0;
    loop {
        let b = *text.get(i)?;
        let d = b.wrapping_sub(b'0');
        if d < 10 {
            n = n.wrapping_mul(10).wrapping_add(u64::from(d));
            n_digits += 1;
        } else if b == b'.' && dot.is_none() {
            dot = Some(i);
        } else if b == b')' {
            break;
        } else {
            return None;
        }
        i += 1;
    }
    let secs_len = dot.unwrap_or(i);
    let frac_len = i - secs_len - usize::from(dot.is_some());
    // The reference parser refuses more than 12 digits of seconds (year 33,658).
    if secs_len == 0 || secs_len > 12 || n_digits > 19 || n >= EXACT || frac_len >= POW10.len() {
        return None;
    }
    Some((Stamp::Value(n as f64 / POW10[frac_len]), i))
}

impl BusNames {
    /// [`Self::intern`] for an ASCII name given as bytes (other bytes are replaced).
    pub fn intern_ascii(&mut self, name: &[u8]) -> Arc<str> {
        match self.find_bytes(name) {
            Some(n) => n,
            None => self.intern(&String::from_utf8_lossy(name)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Bytes near the edges of the digit and letter ranges, and non-ASCII ones.
    fn edgy_byte() -> impl Strategy<Value = u8> {
        prop_oneof![
            prop::sample::select(b"0123456789abcdefABCDEF".to_vec()),
            prop::sample::select(b"/:@G`g\x10\x19\x30\x7f\x80\xb0\xc1\xe6\xff ".to_vec()),
            any::<u8>(),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        /// Eight characters at a time give the per-character table's bytes and refusals.
        #[test]
        fn hex8_matches_table(text in prop::array::uniform8(edgy_byte())) {
            let want: Option<Vec<u8>> = text
                .chunks(2)
                .map(|p| {
                    let (hi, lo) = (HEX_VALUE[usize::from(p[0])], HEX_VALUE[usize::from(p[1])]);
                    ((hi | lo) <= 0xF).then_some((hi << 4) | lo)
                })
                .collect();
            let got = hex8(u64::from_le_bytes(text)).map(|w| w.to_le_bytes().to_vec());
            prop_assert_eq!(got, want);
            // The whole pairs before the first other byte read the same whatever follows
            // (as `PlainLine::data` relies on).
            let pairs: Vec<u8> = text
                .chunks(2)
                .map_while(|p| {
                    let (hi, lo) = (HEX_VALUE[usize::from(p[0])], HEX_VALUE[usize::from(p[1])]);
                    ((hi | lo) <= 0xF).then_some((hi << 4) | lo)
                })
                .collect();
            let value = hex8_value(u64::from_le_bytes(text)).to_le_bytes();
            prop_assert_eq!(&value[..pairs.len()], &pairs[..]);
        }

        /// The word compare of names is `==`, for names of every length up to 12 that differ
        /// in one byte or in their length, or not at all.
        #[test]
        fn same_name_is_equality(a in prop::collection::vec(edgy_byte(), 0..12), flip in any::<prop::sample::Index>(), len in 0usize..12, how in 0u8..3) {
            let b = match how {
                0 => a.clone(),
                1 if !a.is_empty() => {
                    let mut b = a.clone();
                    let k = flip.index(a.len());
                    b[k] ^= 1 << (k % 8);
                    b
                }
                _ => a.iter().copied().cycle().take(len).collect(),
            };
            prop_assert_eq!(same_name(&a, &b), a == b, "{:?} {:?}", a, b);
        }

        /// Eight decimal digits at a time give `str::parse`'s value and refusals.
        #[test]
        fn dec8_matches_parse(text in prop::array::uniform8(prop_oneof![
            prop::sample::select(b"0123456789".to_vec()),
            edgy_byte(),
        ])) {
            let want = text
                .iter()
                .all(u8::is_ascii_digit)
                .then(|| std::str::from_utf8(&text).ok()?.parse::<u64>().ok())
                .flatten();
            prop_assert_eq!(dec8(u64::from_le_bytes(text)), want);
        }
    }
}
