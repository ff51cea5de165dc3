//! The online magnetometer processor: runs one raw sample at a time through de-noising,
//! calibration learning, normalisation, tilt compensation, declination, gating and decimation, and
//! owns the statistics. Also turns a CAN compass-heading signal into the same measurements.
//!
//! Gates (spec §4.4 \[D\]; the innovation gate against the filter azimuth is the navigator's, which
//! uses our σ):
//! - field norm: the normalised levelled horizontal norm must lie in `norm_gate` ([0.8, 1.2]);
//! - turn rate: |ω_z| ≤ `max_yaw_rate_dps`;
//! - rapid field change: over a ~0.4 s baseline of de-noised samples, the magnetic heading must
//!   turn as the gyro says (`|ΔA_m + ω_z·Δt|/Δt ≤ max_heading_rate_mismatch_dps`) and the norm may
//!   not change faster than `max_norm_rate_per_s`; a violation also blocks the next
//!   `disturbance_holdoff_s` (passing trucks, steel bridges: thesis.txt L2340-2364).
//!
//! - wideband noise: the robust noise sigma of the sample's DCT window (zeroed band), in units of
//!   H, must stay ≤ `max_noise_norm` (electrical interference, vibration).
//!
//! Per-sample σ = (σ₀ ⊕ fit_rms ⊕ noise)·(1 + 2c_n² + c_ω² + c_f²) ⊕ σ_D, with c_n, c_ω, c_f ∈
//! [0, 1] the closeness of the norm, yaw-rate and field-rate tests to their limits (samples that
//! barely pass weigh less), fit_rms the calibration's radial residual and noise the window's
//! wideband noise (both in units of H, i.e. radians of heading to first order).

use std::collections::VecDeque;

use serde::Serialize;

use super::azimuth::{level, magnetic_heading, wrap_2pi, wrap_pi};
use super::calibration::{
    AxisCheck, CalibrationLearner, LearnOutcome, LearnSample, LearnSpec, MagCalibration,
};
use super::config::MagConfig;
use super::dct::{Denoised, LowPassSpec, SlidingDct};
use super::decimate::Decimator;
use super::declination::{CachedField, DeclinationCache};
use super::MagError;

/// Per-sample context from the navigator (RISS attitude and position at the sample's time).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MagContext {
    pub pitch_rad: f64,
    pub roll_rad: f64,
    pub lat_rad: f64,
    pub lon_rad: f64,
    /// Height above the WGS84 ellipsoid, m.
    pub height_m: f64,
    /// Date for the WMM, see [`super::decimal_year_from_unix`].
    pub decimal_year: f64,
    /// Vertical gyro, rad/s, positive counter-clockwise.
    pub yaw_rate_rps: f64,
    /// The filter's true azimuth while it is trustworthy — GNSS good and the vehicle moving, so that
    /// the azimuth is observed — for online calibration and the axis check; `None` otherwise. Its
    /// errors only move samples between 10° heading bins (and enter the axis check's offset), so
    /// a degree or two is harmless.
    pub reference_azimuth_rad: Option<f64>,
}

/// One azimuth measurement for the EKF.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MagAzimuth {
    /// Time the azimuth refers to: the mean time of the averaged samples, i.e. in the past by the
    /// DCT latency (≤ 0.7 s at the defaults) plus up to one update interval.
    pub t: f64,
    /// True azimuth (declination applied), clockwise from north, [0, 2π).
    pub azimuth_rad: f64,
    /// 1-sigma, radians.
    pub sigma_rad: f64,
}

