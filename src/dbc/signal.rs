//! One DBC signal: where its bits live in the payload (the compiled [`BitLayout`]), how raw bits
//! become a physical value (sign, IEEE float, factor/offset) and back, and its value table.
//!
//! Bit numbering follows the DBC convention. Intel (`@1`) signals name their least significant
//! bit; bit `b` is bit `b % 8` of byte `b / 8`. Motorola (`@0`) signals name their *most*
//! significant bit in the same "sawtooth" numbering (byte 0 holds bits 7..0, byte 1 holds
//! 15..8, ...) and then run towards less significant bits through bit 0 of a byte into bit 7 of
//! the next byte. Rewriting a Motorola start bit as a position in a linear big-endian bit string
//! (`byte * 8 + 7 - bit`) turns both orders into "read `n_bytes` consecutive bytes as one
//! integer and shift", which is what [`BitLayout`] stores.

use super::error::EncodeError;

/// Byte order of a signal (`@1` Intel / little-endian, `@0` Motorola / big-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteOrder {
    Intel,
    Motorola,
}

/// How the raw bits are to be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueKind {
    Unsigned,
    /// Two's complement over the signal's length.
    Signed,
    /// IEEE 754 binary32 (`SIG_VALTYPE_ ... : 1`), signal length 32.
    Float32,
    /// IEEE 754 binary64 (`SIG_VALTYPE_ ... : 2`), signal length 64.
    Float64,
}

/// Role of a signal in simple multiplexing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MuxRole {
    /// Always present.
    Plain,
    /// The multiplexer switch (`M`): its raw value selects the page.
    Multiplexor,
    /// Present only when the multiplexer's raw value equals this page (`m<page>`).
    Multiplexed(u64),
}

/// How strictly an encoder checks physical values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RangeCheck {
    /// The value must lie within the DBC's `[min|max]` (or the raw range when both are 0).
    Declared,
    /// Only require the raw value to fit in the signal's bits; used to re-encode decoded
    /// frames whose values lie outside the declared range.
    RawOnly,
}

/// Compiled location of a signal's bits: a window of `n_bytes` consecutive payload bytes read
/// as one integer (little-endian for Intel, big-endian for Motorola), shifted right by `shift`
/// and masked to `size` bits. A 64-bit signal that does not start on a byte boundary touches 9
/// bytes, hence the u128 window.
///
/// A signal inside the first 8 bytes (every signal of a classic frame) is also a shift of the
/// whole payload read as one u64 (`word_shift`), which [`Message::decode`](super::Message::decode)
/// uses to read all signals of a frame from one load instead of a byte loop per signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct BitLayout {
    order: ByteOrder,
    first_byte: u8,
    n_bytes: u8,
    shift: u8,
    mask: u64,
    /// Shift of the signal's lsb in the first 8 payload bytes read as one little-endian
    /// (Intel) or big-endian (Motorola) u64; [`NO_WORD`] when the signal reaches past byte 8.
    word_shift: u8,
}

const NO_WORD: u8 = u8::MAX;

impl BitLayout {
    /// Compiles a DBC start bit and length; `None` when the bits do not fit in `msg_bytes`
    /// bytes or the length is not 1..=64.
    pub(crate) fn new(
        order: ByteOrder,
        start_bit: u32,
        size: u32,
        msg_bytes: usize,
    ) -> Option<Self> {
        if !(1..=64).contains(&size) {
            return None;
        }
        let total_bits = msg_bytes.checked_mul(8)?;
        let (first, last, shift, word_shift) = match order {
            ByteOrder::Intel => {
                let lsb = start_bit as usize;
                let msb = lsb + size as usize - 1;
                if msb >= total_bits {
                    return None;
                }
                // Bit b of the payload is bit b of the little-endian word.
                let word = if msb < 64 { lsb as u8 } else { NO_WORD };
                (lsb / 8, msb / 8, lsb % 8, word)
            }
            ByteOrder::Motorola => {
                let sb = start_bit as usize;
                let pos_msb = (sb / 8) * 8 + 7 - sb % 8;
                let pos_lsb = pos_msb + size as usize - 1;
                if pos_lsb >= total_bits {
                    return None;
                }
                let first = pos_msb / 8;
                let last = pos_lsb / 8;
                let window_bits = (last - first + 1) * 8;
                // Linear position p is bit 63 - p of the big-endian word.
                let word = if pos_lsb < 64 {
                    (63 - pos_lsb) as u8
                } else {
                    NO_WORD
                };
                (first, last, window_bits - 1 - (pos_lsb - first * 8), word)
            }
        };
        let mask = if size == 64 {
            u64::MAX
        } else {
            (1u64 << size) - 1
        };
        Some(Self {
            order,
            first_byte: u8::try_from(first).ok()?,
            n_bytes: u8::try_from(last - first + 1).ok()?,
            shift: shift as u8,
            mask,
            word_shift,
        })
    }

