//! The output buffer of [`super::decoded`]: a zero-filled byte array and the number of bytes
//! written so far, appended to one line at a time through a [`Line`] cursor.
//!
//! Why not a `Vec<u8>`: every append to a `Vec` checks its capacity and may call the growth
//! path, and its length lives in memory. A cursor stored in the buffer did not pay either
//! (169.0 M against the `Vec` writer's 159.5 M instructions on the ×10 RAV4 log): the compiler
//! stored and reloaded the length around every append, because a byte store into the array
//! may, for all it knows, overwrite the length. A [`Line`] is a local value, the free part of
//! the array as a slice and a position, so both stay in registers for the whole line: an
//! append is a bounds check against the slice and a copy. [`Line::put_padded`] copies a
//! fixed-size array whole (one move instead of a `memcpy` call for a name of a few bytes) and
//! advances by the real length.
//!
//! A line that does not fit the free part is not cut: the cursor notes the overflow, the line
//! is dropped ([`RowBuf::end_line`] returns `false`), and the writer enlarges the array
//! ([`RowBuf::grow`]) and writes the line again. The array is larger than the flush threshold
//! by more than any common line, so that only happens for an extraordinarily long one.

use std::io::{self, Write};

use crate::aligned_reader::{aligned_offset, ALIGN};

/// A byte buffer written one line at a time (see the module doc).
pub struct RowBuf {
    /// Initialised storage; `bytes[base..base + len]` is the text written. `base` puts the
    /// text on a cache line: the kernel copies it into the page cache with `rep movsb`,
    /// which on this AMD EPYC is slower from a source that is not 64-byte aligned (glibc
    /// serves the 2 MiB from `mmap`, 16 bytes past a page boundary; see
    /// [`crate::aligned_reader`] for the same effect on reads).
    bytes: Vec<u8>,
    base: usize,
    len: usize,
    /// Text of the rare appends that go through `std::fmt` or a `Vec` ([`Line::put_with`]).
    scratch: Vec<u8>,
}

/// One line being appended to a [`RowBuf`]: committed by [`RowBuf::end_line`].
pub struct Line<'a> {
    /// The free part of the buffer's array.
    dst: &'a mut [u8],
    /// Bytes of the line written so far.
    pos: usize,
    /// An append did not fit `dst` (it and everything after it was not written).
    overflow: bool,
    scratch: &'a mut Vec<u8>,
}

impl RowBuf {
    /// A buffer that holds `capacity` bytes before it has to grow.
    pub fn with_capacity(capacity: usize) -> Self {
        let bytes = vec![0; capacity + ALIGN];
        Self {
            base: aligned_offset(&bytes),
            bytes,
            len: 0,
            scratch: Vec::new(),
        }
    }

    /// The text written so far.
    #[inline]
    pub fn as_bytes(&self) -> &[u8] {
        self.bytes
            .get(self.base..self.base + self.len)
            .unwrap_or_default()
    }

    #[inline]
    pub fn len(&self) -> usize {
        self.len
    }

    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Writes the text to `out` and empties the buffer.
    pub fn write_to(&mut self, out: &mut impl Write) -> io::Result<()> {
        out.write_all(self.as_bytes())?;
        self.len = 0;
        Ok(())
    }

    /// A cursor for the next line, over the free part of the array.
    #[inline]
    pub fn line(&mut self) -> Line<'_> {
        // The array is `capacity + ALIGN` bytes; the buffer is the `capacity` from `base`.
        let end = (self.base + self.bytes.len().saturating_sub(ALIGN)).min(self.bytes.len());
        let start = (self.base + self.len).min(end);
        Line {
            dst: &mut self.bytes[start..end],
            pos: 0,
            overflow: false,
            scratch: &mut self.scratch,
        }
    }

    /// Commits the line's text, or returns `false` (and keeps nothing of it) when it did not
    /// fit: then [`Self::grow`] and write it again.
    #[inline]
    pub fn end_line(&mut self, line: LineEnd) -> bool {
        if line.overflow {
            return false;
        }
        self.len += line.pos;
        true
    }

    /// Doubles the array, for a line that did not fit.
    #[cold]
    #[inline(never)]
    pub fn grow(&mut self) {
        let capacity = (2 * self.bytes.len().saturating_sub(ALIGN)).max(64);
        self.bytes.resize(capacity + ALIGN, 0);
        // The reallocation may have moved the array: the text moves to the new aligned start.
        let base = aligned_offset(&self.bytes);
        self.bytes
            .copy_within(self.base..self.base + self.len, base);
        self.base = base;
    }

    /// Appends `text` as one line (for the header, and for tests).
    pub fn put_line(&mut self, text: &[u8]) {
        loop {
            let mut line = self.line();
            line.put(text);
            let end = line.end();
            if self.end_line(end) {
                return;
            }
            self.grow();
        }
    }
}

