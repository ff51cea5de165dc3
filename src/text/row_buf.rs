//! The output buffer of [`super::decoded`]: a zero-filled byte array and the number of bytes
//! written so far, appended to through a cursor instead of `Vec::extend_from_slice`.
//!
//! Why not a `Vec<u8>`: every append to a `Vec` checks its capacity and may call the growth
//! path; with about eight appends per decoded line that was ≈ 20 instructions each
//! (callgrind). Here an append is a bounds check on an initialised slice and a copy, and
//! [`RowBuf::put_padded`] copies a fixed-size array whole (one move instead of a `memcpy` call
//! for a name of a few bytes) and advances the cursor by the real length. The array is made
//! larger than the flush threshold by more than any common line, so the growth path
//! ([`RowBuf::grow`]) is only taken by an extraordinarily long line; it never fails.
//! Measured, this is not cheaper yet (the writer of `dbc decode` went from 159.5 M to 169.0 M
//! instructions on the ×10 RAV4 log): the compiler still stores and reloads the length around
//! every append. Keeping it in a register needs a cursor local to one row over a region
//! reserved for the row (docs/performance.md, "Fourth and fifth rounds").

use std::io::{self, Write};

/// A byte buffer written through a cursor (see the module doc).
pub struct RowBuf {
    /// Initialised storage; `bytes[..len]` is the text written.
    bytes: Vec<u8>,
    len: usize,
    /// Text of the rare appends that go through `std::fmt` or a `Vec` ([`Self::put_with`]).
    scratch: Vec<u8>,
}

impl RowBuf {
    /// A buffer that holds `capacity` bytes before it has to grow.
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            bytes: vec![0; capacity],
            len: 0,
            scratch: Vec::new(),
        }
    }

    /// The text written so far.
    #[inline]
    pub fn as_bytes(&self) -> &[u8] {
        self.bytes.get(..self.len).unwrap_or(&self.bytes)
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

    #[inline]
    pub fn push(&mut self, b: u8) {
        self.put_padded(&[b], 1);
    }

    /// Appends `text`.
    #[inline]
    pub fn put(&mut self, text: &[u8]) {
        let end = self.len + text.len();
        match self.bytes.get_mut(self.len..end) {
            Some(dst) => dst.copy_from_slice(text),
            None => self.grow(text),
        }
        self.len = end;
    }

    /// Appends the first `len` bytes of `padded` by copying all `N` of them (what lies past
    /// `len` is overwritten by the next append).
    #[inline]
    pub fn put_padded<const N: usize>(&mut self, padded: &[u8; N], len: usize) {
        match self.bytes.get_mut(self.len..self.len + N) {
            Some(dst) => {
                dst.copy_from_slice(padded);
                self.len += len.min(N);
            }
            None => self.put(padded.get(..len).unwrap_or(padded)),
        }
    }

    /// Sets the byte at `at` (written before) to `b`; `false` when there is no such byte.
    #[inline]
    pub fn set(&mut self, at: usize, b: u8) -> bool {
        match self.bytes.get_mut(at).filter(|_| at < self.len) {
            Some(c) => {
                *c = b;
                true
            }
            None => false,
        }
    }

    /// Appends what `write` appends to an empty `Vec`, and returns it (for the text of a
    /// number the fast formatters leave to `std::fmt`, and for escaped strings).
    pub fn put_with(&mut self, write: impl FnOnce(&mut Vec<u8>)) -> &[u8] {
        let mut text = std::mem::take(&mut self.scratch);
        text.clear();
        write(&mut text);
        let start = self.len;
        self.put(&text);
        self.scratch = text;
        self.bytes.get(start..self.len).unwrap_or_default()
    }

    /// Appends `text` where the array is too short: enlarges it (to at least twice its
    /// size, so that this stays rare) and copies.
    #[cold]
    #[inline(never)]
    fn grow(&mut self, text: &[u8]) {
        let end = self.len + text.len();
        self.bytes.resize(end.max(2 * self.bytes.len()), 0);
        if let Some(dst) = self.bytes.get_mut(self.len..end) {
            dst.copy_from_slice(text);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Any mix of appends gives the concatenation a `Vec` gives, whatever the starting
        /// size (so the growth path is taken too).
        #[test]
        fn appends_concatenate(ops in prop::collection::vec((0u8..4, prop::collection::vec(any::<u8>(), 0..40)), 0..60), cap in 0usize..64) {
            let mut buf = RowBuf::with_capacity(cap);
            let mut want = Vec::new();
            for (op, text) in ops {
                match op {
                    0 => {
                        buf.put(&text);
                        want.extend_from_slice(&text);
                    }
                    1 => {
                        let mut padded = [0xAA; 32];
                        let n = text.len().min(32);
                        padded[..n].copy_from_slice(&text[..n]);
                        buf.put_padded(&padded, n);
                        want.extend_from_slice(&text[..n]);
                    }
                    2 => {
                        let got = buf.put_with(|v| v.extend_from_slice(&text)).to_vec();
                        prop_assert_eq!(&got, &text);
                        want.extend_from_slice(&text);
                    }
                    _ => {
                        if let Some(&b) = text.first() {
                            let at = usize::from(b) % (want.len() + 1);
                            prop_assert_eq!(buf.set(at, b'{'), at < want.len());
                            if at < want.len() {
                                want[at] = b'{';
                            }
                        }
                    }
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
}
