//! Every tunable of the navigator ([`NavConfig`], serde with defaults for every field), plus
//! the "thesis-literal" preset that reproduces the thesis's choices where our defaults deviate.
//!
//! \[D\] choices recorded here (spec §8): rates (#10: predict at every yaw-rate sample, GNSS at its
//! own rate, magnetic azimuth at ≤ 1 Hz), GM/Q/R values (#1, §3.9 adjusted to automotive ESC
//! sensors), ARW and odometer noise (#8), ZUPT/ZARU at stops (#14), GNSS validity (#41: HDOP and
//! satellite limits), initial bias from a standstill (#13).

use serde::{Deserialize, Serialize};

use super::ekf::{EkfConfig, ErrorModel, ProcessNoise};
use super::gnss_guard::GuardConfig;
use super::grade::GradeConfig;
use super::integrity::IntegrityConfig;
use super::mag::MagConfig;
use super::odometer::OdometerSource;
use super::riss::{RissConfig, RollCompensation};
use super::yaw_rate::YawRateConfig;
use super::SystemKind;

/// GNSS measurement model and validity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GnssConfig {
    /// User-equivalent range error for σ = HDOP × UERE when no GST sigmas are present, m.
    pub uere_m: f64,
    /// HDOP assumed when the receiver reports none.
    pub default_hdop: f64,
    /// σ multiplier for DGPS / SBAS fixes (quality 2, 9).
    pub dgps_factor: f64,
    /// Horizontal σ for RTK fixed (4) and float (5), m.
    pub rtk_fixed_sigma_m: f64,
    pub rtk_float_sigma_m: f64,
    /// Vertical σ = factor × horizontal σ when no GST altitude σ.
    pub vertical_factor: f64,
    /// Lower bound on any position σ (GST can be optimistic), m.
    pub min_sigma_m: f64,
    /// Velocity σ for course/speed-derived ENU velocity, m/s.
    pub velocity_sigma_mps: f64,
    pub use_velocity: bool,
    pub use_height: bool,
    /// Below this GNSS speed the course is meaningless; velocity is then used as 0 if speed is
    /// below `standstill_speed_mps`, else skipped.
    pub min_course_speed_mps: f64,
    pub standstill_speed_mps: f64,
    /// Reject fixes with HDOP above this or fewer satellites than `min_sats` (spec §8 #41).
    pub max_hdop: f64,
    pub min_sats: u8,
    /// Chi-square gate probability for the GNSS update.
    pub gate_prob: f64,
    /// τ, added to the fix epoch t_unix to put it on the event (bus) time base, s: the initial
    /// value of the online estimate, or the fixed value when `estimate_time_offset` is false
    /// (see [`super::clock_offset`]).
    pub time_offset_s: f64,
    /// Estimate τ online (GNSS displacements against odometer distance, see
    /// [`super::clock_offset`]).
    pub estimate_time_offset: bool,
    /// Initial 1-sigma of τ, s.
    pub time_offset_sigma_s: f64,
    /// |τ| is bounded to this, s.
    pub max_time_offset_s: f64,
    /// When |t_unix − event time| exceeds this, the fix epoch is not on our time base and the
    /// measurement time is taken as event time − `latency_s`.
    pub max_clock_skew_s: f64,
    pub latency_s: f64,
    /// Antenna position relative to the navigation reference point in the body frame (right,
    /// forward, up), m: the receiver reports the antenna, the solution is the reference
    /// point. From the vehicle profile's `[gnss]` (see [`super::gnss_update::antenna_enu`]).
    pub antenna_m: [f64; 3],
}