    /// [`Self::extract`] from the first 8 payload bytes (zero-padded) read as little-endian
    /// (`le`) and big-endian (`be`) words; `None` when the signal reaches past byte 8.
    #[inline]
    pub(crate) fn extract_word(&self, le: u64, be: u64) -> Option<u64> {
        if self.word_shift == NO_WORD {
            return None;
        }
        let word = match self.order {
            ByteOrder::Intel => le,
            ByteOrder::Motorola => be,
        };
        Some((word >> self.word_shift) & self.mask)
    }

    /// Number of payload bytes that must be present to read this signal.
    pub(crate) fn end_byte(&self) -> usize {
        self.first_byte as usize + self.n_bytes as usize
    }

    /// Raw bits of the signal. `data` must hold at least [`Self::end_byte`] bytes.
    #[inline]
    pub(crate) fn extract(&self, data: &[u8]) -> u64 {
        let first = self.first_byte as usize;
        let bytes = &data[first..first + self.n_bytes as usize];
        let window: u128 = match self.order {
            ByteOrder::Intel => bytes.iter().rev().fold(0, |w, &b| (w << 8) | u128::from(b)),
            ByteOrder::Motorola => bytes.iter().fold(0, |w, &b| (w << 8) | u128::from(b)),
        };
        ((window >> self.shift) as u64) & self.mask
    }

    /// Writes the low `size` bits of `raw` into the signal's bits, leaving every other bit of
    /// `data` untouched. `data` must hold at least [`Self::end_byte`] bytes.
    #[inline]
    pub(crate) fn insert(&self, data: &mut [u8], raw: u64) {
        let value = u128::from(raw & self.mask) << self.shift;
        let mask = u128::from(self.mask) << self.shift;
        let n = self.n_bytes as usize;
        let first = self.first_byte as usize;
        for k in 0..n {
            let bit = match self.order {
                ByteOrder::Intel => 8 * k,
                ByteOrder::Motorola => 8 * (n - 1 - k),
            };
            let m = (mask >> bit) as u8;
            let v = (value >> bit) as u8;
            data[first + k] = (data[first + k] & !m) | v;
        }
    }
}

/// A signal of a message, compiled for decoding and encoding.
#[derive(Debug, Clone)]
pub struct Signal {
    pub(crate) name: String,
    pub(crate) unit: String,
    pub(crate) start_bit: u32,
    pub(crate) size: u32,
    pub(crate) order: ByteOrder,
    pub(crate) kind: ValueKind,
    pub(crate) factor: f64,
    pub(crate) offset: f64,
    pub(crate) min: f64,
    pub(crate) max: f64,
    pub(crate) mux: MuxRole,
    pub(crate) layout: BitLayout,
    /// `VAL_` entries sorted by raw value.
    pub(crate) value_names: Vec<(i64, String)>,
    pub(crate) receivers: Vec<String>,
    pub(crate) comment: Option<String>,
}

/// A frame's payload with its first 8 bytes (zero-padded) read once as a little- and a
/// big-endian word, so that each signal within them is a shift and a mask of one word
/// ([`BitLayout::extract_word`]) instead of a byte loop per signal. Made once per frame and
/// shared by everything that reads its signals (the decoder, the checksum/counter checks).
#[derive(Debug, Clone, Copy)]
pub struct Payload<'a> {
    data: &'a [u8],
    le: u64,
    be: u64,
}

