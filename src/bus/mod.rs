//! CAN frames as canav sees them, and their text log format (candump `-L`).
//!
//! Owns the [`CanFrame`] type shared by every source (candump log, SocketCAN) and sink.
//! Knows nothing of DBC semantics.

pub mod candump;
mod fixed_line;
mod frame;
pub mod plain_line;

pub use candump::{format_frame, read_candump_file, write_frame, CandumpReader, CandumpStats};
pub use frame::{CanFrame, FrameKind, MAX_DATA_LEN};
