//! DBC files: loading (by [`fast_read`], or `can-dbc` for what it does not read) and per-message compiled decode/encode plans.
//!
//! [`Dbc`] indexes [`Message`]s by id and name; each message owns its [`Signal`]s, whose bit
//! layouts are compiled once at load so that decoding a frame is a few shifts and masks per
//! signal. Encoding is the exact inverse (physical -> raw rounded to the nearest step, with
//! range checks). [`check`] lints a database for `canav dbc check`.
//!
//! This module knows DBC semantics only: no CAN I/O (that is `bus`), no meaning of signals
//! for navigation (that is `vehicle`). Decoding never allocates per frame and never panics on
//! frame contents; a frame shorter than its message is a [`DecodeError`].

pub mod check;
mod error;
mod fast_read;
mod load;
mod message;
mod signal;

pub use error::{DbcError, DecodeError, EncodeError};
pub use load::Dbc;
pub use message::Message;
pub use signal::{ByteOrder, MuxRole, Payload, RangeCheck, Signal, ValueKind};
