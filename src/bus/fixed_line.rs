//! candump's own line, `(%010lu.%06lu) <iface> <id>#<hex pairs>`, checked against a template
//! one 8-byte word at a time.
//!
//! can-utils' `candump -L` writes every classic frame in exactly this shape, so in a real log
//! the first 20 bytes, `(ssssssssss.ffffff) `, are at fixed positions: three words, each
//! compared with a template that says per byte "a decimal digit" or "this character", replace
//! the field-by-field scan of [`super::plain_line`]. The interface name (up to 7 characters),
//! the id with its `#` and up to 16 payload digits are then one or two words each. On the ×10
//! RAV4 log this takes the split from ~280 to ~110 instructions a line (callgrind), and every
//! line of the log is split, including the 63 % that `dbc decode` then drops.
//!
//! [`fields`] gives exactly what the general split (`plain_line::general_fields`) gives, or
//! `None`, which sends the line to the general split: a shorter or longer timestamp, an
//! interface of 8 or more characters, an odd number of payload digits, a line so near the
//! end of the read buffer that its words do not fit, and anything malformed.
//! `tests::template_agrees_with_general_split` checks that on mutated candump lines.

use super::plain_line::{
    hex8_value, hex_value, lanes_in, le_word, Payload, PlainLine, Stamp, EXACT, HIGH, ONES,
};

/// Bytes from a line's start that the template reads at most: the timestamp words (0..24),
/// the interface word (20..28), the id word (at most 28..36) with its `#` (36), the payload
/// words (at most 37..53) and the byte after them (53). The line is taken as one array of
/// this size, checked once, so that the compiler can drop the bounds checks of the word loads
/// at positions it can bound (the interface is at most 7 bytes); a line with fewer bytes left
/// in the read buffer (the last one of the input or of a buffer) goes to the general split.
const WINDOW: usize = 54;

/// Template lane: any decimal digit.
const DIGIT: u8 = 0;
/// Template lane: not checked here (but must be ASCII).
const ANY: u8 = 1;

/// A template as the two constants [`matches`] uses: per byte, the value XORed in (`'0'` for
/// a digit, the character itself for a literal) and the bound the result must stay below
/// (10 for a digit, 1 for a literal), as `0x80 - bound` so that the bound shows in bit 7.
const fn template(lanes: [u8; 8]) -> (u64, u64) {
    let (mut xor, mut add) = (0u64, 0u64);
    let mut i = 0;
    while i < 8 {
        let (x, a) = match lanes[i] {
            DIGIT => (b'0', 0x80 - 10),
            ANY => (0, 0),
            c => (c, 0x80 - 1),
        };
        xor |= (x as u64) << (8 * i);
        add |= (a as u64) << (8 * i);
        i += 1;
    }
    (xor, add)
}

/// Bytes 0..8, 8..16, 16..24 of `(ssssssssss.ffffff) ifac`.
const T0: (u64, u64) = template([b'(', DIGIT, DIGIT, DIGIT, DIGIT, DIGIT, DIGIT, DIGIT]);
const T1: (u64, u64) = template([DIGIT, DIGIT, DIGIT, b'.', DIGIT, DIGIT, DIGIT, DIGIT]);
const T2: (u64, u64) = template([DIGIT, DIGIT, b')', b' ', ANY, ANY, ANY, ANY]);

/// Whether the 8 bytes of `w` fit the template. A byte `c` in `'0'..='9'` is the only one
/// with `c ^ '0' < 10`, and `c ^ lit < 1` only for `c == lit`; with every byte ASCII the sums
/// stay below 0x100, so no lane carries into the next.
#[inline]
fn matches(w: u64, (xor, add): (u64, u64)) -> bool {
    (w | (w ^ xor).wrapping_add(add)) & HIGH == 0
}

/// 0x80 in each byte of `x` that is a hex digit of either case (non-ASCII bytes are not).
#[inline]
fn hex_lanes(x: u64) -> u64 {
    let low = x & !HIGH;
    let digit = lanes_in(low, b'0', b'9');
    // `| 0x20` maps 'A'..='F' (and only them and 'a'..='f') onto 'a'..='f'.
    let letter = lanes_in(low | (ONES * 0x20), b'a', b'f');
    (digit | letter) & !x
}

/// The fields of a line of candump's own shape at the start of `line`, and what follows the
/// payload; `None` for any other line (see the module doc).
///
/// Inlined into the reader's loop (through `plain_line::split_first`): called, its ~80-byte
/// result went through memory and its prologue saved six registers, ≈ 40 of its ≈ 220
/// instructions a line (callgrind).
#[inline(always)]
pub(super) fn fields(line: &[u8]) -> Option<(PlainLine<'_>, &[u8])> {
    rest(head(line)?)
}

/// The timestamp and interface of a line of candump's own shape, checked (see [`head`]).
pub(super) struct Head<'a> {
    w: &'a [u8; WINDOW],
    line: &'a [u8],
    stamp: Stamp,
    pub iface: &'a [u8],
}

