//! [`Navigator`]: the one object that turns time-ordered [`Event`]s into [`Solution`]s — input
//! conditioning, initialization, 3D-RISS mechanization, EKF prediction/updates with closed-loop
//! feedback, magnetometer integration, and output at a fixed rate.
//!
//! **Clocks \[D\] (spec §8 #11, #12).** The yaw-rate stream is the IMU clock: every `YawRate`
//! event is one mechanization epoch and one EKF prediction over the time since the previous
//! yaw-rate sample (trapezoid of the two rates); the covariance part of that prediction may be
//! batched over `[ekf] covariance_interval_s` (see [`super::ekf`], which flushes it before any
//! update or read). Accelerations and the odometer arrive on their
//! own messages and rates and are held (zero-order) at their latest, low-passed values (see
//! [`super::odometer`]). Measurements (GNSS, magnetic azimuth, position) are applied when they
//! arrive, but compared with the mechanized state *at their own epoch*, interpolated from a
//! short state history, so a GNSS fix time-stamped t_fix and delivered 0.1 s later is not
//! mistaken for a 2 m position error at 20 m/s. A fix's epoch is its GNSS time tag put on the
//! bus clock by the estimated offset ([`super::clock_offset`]). The correction is then applied
//! to the current state (and the history), the usual delayed-measurement approximation for
//! errors that change slowly over the delay.
//!
//! **Output.** Solutions are emitted at epochs n / `output_rate_hz` on the event time base,
//! interpolated between the two mechanization epochs that bracket them, so the output is
//! deterministic and independent of how events happen to be batched.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use super::clock_offset::{ClockOffset, ClockOffsetReport};
use super::config::NavConfig;
use super::earth::{self, r_m, r_n, OMEGA_IE};
use super::ekf::{chi2_quantile, idx, Ekf, ErrorModel, StateVec, UpdateOutcome, N};
use super::gnss_guard::GnssGuard;
use super::gnss_update::{self, Gates};
use super::grade::Grade;
use super::integrity::{Integrity, IntegrityReport, Verdict};
use super::mag::{decimal_year_from_unix, MagAzimuth, MagCalibration, MagContext, MagProcessor};
use super::odometer::{Lowpass, Odometer};
use super::riss::{Riss, RissCorrections, RissInput, RissState};
use super::selfcal::{SelfCal, SelfCalReport};
use super::yaw_rate::{Standstill, YawRate};
use super::{Event, Measurement, NavMode, Solution};
use crate::gnss::GnssFix;

mod history;
mod output;
mod radar;
mod rerun;
mod sensors;
use history::{Correction, History, Stamped};
use output::lerp_state;

/// Accepted / rejected counters of one update source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct SourceStats {
    pub accepted: u64,
    /// Failed the chi-square innovation gate.
    pub rejected_gate: u64,
    /// Refused before the gate: NaN, out of range, no fix, HDOP/satellites, singular S.
    pub rejected_invalid: u64,
}

/// Navigator counters.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct NavStats {
    pub events: u64,
    pub out_of_order: u64,
    pub imu_epochs: u64,
    pub imu_gaps: u64,
    /// Non-finite / implausible samples per input stream.
    pub invalid_yaw_rate: u64,
    pub invalid_accel: u64,
    pub invalid_speed: u64,
    pub gnss: SourceStats,
    pub mag: SourceStats,
    pub position: SourceStats,
    pub zupt: u64,
    pub zaru: u64,
    /// Times a diverged solution was re-anchored to GNSS.
    pub gnss_reanchors: u64,
    /// Radar cycles and radar-aid updates per kind (speed, yaw rate, heading change, position).
    pub radar: super::radar::RadarStats,
    /// Restarts after a time jump (see `NavConfig::time_jump_s`).
    pub time_restarts: u64,
    /// Re-runs from the start after self-calibration corrected a convention (see `rerun`).
    pub convention_reruns: u64,
    pub initialized_at: Option<f64>,
    pub solutions: u64,
    /// Output epochs inside IMU gaps (longer than `max_imu_gap_s`), not emitted: the output
    /// has a hole where the input had one.
    pub solutions_skipped_in_gaps: u64,
    /// Mechanization epochs with a stale odometer (replaced by GNSS speed, or held with a
    /// large uncertainty) and with stale accelerometers (treated as absent).
    pub stale_speed_epochs: u64,
    pub stale_accel_epochs: u64,
    /// GNSS consistency, re-anchors and suspect dead reckoning (see [`super::integrity`]).
    pub integrity: IntegrityReport,
}

/// What the navigator has learned about the car and the clocks (`summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationReport {
    pub clock_offset: ClockOffsetReport,
    pub conventions: SelfCalReport,
    /// Signs applied to the decoded yaw rate and lateral acceleration (−1 = corrected).
    pub yaw_rate_sign: f64,
    pub accel_lat_sign: f64,
    /// Whether the forward accelerometer is used as a gravity-including sensor.
    pub accel_lon_gravity: bool,
    /// Quantization step of the yaw rate, rad/s (detected or configured).
    pub yaw_rate_quantization_rps: Option<f64>,
    /// Heading noise density the filter uses, rad/√s (ARW plus quantization).
    pub effective_arw_rad_per_sqrt_s: f64,
    pub gyro_bias_rps: Option<f64>,
    pub gyro_bias_sigma_rps: Option<f64>,
    pub odo_scale: Option<f64>,
    pub odo_scale_sigma: Option<f64>,
    pub gyro_scale: Option<f64>,
    pub gyro_scale_sigma: Option<f64>,
}

/// What survives a restart (serde): sensor-error estimates and the magnetometer calibration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct NavState {
    pub gyro_bias_rps: Option<f64>,
    pub gyro_bias_sigma_rps: Option<f64>,
    pub odo_scale: Option<f64>,
    pub odo_scale_sigma: Option<f64>,
    #[serde(default)]
    pub gyro_scale: Option<f64>,
    #[serde(default)]
    pub gyro_scale_sigma: Option<f64>,
    pub mag_calibration: Option<MagCalibration>,
    /// GNSS time offset τ (bus time − fix time tag) and its σ, s.
    #[serde(default)]
    pub gnss_time_offset_s: Option<f64>,
    #[serde(default)]
    pub gnss_time_offset_sigma_s: Option<f64>,
}

