//! The online magnetometer processor: owns the pipeline state and the statistics.

use serde::{Deserialize, Serialize};

use super::config::MagConfig;

/// Per-sample context from the navigator (RISS attitude and position).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MagContext {
    pub pitch_rad: f64,
    pub roll_rad: f64,
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub height_m: f64,
    pub decimal_year: f64,
    /// Vertical gyro, rad/s, positive counter-clockwise.
    pub yaw_rate_rps: f64,
    /// The filter's true azimuth while GNSS is good (online calibration, axis checks).
    pub reference_azimuth_rad: Option<f64>,
}

/// One azimuth measurement for the EKF.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MagAzimuth {
    /// Time the azimuth refers to (in the past by the DCT latency).
    pub t: f64,
    /// True azimuth, clockwise from north, [0, 2π).
    pub azimuth_rad: f64,
    pub sigma_rad: f64,
}

/// A learned (or loaded) 2D hard/soft-iron calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct MagCalibration {
    /// Hard-iron centres c_x, c_y, c_z (sensor units).
    pub center: [f64; 3],
    /// Soft-iron half ranges s_x, s_y (sensor units).
    pub half_range: [f64; 2],
    /// Heading coverage of the learning set, degrees.
    pub heading_coverage_deg: f64,
    /// Number of samples in the learning set.
    pub samples: u64,
    /// Time of the last sample of the learning set.
    pub learned_at_t: f64,
}

/// Counters.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct MagStats {
    pub samples: u64,
    pub rejected_nan: u64,
    pub rejected_not_calibrated: u64,
    pub rejected_norm_gate: u64,
    pub rejected_turn_rate: u64,
    pub rejected_field_rate: u64,
    pub emitted: u64,
}

/// The magnetometer processor.
#[derive(Debug, Clone)]
pub struct MagProcessor {
    cfg: MagConfig,
    calibration: Option<MagCalibration>,
    stats: MagStats,
}

impl MagProcessor {
    pub fn new(cfg: MagConfig) -> Self {
        MagProcessor {
            cfg,
            calibration: None,
            stats: MagStats::default(),
        }
    }

    /// Feed one raw sample (body frame x right, y forward, z up).
    pub fn push_raw(&mut self, t: f64, xyz: [f64; 3], ctx: &MagContext) -> Option<MagAzimuth> {
        let _ = (t, ctx, &self.cfg);
        self.stats.samples += 1;
        if xyz.iter().any(|v| !v.is_finite()) {
            self.stats.rejected_nan += 1;
            return None;
        }
        if self.calibration.is_none() {
            self.stats.rejected_not_calibrated += 1;
        }
        None
    }

    /// Feed one CAN compass heading (radians clockwise from magnetic or true north).
    pub fn push_compass(
        &mut self,
        t: f64,
        heading_rad: f64,
        is_true: bool,
        ctx: &MagContext,
    ) -> Option<MagAzimuth> {
        let _ = (t, heading_rad, is_true, ctx);
        None
    }

    pub fn calibration(&self) -> Option<&MagCalibration> {
        self.calibration.as_ref()
    }

    pub fn set_calibration(&mut self, cal: MagCalibration) {
        self.calibration = Some(cal);
    }

    pub fn stats(&self) -> &MagStats {
        &self.stats
    }
}
