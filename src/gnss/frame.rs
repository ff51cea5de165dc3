//! NMEA 0183 framing: one text line -> address + comma-separated fields, checksum verified.
//!
//! Owns only the envelope (`$<address>,<fields>*<hh>`), not the meaning of any field. The rules
//! follow gpsd's packet layer where the standard is silent:
//! - the sentence starts at the LAST `$` of the line, so a line that begins with a truncated
//!   sentence (serial resync) or with a logger's timestamp prefix still yields the complete one;
//! - the checksum is the XOR of every byte between `$` and `*`, two hex digits in either case;
//! - a sentence WITHOUT `*hh` is accepted (gpsd accepts it too; some old receivers and many
//!   simulators omit it) but reported as [`Checksum::Missing`] so callers can count it or, with
//!   `require_checksum`, reject it;
//! - the body must be printable ASCII and at most [`MAX_SENTENCE_LEN`] bytes. The standard says
//!   82, but survey receivers (Trimble, NovAtel) legitimately send ~100-byte GGAs with 8-digit
//!   minutes, so the limit only guards against run-away garbage.
//!
//! The `$`, `*` and `,` searches are byte searches: all three are ASCII, which never occurs
//! inside a multi-byte UTF-8 sequence, so a byte position is the char position `str::rfind` and
//! `str::split` find, without their per-char searcher (which was most of a replay's NMEA time:
//! ≈ 2.9 k instructions per line, callgrind). `tests::byte_search_framing_matches_str_framing`
//! checks it against the `str` methods on random lines.

use std::fmt;

/// Longest accepted sentence, `$` to the end of the checksum.
pub const MAX_SENTENCE_LEN: usize = 256;

/// Whether the sentence carried a checksum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Checksum {
    Valid,
    Missing,
}

/// One framed sentence, borrowing from the input line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame<'a> {
    /// Two-letter talker (`GP`, `GN`, `GL`, `GA`, `GB`, `BD`, `QZ`, ...); empty for proprietary
    /// sentences.
    pub talker: &'a str,
    /// Sentence formatter (`GGA`, `RMC`, ...), or the whole address of a proprietary sentence
    /// (`PASHR`, `PUBX`).
    pub kind: &'a str,
    /// Data fields after the address; empty fields are empty strings.
    pub fields: Fields<'a>,
    pub checksum: Checksum,
}

/// Why a line is not a usable sentence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameError {
    /// No `$` in the line.
    NoStart,
    TooLong(usize),
    /// A byte outside printable ASCII inside the sentence.
    NonPrintable,
    /// `*` not followed by exactly two hex digits.
    BadChecksumField,
    /// The checksum does not match the body.
    ChecksumMismatch {
        expected: u8,
        computed: u8,
    },
    /// Missing checksum while the caller requires one.
    ChecksumRequired,
    /// Address field empty, too short, or not upper-case alphanumeric.
    BadAddress,
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FrameError::NoStart => write!(f, "no '$' sentence start"),
            FrameError::TooLong(n) => write!(f, "sentence of {n} bytes exceeds {MAX_SENTENCE_LEN}"),
            FrameError::NonPrintable => write!(f, "non-printable byte in sentence"),
            FrameError::BadChecksumField => write!(f, "'*' not followed by two hex digits"),
            FrameError::ChecksumMismatch { expected, computed } => {
                write!(f, "checksum {expected:02X} but body gives {computed:02X}")
            }
            FrameError::ChecksumRequired => write!(f, "checksum missing"),
            FrameError::BadAddress => write!(f, "bad address field"),
        }
    }
}

const ONES: u64 = 0x0101_0101_0101_0101;
const HIGH: u64 = ONES * 0x80;

/// XOR checksum of a sentence body (the bytes between `$` and `*`).
///
/// Eight bytes at a time: the XOR of the body's words is, lane by lane, the XOR of every
/// eighth byte, so folding its 8 lanes gives the XOR of all bytes (a byte loop was ≈ 4
/// instructions a byte, 75 k sentences a 31-min log). `tests::word_checksum_is_byte_xor`.
pub fn checksum(body: &[u8]) -> u8 {
    let mut words = body.chunks_exact(8);
    let mut acc = 0u64;
    for w in &mut words {
        if let Ok(w) = <[u8; 8]>::try_from(w) {
            acc ^= u64::from_le_bytes(w);
        }
    }
    acc ^= acc >> 32;
    acc ^= acc >> 16;
    acc ^= acc >> 8;
    words.remainder().iter().fold(acc as u8, |a, b| a ^ b)
}