/// Counters and the learning state, for logs and metrics.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct MagStats {
    /// Raw magnetometer samples pushed.
    pub samples: u64,
    /// Compass-heading samples pushed.
    pub compass_samples: u64,
    /// Samples that left the de-noiser.
    pub denoised: u64,
    pub rejected_nan: u64,
    /// Timestamps not increasing.
    pub rejected_time_order: u64,
    pub rejected_not_calibrated: u64,
    pub rejected_norm_gate: u64,
    pub rejected_turn_rate: u64,
    pub rejected_field_rate: u64,
    /// The DCT window's wideband noise exceeded `max_noise_norm`.
    pub rejected_noise: u64,
    /// No WMM value (bad position or date outside the model with clamping off).
    pub rejected_no_declination: u64,
    /// Learned calibration suppressed because of an axis-check failure.
    pub rejected_axis_mismatch: u64,
    /// Intervals closed with too few accepted samples.
    pub intervals_dropped: u64,
    /// DCT window restarts after time gaps.
    pub window_resets: u64,
    /// Azimuth measurements emitted (magnetometer and compass).
    pub emitted: u64,
    /// Samples accepted into the current learning set.
    pub learn_samples: u64,
    /// Heading coverage of the current learning set, degrees.
    pub learn_coverage_deg: f64,
    pub calibrations_learned: u64,
    pub calibrations_rejected_fit: u64,
    pub calibrations_rejected_axis: u64,
    /// The latest axis check (any learning set); not `consistent` means the mounting is wrong.
    pub axis_check: Option<AxisCheck>,
    /// Samples whose declination came from a clamped WMM date.
    pub declination_clamped: u64,
    /// Loaded calibrations refused as unusable.
    pub calibrations_refused: u64,
}

#[derive(Debug, Clone, Copy)]
struct History {
    t: f64,
    heading: f64,
    norm: f64,
    yaw_rate: f64,
}

/// Baseline of the field-rate gate, s.
const RATE_BASELINE_S: f64 = 0.4;

/// The magnetometer processor. Feed it time-ordered samples; it returns at most one measurement per
/// call (more, if any, wait in a queue drained by later calls or [`MagProcessor::pop_pending`]).
#[derive(Debug, Clone)]
pub struct MagProcessor {
    cfg: MagConfig,
    dct: SlidingDct<MagContext>,
    learner: CalibrationLearner,
    calibration: Option<MagCalibration>,
    declination: DeclinationCache,
    mag_decimator: Decimator,
    compass_decimator: Decimator,
    last_raw_t: Option<f64>,
    last_compass_t: Option<f64>,
    dt_ema_s: Option<f64>,
    history: VecDeque<History>,
    holdoff_until: f64,
    pending: VecDeque<MagAzimuth>,
    scratch: Vec<Denoised<MagContext>>,
    stats: MagStats,
}

impl MagProcessor {
    /// Build a processor. Out-of-range values are clamped into their valid ranges (see
    /// [`MagConfig::validate`] to report them instead).
    pub fn new(cfg: MagConfig) -> Self {
        let cfg = cfg.clamped();
        let spec = LowPassSpec {
            cutoff_hz: cfg.cutoff_hz,
            shrink_from_hz: cfg.shrink_from_hz,
            shrink_k: cfg.shrink_k,
        };
        let learn = LearnSpec {
            bins: cfg.cal_bins,
            min_samples_per_bin: cfg.cal_min_samples_per_bin,
            min_coverage_deg: cfg.cal_min_coverage_deg,
            max_samples_per_bin: cfg.cal_max_samples_per_bin,
            max_tilt_rad: cfg.cal_max_tilt_deg.to_radians(),
            max_bin_age_s: cfg.cal_max_bin_age_s,
            method: cfg.cal_method,
            max_fit_rms: cfg.cal_max_fit_rms,
            max_axis_ratio: cfg.cal_max_axis_ratio,
            learn_heading_offset: cfg.cal_learn_heading_offset,
        };
        MagProcessor {
            dct: SlidingDct::new(cfg.dct_window, cfg.dct_hop, spec),
            learner: CalibrationLearner::new(learn),
            calibration: None,
            declination: DeclinationCache::new(cfg.clamp_wmm_date),
            mag_decimator: Decimator::new(cfg.update_rate_hz),
            compass_decimator: Decimator::new(cfg.update_rate_hz),
            last_raw_t: None,
            last_compass_t: None,
            dt_ema_s: None,
            history: VecDeque::new(),
            holdoff_until: f64::NEG_INFINITY,
            pending: VecDeque::new(),
            scratch: Vec::new(),
            stats: MagStats::default(),
            cfg,
        }
    }