/// The navigator.
#[derive(Debug, Clone)]
pub struct Navigator {
    cfg: NavConfig,
    gates_gnss: Gates,
    gate_mag: f64,
    gate_pos: [f64; 3],
    /// χ²(1) gate of the radar aids (a bisection on the CDF: computed once, not per aid).
    gate_radar: f64,
    riss: Option<Riss>,
    ekf: Ekf,
    corr: RissCorrections,
    odo: Odometer,
    f_x: Lowpass,
    f_y: Lowpass,
    last_yaw: Option<(f64, f64)>,
    history: History,
    last_t: f64,
    next_out: Option<i64>,
    pending_fix: Option<GnssFix>,
    last_fix: Option<GnssFix>,
    last_gnss_accept_t: Option<f64>,
    last_mag: Option<MagAzimuth>,
    /// Since when the odometer has been above the initialization speed (before init).
    moving_since: Option<f64>,
    /// Estimated slowly varying magnetic-azimuth error, removed from each measurement.
    mag_bias_rad: f64,
    stand: Standstill,
    restored: NavState,
    mag: MagProcessor,
    stats: NavStats,
    clock: ClockOffset,
    yaw: YawRate,
    selfcal: SelfCal,
    grade: Grade,
    /// Sign applied to the decoded lateral acceleration (−1 after a detected inversion).
    lat_sign: f64,
    accel_lon_gravity: bool,
    /// Latest bias-corrected yaw rate (for the lateral-sign test).
    omega_corr_rps: f64,
    /// Time of the latest lateral / longitudinal accelerometer samples.
    t_accel: (f64, f64),
    /// Latest valid GNSS speed at its bus time (replaces a stale odometer).
    gnss_speed: Option<(f64, f64)>,
    /// Variance of the speed used this epoch when the odometer is stale, (m/s)².
    stale_speed_var: Option<f64>,
    integrity: Integrity,
    /// The radar method of the radar systems, its scratch output, its last accepted aid.
    radar: Option<Box<dyn super::radar::RadarAiding>>,
    radar_aids: Vec<super::radar::RadarAid>,
    last_radar_accept_t: Option<f64>,
    /// Events recorded for a re-run after a convention correction ([`rerun`]).
    rerun: Option<Box<rerun::Rerun>>,
    rerun_state: rerun::RerunState,
    /// Epoch of the latest solution emitted.
    last_emitted_t: Option<f64>,
}

impl Navigator {
    pub fn new(cfg: NavConfig) -> Navigator {
        let gate = |k: usize, p: f64| {
            if p > 0.0 && p < 1.0 {
                chi2_quantile(k, p)
            } else {
                0.0
            }
        };
        let gp = cfg.gnss.gate_prob;
        let gates_gnss = Gates {
            pos3: gate(3, gp),
            posvel5: gate(5, gp),
        };
        let gate_mag = gate(1, cfg.mag_gate_prob);
        let pp = cfg.position_gate_prob;
        let gate_pos = [gate(1, pp), gate(2, pp), gate(3, pp)];
        let gate_radar = if cfg.radar.gate_prob > 0.0 {
            chi2_quantile(1, cfg.radar.gate_prob)
        } else {
            0.0
        };
        let hist_cap = ((cfg.history_s.max(0.1) * 200.0) as usize).min(4096);
        Navigator {
            gates_gnss,
            gate_mag,
            gate_pos,
            gate_radar,
            riss: None,
            ekf: Ekf::new(cfg.model, cfg.noise, &[0.0; N])
                .with_covariance_interval(cfg.ekf.interval_s(cfg.model)),
            corr: RissCorrections::default(),
            odo: Odometer::new(cfg.odometer, cfg.attitude_smoothing_s),
            f_x: Lowpass::new(cfg.attitude_smoothing_s),
            f_y: Lowpass::new(cfg.attitude_smoothing_s),
            last_yaw: None,
            history: History::with_capacity(hist_cap),
            last_t: f64::NEG_INFINITY,
            next_out: None,
            pending_fix: None,
            last_fix: None,
            last_gnss_accept_t: None,
            last_mag: None,
            moving_since: None,
            mag_bias_rad: 0.0,
            stand: Standstill::default(),
            restored: NavState::default(),
            mag: MagProcessor::new(cfg.mag.clone()),
            stats: NavStats::default(),
            clock: ClockOffset::new(&cfg.gnss),
            yaw: YawRate::new(cfg.yaw_rate),
            selfcal: SelfCal::new(cfg.sensors.accel_lon_gravity),
            grade: Grade::new(cfg.grade),
            lat_sign: 1.0,
            accel_lon_gravity: cfg.sensors.accel_lon_gravity,
            omega_corr_rps: 0.0,
            t_accel: (f64::NEG_INFINITY, f64::NEG_INFINITY),
            gnss_speed: None,
            stale_speed_var: None,
            integrity: Integrity::new(cfg.integrity, GnssGuard::new(cfg.guard)),
            radar: cfg
                .uses_radar()
                .then(|| super::radar::new_aiding(&cfg.radar).ok())
                .flatten(),
            radar_aids: Vec::new(),
            last_radar_accept_t: None,
            rerun: None,
            rerun_state: rerun::RerunState::default(),
            last_emitted_t: None,
            cfg,
        }
    }

    pub fn config(&self) -> &NavConfig {
        &self.cfg
    }

    pub fn stats(&self) -> &NavStats {
        &self.stats
    }

    /// The magnetometer processor (its own counters and calibration).
    pub fn mag(&self) -> &MagProcessor {
        &self.mag
    }

    /// The current mechanization state (None before initialization).
    pub fn state(&self) -> Option<&RissState> {
        self.riss.as_ref().map(|r| &r.state)
    }

    /// The sensor-error corrections currently applied in the mechanization.
    pub fn corrections(&self) -> &RissCorrections {
        &self.corr
    }

    pub fn ekf(&self) -> &Ekf {
        &self.ekf
    }

