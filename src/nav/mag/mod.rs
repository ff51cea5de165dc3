//! Magnetometer processing (spec §4, thesis Chapter 3): raw body-frame field → DCT-IDCT de-noising
//! ([`dct`], §4.2 stage 1) → 2D hard/soft-iron normalisation learned online while GNSS is good or
//! loaded from a file ([`calibration`], §4.2 stage 2, §4.3) → tilt compensation with the RISS pitch
//! and roll and magnetic heading ([`azimuth`]) → true azimuth with the World Magnetic Model
//! declination ([`declination`]) → norm / turn-rate / field-rate gating and decimation
//! ([`decimate`]) into [`MagAzimuth`] measurements for the EKF azimuth update (§3.5 (b)).
//! A compass-heading-only CAN signal takes the short path through [`MagProcessor::push_compass`].
//!
//! How much data calibration needs: one full 360° of heading while the navigator supplies a
//! reference azimuth, with every 10° bin holding ≥ 10 de-noised samples (0.2 s at 50 Hz, so turns
//! up to 50°/s count) — at least 7.2 s of turning, in practice a loop, a roundabout or four
//! same-direction 90° turns, typically within 1-3 minutes of town driving. A drive that never
//! heads into some directions never calibrates unless `cal_min_coverage_deg` is lowered or a saved
//! calibration is loaded. Until then no magnetic azimuth is emitted (`rejected_not_calibrated`).
//!
//! Example: a level vehicle heading magnetic east with a known calibration (here the sensor reads
//! the field in µT with a hard-iron offset); the output is the true azimuth 90° + D.
//!
//! ```
//! use canav::nav::mag::{declination_rad, MagCalibration, MagConfig, MagContext, MagProcessor};
//!
//! let mut p = MagProcessor::new(MagConfig { learn_online: false, ..Default::default() });
//! p.set_calibration(MagCalibration {
//!     center: [5.0, -3.0, 0.0],
//!     half_range: [15.0, 15.0],
//!     s_z: 15.0,
//!     ..Default::default()
//! });
//! let ctx = MagContext {
//!     lat_rad: 44.23f64.to_radians(),
//!     lon_rad: (-76.49f64).to_radians(),
//!     decimal_year: 2026.5,
//!     ..Default::default()
//! };
//! // Heading magnetic east: the horizontal field points to the vehicle's left (−x).
//! let raw = [5.0 - 15.0, -3.0, -50.0];
//! let mut out = Vec::new();
//! for i in 0..200 {
//!     out.extend(p.push_raw(1.78e9 + i as f64 / 50.0, raw, &ctx));
//! }
//! let d = declination_rad(ctx.lat_rad, ctx.lon_rad, 0.0, 2026.5).unwrap();
//! assert!(out.len() >= 2);
//! for m in out {
//!     assert!((m.azimuth_rad - (90f64.to_radians() + d)).abs() < 1e-6);
//! }
//! ```
//!
//! The module is pure (no I/O, no clock): time comes with every sample, and the calibration is
//! persisted by the caller through serde ([`MagCalibration`]).

pub mod azimuth;
pub mod calibration;
mod config;
pub mod dct;
pub mod decimate;
pub mod declination;
mod processor;

pub use calibration::{AxisCheck, CalibrationMethod, MagCalibration};
pub use config::{MagConfig, MagMounting};
pub use declination::{decimal_year_from_unix, declination_rad, wmm_field, WmmField};
pub use processor::{MagAzimuth, MagContext, MagProcessor, MagStats};

use thiserror::Error;

/// Errors of the magnetometer module.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MagError {
    /// The World Magnetic Model refused the query (date outside the bundled 2020-2029 epochs,
    /// latitude or height out of range).
    #[error("world magnetic model: {0}")]
    Wmm(#[from] world_magnetic_model::Error),
    /// A configuration value outside its valid range.
    #[error("invalid magnetometer config: {0}")]
    InvalidConfig(String),
    /// A NaN/infinite or out-of-range input.
    #[error("invalid {0}")]
    InvalidInput(&'static str),
}
