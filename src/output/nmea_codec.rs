//! NMEA 0183 sentences of a fused solution: GGA, RMC, VTG, GST (talker `GN`).
//!
//! Owns the sentence formats only (pure functions, no I/O): what a client that reads a GNSS
//! receiver (gpsd, chrony's SHM through gpsd, navigation apps, loggers) needs to take canav as
//! its receiver. During dead reckoning the fix quality is `6` (GGA) and the mode indicator `E`
//! (RMC, VTG), as NMEA 0183 defines for an estimated fix; gpsd reports those as DR.
//!
//! Numbers are formatted from integers (centiseconds, micro-minutes), so rounding never gives
//! `60.000000` minutes or a time of `…59.995` printed as `…60.00`. GGA altitude is the
//! ellipsoidal height with geoid separation 0, so a reader's `alt + separation` is the HAE
//! height exactly (canav has no geoid model); GST sigmas come from the filter's covariance.

use std::fmt::Write;

use crate::nav::{NavMode, Solution};

const KNOTS_PER_MPS: f64 = 3600.0 / 1852.0;

/// The sentences of one epoch, each with `$`, checksum and CR LF.
pub fn epoch_sentences(s: &Solution) -> Option<String> {
    let mut out = String::with_capacity(320);
    for body in [gga(s)?, rmc(s)?, vtg(s), gst(s)?] {
        push_sentence(&mut out, &body);
    }
    Some(out)
}

/// Appends `$BODY*CS\r\n`.
pub fn push_sentence(out: &mut String, body: &str) {
    let cs = body.bytes().fold(0u8, |a, b| a ^ b);
    let _ = write!(out, "${body}*{cs:02X}\r\n");
}

/// Fix quality (GGA field 6) of a solution: 6 = dead reckoning (estimated).
pub fn gga_quality(mode: NavMode) -> u8 {
    match mode {
        NavMode::DeadReckoning | NavMode::Radar | NavMode::Fos => 6,
        NavMode::Init | NavMode::Gnss => 1,
    }
}

/// Mode indicator (RMC field 12, VTG field 9): `E` = estimated (dead reckoning).
pub fn mode_indicator(mode: NavMode) -> char {
    if gga_quality(mode) == 6 {
        'E'
    } else {
        'A'
    }
}

/// UTC broken down from unix seconds, rounded to centiseconds.
struct Utc {
    hms: String,
    dmy: String,
}

fn utc(t: f64) -> Option<Utc> {
    if !(0.0..253_402_300_800.0).contains(&t) {
        return None;
    }
    let cs = (t * 100.0).round() as i64;
    let secs = cs.div_euclid(100);
    let frac = cs.rem_euclid(100);
    let dt = chrono::DateTime::from_timestamp(secs, 0)?;
    Some(Utc {
        hms: format!("{}.{frac:02}", dt.format("%H%M%S")),
        dmy: dt.format("%d%m%y").to_string(),
    })
}

/// `ddmm.mmmmmm,N` / `dddmm.mmmmmm,E` (micro-minutes: 1.9 mm of latitude).
fn angle(v: f64, lat: bool) -> Option<String> {
    let limit = if lat { 90.0 } else { 180.0 };
    if !(v.is_finite() && v.abs() <= limit) {
        return None;
    }
    let umin = (v.abs() * 60.0 * 1e6).round() as u64;
    let deg = umin / 60_000_000;
    let rest = umin % 60_000_000;
    let hemi = match (lat, v < 0.0) {
        (true, false) => 'N',
        (true, true) => 'S',
        (false, false) => 'E',
        (false, true) => 'W',
    };
    let (m, f) = (rest / 1_000_000, rest % 1_000_000);
    Some(if lat {
        format!("{deg:02}{m:02}.{f:06},{hemi}")
    } else {
        format!("{deg:03}{m:02}.{f:06},{hemi}")
    })
}

fn speed_mps(s: &Solution) -> f64 {
    s.vel_e_mps.hypot(s.vel_n_mps)
}

/// Course over ground from the velocity; the heading when (nearly) stopped.
fn course_deg(s: &Solution) -> f64 {
    let c = if speed_mps(s) > 0.1 {
        s.vel_e_mps.atan2(s.vel_n_mps).to_degrees()
    } else {
        s.azimuth_deg
    };
    let c = c.rem_euclid(360.0);
    // 359.995 would print as 360.00.
    if (c * 100.0).round() >= 36000.0 {
        0.0
    } else {
        c
    }
}