impl<'a> Payload<'a> {
    #[inline]
    pub fn new(data: &'a [u8]) -> Self {
        // An 8-byte head is one load; a shorter payload is copied by bytes, where the
        // slice copy of a length unknown to the compiler was a `memcpy` call on every frame.
        let word = match data.first_chunk::<8>() {
            Some(head) => *head,
            None => {
                let mut word = [0u8; 8];
                for (w, &d) in word.iter_mut().zip(data) {
                    *w = d;
                }
                word
            }
        };
        Self {
            data,
            le: u64::from_le_bytes(word),
            be: u64::from_be_bytes(word),
        }
    }

    /// The payload bytes.
    #[inline]
    pub fn data(&self) -> &'a [u8] {
        self.data
    }

    /// The first 8 bytes, zero-padded, as a little-endian word.
    #[inline]
    pub fn le_word(&self) -> u64 {
        self.le
    }
}

impl Signal {
    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn unit(&self) -> &str {
        &self.unit
    }
    pub fn factor(&self) -> f64 {
        self.factor
    }
    pub fn offset(&self) -> f64 {
        self.offset
    }
    /// Declared physical minimum (`[min|max]` in the DBC).
    pub fn min(&self) -> f64 {
        self.min
    }
    /// Declared physical maximum.
    pub fn max(&self) -> f64 {
        self.max
    }
    pub fn start_bit(&self) -> u32 {
        self.start_bit
    }
    /// Length in bits.
    pub fn size(&self) -> u32 {
        self.size
    }
    pub fn byte_order(&self) -> ByteOrder {
        self.order
    }
    pub fn kind(&self) -> ValueKind {
        self.kind
    }
    pub fn is_signed(&self) -> bool {
        self.kind != ValueKind::Unsigned
    }
    pub fn mux(&self) -> MuxRole {
        self.mux
    }
    pub fn receivers(&self) -> &[String] {
        &self.receivers
    }
    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }
    /// The `VAL_` table, sorted by raw value.
    pub fn value_names(&self) -> &[(i64, String)] {
        &self.value_names
    }

    /// The `VAL_` description of a raw value, if the DBC has one.
    pub fn value_name(&self, raw: i64) -> Option<&str> {
        self.value_names
            .binary_search_by_key(&raw, |(v, _)| *v)
            .ok()
            .map(|i| self.value_names[i].1.as_str())
    }

    /// Number of payload bytes needed to read this signal.
    pub fn end_byte(&self) -> usize {
        self.layout.end_byte()
    }

    /// Raw bits of this signal in `data` (not sign-extended). `None` when `data` is too short.
    pub fn raw_bits(&self, data: &[u8]) -> Option<u64> {
        (data.len() >= self.layout.end_byte()).then(|| self.layout.extract(data))
    }

    /// [`Self::raw_bits`] read from the payload's words.
    #[inline]
    pub fn raw_bits_in(&self, p: &Payload<'_>) -> Option<u64> {
        (p.data.len() >= self.layout.end_byte()).then(|| self.raw_in(p))
    }

    /// Raw bits of the signal; `p` must hold at least [`BitLayout::end_byte`] bytes (a
    /// payload of the message's size does: the loader only compiles layouts that fit it).
    #[inline]
    pub(crate) fn raw_in(&self, p: &Payload<'_>) -> u64 {
        self.layout
            .extract_word(p.le, p.be)
            .unwrap_or_else(|| self.layout.extract(p.data))
    }

    /// Raw integer value of raw bits, as `VAL_` tables index it: sign-extended for signed
    /// signals; IEEE signals give their bit pattern.
    pub fn raw_value(&self, bits: u64) -> i64 {
        match self.kind {
            ValueKind::Signed => sign_extend(bits, self.size),
            _ => bits as i64,
        }
    }

    /// Physical value of raw bits: `raw * factor + offset` (the same expression, in the same
    /// order, as cantools, so results agree to the last bit).
    #[inline]
    pub fn physical(&self, bits: u64) -> f64 {
        let raw = match self.kind {
            // The same double either way below 2^63 (one rounding of the same integer), and
            // without an AVX-512 `u64` conversion the signed one is one instruction where the
            // unsigned one is seven.
            ValueKind::Unsigned if self.size < 64 => bits as i64 as f64,
            ValueKind::Unsigned => bits as f64,
            ValueKind::Signed => sign_extend(bits, self.size) as f64,
            ValueKind::Float32 => f64::from(f32::from_bits(bits as u32)),
            ValueKind::Float64 => f64::from_bits(bits),
        };
        raw * self.factor + self.offset
    }

    /// Raw integer range of the signal (for IEEE signals the range of finite values).
    pub fn raw_range(&self) -> (f64, f64) {
        match self.kind {
            ValueKind::Unsigned => (0.0, (self.layout.mask as f64)),
            ValueKind::Signed => {
                let half = (1u64 << (self.size - 1)) as f64;
                (-half, half - 1.0)
            }
            ValueKind::Float32 => (f64::from(f32::MIN), f64::from(f32::MAX)),
            ValueKind::Float64 => (f64::MIN, f64::MAX),
        }
    }

    /// The physical range an encoder accepts: the declared `[min|max]`, or the physical image
    /// of the raw range when the DBC declares `[0|0]` (the conventional "no range").
    pub fn encode_range(&self) -> (f64, f64) {
        if self.min == 0.0 && self.max == 0.0 {
            let (lo, hi) = self.raw_range();
            let a = lo * self.factor + self.offset;
            let b = hi * self.factor + self.offset;
            if a <= b {
                (a, b)
            } else {
                (b, a)
            }
        } else {
            (self.min, self.max)
        }
    }

    /// The physical values an encoder can actually produce: [`Self::encode_range`] narrowed to
    /// what the signal's bits hold (DBCs often declare more, e.g. `[0|255]` on a 1-bit flag).
    /// `None` when the two do not intersect.
    pub fn encodable_range(&self) -> Option<(f64, f64)> {
        let (dlo, dhi) = self.encode_range();
        let (rlo, rhi) = self.raw_range();
        let (a, b) = (
            rlo * self.factor + self.offset,
            rhi * self.factor + self.offset,
        );
        let (lo, hi) = (dlo.max(a.min(b)), dhi.min(a.max(b)));
        (lo <= hi).then_some((lo, hi))
    }

    /// Raw bits encoding the physical `value`: the inverse of [`Self::physical`], rounding to
    /// the nearest raw step.
    pub fn to_bits(&self, value: f64, check: RangeCheck) -> Result<u64, EncodeError> {
        if !value.is_finite() {
            return Err(EncodeError::NotFinite {
                signal: self.name.clone(),
                value,
            });
        }
        if check == RangeCheck::Declared {
            let (min, max) = self.encode_range();
            // Declared limits are decimal text and often the rounded image of a raw limit;
            // allow float noise of a few ulps, nothing more.
            let tol = 1e-12 * min.abs().max(max.abs()).max(1.0);
            if value < min - tol || value > max + tol {
                return Err(EncodeError::OutOfRange {
                    signal: self.name.clone(),
                    value,
                    min,
                    max,
                });
            }
        }
        let scaled = (value - self.offset) / self.factor;
        let overflow = |raw: f64| EncodeError::RawOverflow {
            signal: self.name.clone(),
            value,
            raw,
            bits: self.size,
        };
        match self.kind {
            ValueKind::Float32 => {
                let f = scaled as f32;
                if !f.is_finite() {
                    return Err(overflow(scaled));
                }
                Ok(u64::from(f.to_bits()))
            }
            ValueKind::Float64 => {
                if !scaled.is_finite() {
                    return Err(overflow(scaled));
                }
                Ok(scaled.to_bits())
            }
            ValueKind::Unsigned | ValueKind::Signed => {
                let raw = scaled.round();
                let (lo, hi) = self.raw_range();
                // `hi` of a 64-bit signal rounds up to 2^64 in f64; the saturating casts below
                // keep that edge in range instead of wrapping.
                if !(raw >= lo && raw <= hi) {
                    return Err(overflow(raw));
                }
                let bits = if self.kind == ValueKind::Signed {
                    (raw as i64) as u64
                } else {
                    raw as u64
                };
                Ok(bits & self.layout.mask)
            }
        }
    }

    /// ORs this signal's bit positions into `mask` (a buffer of at least [`Self::end_byte`]
    /// bytes).
    pub fn mark_bits(&self, mask: &mut [u8]) {
        if mask.len() >= self.layout.end_byte() {
            self.layout.insert(mask, u64::MAX);
        }
    }
}

