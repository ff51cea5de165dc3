//! Numbers into a `Vec<u8>`, byte-identical to `std::fmt`.
//!
//! Shortest round-trip floats come from `ryu` (the algorithm `serde_json` uses), integers
//! from `itoa`; both print the same digits as `Display`, which picks the shortest digit string
//! that reads back to the same double, nearest to it when there are several. Where the two
//! styles differ (`ryu` writes `1e-7` and `5.0`, `Display` writes `0.0000001` and `5`) the
//! integer path or a `std::fmt` fallback is taken, so the text never changes.

use std::io::Write;

use super::row_buf::Line;

/// Appends `v` as `format!("{v}")` does.
#[inline]
pub fn push_f64(buf: &mut Vec<u8>, v: f64) {
    // |v| < 2^53: every such integer-valued double is an exact i64.
    if v == v.trunc() && v.abs() < 9_007_199_254_740_992.0 {
        if v == 0.0 && v.is_sign_negative() {
            buf.extend_from_slice(b"-0");
        } else {
            buf.extend_from_slice(itoa::Buffer::new().format(v as i64).as_bytes());
        }
        return;
    }
    if v.is_finite() {
        let mut b = ryu::Buffer::new();
        let s = b.format_finite(v);
        // Integer-valued doubles beyond 2^53 come out as `N.0` from ryu: not `Display`'s form.
        // Two shortest candidates can tie, and ryu breaks ties to even where `Display`
        // rounds half away; `may_tie` sends those to `Display`.
        if !s.as_bytes().contains(&b'e') && !s.ends_with(".0") && !may_tie(v, s) {
            buf.extend_from_slice(s.as_bytes());
            return;
        }
    }
    // Exponent range and non-finite values: rare, let `Display` spell them.
    let _ = write!(buf, "{v}");
}

/// Whether the shortest digits `s` of `v` (plain decimal, not integer-valued) could be one
/// of two equally near candidates.
///
/// With up to 15 significant digits the shortest string is unique: 15-digit decimals are at
/// least 10^-15 apart relative to the value, wider than a double's rounding interval (2^-52).
/// A tie between two n-digit candidates needs the exact binary value to be their midpoint,
/// i.e. its exact decimal expansion must end at digit n + 1 ≤ 18. A double `m·2^e` (m odd)
/// has exactly `-e` decimals, so the expansion has `int_digits + (-e)` significant digits for
/// |v| ≥ 1 and `(-e) - leading_zeros` for |v| < 1. Both digit counts are read off `s`, which
/// may differ from the exact value's by one where rounding crosses a power of ten, so the test
/// allows one digit of slack: it may send a few non-ties to `Display`, never a tie to ryu.
fn may_tie(v: f64, s: &str) -> bool {
    let b = s.as_bytes();
    let unsigned = b.strip_prefix(b"-").unwrap_or(b);
    let dot = unsigned
        .iter()
        .position(|&c| c == b'.')
        .unwrap_or(unsigned.len());
    let (int_part, frac_part) = (&unsigned[..dot], unsigned.get(dot + 1..).unwrap_or(&[]));
    let significant = if int_part == b"0" {
        frac_part.iter().skip_while(|&&c| c == b'0').count()
    } else {
        int_part.len() + frac_part.len()
    };
    if significant <= 15 {
        return false;
    }
    let bits = v.to_bits();
    let biased = ((bits >> 52) & 0x7FF) as i32;
    let (m, e) = if biased == 0 {
        (bits & ((1 << 52) - 1), -1074)
    } else {
        ((bits & ((1 << 52) - 1)) | (1 << 52), biased - 1075)
    };
    let e = e + m.trailing_zeros() as i32;
    let exact_decimals = (-e).max(0) as usize;
    if int_part == b"0" {
        let zeros = frac_part.iter().take_while(|&&c| c == b'0').count();
        exact_decimals <= 19 + zeros
    } else {
        int_part.len() - 1 + exact_decimals <= 18
    }
}

/// Appends a non-negative integer in decimal.
#[inline]
pub fn push_u64(buf: &mut Vec<u8>, v: u64) {
    buf.extend_from_slice(itoa::Buffer::new().format(v).as_bytes());
}