fn finite_or(v: f64, d: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        d
    }
}

pub fn gga(s: &Solution) -> Option<String> {
    let u = utc(s.t)?;
    let h = finite_or(s.height_m, 0.0).clamp(-99_999.0, 999_999.0);
    Some(format!(
        "GNGGA,{},{},{},{},,,{h:.3},M,0.0,M,,",
        u.hms,
        angle(s.lat_deg, true)?,
        angle(s.lon_deg, false)?,
        gga_quality(s.mode),
    ))
}

pub fn rmc(s: &Solution) -> Option<String> {
    let u = utc(s.t)?;
    Some(format!(
        "GNRMC,{},A,{},{},{:.3},{:.2},{},,,{}",
        u.hms,
        angle(s.lat_deg, true)?,
        angle(s.lon_deg, false)?,
        finite_or(speed_mps(s), 0.0).min(9999.0) * KNOTS_PER_MPS,
        finite_or(course_deg(s), 0.0),
        u.dmy,
        mode_indicator(s.mode)
    ))
}

pub fn vtg(s: &Solution) -> String {
    let v = finite_or(speed_mps(s), 0.0).min(9999.0);
    format!(
        "GNVTG,{:.2},T,,M,{:.3},N,{:.3},K,{}",
        finite_or(course_deg(s), 0.0),
        v * KNOTS_PER_MPS,
        v * 3.6,
        mode_indicator(s.mode)
    )
}

