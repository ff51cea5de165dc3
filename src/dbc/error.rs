//! Errors of DBC loading, frame decoding and frame encoding.
//!
//! Three separate types because they arise in different places: loading happens once at
//! startup (a bad file is fatal), decoding happens per received frame (a short frame is counted
//! and skipped by the caller), encoding happens per transmitted frame (a bad value is a bug or
//! a configuration error in the caller).

use std::path::PathBuf;

/// A DBC file could not be read or does not describe a usable database.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    #[error("cannot read DBC file {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("DBC file {path} is neither UTF-8 nor Windows-1252 text")]
    Encoding { path: PathBuf },
    #[error("DBC syntax error: {0}")]
    Parse(String),
    #[error("message {message}: signal {signal}: {reason}")]
    InvalidSignal {
        message: String,
        signal: String,
        reason: String,
    },
    #[error("message {message} (id {id:#X}): {reason}")]
    InvalidMessage {
        message: String,
        id: u32,
        reason: String,
    },
}

/// A frame could not be decoded with its message definition.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("frame of message {message} has {got} bytes, the DBC defines {need}")]
    TooShort {
        message: String,
        need: usize,
        got: usize,
    },
    #[error("message {message} has no signal with index {index}")]
    NoSuchSignal { message: String, index: usize },
}

/// Physical values could not be encoded into a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    #[error("message {message} has no signal named {signal}")]
    UnknownSignal { message: String, signal: String },
    #[error("message {message} has no signal with index {index}")]
    NoSuchSignal { message: String, index: usize },
    #[error("signal {signal}: value {value} is not finite")]
    NotFinite { signal: String, value: f64 },
    #[error("signal {signal}: value {value} is outside its range [{min}, {max}]")]
    OutOfRange {
        signal: String,
        value: f64,
        min: f64,
        max: f64,
    },
    #[error("signal {signal}: value {value} needs raw {raw}, which does not fit in {bits} bits")]
    RawOverflow {
        signal: String,
        value: f64,
        raw: f64,
        bits: u32,
    },
    #[error(
        "signal {signal} is on multiplexer page {page}, but the multiplexer selects page {active}"
    )]
    WrongMuxPage {
        signal: String,
        page: u64,
        active: u64,
    },
    #[error("buffer of {got} bytes is shorter than message {message} ({need} bytes)")]
    BufferTooShort {
        message: String,
        need: usize,
        got: usize,
    },
}
