//! The vehicle profile file (TOML): buses, their DBC files, and which DBC signals carry which
//! navigation measurement, with unit, sign and scale.
//!
//! A profile is data only; [`super::VehicleDecoder`] resolves it against the DBCs. Everything a
//! user needs to adapt canav to another car lives here, so no code change is needed for a new car.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::VehicleError;

/// A whole vehicle profile, as read from `config/vehicles/*.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleProfile {
    pub vehicle: VehicleInfo,
    /// The CAN buses this car exposes to canav.
    #[serde(rename = "bus")]
    pub buses: Vec<BusProfile>,
    /// Individual wheel speeds (preferred odometer source).
    pub wheel_speeds: Option<WheelSpeedsMap>,
    /// A single vehicle-speed signal (used when no wheel speeds are mapped).
    pub vehicle_speed: Option<SignalMap>,
    /// Vertical gyro, or a yaw rate derived from the rear-wheel speed difference.
    pub yaw_rate: Option<YawRateMap>,
    /// Forward specific force f_y.
    pub accel_lon: Option<SignalMap>,
    /// Transversal (right-positive) specific force f_x.
    pub accel_lat: Option<SignalMap>,
    pub magnetometer: Option<MagnetometerMap>,
    pub compass: Option<CompassMap>,
    pub radar: Option<RadarMap>,
    /// Where the GNSS antenna sits on the car.
    pub gnss: Option<GnssMap>,
    /// Selected gear: gives the sign of the wheel speeds (which are magnitudes on most cars).
    pub gear: Option<GearMap>,
    /// Directory the profile was read from; relative DBC paths resolve against it.
    #[serde(skip)]
    pub base_dir: PathBuf,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleInfo {
    pub name: String,
    #[serde(default)]
    pub notes: String,
    /// Rear track width, metres (needed for a wheel-differential yaw rate).
    pub track_width_m: Option<f64>,
}

/// One CAN bus: the interface name as candump/SocketCAN shows it, and the DBC describing it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusProfile {
    pub name: String,
    pub dbc: PathBuf,
    #[serde(default)]
    pub role: String,
}

fn one() -> f64 {
    1.0
}

/// One DBC signal that becomes one scalar measurement.
///
/// The physical value from the DBC is converted from its declared unit (or `unit`, when the DBC
/// leaves the unit empty or states it wrongly) into SI, then multiplied by `sign * scale` and
/// `offset` is added (in SI). Sign and scale exist because DBC conventions differ from canav's
/// (x right, y forward, z up, yaw positive to the left).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalMap {
    pub bus: String,
    pub message: String,
    pub signal: String,
    pub unit: Option<String>,
    #[serde(default = "one")]
    pub sign: f64,
    #[serde(default = "one")]
    pub scale: f64,
    #[serde(default)]
    pub offset: f64,
    /// Accelerometers only: whether the signal is specific force (includes gravity, as a raw
    /// MEMS sensor) or kinematic acceleration (gravity removed by the ECU, as Toyota's
    /// ACCELEROMETER.ACCEL_X). Default true. With `false` pitch comes from the GNSS height rate,
    /// never from this sensor.
    pub gravity: Option<bool>,
}

/// The gear selector signal and which of its values mean reverse.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearMap {
    pub bus: String,
    pub message: String,
    pub signal: String,
    /// The DBC value name (VAL_) of reverse, e.g. "R".
    pub reverse: Option<String>,
    /// Or the raw values that mean reverse.
    #[serde(default)]
    pub reverse_values: Vec<i64>,
}

/// Four wheel-speed signals of one message (any of them may be absent).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelSpeedsMap {
    pub bus: String,
    pub message: String,
    pub fl: Option<String>,
    pub fr: Option<String>,
    pub rl: Option<String>,
    pub rr: Option<String>,
    pub unit: Option<String>,
    /// Tyre-radius correction (1.0 = DBC speeds are right).
    #[serde(default = "one")]
    pub scale: f64,
}

/// Where the yaw rate comes from.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum YawRateMap {
    Signal(SignalMap),
    /// ω = (v_RR − v_RL) / track_width for cars whose DBC has no yaw-rate signal. Uses the mapped
    /// rear wheel speeds and `vehicle.track_width_m`.
    WheelDifferential {
        from: WheelDifferential,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WheelDifferential {
    WheelDifferential,
}

/// A three-axis magnetometer; each axis is a [`SignalMap`] already oriented into the body frame
/// (x right, y forward, z up) by its sign.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MagnetometerMap {
    pub x: SignalMap,
    pub y: SignalMap,
    pub z: SignalMap,
}

/// A compass heading signal.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompassMap {
    #[serde(flatten)]
    pub signal: SignalMap,
    /// true = the heading is already true north; false = magnetic (declination applied by canav).
    #[serde(default)]
    pub is_true: bool,
}

