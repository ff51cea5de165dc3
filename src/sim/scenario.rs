//! Scenario files (`config/scenarios/*.toml`): where the drive starts, the route, the vehicle,
//! the sensor error models (a named preset with per-field overrides), GNSS, radar and the
//! evaluation outages. Every field has a documented default so a scenario only states what it
//! changes.

use serde::{Deserialize, Serialize};
use std::path::Path;

use super::SimError;

/// A whole scenario.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Seed of every random stream (route generation, sensor noise, events).
    #[serde(default = "d_seed")]
    pub seed: u64,
    /// Start time, RFC 3339 UTC (e.g. "2017-08-21T21:00:00Z").
    #[serde(default = "d_start_utc")]
    pub start_utc: String,
    #[serde(default)]
    pub start: Start,
    #[serde(default)]
    pub route: Route,
    #[serde(default)]
    pub vehicle: Vehicle,
    /// Sensor error models; `preset` picks the base values, other keys override them.
    #[serde(default)]
    pub sensors: toml::Table,
    #[serde(default)]
    pub gnss: Gnss,
    #[serde(default)]
    pub radar: Radar,
    /// Evaluation outages: GNSS stays in the NMEA log; replay drops it in these windows.
    #[serde(default, rename = "outage")]
    pub outages: Vec<Window>,
}

fn d_seed() -> u64 {
    1
}
fn d_start_utc() -> String {
    "2017-08-21T21:00:00Z".into()
}

/// Initial pose.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Start {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Ellipsoidal height, m.
    pub height_m: f64,
    /// Clockwise from true north.
    pub azimuth_deg: f64,
}

impl Default for Start {
    fn default() -> Self {
        // Downtown Kingston, Ontario (the thesis's test area).
        Self {
            lat_deg: 44.2312,
            lon_deg: -76.4860,
            height_m: 60.0,
            azimuth_deg: 0.0,
        }
    }
}

/// A time window relative to the scenario start.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Window {
    pub start_s: f64,
    pub duration_s: f64,
}

/// Route description: an optional generated part followed by explicit segments.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Route {
    /// Stationary time at the start (gyro-bias initialization), s.
    pub initial_stop_s: f64,
    /// Generated urban grid, if any.
    pub urban_grid: Option<UrbanGrid>,
    /// Generated highway, if any (driven after the urban grid).
    pub highway: Option<Highway>,
    /// Explicit segments driven after the generated parts.
    #[serde(rename = "segment")]
    pub segments: Vec<Segment>,
    /// Stationary time at the end, s.
    pub final_stop_s: f64,
}

impl Default for Route {
    fn default() -> Self {
        Self {
            initial_stop_s: 60.0,
            urban_grid: None,
            highway: None,
            segments: Vec::new(),
            final_stop_s: 10.0,
        }
    }
}

/// Downtown driving: blocks, intersections with stops, left/right turns.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UrbanGrid {
    /// Number of blocks driven.
    pub blocks: usize,
    /// Block length range, m.
    pub block_m: [f64; 2],
    /// Street speed, km/h.
    pub speed_kph: f64,
    /// Probability of turning at an intersection (left or right, equally likely).
    pub turn_prob: f64,
    /// Probability of stopping at an intersection (light / stop sign).
    pub stop_prob: f64,
    /// Stop duration range, s.
    pub stop_s: [f64; 2],
    /// Turn radius range, m.
    pub turn_radius_m: [f64; 2],
    /// Probability per block of a short hill.
    pub hill_prob: f64,
    /// Largest grade of those hills, percent.
    pub max_grade_pct: f64,
    /// Probability per block of a steel bridge (magnetic disturbance).
    pub bridge_prob: f64,
}

impl Default for UrbanGrid {
    fn default() -> Self {
        Self {
            blocks: 30,
            block_m: [80.0, 180.0],
            speed_kph: 40.0,
            turn_prob: 0.5,
            stop_prob: 0.4,
            stop_s: [5.0, 35.0],
            turn_radius_m: [8.0, 15.0],
            hill_prob: 0.15,
            max_grade_pct: 6.0,
            bridge_prob: 0.03,
        }
    }
}

/// Highway driving: long straights, gentle curves, lane changes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Highway {
    pub length_km: f64,
    pub speed_kph: f64,
    /// Curve radius range, m.
    pub curve_radius_m: [f64; 2],
    /// Curve heading change range, deg.
    pub curve_angle_deg: [f64; 2],
    /// Lane changes per km.
    pub lane_changes_per_km: f64,
    /// Largest grade, percent.
    pub max_grade_pct: f64,
}

