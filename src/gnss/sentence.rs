//! The NMEA 0183 sentences canav understands, decoded field by field from a [`Frame`].
//!
//! GGA, RMC, VTG, GSA, GST, HDT (issue 2), plus ZDA (date with a 4-digit year, used by gpsd to
//! fix the century) and GLL (position, sent by most receivers) because real logs carry them.
//! Any talker is accepted: the talker only says which constellation(s) produced the sentence,
//! the fields mean the same. Field layouts are those of NMEA 0183 v4.11; trailing fields added by
//! later versions (RMC/GLL/VTG mode indicator, RMC navigational status, GSA system id) are
//! optional, so v2.x receivers decode too.

use std::fmt;

use super::field::{self, FieldError};
use super::frame::{self, Frame};

/// A decoded sentence of a supported type.
#[derive(Debug, Clone, PartialEq)]
pub enum Sentence {
    Gga(Gga),
    Rmc(Rmc),
    Vtg(Vtg),
    Gsa(Gsa),
    Gst(Gst),
    Hdt(Hdt),
    Zda(Zda),
    Gll(Gll),
}

impl Sentence {
    /// The UTC time of day the sentence is tagged with (µs since midnight), if it has one.
    pub fn time_of_day_us(&self) -> Option<u64> {
        match self {
            Sentence::Gga(s) => s.tod_us,
            Sentence::Rmc(s) => s.tod_us,
            Sentence::Gst(s) => s.tod_us,
            Sentence::Zda(s) => s.tod_us,
            Sentence::Gll(s) => s.tod_us,
            Sentence::Vtg(_) | Sentence::Gsa(_) | Sentence::Hdt(_) => None,
        }
    }
}

/// GGA: fix data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Gga {
    pub tod_us: Option<u64>,
    pub lat_deg: Option<f64>,
    pub lon_deg: Option<f64>,
    /// 0 invalid, 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float, 6 estimated, 7 manual, 8 sim.
    pub quality: Option<u8>,
    pub sats: Option<u8>,
    pub hdop: Option<f64>,
    pub alt_msl_m: Option<f64>,
    pub geoid_sep_m: Option<f64>,
}

/// RMC: recommended minimum data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Rmc {
    pub tod_us: Option<u64>,
    /// Status `A` (and a mode indicator other than `N`).
    pub valid: bool,
    pub lat_deg: Option<f64>,
    pub lon_deg: Option<f64>,
    pub speed_knots: Option<f64>,
    pub course_deg: Option<f64>,
    /// (day, month, two-digit year) as sent.
    pub ddmmyy: Option<(u32, u32, u32)>,
    /// NMEA 2.3+ FAA mode indicator (`A`, `D`, `E`, `F`, `R`, `N`, ...).
    pub faa_mode: Option<char>,
}

/// VTG: course and speed over ground.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Vtg {
    pub course_true_deg: Option<f64>,
    pub speed_knots: Option<f64>,
    pub speed_kmh: Option<f64>,
    /// Mode indicator `N` (data not valid) was sent: the fields are not used.
    pub not_valid: bool,
}

/// GSA: DOP and active satellites (one per constellation on multi-GNSS receivers).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Gsa {
    /// 1 no fix, 2 2D, 3 3D.
    pub mode: Option<u8>,
    pub pdop: Option<f64>,
    pub hdop: Option<f64>,
    pub vdop: Option<f64>,
}

/// GST: pseudorange error statistics (1-sigma, metres).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Gst {
    pub tod_us: Option<u64>,
    pub rms_m: Option<f64>,
    pub sigma_lat_m: Option<f64>,
    pub sigma_lon_m: Option<f64>,
    pub sigma_alt_m: Option<f64>,
}

/// HDT: true heading.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Hdt {
    pub heading_deg: Option<f64>,
}

/// ZDA: UTC date and time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Zda {
    pub tod_us: Option<u64>,
    pub day: Option<u32>,
    pub month: Option<u32>,
    pub year: Option<u32>,
}