/// ACC radar tracks: either one message per track slot, or one message whose `slot_signal`
/// (typically the multiplexor) says which slot a frame carries.
///
/// `message` and `score_message` may contain `{i}`, expanded for every slot in `slots`
/// (e.g. `TRACK_A_{i}` with slots 0..=15 gives TRACK_A_0 .. TRACK_A_15).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadarMap {
    pub bus: String,
    pub message: String,
    /// First and last slot number, inclusive.
    #[serde(default)]
    pub slots: Option<[u16; 2]>,
    /// Signal holding the slot number when all slots share one message.
    pub slot_signal: Option<String>,
    pub range: String,
    pub lateral: String,
    /// Multiplier bringing the lateral signal to right-positive.
    #[serde(default = "one")]
    pub lateral_sign: f64,
    pub rel_speed: Option<String>,
    pub valid: Option<String>,
    /// Raw value of `valid` that means valid (default 1).
    #[serde(default = "one")]
    pub valid_value: f64,
    /// A flag signal that marks a track as new this cycle (its first range is unreliable).
    pub new_track: Option<String>,
    /// Signal of the track message that numbers the radar scan (every frame of one scan
    /// carries the same value, e.g. toyota_adas.dbc's `COUNTER`): the decoder groups a cycle
    /// by it, so slots sent out of order are not split across cycles. Without it a cycle ends
    /// when every slot of `slots` has come, a slot repeats, or the frames pause.
    pub cycle_counter: Option<String>,
    /// Message carrying `score` (default: the track message itself).
    pub score_message: Option<String>,
    pub score: Option<String>,
    /// Ranges at or beyond this are the radar's "no object" marker.
    pub max_range_m: Option<f64>,
    /// Radar position ahead of / right of the navigation reference point (rear-axle
    /// centre), m (radar aiding, `nav::radar`).
    pub mount_forward_m: Option<f64>,
    pub mount_right_m: Option<f64>,
    /// What `rel_speed` measures: "range-rate" (Doppler) or "longitudinal".
    pub rel_speed_kind: Option<crate::nav::radar::RelSpeedKind>,
    /// True relative speed = scale × decoded (start of the online calibration).
    pub rel_speed_scale: Option<f64>,
    /// 1σ of the radar's per-object bearing bias, degrees (constant along a track, independent
    /// between tracks; measured against a reference trajectory, e.g. `bench/real/radar_boresight.py`).
    pub track_bearing_sigma_deg: Option<f64>,
}

/// `[gnss]`: the antenna's position relative to the navigation reference point (rear-axle
/// centre), body frame, m. The receiver reports the antenna; the navigator moves each fix to
/// the reference point with the current attitude.
#[derive(Debug, Clone, Copy, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssMap {
    #[serde(default)]
    pub antenna_right_m: f64,
    #[serde(default)]
    pub antenna_forward_m: f64,
    #[serde(default)]
    pub antenna_up_m: f64,
}

impl VehicleProfile {
    /// What the profile says about where its sensors sit (radar mounting and relative-speed
    /// meaning, GNSS antenna), into the navigator's configuration.
    pub fn apply_mounting(&self, cfg: &mut crate::nav::NavConfig) {
        self.apply_radar_geometry(&mut cfg.radar);
        if let Some(g) = self.gnss {
            cfg.gnss.antenna_m = [g.antenna_right_m, g.antenna_forward_m, g.antenna_up_m];
        }
    }

    /// The radar's mounting, relative-speed meaning and per-track bearing bias from `[radar]`,
    /// into the navigator's radar configuration (fields the profile leaves out keep the
    /// configuration's values).
    pub fn apply_radar_geometry(&self, cfg: &mut crate::nav::radar::RadarConfig) {
        let Some(r) = &self.radar else { return };
        if let Some(x) = r.mount_forward_m {
            cfg.mount_forward_m = x;
        }
        if let Some(y) = r.mount_right_m {
            cfg.mount_right_m = y;
        }
        if let Some(k) = r.rel_speed_kind {
            cfg.rel_speed_kind = k;
        }
        if let Some(s) = r.rel_speed_scale {
            cfg.rel_speed_scale = s;
        }
        if let Some(b) = r.track_bearing_sigma_deg {
            cfg.landmark.track_bearing_sigma_rad = b.to_radians();
        }
    }

    /// The system `--system auto` runs on this car: every aiding sensor the profile maps
    /// ([`crate::nav::SystemKind::for_sensors`]).
    pub fn default_system(&self) -> crate::nav::SystemKind {
        crate::nav::SystemKind::for_sensors(
            self.magnetometer.is_some() || self.compass.is_some(),
            self.radar.is_some(),
        )
    }

    /// Whether the longitudinal accelerometer includes gravity (profile `accel_lon.gravity`,
    /// default true).
    pub fn accel_lon_gravity(&self) -> bool {
        self.accel_lon
            .as_ref()
            .and_then(|a| a.gravity)
            .unwrap_or(true)
    }

