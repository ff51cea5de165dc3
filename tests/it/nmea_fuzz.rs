//! Fuzz-style properties of the NMEA parser: random bytes, truncations, bit flips and
//! structurally plausible garbage never panic, every line is accounted for in exactly one
//! statistics bucket, anything that does come out as a fix is physically sane, and (with
//! checksums required) no truncation or single-bit corruption of a valid sentence is accepted.

use canav::gnss::frame::checksum;
use canav::gnss::{GnssFix, NmeaParser, NmeaStats};
use proptest::prelude::*;

/// Valid sentences of every supported type (from the gpsd logs and NMEA 0183 examples).
const VALID: &[&str] = &[
    "$GNRMC,223745.00,A,3806.62964,N,12237.61382,W,0.040,,110720,,,D,V*0E",
    "$GNVTG,,T,,M,0.040,N,0.075,K,D*3E",
    "$GNGGA,223745.00,3806.62964,N,12237.61382,W,2,12,0.54,83.1,M,-29.5,M,,0000*44",
    "$GNGSA,A,3,29,20,18,16,51,13,44,26,,,,,0.99,0.54,0.83,1*0E",
    "$GNGST,223745.00,228650,2.5,2.4,126,0.98,1.0,3.1*41",
    "$GPHDT,25.50,T*37",
    "$GNZDA,223745.00,11,07,2020,00,00*7A",
    "$GNGLL,4739.71890,N,12219.58362,W,055234.200,A,A*5F",
    "$GPGGA,132820.60,4134.49821229,N,09345.03351845,W,2,09,1.0,278.020,M,-31.442,M,7.6,0133*7E",
];

fn feed(p: &mut NmeaParser, lines: &[String]) -> Vec<GnssFix> {
    let mut out: Vec<GnssFix> = lines.iter().filter_map(|l| p.push_line(l)).collect();
    out.extend(p.flush());
    out.extend(p.finish());
    out
}

fn assert_accounted(st: &NmeaStats) {
    assert_eq!(
        st.lines,
        st.blank_or_comment
            + st.bad_checksum
            + st.malformed
            + st.unsupported
            + st.late
            + st.decoded,
        "{st:?}"
    );
    assert_eq!(
        st.epochs,
        st.fixes + st.no_fix_epochs + st.undated_epochs,
        "{st:?}"
    );
}

fn assert_sane(f: &GnssFix) {
    assert!(f.t_unix.is_finite());
    assert!(f.lat_deg.is_finite() && f.lat_deg.abs() <= 90.0, "{f:?}");
    assert!(f.lon_deg.is_finite() && f.lon_deg.abs() <= 180.0, "{f:?}");
    for v in [f.alt_msl_m, f.alt_hae_m, f.geoid_sep_m]
        .into_iter()
        .flatten()
    {
        assert!(v.is_finite(), "{f:?}");
    }
    for v in [
        f.hdop,
        f.speed_mps,
        f.sigma_lat_m,
        f.sigma_lon_m,
        f.sigma_alt_m,
    ]
    .into_iter()
    .flatten()
    {
        assert!(v.is_finite() && v >= 0.0, "{f:?}");
    }
    for v in [f.course_deg, f.heading_deg].into_iter().flatten() {
        assert!((0.0..=360.0).contains(&v), "{f:?}");
    }
}

/// A field made of the characters NMEA fields are made of, so the field decoders are reached.
fn nmea_field() -> impl Strategy<Value = String> {
    prop_oneof![
        Just(String::new()),
        "[0-9]{1,12}",
        "[-+]?[0-9]{0,6}\\.[0-9]{0,9}",
        "[NSEWAVTMKDN]",
        "[0-9.NSEW+-]{1,10}",
    ]
}

fn with_checksum(body: &str) -> String {
    format!("${body}*{:02X}", checksum(body.as_bytes()))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn random_bytes_never_panic(lines in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..120), 1..20)) {
        let lines: Vec<String> = lines.iter().map(|b| String::from_utf8_lossy(b).into_owned()).collect();
        let mut p = NmeaParser::new(chrono::NaiveDate::from_ymd_opt(2020, 7, 11));
        for f in feed(&mut p, &lines) {
            assert_sane(&f);
        }
        assert_accounted(p.stats());
    }

    #[test]
    fn plausible_fields_with_valid_checksums_never_panic(
        sentences in prop::collection::vec(
            (prop::sample::select(vec!["GGA", "RMC", "VTG", "GSA", "GST", "HDT", "ZDA", "GLL", "GSV"]),
             prop::sample::select(vec!["GP", "GN", "GL", "GA", "GB", "BD", "QZ"]),
             prop::collection::vec(nmea_field(), 0..20)),
            1..30),
    ) {
        let lines: Vec<String> = sentences
            .iter()
            .map(|(kind, talker, fields)| with_checksum(&format!("{talker}{kind},{}", fields.join(","))))
            .collect();
        let mut p = NmeaParser::new(chrono::NaiveDate::from_ymd_opt(2020, 7, 11));
        for f in feed(&mut p, &lines) {
            assert_sane(&f);
        }
        let st = p.stats();
        assert_accounted(st);
        prop_assert_eq!(st.bad_checksum, 0);
    }

    #[test]
    fn truncated_sentences_never_panic_and_are_rejected_when_checksums_are_required(
        idx in 0..VALID.len(), cut in 0usize..120,
    ) {
        let s = VALID[idx];
        let cut = cut % s.len();
        let line = &s[..cut];
        let mut lenient = NmeaParser::new(chrono::NaiveDate::from_ymd_opt(2020, 7, 11));
        for f in feed(&mut lenient, &[line.to_string()]) {
            assert_sane(&f);
        }
        assert_accounted(lenient.stats());
        let mut strict = NmeaParser::new(None).require_checksum(true);
        strict.push_line(line);
        prop_assert_eq!(strict.stats().decoded, 0, "accepted truncation {:?}", line);
    }

    #[test]
    fn single_bit_flips_never_panic_and_are_rejected_when_checksums_are_required(
        idx in 0..VALID.len(), pos in 0usize..120, bit in 0u8..8,
    ) {
        let s = VALID[idx].as_bytes();
        let pos = pos % s.len();
        let mut b = s.to_vec();
        b[pos] ^= 1 << bit;
        let line = String::from_utf8_lossy(&b).into_owned();
        let mut lenient = NmeaParser::new(chrono::NaiveDate::from_ymd_opt(2020, 7, 11));
        for f in feed(&mut lenient, std::slice::from_ref(&line)) {
            assert_sane(&f);
        }
        assert_accounted(lenient.stats());
        // A flip that creates a new '$' makes the parser resync on a shorter sentence whose
        // XOR can match by chance (1 in 256), and the case of a checksum hex digit does not
        // matter; every other single-bit flip must be caught.
        if b[pos] != b'$' && !line.eq_ignore_ascii_case(VALID[idx]) {
            let mut strict = NmeaParser::new(None).require_checksum(true);
            strict.push_line(&line);
            prop_assert_eq!(strict.stats().decoded, 0, "accepted corruption {:?}", line);
        }
    }
}

#[test]
fn every_valid_sample_decodes() {
    let mut p = NmeaParser::new(None).require_checksum(true);
    for s in VALID {
        p.push_line(s);
    }
    assert_eq!(p.stats().decoded, VALID.len() as u64, "{:?}", p.stats());
}