impl Default for Highway {
    fn default() -> Self {
        Self {
            length_km: 10.0,
            speed_kph: 105.0,
            curve_radius_m: [600.0, 2000.0],
            curve_angle_deg: [10.0, 45.0],
            lane_changes_per_km: 0.5,
            max_grade_pct: 3.0,
        }
    }
}

/// One explicit route segment.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Segment {
    /// Straight road.
    Straight {
        length_m: f64,
        speed_kph: f64,
        #[serde(default)]
        grade_pct: f64,
        /// Steel structure along this segment (magnetic disturbance).
        #[serde(default)]
        bridge: bool,
    },
    /// Constant-radius turn with clothoid-like transitions; `angle_deg` > 0 turns left.
    Turn {
        angle_deg: f64,
        radius_m: f64,
        #[serde(default = "d_turn_speed")]
        speed_kph: f64,
    },
    /// Full stop for `duration_s`.
    Stop { duration_s: f64 },
    /// Repeated stop-and-go (traffic jam): `cycles` × (drive `go_m` at `speed_kph`, stop `stop_s`).
    StopAndGo {
        cycles: usize,
        go_m: f64,
        stop_s: f64,
        speed_kph: f64,
    },
    /// Hill: ramps to `grade_pct` over `ramp_m`, holds, ramps back to level.
    Hill {
        length_m: f64,
        grade_pct: f64,
        speed_kph: f64,
        #[serde(default = "d_ramp")]
        ramp_m: f64,
    },
    /// Lane change by `offset_m` (> 0 to the left) over `length_m`.
    LaneChange {
        offset_m: f64,
        length_m: f64,
        speed_kph: f64,
    },
}

fn d_turn_speed() -> f64 {
    20.0
}
fn d_ramp() -> f64 {
    30.0
}

/// Vehicle geometry and dynamics.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vehicle {
    /// Track width, m.
    pub track_m: f64,
    /// Wheelbase, m (the IMU/reference point is the rear-axle centre).
    pub wheelbase_m: f64,
    pub max_accel_mps2: f64,
    pub max_decel_mps2: f64,
    /// Lateral-acceleration limit that caps the speed in turns.
    pub max_lat_accel_mps2: f64,
    /// Body roll per lateral acceleration (outward), deg per m/s².
    pub roll_per_lat_accel_deg: f64,
    /// Body pitch per longitudinal acceleration (nose up when accelerating), deg per m/s².
    pub pitch_per_lon_accel_deg: f64,
    /// Road roughness: specific-force vibration 1σ at 50 km/h, m/s² (scales with speed).
    pub vibration_mps2: f64,
}

impl Default for Vehicle {
    fn default() -> Self {
        Self {
            track_m: 1.6,
            wheelbase_m: 2.8,
            max_accel_mps2: 1.5,
            max_decel_mps2: 2.5,
            max_lat_accel_mps2: 2.5,
            roll_per_lat_accel_deg: 0.4,
            pitch_per_lon_accel_deg: 0.25,
            vibration_mps2: 0.05,
        }
    }
}

/// GNSS receiver error model and output.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Gnss {
    /// Output rate, Hz (1..=10).
    pub rate_hz: f64,
    /// Time-correlated (Gauss-Markov) horizontal error per axis, 1σ m.
    pub sigma_h_m: f64,
    /// Time-correlated vertical error, 1σ m.
    pub sigma_v_m: f64,
    /// Correlation time of those errors, s.
    pub tau_s: f64,
    /// White horizontal noise per axis, 1σ m.
    pub white_h_m: f64,
    /// White vertical noise, 1σ m.
    pub white_v_m: f64,
    /// Velocity noise per axis (Doppler), 1σ m/s.
    pub vel_sigma_mps: f64,
    /// Multipath bursts per hour (Poisson).
    pub multipath_per_hour: f64,
    /// Extra horizontal error during a burst, 1σ m per axis.
    pub multipath_sigma_m: f64,
    /// Mean burst duration, s.
    pub multipath_duration_s: f64,
    /// Mean number of satellites used.
    pub sats_mean: f64,
    /// Geoid separation N written in GGA (MSL = h − N), m.
    pub geoid_sep_m: f64,
    /// Antenna position in the body frame relative to the reference point, m.
    pub lever_arm_m: [f64; 3],
    /// Real signal loss (no fix in the NMEA log), relative to the start.
    #[serde(rename = "blackout")]
    pub blackouts: Vec<Window>,
    /// Spoofing-like position jumps.
    #[serde(rename = "jump")]
    pub jumps: Vec<Jump>,
}

