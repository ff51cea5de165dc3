//! Tunables of the magnetometer pipeline (spec §4, §8 rows 15-21), all with serde defaults so a
//! profile or config file only names what it changes.

use serde::{Deserialize, Serialize};

use super::calibration::CalibrationMethod;
use super::MagError;

/// How the sensor axes map into the body frame (x right, y forward, z up). Applied to every raw
/// sample before anything else. This is the fix for an axis-check failure
/// ([`super::AxisCheck`] in [`super::MagStats::axis_check`]):
/// `reversed` → `flip_x = flip_y = true`; `mirrored` → flip the one wrong axis (usually the
/// one whose sign the DBC got wrong; if the heading then reads reversed, flip the other one instead);
/// `rotated` by +90° / −90° → `swap_xy` plus one flip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct MagMounting {
    /// Exchange the x and y inputs (before the flips). Default false.
    pub swap_xy: bool,
    /// Negate x. Default false.
    pub flip_x: bool,
    /// Negate y. Default false.
    pub flip_y: bool,
    /// Negate z. Default false.
    pub flip_z: bool,
}

impl MagMounting {
    pub fn apply(&self, h: [f64; 3]) -> [f64; 3] {
        let (mut x, mut y, mut z) = if self.swap_xy {
            (h[1], h[0], h[2])
        } else {
            (h[0], h[1], h[2])
        };
        if self.flip_x {
            x = -x;
        }
        if self.flip_y {
            y = -y;
        }
        if self.flip_z {
            z = -z;
        }
        [x, y, z]
    }
}

/// Configuration of [`super::MagProcessor`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MagConfig {
    // --- de-noising (spec §4.2 stage 1) ---
    /// DCT window length N, samples. Default 64 (1.28 s at 50 Hz). Longer windows cost latency.
    pub dct_window: usize,
    /// Samples between window transforms. Default 8. Latency ≤ N/2 + hop/2 − 1 samples
    /// (35 samples = 0.70 s at the defaults); [`super::MagAzimuth::t`] carries it.
    pub dct_hop: usize,
    /// DCT cut-off f_c, Hz: keep coefficients k ≤ 2N·f_c/f_s. Default 5 (thesis: vehicle dynamics
    /// 0-5 Hz). f_s is measured from the window's timestamps.
    pub cutoff_hz: f64,
    /// Hard-threshold kept DCT coefficients at or above this frequency at `shrink_k` robust noise
    /// sigmas (outlier/spike suppression); `None` disables it. Default `Some(1.0)`.
    pub shrink_from_hz: Option<f64>,
    /// Shrinkage threshold in noise sigmas. Default 3.
    pub shrink_k: f64,
    /// A larger time step than this resets the DCT window (it assumes uniform sampling), s.
    /// Default 0.25.
    pub max_gap_s: f64,

    // --- calibration (spec §4.2 stage 2, §4.3) ---
    /// Heading bins of the learning set. Default 36 (10° each).
    pub cal_bins: usize,
    /// De-noised samples that make a bin count as covered. Default 10 (0.2 s at 50 Hz per 10°:
    /// turns up to 50°/s fill their bins; ≥ 360 samples = 7.2 s of turning in total).
    pub cal_min_samples_per_bin: u64,
    /// Heading coverage that completes a learning set, degrees. Default 360 (spec §4.3). Lower
    /// values (≥ 270 with the `ellipse` method) let drives that never head into some directions
    /// calibrate, at some cost in accuracy.
    pub cal_min_coverage_deg: f64,
    /// Samples kept per bin (most recent). Default 100.
    pub cal_max_samples_per_bin: usize,
    /// Samples with |pitch| or |roll| above this are not learned, degrees. Default 5.
    pub cal_max_tilt_deg: f64,
    /// Bins not updated for this long are emptied, s. Default 1800.
    pub cal_max_bin_age_s: f64,
    /// Ellipse estimator. Default `ellipse` (general least-squares ellipse, full symmetric 2×2 soft
    /// iron: real installations have cross-axis coupling); `least-squares` is the spec's
    /// axis-aligned model, `min-max` the thesis-literal method.
    pub cal_method: CalibrationMethod,
    /// A learned calibration is rejected if its radial residual RMS (normalised) exceeds this.
    /// Default 0.05.
    pub cal_max_fit_rms: f64,
    /// … or if s_x/s_y is outside [1/r, r]. Default 2.
    pub cal_max_axis_ratio: f64,
    /// Learn a constant heading offset (mounting yaw) from the axis check. Default false: the
    /// offset also contains the reference's own errors (GNSS course), so it is opt-in.
    pub cal_learn_heading_offset: bool,
    /// Learn calibrations online at all (false: only `set_calibration`). Default true.
    pub learn_online: bool,
    /// Sensor axis mapping into the body frame. Default identity.
    pub mounting: MagMounting,

    // --- gating (spec §4.4) ---
    /// Accepted range of the normalised levelled horizontal norm. Default [0.8, 1.2].
    pub norm_gate: [f64; 2],
    /// Reject samples while |ω_z| exceeds this, °/s. Default 30 (sharp turns: tilt and lag
    /// errors, thesis §4.4).
    pub max_yaw_rate_dps: f64,
    /// Reject when the de-noised heading rate disagrees with −ω_z by more than this, °/s (the field
    /// moved, not the car: trucks, bridges). Default 10.
    pub max_heading_rate_mismatch_dps: f64,
    /// Reject when the normalised horizontal norm changes faster than this, 1/s. Default 0.5.
    pub max_norm_rate_per_s: f64,
    /// After a field-rate rejection keep rejecting for this long, s. Default 1.
    pub disturbance_holdoff_s: f64,
    /// Reject samples whose DCT window's robust wideband noise exceeds this fraction of H.
    /// Default 0.1 (a consumer magnetometer shows 0.01-0.03).
    pub max_noise_norm: f64,

    // --- output ---
    /// Maximum emitted azimuth rate, Hz; samples of one interval are averaged. Default 1
    /// (spec §8 row 10).
    pub update_rate_hz: f64,
    /// An interval emits only with at least this fraction of the samples expected at the measured
    /// rate. Default 0.25.
    pub min_interval_fill: f64,
    /// Base 1-sigma of one magnetic azimuth, degrees. Default 3. Inflated near the gate limits and
    /// by the spread within the interval; the WMM declination σ is added in quadrature.
    pub sigma_deg: f64,
    /// 1-sigma of a CAN compass heading, degrees. Default 5.
    pub compass_sigma_deg: f64,
    /// Outside the bundled WMM epochs (2020-2029) evaluate at the nearest valid date (σ_D inflated
    /// by 0.2°/year) instead of emitting nothing. Default true.
    pub clamp_wmm_date: bool,
    /// Use this decimal year for the WMM instead of the context's (logs whose timestamps are not
    /// unix time). Default none.
    pub decimal_year_override: Option<f64>,
}