/// Whether every byte is printable ASCII (0x20..=0x7e), eight at a time: with no byte at or
/// above 0x80 (bit 7 of each lane), `b + 0x60` has bit 7 set exactly when `b >= 0x20` and
/// `b + 0x01` exactly when `b >= 0x7f`, and neither sum carries into the next lane. The
/// per-byte `all` was ≈ 14 instructions a byte (callgrind). `tests::word_printable_is_bytewise`.
fn printable(s: &[u8]) -> bool {
    let mut words = s.chunks_exact(8);
    for w in &mut words {
        let Ok(w) = <[u8; 8]>::try_from(w) else {
            return false;
        };
        let w = u64::from_le_bytes(w);
        let at_least_20 = w.wrapping_add(ONES * (0x80 - 0x20));
        let at_least_7f = w.wrapping_add(ONES); // + (0x80 - 0x7f) in each lane
        if (w | !at_least_20 | at_least_7f) & HIGH != 0 {
            return false;
        }
    }
    words.remainder().iter().all(|b| (0x20..=0x7e).contains(b))
}

fn hex_digit(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'A'..=b'F' => Some(b - b'A' + 10),
        b'a'..=b'f' => Some(b - b'a' + 10),
        _ => None,
    }
}

/// Frame one line (trailing CR/LF and surrounding whitespace allowed).
pub fn frame(line: &str, require_checksum: bool) -> Result<Frame<'_>, FrameError> {
    let line = line.trim();
    let start = memchr::memrchr(b'$', line.as_bytes()).ok_or(FrameError::NoStart)?;
    let sentence = &line[start + 1..];
    if sentence.len() + 1 > MAX_SENTENCE_LEN {
        return Err(FrameError::TooLong(sentence.len() + 1));
    }
    if !printable(sentence.as_bytes()) {
        return Err(FrameError::NonPrintable);
    }
    let (body, cs) = match memchr::memrchr(b'*', sentence.as_bytes()) {
        Some(star) => {
            let expected = checksum_field(&sentence.as_bytes()[star + 1..])?;
            let body = &sentence[..star];
            let computed = checksum(body.as_bytes());
            if computed != expected {
                return Err(FrameError::ChecksumMismatch { expected, computed });
            }
            (body, Checksum::Valid)
        }
        None if require_checksum => return Err(FrameError::ChecksumRequired),
        None => (sentence, Checksum::Missing),
    };
    let (address, rest) = match memchr::memchr(b',', body.as_bytes()) {
        Some(c) => (&body[..c], Some(&body[c + 1..])),
        None => (body, None),
    };
    if address.len() < 3
        || !address
            .bytes()
            .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit())
    {
        return Err(FrameError::BadAddress);
    }
    let (talker, kind) = if address.starts_with('P') || address.len() != 5 {
        ("", address)
    } else {
        address.split_at(2)
    };
    Ok(Frame {
        talker,
        kind,
        fields: rest.map(Fields::split).unwrap_or_default(),
        checksum: cs,
    })
}

/// The two hex digits after `*`.
fn checksum_field(tail: &[u8]) -> Result<u8, FrameError> {
    match tail {
        [h, l] => match (hex_digit(*h), hex_digit(*l)) {
            (Some(h), Some(l)) => Ok((h << 4) | l),
            _ => Err(FrameError::BadChecksumField),
        },
        _ => Err(FrameError::BadChecksumField),
    }
}

/// How many fields [`Fields`] keeps the ends of: the sentences canav decodes read at most 18
/// (GSA); a field past these is found by splitting the text again.
const KEPT_FIELDS: usize = 20;

/// The data fields of a sentence, `text.split(',')`: empty fields are empty strings, and the
/// text after an address without `,` has no fields at all.
///
/// The ends of the first [`KEPT_FIELDS`] are kept as offsets into the text, so that framing a
/// line allocates nothing (the `Vec` of every field was ≈ 250 instructions of `malloc` and
/// `free` a line, callgrind) and only the fields a decoder reads are made into slices (an
/// array of slices was ≈ 50 instructions a field, most of them bounds and char-boundary
/// checks of fields never read, and a 340-byte copy on return).
#[derive(Clone, Copy, Default)]
pub struct Fields<'a> {
    /// The text of all fields (`None`: no fields).
    text: Option<&'a str>,
    len: usize,
    /// Offset in `text` of the `,` (or the end) after each kept field; a sentence is at most
    /// [`MAX_SENTENCE_LEN`] bytes, so every offset fits.
    ends: [u16; KEPT_FIELDS],
}

const _: () = assert!(MAX_SENTENCE_LEN <= u16::MAX as usize);