    /// Reads and validates a profile file.
    pub fn from_file(path: &Path) -> Result<Self, VehicleError> {
        let text = std::fs::read_to_string(path).map_err(|source| VehicleError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Self::parse(&text, &base).map_err(|e| match e {
            VehicleError::Toml { source, .. } => VehicleError::Toml {
                path: path.to_path_buf(),
                source,
            },
            other => other,
        })
    }

    /// Parses a profile from text; relative DBC paths resolve against `base_dir`.
    pub fn parse(text: &str, base_dir: &Path) -> Result<Self, VehicleError> {
        let mut p: VehicleProfile = toml::from_str(text).map_err(|source| VehicleError::Toml {
            path: PathBuf::from("<text>"),
            source: Box::new(source),
        })?;
        p.base_dir = base_dir.to_path_buf();
        p.validate()?;
        Ok(p)
    }

    /// The DBC path of a bus, resolved against the profile's directory.
    pub fn dbc_path(&self, bus: &BusProfile) -> PathBuf {
        if bus.dbc.is_absolute() {
            bus.dbc.clone()
        } else {
            self.base_dir.join(&bus.dbc)
        }
    }

    fn validate(&self) -> Result<(), VehicleError> {
        let bad = |what: String| Err(VehicleError::Invalid(what));
        if self.buses.is_empty() {
            return bad("a profile needs at least one [[bus]]".into());
        }
        for (i, b) in self.buses.iter().enumerate() {
            if self.buses[..i].iter().any(|o| o.name == b.name) {
                return bad(format!("bus '{}' is declared twice", b.name));
            }
        }
        let has_bus = |name: &str| self.buses.iter().any(|b| b.name == name);
        let mut refs: Vec<(&str, &SignalMap)> = Vec::new();
        if let Some(s) = &self.vehicle_speed {
            refs.push(("vehicle_speed", s));
        }
        if let Some(YawRateMap::Signal(s)) = &self.yaw_rate {
            refs.push(("yaw_rate", s));
        }
        if let Some(s) = &self.accel_lon {
            refs.push(("accel_lon", s));
        }
        if let Some(s) = &self.accel_lat {
            refs.push(("accel_lat", s));
        }
        if let Some(m) = &self.magnetometer {
            refs.extend([
                ("magnetometer.x", &m.x),
                ("magnetometer.y", &m.y),
                ("magnetometer.z", &m.z),
            ]);
        }
        if let Some(c) = &self.compass {
            refs.push(("compass", &c.signal));
        }
        for (what, s) in &refs {
            if s.gravity.is_some() && !what.starts_with("accel_") {
                return bad(format!(
                    "{what}: `gravity` only applies to accel_lon / accel_lat"
                ));
            }
        }
        for (what, s) in refs {
            if !has_bus(&s.bus) {
                return bad(format!(
                    "{what}: bus '{}' is not declared in [[bus]]",
                    s.bus
                ));
            }
            if !(s.sign == 1.0 || s.sign == -1.0) {
                return bad(format!("{what}: sign must be 1 or -1, not {}", s.sign));
            }
            if !s.scale.is_finite() || s.scale == 0.0 || !s.offset.is_finite() {
                return bad(format!(
                    "{what}: scale must be finite and non-zero, offset finite"
                ));
            }
        }
        if let Some(w) = &self.wheel_speeds {
            if !has_bus(&w.bus) {
                return bad(format!(
                    "wheel_speeds: bus '{}' is not declared in [[bus]]",
                    w.bus
                ));
            }
            if [&w.fl, &w.fr, &w.rl, &w.rr].iter().all(|s| s.is_none()) {
                return bad("wheel_speeds: map at least one of fl, fr, rl, rr".into());
            }
            if !(w.scale.is_finite() && w.scale > 0.5 && w.scale < 2.0) {
                return bad(format!(
                    "wheel_speeds: scale {} is not a plausible tyre correction",
                    w.scale
                ));
            }
        }
        if let Some(YawRateMap::WheelDifferential { .. }) = &self.yaw_rate {
            let w = self.wheel_speeds.as_ref();
            if w.is_none_or(|w| w.rl.is_none() || w.rr.is_none()) {
                return bad(
                    "yaw_rate from wheel_differential needs wheel_speeds.rl and .rr".into(),
                );
            }
            match self.vehicle.track_width_m {
                Some(tw) if tw.is_finite() && tw > 0.5 && tw < 3.0 => {}
                _ => {
                    return bad(
                        "yaw_rate from wheel_differential needs vehicle.track_width_m (0.5..3 m)"
                            .into(),
                    )
                }
            }
        }
        if let Some(g) = &self.gear {
            if !has_bus(&g.bus) {
                return bad(format!("gear: bus '{}' is not declared in [[bus]]", g.bus));
            }
            if g.reverse.is_none() && g.reverse_values.is_empty() {
                return bad("gear: give `reverse` (a VAL_ name) or `reverse_values`".into());
            }
        }
        if self.wheel_speeds.is_none() && self.vehicle_speed.is_none() {
            return bad("map wheel_speeds or vehicle_speed: the RISS needs an odometer".into());
        }
        if let Some(g) = &self.gnss {
            let arm = [g.antenna_right_m, g.antenna_forward_m, g.antenna_up_m];
            if !arm.iter().all(|a| a.is_finite() && a.abs() <= 10.0) {
                return bad(
                    "gnss: antenna_right_m / _forward_m / _up_m must be within 10 m".into(),
                );
            }
        }
        if let Some(r) = &self.radar {
            if !has_bus(&r.bus) {
                return bad(format!("radar: bus '{}' is not declared in [[bus]]", r.bus));
            }
            let mount_ok = r
                .mount_forward_m
                .is_none_or(|x| x.is_finite() && x.abs() <= 20.0)
                && r.mount_right_m
                    .is_none_or(|y| y.is_finite() && y.abs() <= 5.0);
            if !mount_ok {
                return bad(
                    "radar: mount_forward_m (|x| <= 20 m) / mount_right_m (|y| <= 5 m)".into(),
                );
            }
            if r.rel_speed_scale
                .is_some_and(|k| !(k.is_finite() && (0.5..2.0).contains(&k)))
            {
                return bad("radar: rel_speed_scale must be in 0.5..2".into());
            }
            if r.track_bearing_sigma_deg
                .is_some_and(|b| !(b.is_finite() && (0.0..5.0).contains(&b)))
            {
                return bad("radar: track_bearing_sigma_deg must be in [0, 5)".into());
            }
            let templated = r.message.contains("{i}");
            if templated && r.slots.is_none() {
                return bad("radar: `{i}` in message needs slots = [first, last]".into());
            }
            if templated && r.slot_signal.is_some() {
                return bad(
                    "radar: use either `{i}` message names or slot_signal, not both".into(),
                );
            }
            if !templated && r.slot_signal.is_none() && r.slots.is_some() {
                return bad("radar: slots needs `{i}` in message or a slot_signal".into());
            }
            if let Some([a, b]) = r.slots {
                if a > b || b - a > 255 {
                    return bad(format!("radar: slots [{a}, {b}] is not a sane range"));
                }
            }
            if r.score_message.is_some() && r.score.is_none() {
                return bad("radar: score_message needs score".into());
            }
        }
        Ok(())
    }
}

/// Conversion factor from a DBC unit string to SI for a measurement dimension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dimension {
    Speed,
    AngularRate,
    Accel,
    Angle,
    Length,
    /// Magnetic flux density; canav works in µT (only ratios matter for heading).
    Magnetic,
    Unitless,
}