    pub fn config(&self) -> &MagConfig {
        &self.cfg
    }

    /// Worst-case de-noising delay in samples (output `t` already accounts for it).
    pub fn latency_samples(&self) -> usize {
        self.dct.latency_samples()
    }

    /// Feed one raw sample (body frame x right, y forward, z up, any consistent unit).
    pub fn push_raw(&mut self, t: f64, xyz: [f64; 3], ctx: &MagContext) -> Option<MagAzimuth> {
        self.stats.samples += 1;
        let finite = t.is_finite()
            && xyz.iter().all(|v| v.is_finite())
            && ctx.pitch_rad.is_finite()
            && ctx.roll_rad.is_finite()
            && ctx.yaw_rate_rps.is_finite();
        if !finite {
            self.stats.rejected_nan += 1;
            return self.pending.pop_front();
        }
        if let Some(last) = self.last_raw_t {
            let dt = t - last;
            if dt <= 0.0 {
                self.stats.rejected_time_order += 1;
                return self.pending.pop_front();
            }
            if dt > self.cfg.max_gap_s {
                self.dct.reset();
                self.history.clear();
                self.stats.window_resets += 1;
            } else {
                self.dt_ema_s = Some(match self.dt_ema_s {
                    Some(e) => e + 0.02 * (dt - e),
                    None => dt,
                });
            }
        }
        self.last_raw_t = Some(t);
        let h = self.cfg.mounting.apply(xyz);
        let mut out = std::mem::take(&mut self.scratch);
        self.dct.push(t, h, *ctx, &mut out);
        for d in out.drain(..) {
            self.process_denoised(&d);
        }
        self.scratch = out;
        self.pending.pop_front()
    }

    /// Feed one CAN compass heading (radians clockwise from magnetic north, or true north when
    /// `is_true`). No de-noising or calibration: the compass module did that; declination, wrap,
    /// the turn-rate gate and the same decimation apply.
    pub fn push_compass(
        &mut self,
        t: f64,
        heading_rad: f64,
        is_true: bool,
        ctx: &MagContext,
    ) -> Option<MagAzimuth> {
        self.stats.compass_samples += 1;
        if !t.is_finite() || !heading_rad.is_finite() || !ctx.yaw_rate_rps.is_finite() {
            self.stats.rejected_nan += 1;
            return self.pending.pop_front();
        }
        if self.last_compass_t.is_some_and(|last| t <= last) {
            self.stats.rejected_time_order += 1;
            return self.pending.pop_front();
        }
        self.last_compass_t = Some(t);
        if self.compass_decimator.due(t) {
            self.flush_compass();
        }
        if ctx.yaw_rate_rps.abs() > self.cfg.max_yaw_rate_dps.to_radians() {
            self.stats.rejected_turn_rate += 1;
            return self.pending.pop_front();
        }
        let (d, sigma_d) = if is_true {
            (0.0, 0.0)
        } else {
            match self.field(ctx) {
                Ok(f) => (f.field.declination_rad, f.field.sigma_declination_rad),
                Err(_) => {
                    self.stats.rejected_no_declination += 1;
                    return self.pending.pop_front();
                }
            }
        };
        let sigma = self.cfg.compass_sigma_deg.to_radians().hypot(sigma_d);
        self.compass_decimator
            .add(t, wrap_2pi(heading_rad + d), sigma, ctx.yaw_rate_rps);
        self.pending.pop_front()
    }

    /// Take a queued measurement without pushing a sample.
    pub fn pop_pending(&mut self) -> Option<MagAzimuth> {
        self.pending.pop_front()
    }

