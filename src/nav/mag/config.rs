//! Tunables of the magnetometer pipeline.

use serde::{Deserialize, Serialize};

/// Configuration of [`super::MagProcessor`]. Every field has a serde default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MagConfig {
    /// Nominal magnetometer sample rate, Hz. Default 50 (the thesis's HMC5883L rate).
    pub sample_rate_hz: f64,
    /// DCT window length N, samples. Default 64 (1.28 s at 50 Hz).
    pub dct_window: usize,
    /// DCT cut-off f_c, Hz. Default 5 (spec §4.2 [D]).
    pub cutoff_hz: f64,
    /// Maximum emitted azimuth rate, Hz. Default 1.
    pub update_rate_hz: f64,
    /// Base 1-sigma of the magnetic azimuth, degrees. Default 3.
    pub sigma_deg: f64,
    /// 1-sigma of a CAN compass heading, degrees. Default 5.
    pub compass_sigma_deg: f64,
}

impl Default for MagConfig {
    fn default() -> Self {
        MagConfig {
            sample_rate_hz: 50.0,
            dct_window: 64,
            cutoff_hz: 5.0,
            update_rate_hz: 1.0,
            sigma_deg: 3.0,
            compass_sigma_deg: 5.0,
        }
    }
}