impl Default for GnssConfig {
    fn default() -> Self {
        GnssConfig {
            uere_m: 2.5,
            default_hdop: 1.5,
            dgps_factor: 0.6,
            rtk_fixed_sigma_m: 0.05,
            rtk_float_sigma_m: 0.5,
            vertical_factor: 2.0,
            min_sigma_m: 0.3,
            velocity_sigma_mps: 0.15,
            use_velocity: true,
            use_height: true,
            min_course_speed_mps: 1.0,
            standstill_speed_mps: 0.2,
            max_hdop: 5.0,
            min_sats: 4,
            gate_prob: 0.9999,
            time_offset_s: 0.0,
            estimate_time_offset: true,
            time_offset_sigma_s: 0.1,
            max_time_offset_s: 0.5,
            max_clock_skew_s: 1.0,
            latency_s: 0.1,
            antenna_m: [0.0; 3],
        }
    }
}

/// Initialization without truth (issue 3 part 4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitConfig {
    /// Start only once moving faster than this (GNSS course is meaningful), m/s.
    pub min_speed_mps: f64,
    /// Oldest usable fix for initialization, s.
    pub max_fix_age_s: f64,
    /// 1-sigma of the initial azimuth from the GNSS course, degrees.
    pub azimuth_sigma_deg: f64,
    /// Estimate b_z = mean(ω_z) − ω_ie sin φ over a standstill before the start (spec §2.8).
    pub bias_from_standstill: bool,
    /// Standstill needed for that estimate, s.
    pub min_standstill_s: f64,
    /// Initial 1-sigmas: velocity, a_od, gyro bias (when not learned), odometer scale, gyro
    /// scale.
    pub velocity_sigma_mps: f64,
    pub a_od_sigma_mps2: f64,
    pub gyro_bias_sigma_rps: f64,
    pub odo_scale_sigma: f64,
    pub gyro_scale_sigma: f64,
    /// Without GNSS course or heading, a magnetic azimuth may start the filter only after the
    /// car has been moving this long, s. A single compass reading can be tens of degrees off
    /// near a passing truck or steel structure, and the GNSS course usually arrives within a
    /// few seconds of moving off; starting on a bad heading makes the gate refuse GNSS.
    pub mag_fallback_after_s: f64,
    /// 1-sigma floor of an initial magnetic azimuth, degrees.
    pub mag_azimuth_sigma_deg: f64,
}

impl Default for InitConfig {
    fn default() -> Self {
        InitConfig {
            min_speed_mps: 2.0,
            max_fix_age_s: 1.0,
            azimuth_sigma_deg: 3.0,
            bias_from_standstill: true,
            min_standstill_s: 1.0,
            velocity_sigma_mps: 0.2,
            a_od_sigma_mps2: 0.1,
            gyro_bias_sigma_rps: 0.5f64.to_radians(),
            odo_scale_sigma: 0.02,
            gyro_scale_sigma: 0.02,
            mag_fallback_after_s: 10.0,
            mag_azimuth_sigma_deg: 10.0,
        }
    }
}

/// Stop handling (spec §8 #14).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StopConfig {
    /// Zero-velocity update when v_od = 0 for longer than `after_s`.
    pub zupt: bool,
    /// Zero-angular-rate update of b_z at stops.
    pub zaru: bool,
    pub after_s: f64,
    /// |v_od| below this counts as stopped, m/s.
    pub speed_threshold_mps: f64,
    pub zupt_sigma_mps: f64,
    /// Floor on the ZARU σ (quantized gyros average to a biased value), rad/s.
    pub zaru_min_sigma_rps: f64,
    /// Update interval while stopped, s.
    pub interval_s: f64,
}

impl Default for StopConfig {
    fn default() -> Self {
        StopConfig {
            zupt: true,
            zaru: true,
            after_s: 1.0,
            speed_threshold_mps: 0.01,
            zupt_sigma_mps: 0.02,
            zaru_min_sigma_rps: 0.02f64.to_radians(),
            interval_s: 1.0,
        }
    }
}

