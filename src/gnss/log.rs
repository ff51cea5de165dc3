//! NMEA log files: a whole capture read into fixes in epoch order.
//!
//! A log is one sentence per line, as `gpspipe -R`, `cat /dev/ttyACM0` or gpsd's regression
//! logs write it; `#` comment lines are skipped. Lines are read as bytes so a capture with line
//! noise (invalid UTF-8) is counted line by line instead of aborting the read.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

use chrono::NaiveDate;

use super::fix::GnssFix;
use super::nmea::{NmeaParser, NmeaStats};
use super::GnssError;
use crate::bounded_line::{read_bounded_line, LineRead};

/// Longest log line kept. A sentence is at most [`super::frame::MAX_SENTENCE_LEN`] bytes; the
/// margin lets the parser itself report a slightly overlong sentence with its reason, while a
/// megabyte of junk without a newline is skipped without being held in memory.
const MAX_LOG_LINE: usize = 1024;

/// Read all fixes of an NMEA log. `date` is only needed for logs without RMC/ZDA.
pub fn read_nmea_file(
    path: &Path,
    date: Option<NaiveDate>,
) -> Result<(Vec<GnssFix>, NmeaStats), GnssError> {
    let io = |source| GnssError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = File::open(path).map_err(io)?;
    let mut reader = NmeaLogReader::new(BufReader::new(file), date);
    let mut fixes = Vec::new();
    while let Some(fix) = reader.next_fix().map_err(io)? {
        fixes.push(fix);
    }
    Ok((fixes, reader.into_stats()))
}

/// Streaming reader over any `BufRead` (file, pipe, socket).
pub struct NmeaLogReader<R> {
    input: R,
    parser: NmeaParser,
    buf: Vec<u8>,
    done: bool,
}

impl<R: BufRead> NmeaLogReader<R> {
    pub fn new(input: R, date: Option<NaiveDate>) -> Self {
        NmeaLogReader {
            input,
            parser: NmeaParser::new(date),
            buf: Vec::with_capacity(128),
            done: false,
        }
    }

    /// Reject sentences without a checksum (see [`NmeaParser::require_checksum`]).
    pub fn require_checksum(mut self, yes: bool) -> Self {
        self.parser = self.parser.require_checksum(yes);
        self
    }

    /// The next completed fix; `Ok(None)` at the end of input (after the last epoch).
    pub fn next_fix(&mut self) -> std::io::Result<Option<GnssFix>> {
        while !self.done {
            match read_bounded_line(&mut self.input, &mut self.buf, MAX_LOG_LINE)? {
                LineRead::Eof => {
                    self.done = true;
                    return Ok(self.parser.finish());
                }
                LineRead::TooLong(len) => self.parser.push_overlong_line(len),
                LineRead::Line => {
                    // A valid UTF-8 line is the text `from_utf8_lossy` would give, without
                    // its chunk iterator (≈ 500 instructions a line, callgrind); only line
                    // noise takes the replacing copy.
                    let fix = match std::str::from_utf8(&self.buf) {
                        Ok(line) => self.parser.push_line(line),
                        Err(_) => self.parser.push_line(&String::from_utf8_lossy(&self.buf)),
                    };
                    if let Some(fix) = fix {
                        return Ok(Some(fix));
                    }
                }
            }
        }
        Ok(None)
    }

    pub fn stats(&self) -> &NmeaStats {
        self.parser.stats()
    }

    pub fn into_stats(self) -> NmeaStats {
        self.parser.stats().clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_log_with_comments_and_line_noise() {
        let data: &[u8] = b"# header\r\n\xff\xfe$GPGGA\r\n\
$GPGGA,204132.20,4205.733946,N,08802.040837,W,2,08,1.0,221.912,M,,,3,0138*14\r\n\
$GPGGA,204132.30,4205.734170,N,08802.040688,W,2,08,1.0,221.903,M,,,3,0138*15";
        let mut r = NmeaLogReader::new(data, NaiveDate::from_ymd_opt(2014, 2, 19));
        let mut n = 0;
        while let Some(f) = r.next_fix().unwrap() {
            assert!((f.lat_deg - 42.0956).abs() < 1e-3);
            n += 1;
        }
        assert_eq!(n, 2);
        assert_eq!(r.stats().blank_or_comment, 1);
        assert_eq!(r.stats().malformed, 1);
        assert_eq!(r.next_fix().unwrap(), None);
    }
}