impl Default for MagConfig {
    fn default() -> Self {
        MagConfig {
            dct_window: 64,
            dct_hop: 8,
            cutoff_hz: 5.0,
            shrink_from_hz: Some(1.0),
            shrink_k: 3.0,
            max_gap_s: 0.25,
            cal_bins: 36,
            cal_min_samples_per_bin: 10,
            cal_min_coverage_deg: 360.0,
            cal_max_samples_per_bin: 100,
            cal_max_tilt_deg: 5.0,
            cal_max_bin_age_s: 1800.0,
            cal_method: CalibrationMethod::Ellipse,
            cal_max_fit_rms: 0.05,
            cal_max_axis_ratio: 2.0,
            cal_learn_heading_offset: false,
            learn_online: true,
            mounting: MagMounting::default(),
            norm_gate: [0.8, 1.2],
            max_yaw_rate_dps: 30.0,
            max_heading_rate_mismatch_dps: 10.0,
            max_norm_rate_per_s: 0.5,
            disturbance_holdoff_s: 1.0,
            max_noise_norm: 0.1,
            update_rate_hz: 1.0,
            min_interval_fill: 0.25,
            sigma_deg: 3.0,
            compass_sigma_deg: 5.0,
            clamp_wmm_date: true,
            decimal_year_override: None,
        }
    }
}

/// Valid range of the DCT window, samples.
const DCT_WINDOW_RANGE: (usize, usize) = (8, 4096);

