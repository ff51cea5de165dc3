//! The CAN frame value type.

use std::sync::Arc;

/// Largest payload of a CAN FD frame.
pub const MAX_DATA_LEN: usize = 64;

/// What kind of frame this is on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// Classic CAN data frame (0..=8 bytes).
    Classic,
    /// Classic remote transmission request; `len` is the requested DLC, no data.
    Remote,
    /// CAN FD data frame; `brs` = bit-rate switch, `esi` = error-state indicator.
    Fd { brs: bool, esi: bool },
}

/// One received or transmitted CAN frame.
///
/// `t` is seconds (f64): the candump timestamp in replay, the kernel receive timestamp live.
/// The payload lives inline so that decoding hundreds of thousands of frames per second does
/// not allocate per frame.
#[derive(Clone, PartialEq)]
pub struct CanFrame {
    pub t: f64,
    /// Interface name as it appears in candump / SocketCAN (`can0`, `vcan1`, ...).
    pub bus: Arc<str>,
    /// 11-bit or 29-bit identifier, without flag bits.
    pub id: u32,
    pub extended: bool,
    pub kind: FrameKind,
    len: u8,
    data: [u8; MAX_DATA_LEN],
}

impl CanFrame {
    /// Builds a frame; returns `None` when the payload is longer than the frame kind allows
    /// (8 for classic, 64 for FD) or the id does not fit its format.
    pub fn new(
        t: f64,
        bus: Arc<str>,
        id: u32,
        extended: bool,
        kind: FrameKind,
        data: &[u8],
    ) -> Option<Self> {
        let max = match kind {
            FrameKind::Classic | FrameKind::Remote => 8,
            FrameKind::Fd { .. } => MAX_DATA_LEN,
        };
        let id_ok = if extended {
            id <= 0x1FFF_FFFF
        } else {
            id <= 0x7FF
        };
        if data.len() > max || !id_ok {
            return None;
        }
        let mut buf = [0u8; MAX_DATA_LEN];
        buf[..data.len()].copy_from_slice(data);
        Some(Self {
            t,
            bus,
            id,
            extended,
            kind,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// A classic data frame of `data[..len]`, for a parser that has checked the id against
    /// its format (11 or 29 bits); a `len` above 8 is taken as 8.
    pub(super) fn classic(
        t: f64,
        bus: Arc<str>,
        id: u32,
        extended: bool,
        data: [u8; 8],
        len: u8,
    ) -> Self {
        let mut buf = [0u8; MAX_DATA_LEN];
        buf[..8].copy_from_slice(&data);
        Self {
            t,
            bus,
            id,
            extended,
            kind: FrameKind::Classic,
            len: len.min(8),
            data: buf,
        }
    }

    /// Overwrites this frame with the classic data frame [`Self::classic`] would build from the
    /// same fields, keeping its bus name (the caller sets `bus` when it differs). A reader that
    /// refills one frame in place saves the copy of a whole ~100-byte frame through each
    /// return, and the bus name's reference count. Every constructor leaves the bytes past
    /// `len` zero, so only a frame longer than 8 bytes has any to clear.
    #[inline]
    pub(super) fn set_classic(&mut self, t: f64, id: u32, extended: bool, data: [u8; 8], len: u8) {
        if self.len > 8 {
            self.data[8..].fill(0);
        }
        self.t = t;
        self.id = id;
        self.extended = extended;
        self.kind = FrameKind::Classic;
        self.len = len.min(8);
        self.data[..8].copy_from_slice(&data);
    }

    /// Builds a remote frame requesting `dlc` bytes.
    pub fn remote(t: f64, bus: Arc<str>, id: u32, extended: bool, dlc: u8) -> Option<Self> {
        let mut f = Self::new(t, bus, id, extended, FrameKind::Remote, &[])?;
        if dlc > 8 {
            return None;
        }
        f.len = dlc;
        Some(f)
    }

    /// Payload bytes (empty for remote frames).
    pub fn data(&self) -> &[u8] {
        match self.kind {
            FrameKind::Remote => &[],
            _ => &self.data[..self.len as usize],
        }
    }

    /// Data length: payload length, or the requested DLC of a remote frame.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// An empty classic frame at t = 0 on a bus with an empty name (a slot to be filled).
impl Default for CanFrame {
    fn default() -> Self {
        Self::classic(0.0, Arc::from(""), 0, false, [0; 8], 0)
    }
}

impl std::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "CanFrame({:.6} {} {:X}{} {:?} [",
            self.t,
            self.bus,
            self.id,
            if self.extended { "x" } else { "" },
            self.kind
        )?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        write!(f, "])")
    }
}