/// Appends `v` as `format!("{v:.6}")` does (timestamps to the microsecond).
///
/// `p = v·10^6` is computed with one rounding, so the exact product lies within ulp(p)/2 of
/// it, which is at most 0.25 below 2^52 (Unix times up to the year 2112). When `p` is also
/// within 0.25 of an integer `m`, the exact product is less than half a microsecond from `m`,
/// so `m` is the rounded microsecond count `{:.6}` prints. Anything else (negative, huge,
/// within a quarter microsecond of a tie, non-finite) goes through `std::fmt`.
#[inline]
pub fn push_fixed6(buf: &mut Vec<u8>, v: f64) {
    let p = v * 1e6;
    // `p + 0.5` truncated is the integer nearest `p`, unless the sum rounds across an
    // integer; then `p` is near a half and fails the quarter test below.
    let m = (p + 0.5) as u64;
    if v.is_sign_positive() && p < 4_503_599_627_370_496.0 && (p - m as f64).abs() < 0.25 {
        push_u64(buf, m / 1_000_000);
        let frac = m % 1_000_000;
        let mut digits = [b'0'; 7];
        digits[0] = b'.';
        let mut f = frac;
        for d in digits[1..].iter_mut().rev() {
            *d = b'0' + (f % 10) as u8;
            f /= 10;
        }
        buf.extend_from_slice(&digits);
        return;
    }
    let _ = write!(buf, "{v:.6}");
}

/// Appends the timestamp whose candump text `(%010lu.%06lu)` had the 16 digits `digits`
/// (seconds, then microseconds; as two little-endian words of 8 digits each, the way the
/// reader checked them) as `format!("{t:.6}")` does for the double `t` the candump
/// reader gives for it (`N as f64 / 1e6`, `N` the 16-digit number): the digits themselves,
/// without the seconds' leading zeros.
///
/// `t` is within half an ulp of `N / 10^6`, and below 2^33 s (8.6·10^9, the year 2242)
/// half an ulp is at most 2^-20 s < 0.5 µs, so `N / 10^6` is the one 6-decimal number
/// nearest `t`, which `{:.6}` prints. Seconds from 8·10^9 on are converted and formatted.
///
/// The common case, a real log's seconds (10^9 to 8·10^9, 2001 to 2223), is always inlined:
/// the ten digits, the point and the six as three words, one fixed-size copy. The rest is a
/// call that returns the text, so that no call sees `buf`: a `Line` whose address reaches a
/// call is kept in memory, its cursor reloaded after every append of the row (see
/// [`super::row_buf`]); inlined, the rarer cases were computed on every row (the compiler
/// hoisted them out of the writer's retry loop).
#[inline(always)]
pub fn push_candump_stamp(buf: &mut Line<'_>, digits: [u64; 2]) {
    let [head, tail] = digits;
    if (b'1'..b'8').contains(&(head as u8)) {
        // Seconds 8 and 9 (the low 2 bytes of `tail`), the point, then the fraction: its
        // first 5 digits shifted up one byte into the second word, the last alone.
        let mid = (tail & 0xFFFF) | u64::from(b'.') << 16 | (tail << 8) & !0xFF_FFFF;
        let mut text = [0u8; 24];
        text[..8].copy_from_slice(&head.to_le_bytes());
        text[8..16].copy_from_slice(&mid.to_le_bytes());
        text[16] = (tail >> 56) as u8;
        buf.put_padded(&text, 17);
    } else {
        let (text, len) = other_candump_stamp(digits);
        buf.put(text.get(..len).unwrap_or_default());
    }
}

/// The text of [`push_candump_stamp`] for seconds below 10^9 or from 8·10^9 on (at most 17
/// bytes: below 10^10 s).
#[inline(never)]
fn other_candump_stamp([head, tail]: [u64; 2]) -> ([u8; 17], usize) {
    let mut digits = [0u8; 16];
    digits[..8].copy_from_slice(&head.to_le_bytes());
    digits[8..].copy_from_slice(&tail.to_le_bytes());
    let mut text = [b'.'; 17];
    if digits[0] >= b'8' {
        let n = digits
            .iter()
            .fold(0u64, |n, &d| n * 10 + u64::from(d.wrapping_sub(b'0')));
        let mut rest = &mut text[..];
        // `{:.6}` of a number below 10^10 fits the 17 bytes.
        let _ = write!(rest, "{:.6}", n as f64 / 1e6);
        let len = 17 - rest.len();
        return (text, len);
    }
    text[..10].copy_from_slice(&digits[..10]);
    text[11..].copy_from_slice(&digits[10..]);
    // `{:.6}` keeps one digit before the point.
    let zeros = digits[..9].iter().take_while(|&&d| d == b'0').count();
    text.copy_within(zeros.., 0);
    (text, 17 - zeros)
}