impl Head<'_> {
    /// Where the line's `\n` is (its offset from the line's start), looked for in the
    /// window a word at a time after the interface (a classic frame's line ends inside it)
    /// and by `memchr` past it; `None` when the text has none.
    #[inline(always)]
    pub(super) fn newline(&self) -> Option<usize> {
        let mut at = 21 + self.iface.len();
        while at + 8 <= WINDOW {
            let x = le_word(self.w, at)? ^ (ONES * u64::from(b'\n'));
            // The lowest lane flagged is the first zero lane of `x` (a borrow only flags
            // lanes above a zero one).
            let zero = x.wrapping_sub(ONES) & !x & HIGH;
            if zero != 0 {
                return Some(at + (zero.trailing_zeros() / 8) as usize);
            }
            at += 8;
        }
        Some(at + memchr::memchr(b'\n', self.line.get(at..)?)?)
    }
}

/// The first part of [`fields`]: the timestamp words and the interface name; `None` sends
/// the line to the general split.
#[inline(always)]
pub(super) fn head(line: &[u8]) -> Option<Head<'_>> {
    let w: &[u8; WINDOW] = line.first_chunk()?;
    let (a, b, c) = (le_word(w, 0)?, le_word(w, 8)?, le_word(w, 16)?);
    if !(matches(a, T0) && matches(b, T1) && matches(c, T2)) {
        return None;
    }
    // The 16 digits as plain_line keeps them: seconds 0..8, then seconds 8..10 and the
    // fraction.
    let head = (a >> 8) | (b << 56);
    let tail = ((b >> 8) & 0xFFFF) | ((b >> 32) << 16) | ((c & 0xFFFF) << 48);
    let stamp = Stamp::Micros(head, tail);
    // Only a first digit 9 can reach 2^53 µs (where the general split decides).
    if w[1] == b'9' && stamp.micros()? >= EXACT {
        return None;
    }

    // Interface: graphic ASCII up to the first other byte, which must be a space.
    let d = le_word(w, 20)?;
    let graphic = lanes_in(d & !HIGH, 0x21, 0x7E) & !d;
    let ends = !graphic & HIGH;
    let iface_len = (ends.trailing_zeros() / 8) as usize;
    if ends == 0 || iface_len == 0 || w.get(20 + iface_len) != Some(&b' ') {
        return None;
    }
    let iface = w.get(20..20 + iface_len)?;
    Some(Head {
        w,
        line,
        stamp,
        iface,
    })
}