impl<'a> Fields<'a> {
    /// `text.split(',')`, by byte search (see the module documentation), eight bytes at a
    /// time: a byte loop was ≈ 5 instructions a byte, and a `memchr` call per field cost more
    /// than the few bytes it skips.
    fn split(text: &'a str) -> Self {
        let bytes = text.as_bytes();
        let (mut ends, mut len) = ([0u16; KEPT_FIELDS], 0);
        let mut field_ends_at = |end: usize| {
            if let Some(e) = ends.get_mut(len) {
                *e = end as u16;
            }
            len += 1;
        };
        let mut words = bytes.chunks_exact(8);
        let mut at = 0;
        for w in &mut words {
            let Ok(w) = <[u8; 8]>::try_from(w) else { break };
            let mut commas = zero_lanes(u64::from_le_bytes(w) ^ (ONES * u64::from(b',')));
            while commas != 0 {
                field_ends_at(at + (commas.trailing_zeros() / 8) as usize);
                commas &= commas - 1;
            }
            at += 8;
        }
        for (i, &b) in words.remainder().iter().enumerate() {
            if b == b',' {
                field_ends_at(at + i);
            }
        }
        field_ends_at(bytes.len());
        Fields {
            text: Some(text),
            len,
            ends,
        }
    }

    /// Number of fields.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Field `i`, `None` past the last.
    #[inline]
    pub fn get(&self, i: usize) -> Option<&'a str> {
        if i >= self.len {
            return None;
        }
        let text = self.text?;
        let Some(&end) = self.ends.get(i) else {
            return text.split(',').nth(i);
        };
        let start = match i.checked_sub(1) {
            Some(j) => usize::from(self.ends[j]) + 1,
            None => 0,
        };
        text.get(start..usize::from(end))
    }

    /// Every field in order.
    pub fn iter(&self) -> impl Iterator<Item = &'a str> + 'a {
        self.text.into_iter().flat_map(|t| t.split(','))
    }
}

/// 0x80 in each byte of `x` that is zero, 0 in the others: `(b & 0x7f) + 0x7f` sets bit 7
/// exactly for a non-zero low part, `| b` for a set high bit, and no lane carries into the
/// next.
#[inline]
fn zero_lanes(x: u64) -> u64 {
    !(((x & !HIGH).wrapping_add(!HIGH)) | x) & HIGH
}

impl PartialEq for Fields<'_> {
    fn eq(&self, other: &Self) -> bool {
        self.iter().eq(other.iter())
    }
}

impl Eq for Fields<'_> {}

