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
            // A whole line inside the input's buffer is parsed where it is; one across the
            // buffer's end, a last line without newline and one of `MAX_LOG_LINE` bytes or
            // more (kept without its newline there) are copied out by `read_bounded_line`, as
            // every line was (the copy was ≈ 190 instructions a line, callgrind). Both give
            // the parser the same bytes, newline included.
            let chunk = match self.input.fill_buf() {
                Ok(c) => c,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if let Some(nl) = memchr::memchr(b'\n', chunk).filter(|&nl| nl < MAX_LOG_LINE) {
                let fix = push_bytes(&mut self.parser, &chunk[..=nl]);
                self.input.consume(nl + 1);
                if fix.is_some() {
                    return Ok(fix);
                }
                continue;
            }
            match read_bounded_line(&mut self.input, &mut self.buf, MAX_LOG_LINE)? {
                LineRead::Eof => {
                    self.done = true;
                    return Ok(self.parser.finish());
                }
                LineRead::TooLong(len) => self.parser.push_overlong_line(len),
                LineRead::Line => {
                    if let Some(fix) = push_bytes(&mut self.parser, &self.buf) {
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

/// One line of the log into the parser.
#[inline]
fn push_bytes(parser: &mut NmeaParser, line: &[u8]) -> Option<GnssFix> {
    // A valid UTF-8 line is the text `from_utf8_lossy` would give, without its chunk iterator
    // (≈ 500 instructions a line, callgrind); only line noise takes the replacing copy.
    match std::str::from_utf8(line) {
        Ok(text) => parser.push_line(text),
        Err(_) => parser.push_line(&String::from_utf8_lossy(line)),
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

    /// `$body*CS`, the checksum computed.
    fn sentence(body: String) -> Vec<u8> {
        let c = crate::gnss::frame::checksum(body.as_bytes());
        format!("${body}*{c:02X}").into_bytes()
    }

    /// Every fix of `log` read through a read buffer of `cap` bytes, and the counters.
    fn read_through(log: &[u8], cap: usize) -> (Vec<GnssFix>, NmeaStats) {
        let date = NaiveDate::from_ymd_opt(2018, 8, 2);
        let mut r = NmeaLogReader::new(BufReader::with_capacity(cap, log), date);
        let mut fixes = Vec::new();
        while let Some(f) = r.next_fix().unwrap() {
            fixes.push(f);
        }
        (fixes, r.into_stats())
    }

    /// Lines across the ends of small read buffers (copied out) and lines inside them (parsed
    /// in place) give the fixes and counters of a reader that holds the whole log, also with
    /// an over-long line, line noise and a last line without newline.
    #[test]
    fn buffer_size_does_not_change_what_is_read() {
        let mut log = Vec::new();
        for (i, s) in ["161448.00", "161448.10", "161448.20"].iter().enumerate() {
            log.extend(sentence(format!(
                "GPGGA,{s},3743.2600244,N,12228.3383602,W,1,10,0.9,67.116,M,-35.000,M,,"
            )));
            log.extend_from_slice(b"\r\n");
            if i == 1 {
                log.extend(std::iter::repeat_n(b'x', MAX_LOG_LINE + 3));
                log.extend_from_slice(b"\n\xff$GPHDT,1*00\n# c\n");
            }
        }
        log.extend_from_slice(b"$GPRMC,161448.30,A,3743.2,N,12228.3,W,0.2,152.4,020818,,,A");
        let read = |cap: usize| read_through(&log, cap);
        let (fixes, stats) = read(1 << 16);
        let counts = (
            stats.lines,
            stats.malformed,
            stats.bad_checksum,
            stats.blank_or_comment,
        );
        assert_eq!((fixes.len(), counts), (4, (7, 1, 1, 1)));
        for cap in [8, 30, 77, 80, 81, 100, 200, 1030] {
            assert_eq!(read(cap), (fixes.clone(), stats.clone()), "capacity {cap}");
        }
    }

    proptest::proptest! {
        /// Any log, read through a read buffer of any size, gives the fixes and counters of
        /// the same log read through a 1-byte buffer, where every line but an empty one is
        /// copied out by `read_bounded_line` (the reader before lines were parsed in place).
        #[test]
        fn in_place_lines_are_read_as_copied_ones(
            picks in proptest::collection::vec((0usize..12, 0usize..90), 0..40),
            cap in 2usize..300,
            last_newline in proptest::bool::ANY,
        ) {
            let mut log = Vec::new();
            for (i, &(kind, n)) in picks.iter().enumerate() {
                let s = format!("1614{:02}.{:02}", 48 + i / 10, (i % 10) * 10);
                let gga = sentence(format!(
                    "GPGGA,{s},3743.2600244,N,12228.3383602,W,1,10,0.9,67.116,M,-35.000,M,,"
                ));
                let line: Vec<u8> = match kind {
                    0 | 1 => gga,
                    2 => sentence(format!("GPRMC,{s},A,3743.2,N,12228.3,W,0.2,152.4,020818,,,A")),
                    3 => sentence(format!("GPVTG,{n}.5,T,,M,1.0,N,1.8,K,A")),
                    // Cut, flipped, with a bad checksum.
                    4 => gga[..n.min(gga.len())].to_vec(),
                    5 => {
                        let mut flipped = gga;
                        if let Some(c) = flipped.get_mut(n) {
                            *c = b'~';
                        }
                        flipped
                    }
                    6 => [&gga[..gga.len() - 1], b"0"].concat(),
                    // Around the longest kept line, with and without a carriage return.
                    7 => vec![b'x'; MAX_LOG_LINE - 1 + n % 3],
                    8 => [vec![b'$'; MAX_LOG_LINE - 2 + n % 3], b"\r".to_vec()].concat(),
                    9 => b"\xff\xfe$GPGGA".to_vec(),
                    10 => b"# comment".to_vec(),
                    _ => Vec::new(),
                };
                log.extend_from_slice(&line);
                if i + 1 < picks.len() || last_newline {
                    log.extend_from_slice(if n % 2 == 0 { b"\r\n" } else { b"\n" });
                }
            }
            let read = |cap: usize| read_through(&log, cap);
            proptest::prop_assert_eq!(read(cap), read(1));
            proptest::prop_assert_eq!(read(1 << 16), read(1));
        }
    }
}