/// The rest of [`fields`] after [`head`]: id and payload.
#[inline(always)]
pub(super) fn rest(h: Head<'_>) -> Option<(PlainLine<'_>, &[u8])> {
    let Head {
        w,
        line,
        stamp,
        iface,
    } = h;
    let iface_len = iface.len();

    // Id: 3 hex digits and `#`, or 8 and `#` (as the general split, 3 is tried first).
    let at = 21 + iface_len;
    let e = le_word(w, at)?;
    let (id, extended, data_at) = if (e >> 24) & 0xFF == u64::from(b'#') {
        // Three digits by table: fewer instructions than the word's lanes, and a digit's
        // value above 0xF (`NOT_HEX`) shows in the or of the three.
        let [c0, c1, c2, ..] = e.to_le_bytes();
        let (d0, d1, d2) = (hex_value(c0), hex_value(c1), hex_value(c2));
        if (d0 | d1 | d2) > 0xF {
            return None;
        }
        let id = (u32::from(d0) << 8) | (u32::from(d1) << 4) | u32::from(d2);
        if id > 0x7FF {
            return None;
        }
        (id, false, at + 4)
    } else if w.get(at + 8) == Some(&b'#') && hex_lanes(e) == HIGH {
        // The first pair is the most significant byte.
        let id = hex8_value(e).swap_bytes();
        if id > 0x1FFF_FFFF {
            return None;
        }
        (id, true, at + 9)
    } else {
        return None;
    };

    // Payload: the run of hex digits in the next 16 bytes, which must be whole pairs and
    // end there (a ninth byte is left to the general split).
    let (p0, p1) = (le_word(w, data_at)?, le_word(w, data_at + 8)?);
    let (h0, h1) = (hex_lanes(p0), hex_lanes(p1));
    let digits = if h0 != HIGH {
        ((!h0 & HIGH).trailing_zeros() / 8) as usize
    } else if h1 != HIGH {
        8 + ((!h1 & HIGH).trailing_zeros() / 8) as usize
    } else {
        match w.get(data_at + 16) {
            Some(c) if !c.is_ascii_hexdigit() => 16,
            _ => return None,
        }
    };
    if digits % 2 == 1 {
        return None;
    }
    let p = PlainLine {
        iface,
        id,
        extended,
        stamp,
        payload: Payload::Digits(p0, p1, (digits / 2) as u8),
    };
    Some((p, line.get(data_at + digits..)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::plain_line::{general_fields, general_head};
    use proptest::prelude::*;

    /// candump lines and near misses of each field, followed by more text (a next line) so
    /// that the template's words fit.
    fn arb_text() -> impl Strategy<Value = String> {
        let ts = prop_oneof![
            4 => (0u64..10_000_000_000, 0u32..1_000_000).prop_map(|(s, f)| format!("{s:010}.{f:06}")),
            1 => (9_007_199_254u64..9_999_999_999, 0u32..1_000_000).prop_map(|(s, f)| format!("{s:010}.{f:06}")),
            1 => "[0-9]{9,11}[.,:][0-9/:a]{5,7}",
            1 => Just("1.5".to_string()),
        ];
        let iface = prop_oneof![
            Just("can0".to_string()),
            Just("vcan12".to_string()),
            "[a-z0-9\"\\\\]{1,9}",
            "[a-z0-9\t\u{a0}\u{7f}]{0,4}",
        ];
        let id = prop_oneof![
            "[0-9A-Fa-f]{3}",
            "[0-9A-Fa-f]{8}",
            "[0-7][0-9A-F]{2}",
            "[01][0-9A-F]{7}",
            "[0-9A-Fa-fgG/:@`]{2,9}",
        ];
        let data = prop_oneof![
            "([0-9A-Fa-f]{2}){0,8}",
            "([0-9A-Fa-f]{2}){8,9}",
            "[0-9A-Fa-f]{1,17}",
            "[0-9A-Fa-f/:@G`g\u{10}\u{7f}\u{b0}]{0,17}",
        ];
        let sep = prop::sample::select(vec![" ", " ", " ", "  ", "\t"]);
        let tail = prop::sample::select(vec!["\n", "\r\n", " \n", "#", ".1", "\n"]);
        let next = prop::sample::select(vec![
            "(1533226488.193115) can0 123#00\n",
            "(1.0) can0 123#00\n",
            "",
            "\n",
            "ABCDEF0123456789ABCDEF",
        ]);
        (ts, sep, iface, id, data, tail, next).prop_map(|(ts, sep, iface, id, data, tail, next)| {
            format!("({ts}){sep}{iface} {id}#{data}{tail}{next}")
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        /// Whatever timestamp and interface the template takes, the general split takes
        /// (what a one-interface reader skips a line by), and the window's newline search
        /// finds the text's first newline.
        #[test]
        fn head_agrees_with_general_head(text in arb_text()) {
            if let Some(h) = head(text.as_bytes()) {
                let general = general_head(text.as_bytes()).map(|(_, iface, _)| iface);
                prop_assert_eq!(general, Some(h.iface), "{:?}", text);
                prop_assert_eq!(h.newline(), memchr::memchr(b'\n', text.as_bytes()), "{:?}", text);
            }
        }

        /// Whatever the template takes, the general split takes with the same fields and the
        /// same remainder.
        #[test]
        fn template_agrees_with_general_split(text in arb_text()) {
            if let Some((p, rest)) = fields(text.as_bytes()) {
                let general = general_fields(text.as_bytes());
                prop_assert_eq!(Some((p, rest)), general, "{:?}", text);
            }
        }
    }

    /// The template takes the lines candump writes (so the test above compares something),
    /// when [`WINDOW`] bytes from the line's start are in the buffer (the next line's, here).
    #[test]
    fn template_takes_candump_lines() {
        const NEXT: &str = "(1533226488.193115) can0 1D0#";
        for line in [
            "(1533226488.193115) can0 1D0#0102030405060708\n",
            "(1533226488.193115) can1 2E4#0102\n(1533226488.193",
            "(0000000001.000000) vcan12 12345678#\r\n(1533226488.1931",
            "(1533226488.193115) can0 7ff#aBcDeF\n(1533226488.1931",
            "(8999999999.999999) can0 000#0000000000000000\n",
        ] {
            let line = format!("{line}{NEXT}");
            let got = fields(line.as_bytes());
            assert!(got.is_some(), "{line:?}");
            assert_eq!(got, general_fields(line.as_bytes()), "{line:?}");
        }
        for line in [
            "(1533226488.19311) can0 1D0#01\n1234567890123456",
            "(1533226488.193115) can0 800#01\n1234567890123456",
            "(1533226488.193115) can0 1D0#012\n1234567890123456",
            "(1533226488.193115) abcdefgh 1D0#01\n1234567890123456",
            "(9999999999.999999) can0 1D0#01\n1234567890123456",
        ] {
            let line = format!("{line}{NEXT}");
            assert!(fields(line.as_bytes()).is_none(), "{line:?}");
        }
        // A whole line, but fewer than WINDOW bytes left: for the general split.
        let last = "(1533226488.193115) can0 1D0#0102030405060708\n";
        assert!(last.len() < WINDOW && fields(last.as_bytes()).is_none());
        assert!(general_fields(last.as_bytes()).is_some());
    }
}
