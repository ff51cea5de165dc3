//! Doubles with a fixed number of decimals into a `Vec<u8>`, byte-identical to
//! `format!("{v:.D$}")` (`solution.csv` writes every column this way; `std::fmt`'s exact
//! formatting was ≈ 1 k instructions per number).
//!
//! **Why the digits are the same.** `{:.D}` prints the exact binary value of `v` rounded to D
//! decimals (a sign first when `v` is negative, −0 included). With `p = |v|·10^D` computed in
//! one rounding (10^D is exact for D ≤ 22), the exact product `x` is within ulp(p)/2 of `p`;
//! below 2^45 that is at most 2^-8. When `p` is also within 0.496 of the integer `m` nearest it,
//! `|x − m| < 0.496 + 2^-8 < 0.5`, so `m` is `x` rounded, with no tie possible, and the text is
//! `m`'s digits with the point D places from the right. Anything else (within 0.004 of a tie,
//! ≥ 2^45 after scaling, non-finite) goes through `std::fmt`.

use std::io::Write;

/// Scaled values from 2^45 on go to `std::fmt` (see the module doc).
const MAX_SCALED: f64 = 35_184_372_088_832.0;

/// Appends `v` as `format!("{v:.D$}")` does, for D ≤ 15.
#[inline]
pub fn push_fixed<const D: usize>(buf: &mut Vec<u8>, v: f64) {
    const { assert!(D <= 15) };
    let scale = 10f64.powi(D as i32);
    let p = v.abs() * scale;
    let m = p.round();
    if p < MAX_SCALED && (p - m).abs() < 0.496 {
        let m = m as u64;
        if v.is_sign_negative() {
            buf.push(b'-');
        }
        let pow = 10u64.pow(D as u32);
        buf.extend_from_slice(itoa::Buffer::new().format(m / pow).as_bytes());
        if D > 0 {
            let mut digits = [b'0'; 16];
            digits[0] = b'.';
            let mut f = m % pow;
            for d in digits[1..=D].iter_mut().rev() {
                *d = b'0' + (f % 10) as u8;
                f /= 10;
            }
            buf.extend_from_slice(&digits[..=D]);
        }
        return;
    }
    let _ = write!(buf, "{v:.D$}");
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn text<const D: usize>(v: f64) -> String {
        let mut b = Vec::new();
        push_fixed::<D>(&mut b, v);
        String::from_utf8(b).expect("ascii")
    }

    #[test]
    fn edge_values_match_std_fmt() {
        let cases = [
            0.0,
            -0.0,
            -0.0001,
            0.0005,
            0.0015,
            0.0025,
            -0.0025,
            1.0005,
            2.675,
            0.125,
            0.0625,
            999.9995,
            1533226487.9125,
            1533226487.91249,
            -122.123456789,
            37.4000000005,
            1e-300,
            5e-324,
            1e12,
            3.5e13,
            1e20,
            f64::MAX,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for v in cases {
            assert_eq!(text::<3>(v), format!("{v:.3}"), "{v:e}");
            assert_eq!(text::<9>(v), format!("{v:.9}"), "{v:e}");
            assert_eq!(text::<0>(v), format!("{v:.0}"), "{v:e}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]
        #[test]
        fn fixed_matches_std_fmt(bits in any::<u64>(), x in -2.0e9f64..2.0e9, y in -400.0f64..400.0) {
            let raw = f64::from_bits(bits);
            for v in [raw, x, y] {
                prop_assert_eq!(text::<3>(v), format!("{v:.3}"));
                prop_assert_eq!(text::<9>(v), format!("{v:.9}"));
                prop_assert_eq!(text::<6>(v), format!("{v:.6}"));
            }
        }

        /// Values on and near ties of the printed decimals.
        #[test]
        fn near_ties_match_std_fmt(m in -10_000_000i64..10_000_000, nudge in -3i64..=3) {
            let tie = (m as f64 + 0.5) / 1000.0;
            let v = f64::from_bits((tie.to_bits() as i64 + nudge) as u64);
            prop_assert_eq!(text::<3>(v), format!("{v:.3}"));
        }
    }
}
