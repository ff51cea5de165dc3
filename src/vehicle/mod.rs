//! Vehicle profiles: which DBC signals of which bus become which navigation measurement.
//!
//! Owns the profile schema ([`VehicleProfile`], TOML under `config/vehicles/`) and its runtime
//! form ([`VehicleDecoder`]), the single place where DBC units and sign conventions are turned
//! into canav's SI body-frame measurements (x right, y forward, z up, yaw positive left), and
//! the checksum / counter checks of the frames it reads ([`frame_check`]).

mod decoder;
pub mod frame_check;
mod id_map;
mod profile;

use std::path::PathBuf;

pub use decoder::{measurement_name, BusStats, DecoderStats, MessageCheckStats, VehicleDecoder};
pub use profile::{
    si_factor, BusProfile, CompassMap, Dimension, GearMap, MagnetometerMap, RadarMap, SignalMap,
    VehicleInfo, VehicleProfile, WheelSpeedsMap, YawRateMap,
};

/// Why a profile could not be loaded or resolved.
#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    #[error("cannot read vehicle profile {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("vehicle profile {path} is not valid TOML: {source}")]
    Toml {
        path: PathBuf,
        source: Box<toml::de::Error>,
    },
    #[error("vehicle profile: {0}")]
    Invalid(String),
    #[error("cannot load DBC {path}: {source}")]
    Dbc {
        path: PathBuf,
        source: crate::dbc::DbcError,
    },
}