impl Default for Gnss {
    fn default() -> Self {
        Self {
            rate_hz: 1.0,
            sigma_h_m: 1.0,
            sigma_v_m: 2.0,
            tau_s: 100.0,
            white_h_m: 0.3,
            white_v_m: 0.6,
            vel_sigma_mps: 0.05,
            multipath_per_hour: 4.0,
            multipath_sigma_m: 4.0,
            multipath_duration_s: 15.0,
            sats_mean: 10.0,
            geoid_sep_m: -35.0,
            lever_arm_m: [0.0, 0.0, 0.0],
            blackouts: Vec::new(),
            jumps: Vec::new(),
        }
    }
}

/// A position jump (spoofing-like) in the GNSS output.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Jump {
    pub start_s: f64,
    pub duration_s: f64,
    pub east_m: f64,
    pub north_m: f64,
}

/// ACC radar model.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Radar {
    pub enabled: bool,
    pub rate_hz: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Full horizontal field of view, deg.
    pub fov_deg: f64,
    pub range_sigma_m: f64,
    pub rel_speed_sigma_mps: f64,
    /// Lateral error of one object, 1σ: `lateral_sigma_m` + `lateral_sigma_per_m` × range, m,
    /// Gauss–Markov over the cycles with correlation time `lateral_noise_tau_s`. The real
    /// RAV4's radar (comma2k19 drive, world-fixed objects against comma's reference
    /// trajectory): 0.09 m at 30 m, 0.10 m at 50 m, 0.12 m at 70 m, lag-one correlation
    /// 0.6–0.9 at 20 Hz (the tracker smooths the bearing).
    pub lateral_sigma_m: f64,
    pub lateral_sigma_per_m: f64,
    pub lateral_noise_tau_s: f64,
    /// Bearing bias of one object's track, drawn once per object (from a stream of its own),
    /// 1σ, deg (0: none): its lateral error grows with its range, so a landmark's sideways
    /// drift is off by that bias times the distance driven past it. The real RAV4's radar
    /// (comma2k19 drive, `bench/real/radar_boresight.py`): sd 0.18°, 90 % interval
    /// −0.17..+0.33°, i.e. not established; the `real_car_highway` twin leaves it at 0.
    pub track_bearing_sigma_deg: f64,
    /// Radar position in the body frame, m (thesis: [0.005, 1.82, 0.01]).
    pub lever_arm_m: [f64; 3],
    /// Lead vehicle (ACC target) present.
    pub lead: bool,
    /// ACC time gap, s (the thesis assumes 1 s in urban congestion).
    pub time_gap_s: f64,
    /// Gap at standstill, m.
    pub standstill_gap_m: f64,
    /// Slow variation of the time gap (Gauss-Markov), 1σ s.
    pub gap_variation_s: f64,
    /// Probability that the lead track is missing in one cycle (track loss).
    pub lead_dropout_prob: f64,
    /// Mounting height (for the ground-reflection range R2 = h_r / sin(θ_3dB / 2)), m.
    pub mount_height_m: f64,
    pub beamwidth_deg: f64,
    /// Probability per cycle that the ground reflection appears as a track.
    pub clutter_prob: f64,
    /// Stationary roadside objects (poles, signs, posts) per km, both sides together.
    pub roadside_per_km: f64,
    /// Their lateral distance from the path, m (either side), and its spread (1σ).
    pub roadside_offset_m: f64,
    pub roadside_offset_sigma_m: f64,
    /// Parked cars per km (stationary, at the kerb).
    pub parked_per_km: f64,
    /// Lateral distance of parked cars from the path, m (either side).
    pub parked_offset_m: f64,
    /// Probability per cycle of one spurious (outlier) track.
    pub outlier_prob: f64,
    /// Full field of view near the radar, deg, within `near_range_m` (ACC radars have a wide
    /// short-range beam and a narrow long-range one).
    pub near_fov_deg: f64,
    pub near_range_m: f64,
    /// Other vehicles driving with the host (own and neighbouring lanes), kept in view.
    pub traffic_vehicles: usize,
    /// Lane width, m; traffic sits on lanes −1, 0, +1 around the host's.
    pub lane_width_m: f64,
    /// Share of the traffic on the left, own and right lane (normalised by the sum).
    pub lane_weights: [f64; 3],
    /// Relative speed spread of the traffic (fraction of the host speed, 1σ).
    pub traffic_speed_sigma: f64,
    /// Oncoming vehicles per km, on the left at `oncoming_offset_m`.
    pub oncoming_per_km: f64,
    pub oncoming_offset_m: f64,
    /// Probability per cycle that a multipath ghost of the lead (double bounce: twice its range
    /// and range rate) is reported.
    pub ghost_prob: f64,
    /// Probability per cycle that a seen stationary object is detected (tracks flicker and
    /// restart as on the real car).
    pub stationary_detect_prob: f64,
}