/// The text of recently printed doubles, by bit pattern: [`push_f64`] once per distinct value.
///
/// CAN signals are small integers times a factor and take few distinct values (the ×10 RAV4
/// log's 1.2 M decoded values have 7,136 distinct texts), so nearly every value is one printed
/// before. The memo is 2-way set-associative: each bit pattern hashes to one set of two slots
/// (one 64-byte cache line), a new text goes into the first slot and moves the set's previous
/// first one to the second (the oldest is dropped); texts longer than a slot are not kept.
/// The text is a function of the bits alone, so the output is byte-identical with or without
/// the memo. 16,384 sets ([`MEMO_SETS`]; 1 MiB, of which only the lines of the ~7 k values in use are ever
/// read) missed 10.2 k of the log's values, against 32.4 k for the direct-mapped 16,384
/// slots before (a replay of the value stream; each miss a ~600-instruction `ryu`).
/// An empty slot holds +0.0 and its text `0`, so a lookup is a compare of the bits and no
/// test of a length. A hit is copied as the whole slot text, a fixed-size move instead of a
/// `memcpy` call of a few bytes, and the buffer is cut back to the text's length.
pub struct F64TextMemo<const SETS: usize = MEMO_SETS> {
    /// A fixed number of sets, so that the index of a hash needs no bounds check and its
    /// shift is a constant (with a `Vec` both were reloaded from memory for every value).
    sets: Box<[MemoSet; SETS]>,
    /// The text of a miss too long for a slot.
    long: Vec<u8>,
}

/// Two slots, the first the newer, in one cache line.
#[derive(Clone, Copy)]
#[repr(align(64))]
struct MemoSet([MemoSlot; 2]);

#[derive(Clone, Copy)]
struct MemoSlot {
    bits: u64,
    len: u8,
    text: [u8; MEMO_TEXT],
}

const MEMO_TEXT: usize = 23;
/// 16,384 sets (see [`F64TextMemo`]).
pub const MEMO_SETS: usize = 1 << 14;

impl<const SETS: usize> Default for F64TextMemo<SETS> {
    fn default() -> Self {
        const { assert!(SETS.is_power_of_two() && SETS > 1) };
        let mut zero = MemoSlot {
            bits: 0.0f64.to_bits(),
            len: 1,
            text: [0; MEMO_TEXT],
        };
        zero.text[0] = b'0';
        let sets: Box<[MemoSet]> = vec![MemoSet([zero; 2]); SETS].into_boxed_slice();
        Self {
            // The length is SETS: the conversion cannot fail.
            sets: sets.try_into().unwrap_or_else(|_| unreachable!()),
            long: Vec::new(),
        }
    }
}

impl<const SETS: usize> F64TextMemo<SETS> {
    /// `64 - log2(SETS)`: a hash's top bits index the sets.
    const SHIFT: u32 = 64 - SETS.trailing_zeros();

    /// The set of `bits` (Fibonacci hashing: the top bits of the product mix every bit of
    /// the pattern), below `SETS`.
    #[inline(always)]
    fn set_of(bits: u64) -> usize {
        (bits.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> Self::SHIFT) as usize
    }

    /// The memo's text of `bits`, when it has one.
    #[inline(always)]
    fn hit(&self, i: usize, bits: u64) -> Option<&MemoSlot> {
        let MemoSet(set) = self.sets.get(i)?;
        set.iter().find(|slot| slot.bits == bits)
    }

    /// Appends `v` as [`push_f64`] (and `format!("{v}")`) does.
    ///
    /// The hit is always inlined into the writer's loop and the miss is a call of its own
    /// that does not see `buf` (see [`push_candump_stamp`] for why): left to the compiler, the
    /// whole function was inlined in one build and called in the next (a 4 % swing of the
    /// decoder's instructions).
    #[inline(always)]
    pub fn push(&mut self, buf: &mut Line<'_>, v: f64) {
        let bits = v.to_bits();
        let i = Self::set_of(bits);
        if let Some(slot) = self.hit(i, bits) {
            buf.put_padded(&slot.text, usize::from(slot.len));
            return;
        }
        buf.put(self.miss(v, i));
    }

    /// Appends the first `before_len` bytes of `before` (a signal's `,NAME=`), then `v` as
    /// [`Self::push`] does: a hit is one bounds check for both ([`Line::put_padded_pair`]).
    #[inline(always)]
    pub fn push_after<const N: usize>(
        &mut self,
        buf: &mut Line<'_>,
        before: &[u8; N],
        before_len: usize,
        v: f64,
    ) {
        let bits = v.to_bits();
        let i = Self::set_of(bits);
        if let Some(slot) = self.hit(i, bits) {
            buf.put_padded_pair(before, before_len, &slot.text, usize::from(slot.len));
            return;
        }
        buf.put_padded(before, before_len);
        buf.put(self.miss(v, i));
    }