/// What the vehicle profile says about its sensors, and whether the navigator may correct it
/// (see [`super::selfcal`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// The longitudinal accelerometer measures specific force (gravity included). Set from the
    /// profile's `accel_lon.gravity`.
    pub accel_lon_gravity: bool,
    /// Test the yaw-rate and lateral-acceleration signs and the gravity declaration against GNSS
    /// and correct them in memory when they are wrong.
    pub self_calibrate: bool,
    /// A speed or acceleration stream silent for longer than this is stale and no longer held, s.
    pub input_timeout_s: f64,
    /// Speed uncertainty while the odometer is stale and no fresh GNSS speed replaces it, m/s.
    pub stale_speed_sigma_mps: f64,
    /// After a convention correction, re-run the events of the first this many seconds with
    /// the corrected convention (0 = correct in place only), s.
    pub rerun_window_s: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            accel_lon_gravity: true,
            self_calibrate: true,
            input_timeout_s: 0.5,
            stale_speed_sigma_mps: 2.0,
            rerun_window_s: 120.0,
        }
    }
}

/// Navigator configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NavConfig {
    pub system: SystemKind,
    pub model: ErrorModel,
    /// Solution rate on the event time base (epochs at multiples of 1/rate), Hz.
    pub output_rate_hz: f64,
    pub riss: RissConfig,
    pub noise: ProcessNoise,
    /// Filter settings: the covariance propagation interval (`[ekf] covariance_interval_s`).
    pub ekf: EkfConfig,
    pub odometer: OdometerSource,
    /// Time constant of the a_od / f_x / f_y low-pass, s.
    pub attitude_smoothing_s: f64,
    pub gnss: GnssConfig,
    /// GNSS consistency tests and re-anchoring ([`super::gnss_guard`]).
    pub guard: GuardConfig,
    /// Rejection episodes and suspect dead reckoning ([`super::integrity`]).
    pub integrity: IntegrityConfig,
    pub init: InitConfig,
    pub stops: StopConfig,
    pub mag: MagConfig,
    pub yaw_rate: YawRateConfig,
    pub grade: GradeConfig,
    pub sensors: SensorConfig,
    /// Gate probability for magnetic-azimuth updates.
    pub mag_gate_prob: f64,
    /// Feed the δa_od estimate back into Eq. 2.5 as an a_od bias (spec §3.7). \[D\] `None` = only
    /// in the extended model, whose F couples δa_od through the pitch it actually affects; in
    /// the thesis model F integrates δa_od into velocity, so feeding it into pitch makes the
    /// closed loop inconsistent (measured: pitch runs into its clamp on urban drives).
    pub a_od_bias_feedback: Option<bool>,
    /// Gate probability for generic (radar) position updates.
    pub position_gate_prob: f64,
    /// Length of the mechanized-state history for delayed measurements, s (magnetic azimuths
    /// refer up to ~1.7 s back: DCT latency plus the 1 Hz averaging interval).
    pub history_s: f64,
    /// Yaw-rate gaps longer than this are counted (they are still integrated with held inputs)
    /// and leave a hole in the output: no solutions are emitted for epochs inside them.
    pub max_imu_gap_s: f64,
    /// The mode reads `gnss` while the last accepted GNSS update is younger than this, s.
    pub gnss_mode_timeout_s: f64,
    /// An event time jumping backwards or forwards by more than this restarts the navigator
    /// (keeping the learned sensor errors), s.
    pub time_jump_s: f64,
    /// The FOS error model of the decentralized pipeline (`--system fos`, spec §6.5).
    pub fos: crate::nav::fusion::FosConfig,
    /// Radar aiding of the radar systems (spec §5, [`crate::nav::radar`]); the mounting
    /// geometry comes from the vehicle profile.
    pub radar: crate::nav::radar::RadarConfig,
}

