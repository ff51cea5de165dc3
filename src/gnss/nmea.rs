//! The NMEA front end: text lines in, completed [`GnssFix`] epochs out, with statistics.
//!
//! Pipeline per line: [`frame`](super::frame) (envelope, checksum) -> [`sentence`](super::sentence)
//! (typed fields) -> [`epoch`](super::epoch) (merge by UTC time of day).
//!
//! When a fix comes out: [`NmeaParser::push_line`] returns the PREVIOUS epoch's fix when a
//! sentence with a new time of day arrives (so a 10 Hz receiver's fix is delivered with one
//! cycle of latency at most). A live source that wants it sooner calls [`NmeaParser::flush`]
//! after a quiet gap on the line (e.g. 20 ms without bytes: receivers send a cycle as one burst);
//! a file reader calls [`NmeaParser::finish`] at the end. Only epochs with a 2D/3D fix and a
//! known date come out; fix-loss epochs and undated epochs are counted in [`NmeaStats`].
//!
//! Bad input never panics and never becomes a fix: bad checksums are counted and dropped,
//! undecodable lines are counted as malformed with a reason, other sentence types (GSV, TXT,
//! proprietary) are counted as unsupported. Sentences without a checksum are accepted, as
//! gpsd does, and counted; [`NmeaParser::require_checksum`] turns that off for noisy links.

use std::collections::BTreeMap;

use chrono::NaiveDate;
use serde::Serialize;

use super::epoch::{Closed, EpochAssembler, Pushed};
use super::fix::GnssFix;
use super::frame::{frame, Checksum, FrameError};
use super::sentence::{decode, Sentence, SentenceError};

/// How many malformed lines are kept verbatim (line number + reason) for diagnostics.
const KEEP_MALFORMED: usize = 20;
/// Bound on distinct unsupported sentence types tracked (garbage could invent unlimited ones).
const KEEP_UNSUPPORTED_TYPES: usize = 64;

/// One malformed line kept for diagnostics.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MalformedLine {
    pub line: u64,
    pub reason: String,
}

/// Counters of one parser's input; every line lands in exactly one of `blank_or_comment`,
/// `bad_checksum`, `malformed`, `unsupported`, `late`, or `decoded`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct NmeaStats {
    pub lines: u64,
    /// Empty lines and `#` comments (gpsd regression logs).
    pub blank_or_comment: u64,
    /// Sentences whose envelope was sound (checksum valid or absent).
    pub sentences: u64,
    /// Accepted sentences that had no checksum.
    pub missing_checksum: u64,
    pub bad_checksum: u64,
    /// Lines that are not a decodable sentence: broken envelope or undecodable fields.
    pub malformed: u64,
    /// `malformed` by category (`frame: no '$' sentence start`, `GGA: bad latitude`, ...).
    pub malformed_reasons: BTreeMap<String, u64>,
    /// The first malformed lines, with line number and full reason.
    pub first_malformed: Vec<MalformedLine>,
    /// Sound sentences of a type canav does not use.
    pub unsupported: u64,
    pub unsupported_types: BTreeMap<String, u64>,
    /// Supported sentences decoded and merged into an epoch.
    pub decoded: u64,
    /// Sentences tagged with the time of an epoch already closed (after `flush`), dropped.
    pub late: u64,
    /// Closed epochs (one per time of day) = `fixes + no_fix_epochs + undated_epochs`.
    pub epochs: u64,
    pub fixes: u64,
    pub no_fix_epochs: u64,
    /// Valid positions dropped because no date was known (GGA-only log without `--date`).
    pub undated_epochs: u64,
}

impl NmeaStats {
    fn malformed(&mut self, line: u64, category: String, reason: String) {
        self.malformed += 1;
        *self.malformed_reasons.entry(category).or_insert(0) += 1;
        if self.first_malformed.len() < KEEP_MALFORMED {
            self.first_malformed.push(MalformedLine { line, reason });
        }
    }
}

/// Streaming NMEA parser; see the module documentation.
#[derive(Debug, Clone)]
pub struct NmeaParser {
    epochs: EpochAssembler,
    stats: NmeaStats,
    require_checksum: bool,
}

impl NmeaParser {
    /// `date`: the UTC date of the first epoch, for logs without RMC/ZDA (GGA only). A date from
    /// RMC or ZDA in the data always wins over it.
    pub fn new(date: Option<NaiveDate>) -> Self {
        NmeaParser {
            epochs: EpochAssembler::new(date),
            stats: NmeaStats::default(),
            require_checksum: false,
        }
    }

    /// Reject sentences without `*hh` (counted as malformed) instead of accepting them.
    pub fn require_checksum(mut self, yes: bool) -> Self {
        self.require_checksum = yes;
        self
    }