/// What [`Line::end`] leaves of a line for [`RowBuf::end_line`].
#[derive(Debug, Clone, Copy)]
pub struct LineEnd {
    pos: usize,
    overflow: bool,
}

impl Line<'_> {
    /// Ends the cursor's borrow of the buffer.
    #[inline]
    pub fn end(self) -> LineEnd {
        LineEnd {
            pos: self.pos,
            overflow: self.overflow,
        }
    }

    /// Bytes of the line written so far.
    #[inline]
    pub fn len(&self) -> usize {
        self.pos
    }

    #[inline]
    pub fn is_empty(&self) -> bool {
        self.pos == 0
    }

    #[inline]
    pub fn push(&mut self, b: u8) {
        self.put_padded(&[b], 1);
    }

    /// Appends `text`.
    #[inline]
    pub fn put(&mut self, text: &[u8]) {
        let end = self.pos + text.len();
        match self.dst.get_mut(self.pos..end) {
            Some(dst) => {
                dst.copy_from_slice(text);
                self.pos = end;
            }
            None => self.overflow = true,
        }
    }

    /// Appends the first `len` bytes of `padded` by copying all `N` of them (what lies past
    /// `len` is overwritten by the next append, or lies past the committed text).
    #[inline]
    pub fn put_padded<const N: usize>(&mut self, padded: &[u8; N], len: usize) {
        match self.dst.get_mut(self.pos..self.pos + N) {
            Some(dst) => {
                dst.copy_from_slice(padded);
                self.pos += len.min(N);
            }
            None => self.put(padded.get(..len).unwrap_or(padded)),
        }
    }

    /// [`Self::put_padded`] of `a` then of `b` with one bounds check: both arrays are copied
    /// whole into room for `A + B` bytes (`b` right after the first `a_len` bytes of `a`).
    /// A signal's name and its value, the two appends of nearly every value of a line.
    #[inline]
    pub fn put_padded_pair<const A: usize, const B: usize>(
        &mut self,
        a: &[u8; A],
        a_len: usize,
        b: &[u8; B],
        b_len: usize,
    ) {
        let (a_len, b_len) = (a_len.min(A), b_len.min(B));
        match self.dst.get_mut(self.pos..self.pos + A + B) {
            Some(room) => {
                // `room` holds `A + B` bytes and `a_len <= A`: neither `get_mut` fails.
                if let Some(dst) = room.get_mut(..A) {
                    dst.copy_from_slice(a);
                }
                if let Some(dst) = room.get_mut(a_len..a_len + B) {
                    dst.copy_from_slice(b);
                }
                self.pos += a_len + b_len;
            }
            None => {
                self.put(a.get(..a_len).unwrap_or(a));
                self.put(b.get(..b_len).unwrap_or(b));
            }
        }
    }

    /// The bytes of the line from `start` on, as written so far; `None` when an append did
    /// not fit (then the line is written again).
    #[inline]
    pub fn written_since(&self, start: usize) -> Option<&[u8]> {
        if self.overflow {
            return None;
        }
        self.dst.get(start..self.pos)
    }

    /// Sets the byte at `at` of the line (written before) to `b`; `false` when there is no
    /// such byte.
    #[inline]
    pub fn set(&mut self, at: usize, b: u8) -> bool {
        match self.dst.get_mut(at).filter(|_| at < self.pos) {
            Some(c) => {
                *c = b;
                true
            }
            None => false,
        }
    }

    /// Appends what `write` appends to an empty `Vec`, and returns it (empty when it did not
    /// fit). For the text of a number the fast formatters leave to `std::fmt`, and for
    /// escaped strings.
    ///
    /// Always inlined: called, it would take the cursor's address, and a cursor whose address
    /// reaches a call is kept in memory, reloaded after every append, for the whole line.
    #[inline(always)]
    pub fn put_with(&mut self, write: impl FnOnce(&mut Vec<u8>)) -> &[u8] {
        self.scratch.clear();
        write(&mut *self.scratch);
        let start = self.pos;
        let end = start + self.scratch.len();
        match self.dst.get_mut(start..end) {
            Some(dst) => {
                dst.copy_from_slice(&self.scratch[..]);
                self.pos = end;
                self.dst.get(start..end).unwrap_or_default()
            }
            None => {
                self.overflow = true;
                &[]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The appends of one line, applied to a cursor; `want` gets the same line the way a
    /// `Vec` builds it.
    fn apply(line: &mut Line<'_>, ops: &[(u8, Vec<u8>)], want: &mut Vec<u8>) {
        for (op, text) in ops {
            match op {
                0 => {
                    line.put(text);
                    want.extend_from_slice(text);
                }
                1 => {
                    let mut padded = [0xAA; 32];
                    let n = text.len().min(32);
                    padded[..n].copy_from_slice(&text[..n]);
                    line.put_padded(&padded, n);
                    want.extend_from_slice(&text[..n]);
                }
                2 => {
                    let got = line.put_with(|v| v.extend_from_slice(text)).to_vec();
                    // Empty only when the line has run out of room.
                    assert!(got == *text || got.is_empty());
                    want.extend_from_slice(text);
                }
                4 => {
                    let (mut a, mut b) = ([0xAA; 32], [0xBB; 23]);
                    let (n, m) = (text.len().min(32), text.len().saturating_sub(32).min(23));
                    a[..n].copy_from_slice(&text[..n]);
                    b[..m].copy_from_slice(&text[n..n + m]);
                    line.put_padded_pair(&a, n, &b, m);
                    want.extend_from_slice(&text[..n + m]);
                }
                _ => {
                    if let Some(&b) = text.first() {
                        let at = usize::from(b) % (want.len() + 1);
                        let set = line.set(at, b'{');
                        // Before any overflow the line holds all of `want`.
                        if line.len() == want.len() {
                            assert_eq!(set, at < want.len());
                        }
                        if set {
                            want[at] = b'{';
                        }
                    }
                }
            }
        }
    }

    proptest! {
        /// Any mix of appends over any split into lines gives the concatenation a `Vec`
        /// gives, whatever the starting size (so lines overflow and are written again after
        /// the array grows).
        #[test]
        fn lines_concatenate(lines in prop::collection::vec(prop::collection::vec((0u8..5, prop::collection::vec(any::<u8>(), 0..60)), 0..8), 0..20), cap in 0usize..64) {
            let mut buf = RowBuf::with_capacity(cap);
            let mut want = Vec::new();
            for ops in &lines {
                let mut tries = 0;
                loop {
                    let mut line_want = Vec::new();
                    let mut line = buf.line();
                    apply(&mut line, ops, &mut line_want);
                    let end = line.end();
                    if buf.end_line(end) {
                        want.extend_from_slice(&line_want);
                        break;
                    }
                    buf.grow();
                    tries += 1;
                    prop_assert!(tries < 20);
                }
                prop_assert_eq!(buf.as_bytes(), &want[..]);
                prop_assert_eq!(buf.len(), want.len());
            }
            let mut out = Vec::new();
            buf.write_to(&mut out).unwrap();
            prop_assert_eq!(out, want);
            prop_assert!(buf.is_empty());
        }
    }

    /// The text starts on a cache line, also after the array grew (and its text moved).
    #[test]
    fn the_text_starts_on_a_cache_line() {
        for capacity in [7, 100, 4096, 2 << 20] {
            let _noise: Vec<Vec<u8>> = (1..20).map(|k| vec![0u8; k * 13]).collect();
            let mut buf = RowBuf::with_capacity(capacity);
            buf.put_line(b"abc");
            assert_eq!(buf.as_bytes().as_ptr() as usize % ALIGN, 0, "{capacity}");
            let long = vec![b'x'; 3 * capacity];
            buf.put_line(&long);
            assert_eq!(
                buf.as_bytes().as_ptr() as usize % ALIGN,
                0,
                "{capacity} grown"
            );
            assert_eq!(&buf.as_bytes()[..3], b"abc");
            assert_eq!(buf.len(), 3 + long.len());
        }
    }

    #[test]
    fn a_line_that_does_not_fit_leaves_nothing() {
        let mut buf = RowBuf::with_capacity(8);
        buf.put_line(b"abc");
        let mut line = buf.line();
        line.put(b"defgh");
        assert_eq!(line.len(), 5);
        line.put(b"ij");
        let end = line.end();
        assert!(!buf.end_line(end));
        assert_eq!(buf.as_bytes(), b"abc");
        buf.put_line(b"defghij");
        assert_eq!(buf.as_bytes(), b"abcdefghij");
    }
}