    /// Sensor-error estimates and mag calibration for the next run.
    pub fn persistent_state(&self) -> NavState {
        let init = self.riss.is_some();
        NavState {
            gyro_bias_rps: if init {
                Some(self.corr.gyro_bias_rps)
            } else {
                self.restored.gyro_bias_rps
            },
            gyro_bias_sigma_rps: if init {
                Some(self.ekf.variance(idx::BZ).max(0.0).sqrt())
            } else {
                self.restored.gyro_bias_sigma_rps
            },
            odo_scale: if init {
                Some(self.corr.odo_scale)
            } else {
                self.restored.odo_scale
            },
            odo_scale_sigma: if init && self.cfg.model == ErrorModel::Extended {
                Some(self.ekf.variance(idx::SCALE).max(0.0).sqrt())
            } else {
                self.restored.odo_scale_sigma
            },
            gyro_scale: if init {
                Some(self.corr.gyro_scale)
            } else {
                self.restored.gyro_scale
            },
            gyro_scale_sigma: if init && self.cfg.model == ErrorModel::Extended {
                Some(self.ekf.variance(idx::GSCALE).max(0.0).sqrt())
            } else {
                self.restored.gyro_scale_sigma
            },
            mag_calibration: self
                .mag
                .calibration()
                .cloned()
                .or(self.restored.mag_calibration.clone()),
            gnss_time_offset_s: if self.clock.estimating() {
                Some(self.clock.offset_s())
            } else {
                self.restored.gnss_time_offset_s
            },
            gnss_time_offset_sigma_s: if self.clock.estimating() {
                Some(self.clock_sigma_s())
            } else {
                self.restored.gnss_time_offset_sigma_s
            },
        }
    }

    fn clock_sigma_s(&self) -> f64 {
        self.clock.sigma_s()
    }

    /// The clock offset, conventions and sensor errors learned so far.
    pub fn calibration(&self) -> CalibrationReport {
        let st = self.persistent_state();
        CalibrationReport {
            clock_offset: self.clock.report(),
            conventions: self.selfcal.report(),
            yaw_rate_sign: self.yaw.sign(),
            accel_lat_sign: self.lat_sign,
            accel_lon_gravity: self.accel_lon_gravity,
            yaw_rate_quantization_rps: self.yaw.quantization_rps(),
            effective_arw_rad_per_sqrt_s: self.ekf.noise().gyro_arw_rad_per_sqrt_s,
            gyro_bias_rps: st.gyro_bias_rps,
            gyro_bias_sigma_rps: st.gyro_bias_sigma_rps,
            odo_scale: st.odo_scale,
            odo_scale_sigma: st.odo_scale_sigma,
            gyro_scale: st.gyro_scale,
            gyro_scale_sigma: st.gyro_scale_sigma,
        }
    }

    /// The GNSS time offset in use, s (bus time − fix time tag).
    pub fn clock_offset_s(&self) -> f64 {
        self.clock.offset_s()
    }

    /// Start over (new time base) keeping the learned sensor errors, calibration and counters.
    fn restart(&mut self, t: f64) {
        let learned = self.persistent_state();
        let mut stats = std::mem::take(&mut self.stats);
        let mag = self.mag.clone();
        let radar = self.radar.take();
        let (yaw, selfcal, lat_sign, gravity, clock) = (
            self.yaw.clone(),
            self.selfcal.clone(),
            self.lat_sign,
            self.accel_lon_gravity,
            self.clock.clone(),
        );
        let rerun = self.take_rerun();
        *self = Navigator::new(self.cfg.clone());
        self.put_rerun(rerun);
        self.mag = mag;
        // The radar's scale calibration is a property of the car; its windows and tracks
        // restart by themselves on the time jump.
        self.radar = radar;
        self.restore(learned);
        // Conventions and the clock are properties of the car and logger, not of the run.
        self.yaw = yaw;
        self.selfcal = selfcal;
        self.lat_sign = lat_sign;
        self.accel_lon_gravity = gravity;
        self.clock = clock;
        self.integrity.continue_report(stats.integrity.clone());
        stats.time_restarts += 1;
        stats.initialized_at = None;
        self.stats = stats;
        self.last_t = t;
    }

    /// Restore a previous run's estimates (applied at initialization, or now if running).
    pub fn restore(&mut self, st: NavState) {
        if let Some(cal) = st.mag_calibration.clone() {
            self.mag.set_calibration(cal);
        }
        if self.riss.is_none() {
            self.clock
                .seed(st.gnss_time_offset_s, st.gnss_time_offset_sigma_s);
        }
        let ok = |v: Option<f64>| v.filter(|x| x.is_finite());
        if self.riss.is_some() {
            if let Some(b) = ok(st.gyro_bias_rps) {
                self.corr.gyro_bias_rps = b;
            }
            if let Some(k) = ok(st.odo_scale).filter(|k| (0.8..1.2).contains(k)) {
                self.corr.odo_scale = k;
            }
            if let Some(g) = ok(st.gyro_scale).filter(|g| (0.8..1.2).contains(g)) {
                self.corr.gyro_scale = g;
            }
        }
        self.restored = st;
    }