    pub fn stats(&self) -> &NmeaStats {
        &self.stats
    }

    /// Count a line the reader skipped because it was longer than any sentence (`len` bytes).
    pub fn push_overlong_line(&mut self, len: u64) {
        self.stats.lines += 1;
        let line_no = self.stats.lines;
        self.stats.malformed(
            line_no,
            "frame: too long".to_string(),
            format!(
                "frame: line of {len} bytes exceeds {}",
                super::frame::MAX_SENTENCE_LEN
            ),
        );
    }

    /// Feed one line (with or without CR/LF). Returns the fix of an epoch this line closed.
    pub fn push_line(&mut self, line: &str) -> Option<GnssFix> {
        self.stats.lines += 1;
        let line_no = self.stats.lines;
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            self.stats.blank_or_comment += 1;
            return None;
        }
        let fr = match frame(trimmed, self.require_checksum) {
            Ok(f) => f,
            Err(FrameError::ChecksumMismatch { .. }) => {
                self.stats.bad_checksum += 1;
                return None;
            }
            Err(e) => {
                let reason = format!("frame: {e}");
                let category = match e {
                    FrameError::TooLong(_) => "frame: too long".to_string(),
                    _ => reason.clone(),
                };
                self.stats.malformed(line_no, category, reason);
                return None;
            }
        };
        self.stats.sentences += 1;
        if fr.checksum == Checksum::Missing {
            self.stats.missing_checksum += 1;
        }
        match decode(&fr) {
            Ok(s) => self.push_decoded(line_no, s),
            Err(SentenceError::Unsupported(kind)) => {
                self.stats.unsupported += 1;
                let n = self.stats.unsupported_types.len();
                if let Some(c) = self.stats.unsupported_types.get_mut(&kind) {
                    *c += 1;
                } else if n < KEEP_UNSUPPORTED_TYPES {
                    self.stats.unsupported_types.insert(kind, 1);
                }
                None
            }
            Err(e) => {
                self.stats.malformed(line_no, e.category(), e.to_string());
                None
            }
        }
    }

    /// [`Self::push_line`] for raw bytes from a serial port or socket: invalid UTF-8 (line
    /// noise) is replaced, so the line fails its checksum and is counted, instead of the caller
    /// having to reject it before the parser sees it.
    pub fn push_line_bytes(&mut self, line: &[u8]) -> Option<GnssFix> {
        self.push_line(&String::from_utf8_lossy(line))
    }

    /// Feed an already decoded sentence (e.g. from a simulator), bypassing the text layer.
    pub fn push_sentence(&mut self, s: Sentence) -> Option<GnssFix> {
        let line_no = self.stats.lines;
        self.push_decoded(line_no, s)
    }

    fn push_decoded(&mut self, line_no: u64, s: Sentence) -> Option<GnssFix> {
        let date = match &s {
            Sentence::Rmc(r) => match r.ddmmyy {
                Some(dmy) => match self.epochs.rmc_date(dmy) {
                    Some(d) => Some(d),
                    None => {
                        self.bad_date(line_no, "RMC");
                        return None;
                    }
                },
                None => None,
            },
            Sentence::Zda(z) => match (z.year, z.month, z.day) {
                (Some(y), Some(m), Some(d)) => match NaiveDate::from_ymd_opt(y as i32, m, d) {
                    Some(d) => Some(d),
                    None => {
                        self.bad_date(line_no, "ZDA");
                        return None;
                    }
                },
                _ => None,
            },
            _ => None,
        };
        match self.epochs.push(s, date) {
            Pushed::Late => {
                self.stats.late += 1;
                None
            }
            Pushed::Merged(closed) => {
                self.stats.decoded += 1;
                closed.and_then(|c| self.count(c))
            }
        }
    }

    fn bad_date(&mut self, line_no: u64, kind: &str) {
        self.stats.malformed(
            line_no,
            format!("{kind}: bad date"),
            format!("{kind}: not a calendar date"),
        );
    }

    /// Close the open epoch now (live source after a quiet gap). Sentences that later arrive
    /// with the same time are dropped and counted as `late`.
    pub fn flush(&mut self) -> Option<GnssFix> {
        let c = self.epochs.flush()?;
        self.count(c)
    }

    /// End of input: close the last epoch.
    pub fn finish(&mut self) -> Option<GnssFix> {
        self.flush()
    }

    fn count(&mut self, c: Closed) -> Option<GnssFix> {
        self.stats.epochs += 1;
        match c {
            Closed::Fix(f) => {
                self.stats.fixes += 1;
                Some(f)
            }
            Closed::NoFix { .. } => {
                self.stats.no_fix_epochs += 1;
                None
            }
            Closed::Undated { .. } => {
                self.stats.undated_epochs += 1;
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::fix::FixMode;

    /// Append a correct checksum to a sentence body written without one.
    fn cs(body: &str) -> String {
        let c = crate::gnss::frame::checksum(body.trim_start_matches('$').as_bytes());
        format!("{body}*{c:02X}")
    }

    fn run(date: Option<NaiveDate>, lines: &[&str]) -> (Vec<GnssFix>, NmeaStats) {
        let mut p = NmeaParser::new(date);
        let mut out: Vec<GnssFix> = lines.iter().filter_map(|l| p.push_line(&cs(l))).collect();
        out.extend(p.finish());
        (out, p.stats().clone())
    }

    fn ymd(y: i32, m: u32, d: u32) -> NaiveDate {
        NaiveDate::from_ymd_opt(y, m, d).unwrap()
    }

    fn unix(y: i32, m: u32, d: u32, h: u32, mi: u32, s: f64) -> f64 {
        let day = ymd(y, m, d)
            .and_hms_opt(h, mi, 0)
            .unwrap()
            .and_utc()
            .timestamp();
        day as f64 + s
    }

    #[test]
    fn one_epoch_merges_all_six_sentence_types() {
        let (fixes, st) = run(
            None,
            &[
                "$GNRMC,102031.50,A,4807.038,N,01131.000,E,24.1,84.4,040521,,,A",
                "$GNVTG,84.4,T,,M,24.1,N,44.6,K,A",
                "$GNGGA,102031.50,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
                "$GNGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1",
                "$GNGST,102031.50,1.2,0.8,0.5,45.0,0.7,0.6,1.5",
                "$GNHDT,83.9,T",
            ],
        );
        assert_eq!(st.fixes, 1, "{st:?}");
        let f = &fixes[0];
        assert_eq!(f.t_unix, unix(2021, 5, 4, 10, 20, 31.5));
        assert!((f.lat_deg - (48.0 + 7.038 / 60.0)).abs() < 1e-12);
        assert!((f.lon_deg - (11.0 + 31.0 / 60.0)).abs() < 1e-12);
        assert_eq!(f.mode, FixMode::Fix3d);
        assert_eq!(f.quality, 1);
        assert_eq!(f.sats, Some(8));
        assert_eq!(f.hdop, Some(0.9));
        assert_eq!(f.alt_msl_m, Some(545.4));
        assert!((f.alt_hae_m.unwrap() - 592.3).abs() < 1e-9);
        assert!((f.speed_mps.unwrap() - 24.1 * 1852.0 / 3600.0).abs() < 1e-12);
        assert_eq!(f.course_deg, Some(84.4));
        assert_eq!(f.heading_deg, Some(83.9));
        assert_eq!(f.sigma_lat_m, Some(0.7));
        assert_eq!(f.sigma_lon_m, Some(0.6));
        assert_eq!(f.sigma_alt_m, Some(1.5));
    }

    #[test]
    fn epoch_is_returned_when_the_next_time_arrives() {
        let mut p = NmeaParser::new(Some(ymd(2021, 5, 4)));
        assert_eq!(
            p.push_line(&cs(
                "$GPGGA,102031.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,,M,,"
            )),
            None
        );
        assert_eq!(
            p.push_line(&cs("$GPGSA,A,2,04,05,09,,,,,,,,,,2.5,1.3,2.1")),
            None
        );
        let f = p
            .push_line(&cs(
                "$GPGGA,102032.00,4807.039,N,01131.000,E,1,08,0.9,545.4,M,,M,,",
            ))
            .expect("second time closes the first epoch");
        assert_eq!(f.t_unix, unix(2021, 5, 4, 10, 20, 31.0));
        // GSA mode 2 overrides GGA's altitude-based 3D; no separation -> no ellipsoidal height.
        assert_eq!(f.mode, FixMode::Fix2d);
        assert_eq!(f.alt_hae_m, None);
        let f = p.flush().expect("flush closes the open epoch");
        assert_eq!(f.t_unix, unix(2021, 5, 4, 10, 20, 32.0));
        assert_eq!(f.mode, FixMode::Fix3d);
        // A straggler of the flushed epoch is dropped, not turned into a second fix.
        p.push_line(&cs(
            "$GPRMC,102032.00,A,4807.039,N,01131.000,E,0.0,,040521,,,A",
        ));
        assert_eq!(p.finish(), None);
        assert_eq!(p.stats().late, 1);
    }

    #[test]
    fn fix_loss_is_counted_not_returned() {
        let (fixes, st) = run(
            Some(ymd(2021, 5, 4)),
            &[
                "$GPRMC,000001.00,V,,,,,,,040521,,,N",
                "$GPGGA,000002.00,,,,,0,00,99.9,,M,,M,,",
                "$GPGGA,000003.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
                "$GPGSA,A,1,,,,,,,,,,,,,99.9,99.9,99.9",
                "$GPGGA,000004.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
            ],
        );
        assert_eq!((st.epochs, st.no_fix_epochs, st.fixes), (4, 3, 1));
        assert_eq!(fixes[0].t_unix, unix(2021, 5, 4, 0, 0, 4.0));
    }

    #[test]
    fn gga_only_log_rolls_over_midnight() {
        let (fixes, _) = run(
            Some(ymd(2021, 12, 31)),
            &[
                "$GPGGA,235959.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
                "$GPGGA,000000.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
            ],
        );
        assert_eq!(fixes[1].t_unix - fixes[0].t_unix, 1.0);
        assert_eq!(fixes[1].t_unix, unix(2022, 1, 1, 0, 0, 0.0));
    }

    #[test]
    fn data_date_beats_the_callers_date_and_late_sentences_step_back_a_day() {
        let (fixes, _) = run(
            Some(ymd(2000, 1, 1)),
            &[
                "$GPRMC,000001.00,A,4807.038,N,01131.000,E,0.0,,010122,,,A",
                "$GPGGA,235959.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
            ],
        );
        assert_eq!(fixes[0].t_unix, unix(2022, 1, 1, 0, 0, 1.0));
        assert_eq!(fixes[1].t_unix, unix(2021, 12, 31, 23, 59, 59.0));
    }

    #[test]
    fn timeless_sentences_after_a_flush_join_the_next_cycle() {
        let mut p = NmeaParser::new(Some(ymd(2021, 5, 4)));
        p.push_line(&cs(
            "$GPGGA,102031.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,,M,,",
        ));
        assert!(p.flush().is_some());
        p.push_line(&cs("$GPHDT,12.5,T"));
        assert_eq!(p.flush(), None, "a time-less epoch is not closed");
        p.push_line(&cs(
            "$GPGGA,102032.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,,M,,",
        ));
        let f = p.finish().unwrap();
        assert_eq!(f.t_unix, unix(2021, 5, 4, 10, 20, 32.0));
        assert_eq!(f.heading_deg, Some(12.5));
        assert_eq!(p.push_line_bytes(b"\xff$GPHDT,1*00"), None);
        assert_eq!(p.stats().bad_checksum, 1);
    }

    #[test]
    fn without_any_date_positions_are_undated() {
        let (fixes, st) = run(
            None,
            &["$GPGGA,120000.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"],
        );
        assert!(fixes.is_empty());
        assert_eq!(st.undated_epochs, 1);
    }

    #[test]
    fn zda_sets_the_century_for_rmc() {
        let (fixes, _) = run(
            None,
            &[
                "$GPZDA,120000.00,31,12,1999,,",
                "$GPRMC,120000.00,A,4807.038,N,01131.000,E,0.0,,311299,,,A",
                "$GPRMC,120001.00,A,4807.038,N,01131.000,E,0.0,,311299,,,A",
            ],
        );
        assert_eq!(fixes[1].t_unix, unix(1999, 12, 31, 12, 0, 1.0));
        // RMC alone: 2D, quality from the FAA mode indicator.
        assert_eq!(fixes[1].mode, FixMode::Fix2d);
        assert_eq!(fixes[1].quality, 1);
    }

    #[test]
    fn bad_input_is_counted_by_kind() {
        let mut p = NmeaParser::new(None);
        p.push_line("# comment");
        p.push_line("");
        p.push_line("$GPHDT,25.50,T*38"); // wrong checksum
        p.push_line("$GPHDT,25.50,T"); // no checksum: accepted
        p.push_line("$GPGSV,1,1,00*79");
        p.push_line(&cs(
            "$GPRMC,120000.00,A,4807.038,N,01131.000,E,0.0,,310221,,,A",
        ));
        p.push_line("garbage");
        let st = p.stats();
        assert_eq!(st.lines, 7);
        assert_eq!(st.blank_or_comment, 2);
        assert_eq!(st.bad_checksum, 1);
        assert_eq!(st.missing_checksum, 1);
        assert_eq!(st.unsupported_types.get("GSV"), Some(&1));
        assert_eq!(st.malformed, 2);
        assert_eq!(st.malformed_reasons.get("RMC: bad date"), Some(&1));
        assert_eq!(st.first_malformed[0].line, 6);
        let strict = &mut NmeaParser::new(None).require_checksum(true);
        strict.push_line("$GPHDT,25.50,T");
        assert_eq!(strict.stats().malformed, 1);
    }
}