impl Default for Radar {
    fn default() -> Self {
        Self {
            enabled: true,
            rate_hz: 10.0,
            min_range_m: 0.5,
            max_range_m: 150.0,
            fov_deg: 18.0,
            range_sigma_m: 0.1,
            rel_speed_sigma_mps: 0.1,
            lateral_sigma_m: 0.05,
            lateral_sigma_per_m: 0.001,
            lateral_noise_tau_s: 0.5,
            track_bearing_sigma_deg: 0.0,
            lever_arm_m: [0.005, 1.82, 0.01],
            lead: true,
            time_gap_s: 1.0,
            standstill_gap_m: 3.0,
            gap_variation_s: 0.3,
            lead_dropout_prob: 0.03,
            mount_height_m: 0.5,
            beamwidth_deg: 8.5,
            clutter_prob: 0.5,
            roadside_per_km: 25.0,
            roadside_offset_m: 6.0,
            roadside_offset_sigma_m: 0.4,
            parked_per_km: 10.0,
            parked_offset_m: 3.8,
            outlier_prob: 0.02,
            near_fov_deg: 44.0,
            near_range_m: 30.0,
            traffic_vehicles: 4,
            lane_width_m: 3.7,
            lane_weights: [0.2, 0.4, 0.4],
            traffic_speed_sigma: 0.08,
            oncoming_per_km: 5.0,
            oncoming_offset_m: 3.7,
            ghost_prob: 0.02,
            stationary_detect_prob: 0.85,
        }
    }
}

// ----------------------------------------------------------------------------------------------
// Sensor presets

/// Vertical gyro error model.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Gyro {
    pub rate_hz: f64,
    /// Turn-on bias, 1σ of the constant drawn per run, deg/s (removed by stationary init).
    pub turn_on_bias_dps: f64,
    /// In-run bias instability: first-order Gauss-Markov 1σ, deg/s.
    pub bias_instability_dps: f64,
    /// Its correlation time, s.
    pub bias_tau_s: f64,
    /// Angle random walk, deg/√h.
    pub arw_dph: f64,
    /// Scale-factor error, 1σ fraction of the rate.
    pub scale_factor: f64,
    /// Output quantization step, deg/s (0 = none beyond the CAN resolution).
    pub quant_dps: f64,
    /// A point of the quantizer's grid, deg/s: the grid is `quant_origin_dps + k·quant_dps`
    /// (a DBC offset that is not a multiple of the factor puts "zero" off the grid).
    #[serde(default)]
    pub quant_origin_dps: f64,
    /// The car's own zero offset, deg/s: added to every sample of every run (unlike the
    /// turn-on bias, which is drawn per run around it).
    #[serde(default)]
    pub zero_offset_dps: f64,
}

/// Horizontal accelerometer pair error model.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Accel {
    /// Turn-on bias, 1σ per axis, m/s².
    pub bias_mps2: f64,
    /// In-run bias Gauss-Markov 1σ, m/s², and correlation time, s.
    pub bias_instability_mps2: f64,
    pub bias_tau_s: f64,
    /// White noise per sample at the gyro/accel rate, 1σ m/s².
    pub noise_mps2: f64,
    /// Scale-factor error, 1σ fraction.
    pub scale_factor: f64,
    pub quant_mps2: f64,
    /// The longitudinal output contains gravity (a specific force, f = a + g·sin θ, as a
    /// strapdown accelerometer measures). `false`: the ECU reports the kinematic acceleration
    /// dv/dt, gravity removed, as Toyota's ACCELEROMETER.ACCEL_X does.
    #[serde(default = "d_true")]
    pub lon_gravity: bool,
}

