//! Radar aiding configuration: method, mounting geometry (from the vehicle profile), the
//! meaning and scale of the relative-speed signal, and the tuning of each method.

use serde::{Deserialize, Serialize};

use super::RadarError;

/// Which radar method feeds the filter (`--radar-method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RadarMethod {
    /// Doppler ego-motion from stationary objects plus stationary-landmark heading changes.
    #[default]
    Doppler,
    /// The thesis's separation-time positioning (spec §5.2–5.5).
    Thesis,
}

impl RadarMethod {
    pub fn as_str(self) -> &'static str {
        match self {
            RadarMethod::Doppler => "doppler",
            RadarMethod::Thesis => "thesis",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        [RadarMethod::Doppler, RadarMethod::Thesis]
            .into_iter()
            .find(|m| m.as_str() == s)
    }
}

/// What the track's relative-speed signal measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RelSpeedKind {
    /// The Doppler range rate d|r|/dt (what an FMCW radar measures directly).
    #[default]
    RangeRate,
    /// The longitudinal relative speed d(range_m)/dt, the tracker's forward component.
    Longitudinal,
}

/// Doppler stationary-world fit (one radar cycle).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DopplerConfig {
    /// Fewest stationary tracks for a fit.
    pub min_inliers: usize,
    /// A fit on a single object is used once it has been stationary this many cycles.
    pub single_target_cycles: u32,
    /// Speed hypotheses must lie within frac × |v_filter| + mps of the filter's speed.
    pub prior_gate_frac: f64,
    pub prior_gate_mps: f64,
    /// Inlier threshold on the relative-speed residual, m/s.
    pub inlier_mps: f64,
    /// Relative-speed noise of one track, 1σ, m/s (REL_SPEED resolution and tracker noise).
    pub rel_speed_sigma_mps: f64,
    /// RANSAC hypotheses per cycle (deterministic sampling).
    pub ransac_iterations: usize,
    /// Tracks beyond this range are not used, m.
    pub max_range_m: f64,
    /// Below this filter speed no speed is derived (nothing moves relative to the world), m/s.
    pub min_speed_mps: f64,
    /// Yaw rate is estimated only when its 1σ from the geometry is below this, rad/s.
    pub max_yaw_sigma_rps: f64,
    /// Speed updates at most this often, s (cycles in between are averaged).
    pub update_interval_s: f64,
    /// Floor of the speed 1σ handed to the filter, m/s (tracker noise is time-correlated).
    pub min_speed_sigma_mps: f64,
}

impl Default for DopplerConfig {
    fn default() -> Self {
        DopplerConfig {
            min_inliers: 1,
            single_target_cycles: 3,
            prior_gate_frac: 0.03,
            prior_gate_mps: 0.3,
            inlier_mps: 0.35,
            rel_speed_sigma_mps: 0.12,
            ransac_iterations: 40,
            max_range_m: 200.0,
            min_speed_mps: 2.0,
            max_yaw_sigma_rps: 2f64.to_radians(),
            update_interval_s: 0.5,
            min_speed_sigma_mps: 0.05,
        }
    }
}

/// Stationary-object landmarks (radar odometry).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LandmarkConfig {
    /// A track must be labelled stationary in this many consecutive cycles to be a landmark.
    pub min_stationary_cycles: u32,
    /// Shortest and longest span of one landmark's heading change, s (the longest must stay
    /// inside the navigator's state history, `history_s`).
    pub min_window_s: f64,
    pub max_window_s: f64,
    /// Landmarks nearer / farther than this are not used, m.
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Lateral noise of one landmark position, 1σ: `lateral_sigma_m` + range × bearing σ.
    pub lateral_sigma_m: f64,
    pub bearing_sigma_rad: f64,
    /// Longitudinal noise of one landmark position, 1σ, m.
    pub range_sigma_m: f64,
    /// 1σ of the odometer distance over a window as a fraction (prior on the chord).
    pub odo_sigma_frac: f64,
    /// Residual gate of the fit, σ (an object that moved is not a landmark).
    pub residual_gate: f64,
    /// Use heading changes only when GNSS is not valid (outages).
    pub outages_only: bool,
    /// 1σ of the GNSS-held filter's heading change over a span (misalignment calibration), rad.
    pub filter_heading_sigma_rad: f64,
    /// Forgetting time of the misalignment estimate, s.
    pub misalignment_tau_s: f64,
    /// 1σ of the radar's per-object bearing bias, rad: constant along one track, independent
    /// between tracks (from the vehicle profile's `[radar] track_bearing_sigma_deg`; 0: none).
    /// The windows of one track share it, so their heading changes are charged with it as one
    /// error over the track's life (`super::landmark`, "per-track bearing bias").
    pub track_bearing_sigma_rad: f64,
}

impl Default for LandmarkConfig {
    fn default() -> Self {
        LandmarkConfig {
            min_stationary_cycles: 5,
            min_window_s: 0.5,
            max_window_s: 2.5,
            min_range_m: 5.0,
            max_range_m: 120.0,
            lateral_sigma_m: 0.05,
            bearing_sigma_rad: 0.001,
            range_sigma_m: 0.2,
            odo_sigma_frac: 0.01,
            residual_gate: 4.0,
            outages_only: false,
            filter_heading_sigma_rad: 0.05f64.to_radians(),
            misalignment_tau_s: 600.0,
            track_bearing_sigma_rad: 0.0,
        }
    }
}