impl Default for NavConfig {
    fn default() -> Self {
        NavConfig {
            system: SystemKind::RissGnss,
            model: ErrorModel::Extended,
            output_rate_hz: 10.0,
            riss: RissConfig::default(),
            noise: ProcessNoise::default(),
            ekf: EkfConfig::default(),
            odometer: OdometerSource::Auto,
            attitude_smoothing_s: 0.5,
            gnss: GnssConfig::default(),
            guard: GuardConfig::default(),
            integrity: IntegrityConfig::default(),
            init: InitConfig::default(),
            stops: StopConfig::default(),
            mag: MagConfig::default(),
            yaw_rate: YawRateConfig::default(),
            grade: GradeConfig::default(),
            sensors: SensorConfig::default(),
            mag_gate_prob: 0.999,
            a_od_bias_feedback: None,
            position_gate_prob: 0.999,
            history_s: 3.0,
            max_imu_gap_s: 0.25,
            gnss_mode_timeout_s: 2.5,
            time_jump_s: 30.0,
            fos: Default::default(),
            radar: Default::default(),
        }
    }
}

impl NavConfig {
    /// The thesis as written: 9 states, no noise on δA/δv, no ZUPT/ZARU, velocity-free δA
    /// coupling; roll sign kept at the \[T-fix\] (the printed sign is wrong for this frame).
    pub fn thesis_literal(system: SystemKind) -> Self {
        let mut c = NavConfig {
            system,
            model: ErrorModel::Thesis9,
            ..NavConfig::default()
        };
        c.noise.gyro_arw_rad_per_sqrt_s = 0.0;
        c.noise.velocity_noise_mps_per_sqrt_s = 0.0;
        c.noise.gyro_gm_sigma_rps = 0.02f64.to_radians();
        c.stops.zupt = false;
        c.stops.zaru = false;
        c.sensors.self_calibrate = false;
        c.yaw_rate.detect_quantization = false;
        c.gnss.latency_s = 0.0;
        c.gnss.estimate_time_offset = false;
        c.riss.roll_compensation = RollCompensation::Add;
        c
    }

    /// Whether the configured system uses magnetic-azimuth updates.
    pub fn uses_mag(&self) -> bool {
        matches!(
            self.system,
            SystemKind::MagRissGnss | SystemKind::MagRadRissGnss | SystemKind::FosRadRissGnss
        )
    }

    /// Whether the configured system uses radar aiding.
    pub fn uses_radar(&self) -> bool {
        matches!(
            self.system,
            SystemKind::RadRissGnss | SystemKind::MagRadRissGnss
        )
    }

    /// Parse from TOML text (every field optional), then [`NavConfig::validate`].
    /// A navigator configuration table whose `system` may be `"auto"` (or absent): the
    /// configuration with the default system, and the system it names, if it names one.
    pub fn from_table_with_system_choice(
        mut t: toml::Table,
    ) -> Result<(Self, Option<SystemKind>), NavConfigError> {
        let system = match t.remove("system") {
            None => None,
            Some(toml::Value::String(s)) if s == "auto" => None,
            Some(toml::Value::String(s)) => Some(SystemKind::parse(&s).ok_or_else(|| {
                NavConfigError::Parse(format!(
                    "unknown system '{s}' (auto | riss-gnss | mag-riss-gnss | rad-riss-gnss | mag-rad-riss-gnss | fos)"
                ))
            })?),
            Some(v) => {
                return Err(NavConfigError::Parse(format!(
                    "system must be a string, not {v}"
                )))
            }
        };
        let c: NavConfig = toml::Value::Table(t)
            .try_into()
            .map_err(|e: toml::de::Error| NavConfigError::Parse(e.to_string()))?;
        Ok((c, system))
    }