fn d_true() -> bool {
    true
}

/// The data logger's clock and the bus timing as a logger sees them.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Logger {
    /// Logger clock − GNSS time, s. CAN frames and `truth.csv` are stamped with the logger
    /// clock, NMEA with GNSS time (a logger whose clock was set from received fixes runs
    /// behind GNSS time by the receiver's output latency).
    pub clock_offset_s: f64,
    /// CAN timestamp jitter (USB/driver batching), 1σ s; each message's stamps stay in order.
    pub can_jitter_s: f64,
}

/// A receiver's error model carried by a preset: when present it replaces the scenario's
/// `[gnss]` error fields (route-specific keys — blackouts, jumps, geoid, satellites — stay
/// the scenario's). Override single values with `[sensors.gnss]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Receiver {
    pub rate_hz: f64,
    pub sigma_h_m: f64,
    pub sigma_v_m: f64,
    pub tau_s: f64,
    pub white_h_m: f64,
    pub white_v_m: f64,
    pub vel_sigma_mps: f64,
    pub multipath_per_hour: f64,
    pub lever_arm_m: [f64; 3],
}

impl Receiver {
    /// Writes this model's values into a scenario's GNSS section.
    pub fn apply(&self, g: &mut Gnss) {
        g.rate_hz = self.rate_hz;
        g.sigma_h_m = self.sigma_h_m;
        g.sigma_v_m = self.sigma_v_m;
        g.tau_s = self.tau_s;
        g.white_h_m = self.white_h_m;
        g.white_v_m = self.white_v_m;
        g.vel_sigma_mps = self.vel_sigma_mps;
        g.multipath_per_hour = self.multipath_per_hour;
        g.lever_arm_m = self.lever_arm_m;
    }
}

/// Wheel-speed sensors (ESC).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Wheel {
    pub rate_hz: f64,
    /// Common tyre-radius scale factor: reported = true × (1 + scale_factor).
    pub scale_factor: f64,
    /// Per-wheel radius spread, 1σ fraction.
    pub wheel_spread: f64,
    /// Speed noise per sample, 1σ km/h.
    pub noise_kph: f64,
    pub quant_kph: f64,
    /// Measurement latency (the frame carries the speed of `latency_s` earlier), s.
    pub latency_s: f64,
    /// Below this speed the sensor reads 0, km/h.
    pub cutoff_kph: f64,
}

/// Magnetometer and compass.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Mag {
    pub rate_hz: f64,
    /// Hard iron (vehicle permanent field) in the body frame, µT.
    pub hard_iron_ut: [f64; 3],
    /// Soft-iron matrix, row-major (identity = none).
    pub soft_iron: [f64; 9],
    pub noise_ut: f64,
    pub quant_ut: f64,
    /// Passing trucks per hour: short bell-shaped horizontal disturbances.
    pub trucks_per_hour: f64,
    pub truck_ut: f64,
    /// Rail crossings per hour: short, mostly vertical spikes.
    pub rails_per_hour: f64,
    pub rail_ut: f64,
    /// Amplitude of the slowly varying field on steel bridges (route segments flagged `bridge`), µT.
    pub bridge_ut: f64,
    /// Compass module: heading noise 1σ and resolution, deg.
    pub compass_noise_deg: f64,
    pub compass_quant_deg: f64,
}

/// The full sensor set, after the preset and overrides are merged.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    pub preset: String,
    pub gyro: Gyro,
    pub accel: Accel,
    pub wheel: Wheel,
    pub mag: Mag,
    #[serde(default)]
    pub logger: Logger,
    /// Receiver model of the preset (see [`Receiver`]); `None` = the scenario's `[gnss]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gnss: Option<Receiver>,
}

const G0: f64 = 9.80665;

fn default_wheel() -> Wheel {
    Wheel {
        rate_hz: 50.0,
        scale_factor: 0.01,
        wheel_spread: 0.002,
        noise_kph: 0.05,
        quant_kph: 0.01,
        latency_s: 0.02,
        cutoff_kph: 0.5,
    }
}

/// Name of the preset measured on a real car.
pub const REAL_CAR: &str = "real-car";