    /// Close the open intervals (end of a log) and queue what they yield.
    pub fn flush(&mut self) {
        self.flush_mag();
        self.flush_compass();
    }

    pub fn calibration(&self) -> Option<&MagCalibration> {
        self.calibration.as_ref()
    }

    /// Install a calibration (from a file or a previous run). An unusable one (non-finite or
    /// non-positive scales) is refused and counted in `calibrations_refused`.
    pub fn set_calibration(&mut self, cal: MagCalibration) {
        if self.try_set_calibration(cal).is_err() {
            self.stats.calibrations_refused += 1;
        }
    }

    /// Like [`Self::set_calibration`], with the refusal as an error.
    pub fn try_set_calibration(&mut self, cal: MagCalibration) -> Result<(), MagError> {
        if !cal.is_usable() {
            return Err(MagError::InvalidInput("calibration scales"));
        }
        self.calibration = Some(cal);
        self.history.clear();
        Ok(())
    }

    pub fn stats(&self) -> &MagStats {
        &self.stats
    }

    fn field(&mut self, ctx: &MagContext) -> Result<CachedField, MagError> {
        let year = self.cfg.decimal_year_override.unwrap_or(ctx.decimal_year);
        let f = self
            .declination
            .get(ctx.lat_rad, ctx.lon_rad, ctx.height_m, year)?;
        if f.clamped_years > 0.0 {
            self.stats.declination_clamped += 1;
        }
        Ok(f)
    }

    fn min_interval_samples(&self) -> usize {
        let fs = self.dt_ema_s.map_or(0.0, |dt| 1.0 / dt);
        let expected = fs * self.mag_decimator.interval_s();
        ((self.cfg.min_interval_fill * expected).ceil() as usize).max(1)
    }

    fn flush_mag(&mut self) {
        if self.mag_decimator.is_empty() {
            return;
        }
        let min = self.min_interval_samples();
        match self.mag_decimator.flush(min) {
            Some(m) => {
                self.stats.emitted += 1;
                self.pending.push_back(m);
            }
            None => self.stats.intervals_dropped += 1,
        }
    }

    fn flush_compass(&mut self) {
        if let Some(m) = self.compass_decimator.flush(1) {
            self.stats.emitted += 1;
            self.pending.push_back(m);
        }
    }

    fn learn(&mut self, d: &Denoised<MagContext>, field: &Result<CachedField, MagError>) {
        let ctx = &d.payload;
        let (Some(reference), Ok(f)) = (ctx.reference_azimuth_rad, field) else {
            return;
        };
        let expected_u_z = (f.field.h_nt > 0.0).then(|| -f.field.z_nt / f.field.h_nt);
        let sample = LearnSample {
            t: d.t,
            h: d.xyz,
            pitch_rad: ctx.pitch_rad,
            roll_rad: ctx.roll_rad,
            reference_azimuth_rad: reference,
            declination_rad: f.field.declination_rad,
            expected_u_z,
        };
        if self.learner.add(&sample) {
            self.stats.learn_samples += 1;
        }
        if self.learner.is_complete() {
            let (outcome, cal) = self.learner.finish(d.t);
            self.stats.learn_samples = 0;
            if let Some(c) = &cal {
                self.stats.axis_check = c.axis_check;
            }
            match (outcome, cal) {
                (LearnOutcome::Accepted, Some(c)) => {
                    self.stats.calibrations_learned += 1;
                    self.calibration = Some(c);
                    self.history.clear();
                }
                (LearnOutcome::AxisMismatch(_), _) => self.stats.calibrations_rejected_axis += 1,
                _ => self.stats.calibrations_rejected_fit += 1,
            }
        }
        self.stats.learn_coverage_deg = self.learner.coverage_deg();
    }