impl MagConfig {
    /// Report the first value outside its valid range (for config loaders).
    pub fn validate(&self) -> Result<(), MagError> {
        let bad = |what: &str| Err(MagError::InvalidConfig(what.to_string()));
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !(DCT_WINDOW_RANGE.0..=DCT_WINDOW_RANGE.1).contains(&self.dct_window) {
            return bad("dct_window must be within 8..=4096");
        }
        if self.dct_hop == 0 || self.dct_hop > self.dct_window / 2 {
            return bad("dct_hop must be within 1..=dct_window/2");
        }
        if !pos(self.cutoff_hz) || !pos(self.shrink_k) || !pos(self.max_gap_s) {
            return bad("cutoff_hz, shrink_k and max_gap_s must be positive");
        }
        if self.shrink_from_hz.is_some_and(|f| !pos(f)) {
            return bad("shrink_from_hz must be positive");
        }
        if !(4..=360).contains(&self.cal_bins)
            || self.cal_min_samples_per_bin == 0
            || self.cal_max_samples_per_bin < self.cal_min_samples_per_bin as usize
            || self.cal_max_samples_per_bin > 10_000
        {
            return bad(
                "cal_bins 4..=360, 1 ≤ cal_min_samples_per_bin ≤ cal_max_samples_per_bin ≤ 10000",
            );
        }
        if !pos(self.cal_max_tilt_deg) || !pos(self.cal_max_bin_age_s) || !pos(self.cal_max_fit_rms)
        {
            return bad("cal_max_tilt_deg, cal_max_bin_age_s and cal_max_fit_rms must be positive");
        }
        if !(self.cal_max_axis_ratio.is_finite() && self.cal_max_axis_ratio >= 1.0) {
            return bad("cal_max_axis_ratio must be ≥ 1");
        }
        let [lo, hi] = self.norm_gate;
        if !((0.0..1.0).contains(&lo) && hi.is_finite() && hi > 1.0) {
            return bad("norm_gate must satisfy 0 ≤ lo < 1 < hi");
        }
        let gates_ok = pos(self.max_yaw_rate_dps)
            && pos(self.max_heading_rate_mismatch_dps)
            && pos(self.max_norm_rate_per_s)
            && pos(self.max_noise_norm)
            && self.disturbance_holdoff_s.is_finite()
            && self.disturbance_holdoff_s >= 0.0;
        if !gates_ok {
            return bad("gate limits must be positive");
        }
        if !pos(self.update_rate_hz)
            || !pos(self.sigma_deg)
            || !pos(self.compass_sigma_deg)
            || !(0.0..=1.0).contains(&self.min_interval_fill)
        {
            return bad(
                "update_rate_hz, sigma_deg, compass_sigma_deg > 0 and min_interval_fill in [0, 1]",
            );
        }
        Ok(())
    }

    /// The sizes that drive allocations forced into range, NaN tunables back to their defaults:
    /// a garbage config degrades, it never panics or exhausts memory.
    pub fn clamped(&self) -> MagConfig {
        let d = MagConfig::default();
        let fix = |x: f64, def: f64| if x.is_finite() && x > 0.0 { x } else { def };
        let dct_window = self
            .dct_window
            .clamp(DCT_WINDOW_RANGE.0, DCT_WINDOW_RANGE.1);
        let cal_min = self.cal_min_samples_per_bin.clamp(1, 10_000);
        MagConfig {
            dct_window,
            dct_hop: self.dct_hop.clamp(1, dct_window / 2),
            cutoff_hz: fix(self.cutoff_hz, d.cutoff_hz),
            shrink_k: fix(self.shrink_k, d.shrink_k),
            max_gap_s: fix(self.max_gap_s, d.max_gap_s),
            cal_bins: self.cal_bins.clamp(4, 360),
            cal_min_samples_per_bin: cal_min,
            cal_min_coverage_deg: if (90.0..=360.0).contains(&self.cal_min_coverage_deg) {
                self.cal_min_coverage_deg
            } else {
                d.cal_min_coverage_deg
            },
            cal_max_samples_per_bin: self.cal_max_samples_per_bin.clamp(cal_min as usize, 10_000),
            update_rate_hz: fix(self.update_rate_hz, d.update_rate_hz),
            sigma_deg: fix(self.sigma_deg, d.sigma_deg),
            compass_sigma_deg: fix(self.compass_sigma_deg, d.compass_sigma_deg),
            ..self.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_toml_keeps_defaults() {
        let c: MagConfig = toml::from_str("dct_window = 128\n[mounting]\nflip_x = true\n").unwrap();
        assert_eq!(c.dct_window, 128);
        assert!(c.mounting.flip_x && !c.mounting.flip_y);
        assert_eq!(c.update_rate_hz, 1.0);
        assert!(toml::from_str::<MagConfig>("dct_window = \"x\"").is_err());
    }

    #[test]
    fn validation_and_clamping() {
        assert!(MagConfig::default().validate().is_ok());
        let bad = MagConfig {
            dct_window: 1 << 30,
            dct_hop: 0,
            sigma_deg: f64::NAN,
            ..Default::default()
        };
        assert!(matches!(bad.validate(), Err(MagError::InvalidConfig(_))));
        let c = bad.clamped();
        assert_eq!(c.dct_window, 4096);
        assert_eq!(c.dct_hop, 1);
        assert_eq!(c.sigma_deg, 3.0);
        assert!(c.validate().is_ok());
        let gate = MagConfig {
            norm_gate: [1.1, 0.9],
            ..Default::default()
        };
        assert!(gate.validate().is_err());
    }

    #[test]
    fn mounting_maps_axes() {
        let m = MagMounting {
            swap_xy: true,
            flip_x: true,
            ..Default::default()
        };
        assert_eq!(m.apply([1.0, 2.0, 3.0]), [-2.0, 1.0, 3.0]);
        assert_eq!(
            MagMounting::default().apply([1.0, 2.0, 3.0]),
            [1.0, 2.0, 3.0]
        );
    }
}