/// GLL: geographic position.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Gll {
    pub tod_us: Option<u64>,
    pub valid: bool,
    pub lat_deg: Option<f64>,
    pub lon_deg: Option<f64>,
}

/// Why a framed sentence of a supported type could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SentenceError {
    /// Not one of the supported sentence types (carries the type, e.g. `GSV`, `PASHR`).
    Unsupported(String),
    TooFewFields {
        kind: &'static str,
        got: usize,
        need: usize,
    },
    Field {
        kind: &'static str,
        error: FieldError,
    },
}

impl fmt::Display for SentenceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SentenceError::Unsupported(k) => write!(f, "unsupported sentence {k}"),
            SentenceError::TooFewFields { kind, got, need } => {
                write!(f, "{kind}: {got} fields, need at least {need}")
            }
            SentenceError::Field { kind, error } => write!(f, "{kind}: {error}"),
        }
    }
}

impl SentenceError {
    /// Short category for statistics (no field values), e.g. `GGA: bad latitude`.
    pub fn category(&self) -> String {
        match self {
            SentenceError::Unsupported(_) => "unsupported".to_string(),
            SentenceError::TooFewFields { kind, .. } => format!("{kind}: too few fields"),
            SentenceError::Field { kind, error } => format!("{kind}: bad {}", error.field),
        }
    }
}

/// Field accessor that treats a missing trailing field like an empty one.
struct Fields<'a, 'b> {
    kind: &'static str,
    f: &'b frame::Fields<'a>,
}

impl<'a> Fields<'a, '_> {
    fn get(&self, i: usize) -> &'a str {
        self.f.get(i).unwrap_or("")
    }
    fn need(&self, n: usize) -> Result<(), SentenceError> {
        if self.f.len() < n {
            Err(SentenceError::TooFewFields {
                kind: self.kind,
                got: self.f.len(),
                need: n,
            })
        } else {
            Ok(())
        }
    }
    fn wrap<T>(&self, r: Result<T, FieldError>) -> Result<T, SentenceError> {
        r.map_err(|error| SentenceError::Field {
            kind: self.kind,
            error,
        })
    }
    fn time(&self, i: usize) -> Result<Option<u64>, SentenceError> {
        self.wrap(field::time_of_day_us(self.get(i), "time"))
    }
    fn num(&self, i: usize, name: &'static str) -> Result<Option<f64>, SentenceError> {
        self.wrap(field::number(self.get(i), name))
    }
    /// Non-negative number (speeds, DOPs, sigmas, heights of nothing negative).
    fn nonneg(&self, i: usize, name: &'static str) -> Result<Option<f64>, SentenceError> {
        match self.num(i, name)? {
            Some(v) if v < 0.0 => self.wrap(Err(FieldError {
                field: name,
                value: self.get(i).to_string(),
            })),
            v => Ok(v),
        }
    }
    /// Angle in [0, 360].
    fn bearing(&self, i: usize, name: &'static str) -> Result<Option<f64>, SentenceError> {
        match self.num(i, name)? {
            Some(v) if !(0.0..=360.0).contains(&v) => self.wrap(Err(FieldError {
                field: name,
                value: self.get(i).to_string(),
            })),
            v => Ok(v),
        }
    }
    fn lat_lon(&self, i: usize) -> Result<(Option<f64>, Option<f64>), SentenceError> {
        let lat = self.wrap(field::angle(self.get(i), self.get(i + 1), "latitude", 90.0))?;
        let lon = self.wrap(field::angle(
            self.get(i + 2),
            self.get(i + 3),
            "longitude",
            180.0,
        ))?;
        // A position needs both halves.
        Ok(match (lat, lon) {
            (Some(a), Some(b)) => (Some(a), Some(b)),
            _ => (None, None),
        })
    }
    fn uint(&self, i: usize, name: &'static str, max: u32) -> Result<Option<u32>, SentenceError> {
        match self.wrap(field::uint(self.get(i), name))? {
            Some(v) if v > max => self.wrap(Err(FieldError {
                field: name,
                value: self.get(i).to_string(),
            })),
            v => Ok(v),
        }
    }
    fn char(&self, i: usize) -> Option<char> {
        let s = self.get(i);
        let mut c = s.chars();
        match (c.next(), c.next()) {
            (Some(ch), None) => Some(ch),
            _ => None,
        }
    }
}

