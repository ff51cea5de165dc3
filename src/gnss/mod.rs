//! GNSS input: NMEA 0183 sentences turned into [`GnssFix`]es, and NMEA logs read in epoch order.
//!
//! Owns the fix type every consumer (navigator, metrics, CLI) shares. Pure parsing: no serial
//! I/O here (the live serial source lives in `service`). Layers, each its own module:
//! [`frame`] (envelope + checksum) -> [`sentence`] (typed fields, [`field`] decoders) ->
//! [`epoch`] (merge one UTC time of day into a fix) -> [`nmea`] (the parser with statistics) ->
//! [`log`] (files).

pub mod epoch;
pub mod field;
mod fix;
pub mod frame;
pub mod log;
pub mod nmea;
pub mod sentence;

use std::path::PathBuf;

pub use fix::{FixMode, GnssFix};
pub use log::{read_nmea_file, NmeaLogReader};
pub use nmea::{NmeaParser, NmeaStats};

/// Errors of the GNSS input layer. Bad sentences are not errors (they are counted in
/// [`NmeaStats`]); only failing to read the input is.
#[derive(Debug, thiserror::Error)]
pub enum GnssError {
    #[error("cannot read NMEA log {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}
