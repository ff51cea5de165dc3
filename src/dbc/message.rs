//! One DBC message (`BO_`): its signals and the decode/encode plans over them, including simple
//! multiplexing (one `M` switch selecting which `m<page>` signals are present).

use super::error::{DecodeError, EncodeError};
use super::signal::{MuxRole, Payload, RangeCheck, Signal};

/// A message of a DBC, compiled for decoding and encoding.
#[derive(Debug, Clone)]
pub struct Message {
    pub(crate) name: String,
    pub(crate) id: u32,
    pub(crate) extended: bool,
    pub(crate) size: usize,
    pub(crate) transmitter: Option<String>,
    pub(crate) comment: Option<String>,
    pub(crate) signals: Vec<Signal>,
    /// Index of the multiplexer switch, if the message is multiplexed.
    pub(crate) multiplexor: Option<usize>,
}

impl Message {
    pub fn name(&self) -> &str {
        &self.name
    }
    /// 11- or 29-bit identifier, without the DBC's extended flag (bit 31).
    pub fn id(&self) -> u32 {
        self.id
    }
    pub fn extended(&self) -> bool {
        self.extended
    }
    /// Declared payload length in bytes.
    pub fn size(&self) -> usize {
        self.size
    }
    pub fn transmitter(&self) -> Option<&str> {
        self.transmitter.as_deref()
    }
    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }
    /// Signals in DBC order.
    pub fn signals(&self) -> &[Signal] {
        &self.signals
    }
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }
    pub fn signal(&self, name: &str) -> Option<&Signal> {
        self.signals.iter().find(|s| s.name == name)
    }
    /// Index of the multiplexer switch signal.
    pub fn multiplexor(&self) -> Option<usize> {
        self.multiplexor
    }

    /// Inlined (a call on every decoded frame otherwise), with the error's construction
    /// out of line.
    #[inline]
    fn check_len(&self, data: &[u8]) -> Result<(), DecodeError> {
        if data.len() < self.size {
            return Err(self.too_short(data.len()));
        }
        Ok(())
    }

    #[cold]
    #[inline(never)]
    fn too_short(&self, got: usize) -> DecodeError {
        DecodeError::TooShort {
            message: self.name.clone(),
            need: self.size,
            got,
        }
    }

    /// The active multiplexer page of a frame (raw value of the switch), if multiplexed.
    /// `data` must already be length-checked.
    #[inline]
    fn page_of(&self, data: &[u8]) -> Option<u64> {
        self.multiplexor
            .map(|i| self.signals[i].layout.extract(data))
    }

    /// Multiplexer page of a frame; `Ok(None)` for a message without multiplexing.
    pub fn active_page(&self, data: &[u8]) -> Result<Option<u64>, DecodeError> {
        self.check_len(data)?;
        Ok(self.page_of(data))
    }

    /// Whether a signal is present on a page (`None` = message not multiplexed).
    #[inline]
    fn present(signal: &Signal, page: Option<u64>) -> bool {
        match signal.mux {
            MuxRole::Multiplexed(p) => page == Some(p),
            _ => true,
        }
    }

    /// Appends `(signal index, physical value)` for every signal present in the frame (plain
    /// signals, the switch, and the signals of the active page), in DBC order. Bytes past the
    /// declared size are ignored; a shorter frame is an error.
    pub fn decode(&self, data: &[u8], out: &mut Vec<(usize, f64)>) -> Result<(), DecodeError> {
        self.decode_each(data, |i, v| out.push((i, v)))
    }

    /// [`Self::decode`] handing each `(signal index, physical value)` to `f` as it is read
    /// (for a writer that prints them at once, without collecting them first). The length is
    /// checked before the first value: on an error `f` has not been called.
    #[inline]
    pub fn decode_each(
        &self,
        data: &[u8],
        mut f: impl FnMut(usize, f64),
    ) -> Result<(), DecodeError> {
        self.check_len(data)?;
        let page = self.page_of(data);
        let payload = Payload::new(data);
        for (i, s) in self.signals.iter().enumerate() {
            if Self::present(s, page) {
                f(i, s.physical(s.raw_in(&payload)));
            }
        }
        Ok(())
    }

    /// Like [`Self::decode`] but appends the raw bits instead of physical values.
    pub fn decode_raw(&self, data: &[u8], out: &mut Vec<(usize, u64)>) -> Result<(), DecodeError> {
        self.check_len(data)?;
        let page = self.page_of(data);
        for (i, s) in self.signals.iter().enumerate() {
            if Self::present(s, page) {
                out.push((i, s.layout.extract(data)));
            }
        }
        Ok(())
    }

    /// Physical value of one signal; `Ok(None)` when it is not on the frame's active page.
    pub fn decode_signal(&self, idx: usize, data: &[u8]) -> Result<Option<f64>, DecodeError> {
        let s = self
            .signals
            .get(idx)
            .ok_or_else(|| DecodeError::NoSuchSignal {
                message: self.name.clone(),
                index: idx,
            })?;
        self.check_len(data)?;
        Ok(Self::present(s, self.page_of(data)).then(|| s.physical(s.layout.extract(data))))
    }

    /// Encodes named physical values into a new frame of [`Self::size`] bytes; signals not
    /// named get raw 0. For a multiplexed message name the switch to select a page (page 0
    /// otherwise); naming a signal of another page is an error.
    pub fn encode(&self, values: &[(&str, f64)]) -> Result<Vec<u8>, EncodeError> {
        let mut indexed = Vec::with_capacity(values.len());
        for (name, v) in values {
            let i = self
                .signal_index(name)
                .ok_or_else(|| EncodeError::UnknownSignal {
                    message: self.name.clone(),
                    signal: (*name).to_string(),
                })?;
            indexed.push((i, *v));
        }
        let mut buf = vec![0u8; self.size];
        self.encode_indexed(&indexed, &mut buf)?;
        Ok(buf)
    }

    /// Writes the given signals into `buf` (at least [`Self::size`] bytes), range-checked
    /// against the DBC; bits of other signals are left as they are. The page is the switch
    /// value among `values`, else the switch value already in `buf`.
    pub fn encode_indexed(
        &self,
        values: &[(usize, f64)],
        buf: &mut [u8],
    ) -> Result<(), EncodeError> {
        self.encode_with(values, buf, RangeCheck::Declared)
    }

    /// [`Self::encode_indexed`] with a chosen range check. All values are validated before
    /// `buf` is modified, so an error leaves `buf` unchanged.
    pub fn encode_with(
        &self,
        values: &[(usize, f64)],
        buf: &mut [u8],
        check: RangeCheck,
    ) -> Result<(), EncodeError> {
        if buf.len() < self.size {
            return Err(EncodeError::BufferTooShort {
                message: self.name.clone(),
                need: self.size,
                got: buf.len(),
            });
        }
        let mut bits = Vec::with_capacity(values.len());
        for &(i, v) in values {
            let s = self.encode_signal(i)?;
            bits.push((s, s.to_bits(v, check)?));
        }
        let page = match self.multiplexor {
            None => None,
            Some(m) => {
                let from_values = values.iter().zip(&bits).rev().find(|((i, _), _)| *i == m);
                Some(match from_values {
                    Some((_, (_, b))) => *b,
                    None => self.signals[m].layout.extract(buf),
                })
            }
        };
        for (s, _) in &bits {
            if let (MuxRole::Multiplexed(p), Some(active)) = (s.mux, page) {
                if p != active {
                    return Err(EncodeError::WrongMuxPage {
                        signal: s.name.clone(),
                        page: p,
                        active,
                    });
                }
            }
        }
        for (s, b) in bits {
            s.layout.insert(buf, b);
        }
        Ok(())
    }

    /// The signal at index `i`, for the encoders (an index from another message is an error).
    fn encode_signal(&self, i: usize) -> Result<&Signal, EncodeError> {
        self.signals
            .get(i)
            .ok_or_else(|| EncodeError::NoSuchSignal {
                message: self.name.clone(),
                index: i,
            })
    }

    /// Re-encodes raw bits (as from [`Self::decode_raw`]) into `buf`; exact by construction.
    pub fn encode_raw(&self, values: &[(usize, u64)], buf: &mut [u8]) -> Result<(), EncodeError> {
        if buf.len() < self.size {
            return Err(EncodeError::BufferTooShort {
                message: self.name.clone(),
                need: self.size,
                got: buf.len(),
            });
        }
        for &(i, raw) in values {
            let s = self.encode_signal(i)?;
            s.layout.insert(buf, raw);
        }
        Ok(())
    }

    /// Bit mask of the payload bits covered by the signals present on `page` (all signals'
    /// bits when `page` is `None` and the message is not multiplexed).
    pub fn covered_bits(&self, page: Option<u64>) -> Vec<u8> {
        let mut mask = vec![0u8; self.size];
        for s in &self.signals {
            if Self::present(s, page) {
                s.mark_bits(&mut mask);
            }
        }
        mask
    }
}