impl fmt::Debug for Fields<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The framing as written with the `str` searches, before the byte searches.
    fn frame_with_str_search(
        line: &str,
        require_checksum: bool,
    ) -> Result<StrFrame<'_>, FrameError> {
        let line = line.trim();
        let start = line.rfind('$').ok_or(FrameError::NoStart)?;
        let sentence = &line[start + 1..];
        if sentence.len() + 1 > MAX_SENTENCE_LEN {
            return Err(FrameError::TooLong(sentence.len() + 1));
        }
        if !sentence.bytes().all(|b| (0x20..=0x7e).contains(&b)) {
            return Err(FrameError::NonPrintable);
        }
        let (body, cs) = match sentence.rfind('*') {
            Some(star) => {
                let expected = checksum_field(&sentence.as_bytes()[star + 1..])?;
                let body = &sentence[..star];
                let computed = checksum_bytewise(body.as_bytes());
                if computed != expected {
                    return Err(FrameError::ChecksumMismatch { expected, computed });
                }
                (body, Checksum::Valid)
            }
            None if require_checksum => return Err(FrameError::ChecksumRequired),
            None => (sentence, Checksum::Missing),
        };
        let mut parts = body.split(',');
        let address = parts.next().unwrap_or("");
        if address.len() < 3
            || !address
                .bytes()
                .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit())
        {
            return Err(FrameError::BadAddress);
        }
        let (talker, kind) = if address.starts_with('P') || address.len() != 5 {
            ("", address)
        } else {
            address.split_at(2)
        };
        Ok(StrFrame {
            talker,
            kind,
            fields: parts.collect(),
            checksum: cs,
        })
    }

    /// A [`Frame`] with its fields collected, as the reference framing gives it.
    #[derive(Debug, PartialEq)]
    struct StrFrame<'a> {
        talker: &'a str,
        kind: &'a str,
        fields: Vec<&'a str>,
        checksum: Checksum,
    }

    /// The fields read back one by one with [`Fields::get`] (and one past the last), so that
    /// the kept slices, the split of the rest and the count are all compared.
    fn collected(f: Frame<'_>) -> StrFrame<'_> {
        let fields: Vec<&str> = (0..=f.fields.len())
            .map_while(|i| f.fields.get(i))
            .collect();
        assert_eq!(fields.len(), f.fields.len());
        assert_eq!(fields, f.fields.iter().collect::<Vec<_>>());
        StrFrame {
            talker: f.talker,
            kind: f.kind,
            fields,
            checksum: f.checksum,
        }
    }

    fn checksum_bytewise(body: &[u8]) -> u8 {
        body.iter().fold(0u8, |acc, b| acc ^ b)
    }

    /// A line with its checksum fixed with probability 1/2, so that most lines reach the split.
    fn nmea_like() -> impl Strategy<Value = String> {
        (
            r"[ a-zA-Z0-9é$*,.\-\r\n]{0,12}",
            "(GP|GN|P|)[A-Z0-9]{0,5}",
            proptest::collection::vec(r"[0-9A-Za-z.\-é$*~ \x{7f}\x{1f}]{0,6}", 0..30),
            any::<bool>(),
            r"[ \r\n]{0,2}",
        )
            .prop_map(|(junk, addr, fields, fix, end)| {
                let body = std::iter::once(addr)
                    .chain(fields)
                    .collect::<Vec<_>>()
                    .join(",");
                let tail = if fix {
                    format!("*{:02X}", checksum_bytewise(body.as_bytes()))
                } else {
                    String::new()
                };
                format!("{junk}${body}{tail}{end}")
            })
    }

    proptest! {
        #[test]
        fn byte_search_framing_matches_str_framing(line in nmea_like(), req in any::<bool>()) {
            prop_assert_eq!(frame(&line, req).map(collected), frame_with_str_search(&line, req));
        }

        #[test]
        fn word_checksum_is_byte_xor(body in proptest::collection::vec(any::<u8>(), 0..100)) {
            prop_assert_eq!(checksum(&body), checksum_bytewise(&body));
        }

        #[test]
        fn word_printable_is_bytewise(
            s in proptest::collection::vec(prop_oneof![0x1eu8..0x22, 0x7cu8..0x82, any::<u8>()], 0..40),
        ) {
            prop_assert_eq!(printable(&s), s.iter().all(|b| (0x20..=0x7e).contains(b)));
        }
    }

    #[test]
    fn valid_sentence_is_split_into_talker_kind_fields() {
        let f = frame("$GPHDT,25.50,T*37\r\n", true).unwrap();
        assert_eq!(f.talker, "GP");
        assert_eq!(f.kind, "HDT");
        assert_eq!(f.fields.iter().collect::<Vec<_>>(), vec!["25.50", "T"]);
        assert_eq!(f.checksum, Checksum::Valid);
    }

    #[test]
    fn checksum_is_case_insensitive_and_verified() {
        // Same body, checksum 0x3E written in lower case.
        assert!(frame("$GNVTG,,T,,M,0.040,N,0.075,K,D*3e", true).is_ok());
        assert_eq!(
            frame("$GNVTG,,T,,M,0.040,N,0.075,K,D*3F", true),
            Err(FrameError::ChecksumMismatch {
                expected: 0x3F,
                computed: 0x3E
            })
        );
    }

    #[test]
    fn missing_checksum_is_accepted_unless_required() {
        let f = frame("$GPHDT,25.50,T", false).unwrap();
        assert_eq!(f.checksum, Checksum::Missing);
        assert_eq!(
            frame("$GPHDT,25.50,T", true),
            Err(FrameError::ChecksumRequired)
        );
    }

    #[test]
    fn resyncs_on_last_dollar() {
        let f = frame("$GPGGA,1234$GPHDT,25.50,T*37", true).unwrap();
        assert_eq!(f.kind, "HDT");
    }

    #[test]
    fn proprietary_address_is_kept_whole() {
        let line = "$PASHR,204132.000,010.51,T,+00.39,-00.79,-00.84,0.151,0.075,0.555,1,0*03";
        let f = frame(line, true).unwrap();
        assert_eq!(f.talker, "");
        assert_eq!(f.kind, "PASHR");
    }

    #[test]
    fn rejects_garbage() {
        assert_eq!(frame("hello", false), Err(FrameError::NoStart));
        assert_eq!(
            frame("$GPHDT,1*3", false),
            Err(FrameError::BadChecksumField)
        );
        assert_eq!(frame("$gphdt,1", false), Err(FrameError::BadAddress));
        assert_eq!(
            frame("$GPHDT,\u{7f}1", false),
            Err(FrameError::NonPrintable)
        );
    }
}