    /// Consume one event (see [`Navigator::push`], which also records it for a re-run).
    fn push_event(&mut self, ev: &Event, out: &mut Vec<Solution>) {
        self.stats.events += 1;
        if !ev.t.is_finite() {
            self.stats.out_of_order += 1;
            return;
        }
        // A jump back by more than `time_jump_s` (concatenated logs, a logger clock reset) or a
        // silence longer than that starts over from the learned sensor errors; small reorderings
        // are dropped and counted.
        let jump = self.cfg.time_jump_s;
        if self.last_t.is_finite() && (ev.t < self.last_t - jump || ev.t > self.last_t + jump) {
            self.restart(ev.t);
        } else if ev.t < self.last_t - 1e-9 {
            self.stats.out_of_order += 1;
            return;
        }
        self.last_t = ev.t;
        let t = ev.t;
        match &ev.m {
            Measurement::WheelSpeeds(w) => {
                let before = self.odo.rejected;
                if self.odo.push_wheels(t, w) {
                    let v = self.odo.v_mps.unwrap_or(0.0);
                    self.selfcal.observe_speed(t, v);
                    self.clock.push_speed(t, v);
                }
                self.stats.invalid_speed += self.odo.rejected - before;
            }
            Measurement::VehicleSpeed(v) => {
                let before = self.odo.rejected;
                if self.odo.push_vehicle_speed(t, *v) {
                    self.selfcal.observe_speed(t, *v);
                    self.clock.push_speed(t, *v);
                }
                self.stats.invalid_speed += self.odo.rejected - before;
            }
            Measurement::ReverseGear(r) => self.odo.set_reverse(*r),
            Measurement::AccelLon(a) => {
                if a.is_finite() && a.abs() < 50.0 {
                    self.f_y.push(t, *a);
                    self.t_accel.1 = t;
                    self.selfcal.observe_accel_lon(*a);
                } else {
                    self.stats.invalid_accel += 1;
                }
            }
            Measurement::AccelLat(a) => {
                if a.is_finite() && a.abs() < 50.0 {
                    self.f_x.push(t, self.lat_sign * *a);
                    self.t_accel.0 = t;
                    self.selfcal.observe_accel_lat(t, *a, self.omega_corr_rps);
                } else {
                    self.stats.invalid_accel += 1;
                }
            }
            Measurement::YawRate(w) => {
                if w.is_finite() {
                    self.selfcal.observe_yaw(t, *w);
                    let (w, q_changed) = self.yaw.push(t, *w);
                    if q_changed {
                        let arw = self
                            .yaw
                            .effective_arw(self.cfg.noise.gyro_arw_rad_per_sqrt_s);
                        self.ekf.set_gyro_arw(arw);
                    }
                    self.on_yaw_rate(t, w, out);
                } else {
                    self.on_yaw_rate(t, *w, out);
                }
            }
            Measurement::Gnss(fix) => self.on_gnss(t, fix),
            Measurement::Magnetometer { x, y, z } => {
                // Without any position the declination (WMM at lat/lon) is unknown: the
                // sample is useless until the first fix.
                if self.cfg.uses_mag() && (self.riss.is_some() || self.last_fix.is_some()) {
                    let ctx = self.mag_context(t);
                    if let Some(az) = self.mag.push_raw(t, [*x, *y, *z], &ctx) {
                        self.on_mag_azimuth(az);
                    }
                    // One sample can close more than one decimation interval.
                    while let Some(az) = self.mag.pop_pending() {
                        self.on_mag_azimuth(az);
                    }
                }
            }
            Measurement::CompassHeading {
                heading_rad,
                is_true,
            } => {
                if self.cfg.uses_mag() && (self.riss.is_some() || self.last_fix.is_some()) {
                    let ctx = self.mag_context(t);
                    if let Some(az) = self.mag.push_compass(t, *heading_rad, *is_true, &ctx) {
                        self.on_mag_azimuth(az);
                    }
                    while let Some(az) = self.mag.pop_pending() {
                        self.on_mag_azimuth(az);
                    }
                }
            }
            Measurement::Radar(targets) => self.on_radar(t, targets),
        }
        if self.selfcal_acts() {
            for a in self.selfcal.take_actions() {
                self.apply(a);
            }
        }
        if self.riss.is_none() {
            self.emit_uninitialized(t, out);
        }
    }

    fn mag_context(&self, t: f64) -> MagContext {
        let good_gnss = self.gnss_mode(t);
        let (s, have) = match &self.riss {
            Some(r) => (r.state, true),
            None => (RissState::default(), false),
        };
        let (lat, lon, h) = if have {
            (s.lat_rad, s.lon_rad, s.height_m)
        } else if let Some(f) = &self.last_fix {
            (
                f.lat_deg.to_radians(),
                f.lon_deg.to_radians(),
                f.alt_hae_m.or(f.alt_msl_m).unwrap_or(0.0),
            )
        } else {
            (0.0, 0.0, 0.0)
        };
        MagContext {
            pitch_rad: s.pitch_rad,
            roll_rad: s.roll_rad,
            lat_rad: lat,
            lon_rad: lon,
            height_m: h,
            decimal_year: decimal_year_from_unix(t),
            yaw_rate_rps: self
                .last_yaw
                .map(|(_, w)| w - self.corr.gyro_bias_rps)
                .unwrap_or(0.0),
            reference_azimuth_rad: (have && good_gnss && s.v_od > self.cfg.init.min_speed_mps)
                .then_some(s.azimuth_rad),
        }
    }

    fn gnss_mode(&self, t: f64) -> bool {
        self.last_gnss_accept_t
            .is_some_and(|tg| t - tg <= self.cfg.gnss_mode_timeout_s)
    }

    fn mode(&self, t: f64) -> NavMode {
        if self.riss.is_none() {
            NavMode::Init
        } else if self.gnss_mode(t) {
            NavMode::Gnss
        } else if self
            .last_radar_accept_t
            .is_some_and(|ta| t - ta <= radar::RADAR_MODE_TIMEOUT_S)
        {
            NavMode::Radar
        } else {
            NavMode::DeadReckoning
        }
    }

    fn on_yaw_rate(&mut self, t: f64, w: f64, out: &mut Vec<Solution>) {
        if !w.is_finite() || w.abs() > 5.0 {
            self.stats.invalid_yaw_rate += 1;
            return;
        }
        let Some((t_prev, w_prev)) = self.last_yaw.replace((t, w)) else {
            return;
        };
        let dt = t - t_prev;
        if dt <= 0.0 {
            return;
        }
        if dt > self.cfg.max_imu_gap_s {
            self.stats.imu_gaps += 1;
        }
        self.track_standstill(t, w);
        if self.riss.is_none() {
            self.try_init(t, w);
            return;
        }
        self.stats.imu_epochs += 1;
        let u = self.riss_input(t, dt, w, w_prev);
        let prev = Stamped {
            t: t_prev,
            s: self.riss.as_ref().map(|r| r.state).unwrap_or_default(),
        };
        if let Some(r) = self.riss.as_mut() {
            r.step(dt, &u, &self.corr);
        }
        let cur_state = self.riss.as_ref().map(|r| r.state).unwrap_or_default();
        self.omega_corr_rps = cur_state.yaw_rate_corr_rps;
        self.ekf.predict(&cur_state, dt);
        if let Some(var) = self.stale_speed_var {
            // The speed is a guess: its error integrates into position.
            let rm_h = r_m(cur_state.lat_rad) + cur_state.height_m;
            let rn_h = (r_n(cur_state.lat_rad) + cur_state.height_m) * cur_state.lat_rad.cos();
            let q = var * dt * dt;
            self.ekf.add_variance(idx::LAT, q / (rm_h * rm_h));
            self.ekf.add_variance(idx::LON, q / (rn_h * rn_h));
        }
        // The magnetic error is Gauss–Markov: its estimate decays like the state would.
        self.mag_bias_rad *= (-dt / self.cfg.noise.mag_gm_tau_s).exp();
        let cur = Stamped { t, s: cur_state };
        self.history.push(cur);
        self.history.evict(t, self.cfg.history_s);
        self.stop_updates(t);
        // Feedback may have changed the current state.
        let cur = Stamped {
            t,
            s: self.riss.as_ref().map(|r| r.state).unwrap_or_default(),
        };
        self.emit(&prev, &cur, out);
    }

