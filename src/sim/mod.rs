//! Trajectory and sensor simulator, and evaluation metrics against truth.
//!
//! `simulate` turns a [`scenario::Scenario`] into a truth trajectory on the WGS84 ellipsoid
//! ([`trajectory`]), the vehicle's sensor outputs with their error models ([`sensors`],
//! [`radar`]), and GNSS receiver epochs ([`gnss`]); [`output`] writes them as a candump log
//! (through the reference DBC, or a real car's DBCs with [`can_car`]), an NMEA log
//! ([`nmea_out`]), `truth.csv`, `outages.txt` and a manifest. CAN, truth and outages are on the
//! logger's clock, NMEA on GNSS time (they differ by the preset's `logger.clock_offset_s`). [`eval`] computes the thesis's metrics (spec §7.3) of solutions against truth, and
//! [`plot`] draws them. Everything is deterministic for a given seed.

pub mod can_car;
pub mod can_out;
pub mod car_conventions;
pub mod eval;
pub mod geo;
pub mod gnss;
pub mod nmea_out;
pub mod noise;
pub mod output;
pub mod plot;
pub mod radar;
pub mod scenario;
pub mod sensors;
pub mod soak;
pub mod trajectory;
pub mod truth;

use scenario::{Scenario, Sensors};
use sensors::{EarthField, ImuDraw, Record};
use trajectory::TruthSample;

/// Simulator and evaluator errors.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("scenario: {0}")]
    Scenario(String),
    #[error("{0}: {1}")]
    Io(String, #[source] std::io::Error),
    #[error("{0}: {1}")]
    Csv(String, String),
    #[error("DBC: {0}")]
    Dbc(String),
    #[error("evaluation: {0}")]
    Eval(String),
    #[error("plot: {0}")]
    Plot(String),
}

/// Everything a simulation produced, in memory.
pub struct SimOutput {
    pub scenario: Scenario,
    pub sensors: Sensors,
    pub start_unix: f64,
    pub truth: Vec<TruthSample>,
    /// Sensor records sorted by time.
    pub records: Vec<Record>,
    pub gnss: Vec<nmea_out::NmeaEpoch>,
    pub field: EarthField,
    pub imu: ImuDraw,
    pub wheel_scale: [f64; 4],
}

impl SimOutput {
    /// Unix time on the logger's clock (CAN frames, `truth.csv`, outages) of scenario time `t`;
    /// NMEA carries GNSS time, `start_unix + t`.
    pub fn logger_unix(&self, t: f64) -> f64 {
        self.start_unix + self.sensors.logger.clock_offset_s + t
    }

    /// How the logger stamps CAN frames.
    pub fn stamping(&self) -> can_out::Stamping {
        can_out::Stamping {
            jitter_s: self.sensors.logger.can_jitter_s,
            seed: self.scenario.seed,
        }
    }
}

/// Stream id of the route generator.
const S_ROUTE: u64 = 1;

/// Runs a scenario. `preset` and `seed` override the file's values when given.
pub fn simulate(
    scn: &Scenario,
    preset: Option<&str>,
    seed: Option<u64>,
) -> Result<SimOutput, SimError> {
    let mut scenario = scn.clone();
    if let Some(s) = seed {
        scenario.seed = s;
    }
    let sensors = Sensors::from_table(&scenario.sensors, preset)?;
    if let Some(rx) = &sensors.gnss {
        rx.apply(&mut scenario.gnss);
    }
    if let Some(p) = preset {
        scenario
            .sensors
            .insert("preset".into(), toml::Value::String(p.to_string()));
    }
    let start_unix = scenario.start_unix()?;
    let seed = scenario.seed;
    let mut route_rng = noise::stream(seed, S_ROUTE);
    let traj = trajectory::generate(
        &scenario.start,
        &scenario.route,
        &scenario.vehicle,
        &mut route_rng,
    );
    let truth = traj.samples;
    let date = chrono::DateTime::from_timestamp(start_unix as i64, 0).unwrap_or_default();
    use chrono::Datelike;
    let field = EarthField::wmm(
        scenario.start.lat_deg,
        scenario.start.lon_deg,
        scenario.start.height_m,
        date.year(),
        date.ordinal() as u16,
    )
    .ok_or_else(|| {
        SimError::Scenario("world magnetic model rejected the start position/date".into())
    })?;
    let mut records = Vec::new();
    let imu = sensors::imu(&truth, &sensors, &scenario.vehicle, seed, &mut records);
    let wheel_scale = sensors::wheels(&truth, &sensors, &scenario.vehicle, seed, &mut records);
    sensors::magnetometer(&truth, &sensors, &field, seed, &mut records);
    radar::radar(&truth, &scenario.radar, seed, &mut records);
    // Stable sort: same-time records keep their generation order (deterministic output).
    records.sort_by(|a, b| a.t.total_cmp(&b.t));
    let gnss = gnss::gnss(&truth, &scenario.gnss, start_unix, seed);
    Ok(SimOutput {
        scenario,
        sensors,
        start_unix,
        truth,
        records,
        gnss,
        field,
        imu,
        wheel_scale,
    })
}
