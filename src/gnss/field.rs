//! Decoders for the NMEA field types shared by several sentences: UTC time of day, ddmmyy date,
//! `ddmm.mmmm` latitude / longitude with hemisphere, plain numbers.
//!
//! Convention everywhere: an EMPTY field is `Ok(None)` (the receiver has no value, e.g. during fix
//! loss); a NON-EMPTY field that does not parse is `Err` (corruption that slipped past the
//! checksum, or a sentence without one), and the caller drops the whole sentence.

use std::fmt;

/// A non-empty field that does not decode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    pub field: &'static str,
    pub value: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "bad {} {:?}", self.field, self.value)
    }
}

fn err<T>(field: &'static str, value: &str) -> Result<T, FieldError> {
    // Keep reasons short: a garbage field can be 250 bytes long.
    let value: String = value.chars().take(24).collect();
    Err(FieldError { field, value })
}

pub const US_PER_DAY: u64 = 86_400_000_000;

/// `hhmmss[.s...]` -> microseconds since 00:00 UTC. Seconds up to 60 (leap second).
///
/// Integer arithmetic on the digits, so `204133.00` and `204133.000` (GGA and ZDA of one epoch)
/// give the identical key the epoch assembler compares.
pub fn time_of_day_us(s: &str, field: &'static str) -> Result<Option<u64>, FieldError> {
    if s.is_empty() {
        return Ok(None);
    }
    // Bytes, not `split_once('.')` (its char searcher was ≈ a third of the 380 instructions
    // of a call, callgrind); `.` is ASCII, so the byte split is the char split.
    let b = s.as_bytes();
    let (int, frac) = match b.split_at_checked(6) {
        Some((int, [b'.', frac @ ..])) => (int, frac),
        Some((int, [])) => (int, &[][..]),
        _ => return err(field, s),
    };
    if !int.iter().chain(frac).all(u8::is_ascii_digit) {
        return err(field, s);
    }
    let d = |i: usize| u64::from(int[i] - b'0');
    let (hh, mm, ss) = (d(0) * 10 + d(1), d(2) * 10 + d(3), d(4) * 10 + d(5));
    if hh > 23 || mm > 59 || ss > 60 {
        return err(field, s);
    }
    // First six fractional digits; further digits are below the microsecond key resolution.
    let mut frac_us = 0u64;
    for i in 0..6 {
        let digit = frac.get(i).map_or(0, |c| u64::from(c - b'0'));
        frac_us = frac_us * 10 + digit;
    }
    Ok(Some(((hh * 60 + mm) * 60 + ss) * 1_000_000 + frac_us))
}

/// `ddmmyy` -> (day, month, two-digit year). Calendar validity is checked by the caller once the
/// century is known.
pub fn ddmmyy(s: &str, field: &'static str) -> Result<Option<(u32, u32, u32)>, FieldError> {
    if s.is_empty() {
        return Ok(None);
    }
    let b = s.as_bytes();
    if b.len() != 6 || !b.iter().all(u8::is_ascii_digit) {
        return err(field, s);
    }
    let d = |i: usize| u32::from(b[i] - b'0') * 10 + u32::from(b[i + 1] - b'0');
    Ok(Some((d(0), d(2), d(4))))
}

/// Unsigned decimal integer.
pub fn uint(s: &str, field: &'static str) -> Result<Option<u32>, FieldError> {
    if s.is_empty() {
        return Ok(None);
    }
    if s.len() > 9 || !s.bytes().all(|c| c.is_ascii_digit()) {
        return err(field, s);
    }
    s.parse().map(Some).or_else(|_| err(field, s))
}

/// Finite decimal number (`+`/`-` sign allowed; no exponent, no inf/nan — those are not NMEA).
///
/// Inlined: ~15 numbers a receiver cycle, and a call returned its 48-byte `Result` through
/// memory.
#[inline]
pub fn number(s: &str, field: &'static str) -> Result<Option<f64>, FieldError> {
    if s.is_empty() {
        return Ok(None);
    }
    let digits = s.strip_prefix(['+', '-']).unwrap_or(s);
    // `exact_decimal` takes only digits with at most one dot, not a lone dot: every number it
    // reads passes the checks below, which a plain number then needs no passes of its own for
    // (two scans of each field, ≈ 25 % of `number`).
    if let Some(v) = exact_decimal(digits.as_bytes()) {
        return Ok(Some(if s.starts_with('-') { -v } else { v }));
    }
    let ok = !digits.is_empty()
        && digits.bytes().all(|c| c.is_ascii_digit() || c == b'.')
        && digits.bytes().filter(|&c| c == b'.').count() <= 1
        && digits != ".";
    if !ok {
        return err(field, s);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(Some(v)),
        _ => err(field, s),
    }
}