/// Radar aiding configuration (`[radar]` of the navigator config; geometry from the profile).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RadarConfig {
    pub method: RadarMethod,
    /// Radar position relative to the navigation reference point (rear-axle centre), m.
    pub mount_forward_m: f64,
    pub mount_right_m: f64,
    /// Boresight yaw misalignment, degrees, positive looking left of the car's axis (start of
    /// the online calibration), and its prior 1σ.
    pub mount_yaw_left_deg: f64,
    pub mount_yaw_sigma_deg: f64,
    pub rel_speed_kind: RelSpeedKind,
    /// True relative speed = scale × reported (the profile's value; the start of the online
    /// calibration).
    pub rel_speed_scale: f64,
    /// Calibrate that scale online against GNSS speed while GNSS is valid.
    pub calibrate_scale: bool,
    /// Prior 1σ of the scale and the forgetting time of its estimate, s.
    pub scale_sigma: f64,
    pub scale_tau_s: f64,
    /// Floor of the scale's 1σ in the speed variance: on the real RAV4 drive the radar/GNSS
    /// speed ratio varies by about ±0.5 % between 10 s segments.
    pub scale_sigma_floor: f64,
    pub use_speed: bool,
    pub use_yaw_rate: bool,
    pub use_heading_change: bool,
    /// Chi-square gate probability for every radar update.
    pub gate_prob: f64,
    pub doppler: DopplerConfig,
    pub landmark: LandmarkConfig,
    /// The thesis method (`method = "thesis"`, `[radar.thesis]`).
    pub thesis: super::thesis::ThesisConfig,
}

impl Default for RadarConfig {
    fn default() -> Self {
        RadarConfig {
            method: RadarMethod::Doppler,
            mount_forward_m: 0.0,
            mount_right_m: 0.0,
            mount_yaw_left_deg: 0.0,
            mount_yaw_sigma_deg: 1.0,
            rel_speed_kind: RelSpeedKind::RangeRate,
            rel_speed_scale: 1.0,
            calibrate_scale: true,
            scale_sigma: 0.02,
            scale_tau_s: 600.0,
            scale_sigma_floor: 0.005,
            use_speed: true,
            use_yaw_rate: true,
            use_heading_change: true,
            gate_prob: 0.999,
            doppler: DopplerConfig::default(),
            landmark: LandmarkConfig::default(),
            thesis: Default::default(),
        }
    }
}

impl RadarConfig {
    pub fn validate(&self) -> Result<(), RadarError> {
        let bad = |s: &str| Err(RadarError::Config(s.to_string()));
        let finite = [
            self.mount_forward_m,
            self.mount_right_m,
            self.mount_yaw_left_deg,
            self.mount_yaw_sigma_deg,
            self.rel_speed_scale,
            self.scale_sigma,
            self.scale_tau_s,
        ];
        if finite.iter().any(|x| !x.is_finite()) {
            return bad("mounting, scale and its sigma/tau must be finite");
        }
        if self.mount_yaw_left_deg.abs() > 10.0 || self.mount_yaw_sigma_deg <= 0.0 {
            return bad("mount_yaw_left_deg must be within ±10° and mount_yaw_sigma_deg > 0");
        }
        if !(0.5..2.0).contains(&self.rel_speed_scale) {
            return bad("rel_speed_scale must be in 0.5..2");
        }
        if self.mount_forward_m.abs() > 20.0 || self.mount_right_m.abs() > 5.0 {
            return bad("radar mount must be within the car (|forward| <= 20 m, |right| <= 5 m)");
        }
        let d = &self.doppler;
        if d.min_inliers < 1 || d.ransac_iterations == 0 {
            return bad("doppler: min_inliers >= 1 and ransac_iterations >= 1");
        }
        if !(d.prior_gate_frac >= 0.0 && d.prior_gate_mps > 0.0) {
            return bad("doppler: prior_gate_frac >= 0 and prior_gate_mps > 0");
        }
        if !(d.inlier_mps > 0.0 && d.rel_speed_sigma_mps > 0.0 && d.min_speed_sigma_mps >= 0.0) {
            return bad("doppler: inlier_mps and rel_speed_sigma_mps must be > 0");
        }
        let l = &self.landmark;
        if !(l.min_window_s > 0.0
            && l.max_window_s >= l.min_window_s
            && l.lateral_sigma_m > 0.0
            && l.range_sigma_m > 0.0
            && l.track_bearing_sigma_rad >= 0.0
            && l.track_bearing_sigma_rad < 0.1)
        {
            return bad(
                "landmark: 0 < min_window_s <= max_window_s, lateral_sigma_m, range_sigma_m > 0, \
                 0 <= track_bearing_sigma_rad < 0.1",
            );
        }
        self.thesis.validate().map_err(RadarError::Config)?;
        if !(self.gate_prob >= 0.0 && self.gate_prob < 1.0) {
            return bad("gate_prob must be in [0, 1)");
        }
        Ok(())
    }
}