    fn process_denoised(&mut self, d: &Denoised<MagContext>) {
        self.stats.denoised += 1;
        let ctx = d.payload;
        if self.mag_decimator.due(d.t) {
            self.flush_mag();
        }
        let field = self.field(&ctx);
        if self.cfg.learn_online {
            self.learn(d, &field);
        }
        let Some(cal) = &self.calibration else {
            // A learned calibration whose axis check failed is never activated; say so.
            if self.stats.calibrations_rejected_axis > 0 {
                self.stats.rejected_axis_mismatch += 1;
            } else {
                self.stats.rejected_not_calibrated += 1;
            }
            return;
        };
        let fit_rms = if cal.fit_rms.is_finite() {
            cal.fit_rms
        } else {
            0.0
        };
        // Wideband noise of this sample's DCT window in units of H (robust: a single spike does not
        // move the median of the zeroed band, a broadband interference does).
        let noise_norm = d.noise_sigma / (0.5 * (cal.half_range[0] + cal.half_range[1]));
        let u = cal.normalize(d.xyz);
        let (h_right, h_fwd) = level(u, ctx.pitch_rad, ctx.roll_rad);
        let norm = h_right.hypot(h_fwd);
        let heading = wrap_2pi(magnetic_heading(h_right, h_fwd) - cal.heading_offset_rad);

        // Field-rate test against the sample ≈ RATE_BASELINE_S earlier.
        while self
            .history
            .front()
            .is_some_and(|h| d.t - h.t > RATE_BASELINE_S)
        {
            self.history.pop_front();
        }
        let mut c_f = 0.0;
        if let Some(old) = self.history.front() {
            let dt = d.t - old.t;
            if dt >= 0.5 * RATE_BASELINE_S {
                let w_mean = 0.5 * (old.yaw_rate + ctx.yaw_rate_rps);
                let mismatch = (wrap_pi(heading - old.heading) + w_mean * dt).abs() / dt;
                let norm_rate = (norm - old.norm).abs() / dt;
                c_f = (mismatch / self.cfg.max_heading_rate_mismatch_dps.to_radians())
                    .max(norm_rate / self.cfg.max_norm_rate_per_s);
                if c_f > 1.0 {
                    self.holdoff_until = d.t + self.cfg.disturbance_holdoff_s;
                }
            }
        }
        self.history.push_back(History {
            t: d.t,
            heading,
            norm,
            yaw_rate: ctx.yaw_rate_rps,
        });

        let [lo, hi] = self.cfg.norm_gate;
        if !(norm >= lo && norm <= hi) {
            self.stats.rejected_norm_gate += 1;
            return;
        }
        let w_max = self.cfg.max_yaw_rate_dps.to_radians();
        if ctx.yaw_rate_rps.abs() > w_max {
            self.stats.rejected_turn_rate += 1;
            return;
        }
        if d.t < self.holdoff_until {
            self.stats.rejected_field_rate += 1;
            return;
        }
        let quiet = noise_norm <= self.cfg.max_noise_norm; // false for NaN
        if !quiet {
            self.stats.rejected_noise += 1;
            return;
        }
        let f = match field {
            Ok(f) => f.field,
            Err(_) => {
                self.stats.rejected_no_declination += 1;
                return;
            }
        };
        let c_n = if norm >= 1.0 {
            (norm - 1.0) / (hi - 1.0).max(1e-9)
        } else {
            (1.0 - norm) / (1.0 - lo).max(1e-9)
        };
        let c_w = ctx.yaw_rate_rps.abs() / w_max.max(1e-9);
        let inflation = 1.0 + 2.0 * c_n * c_n + c_w * c_w + c_f.min(1.0).powi(2);
        // The calibration's radial residual (normalised units) is, to first order, a heading
        // error in radians; it adds to the base σ.
        let sigma_base = self
            .cfg
            .sigma_deg
            .to_radians()
            .hypot(fit_rms)
            .hypot(noise_norm);
        let sigma = (sigma_base * inflation).hypot(f.sigma_declination_rad);
        let azimuth = wrap_2pi(heading + f.declination_rad);
        self.mag_decimator
            .add(d.t, azimuth, sigma, ctx.yaw_rate_rps);
    }
}