/// A production car and its logger, as measured on the real drive of
/// `shared/fixtures/real/rav4_comma2k19` (Toyota RAV4 2017, u-blox at 10 Hz, comma's
/// INS/GNSS/vision reference as truth) with `bench/real/measure.py`. Every figure below comes
/// from that script's output (`bench/real/measured.json`) unless marked as a choice; the drive
/// is 60 s long, so slow processes (bias wander, GNSS drift beyond ~10 s) are bounded by what
/// 60 s can show.
fn real_car() -> Sensors {
    Sensors {
        preset: REAL_CAR.to_string(),
        gyro: Gyro {
            // KINEMATICS.YAW_RATE comes at 83 Hz (period 12.06 ms); 100 Hz is the nearest rate
            // that divides the truth rate.
            rate_hz: 100.0,
            // Mean of YAW_RATE − truth course rate over the drive: −0.403 °/s (10 s blocks:
            // −0.370 … −0.424). The zero offset is the car's; the turn-on spread around it is a
            // choice (another start of the same car).
            zero_offset_dps: -0.40,
            turn_on_bias_dps: 0.02,
            // Standard deviation of the six 10 s block biases: 0.018 °/s. Its correlation time
            // is not measurable in 60 s (the blocks drift within the drive): a choice of 100 s.
            bias_instability_dps: 0.02,
            bias_tau_s: 100.0,
            // Sample spread within 0.5 s windows is 0.12 °/s after 0.244 °/s quantization
            // (0.07 °/s of it); ~0.1 °/s white at 100 Hz = 0.6 °/√h.
            arw_dph: 0.6,
            scale_factor: 0.01,
            // Observed values are exactly −0.072 + k·0.244 (the DBC's factor 0.244 with offset
            // −125 puts raw 512 at −0.072 °/s).
            quant_dps: 0.244,
            quant_origin_dps: -0.072,
        },
        accel: Accel {
            // ACCEL_Y − (−v·ω): mean −0.075 m/s²; ACCEL_X fit: 0.011 + 0.983·dv/dt.
            bias_mps2: 0.05,
            bias_instability_mps2: 0.01,
            bias_tau_s: 300.0,
            // Sample spread within 0.5 s windows: 0.14 m/s² (ACCEL_X), 0.12 (ACCEL_Y); the
            // vehicle's vibration term adds to this.
            noise_mps2: 0.12,
            scale_factor: 0.02,
            // ACCEL_X steps of 0.005 m/s² in the log.
            quant_mps2: 0.005,
            // ACCEL_X = 0.011 + 0.983·dv/dt − 0.061·g·grade: no gravity term.
            lon_gravity: false,
        },
        wheel: Wheel {
            // WHEEL_SPEEDS at 83 Hz; see the gyro's rate.
            rate_hz: 100.0,
            // Wheel / truth speed: FL 0.9923, FR 0.9923, RL 0.9906, RR 0.9902 (mean 0.9914,
            // sd over wheels 0.0009).
            scale_factor: -0.0086,
            wheel_spread: 0.001,
            noise_kph: 0.05,
            quant_kph: 0.01,
            latency_s: 0.02,
            cutoff_kph: 0.5,
        },
        mag: default_mag(),
        logger: Logger {
            // The raw fixes fit the truth best when shifted by −85 ms (RMSE 0.41 m, 1.55 m as
            // stamped): the logger clock runs 85 ms behind GNSS time.
            clock_offset_s: -0.085,
            // KINEMATICS / WHEEL_SPEEDS stamps scatter around a regular 12.06 ms grid with
            // 2.9 ms standard deviation (5–95 %: −4.1 … +4.9 ms).
            can_jitter_s: 0.0029,
        },
        gnss: Some(Receiver {
            rate_hz: 10.0,
            // Fix − truth after the clock shift, lever arm removed: 0.096 m (east) and 0.128 m
            // (north) standard deviation; the lag-0.1 s correlation of 0.72–0.79 leaves ~25 % of
            // the variance white (0.0001′ NMEA resolution and noise). Their 1/e correlation lags,
            // 4.1 s and 6.3 s, are biased low on a 50 s window (the window mean is removed):
            // the twin measured the same way reads 3.9 s on average with τ = 5 s and 6.3 s with
            // τ = 8 s (6 seeds each), hence τ = 7 s.
            sigma_h_m: 0.10,
            tau_s: 7.0,
            white_h_m: 0.06,
            // GGA height − truth height: +1.06 m mean, 0.36 m standard deviation.
            sigma_v_m: 0.35,
            white_v_m: 0.15,
            // RMC speed − truth speed: 0.073 m/s standard deviation.
            vel_sigma_mps: 0.07,
            // Open highway: no multipath episode in the log.
            multipath_per_hour: 0.0,
            // Mean fix − truth after the clock shift: 0.38 m to the left of the track, 0.01 m
            // along it, 1.06 m up. One heading only, so a constant receiver bias and a lever
            // arm cannot be told apart; modelled as the antenna position.
            lever_arm_m: [-0.38, 0.0, 1.06],
        }),
    }
}