/// `m` followed by the decimal `digits`, as an integer; `None` at a byte that is not a digit.
/// The caller bounds the number of digits, so that it cannot wrap. One loop per part: a
/// `chain` of the integer and fraction digits tested which part it was in at every digit
/// (≈ a third of a number's instructions, callgrind).
#[inline]
fn digits_value(mut m: u64, digits: &[u8]) -> Option<u64> {
    for &c in digits {
        let d = c.wrapping_sub(b'0');
        if d > 9 {
            return None;
        }
        m = m * 10 + u64::from(d);
    }
    Some(m)
}

/// Powers of ten that are exact doubles (10^22 < 2^53 · 2^22 is the last one).
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// Most digits [`exact_decimal`] reads: 19 nines are below 2^64, so the integer cannot wrap.
const MAX_EXACT_DIGITS: usize = 19;
/// Integers up to 2^53 are exact doubles.
const EXACT_INT: u64 = 1 << 53;

/// The value of `digits[.digits]` (ASCII digits with at most one dot, not only a dot) as
/// `str::parse::<f64>` gives it, when that can be had with one division; `None` otherwise
/// (an integer of the digits above 2^53, more than 22 decimals or 19 digits, any other byte).
///
/// Clinger's fast path, the one `core`'s own parser takes first: with the digits read as an
/// integer m ≤ 2^53 and k ≤ 22 decimals, m and 10^k are exact doubles, so the IEEE quotient
/// m / 10^k is the correctly rounded value of the decimal, which is what `parse` returns.
/// NMEA numbers (`67.116`, `3743.2600244`'s minutes) are all of this shape; `parse` spent
/// ≈ 200 instructions on each, mostly its general grammar (callgrind). The digits are one
/// loop with one test each (a per-digit count of significant digits and an optional decimal
/// counter were ≈ 23 instructions a digit). `tests::exact_decimal_is_parse` checks it
/// against `parse`.
fn exact_decimal(digits: &[u8]) -> Option<f64> {
    // A byte loop: numbers are a few bytes, shorter than a `memchr` call costs.
    let (int, frac) = match digits.iter().position(|&c| c == b'.') {
        Some(dot) => (&digits[..dot], &digits[dot + 1..]),
        None => (digits, &[][..]),
    };
    let n = int.len() + frac.len();
    if n == 0 || n > MAX_EXACT_DIGITS {
        return None;
    }
    // A second dot is not a digit: it ends the fast path here.
    let m = digits_value(digits_value(0, int)?, frac)?;
    if m > EXACT_INT {
        return None;
    }
    POW10.get(frac.len()).map(|p| m as f64 / p)
}