    fn track_standstill(&mut self, t: f64, w: f64) {
        let stopped = self
            .odo
            .v_mps
            .is_some_and(|v| v.abs() <= self.cfg.stops.speed_threshold_mps);
        self.stand.sample(t, w, stopped);
    }

    fn stop_updates(&mut self, t: f64) {
        let st = self.cfg.stops;
        let Some(since) = self.stand.since else {
            return;
        };
        if t - since < st.after_s || t - self.stand.last_update_t < st.interval_s {
            return;
        }
        self.stand.last_update_t = t;
        let Some(s) = self.riss.as_ref().map(|r| r.state) else {
            return;
        };
        // In the extended model velocity is algebraic in v_od (exactly 0 here) and the δv
        // states are frozen, so a ZUPT carries no information; ZARU still does.
        if st.zupt && !self.cfg.model.frozen().contains(&idx::VE) {
            let dz = SVector::<f64, 3>::new(s.v_e, s.v_n, s.v_u);
            let mut h = SMatrix::<f64, 3, N>::zeros();
            h[(0, idx::VE)] = 1.0;
            h[(1, idx::VN)] = 1.0;
            h[(2, idx::VU)] = 1.0;
            let r = SMatrix::<f64, 3, 3>::identity() * st.zupt_sigma_mps.powi(2);
            if let UpdateOutcome::Accepted { .. } = self.ekf.update(&dz, &h, &r, 0.0) {
                self.stats.zupt += 1;
                self.feedback();
            }
        }
        if st.zaru {
            // Only the samples since the previous ZARU: each update is new information.
            let q = self.yaw.quantization_rps();
            if let Some((mean, sigma)) = self.stand.take_block(q, self.yaw.correlation_s()) {
                let b_meas = mean - OMEGA_IE * s.lat_rad.sin();
                let sigma = sigma.max(st.zaru_min_sigma_rps);
                let dz = SVector::<f64, 1>::new(self.corr.gyro_bias_rps - b_meas);
                let mut h = SMatrix::<f64, 1, N>::zeros();
                h[(0, idx::BZ)] = 1.0;
                let r = SMatrix::<f64, 1, 1>::new(sigma * sigma);
                if let UpdateOutcome::Accepted { .. } = self.ekf.update(&dz, &h, &r, 0.0) {
                    self.stats.zaru += 1;
                    self.feedback();
                }
            }
        }
    }

    /// The bus-time epoch a fix refers to: its GNSS time tag plus the clock offset τ, or —
    /// when the tag is not on the bus time base at all — the arrival time minus the configured
    /// latency (τ then corrects that latency).
    fn fix_time(&self, t_event: f64, fix: &GnssFix) -> f64 {
        let g = &self.cfg.gnss;
        let t_fix = self.clock.bus_time(fix.t_unix);
        if t_fix.is_finite() && (t_fix - t_event).abs() <= g.max_clock_skew_s {
            t_fix
        } else {
            self.clock.bus_time(t_event - g.latency_s)
        }
    }

    /// Mechanized state at time `t` from the history: interpolated inside its span, clamped
    /// before it, and extrapolated along the current velocity (≤ 0.5 s) after it — the replay
    /// delivers a fix at its own epoch, up to one yaw-rate period after the last mechanization
    /// epoch (20 ms = 0.4 m at 20 m/s).
    fn state_at(&mut self, t: f64) -> Option<RissState> {
        let last = self.history.last()?;
        if t >= last.t {
            let mut s = last.s;
            let dt = (t - last.t).min(0.5);
            let rm_h = r_m(s.lat_rad) + s.height_m;
            let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
            s.lat_rad += dt * s.v_n / rm_h;
            s.lon_rad += dt * s.v_e / rn_h;
            s.height_m += dt * s.v_u;
            s.azimuth_rad = earth::wrap_2pi(s.azimuth_rad + dt * s.azimuth_rate_rps);
            return Some(s);
        }
        // Only the time of the oldest entry decides here: reading its state would replay the
        // whole correction log into it, the costliest read of the history.
        if t <= self.history.first_t()? {
            return Some(self.history.first()?.s);
        }
        let i = self.history.count_at_or_before(t);
        let a = self.history.get(i.checked_sub(1)?)?;
        let b = self.history.get(i)?;
        Some(lerp_state(&a, &b, t))
    }