/// GST: RMS, error ellipse (axis-aligned: the covariance's N/E terms), lat/lon/alt sigmas.
pub fn gst(s: &Solution) -> Option<String> {
    let u = utc(s.t)?;
    let c = |v: f64| finite_or(v, 999.0).clamp(0.0, 999.0);
    let (n, e, up) = (c(s.std_n_m), c(s.std_e_m), c(s.std_u_m));
    let (major, minor, orient) = if n >= e { (n, e, 0.0) } else { (e, n, 90.0) };
    Some(format!(
        "GNGST,{},{:.3},{major:.3},{minor:.3},{orient:.1},{n:.3},{e:.3},{up:.3}",
        u.hms,
        c(s.h_std_m)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::NmeaParser;
    use crate::nav::SystemKind;
    use proptest::prelude::*;

    fn sol(t: f64, lat: f64, lon: f64, mode: NavMode) -> Solution {
        Solution {
            t,
            lat_deg: lat,
            lon_deg: lon,
            height_m: 31.25,
            vel_e_mps: 3.0,
            vel_n_mps: 4.0,
            vel_u_mps: 0.0,
            azimuth_deg: 36.87,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            h_std_m: 1.5,
            std_n_m: 1.2,
            std_e_m: 0.9,
            std_u_m: 2.5,
            mode,
            system: SystemKind::RissGnss,
            integrity: Default::default(),
        }
    }

    #[test]
    fn known_epoch_formats_as_a_receiver_would() {
        // 2018-08-02 16:14:48.30 UTC, 37°43.2599'N 122°28.3383'W.
        let s = sol(
            1533226488.3,
            37.0 + 43.2599 / 60.0,
            -(122.0 + 28.3383 / 60.0),
            NavMode::Gnss,
        );
        assert_eq!(
            gga(&s).unwrap(),
            "GNGGA,161448.30,3743.259900,N,12228.338300,W,1,,,31.250,M,0.0,M,,"
        );
        assert_eq!(
            rmc(&s).unwrap(),
            "GNRMC,161448.30,A,3743.259900,N,12228.338300,W,9.719,36.87,020818,,,A"
        );
        assert_eq!(vtg(&s), "GNVTG,36.87,T,,M,9.719,N,18.000,K,A");
        assert_eq!(
            gst(&s).unwrap(),
            "GNGST,161448.30,1.500,1.200,0.900,0.0,1.200,0.900,2.500"
        );
        let mut one = String::new();
        push_sentence(&mut one, "GPGGA,1");
        // XOR of "GPGGA,1" = 0x7E? computed independently: G^P^G^G^A^,^1
        let cs = [b'G', b'P', b'G', b'G', b'A', b',', b'1']
            .iter()
            .fold(0u8, |a, b| a ^ b);
        assert_eq!(one, format!("$GPGGA,1*{cs:02X}\r\n"));
    }

    #[test]
    fn dead_reckoning_is_quality_6_and_mode_e() {
        let s = sol(1533226488.3, 37.7, -122.4, NavMode::DeadReckoning);
        assert!(gga(&s).unwrap().contains(",W,6,"));
        assert!(rmc(&s).unwrap().ends_with(",E"));
        assert!(vtg(&s).ends_with(",E"));
    }

    #[test]
    fn rounding_carries_into_degrees_and_seconds() {
        // 0.9999999999° = 59.99999994' rounds to 1°00.000000'.
        let s = sol(1533226499.996, 10.0 - 1e-10, -(20.0 - 1e-10), NavMode::Gnss);
        let g = gga(&s).unwrap();
        assert!(g.contains("1000.000000,N,02000.000000,W"), "{g}");
        assert!(g.starts_with("GNGGA,161500.00,"), "{g}");
        assert!(gga(&sol(f64::NAN, 1.0, 1.0, NavMode::Gnss)).is_none());
        assert!(gga(&sol(0.0, 91.0, 1.0, NavMode::Gnss)).is_none());
    }

    proptest! {
        /// canav's own NMEA parser reads back what the codec wrote (position to the format's
        /// resolution, time to the centisecond, speed and course, GST sigmas, DR quality).
        #[test]
        fn round_trips_through_the_nmea_parser(
            t in 946_684_800.0f64..4_102_444_800.0,
            lat in -89.999f64..89.999,
            lon in -179.999f64..179.999,
            ve in -60.0f64..60.0,
            vn in -60.0f64..60.0,
            h in -400.0f64..9000.0,
            dr in any::<bool>(),
        ) {
            let mode = if dr { NavMode::DeadReckoning } else { NavMode::Gnss };
            let mut s = sol(t, lat, lon, mode);
            s.vel_e_mps = ve;
            s.vel_n_mps = vn;
            s.height_m = h;
            let text = epoch_sentences(&s).unwrap();
            let mut p = NmeaParser::new(None).require_checksum(true);
            let mut fix = None;
            for line in text.lines() {
                prop_assert!(line.len() <= 82, "{line}");
                if let Some(f) = p.push_line(line) { fix = Some(f); }
            }
            let fix = fix.or_else(|| p.finish()).expect("one epoch");
            prop_assert_eq!(p.stats().bad_checksum, 0);
            prop_assert_eq!(p.stats().malformed, 0);
            prop_assert!((fix.t_unix - t).abs() <= 0.005 + 1e-6, "{} vs {}", fix.t_unix, t);
            prop_assert!((fix.lat_deg - lat).abs() < 1e-7);
            prop_assert!((fix.lon_deg - lon).abs() < 1e-7);
            prop_assert!((fix.alt_hae_m.unwrap() - h).abs() < 1e-3);
            prop_assert_eq!(fix.quality, if dr { 6 } else { 1 });
            let sp = ve.hypot(vn);
            prop_assert!((fix.speed_mps.unwrap() - sp).abs() < 1e-3);
            if sp > 0.5 {
                let c = ve.atan2(vn).to_degrees().rem_euclid(360.0);
                let d = (fix.course_deg.unwrap() - c).rem_euclid(360.0);
                prop_assert!(d.min(360.0 - d) < 0.01, "{} vs {}", fix.course_deg.unwrap(), c);
            }
            prop_assert!((fix.sigma_lat_m.unwrap() - 1.2).abs() < 1e-9);
            prop_assert!((fix.sigma_lon_m.unwrap() - 0.9).abs() < 1e-9);
            prop_assert!((fix.sigma_alt_m.unwrap() - 2.5).abs() < 1e-9);
        }

        /// Any finite input either gives valid framed sentences or none (never panics).
        #[test]
        fn never_panics_and_frames_are_valid(
            t in proptest::num::f64::ANY,
            lat in proptest::num::f64::ANY,
            lon in proptest::num::f64::ANY,
            v in proptest::num::f64::ANY,
            sd in proptest::num::f64::ANY,
        ) {
            let mut s = sol(t, lat, lon, NavMode::Gnss);
            s.vel_e_mps = v;
            s.std_n_m = sd;
            s.height_m = v;
            if let Some(text) = epoch_sentences(&s) {
                for line in text.split_terminator("\r\n") {
                    let f = crate::gnss::frame::frame(line, true);
                    prop_assert!(f.is_ok(), "{line}: {:?}", f.err());
                    prop_assert!(line.len() <= 82, "{line}");
                }
            }
        }
    }
}