    pub fn from_toml(s: &str) -> Result<Self, NavConfigError> {
        let c: NavConfig = toml::from_str(s).map_err(|e| NavConfigError::Parse(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Reject values the filter cannot run with (non-finite, non-positive rates and time
    /// constants, probabilities outside (0, 1]).
    pub fn validate(&self) -> Result<(), NavConfigError> {
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(NavConfigError::Invalid(name, v))
            }
        };
        let nonneg = |name: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(NavConfigError::Invalid(name, v))
            }
        };
        let prob = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 && v <= 1.0 {
                Ok(())
            } else {
                Err(NavConfigError::Invalid(name, v))
            }
        };
        if let Some(why) = self.system.unavailable() {
            return Err(NavConfigError::Unavailable(self.system.as_str(), why));
        }
        if self.uses_radar() {
            crate::nav::radar::new_aiding(&self.radar)
                .map_err(|e| NavConfigError::Radar(e.to_string()))?;
        }
        pos("output_rate_hz", self.output_rate_hz)?;
        nonneg("attitude_smoothing_s", self.attitude_smoothing_s)?;
        // Beyond a second the first-order Φ = I + FΔT would be a poor transition (ekf.rs).
        let cov_dt = self.ekf.interval_s(self.model);
        if !(cov_dt.is_finite() && (0.0..=1.0).contains(&cov_dt)) {
            return Err(NavConfigError::Invalid("ekf.covariance_interval_s", cov_dt));
        }
        pos("noise.gyro_gm_tau_s", self.noise.gyro_gm_tau_s)?;
        pos("noise.aod_gm_tau_s", self.noise.aod_gm_tau_s)?;
        pos("noise.mag_gm_tau_s", self.noise.mag_gm_tau_s)?;
        nonneg("noise.mag_gm_sigma_rad", self.noise.mag_gm_sigma_rad)?;
        nonneg(
            "noise.gyro_arw_rad_per_sqrt_s",
            self.noise.gyro_arw_rad_per_sqrt_s,
        )?;
        nonneg("noise.gyro_gm_sigma_rps", self.noise.gyro_gm_sigma_rps)?;
        nonneg("noise.aod_gm_sigma_mps2", self.noise.aod_gm_sigma_mps2)?;
        nonneg(
            "noise.velocity_noise_mps_per_sqrt_s",
            self.noise.velocity_noise_mps_per_sqrt_s,
        )?;
        nonneg(
            "noise.odo_scale_rw_per_sqrt_s",
            self.noise.odo_scale_rw_per_sqrt_s,
        )?;
        nonneg(
            "noise.position_noise_m_per_sqrt_s",
            self.noise.position_noise_m_per_sqrt_s,
        )?;
        pos("gnss.uere_m", self.gnss.uere_m)?;
        pos("gnss.default_hdop", self.gnss.default_hdop)?;
        pos("gnss.min_sigma_m", self.gnss.min_sigma_m)?;
        pos("gnss.velocity_sigma_mps", self.gnss.velocity_sigma_mps)?;
        pos("gnss.time_offset_sigma_s", self.gnss.time_offset_sigma_s)?;
        pos("gnss.max_time_offset_s", self.gnss.max_time_offset_s)?;
        if !(self.gnss.time_offset_s.is_finite()
            && self.gnss.time_offset_s.abs() <= self.gnss.max_time_offset_s)
        {
            return Err(NavConfigError::Invalid(
                "gnss.time_offset_s",
                self.gnss.time_offset_s,
            ));
        }

