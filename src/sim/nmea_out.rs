//! NMEA 0183 sentence writer for the simulator: GGA, RMC, GST and VTG with correct checksums,
//! `$GP` talker, CRLF line endings. Fields follow NMEA 0183 v3.01 / v4.x (RMC and VTG carry the
//! mode indicator).

use std::fmt::Write as _;

/// One receiver epoch to write.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmeaEpoch {
    /// UTC epoch of the fix, Unix seconds.
    pub t_unix: f64,
    /// `None` = no fix (the receiver still outputs sentences with empty fields).
    pub fix: Option<NmeaFix>,
    pub sats: u8,
}

/// Position/velocity part of an epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmeaFix {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Ellipsoidal height, m (GGA gets MSL = h − N and N).
    pub h_m: f64,
    pub geoid_sep_m: f64,
    /// GGA quality indicator (1 GPS, 2 DGPS, ...).
    pub quality: u8,
    pub hdop: f64,
    /// Ground speed, m/s, and course over ground, deg from true north.
    pub speed_mps: f64,
    pub course_deg: f64,
    /// GST: pseudorange RMS and 1σ errors, m.
    pub rms_m: f64,
    pub sigma_lat_m: f64,
    pub sigma_lon_m: f64,
    pub sigma_alt_m: f64,
}

/// XOR checksum of the characters between `$` and `*`.
pub fn checksum(body: &str) -> u8 {
    body.bytes().fold(0u8, |c, b| c ^ b)
}

fn finish(body: String, out: &mut String) {
    let _ = write!(out, "${}*{:02X}\r\n", body, checksum(&body));
}

fn hms(t_unix: f64) -> (String, String) {
    // Round to centiseconds first so 59.999 s does not print as 60.00.
    let cs = (t_unix * 100.0).round() as i64;
    let secs = cs.div_euclid(100);
    let frac = cs.rem_euclid(100);
    let dt = chrono::DateTime::from_timestamp(secs, 0).unwrap_or_default();
    (
        format!("{}.{:02}", dt.format("%H%M%S"), frac),
        dt.format("%d%m%y").to_string(),
    )
}

/// `ddmm.mmmmmmm,H` (latitude, 2 degree digits) or `dddmm.mmmmmmm,H` (longitude, 3): minutes
/// that round up to 60 carry into the degrees.
fn angle_field(value_deg: f64, deg_digits: usize, pos: char, neg: char) -> String {
    let a = value_deg.abs();
    let mut d = a.trunc();
    let mut m = (a - d) * 60.0;
    if (m * 1e7).round() >= 60.0 * 1e7 {
        d += 1.0;
        m = 0.0;
    }
    format!(
        "{:0w$}{:010.7},{}",
        d as u32,
        m,
        if value_deg >= 0.0 { pos } else { neg },
        w = deg_digits
    )
}

fn lat_field(lat: f64) -> String {
    angle_field(lat, 2, 'N', 'S')
}

fn lon_field(lon: f64) -> String {
    angle_field(lon, 3, 'E', 'W')
}

/// Appends the GGA, GST, RMC and VTG sentences of one epoch to `out`.
pub fn write_epoch(e: &NmeaEpoch, out: &mut String) {
    let (time, date) = hms(e.t_unix);
    match &e.fix {
        Some(f) => {
            let msl = f.h_m - f.geoid_sep_m;
            finish(
                format!(
                    "GPGGA,{time},{},{},{},{:02},{:.1},{:.3},M,{:.3},M,,",
                    lat_field(f.lat_deg),
                    lon_field(f.lon_deg),
                    f.quality,
                    e.sats,
                    f.hdop,
                    msl,
                    f.geoid_sep_m
                ),
                out,
            );
            let semi = f.sigma_lat_m.max(f.sigma_lon_m);
            let minor = f.sigma_lat_m.min(f.sigma_lon_m);
            finish(
                format!(
                    "GPGST,{time},{:.2},{:.2},{:.2},{:.1},{:.3},{:.3},{:.3}",
                    f.rms_m, semi, minor, 0.0, f.sigma_lat_m, f.sigma_lon_m, f.sigma_alt_m
                ),
                out,
            );
            let knots = f.speed_mps * 3600.0 / 1852.0;
            finish(
                format!(
                    "GPRMC,{time},A,{},{},{:.3},{:.2},{date},,,{}",
                    lat_field(f.lat_deg),
                    lon_field(f.lon_deg),
                    knots,
                    f.course_deg,
                    if f.quality == 2 { 'D' } else { 'A' }
                ),
                out,
            );
            finish(
                format!(
                    "GPVTG,{:.2},T,,M,{:.3},N,{:.3},K,{}",
                    f.course_deg,
                    knots,
                    f.speed_mps * 3.6,
                    if f.quality == 2 { 'D' } else { 'A' }
                ),
                out,
            );
        }
        None => {
            finish(format!("GPGGA,{time},,,,,0,{:02},,,M,,M,,", e.sats), out);
            finish(format!("GPRMC,{time},V,,,,,,,{date},,,N"), out);
            finish("GPVTG,,T,,M,,N,,K,N".to_string(), out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fix() -> NmeaFix {
        NmeaFix {
            lat_deg: 44.2312,
            lon_deg: -76.486,
            h_m: 60.0,
            geoid_sep_m: -35.0,
            quality: 1,
            hdop: 0.9,
            speed_mps: 10.0,
            course_deg: 45.5,
            rms_m: 1.2,
            sigma_lat_m: 1.0,
            sigma_lon_m: 1.1,
            sigma_alt_m: 2.0,
        }
    }

    #[test]
    fn checksum_of_known_sentence() {
        // Classic example from the NMEA literature.
        let body = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,";
        assert_eq!(checksum(body), 0x47);
    }

    #[test]
    fn epoch_fields_and_checksums() {
        let mut s = String::new();
        // 2017-08-21T21:00:05.5Z
        write_epoch(
            &NmeaEpoch {
                t_unix: 1_503_349_205.5,
                fix: Some(fix()),
                sats: 9,
            },
            &mut s,
        );
        let lines: Vec<&str> = s.split("\r\n").filter(|l| !l.is_empty()).collect();
        assert_eq!(lines.len(), 4);
        for l in &lines {
            let (body, cs) = l[1..].split_once('*').unwrap();
            assert_eq!(u8::from_str_radix(cs, 16).unwrap(), checksum(body), "{l}");
        }
        assert!(
            lines[0].starts_with(
                "$GPGGA,210005.50,4413.8720000,N,07629.1600000,W,1,09,0.9,95.000,M,-35.000,M,,"
            ),
            "{}",
            lines[0]
        );
        assert!(lines[2].contains(",210817,"), "{}", lines[2]);
        // 10 m/s = 19.438 kn = 36 km/h
        assert!(lines[3].contains("19.438,N,36.000,K"), "{}", lines[3]);
    }

    #[test]
    fn no_fix_epoch_has_empty_position() {
        let mut s = String::new();
        write_epoch(
            &NmeaEpoch {
                t_unix: 1_503_349_205.0,
                fix: None,
                sats: 2,
            },
            &mut s,
        );
        assert!(s.starts_with("$GPGGA,210005.00,,,,,0,02,"));
        assert!(s.contains("$GPRMC,210005.00,V,"));
    }

    #[test]
    fn minutes_never_round_to_sixty() {
        assert_eq!(lat_field(10.999_999_999_9), "1100.0000000,N");
    }
}