fn default_mag() -> Mag {
    Mag {
        rate_hz: 50.0,
        hard_iron_ut: [8.0, -5.0, 15.0],
        soft_iron: [1.06, 0.03, 0.0, 0.03, 0.95, 0.0, 0.0, 0.0, 1.0],
        noise_ut: 0.2,
        quant_ut: 0.092,
        trucks_per_hour: 20.0,
        truck_ut: 6.0,
        rails_per_hour: 2.0,
        rail_ut: 15.0,
        bridge_ut: 25.0,
        compass_noise_deg: 1.0,
        compass_quant_deg: 1.0,
    }
}

impl Sensors {
    /// Built-in presets: `xbow` (Crossbow IMU300CC-100, spec §7.1 / thesis Table 4.2), `vti`
    /// (VTI SCC1300-D04), `automotive` (production ESC yaw-rate/acceleration cluster),
    /// `real-car` (a production car as a logger records it, measured on the real RAV4 drive:
    /// see [`real_car`]).
    /// Where the thesis gives no figure (bias instability, accelerometer noise) the values are
    /// datasheet-typical for the class of part.
    pub fn preset(name: &str) -> Option<Sensors> {
        if name == REAL_CAR {
            return Some(real_car());
        }
        let (gyro, accel) = match name {
            "xbow" => (
                // IMU300CC-100 datasheet: bias < ±2 °/s (over temperature), resolution
                // < 0.025 °/s; the in-run Gauss-Markov drift (thermal, cabin warm-up) is our choice.
                Gyro {
                    rate_hz: 100.0,
                    turn_on_bias_dps: 2.0,
                    bias_instability_dps: 0.05,
                    bias_tau_s: 600.0,
                    arw_dph: 2.22,
                    scale_factor: 0.01,
                    quant_dps: 0.025,
                    quant_origin_dps: 0.0,
                    zero_offset_dps: 0.0,
                },
                Accel {
                    bias_mps2: 0.030 * G0,
                    bias_instability_mps2: 0.002 * G0,
                    bias_tau_s: 300.0,
                    noise_mps2: 0.03,
                    scale_factor: 0.01,
                    quant_mps2: 0.0,
                    lon_gravity: true,
                },
            ),
            "vti" => (
                // SCC1300-D04: a much more stable gyro than the IMU300 (bias instability of a
                // few °/h in the datasheet); in-run drift 0.005 °/s (18 °/h) over 10 min.
                Gyro {
                    rate_hz: 20.0,
                    turn_on_bias_dps: 1.5,
                    bias_instability_dps: 0.005,
                    bias_tau_s: 600.0,
                    arw_dph: 0.86,
                    scale_factor: 0.02,
                    quant_dps: 0.0,
                    quant_origin_dps: 0.0,
                    zero_offset_dps: 0.0,
                },
                Accel {
                    bias_mps2: 0.070 * G0,
                    bias_instability_mps2: 0.002 * G0,
                    bias_tau_s: 300.0,
                    noise_mps2: 0.02,
                    scale_factor: 0.01,
                    quant_mps2: 0.0,
                    lon_gravity: true,
                },
            ),
            "automotive" => (
                Gyro {
                    rate_hz: 100.0,
                    turn_on_bias_dps: 0.5,
                    bias_instability_dps: 0.1,
                    bias_tau_s: 600.0,
                    arw_dph: 0.6,
                    scale_factor: 0.02,
                    quant_dps: 0.1,
                    quant_origin_dps: 0.0,
                    zero_offset_dps: 0.0,
                },
                Accel {
                    bias_mps2: 0.1,
                    bias_instability_mps2: 0.02,
                    bias_tau_s: 600.0,
                    noise_mps2: 0.05,
                    scale_factor: 0.02,
                    quant_mps2: 0.01,
                    lon_gravity: true,
                },
            ),
            _ => return None,
        };
        Some(Sensors {
            preset: name.to_string(),
            gyro,
            accel,
            wheel: default_wheel(),
            mag: default_mag(),
            logger: Logger::default(),
            gnss: None,
        })
    }