        prob("gnss.gate_prob", self.gnss.gate_prob)?;
        prob("mag_gate_prob", self.mag_gate_prob)?;
        prob("position_gate_prob", self.position_gate_prob)?;
        pos("history_s", self.history_s)?;
        pos("time_jump_s", self.time_jump_s)?;
        self.fos.validate()?;
        self.guard
            .validate()
            .map_err(|(n, v)| NavConfigError::Invalid(n, v))?;
        self.integrity
            .validate()
            .map_err(|(n, v)| NavConfigError::Invalid(n, v))?;
        pos("init.azimuth_sigma_deg", self.init.azimuth_sigma_deg)?;
        pos("init.gyro_bias_sigma_rps", self.init.gyro_bias_sigma_rps)?;
        pos("init.odo_scale_sigma", self.init.odo_scale_sigma)?;
        pos("init.gyro_scale_sigma", self.init.gyro_scale_sigma)?;
        nonneg(
            "noise.gyro_scale_rw_per_sqrt_s",
            self.noise.gyro_scale_rw_per_sqrt_s,
        )?;
        pos("stops.zupt_sigma_mps", self.stops.zupt_sigma_mps)?;
        pos("sensors.input_timeout_s", self.sensors.input_timeout_s)?;
        pos(
            "sensors.stale_speed_sigma_mps",
            self.sensors.stale_speed_sigma_mps,
        )?;
        nonneg("sensors.rerun_window_s", self.sensors.rerun_window_s)?;
        pos("grade.tau_s", self.grade.tau_s)?;
        pos("grade.hold_tau_s", self.grade.hold_tau_s)?;
        nonneg(
            "yaw_rate.quantization_correlation_s",
            self.yaw_rate.quantization_correlation_s,
        )?;
        if let Some(q) = self.yaw_rate.quantization_rps {
            pos("yaw_rate.quantization_rps", q)?;
        }
        pos("stops.zaru_min_sigma_rps", self.stops.zaru_min_sigma_rps)?;
        self.validate_rest()
    }

    /// The settings the first version of [`Self::validate`] did not reach (issue 11 item 5):
    /// every remaining number, and upper bounds where a huge value would make the navigator
    /// allocate without limit (history length, solution rate, FOS window).
    fn validate_rest(&self) -> Result<(), NavConfigError> {
        let within = |name: &'static str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(NavConfigError::Invalid(name, v))
            }
        };
        let pos = |name: &'static str, v: f64| within(name, v, f64::MIN_POSITIVE, f64::MAX);
        let nonneg = |name: &'static str, v: f64| within(name, v, 0.0, f64::MAX);
        let half_pi = std::f64::consts::FRAC_PI_2;
        within("output_rate_hz", self.output_rate_hz, 0.0, 100.0)?;
        within("history_s", self.history_s, 0.0, 60.0)?;
        within("riss.max_tilt_rad", self.riss.max_tilt_rad, 1e-3, half_pi)?;
        within(
            "grade.max_pitch_rad",
            self.grade.max_pitch_rad,
            0.0,
            half_pi,
        )?;
        let g = &self.gnss;
        pos("gnss.dgps_factor", g.dgps_factor)?;
        pos("gnss.rtk_fixed_sigma_m", g.rtk_fixed_sigma_m)?;
        pos("gnss.rtk_float_sigma_m", g.rtk_float_sigma_m)?;
        pos("gnss.vertical_factor", g.vertical_factor)?;
        nonneg("gnss.min_course_speed_mps", g.min_course_speed_mps)?;
        nonneg("gnss.standstill_speed_mps", g.standstill_speed_mps)?;
        pos("gnss.max_hdop", g.max_hdop)?;
        pos("gnss.max_clock_skew_s", g.max_clock_skew_s)?;
        within("gnss.latency_s", g.latency_s, 0.0, 5.0)?;
        for a in g.antenna_m {
            within("gnss.antenna_m", a, -10.0, 10.0)?;
        }
        let i = &self.init;
        nonneg("init.min_speed_mps", i.min_speed_mps)?;
        pos("init.max_fix_age_s", i.max_fix_age_s)?;
        pos("init.velocity_sigma_mps", i.velocity_sigma_mps)?;
        pos("init.a_od_sigma_mps2", i.a_od_sigma_mps2)?;
        nonneg("init.min_standstill_s", i.min_standstill_s)?;
        nonneg("init.mag_fallback_after_s", i.mag_fallback_after_s)?;
        pos("init.mag_azimuth_sigma_deg", i.mag_azimuth_sigma_deg)?;
        nonneg("stops.after_s", self.stops.after_s)?;
        nonneg("stops.speed_threshold_mps", self.stops.speed_threshold_mps)?;
        pos("stops.interval_s", self.stops.interval_s)?;
        pos("max_imu_gap_s", self.max_imu_gap_s)?;
        pos("gnss_mode_timeout_s", self.gnss_mode_timeout_s)?;
        within(
            "mag.cal_min_coverage_deg",
            self.mag.cal_min_coverage_deg,
            90.0,
            360.0,
        )?;
        if let Some(y) = self.mag.decimal_year_override {
            within("mag.decimal_year_override", y, 1900.0, 2100.0)?;
        }
        self.mag
            .validate()
            .map_err(|e| NavConfigError::Other(format!("[mag]: {e}")))?;
        let f = &self.fos;
        // The training window is held in memory: bound its sample count.
        within(
            "fos.window_s × fos.rate_hz",
            f.window_s * f.rate_hz,
            4.0,
            1e5,
        )?;
        within("fos.max_terms", f.max_terms as f64, 1.0, 64.0)?;
        within("fos.max_order", f.max_order as f64, 1.0, 4.0)?;
        nonneg("fos.noise_factor", f.noise_factor)?;
        nonneg("fos.mse_ratio_threshold", f.mse_ratio_threshold)?;
        for &(l, k) in &f.delay_models {
            within(
                "fos.delay_models (largest delay)",
                l.max(k) as f64,
                0.0,
                60.0,
            )?;
        }
        Ok(())
    }
}

