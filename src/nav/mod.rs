//! The navigation core: pure math, no I/O, no clock, no async.
//!
//! It consumes time-ordered [`Event`]s (measurements in SI units in the vehicle body frame:
//! x right, y forward, z up) and produces [`Solution`]s. Everything that touches files, sockets
//! or time lives outside this module, so live runs and replays behave identically.
//!
//! Pipeline: [`odometer`] conditions the speed and acceleration streams, [`riss`] mechanizes
//! (spec §2), [`ekf`] estimates and feeds back the errors (spec §3), [`mag`] turns the
//! magnetometer into azimuth measurements (spec §4), [`navigator::Navigator`] ties them to the
//! event stream, and [`earth`] holds the WGS84 model and the metre conversions used for errors.
//!
//! Implementer decisions \[D\] (spec §8), each documented where it is made:
//! - #2/#3/#4 radii, gravity, WGS84 constants: [`earth`].
//! - #5 roll sign: [`riss::RollCompensation`] (default the \[T-fix\] "add").
//! - #6 F matrix: [`ekf::f_matrix`], unit-tested against a numerical Jacobian.
//! - #7/#8 GM discretization (exact e^{−βΔt}) and extra process noise: [`ekf::ProcessNoise`].
//! - #9 closed-loop feedback: `Navigator::feedback`; the a_od bias only in models where it is
//!   consistent ([`config::NavConfig::a_od_bias_feedback`]).
//! - #10/#11/#12 rates, odometer source, clocks and latency: [`navigator`], [`odometer`].
//! - #13/#14 initial bias from a standstill, ZUPT/ZARU: [`config::InitConfig`],
//!   [`config::StopConfig`].
//! - #41 GNSS validity (HDOP, satellites, fix quality) and R from GST or HDOP × UERE:
//!   [`config::GnssConfig`].
//! - Extended error model (odometer and yaw-rate scale, algebraic velocity errors) versus the
//!   thesis's 9 states: [`ekf::ErrorModel`].
//!
//! Real cars (issue 8), each its own module:
//! - [`clock_offset`]: the GNSS time offset (bus clock − fix time tag), estimated online from
//!   GNSS displacements against odometer distance and applied to every fix.
//! - [`selfcal`]: yaw-rate and lateral-acceleration signs and whether the forward
//!   accelerometer includes gravity, tested against GNSS and corrected in memory.
//! - [`yaw_rate`]: quantization of the yaw-rate signal (detected; its heading noise), ZARU
//!   blocks that never reuse samples.
//! - [`grade`]: pitch from the GNSS height rate for gravity-free accelerometers.
//! - [`gnss_update`]: the GNSS measurement (validity, sigmas, velocity, gated update).
//!
//! Integrity (issue 11), each its own module:
//! - [`gnss_guard`]: is the receiver's track consistent with itself (jumps, drift)?
//! - [`integrity`]: whom to believe when the gate keeps rejecting GNSS — re-anchor only after
//!   sustained consistent evidence, inflate the covariance when the dead reckoning is suspect —
//!   and the solution's integrity flags.
//! - Stale inputs and the gear direction: [`odometer::Odometer::speed_at`],
//!   [`config::SensorConfig`].

pub mod clock_offset;
pub mod config;
pub mod earth;
pub mod ekf;
mod event;
pub mod fos;
pub mod fusion;
pub mod gnss_guard;
pub mod gnss_update;
pub mod grade;
pub mod integrity;
pub mod mag;
pub mod navigator;
pub mod odometer;
pub mod radar;
pub mod riss;
pub mod saved_state;
pub mod selfcal;
mod solution;
pub mod testgen;
mod wide;
pub mod yaw_rate;

pub use config::{NavConfig, NavConfigError};
pub use event::{Event, Measurement, RadarTarget};
pub use fusion::{Fusion, FusionState, Pipeline};
pub use integrity::{IntegrityFlags, IntegrityReport};
pub use navigator::{CalibrationReport, NavState, NavStats, Navigator, SourceStats};
pub use solution::{NavMode, Solution, SystemKind};