/// Returns the multiplier from `unit` to SI (µT for magnetic), or `None` when the unit is not
/// one canav knows for that dimension.
pub fn si_factor(unit: &str, dim: Dimension) -> Option<f64> {
    let u = unit.trim().to_ascii_lowercase().replace(' ', "");
    let deg = std::f64::consts::PI / 180.0;
    let f = match dim {
        Dimension::Speed => match u.as_str() {
            "m/s" | "mps" | "m/sec" => 1.0,
            "km/h" | "kph" | "kmh" | "km/hr" => 1.0 / 3.6,
            "mph" => 0.44704,
            _ => return None,
        },
        Dimension::AngularRate => match u.as_str() {
            "rad/s" | "rad/sec" | "rps" => 1.0,
            "deg/s" | "deg/sec" | "°/s" | "dps" => deg,
            _ => return None,
        },
        Dimension::Accel => match u.as_str() {
            "m/s^2" | "m/s2" | "m/s²" | "mps2" | "m/ss" => 1.0,
            "g" => 9.80665,
            "mg" => 9.80665e-3,
            _ => return None,
        },
        Dimension::Angle => match u.as_str() {
            "rad" => 1.0,
            "deg" | "°" | "degree" | "degrees" => deg,
            _ => return None,
        },
        Dimension::Length => match u.as_str() {
            "m" => 1.0,
            "cm" => 0.01,
            "mm" => 0.001,
            "ft" => 0.3048,
            _ => return None,
        },
        Dimension::Magnetic => match u.as_str() {
            "ut" | "µt" | "microtesla" => 1.0,
            "nt" => 1e-3,
            "mt" => 1e3,
            "gauss" | "g" => 100.0,
            "mgauss" | "mg" => 0.1,
            "" | "counts" | "lsb" | "raw" => 1.0,
            _ => return None,
        },
        Dimension::Unitless => 1.0,
    };
    Some(f)
}