    /// Formats `v`, keeps its text in the first slot of set `i` and returns it.
    #[cold]
    #[inline(never)]
    fn miss(&mut self, v: f64, i: usize) -> &[u8] {
        self.long.clear();
        push_f64(&mut self.long, v);
        let n = self.long.len();
        match self.sets.get_mut(i) {
            Some(MemoSet(set)) if n <= MEMO_TEXT => {
                set[1] = set[0];
                let slot = &mut set[0];
                slot.bits = v.to_bits();
                slot.len = n as u8;
                slot.text[..n].copy_from_slice(&self.long);
                &slot.text[..n]
            }
            _ => &self.long,
        }
    }
}

const HEX_UPPER: &[u8; 16] = b"0123456789ABCDEF";

/// Appends `v` as `format!("{v:0width$X}")` does.
#[inline]
pub fn push_hex_upper(buf: &mut Vec<u8>, v: u32, width: usize) {
    let digits = (8 - (v.leading_zeros() / 4) as usize).max(1);
    for _ in digits..width {
        buf.push(b'0');
    }
    for k in (0..digits).rev() {
        buf.push(HEX_UPPER[((v >> (4 * k)) & 0xF) as usize]);
    }
}

#[cfg(test)]
mod tests {
    use super::super::row_buf::RowBuf;
    use super::*;
    use proptest::prelude::*;

    fn f64_text(v: f64) -> String {
        let mut b = Vec::new();
        push_f64(&mut b, v);
        String::from_utf8(b).unwrap()
    }

    fn fixed6_text(v: f64) -> String {
        let mut b = Vec::new();
        push_fixed6(&mut b, v);
        String::from_utf8(b).unwrap()
    }