    /// The preset named in `table["preset"]` (default `xbow`) with the table's other keys
    /// merged over it, one level deep per sensor (`[sensors.gyro] arw_dph = 1.0`).
    pub fn from_table(
        table: &toml::Table,
        preset_override: Option<&str>,
    ) -> Result<Sensors, SimError> {
        let name = match preset_override {
            Some(p) => p.to_string(),
            None => match table.get("preset") {
                Some(toml::Value::String(s)) => s.clone(),
                Some(_) => {
                    return Err(SimError::Scenario("sensors.preset must be a string".into()))
                }
                None => "xbow".to_string(),
            },
        };
        let base = Sensors::preset(&name).ok_or_else(|| {
            SimError::Scenario(format!(
                "unknown sensor preset `{name}` (xbow, vti, automotive, real-car)"
            ))
        })?;
        let mut merged =
            toml::Table::try_from(&base).map_err(|e| SimError::Scenario(e.to_string()))?;
        for (k, v) in table {
            if k == "preset" {
                continue;
            }
            match (merged.get_mut(k), v) {
                (Some(toml::Value::Table(dst)), toml::Value::Table(src)) => {
                    for (kk, vv) in src {
                        if !dst.contains_key(kk) {
                            return Err(SimError::Scenario(format!(
                                "unknown key sensors.{k}.{kk}"
                            )));
                        }
                        dst.insert(kk.clone(), vv.clone());
                    }
                }
                _ => {
                    return Err(SimError::Scenario(format!(
                        "unknown or malformed key sensors.{k}"
                    )))
                }
            }
        }
        let s: Sensors = merged
            .try_into()
            .map_err(|e: toml::de::Error| SimError::Scenario(e.to_string()))?;
        s.validate()?;
        Ok(s)
    }

    fn validate(&self) -> Result<(), SimError> {
        let rates = [self.gyro.rate_hz, self.wheel.rate_hz, self.mag.rate_hz];
        for r in rates {
            if !(r.is_finite() && r > 0.0 && r <= 200.0 && (200.0 / r).fract().abs() < 1e-9) {
                return Err(SimError::Scenario(format!(
                    "sensor rate {r} Hz must divide 200 Hz"
                )));
            }
        }
        Ok(())
    }
}

impl Scenario {
    pub fn from_file(path: &Path) -> Result<Scenario, SimError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SimError::Io(path.display().to_string(), e))?;
        Scenario::parse(&text)
    }

    pub fn parse(text: &str) -> Result<Scenario, SimError> {
        let s: Scenario = toml::from_str(text).map_err(|e| SimError::Scenario(e.to_string()))?;
        s.validate()?;
        Ok(s)
    }

    /// Start time as Unix seconds.
    pub fn start_unix(&self) -> Result<f64, SimError> {
        let t = chrono::DateTime::parse_from_rfc3339(&self.start_utc)
            .map_err(|e| SimError::Scenario(format!("start_utc `{}`: {e}", self.start_utc)))?;
        Ok(t.timestamp() as f64 + f64::from(t.timestamp_subsec_nanos()) * 1e-9)
    }

    fn validate(&self) -> Result<(), SimError> {
        let bad = |m: String| Err(SimError::Scenario(m));
        let (lat, lon) = (self.start.lat_deg, self.start.lon_deg);
        if lat.is_nan() || lat.abs() >= 85.0 || lon.is_nan() || lon.abs() > 180.0 {
            return bad("start.lat_deg must be within ±85° and lon_deg within ±180°".into());
        }
        if !(self.gnss.rate_hz >= 1.0
            && self.gnss.rate_hz <= 10.0
            && (200.0 / self.gnss.rate_hz).fract() == 0.0)
        {
            return bad("gnss.rate_hz must be 1, 2, 4, 5, 8 or 10".into());
        }
        if !(self.radar.rate_hz > 0.0 && (200.0 / self.radar.rate_hz).fract() == 0.0) {
            return bad("radar.rate_hz must divide 200 Hz".into());
        }
        for w in self.outages.iter().chain(self.gnss.blackouts.iter()) {
            if !(w.start_s >= 0.0 && w.duration_s > 0.0) {
                return bad(format!("bad window {w:?}"));
            }
        }
        self.start_unix()?;
        Ok(())
    }
}
