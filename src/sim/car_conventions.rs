//! The CAN conventions of real cars — which message and signal carries each sensor and which
//! way its axis points — as a fixed table for the simulator's car encoder ([`super::can_car`]).
//!
//! The table is deliberately not derived from `config/vehicles/*.toml`: a replay test that
//! encodes frames with the profile's own signs can never find a wrong sign in that profile.
//! Each entry states its evidence; the signs marked "measured" were fitted on the real drive in
//! `shared/fixtures/real/rav4_comma2k19` by `bench/real/measure.py` (against comma's reference
//! trajectory, not against canav), the others cite the source they come from.

/// One physical quantity's signal: DBC value = `sign` × canav's quantity (canav body frame:
/// x right, y forward, z up; yaw rate positive to the left, counter-clockwise from above).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Channel {
    pub message: &'static str,
    pub signal: &'static str,
    pub sign: f64,
}

/// The ACC radar's track messages (`{i}` = slot number).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadarTable {
    pub track_message: &'static str,
    pub score_message: &'static str,
    pub slots: u8,
    pub range: &'static str,
    /// Lateral offset; canav's quantity is positive to the right.
    pub lateral: &'static str,
    pub lateral_sign: f64,
    /// Range rate; canav's quantity is positive when opening.
    pub rel_speed: &'static str,
    pub rel_speed_sign: f64,
    pub valid: &'static str,
    pub new_track: &'static str,
    pub counter: &'static str,
    pub score: &'static str,
    /// Range written in an empty slot ("no object").
    pub empty_range_m: f64,
}

/// A car's bus layout and conventions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarTable {
    pub name: &'static str,
    /// DBCs relative to the repository root: powertrain (bus `can0`) and radar (`can1`).
    pub powertrain_dbc: &'static str,
    pub radar_dbc: &'static str,
    /// Yaw rate, deg/s.
    pub yaw_rate: Channel,
    /// Lateral acceleration, m/s² (canav: positive to the right).
    pub accel_lat: Channel,
    /// Longitudinal acceleration, m/s² (forward).
    pub accel_lon: Channel,
    /// Whether the car's longitudinal accelerometer reports gravity along the grade.
    pub accel_lon_includes_gravity: bool,
    /// The longitudinal accelerometer's message is sent once per this many yaw-rate frames.
    pub accel_lon_divider: u32,
    /// Wheel speeds in km/h: message and FL, FR, RL, RR signals.
    pub wheel_message: &'static str,
    pub wheels: [&'static str; 4],
    /// Vehicle speed (km/h), sent once per this many wheel-speed frames.
    pub speed: Channel,
    pub speed_divider: u32,
    /// Gear lever: message, signal, value for "drive", period s.
    pub gear: (&'static str, &'static str, f64, f64),
    pub radar: RadarTable,
}

/// Toyota RAV4 2017 (TSS-P), opendbc `toyota_rav4_2017_pt_generated.dbc` + `toyota_adas.dbc`.
///
/// Evidence (the real drive, 60 s of highway, `bench/real/measure.py`):
/// - `KINEMATICS.YAW_RATE` positive = left / counter-clockwise: over 1 s blocks it follows the
///   truth's course rate (CCW positive) with slope +0.81 and correlation +0.86 (measured).
/// - `KINEMATICS.ACCEL_Y` positive = to the RIGHT: against the centripetal acceleration v·ω
///   (which points left in a left turn) its slope is −0.99, correlation −0.83 (measured). So it
///   has canav's sign (+1), not ISO 8855's left-positive y.
/// - `ACCELEROMETER.ACCEL_X` positive = forward, gravity-free: ACCEL_X = 0.011 + 0.983·dv/dt
///   − 0.061·g·grade (measured; a specific force would have a coefficient of 1 on g·grade).
/// - Wheel speeds are unsigned km/h (0.9914 × the truth speed on average, measured); the gear
///   is `GEAR_PACKET.GEAR` = 0 ("D", the DBC's VAL_ table) throughout the drive (measured).
/// - Radar `REL_SPEED` positive = opening: stationary objects read −v (1481 valid tracks
///   within 1 m/s of −v, 12 within 1 m/s of +v; measured). `LAT_DIST` positive = right:
///   openpilot's Toyota radar interface negates it into its left-positive `yRel`; a straight
///   highway does not rotate the scene enough to confirm it on this drive (not measured).
/// - Rates: KINEMATICS and WHEEL_SPEEDS every 12.06 ms, ACCELEROMETER and SPEED every
///   24.12 ms (half), GEAR_PACKET about once a second (measured).
pub const TOYOTA_RAV4_2017: CarTable = CarTable {
    name: "toyota_rav4_2017",
    powertrain_dbc: "dbc/opendbc/toyota_rav4_2017_pt_generated.dbc",
    radar_dbc: "dbc/opendbc/toyota_adas.dbc",
    yaw_rate: Channel {
        message: "KINEMATICS",
        signal: "YAW_RATE",
        sign: 1.0,
    },
    accel_lat: Channel {
        message: "KINEMATICS",
        signal: "ACCEL_Y",
        sign: 1.0,
    },
    accel_lon: Channel {
        message: "ACCELEROMETER",
        signal: "ACCEL_X",
        sign: 1.0,
    },
    accel_lon_includes_gravity: false,
    accel_lon_divider: 2,
    wheel_message: "WHEEL_SPEEDS",
    wheels: [
        "WHEEL_SPEED_FL",
        "WHEEL_SPEED_FR",
        "WHEEL_SPEED_RL",
        "WHEEL_SPEED_RR",
    ],
    speed: Channel {
        message: "SPEED",
        signal: "SPEED",
        sign: 1.0,
    },
    speed_divider: 2,
    gear: ("GEAR_PACKET", "GEAR", 0.0, 1.0),
    radar: RadarTable {
        track_message: "TRACK_A_{i}",
        score_message: "TRACK_B_{i}",
        slots: 16,
        range: "LONG_DIST",
        lateral: "LAT_DIST",
        lateral_sign: 1.0,
        rel_speed: "REL_SPEED",
        rel_speed_sign: 1.0,
        valid: "VALID",
        new_track: "NEW_TRACK",
        counter: "COUNTER",
        score: "SCORE",
        empty_range_m: 255.0,
    },
};

/// Cars the simulator can encode for, by `canav sim --car` name.
pub const CARS: &[&CarTable] = &[&TOYOTA_RAV4_2017];

/// The table of a car by name.
pub fn car(name: &str) -> Option<&'static CarTable> {
    CARS.iter().copied().find(|c| c.name == name)
}