    fn on_gnss(&mut self, t: f64, fix: &GnssFix) {
        if !gnss_update::fix_valid(&self.cfg.gnss, fix) {
            self.stats.gnss.rejected_invalid += 1;
            return;
        }
        self.last_fix = Some(fix.clone());
        if (self.clock.bus_time(fix.t_unix) - t).abs() <= self.cfg.gnss.max_clock_skew_s {
            self.clock.push_fix(fix.t_unix, fix.lat_deg, fix.lon_deg);
        }
        let t_meas = self.fix_time(t, fix);
        self.observe_fix(t_meas, fix);
        if self.riss.is_none() {
            self.pending_fix = Some(fix.clone());
            return;
        }
        let d_tau = self.clock.take_applied_change_s();
        if d_tau != 0.0 {
            self.shift_for_clock_change(d_tau);
        }
        let Some(s) = self.state_at(t_meas) else {
            self.stats.gnss.rejected_invalid += 1;
            return;
        };
        let g = &self.cfg.gnss;
        let (s_n, s_e, s_h) = gnss_update::sigmas(g, fix);
        let vel = gnss_update::velocity(g, fix).filter(|_| g.use_velocity);
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
        let p = gnss_update::reference_point(g, fix, &s);
        let innov = (
            (p.lat_rad - s.lat_rad) * rm_h,
            earth::wrap_pi(p.lon_rad - s.lon_rad) * rn_h,
        );
        let (_, held) = self.integrity.check_fix(
            t_meas,
            fix.t_unix,
            fix.lat_deg.to_radians(),
            fix.lon_deg.to_radians(),
            gnss_update::velocity(g, fix),
            innov.0.hypot(innov.1),
        );
        if held {
            self.stats.integrity = self.integrity.report();
            return;
        }
        // The gate is joint over the height too: a height that ran off in an outage (a pitch
        // error on a grade) gets horizontally consistent fixes rejected, for good if only the
        // horizontal were widened.
        let var_h_m2 = p
            .height_m
            .filter(|_| g.use_height)
            .map_or(0.0, |h| (h - s.height_m).powi(2));
        let outcome = gnss_update::update(&mut self.ekf, g, self.gates_gnss, fix, &s);
        match outcome {
            UpdateOutcome::Accepted { .. } => {
                self.stats.gnss.accepted += 1;
                self.last_gnss_accept_t = Some(t);
                self.integrity.on_accepted();
                self.feedback();
            }
            UpdateOutcome::Rejected { .. } => {
                self.stats.gnss.rejected_gate += 1;
                let dv = vel.map_or(0.0, |(ve, vn)| (ve - s.v_e).hypot(vn - s.v_n));
                match self.integrity.on_rejected(t_meas, innov, dv, s_n.max(s_e)) {
                    Verdict::Hold => {}
                    Verdict::Inflate {
                        var_n_m2,
                        var_e_m2,
                        var_v_m2s2,
                    } => self.inflate(var_n_m2, var_e_m2, var_v_m2s2, var_h_m2),
                    Verdict::Reanchor => self.reanchor(fix, t_meas, (s_n, s_e, s_h), vel),
                }
            }
            UpdateOutcome::Invalid => self.stats.gnss.rejected_invalid += 1,
        }
        self.stats.integrity = self.integrity.report();
    }

    /// The dead reckoning is suspect (see [`super::integrity`]): widen the position and the
    /// velocity by what the rejected fixes say they are off (the height by this fix's height
    /// innovation), and heading to its initial
    /// uncertainty, so the next fix passes the gate and the filter converges through ordinary
    /// updates (a re-anchor would need 30 s of evidence).
    fn inflate(&mut self, var_n_m2: f64, var_e_m2: f64, var_v_m2s2: f64, var_h_m2: f64) {
        let Some(s) = self.riss.as_ref().map(|r| r.state) else {
            return;
        };
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
        if !(var_n_m2.is_finite()
            && var_e_m2.is_finite()
            && var_v_m2s2.is_finite()
            && var_h_m2.is_finite()
            && rn_h.abs() > 1.0)
        {
            return;
        }
        self.ekf.add_variance(idx::LAT, var_n_m2 / (rm_h * rm_h));
        self.ekf.add_variance(idx::LON, var_e_m2 / (rn_h * rn_h));
        self.ekf.add_variance(idx::H, var_h_m2);
        let az0 = self.cfg.init.azimuth_sigma_deg.to_radians().powi(2);
        if self.ekf.p()[(idx::AZ, idx::AZ)] < az0 {
            self.ekf.reset_state_variance(idx::AZ, az0);
        }
        let sv = self.cfg.init.velocity_sigma_mps.powi(2) + var_v_m2s2;
        // (In the extended model velocity is algebraic in v_od: no δv states to widen.)
        for i in [idx::VE, idx::VN] {
            if !self.cfg.model.frozen().contains(&i) && self.ekf.p()[(i, i)] < sv {
                self.ekf.reset_state_variance(i, sv);
            }
        }
    }

    /// Re-anchor position (and heading from the course) to a fix after a long run of gate
    /// rejections: the filter has diverged beyond what its covariance admits.
    fn reanchor(
        &mut self,
        fix: &GnssFix,
        t_meas: f64,
        sig: (f64, f64, f64),
        vel: Option<(f64, f64)>,
    ) {
        let Some(s_then) = self.state_at(t_meas) else {
            return;
        };
        let Some(r) = self.riss.as_mut() else {
            return;
        };
        // Shift by the innovation so the motion since t_meas is kept.
        let g = &self.cfg.gnss;
        let p = gnss_update::reference_point(g, fix, &s_then);
        let d_lat = p.lat_rad - s_then.lat_rad;
        let d_lon = earth::wrap_pi(p.lon_rad - s_then.lon_rad);
        r.state.lat_rad += d_lat;
        r.state.lon_rad += d_lon;
        if let Some(h) = p.height_m {
            r.state.height_m += h - s_then.height_m;
        }
        if let Some((ve, vn)) = vel {
            if ve.hypot(vn) > self.cfg.init.min_speed_mps {
                r.state.azimuth_rad = earth::wrap_2pi(ve.atan2(vn));
                r.refresh_velocity();
            }
        }
        let s = r.state;
        self.history.correct(Correction::Shift { d_lat, d_lon });
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
        self.ekf
            .reset_state_variance(idx::LAT, (sig.0 / rm_h).powi(2));
        self.ekf
            .reset_state_variance(idx::LON, (sig.1 / rn_h).powi(2));
        self.ekf.reset_state_variance(idx::H, sig.2.powi(2));
        self.ekf.reset_state_variance(
            idx::AZ,
            self.cfg.init.azimuth_sigma_deg.to_radians().powi(2),
        );
        let sv = self.cfg.init.velocity_sigma_mps.powi(2);
        for i in [idx::VE, idx::VN, idx::VU] {
            self.ekf.reset_state_variance(i, sv);
        }
        self.stats.gnss_reanchors += 1;
    }

    fn on_mag_azimuth(&mut self, az: MagAzimuth) {
        if !(az.azimuth_rad.is_finite() && az.sigma_rad.is_finite() && az.sigma_rad > 0.0) {
            self.stats.mag.rejected_invalid += 1;
            return;
        }
        self.last_mag = Some(az);
        if self.riss.is_none() {
            return;
        }
        let t = az.t.min(self.last_t);
        let Some(s) = self.state_at(t) else {
            self.stats.mag.rejected_invalid += 1;
            return;
        };
        let a_mag = az.azimuth_rad - self.mag_bias_rad;
        let dz = SVector::<f64, 1>::new(earth::wrap_pi(s.azimuth_rad - a_mag));
        let mut h = SMatrix::<f64, 1, N>::zeros();
        h[(0, idx::AZ)] = 1.0;
        // δz = δA − e_mag (+ white): the correlated magnetic error state.
        h[(0, idx::MAG)] = -1.0;
        let r = SMatrix::<f64, 1, 1>::new(az.sigma_rad * az.sigma_rad);
        match self.ekf.update(&dz, &h, &r, self.gate_mag) {
            UpdateOutcome::Accepted { .. } => {
                self.stats.mag.accepted += 1;
                self.feedback();
            }
            UpdateOutcome::Rejected { .. } => self.stats.mag.rejected_gate += 1,
            UpdateOutcome::Invalid => self.stats.mag.rejected_invalid += 1,
        }
    }

