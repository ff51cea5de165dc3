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

use std::sync::Arc;

use super::candump::BusNames;
use super::frame::CanFrame;

/// Value of each byte as a hex digit, or [`NOT_HEX`].
static HEX_VALUE: [u8; 256] = hex_table();
const NOT_HEX: u8 = 0xFF;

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
#[derive(Debug, Clone, PartialEq)]
pub struct PlainLine<'a> {
    pub t: f64,
    pub iface: &'a [u8],
    pub id: u32,
    pub extended: bool,
    len: u8,
    data: [u8; 8],
}

impl PlainLine<'_> {
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// The frame, with the interface name taken from `names`.
    pub fn frame(&self, names: &mut BusNames) -> CanFrame {
        let bus = names.intern_ascii(self.iface);
        CanFrame::classic(self.t, bus, self.id, self.extended, self.data, self.len)
    }
}

/// Largest integer below which every integer is an exact double.
const EXACT: u64 = 1 << 53;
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
pub fn split_first(text: &[u8], max_len: usize) -> Option<(PlainLine<'_>, usize)> {
    let (p, rest) = fields(text)?;
    let newline = match rest {
        [b'\n', ..] => 1,
        [b'\r', b'\n', ..] => 2,
        _ => return None,
    };
    let content_len = text.len() - rest.len() + newline - 1;
    (content_len <= max_len).then_some((p, content_len + 1))
}

/// The fields of a line of the common shape at the start of `line`, and what follows the
/// payload (which ends at the first byte that does not continue it with a hex pair).
#[inline]
fn fields(line: &[u8]) -> Option<(PlainLine<'_>, &[u8])> {
    let rest = line.strip_prefix(b"(")?;
    let (t, close) = timestamp(rest)?;
    let rest = rest[close + 1..].strip_prefix(b" ")?;
    let sp = rest.iter().position(|&b| !b.is_ascii_graphic())?;
    let (iface, frame) = (&rest[..sp], rest[sp..].strip_prefix(b" ")?);
    if iface.is_empty() {
        return None;
    }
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
    let (data, len) = payload(hex)?;
    let p = PlainLine {
        t,
        iface,
        id,
        extended,
        len: len as u8,
        data,
    };
    Some((p, &hex[2 * len..]))
}

/// The whole hex bytes at the start of `hex` (at most 8) and their count; `None` for a ninth.
#[inline]
fn payload(hex: &[u8]) -> Option<([u8; 8], usize)> {
    // Most frames carry 8 bytes: 16 digits read into one integer without a per-pair exit.
    if let Some(digits) = hex.get(..16) {
        let (mut acc, mut bad) = (0u64, 0u8);
        for &c in digits {
            let v = HEX_VALUE[usize::from(c)];
            bad |= v;
            acc = (acc << 4) | u64::from(v & 0xF);
        }
        let ninth = hex
            .get(16)
            .is_some_and(|&c| HEX_VALUE[usize::from(c)] != NOT_HEX);
        if bad <= 0xF && !ninth {
            return Some((acc.to_be_bytes(), 8));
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
    Some((data, len))
}

/// The timestamp at the start of `text` (after the `(`) and the index of its `)`.
///
/// The digits are read once as one integer `N = secs·10^f + frac`; below 2^53 it is exact, and
/// `N / 10^f` is one correctly rounded division of two exact numbers: the double the decimal
/// parser returns. Other timestamps go to the reference parser.
#[inline]
fn timestamp(text: &[u8]) -> Option<(f64, usize)> {
    // candump writes `%010lu.%06lu`: that shape is read without a loop over its length.
    if let Some(&[s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, b'.', f0, f1, f2, f3, f4, f5, b')']) =
        text.get(..18)
    {
        let mut n = 0u64;
        let mut bad = false;
        for b in [
            s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, f0, f1, f2, f3, f4, f5,
        ] {
            let d = b.wrapping_sub(b'0');
            bad |= d > 9;
            n = n * 10 + u64::from(d);
        }
        if !bad && n < EXACT {
            return Some((n as f64 / 1e6, 17));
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
    Some((n as f64 / POW10[frac_len], i))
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
