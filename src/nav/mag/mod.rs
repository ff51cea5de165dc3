//! Magnetometer processing (spec §4): raw body-frame field → de-noised (DCT-IDCT, §4.2 stage 1)
//! → 2D hard/soft-iron normalisation learned online (§4.2 stage 2, §4.3) → tilt compensation with
//! the RISS pitch/roll → magnetic heading → true azimuth with the WMM declination → gating and
//! decimation into [`MagAzimuth`] measurements for the EKF (§3.5 (b)).
//!
//! The module is pure (no I/O, no clock): time comes with every sample, and the calibration can be
//! persisted by the caller through serde ([`MagCalibration`]).

mod config;
mod processor;

pub use config::MagConfig;
pub use processor::{MagAzimuth, MagCalibration, MagContext, MagProcessor, MagStats};

use thiserror::Error;

/// Errors of the magnetometer module.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MagError {
    /// The World Magnetic Model could not be evaluated (date outside the bundled epochs,
    /// invalid latitude/longitude/height, NaN input).
    #[error("world magnetic model: {0}")]
    Wmm(String),
}

/// Magnetic declination D (radians, east positive) from the World Magnetic Model.
pub fn declination_rad(
    lat_rad: f64,
    lon_rad: f64,
    height_m: f64,
    decimal_year: f64,
) -> Result<f64, MagError> {
    let _ = (lat_rad, lon_rad, height_m, decimal_year);
    Err(MagError::Wmm("not yet implemented".into()))
}

/// Decimal year (e.g. 2026.95) of a unix time, proleptic Gregorian UTC, without leap seconds.
pub fn decimal_year_from_unix(t_unix: f64) -> f64 {
    1970.0 + t_unix / (365.2425 * 86400.0)
}
