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
    let (int, frac) = match s.split_once('.') {
        Some((i, f)) => (i, f),
        None => (s, ""),
    };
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
    // First six fractional digits; further digits are below the microsecond key resolution.
    let mut frac_us = 0u64;
    for i in 0..6 {
        let digit = frac.as_bytes().get(i).map_or(0, |c| u64::from(c - b'0'));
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
pub fn number(s: &str, field: &'static str) -> Result<Option<f64>, FieldError> {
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
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(Some(v)),
        _ => err(field, s),
    }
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
    let int_len = value.find('.').unwrap_or(value.len());
    if !(3..=5).contains(&int_len)
        || !value[..int_len].bytes().all(|c| c.is_ascii_digit())
        || !value[int_len..].bytes().skip(1).all(|c| c.is_ascii_digit())
    {
        return err(field, value);
    }
    let deg_len = int_len - 2;
    let deg: f64 = match value[..deg_len].parse::<u32>() {
        Ok(d) => f64::from(d),
        Err(_) => return err(field, value),
    };
    let min: f64 = match value[deg_len..].parse::<f64>() {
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

    #[test]
    fn numbers_reject_non_nmea_forms() {
        assert_eq!(number("-31.442", "n").unwrap(), Some(-31.442));
        assert_eq!(number("+00.39", "n").unwrap(), Some(0.39));
        for bad in ["1e5", "inf", "NaN", ".", "-", "1.2.3", " 1"] {
            assert!(number(bad, "n").is_err(), "{bad}");
        }
    }
}
