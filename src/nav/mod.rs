//! The navigation core: pure math, no I/O, no clock, no async.
//!
//! It consumes time-ordered [`Event`]s (measurements in SI units in the vehicle body frame:
//! x right, y forward, z up) and produces [`Solution`]s. Everything that touches files, sockets
//! or time lives outside this module, so live runs and replays behave identically.

pub mod config;
pub mod earth;
pub mod ekf;
mod event;
pub mod mag;
pub mod navigator;
pub mod odometer;
pub mod riss;
mod solution;
pub mod testgen;

pub use config::{NavConfig, NavConfigError};
pub use event::{Event, Measurement, RadarTarget};
pub use navigator::{NavState, NavStats, Navigator, SourceStats};
pub use solution::{NavMode, Solution, SystemKind};