    #[test]
    fn edge_values_match_display() {
        for v in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            0.29,
            28.86,
            -5.0,
            1e-5,
            1e-7,
            1.5e-300,
            123456789.125,
            1e15,
            1e16,
            1e21,
            9_007_199_254_740_991.0,
            -(114_539_036_240_179.0 + 0.125),
            9_007_199_254_740_993.0,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            assert_eq!(f64_text(v), format!("{v}"), "{v:e}");
        }
        for v in [
            0.0,
            -0.0,
            1533226488.193115,
            1533226488.0000005,
            0.0000005,
            0.0000015,
            -1.5,
            2.5e9,
            1e300,
            f64::NAN,
            f64::INFINITY,
        ] {
            assert_eq!(fixed6_text(v), format!("{v:.6}"), "{v:e}");
        }
        // The fast path still takes 17-digit values that cannot tie.
        assert!(!may_tie(0.1 + 0.2, "0.30000000000000004"));
        assert!(!may_tie(3.0 * 0.01 - 40.0, "-39.97"));
        assert!(may_tie(
            -(114_539_036_240_179.0 + 0.125),
            "-114539036240179.12"
        ));
        for (v, w) in [
            (0x1D0, 3),
            (0, 3),
            (0x7FF, 3),
            (0x1234567, 8),
            (0xFFFF_FFFF, 8),
            (5, 0),
        ] {
            let mut b = Vec::new();
            push_hex_upper(&mut b, v, w);
            assert_eq!(String::from_utf8(b).unwrap(), format!("{v:0w$X}"));
        }
    }

    /// The memo's text of `values` (each alone, or after the name of its index: none, a
    /// short one, one of 32 bytes, one longer than the padded array), and `format!`'s.
    fn memo_text<const SETS: usize>(values: &[(f64, usize)]) -> (String, String) {
        const NAMES: [&str; 4] = [
            "",
            ",A=",
            ",ABCDEFGHIJKLMNOPQRSTUVWXYZ0123=",
            ",TOO_LONG_FOR_THE_PADDED_NAME_ARRAY=",
        ];
        let mut memo = F64TextMemo::<SETS>::default();
        let (mut got, mut want) = (RowBuf::with_capacity(1 << 16), String::new());
        for &(v, name) in values {
            let mut line = got.line();
            match NAMES[name] {
                "" => memo.push(&mut line, v),
                text => {
                    let mut padded = [0xAAu8; 32];
                    let n = text.len().min(32);
                    padded[..n].copy_from_slice(&text.as_bytes()[..n]);
                    memo.push_after(&mut line, &padded, n, v);
                    want.push_str(&text[..n]);
                }
            }
            line.push(b';');
            let end = line.end();
            assert!(got.end_line(end));
            want.push_str(&format!("{v};"));
        }
        (String::from_utf8(got.as_bytes().to_vec()).unwrap(), want)
    }

    /// The 16 digits of `us` (`{us:016}`) as [`push_candump_stamp`] takes them.
    fn digit_words(us: u64) -> [u64; 2] {
        let digits = format!("{us:016}").into_bytes();
        let word = |k: usize| u64::from_le_bytes(digits[k..k + 8].try_into().unwrap());
        [word(0), word(8)]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        #[test]
        fn any_double_matches_display(bits in any::<u64>()) {
            let v = f64::from_bits(bits);
            prop_assert_eq!(f64_text(v), format!("{v}"));
        }

        /// Values as CAN signals give them: raw integer times a decimal factor plus offset.
        #[test]
        fn scaled_signals_match_display(raw in -70_000i64..70_000, f in prop::sample::select(vec![0.01, 0.1, 0.05, 1.0 / 3.0, 0.0625, 0.001, 1e-6, 0.24, 1.8e-4]), off in prop::sample::select(vec![0.0, -40.0, -67.67, 100.5])) {
            let v = raw as f64 * f + off;
            prop_assert_eq!(f64_text(v), format!("{v}"));
        }

        /// Doubles with few binary decimals and 16-17 significant digits: where ties are.
        #[test]
        fn short_binary_fractions_match_display(int in 0u64..1 << 50, k in 0u32..256, neg in any::<bool>(), scale in -60i32..4) {
            let v = (int as f64 + f64::from(k) / 256.0) * 2f64.powi(scale) * if neg { -1.0 } else { 1.0 };
            prop_assert_eq!(f64_text(v), format!("{v}"));
        }

        /// The memo prints what `Display` prints, over a stream with repeats and evictions
        /// (a few hundred values for 2 to 16,384 sets, ±0.0, long texts and random bit
        /// patterns), alone or after a name ([`F64TextMemo::push_after`]).
        #[test]
        fn memo_matches_display(picks in prop::collection::vec((0usize..302, any::<u64>(), any::<bool>(), 0usize..4), 1..400), sets in 0usize..3) {
            let mut pool: Vec<f64> = (0..300).map(|k| f64::from(k - 150) * 0.01 - 0.5 * f64::from(k % 3)).collect();
            // -0.0 shares +0.0's slot of an empty memo; the other's text is 24 bytes.
            pool.extend([-0.0, -1.2345678901234567e-300]);
            let values: Vec<(f64, usize)> = picks
                .into_iter()
                .map(|(k, bits, random, name)| (if random { f64::from_bits(bits) } else { pool[k] }, name))
                .collect();
            let (got, want) = match sets {
                0 => memo_text::<2>(&values),
                1 => memo_text::<8>(&values),
                _ => memo_text::<MEMO_SETS>(&values),
            };
            prop_assert_eq!(got, want);
        }

        /// candump's digits print as `{:.6}` of the double the reader makes of them, over
        /// the whole range the reader takes this way (below 2^53 µs) and near its edges.
        #[test]
        fn candump_stamps_match_fixed6(us in prop_oneof![
            0u64..9_007_199_254_740_992,
            0u64..10_000_000,
            7_999_999_000_000_000u64..8_000_001_000_000_000,
            8_589_934_000_000_000u64..8_589_935_000_000_000,
            9_007_199_000_000_000u64..9_007_199_254_740_992,
        ]) {
            let t = us as f64 / 1e6;
            let mut b = RowBuf::with_capacity(32);
            let mut line = b.line();
            push_candump_stamp(&mut line, digit_words(us));
            let end = line.end();
            prop_assert!(b.end_line(end));
            prop_assert_eq!(String::from_utf8(b.as_bytes().to_vec()).unwrap(), format!("{t:.6}"));
        }

        #[test]
        fn timestamps_match_fixed6(us in 0u64..4_000_000_000_000_000, jitter in -3i32..=3, any_bits in any::<u64>()) {
            let v = us as f64 / 1e6;
            let v = f64::from_bits((v.to_bits() as i64 + i64::from(jitter)) as u64);
            prop_assert_eq!(fixed6_text(v), format!("{v:.6}"));
            let w = f64::from_bits(any_bits);
            prop_assert_eq!(fixed6_text(w), format!("{w:.6}"));
        }
    }
}