/// Decode a framed sentence.
pub fn decode(frame: &Frame<'_>) -> Result<Sentence, SentenceError> {
    let kind: &'static str = match frame.kind {
        "GGA" => "GGA",
        "RMC" => "RMC",
        "VTG" => "VTG",
        "GSA" => "GSA",
        "GST" => "GST",
        "HDT" => "HDT",
        "ZDA" => "ZDA",
        "GLL" => "GLL",
        other => return Err(SentenceError::Unsupported(other.to_string())),
    };
    // Proprietary addresses never reach here: their `kind` is the whole address.
    let f = Fields {
        kind,
        f: &frame.fields,
    };
    match kind {
        "GGA" => {
            f.need(6)?;
            let (lat_deg, lon_deg) = f.lat_lon(1)?;
            Ok(Sentence::Gga(Gga {
                tod_us: f.time(0)?,
                lat_deg,
                lon_deg,
                quality: f.uint(5, "quality", 9)?.map(|q| q as u8),
                sats: f.uint(6, "satellites", 255)?.map(|s| s as u8),
                hdop: f.nonneg(7, "hdop")?,
                alt_msl_m: f.num(8, "altitude")?,
                geoid_sep_m: f.num(10, "geoid separation")?,
            }))
        }
        "RMC" => {
            f.need(9)?;
            let (lat_deg, lon_deg) = f.lat_lon(2)?;
            let faa_mode = f.char(11);
            let valid = f.get(1) == "A" && faa_mode != Some('N');
            Ok(Sentence::Rmc(Rmc {
                tod_us: f.time(0)?,
                valid,
                lat_deg,
                lon_deg,
                speed_knots: f.nonneg(6, "speed")?,
                course_deg: f.bearing(7, "course")?,
                ddmmyy: f.wrap(field::ddmmyy(f.get(8), "date"))?,
                faa_mode,
            }))
        }
        "VTG" => {
            // NMEA 2.x: `course,T,course,M,knots,N,kmh,K[,mode]`; some pre-2.0 receivers send
            // the bare four values `course,course,knots,kmh` (gpsd handles both; so do we).
            if f.f.len() >= 8 || f.get(1) == "T" {
                Ok(Sentence::Vtg(Vtg {
                    course_true_deg: f.bearing(0, "course")?,
                    speed_knots: f.nonneg(4, "speed knots")?,
                    speed_kmh: f.nonneg(6, "speed km/h")?,
                    not_valid: f.char(8) == Some('N'),
                }))
            } else {
                f.need(4)?;
                Ok(Sentence::Vtg(Vtg {
                    course_true_deg: f.bearing(0, "course")?,
                    speed_knots: f.nonneg(2, "speed knots")?,
                    speed_kmh: f.nonneg(3, "speed km/h")?,
                    not_valid: false,
                }))
            }
        }
        "GSA" => {
            f.need(2)?;
            Ok(Sentence::Gsa(Gsa {
                mode: match f.uint(1, "mode", 3)? {
                    Some(0) => {
                        return f.wrap(Err(FieldError {
                            field: "mode",
                            value: "0".into(),
                        }))
                    }
                    m => m.map(|m| m as u8),
                },
                pdop: f.nonneg(14, "pdop")?,
                hdop: f.nonneg(15, "hdop")?,
                vdop: f.nonneg(16, "vdop")?,
            }))
        }
        "GST" => {
            f.need(8)?;
            Ok(Sentence::Gst(Gst {
                tod_us: f.time(0)?,
                rms_m: f.nonneg(1, "rms")?,
                sigma_lat_m: f.nonneg(5, "sigma latitude")?,
                sigma_lon_m: f.nonneg(6, "sigma longitude")?,
                sigma_alt_m: f.nonneg(7, "sigma altitude")?,
            }))
        }
        "HDT" => {
            f.need(1)?;
            Ok(Sentence::Hdt(Hdt {
                heading_deg: f.bearing(0, "heading")?,
            }))
        }
        "ZDA" => {
            f.need(4)?;
            Ok(Sentence::Zda(Zda {
                tod_us: f.time(0)?,
                day: f.uint(1, "day", 31)?,
                month: f.uint(2, "month", 12)?,
                year: f.uint(3, "year", 9999)?,
            }))
        }
        _ => {
            // GLL
            f.need(4)?;
            let (lat_deg, lon_deg) = f.lat_lon(0)?;
            // Status is NMEA 2.x+; v1 GLL has none, and a position alone counts as valid.
            let status = f.get(5);
            let valid = (status == "A" || status.is_empty()) && f.char(6) != Some('N');
            Ok(Sentence::Gll(Gll {
                tod_us: f.time(4)?,
                valid,
                lat_deg,
                lon_deg,
            }))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::frame::frame;

    fn parse(line: &str) -> Result<Sentence, SentenceError> {
        decode(&frame(line, false).unwrap())
    }

    #[test]
    fn gga_with_empty_geoid_separation() {
        let s =
            parse("$GPGGA,204132.10,4205.733715,N,08802.040978,W,2,08,1.0,221.921,M,,,3,0138*15")
                .unwrap();
        let Sentence::Gga(g) = s else { panic!() };
        assert_eq!(g.quality, Some(2));
        assert_eq!(g.sats, Some(8));
        assert_eq!(g.alt_msl_m, Some(221.921));
        assert_eq!(g.geoid_sep_m, None);
        assert!((g.lat_deg.unwrap() - (42.0 + 5.733715 / 60.0)).abs() < 1e-12);
    }

    #[test]
    fn rmc_fix_loss_and_v41_fields() {
        let Sentence::Rmc(r) = parse("$GNRMC,223745.00,V,,,,,,,110720,,,N,V").unwrap() else {
            panic!()
        };
        assert!(!r.valid);
        assert_eq!(r.lat_deg, None);
        assert_eq!(r.ddmmyy, Some((11, 7, 20)));
        let Sentence::Rmc(r) =
            parse("$GNRMC,223745.00,A,3806.62964,N,12237.61382,W,0.040,,110720,,,D,V").unwrap()
        else {
            panic!()
        };
        assert!(r.valid);
        assert_eq!(r.course_deg, None);
        assert_eq!(r.faa_mode, Some('D'));
    }

    #[test]
    fn vtg_both_layouts() {
        let Sentence::Vtg(v) = parse("$GNVTG,286.35,T,,M,0.00,N,0.00,K,A").unwrap() else {
            panic!()
        };
        assert_eq!(v.course_true_deg, Some(286.35));
        let Sentence::Vtg(v) = parse("$GPVTG,054.7,034.4,005.5,010.2").unwrap() else {
            panic!()
        };
        assert_eq!(v.speed_kmh, Some(10.2));
    }

    #[test]
    fn corrupt_field_is_an_error_not_a_value() {
        let e =
            parse("$GPGGA,132820.60,4134.4X,N,09345.0,W,2,09,1.0,278.0,M,-31.4,M,,").unwrap_err();
        assert_eq!(e.category(), "GGA: bad latitude");
        let e = parse("$GPGSA,A,0,,,,,,,,,,,,,1.0,1.0,1.0").unwrap_err();
        assert_eq!(e.category(), "GSA: bad mode");
        assert!(matches!(
            parse("$GPGSV,3,1,12").unwrap_err(),
            SentenceError::Unsupported(k) if k == "GSV"
        ));
        assert!(matches!(
            parse("$GPGGA,1").unwrap_err(),
            SentenceError::TooFewFields { .. }
        ));
    }
}
