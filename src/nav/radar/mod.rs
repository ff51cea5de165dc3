//! ACC radar aiding (spec §5, issue 9): the narrow interface between the radar methods and the
//! filter.
//!
//! Every radar cycle (all tracks of one scan, [`RadarTarget`]s in the host body frame) goes to
//! one [`RadarAiding`] implementation together with the navigator's state at the cycle
//! ([`RadarContext`]). The method returns [`RadarAid`] measurements — host speed, yaw rate,
//! heading change over a window, position — and the navigator turns each into an EKF update
//! ([`update`]), counted per kind in [`RadarStats`]. The methods never see the filter.
//!
//! Methods ([`RadarMethod`]):
//! - `doppler` (default, beyond the thesis): [`doppler`] fits the stationary-world range-rate
//!   model to every cycle (Kellner et al., ITSC 2013, adapted to an object list) and gives the
//!   host speed (odometer-scale update) and, where the bearing spread makes it observable, the
//!   yaw rate; [`landmark`] follows tracks labelled stationary over several cycles and gives the
//!   heading change between two epochs (radar odometry), a gyro-error update.
//! - `thesis`: the thesis's separation-time positioning (spec §5.2–5.5), position updates in
//!   outages ([`thesis`]).
//!
//! Geometry (canav's body frame: x right, y forward, z up; yaw rate positive to the left): the
//! radar sits `mount_forward_m` ahead of and `mount_right_m` right of the navigation reference
//! point, the point whose velocity is along the car's axis (rear-axle centre of a front-steered
//! car), from the vehicle profile ([`RadarConfig`]).

pub mod config;
pub mod doppler;
pub mod landmark;
pub mod thesis;
pub mod update;

use std::collections::BTreeMap;

use serde::Serialize;

use crate::nav::navigator::SourceStats;
use crate::nav::RadarTarget;

pub use config::{RadarConfig, RadarMethod, RelSpeedKind};

/// What the navigator knows at a radar cycle (corrected mechanization state).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RadarContext {
    /// Cycle time on the event time base, s.
    pub t: f64,
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub height_m: f64,
    /// Azimuth, rad clockwise from true north.
    pub azimuth_rad: f64,
    pub pitch_rad: f64,
    pub roll_rad: f64,
    /// Forward speed of the filter (odometer with the learned scale), m/s; negative reversing.
    pub speed_mps: f64,
    /// Yaw rate, bias- and scale-corrected, rad/s, positive to the left.
    pub yaw_rate_rps: f64,
    /// GNSS accepted recently (Table 4.1 step 2): the filter is GNSS-constrained.
    pub gnss_valid: bool,
    /// Latest valid GNSS ground speed, m/s, when GNSS is valid (for online calibration).
    pub gnss_speed_mps: Option<f64>,
}

/// A measurement a radar method derived from one or more cycles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RadarAid {
    /// Host forward speed at the navigation reference point, m/s, and its variance, (m/s)².
    Speed { t: f64, v_mps: f64, var: f64 },
    /// Host yaw rate, rad/s (positive left), and its variance, (rad/s)².
    YawRate { t: f64, w_rps: f64, var: f64 },
    /// Change of the azimuth (clockwise from north) from `t0` to `t1`, rad, and its variance:
    /// independent of the gyro, so it observes the gyro bias and scale.
    HeadingChange {
        t0: f64,
        t1: f64,
        d_azimuth_rad: f64,
        var: f64,
    },
    /// Geodetic position of the navigation reference point at `t`, horizontal 1σ in metres.
    Position {
        t: f64,
        lat_deg: f64,
        lon_deg: f64,
        sigma_h_m: f64,
    },
}

impl RadarAid {
    /// The time the measurement refers to (for a heading change: its end).
    pub fn t(&self) -> f64 {
        match *self {
            RadarAid::Speed { t, .. }
            | RadarAid::YawRate { t, .. }
            | RadarAid::Position { t, .. } => t,
            RadarAid::HeadingChange { t1, .. } => t1,
        }
    }
}

/// One radar method. Pure: no I/O, no clock; the cycle's time is in the context.
pub trait RadarAiding: std::fmt::Debug + Send {
    fn method(&self) -> RadarMethod;
    /// Consume one radar cycle; append the measurements it yields.
    fn cycle(&mut self, targets: &[RadarTarget], ctx: &RadarContext, out: &mut Vec<RadarAid>);
    /// Method-specific counters and estimates (`summary.json` "radar").
    fn report(&self) -> RadarMethodReport;
    fn box_clone(&self) -> Box<dyn RadarAiding>;
}

impl Clone for Box<dyn RadarAiding> {
    fn clone(&self) -> Self {
        self.box_clone()
    }
}

/// What a method reports about itself: named counters and named estimates.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct RadarMethodReport {
    pub method: &'static str,
    pub counters: BTreeMap<&'static str, u64>,
    pub estimates: BTreeMap<&'static str, f64>,
}

/// `summary.json` "radar": the method's report and the navigator's update counters.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct RadarSummary {
    #[serde(flatten)]
    pub method: RadarMethodReport,
    pub updates: RadarStats,
}

/// Radar cycles and the accepted/rejected updates per aid kind (navigator counters).
/// `rejected_invalid` of `speed` also counts speeds refused as not informative (the filter's
/// own speed more precise, see [`update::speed`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct RadarStats {
    /// Cycles handed to the method.
    pub cycles: u64,
    /// Cycles dropped before the method: no radar system, or the navigator not initialized.
    pub ignored: u64,
    pub speed: SourceStats,
    pub yaw_rate: SourceStats,
    pub heading_change: SourceStats,
    pub position: SourceStats,
}

/// Errors building a radar method.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RadarError {
    #[error("radar configuration: {0}")]
    Config(String),
}

/// The configured method.
pub fn new_aiding(cfg: &RadarConfig) -> Result<Box<dyn RadarAiding>, RadarError> {
    cfg.validate()?;
    match cfg.method {
        RadarMethod::Doppler => Ok(Box::new(doppler::DopplerAiding::new(cfg))),
        RadarMethod::Thesis => Ok(Box::new(thesis::ThesisAiding::new(cfg))),
    }
}