    /// A true-azimuth measurement from any source (magnetic azimuth computed elsewhere, a
    /// dual-antenna heading), referring to time `t`.
    pub fn push_azimuth(&mut self, t: f64, azimuth_rad: f64, sigma_rad: f64) {
        self.on_mag_azimuth(MagAzimuth {
            t,
            azimuth_rad,
            sigma_rad,
        });
    }

    /// Generic position update (radar-derived position later): geodetic position at time `t`,
    /// horizontal and vertical 1-sigma in metres (`None` height drops that row).
    pub fn push_position(
        &mut self,
        t: f64,
        lat_deg: f64,
        lon_deg: f64,
        height_m: Option<f64>,
        sigma_h_m: f64,
        sigma_v_m: f64,
    ) -> bool {
        let finite =
            lat_deg.is_finite() && lon_deg.is_finite() && sigma_h_m > 0.0 && sigma_h_m.is_finite();
        let Some(s) = self
            .state_at(t.min(self.last_t))
            .filter(|_| finite && self.riss.is_some())
        else {
            self.stats.position.rejected_invalid += 1;
            return false;
        };
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
        let (dh, var_h) = match height_m.filter(|h| h.is_finite()) {
            Some(h) if sigma_v_m > 0.0 => (s.height_m - h, sigma_v_m * sigma_v_m),
            _ => (0.0, 1e8),
        };
        let dz = SVector::<f64, 3>::new(
            s.lat_rad - lat_deg.to_radians(),
            earth::wrap_pi(s.lon_rad - lon_deg.to_radians()),
            dh,
        );
        let mut h = SMatrix::<f64, 3, N>::zeros();
        h[(0, idx::LAT)] = 1.0;
        h[(1, idx::LON)] = 1.0;
        h[(2, idx::H)] = 1.0;
        let r = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::<f64, 3>::new(
            (sigma_h_m / rm_h).powi(2),
            (sigma_h_m / rn_h).powi(2),
            var_h,
        ));
        match self.ekf.update(&dz, &h, &r, self.gate_pos[2]) {
            UpdateOutcome::Accepted { .. } => {
                self.stats.position.accepted += 1;
                self.feedback();
                true
            }
            UpdateOutcome::Rejected { .. } => {
                self.stats.position.rejected_gate += 1;
                false
            }
            UpdateOutcome::Invalid => {
                self.stats.position.rejected_invalid += 1;
                false
            }
        }
    }

    /// Closed-loop feedback (spec §3.7): subtract the error estimate from the mechanization,
    /// fold the sensor-error states into the corrections, zero the error state.
    fn feedback(&mut self) {
        let dx: StateVec = self.ekf.take_correction();
        let Some(r) = self.riss.as_mut() else {
            return;
        };
        let s = &mut r.state;
        s.lat_rad -= dx[idx::LAT];
        s.lon_rad -= dx[idx::LON];
        s.height_m -= dx[idx::H];
        s.azimuth_rad = earth::wrap_2pi(s.azimuth_rad - dx[idx::AZ]);
        self.corr.gyro_bias_rps -= dx[idx::BZ];
        self.mag_bias_rad = earth::wrap_pi(self.mag_bias_rad + dx[idx::MAG]);
        let aod_feedback = self
            .cfg
            .a_od_bias_feedback
            .unwrap_or(self.cfg.model == ErrorModel::Extended);
        if aod_feedback {
            self.corr.a_od_bias_mps2 = (self.corr.a_od_bias_mps2 + dx[idx::AOD]).clamp(-1.0, 1.0);
        }
        match self.cfg.model {
            ErrorModel::Thesis9 => {
                s.v_e -= dx[idx::VE];
                s.v_n -= dx[idx::VN];
                s.v_u -= dx[idx::VU];
            }
            ErrorModel::Extended => {
                let k = 1.0 / (1.0 + dx[idx::SCALE]);
                self.corr.odo_scale = (self.corr.odo_scale * k).clamp(0.8, 1.2);
                self.corr.gyro_scale =
                    (self.corr.gyro_scale / (1.0 + dx[idx::GSCALE])).clamp(0.8, 1.2);
                s.v_od *= k;
                r.refresh_velocity();
                let s = &mut r.state;
                s.v_e -= dx[idx::VE];
                s.v_n -= dx[idx::VN];
                s.v_u -= dx[idx::VU];
            }
        }
        // Keep the history consistent with the corrected trajectory for delayed measurements:
        // a fix compared with an uncorrected past velocity would re-apply the same heading or
        // scale correction at every 10 Hz epoch.
        self.history.correct(Correction::Feedback {
            d_lat: dx[idx::LAT],
            d_lon: dx[idx::LON],
            d_h: dx[idx::H],
            d_az: dx[idx::AZ],
            d_ve: dx[idx::VE],
            d_vn: dx[idx::VN],
            d_vu: dx[idx::VU],
            k: 1.0 / (1.0 + dx[idx::SCALE]),
            extended: self.cfg.model == ErrorModel::Extended,
        });
        if let Some(r) = self.riss.as_ref() {
            self.history.set_last(r.state);
        }
    }

    /// Start once a valid, fresh fix exists while moving (spec §2.8 initialization).
    fn try_init(&mut self, t: f64, w: f64) {
        let Some(fix) = self.pending_fix.clone() else {
            return;
        };
        let v_od = self.odo.v_mps.unwrap_or(0.0);
        let ic = self.cfg.init;
        if v_od < ic.min_speed_mps {
            self.moving_since = None;
            return;
        }
        let moving_s = t - *self.moving_since.get_or_insert(t);
        let t_fix = self.fix_time(t, &fix);
        if t - t_fix > ic.max_fix_age_s {
            return;
        }
        // Azimuth: GNSS course, else a dual-antenna heading, else a recent magnetic azimuth.
        let course = self
            .gnss_velocity_of(&fix)
            .filter(|(e, n)| e.hypot(*n) >= ic.min_speed_mps)
            .map(|(e, n)| (e.atan2(n), ic.azimuth_sigma_deg.to_radians()));
        let heading = fix
            .heading_deg
            .filter(|h| h.is_finite())
            .map(|h| (h.to_radians(), 1f64.to_radians()));
        let mag = self
            .last_mag
            .filter(|m| t - m.t < 2.0 && self.cfg.uses_mag() && moving_s >= ic.mag_fallback_after_s)
            .map(|m| {
                (
                    m.azimuth_rad,
                    m.sigma_rad.max(ic.mag_azimuth_sigma_deg.to_radians()),
                )
            });
        let Some((az, az_sigma)) = course.or(heading).or(mag) else {
            return;
        };
        let lat = fix.lat_deg.to_radians();
        let (s_n, s_e, s_h) = gnss_update::sigmas(&self.cfg.gnss, &fix);

        // Gyro bias: standstill estimate, else restored, else zero.
        let mut bias_sigma = ic.gyro_bias_sigma_rps;
        self.corr = RissCorrections::default();
        if let Some(b) = self.restored.gyro_bias_rps.filter(|b| b.is_finite()) {
            self.corr.gyro_bias_rps = b;
            bias_sigma = self
                .restored
                .gyro_bias_sigma_rps
                .filter(|s| s.is_finite() && *s > 0.0)
                .unwrap_or(bias_sigma)
                .max(1e-5);
        }
        if let Some(k) = self.restored.odo_scale.filter(|k| (0.8..1.2).contains(k)) {
            self.corr.odo_scale = k;
        }
        let mut gyro_scale_sigma = ic.gyro_scale_sigma;
        if let Some(g) = self.restored.gyro_scale.filter(|g| (0.8..1.2).contains(g)) {
            self.corr.gyro_scale = g;
            if let Some(sg) = self
                .restored
                .gyro_scale_sigma
                .filter(|s| s.is_finite() && *s > 0.0)
            {
                gyro_scale_sigma = sg.max(1e-4);
            }
        }
        if ic.bias_from_standstill {
            if let Some(b) = self.last_standstill_bias(lat) {
                self.corr.gyro_bias_rps = b.0;
                bias_sigma = b.1.max(self.cfg.stops.zaru_min_sigma_rps);
            }
        }
        let scale_sigma = match self
            .restored
            .odo_scale_sigma
            .filter(|s| s.is_finite() && *s > 0.0)
        {
            Some(s) if self.restored.odo_scale.is_some() => s.max(1e-4),
            _ => ic.odo_scale_sigma,
        };

        let mut state = RissState {
            lat_rad: lat,
            lon_rad: fix.lon_deg.to_radians(),
            height_m: fix
                .alt_hae_m
                .or(fix.alt_msl_m)
                .filter(|h| h.is_finite())
                .unwrap_or(0.0),
            azimuth_rad: earth::wrap_2pi(az),
            v_od: v_od * self.corr.odo_scale,
            ..RissState::default()
        };
        let g = earth::gravity(lat, state.height_m);
        let a_od = self.odo.a_od() * self.corr.odo_scale;
        state.pitch_rad =
            super::riss::pitch_from_accel(self.f_y.get(), a_od, g, self.cfg.riss.max_tilt_rad);
        state.roll_rad = super::riss::roll_from_accel(
            self.f_x.get(),
            state.v_od,
            w - self.corr.gyro_bias_rps,
            state.pitch_rad,
            g,
            self.cfg.riss.roll_compensation,
            self.cfg.riss.max_tilt_rad,
        );
        // The fix is the antenna; start the reference point under it.
        let p = gnss_update::reference_point(&self.cfg.gnss, &fix, &state);
        state.lat_rad = p.lat_rad;
        state.lon_rad = p.lon_rad;
        if let Some(h) = p.height_m {
            state.height_m = h;
        }
        let mut riss = Riss::new(state, self.cfg.riss);
        riss.refresh_velocity();
        // Carry the fix forward to now along the initial heading.
        let lead = (t - t_fix).max(0.0);
        let rm_h = r_m(lat) + riss.state.height_m;
        let rn_h = (r_n(lat) + riss.state.height_m) * lat.cos();
        riss.state.lat_rad += lead * riss.state.v_n / rm_h;
        riss.state.lon_rad += lead * riss.state.v_e / rn_h;

        let sv = ic.velocity_sigma_mps.powi(2);
        let p0 = [
            (s_n / rm_h).powi(2),
            (s_e / rn_h).powi(2),
            s_h * s_h,
            sv,
            sv,
            sv,
            az_sigma * az_sigma,
            ic.a_od_sigma_mps2.powi(2),
            bias_sigma * bias_sigma,
            scale_sigma * scale_sigma,
            gyro_scale_sigma * gyro_scale_sigma,
            self.cfg.noise.mag_gm_sigma_rad.powi(2),
        ];
        self.ekf = Ekf::new(self.cfg.model, self.cfg.noise, &p0)
            .with_covariance_interval(self.cfg.ekf.interval_s(self.cfg.model));
        if !self.cfg.uses_mag() {
            self.ekf.freeze(idx::MAG);
        }
        self.ekf.set_gyro_arw(
            self.yaw
                .effective_arw(self.cfg.noise.gyro_arw_rad_per_sqrt_s),
        );
        self.mag_bias_rad = 0.0;
        self.history.clear();
        self.history.push(Stamped { t, s: riss.state });
        self.riss = Some(riss);
        self.stats.initialized_at = Some(t);
        self.last_gnss_accept_t = Some(t);
        self.pending_fix = None;
    }

    /// b_z = mean(ω_z) − ω_ie sin φ over the current or most recent standstill, with its σ.
    fn last_standstill_bias(&self, lat: f64) -> Option<(f64, f64)> {
        let (mean, sigma) = self
            .stand
            .whole_mean(self.yaw.quantization_rps(), self.yaw.correlation_s())?;
        (self.stand.duration_s() >= self.cfg.init.min_standstill_s)
            .then(|| (mean - OMEGA_IE * lat.sin(), sigma))
    }

    fn gnss_velocity_of(&self, fix: &GnssFix) -> Option<(f64, f64)> {
        gnss_update::velocity(&self.cfg.gnss, fix)
    }
}
