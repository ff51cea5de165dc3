//! Bounded line reading for the text logs canav ingests (candump `-L`, NMEA captures).
//!
//! `BufRead::read_until` keeps the whole line in memory: a 300 MB line without a newline costs
//! 300 MB, and `--nmea /dev/zero` never returns. A log line canav can use is short (a candump
//! CAN FD frame is under 300 bytes, an NMEA sentence 82 characters), so this reader keeps at most
//! `max` bytes of a line, reports the rest as [`LineRead::TooLong`] with its true length, and
//! resynchronizes at the next newline: memory stays bounded by `max` plus the `BufRead` buffer,
//! and every line after the junk is still read.

use std::io::{self, BufRead};

/// Outcome of one [`read_bounded_line`] call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineRead {
    /// End of input; nothing was read.
    Eof,
    /// A line of at most `max` bytes is in the buffer (its `\n`, if any, included).
    Line,
    /// A line longer than `max` bytes was skipped; the value is its length in bytes without
    /// the newline. The buffer holds its first `max` bytes (for a diagnostic, never to parse).
    TooLong(u64),
}

/// Reads one line into `buf` (cleared first), keeping at most `max` bytes of it.
///
/// `Interrupted` reads are retried; any other I/O error is returned, with the part of the line
/// read so far discarded. A final line without a newline is returned as a line.
pub fn read_bounded_line(
    input: &mut impl BufRead,
    buf: &mut Vec<u8>,
    max: usize,
) -> io::Result<LineRead> {
    buf.clear();
    let mut len: u64 = 0;
    let mut newline = false;
    let mut any = false;
    while !newline {
        let chunk = match input.fill_buf() {
            Ok(c) => c,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if chunk.is_empty() {
            break;
        }
        any = true;
        let take = match memchr::memchr(b'\n', chunk) {
            Some(i) => {
                newline = true;
                i + 1
            }
            None => chunk.len(),
        };
        let room = max.saturating_sub(buf.len());
        buf.extend_from_slice(&chunk[..take.min(room)]);
        len += take as u64;
        input.consume(take);
    }
    if !any {
        return Ok(LineRead::Eof);
    }
    let content_len = len - u64::from(newline);
    if content_len > max as u64 {
        Ok(LineRead::TooLong(content_len))
    } else {
        Ok(LineRead::Line)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{BufReader, Cursor, Read};

    fn lines(data: &[u8], max: usize, cap: usize) -> Vec<(LineRead, Vec<u8>)> {
        let mut r = BufReader::with_capacity(cap, Cursor::new(data.to_vec()));
        let mut buf = Vec::new();
        let mut out = Vec::new();
        loop {
            let l = read_bounded_line(&mut r, &mut buf, max).unwrap();
            if l == LineRead::Eof {
                return out;
            }
            out.push((l, buf.clone()));
        }
    }

    #[test]
    fn short_lines_are_returned_whole() {
        let got = lines(b"ab\ncd\r\nlast", 16, 4);
        assert_eq!(
            got,
            vec![
                (LineRead::Line, b"ab\n".to_vec()),
                (LineRead::Line, b"cd\r\n".to_vec()),
                (LineRead::Line, b"last".to_vec()),
            ]
        );
    }

    #[test]
    fn long_line_is_skipped_and_the_next_one_survives() {
        let mut data = vec![b'x'; 10_000];
        data.extend_from_slice(b"\nok\n");
        let got = lines(&data, 64, 256);
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].0, LineRead::TooLong(10_000));
        assert_eq!(got[0].1.len(), 64);
        assert_eq!(got[1], (LineRead::Line, b"ok\n".to_vec()));
    }

    #[test]
    fn a_line_of_exactly_max_bytes_is_a_line() {
        let got = lines(b"12345678\n123456789\n", 8, 3);
        assert_eq!(got[0], (LineRead::Line, b"12345678".to_vec()));
        assert_eq!(got[1].0, LineRead::TooLong(9));
    }

    #[test]
    fn endless_input_costs_bounded_memory() {
        // 50 MB of zeros without a newline, as `--nmea /dev/zero` would give.
        let mut r = BufReader::with_capacity(1 << 16, std::io::repeat(0).take(50 << 20));
        let mut buf = Vec::new();
        let l = read_bounded_line(&mut r, &mut buf, 512).unwrap();
        assert_eq!(l, LineRead::TooLong(50 << 20));
        assert!(buf.capacity() < 4096, "{}", buf.capacity());
    }
}
