//! A buffered reader whose buffer starts on a 64-byte boundary, for the logs canav reads in
//! bulk (candump logs in `dbc decode` and replays).
//!
//! `std::io::BufReader` takes its buffer from the allocator with byte alignment, so where it
//! starts depends on what was allocated before it: glibc serves 256 KiB from `mmap` at 16 bytes
//! past a page boundary, smaller sizes from the heap at any multiple of 16. The kernel's copy
//! of a `read` into the buffer (`_copy_to_iter`, `rep movsb`) is much slower into a
//! destination that is not cache-line aligned on this AMD EPYC: one change elsewhere in
//! `canav dbc decode` (the DBC reader's allocations) moved the buffer from a 64-byte aligned
//! heap address to an `mmap` one at offset 16, and the copy went from 8 % to 27 % of the
//! decode's samples, the whole run from 64 to 76 ms (docs/performance.md, "Eleventh
//! round"). Here the buffer is a slice of a slightly larger allocation that starts on a cache
//! line, whatever the allocator does.

use std::io::{self, BufRead, Read};

/// Alignment of the buffer's start: a cache line.
pub(crate) const ALIGN: usize = 64;

/// The offset in `bytes` of its first cache-line aligned byte (the address is only used to
/// find it). [`crate::text::row_buf`] aligns its output text with it too.
pub(crate) fn aligned_offset(bytes: &[u8]) -> usize {
    (ALIGN - bytes.as_ptr() as usize % ALIGN) % ALIGN
}

/// [`std::io::BufReader`] with a cache-line aligned buffer (see the module doc).
pub struct AlignedReader<R> {
    inner: R,
    /// `cap + ALIGN` bytes; the buffer is `buf[start..start + cap]`.
    buf: Vec<u8>,
    start: usize,
    cap: usize,
    /// Read position and end of the valid data, relative to `start`.
    pos: usize,
    filled: usize,
}

impl<R: Read> AlignedReader<R> {
    /// A reader with a buffer of `cap` bytes (at least 1).
    pub fn with_capacity(cap: usize, inner: R) -> Self {
        let cap = cap.max(1);
        let buf = vec![0u8; cap + ALIGN];
        let start = aligned_offset(&buf);
        Self {
            inner,
            buf,
            start,
            cap,
            pos: 0,
            filled: 0,
        }
    }

    /// The address of the buffer's first byte (for the alignment test).
    #[cfg(test)]
    fn buffer_addr(&self) -> usize {
        self.buf[self.start..].as_ptr() as usize
    }
}

impl<R: Read> Read for AlignedReader<R> {
    fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
        let avail = self.fill_buf()?;
        let n = avail.len().min(out.len());
        out[..n].copy_from_slice(&avail[..n]);
        self.consume(n);
        Ok(n)
    }
}

impl<R: Read> BufRead for AlignedReader<R> {
    fn fill_buf(&mut self) -> io::Result<&[u8]> {
        if self.pos >= self.filled {
            let (start, cap) = (self.start, self.cap);
            let dst = &mut self.buf[start..start + cap];
            let n = loop {
                match self.inner.read(dst) {
                    Ok(n) => break n,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                    Err(e) => return Err(e),
                }
            };
            self.pos = 0;
            self.filled = n.min(cap);
        }
        Ok(&self.buf[self.start + self.pos..self.start + self.filled])
    }

    fn consume(&mut self, amt: usize) {
        self.pos = (self.pos + amt).min(self.filled);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn the_buffer_starts_on_a_cache_line() {
        for cap in [1, 7, 100, 4096, 1 << 16, 1 << 18] {
            // Allocations of odd sizes in between move the allocator's next address.
            let _noise: Vec<Vec<u8>> = (1..20).map(|k| vec![0u8; k * 13]).collect();
            let r = AlignedReader::with_capacity(cap, io::empty());
            assert_eq!(r.buffer_addr() % ALIGN, 0, "cap {cap}");
        }
    }

    /// An input that returns at most `chunk` bytes a read and fails every third read with
    /// `Interrupted`.
    struct Dribble<'a> {
        data: &'a [u8],
        chunk: usize,
        calls: usize,
    }

    impl Read for Dribble<'_> {
        fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
            self.calls += 1;
            if self.calls.is_multiple_of(3) {
                return Err(io::ErrorKind::Interrupted.into());
            }
            let n = self.data.len().min(out.len()).min(self.chunk);
            out[..n].copy_from_slice(&self.data[..n]);
            self.data = &self.data[n..];
            Ok(n)
        }
    }

    proptest! {
        /// Lines read through it are the lines of the input, for any buffer size and any
        /// size of the input's reads, and `read` gives the input's bytes.
        #[test]
        fn reads_what_bufreader_reads(
            data in proptest::collection::vec(prop_oneof![Just(b'\n'), any::<u8>()], 0..3000),
            cap in 1usize..300,
            chunk in 1usize..500,
        ) {
            let mut r = AlignedReader::with_capacity(cap, Dribble { data: &data, chunk, calls: 0 });
            let mut lines = Vec::new();
            loop {
                let mut l = Vec::new();
                if r.read_until(b'\n', &mut l).unwrap() == 0 {
                    break;
                }
                lines.push(l);
            }
            let want: Vec<Vec<u8>> = data.split_inclusive(|&b| b == b'\n').map(<[u8]>::to_vec).collect();
            prop_assert_eq!(lines, want);
            let mut r = AlignedReader::with_capacity(cap, Dribble { data: &data, chunk, calls: 0 });
            let mut all = Vec::new();
            r.read_to_end(&mut all).unwrap();
            prop_assert_eq!(all, data);
        }
    }
}