/// Two's complement sign extension of the low `size` bits.
#[inline]
fn sign_extend(bits: u64, size: u32) -> i64 {
    if size >= 64 {
        bits as i64
    } else {
        let unused = 64 - size;
        ((bits << unused) as i64) >> unused
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intel_layout_reads_lsb_first() {
        // 12 bits starting at bit 4: low nibble from byte 0's high nibble, then byte 1.
        let l = BitLayout::new(ByteOrder::Intel, 4, 12, 8).unwrap();
        assert_eq!(l.extract(&[0xA0, 0xBC, 0, 0, 0, 0, 0, 0]), 0xBCA);
        let mut buf = [0xFFu8; 8];
        l.insert(&mut buf, 0);
        assert_eq!(buf, [0x0F, 0x00, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]);
    }

    #[test]
    fn motorola_layout_follows_sawtooth() {
        // Start bit 7 (MSB of byte 0), 16 bits: bytes 0..2 big-endian.
        let l = BitLayout::new(ByteOrder::Motorola, 7, 16, 8).unwrap();
        assert_eq!(l.extract(&[0x12, 0x34, 0, 0, 0, 0, 0, 0]), 0x1234);
        // Start bit 3 (bit 3 of byte 0), 8 bits: low nibble of byte 0 then high nibble of byte 1.
        let l = BitLayout::new(ByteOrder::Motorola, 3, 8, 8).unwrap();
        assert_eq!(l.extract(&[0xA5, 0xC3, 0, 0, 0, 0, 0, 0]), 0x5C);
        let mut buf = [0u8; 8];
        l.insert(&mut buf, 0xFF);
        assert_eq!(&buf[..2], &[0x0F, 0xF0]);
    }

    proptest::proptest! {
        /// The one-word read gives the byte-window read's bits for every layout in 8 bytes.
        #[test]
        fn word_extract_matches_window(motorola: bool, start in 0u32..64, size in 1u32..=64, data: [u8; 8]) {
            let order = if motorola { ByteOrder::Motorola } else { ByteOrder::Intel };
            if let Some(l) = BitLayout::new(order, start, size, 8) {
                let (le, be) = (u64::from_le_bytes(data), u64::from_be_bytes(data));
                proptest::prop_assert_eq!(l.extract_word(le, be), Some(l.extract(&data)));
            }
        }
    }

    #[test]
    fn layout_rejects_bits_past_the_message() {
        assert!(BitLayout::new(ByteOrder::Intel, 60, 8, 8).is_none());
        assert!(BitLayout::new(ByteOrder::Motorola, 60, 8, 8).is_none());
        assert!(BitLayout::new(ByteOrder::Motorola, 7, 16, 1).is_none());
        assert!(BitLayout::new(ByteOrder::Intel, 0, 0, 8).is_none());
        assert!(BitLayout::new(ByteOrder::Intel, 0, 65, 16).is_none());
    }

    #[test]
    fn unaligned_64_bit_signal_spans_nine_bytes() {
        let l = BitLayout::new(ByteOrder::Intel, 4, 64, 9).unwrap();
        assert_eq!(l.end_byte(), 9);
        let mut buf = [0u8; 9];
        l.insert(&mut buf, 0x0123_4567_89AB_CDEF);
        assert_eq!(l.extract(&buf), 0x0123_4567_89AB_CDEF);
        assert_eq!(buf[0] & 0x0F, 0);
        assert_eq!(buf[8] & 0xF0, 0);
    }

    #[test]
    fn sign_extension() {
        assert_eq!(sign_extend(0b111, 3), -1);
        assert_eq!(sign_extend(0b011, 3), 3);
        assert_eq!(sign_extend(0x80, 8), -128);
        assert_eq!(sign_extend(u64::MAX, 64), -1);
    }
}