/// `ddmm.mmmm` / `dddmm.mmmm` + hemisphere -> signed degrees.
///
/// The integer degrees are split off the digit string and only the minutes go through floating
/// point (`deg + min/60`), the same exactness-preserving split gpsd's `do_lat_lon` adopted after
/// the "fuzzy arithmetic" regressions (`modf(v/100)` can turn 41°34.5' into 41°34.4999...').
/// `None` when the value or the hemisphere is empty (gpsd: all four fields or no position).
pub fn angle(
    value: &str,
    hemi: &str,
    field: &'static str,
    max_deg: f64,
) -> Result<Option<f64>, FieldError> {
    if value.is_empty() || hemi.is_empty() {
        return Ok(None);
    }
    let sign = match (field, hemi) {
        ("latitude", "N") | ("longitude", "E") => 1.0,
        ("latitude", "S") | ("longitude", "W") => -1.0,
        _ => return err(field, hemi),
    };
    // Bytes throughout (`.` is ASCII): `find`'s char searcher and `parse::<u32>` were more
    // than half of the ≈ 600 instructions of a call (callgrind).
    let b = value.as_bytes();
    let int_len = b.iter().position(|&c| c == b'.').unwrap_or(b.len());
    let (int, frac) = b.split_at(int_len);
    if !(3..=5).contains(&int_len)
        || !int.iter().all(u8::is_ascii_digit)
        || !frac.iter().skip(1).all(u8::is_ascii_digit)
    {
        return err(field, value);
    }
    let deg_len = int_len - 2;
    // At most 3 checked digits: the value `parse::<u32>` gives, without its overflow checks.
    let deg = int[..deg_len]
        .iter()
        .fold(0u32, |d, c| d * 10 + u32::from(c - b'0'));
    let deg = f64::from(deg);
    let minutes = &value[deg_len..];
    let min = exact_decimal(minutes.as_bytes()).map_or_else(|| minutes.parse::<f64>(), Ok);
    let min: f64 = match min {
        Ok(m) if (0.0..60.0).contains(&m) => m,
        _ => return err(field, value),
    };
    let v = deg + min / 60.0;
    if v > max_deg {
        return err(field, value);
    }
    Ok(Some(sign * v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_keys_ignore_trailing_zero_digits() {
        assert_eq!(
            time_of_day_us("204133.00", "t"),
            time_of_day_us("204133.000", "t")
        );
        assert_eq!(
            time_of_day_us("132820.60", "t").unwrap(),
            Some(((13 * 60 + 28) * 60 + 20) * 1_000_000 + 600_000)
        );
        assert_eq!(time_of_day_us("", "t").unwrap(), None);
        assert!(time_of_day_us("246000", "t").is_err());
        assert!(time_of_day_us("12345", "t").is_err());
        assert!(time_of_day_us("123456.-1", "t").is_err());
    }

    #[test]
    fn angle_matches_degrees_plus_minutes() {
        let lat = angle("4134.49821229", "N", "latitude", 90.0)
            .unwrap()
            .unwrap();
        assert!((lat - (41.0 + 34.49821229 / 60.0)).abs() < 1e-12);
        let lon = angle("09345.03351845", "W", "longitude", 180.0)
            .unwrap()
            .unwrap();
        assert!((lon + (93.0 + 45.03351845 / 60.0)).abs() < 1e-12);
        assert_eq!(angle("", "N", "latitude", 90.0).unwrap(), None);
        assert_eq!(angle("4134.5", "", "latitude", 90.0).unwrap(), None);
        assert!(angle("4134.5", "E", "latitude", 90.0).is_err());
        assert!(angle("4175.0", "N", "latitude", 90.0).is_err());
        assert!(angle("9100.0", "N", "latitude", 90.0).is_err());
        assert!(angle("41x4.5", "N", "latitude", 90.0).is_err());
    }

    proptest::proptest! {
        /// The fast path gives `parse`'s double, bit for bit, on the NMEA number shapes
        /// (leading zeros, no integer or no fraction part, up to 25 digits either side, so
        /// that both the fast path and its refusals are exercised).
        #[test]
        fn exact_decimal_is_parse(
            int in "[0-9]{0,12}|0{0,6}[0-9]{0,20}|900719925474099[0-9]",
            frac in proptest::option::of("[0-9]{0,12}|[0-9]{0,25}"),
            sign in "[+-]?",
        ) {
            let s = match &frac {
                Some(f) => format!("{int}.{f}"),
                None => int.clone(),
            };
            if let Some(v) = exact_decimal(s.as_bytes()) {
                let want: f64 = s.parse().expect("digits parse");
                proptest::prop_assert_eq!(v.to_bits(), want.to_bits(), "{}", s);
            }
            let signed = format!("{sign}{s}");
            let want = match signed.parse::<f64>() {
                Ok(v) if v.is_finite() && !s.is_empty() && s != "." => Some(v.to_bits()),
                _ => None,
            };
            let got = number(&signed, "n").ok().flatten().map(f64::to_bits);
            proptest::prop_assert_eq!(got, want, "{}", signed);
        }
    }

    /// `number` as it was before its fast path was taken first: the checks, then
    /// `exact_decimal`, then `parse`.
    fn number_reference(s: &str, field: &'static str) -> Result<Option<f64>, FieldError> {
        if s.is_empty() {
            return Ok(None);
        }
        let digits = s.strip_prefix(['+', '-']).unwrap_or(s);
        let ok = !digits.is_empty()
            && digits.bytes().all(|c| c.is_ascii_digit() || c == b'.')
            && digits.bytes().filter(|&c| c == b'.').count() <= 1
            && digits != ".";
        if !ok {
            return err(field, s);
        }
        if let Some(v) = exact_decimal(digits.as_bytes()) {
            return Ok(Some(if s.starts_with('-') { -v } else { v }));
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => err(field, s),
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(20_000))]

        /// `number` gives the reference's value (bit for bit) or its error, on numbers and
        /// on near-numbers (signs, dots, exponents, letters, spaces anywhere).
        #[test]
        fn number_agrees_with_reference(s in "[+-]?[0-9]{0,18}\\.?[0-9]{0,18}|[0-9+\\-.eE a]{0,20}") {
            let got = number(&s, "n").map(|v| v.map(f64::to_bits));
            let want = number_reference(&s, "n").map(|v| v.map(f64::to_bits));
            proptest::prop_assert_eq!(got, want, "{:?}", s);
        }
    }

    /// `time_of_day_us` as it was written with `str` searches, before the byte parsing.
    fn time_of_day_reference(s: &str, field: &'static str) -> Result<Option<u64>, FieldError> {
        if s.is_empty() {
            return Ok(None);
        }
        let (int, frac) = s.split_once('.').unwrap_or((s, ""));
        let b = int.as_bytes();
        if b.len() != 6
            || !b.iter().all(u8::is_ascii_digit)
            || !frac.bytes().all(|c| c.is_ascii_digit())
        {
            return err(field, s);
        }
        let d = |i: usize| u64::from(b[i] - b'0');
        let (hh, mm, ss) = (d(0) * 10 + d(1), d(2) * 10 + d(3), d(4) * 10 + d(5));
        if hh > 23 || mm > 59 || ss > 60 {
            return err(field, s);
        }
        let frac_us = (0..6).fold(0, |us, i| {
            us * 10 + frac.as_bytes().get(i).map_or(0, |c| u64::from(c - b'0'))
        });
        Ok(Some(((hh * 60 + mm) * 60 + ss) * 1_000_000 + frac_us))
    }

    /// `angle` as it was written with `str` searches and `parse`, before the byte parsing.
    fn angle_reference(
        value: &str,
        hemi: &str,
        field: &'static str,
        max_deg: f64,
    ) -> Result<Option<f64>, FieldError> {
        if value.is_empty() || hemi.is_empty() {
            return Ok(None);
        }
        let sign = match (field, hemi) {
            ("latitude", "N") | ("longitude", "E") => 1.0,
            ("latitude", "S") | ("longitude", "W") => -1.0,
            _ => return err(field, hemi),
        };
        let int_len = value.find('.').unwrap_or(value.len());
        if !(3..=5).contains(&int_len)
            || !value[..int_len].bytes().all(|c| c.is_ascii_digit())
            || !value[int_len..].bytes().skip(1).all(|c| c.is_ascii_digit())
        {
            return err(field, value);
        }
        let deg_len = int_len - 2;
        let Ok(deg) = value[..deg_len].parse::<u32>() else {
            return err(field, value);
        };
        let min = match value[deg_len..].parse::<f64>() {
            Ok(m) if (0.0..60.0).contains(&m) => m,
            _ => return err(field, value),
        };
        let v = f64::from(deg) + min / 60.0;
        if v > max_deg {
            return err(field, value);
        }
        Ok(Some(sign * v))
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(20_000))]

        /// The byte parsing of times gives the reference's key or its error, on times and
        /// near-times (other lengths, second dots, signs, letters, non-ASCII).
        #[test]
        fn time_of_day_agrees_with_reference(
            s in concat!(
                "[0-9]{6}(\\.[0-9]{0,9})?",
                "|[0-2][0-9][0-6][0-9][0-6][0-9]\\.?[0-9]{0,3}",
                "|[0-9.+\\-aé ]{0,10}",
            ),
        ) {
            proptest::prop_assert_eq!(time_of_day_us(&s, "t"), time_of_day_reference(&s, "t"));
        }

        /// The byte parsing of angles gives the reference's value (bit for bit) or its error.
        #[test]
        fn angle_agrees_with_reference(
            value in "[0-9]{1,6}(\\.[0-9]{0,12})?|[0-9]{4,5}\\.[0-9]{0,8}|[0-9.\\-+eé ]{0,10}",
            hemi in "[NSEWX]?",
            lat in proptest::bool::ANY,
        ) {
            let (field, max) = if lat { ("latitude", 90.0) } else { ("longitude", 180.0) };
            let bits = |r: Result<Option<f64>, FieldError>| r.map(|v| v.map(f64::to_bits));
            proptest::prop_assert_eq!(
                bits(angle(&value, &hemi, field, max)),
                bits(angle_reference(&value, &hemi, field, max))
            );
        }
    }

    #[test]
    fn exact_decimal_takes_the_nmea_shapes() {
        for s in [
            "67.116",
            "-35.000",
            "0.9",
            "43.2600244",
            "161448.00",
            "5.",
            ".5",
            "0",
            // Up to 2^53 the integer of the digits is exact, however many digits it has.
            "9007199254740992",
            "000000000000000001.5",
        ] {
            let digits = s.trim_start_matches('-');
            assert!(exact_decimal(digits.as_bytes()).is_some(), "{s}");
        }
        for s in [
            "",
            ".",
            "1.2.3",
            // 2^53 + 1: not an exact double.
            "9007199254740993",
            "90071992547409.93",
            "12345678901234567890",
            "1e5",
            "0.12345678901234567890123",
        ] {
            assert!(exact_decimal(s.as_bytes()).is_none(), "{s}");
        }
    }

    #[test]
    fn numbers_reject_non_nmea_forms() {
        assert_eq!(number("-31.442", "n").unwrap(), Some(-31.442));
        assert_eq!(number("+00.39", "n").unwrap(), Some(0.39));
        for bad in ["1e5", "inf", "NaN", ".", "-", "1.2.3", " 1"] {
            assert!(number(bad, "n").is_err(), "{bad}");
        }
    }
}