/// A navigator configuration that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NavConfigError {
    #[error("navigator config: {0}")]
    Parse(String),
    #[error("navigator config: {0} = {1} is out of range")]
    Invalid(&'static str, f64),
    #[error("system {0}: {1}")]
    Unavailable(&'static str, &'static str),
    #[error("{0}")]
    Radar(String),
    #[error("navigator config: {0}")]
    Other(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `canav.toml` promises that unknown keys are errors; a typo must not fall back to a default.
    #[test]
    fn unknown_keys_nan_and_negative_values_are_refused() {
        let e = NavConfig::from_toml("time_jump_sec = 5.0\n").unwrap_err();
        assert!(
            e.to_string().contains("unknown field `time_jump_sec`"),
            "{e}"
        );
        let e = NavConfig::from_toml("[gnss]\nuere = 3.0\n").unwrap_err();
        assert!(e.to_string().contains("unknown field `uere`"), "{e}");
        let e = NavConfig::from_toml("time_jump_s = -1.0\n").unwrap_err();
        assert_eq!(e, NavConfigError::Invalid("time_jump_s", -1.0));
        let e = NavConfig::from_toml("[gnss]\nuere_m = nan\n").unwrap_err();
        assert!(e.to_string().contains("gnss.uere_m = NaN"), "{e}");
        let c = NavConfig::from_toml("system = \"rad-riss-gnss\"\n").expect("radar system");
        assert!(c.uses_radar());
        let c = NavConfig::from_toml("system = \"rad-riss-gnss\"\n[radar]\nmethod = \"thesis\"\n")
            .expect("the thesis method");
        assert_eq!(c.radar.method, crate::nav::radar::RadarMethod::Thesis);
        assert!(NavConfig::from_toml("[radar]\nmethod = \"lidar\"\n").is_err());
        let e =
            NavConfig::from_toml("system = \"rad-riss-gnss\"\n[radar]\nrel_speed_scale = 3.0\n")
                .unwrap_err();
        assert!(e.to_string().contains("rel_speed_scale"), "{e}");
    }

    /// Every number of the configuration is range-checked (issue 11 item 5), not only the
    /// first batch: each of these used to be accepted.
    #[test]
    fn the_remaining_settings_are_range_checked() {
        for (toml, field) in [
            ("history_s = 1e9", "history_s"),
            ("output_rate_hz = 1e6", "output_rate_hz"),
            ("max_imu_gap_s = -1.0", "max_imu_gap_s"),
            ("gnss_mode_timeout_s = nan", "gnss_mode_timeout_s"),
            ("[gnss]\nmax_hdop = -2.0", "gnss.max_hdop"),
            ("[gnss]\nlatency_s = -0.1", "gnss.latency_s"),
            ("[guard]\nreanchor_min_s = 10.0", "guard.reanchor_min_s"),
            ("[gnss]\nrtk_fixed_sigma_m = inf", "gnss.rtk_fixed_sigma_m"),
            ("[init]\nmax_fix_age_s = -1.0", "init.max_fix_age_s"),
            ("[init]\nmin_speed_mps = nan", "init.min_speed_mps"),
            ("[stops]\ninterval_s = 0.0", "stops.interval_s"),
            ("[riss]\nmax_tilt_rad = 7.0", "riss.max_tilt_rad"),
            ("[grade]\nmax_pitch_rad = -0.1", "grade.max_pitch_rad"),
            (
                "[mag]\ncal_min_coverage_deg = 10.0",
                "mag.cal_min_coverage_deg",
            ),
            ("[fos]\nwindow_s = 1e9", "fos.window_s × fos.rate_hz"),
            ("[fos]\nmax_terms = 100000", "fos.max_terms"),
        ] {
            match NavConfig::from_toml(toml) {
                Err(NavConfigError::Invalid(f, _)) => assert_eq!(f, field, "{toml}"),
                other => panic!("{toml}: {other:?}"),
            }
        }
        let e = NavConfig::from_toml("[mag]\ndct_window = 3\n").unwrap_err();
        assert!(e.to_string().contains("dct_window"), "{e}");
        for toml in [
            "[sensors]\ninput_timeout = 1.0",
            "[yaw_rate]\nquantization = 0.01",
            "[grade]\ntau = 1.0",
            "[fos]\nwindow = 30.0",
        ] {
            let e = NavConfig::from_toml(toml).unwrap_err();
            assert!(e.to_string().contains("unknown field"), "{toml}: {e}");
        }
    }

    #[test]
    fn partial_toml_fills_defaults() {
        let c = NavConfig::from_toml(
            "system = \"mag-riss-gnss\"\nmodel = \"thesis9\"\n[gnss]\nuere_m = 3.0\n",
        )
        .expect("parse");
        assert_eq!(c.system, SystemKind::MagRissGnss);
        assert_eq!(c.model, ErrorModel::Thesis9);
        assert_eq!(c.gnss.uere_m, 3.0);
        assert_eq!(c.gnss.max_hdop, GnssConfig::default().max_hdop);
        assert_eq!(c.output_rate_hz, 10.0);
        assert!(NavConfig::from_toml("model = \"nine\"").is_err());
        assert!(matches!(
            NavConfig::from_toml("output_rate_hz = -1.0"),
            Err(NavConfigError::Invalid("output_rate_hz", _))
        ));
        assert!(NavConfig::from_toml("[gnss]\ngate_prob = 1.5").is_err());
        assert!(NavConfig::default().validate().is_ok());
        assert!(NavConfig::thesis_literal(SystemKind::RissGnss)
            .validate()
            .is_ok());
    }

    /// The covariance interval: unset, each model's own (`EkfConfig::interval_s`); set, the
    /// value for either model, 0 included; outside 0..=1 s refused.
    #[test]
    fn covariance_interval_defaults_per_model() {
        let interval = |toml: &str| {
            let c = NavConfig::from_toml(toml).expect("parse");
            c.ekf.interval_s(c.model)
        };
        assert_eq!(interval(""), 0.05);
        assert_eq!(interval("model = \"thesis9\""), 0.0);
        assert_eq!(interval("[ekf]\ncovariance_interval_s = 0.0"), 0.0);
        assert_eq!(
            interval("model = \"thesis9\"\n[ekf]\ncovariance_interval_s = 0.1"),
            0.1
        );
        assert_eq!(
            NavConfig::thesis_literal(SystemKind::RissGnss)
                .ekf
                .interval_s(ErrorModel::Thesis9),
            0.0
        );
        for bad in ["-0.01", "1.5", "nan"] {
            assert!(
                matches!(
                    NavConfig::from_toml(&format!("[ekf]\ncovariance_interval_s = {bad}")),
                    Err(NavConfigError::Invalid("ekf.covariance_interval_s", _))
                ),
                "{bad} accepted"
            );
        }
    }
}
