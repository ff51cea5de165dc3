//! Navigation output on CAN: [`Solution`]s (plus a status derived from the input events) turned
//! into the frames `dbc/canav.dbc` defines, at configured rates, on the solution time base.
//!
//! Pure and synchronous (no I/O, no clock), so `canav run` (frames go to SocketCAN) and
//! `canav replay --can-out FILE` (frames go to a candump log) produce the same frames for the
//! same events. API:
//!
//! ```text
//! let dbc = Dbc::from_file("dbc/canav.dbc")?;
//! let mut out = CanOutput::new(dbc, CanOutConfig { bus: "can1".into(), ..Default::default() })?;
//! for ev in events {                        // exactly the events given to the navigator
//!     out.observe(&ev);                     // tracks wheel/yaw/GNSS staleness, GNSS age, outage
//!     nav.push(&ev, &mut sols);
//!     for s in sols.drain(..) {
//!         out.push(&s, &mut frames);         // frames due at s.t (t = s.t), appended
//!     }
//! }
//! // live only: when no solution flows (inputs gone), keep the status message alive
//! out.heartbeat(now_s, &mut frames);
//! // live only: service-level faults (bus down, serial down, drops) into the health bits
//! out.set_external_health(HealthFlags::INPUT_BUS_DOWN);
//! ```
//!
//! CANAV_Time (the solution epoch, 1 ms) precedes CANAV_Position at the position rate, so a
//! receiver knows which instant a position refers to independently of bus and queue delays.
//!
//! Scheduling: message `k` with rate `r` Hz belongs to slot `round(t * r)`; a frame is sent when
//! a solution falls into a new slot. Rounding (not flooring) keeps one frame per solution when
//! the rate equals the navigator's output rate even with timestamp jitter of up to half a
//! period; a rate above the solution rate yields one frame per solution. Values are clamped to
//! the signal ranges of the DBC (a saturated value is more useful to a receiver than a missing
//! frame); non-finite values skip the message and are counted.
//!
//! Status semantics (CANAV_Status): `GnssAge` = time since the last valid fix (mode ≥ 2D and
//! quality > 0); a fix older than `gnss_stale_s` sets HealthGnssStale, starts the
//! `OutageDuration` clock (measured from that last fix) and turns a navigator mode of `gnss`
//! into `dead-reckoning` (the navigator only learns of an outage from the absence of events).
//! Wheel/vehicle speed or yaw rate older than their thresholds set their stale bits. The
//! current solution's integrity flags (GNSS inconsistent / drifting / re-anchored, dead
//! reckoning suspect; see `nav::integrity`) are bits 48..51.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::bus::{CanFrame, FrameKind};
use crate::config::{FaultConfig, OutputRates};
use crate::dbc::Dbc;
use crate::gnss::{FixMode, GnssFix};
use crate::nav::{Event, IntegrityFlags, Measurement, NavMode, Solution, SystemKind};

/// Why the output could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum CanOutError {
    #[error("output DBC has no message {0}")]
    MissingMessage(&'static str),
    #[error("output DBC message {msg} has no signal {signal}")]
    MissingSignal {
        msg: &'static str,
        signal: &'static str,
    },
    #[error("output id override for unknown message {0:?}")]
    UnknownOverride(String),
    #[error("output message {0} must be a classic frame of at most 8 bytes")]
    BadSize(&'static str),
    #[error("output DBC: {0}")]
    Dbc(String),
}

/// `dbc/canav.dbc` as shipped (the file stays the reference for receivers; this copy makes
/// `replay --can-out` independent of the working directory).
pub const CANAV_DBC: &str = include_str!("../dbc/canav.dbc");

/// Health bits of CANAV_Status (bit i = signal at start bit 40+i).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HealthFlags(pub u16);

impl HealthFlags {
    pub const WHEEL_SPEED_STALE: HealthFlags = HealthFlags(1 << 0);
    pub const GNSS_STALE: HealthFlags = HealthFlags(1 << 1);
    pub const YAW_RATE_STALE: HealthFlags = HealthFlags(1 << 2);
    pub const INPUT_BUS_DOWN: HealthFlags = HealthFlags(1 << 3);
    pub const GNSS_SERIAL_DOWN: HealthFlags = HealthFlags(1 << 4);
    pub const NO_SOLUTION: HealthFlags = HealthFlags(1 << 5);
    pub const STATE_RESTORED: HealthFlags = HealthFlags(1 << 6);
    pub const INPUT_DROPS: HealthFlags = HealthFlags(1 << 7);
    /// The navigator's integrity flags (`nav::IntegrityFlags`, bits 0..3 here at 8..11).
    pub const GNSS_INCONSISTENT: HealthFlags = HealthFlags(1 << 8);
    pub const GNSS_DRIFT: HealthFlags = HealthFlags(1 << 9);
    pub const GNSS_REANCHORED: HealthFlags = HealthFlags(1 << 10);
    pub const DEAD_RECKONING_SUSPECT: HealthFlags = HealthFlags(1 << 11);
    /// Input frames failed their checksum or counter check since the last status.
    pub const FRAME_CHECKS: HealthFlags = HealthFlags(1 << 12);

    /// The navigator's integrity flags as health bits.
    pub fn from_integrity(f: IntegrityFlags) -> HealthFlags {
        HealthFlags(u16::from(f.0 & 0x0F) << 8)
    }

    /// (flag, DBC signal name, metric label), in bit order.
    pub const ALL: [(HealthFlags, &'static str, &'static str); 13] = [
        (
            Self::WHEEL_SPEED_STALE,
            "HealthWheelSpeedStale",
            "wheel_speed_stale",
        ),
        (Self::GNSS_STALE, "HealthGnssStale", "gnss_stale"),
        (Self::YAW_RATE_STALE, "HealthYawRateStale", "yaw_rate_stale"),
        (Self::INPUT_BUS_DOWN, "HealthInputBusDown", "input_bus_down"),
        (
            Self::GNSS_SERIAL_DOWN,
            "HealthGnssSerialDown",
            "gnss_serial_down",
        ),
        (Self::NO_SOLUTION, "HealthNoSolution", "no_solution"),
        (
            Self::STATE_RESTORED,
            "HealthStateRestored",
            "state_restored",
        ),
        (Self::INPUT_DROPS, "HealthInputDrops", "input_drops"),
        (
            Self::GNSS_INCONSISTENT,
            "HealthGnssInconsistent",
            "gnss_inconsistent",
        ),
        (Self::GNSS_DRIFT, "HealthGnssDrift", "gnss_drift"),
        (
            Self::GNSS_REANCHORED,
            "HealthGnssReanchored",
            "gnss_reanchored",
        ),
        (
            Self::DEAD_RECKONING_SUSPECT,
            "HealthDeadReckoningSuspect",
            "dead_reckoning_suspect",
        ),
        (Self::FRAME_CHECKS, "HealthFrameChecks", "frame_checks"),
    ];

    pub fn contains(self, other: HealthFlags) -> bool {
        self.0 & other.0 == other.0
    }
}

impl std::ops::BitOr for HealthFlags {
    type Output = HealthFlags;
    fn bitor(self, rhs: HealthFlags) -> HealthFlags {
        HealthFlags(self.0 | rhs.0)
    }
}

impl std::ops::BitOrAssign for HealthFlags {
    fn bitor_assign(&mut self, rhs: HealthFlags) {
        self.0 |= rhs.0;
    }
}

/// Numeric codes of the Mode / System signals (VAL_ tables of canav.dbc).
pub fn mode_code(m: NavMode) -> u8 {
    match m {
        NavMode::Init => 0,
        NavMode::Gnss => 1,
        NavMode::DeadReckoning => 2,
        NavMode::Radar => 3,
        NavMode::Fos => 4,
    }
}

pub fn system_code(s: SystemKind) -> u8 {
    match s {
        SystemKind::RissGnss => 0,
        SystemKind::MagRissGnss => 1,
        SystemKind::RadRissGnss => 2,
        SystemKind::MagRadRissGnss => 3,
        SystemKind::FosRadRissGnss => 4,
    }
}

/// Configuration of [`CanOutput`].
#[derive(Debug, Clone)]
pub struct CanOutConfig {
    /// Bus name the frames carry (the transmit interface).
    pub bus: Arc<str>,
    pub rates: OutputRates,
    /// Message name -> id overrides (ids above 0x7FF are extended).
    pub ids: BTreeMap<String, u32>,
    /// Stale thresholds (only the `*_stale_s` fields are used here).
    pub faults: FaultConfig,
    /// System reported in status frames before the first solution.
    pub system: SystemKind,
}

impl Default for CanOutConfig {
    fn default() -> Self {
        Self {
            bus: Arc::from("can1"),
            rates: OutputRates::default(),
            ids: BTreeMap::new(),
            faults: FaultConfig::default(),
            system: SystemKind::RissGnss,
        }
    }
}

/// The status at one instant, as transmitted in CANAV_Status (and exported as metrics).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputStatus {
    pub mode: NavMode,
    pub system: SystemKind,
    /// None = no valid fix seen yet.
    pub gnss_age_s: Option<f64>,
    pub outage_s: f64,
    pub health: HealthFlags,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Time,
    Position,
    Velocity,
    HeightAttitude,
    Accuracy,
    Status,
}

const KINDS: [(Kind, &str, &[&str]); 6] = [
    // Time first: a receiver pairs it with the frames of the same solution that follow.
    (Kind::Time, "CANAV_Time", &["SolutionTime"]),
    (Kind::Position, "CANAV_Position", &["Latitude", "Longitude"]),
    (
        Kind::Velocity,
        "CANAV_Velocity",
        &["VelEast", "VelNorth", "VelUp", "Heading"],
    ),
    (
        Kind::HeightAttitude,
        "CANAV_HeightAttitude",
        &["Height", "Pitch", "Roll"],
    ),
    (
        Kind::Accuracy,
        "CANAV_Accuracy",
        &["HorizontalStd", "GnssHdop", "GnssSats", "GnssQuality"],
    ),
    (
        Kind::Status,
        "CANAV_Status",
        &[
            "Mode",
            "System",
            "GnssAge",
            "OutageDuration",
            "HealthWheelSpeedStale",
            "HealthGnssStale",
            "HealthYawRateStale",
            "HealthInputBusDown",
            "HealthGnssSerialDown",
            "HealthNoSolution",
            "HealthStateRestored",
            "HealthInputDrops",
            "HealthGnssInconsistent",
            "HealthGnssDrift",
            "HealthGnssReanchored",
            "HealthDeadReckoningSuspect",
            "HealthFrameChecks",
            "Counter",
        ],
    ),
];

struct Slot {
    kind: Kind,
    name: &'static str,
    /// Index of the message in `dbc.messages()`.
    msg: usize,
    /// Signal indices in the order of `KINDS`, plus (min, max) physical range.
    signals: Vec<(usize, f64, f64)>,
    id: u32,
    extended: bool,
    size: usize,
    rate_hz: f64,
    last_slot: Option<i64>,
}

/// Turns solutions into canav.dbc frames. See the module docs for the API and the semantics.
pub struct CanOutput {
    dbc: Dbc,
    cfg: CanOutConfig,
    slots: Vec<Slot>,
    first_t: Option<f64>,
    last_wheel_t: Option<f64>,
    last_yaw_t: Option<f64>,
    last_gnss_t: Option<f64>,
    last_fix: Option<GnssFix>,
    last_solution: Option<Solution>,
    external: HealthFlags,
    counter: u8,
    values: Vec<(usize, f64)>,
    /// Messages skipped because a value was NaN/inf.
    pub skipped_nonfinite: u64,
    /// Frames the DBC encoder refused (should stay 0 with canav.dbc).
    pub encode_errors: u64,
}

impl CanOutput {
    pub fn new(dbc: Dbc, cfg: CanOutConfig) -> Result<Self, CanOutError> {
        for name in cfg.ids.keys() {
            if !KINDS.iter().any(|k| k.1 == name) {
                return Err(CanOutError::UnknownOverride(name.clone()));
            }
        }
        let r = cfg.rates;
        let mut slots = Vec::new();
        for (kind, name, sigs) in KINDS {
            let msg_idx = dbc
                .messages()
                .iter()
                .position(|m| m.name() == name)
                .ok_or(CanOutError::MissingMessage(name))?;
            let msg = &dbc.messages()[msg_idx];
            let mut signals = Vec::new();
            for s in sigs {
                let i = msg.signal_index(s).ok_or(CanOutError::MissingSignal {
                    msg: name,
                    signal: s,
                })?;
                let sig = &msg.signals()[i];
                signals.push((i, sig.min(), sig.max()));
            }
            if msg.size() > 8 {
                return Err(CanOutError::BadSize(name));
            }
            let (id, extended) = match cfg.ids.get(name) {
                Some(&id) => (id, id > 0x7FF),
                None => (msg.id(), msg.extended()),
            };
            let rate_hz = match kind {
                Kind::Time | Kind::Position => r.position_hz,
                Kind::Velocity => r.velocity_hz,
                Kind::HeightAttitude => r.height_attitude_hz,
                Kind::Accuracy => r.accuracy_hz,
                Kind::Status => r.status_hz,
            };
            slots.push(Slot {
                kind,
                name,
                msg: msg_idx,
                signals,
                id,
                extended,
                size: msg.size(),
                rate_hz,
                last_slot: None,
            });
        }
        Ok(Self {
            dbc,
            cfg,
            slots,
            first_t: None,
            last_wheel_t: None,
            last_yaw_t: None,
            last_gnss_t: None,
            last_fix: None,
            last_solution: None,
            external: HealthFlags::default(),
            counter: 0,
            values: Vec::new(),
            skipped_nonfinite: 0,
            encode_errors: 0,
        })
    }

    /// The output with the `dbc/canav.dbc` compiled into the binary and default settings (bus
    /// `can1`, default rates), as `canav replay --can-out` uses it.
    pub fn from_default_dbc() -> Result<Self, CanOutError> {
        let dbc = Dbc::parse(CANAV_DBC).map_err(|e| CanOutError::Dbc(e.to_string()))?;
        Self::new(dbc, CanOutConfig::default())
    }

    /// (message name, id, extended) of every output message, in DBC-kind order.
    pub fn message_ids(&self) -> Vec<(&'static str, u32, bool)> {
        self.slots
            .iter()
            .map(|s| (s.name, s.id, s.extended))
            .collect()
    }

    /// Feed every event given to the navigator (same order), for staleness and GNSS age.
    pub fn observe(&mut self, ev: &Event) {
        if !ev.t.is_finite() {
            return;
        }
        self.first_t.get_or_insert(ev.t);
        match &ev.m {
            Measurement::WheelSpeeds(w) if w.iter().any(|v| v.is_some_and(f64::is_finite)) => {
                self.last_wheel_t = Some(ev.t)
            }
            Measurement::VehicleSpeed(v) if v.is_finite() => self.last_wheel_t = Some(ev.t),
            Measurement::YawRate(w) if w.is_finite() => self.last_yaw_t = Some(ev.t),
            Measurement::Gnss(fix) => {
                let valid = fix.mode >= FixMode::Fix2d
                    && fix.quality > 0
                    && fix.lat_deg.is_finite()
                    && fix.lon_deg.is_finite();
                if valid {
                    self.last_gnss_t = Some(ev.t);
                    self.last_fix = Some(GnssFix::clone(fix));
                }
            }
            _ => {}
        }
    }

    /// Service-level faults the events cannot show (bus down, serial down, input drops).
    pub fn set_external_health(&mut self, flags: HealthFlags) {
        self.external = flags;
    }

    /// The status at time `t` (on the event time base).
    pub fn status(&self, t: f64) -> OutputStatus {
        let f = &self.cfg.faults;
        let since = |last: Option<f64>| t - last.or(self.first_t).unwrap_or(t);
        let mut health = self.external;
        if since(self.last_wheel_t) > f.wheel_speed_stale_s {
            health |= HealthFlags::WHEEL_SPEED_STALE;
        }
        if since(self.last_yaw_t) > f.yaw_rate_stale_s {
            health |= HealthFlags::YAW_RATE_STALE;
        }
        let gnss_age_s = self.last_gnss_t.map(|g| (t - g).max(0.0));
        let gnss_stale = since(self.last_gnss_t) > f.gnss_stale_s || self.last_gnss_t.is_none();
        if gnss_stale {
            health |= HealthFlags::GNSS_STALE;
        }
        let outage_s = if gnss_stale {
            since(self.last_gnss_t).max(0.0)
        } else {
            0.0
        };
        // A solution older than a second (or three status periods) is not a current solution.
        let sol_fresh_s = if self.cfg.rates.status_hz > 0.0 {
            (3.0 / self.cfg.rates.status_hz).max(1.0)
        } else {
            1.0
        };
        let (mut mode, system) = match &self.last_solution {
            Some(s) if t - s.t <= sol_fresh_s => {
                health |= HealthFlags::from_integrity(s.integrity);
                (s.mode, s.system)
            }
            Some(s) => {
                health |= HealthFlags::NO_SOLUTION;
                (s.mode, s.system)
            }
            None => {
                health |= HealthFlags::NO_SOLUTION;
                (NavMode::Init, self.cfg.system)
            }
        };
        if gnss_stale && mode == NavMode::Gnss {
            mode = NavMode::DeadReckoning;
        }
        OutputStatus {
            mode,
            system,
            gnss_age_s,
            outage_s,
            health,
        }
    }

    /// Same as [`CanOutput::push`] (the name the replay uses).
    pub fn push_solution(&mut self, sol: &Solution, out: &mut Vec<CanFrame>) {
        self.push(sol, out)
    }

    /// Appends the frames due at `sol.t`.
    pub fn push(&mut self, sol: &Solution, out: &mut Vec<CanFrame>) {
        if !sol.t.is_finite() {
            self.skipped_nonfinite += 1;
            return;
        }
        self.last_solution = Some(sol.clone());
        for i in 0..self.slots.len() {
            if self.due(i, sol.t) {
                self.emit(i, sol.t, Some(sol), out);
            }
        }
    }

    /// Live only: sends the status message at `t` when no solution has been pushed for two
    /// status periods (inputs lost, not initialized), so receivers still see health bits.
    pub fn heartbeat(&mut self, t: f64, out: &mut Vec<CanFrame>) {
        let Some(i) = self.slots.iter().position(|s| s.kind == Kind::Status) else {
            return;
        };
        let period = if self.slots[i].rate_hz > 0.0 {
            1.0 / self.slots[i].rate_hz
        } else {
            return;
        };
        let flowing = self
            .last_solution
            .as_ref()
            .is_some_and(|s| t - s.t < 2.0 * period);
        if !flowing && t.is_finite() && self.due(i, t) {
            self.emit(i, t, None, out);
        }
    }

    fn due(&mut self, i: usize, t: f64) -> bool {
        let s = &mut self.slots[i];
        if s.rate_hz <= 0.0 {
            return false;
        }
        let slot = (t * s.rate_hz).round() as i64;
        let due = match s.last_slot {
            None => true,
            // A jump back in time by more than a slot (new log, clock step) restarts the schedule.
            Some(last) => slot > last || slot < last - 1,
        };
        if due {
            s.last_slot = Some(slot);
        }
        due
    }

    fn emit(&mut self, i: usize, t: f64, sol: Option<&Solution>, out: &mut Vec<CanFrame>) {
        let kind = self.slots[i].kind;
        let raw: Vec<f64> = match (kind, sol) {
            (Kind::Time, Some(s)) => vec![s.t],
            (Kind::Position, Some(s)) => vec![s.lat_deg, s.lon_deg],
            (Kind::Velocity, Some(s)) => {
                let mut az = s.azimuth_deg.rem_euclid(360.0);
                // 359.996 would round to 360.00, one count past the range: that is north.
                if az >= 359.995 {
                    az = 0.0;
                }
                vec![s.vel_e_mps, s.vel_n_mps, s.vel_u_mps, az]
            }
            (Kind::HeightAttitude, Some(s)) => vec![s.height_m, s.pitch_deg, s.roll_deg],
            (Kind::Accuracy, Some(s)) => {
                let fix = self.last_fix.as_ref();
                vec![
                    if s.h_std_m.is_finite() {
                        s.h_std_m.min(655.34)
                    } else {
                        655.35
                    },
                    fix.and_then(|f| f.hdop)
                        .filter(|h| h.is_finite())
                        .map_or(25.5, |h| h.min(25.4)),
                    fix.and_then(|f| f.sats)
                        .map_or(255.0, |n| f64::from(n.min(254))),
                    fix.map_or(0.0, |f| f64::from(f.quality.min(15))),
                ]
            }
            (Kind::Status, _) => {
                let st = self.status(t);
                let mut v = vec![
                    f64::from(mode_code(st.mode)),
                    f64::from(system_code(st.system)),
                    st.gnss_age_s.map_or(655.35, |a| a.min(655.34)),
                    st.outage_s.min(6553.5),
                ];
                for (flag, _, _) in HealthFlags::ALL {
                    v.push(if st.health.contains(flag) { 1.0 } else { 0.0 });
                }
                v.push(f64::from(self.counter));
                self.counter = (self.counter + 1) % 16;
                v
            }
            (_, None) => return,
        };
        if raw.iter().any(|v| !v.is_finite()) {
            self.skipped_nonfinite += 1;
            return;
        }
        let slot = &self.slots[i];
        self.values.clear();
        for (&(idx, min, max), v) in slot.signals.iter().zip(raw) {
            // Ranges of [0|0] in a DBC mean "unspecified": do not clamp those.
            let v = if max > min { v.clamp(min, max) } else { v };
            self.values.push((idx, v));
        }
        let msg = &self.dbc.messages()[slot.msg];
        let mut buf = [0u8; 8];
        let buf = &mut buf[..slot.size];
        if msg.encode_indexed(&self.values, buf).is_err() {
            self.encode_errors += 1;
            return;
        }
        if let Some(f) = CanFrame::new(
            t,
            self.cfg.bus.clone(),
            slot.id,
            slot.extended,
            FrameKind::Classic,
            buf,
        ) {
            out.push(f);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn dbc() -> Dbc {
        Dbc::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/canav.dbc")).unwrap()
    }

    fn sol(t: f64) -> Solution {
        Solution {
            t,
            lat_deg: 45.1234567,
            lon_deg: -73.7654321,
            height_m: 123.45,
            vel_e_mps: 3.21,
            vel_n_mps: -12.34,
            vel_u_mps: 0.05,
            azimuth_deg: 165.43,
            pitch_deg: 1.5,
            roll_deg: -2.25,
            h_std_m: 1.75,
            std_n_m: 1.0,
            std_e_m: 1.0,
            std_u_m: 2.0,
            mode: NavMode::Gnss,
            system: SystemKind::MagRissGnss,
            integrity: Default::default(),
        }
    }

    fn fix_event(t: f64) -> Event {
        Event {
            t,
            m: Measurement::gnss(GnssFix {
                t_unix: t,
                lat_deg: 45.0,
                lon_deg: -73.0,
                alt_msl_m: Some(100.0),
                alt_hae_m: None,
                geoid_sep_m: None,
                mode: FixMode::Fix3d,
                quality: 1,
                sats: Some(9),
                hdop: Some(0.9),
                speed_mps: None,
                course_deg: None,
                heading_deg: None,
                sigma_lat_m: None,
                sigma_lon_m: None,
                sigma_alt_m: None,
            }),
        }
    }

    fn decode(d: &Dbc, f: &CanFrame) -> BTreeMap<String, f64> {
        let m = d.message_by_id(f.id, f.extended).unwrap();
        let mut v = Vec::new();
        m.decode(f.data(), &mut v).unwrap();
        v.into_iter()
            .map(|(i, x)| (m.signals()[i].name().to_string(), x))
            .collect()
    }

    #[test]
    fn position_bytes_match_an_independent_encoding() {
        let mut out = CanOutput::new(dbc(), CanOutConfig::default()).unwrap();
        let mut frames = Vec::new();
        out.push(&sol(100.0), &mut frames);
        let pos = frames.iter().find(|f| f.id == 0x4A0).unwrap();
        // Intel signed 32-bit, factor 1e-7: raw = round(deg * 1e7), little-endian.
        let mut expect = Vec::new();
        expect.extend_from_slice(&451_234_567i32.to_le_bytes());
        expect.extend_from_slice(&(-737_654_321i32).to_le_bytes());
        assert_eq!(pos.data(), &expect[..]);
        assert_eq!(pos.t, 100.0);
        assert!(!pos.extended);
    }

    #[test]
    fn every_message_decodes_back_within_resolution() {
        let d = dbc();
        let mut out = CanOutput::new(dbc(), CanOutConfig::default()).unwrap();
        out.observe(&fix_event(99.0));
        let mut frames = Vec::new();
        out.push(&sol(100.0), &mut frames);
        assert_eq!(frames.len(), 6, "{frames:?}");
        assert_eq!(
            frames[0].id, 0x49F,
            "CANAV_Time leads its solution's frames"
        );
        let all: BTreeMap<String, f64> = frames.iter().flat_map(|f| decode(&d, f)).collect();
        let s = sol(100.0);
        let close = |k: &str, v: f64, tol: f64| {
            assert!((all[k] - v).abs() <= tol, "{k}: {} vs {v}", all[k])
        };
        close("SolutionTime", s.t, 0.0005);
        close("Latitude", s.lat_deg, 0.5e-7);
        close("Longitude", s.lon_deg, 0.5e-7);
        close("VelEast", s.vel_e_mps, 0.005);
        close("VelNorth", s.vel_n_mps, 0.005);
        close("Heading", s.azimuth_deg, 0.005);
        close("Height", s.height_m, 0.005);
        close("Roll", s.roll_deg, 0.005);
        close("HorizontalStd", s.h_std_m, 0.005);
        close("GnssSats", 9.0, 0.0);
        close("GnssAge", 1.0, 0.005);
        close("Mode", f64::from(mode_code(NavMode::Gnss)), 0.0);
        close(
            "System",
            f64::from(system_code(SystemKind::MagRissGnss)),
            0.0,
        );
        close("HealthGnssStale", 0.0, 0.0);
        // No wheel speed or yaw rate seen since the first event 1 s ago: both stale.
        close("HealthWheelSpeedStale", 1.0, 0.0);
    }

    #[test]
    fn rates_are_met_on_the_solution_time_base_with_jitter() {
        let mut out = CanOutput::new(dbc(), CanOutConfig::default()).unwrap();
        let mut frames = Vec::new();
        // 10 Hz solutions with ±20 ms jitter for 10 s.
        for k in 0..100 {
            let jitter = if k % 2 == 0 { 0.02 } else { -0.02 };
            out.push(&sol(1000.0 + f64::from(k) * 0.1 + jitter), &mut frames);
        }
        let count = |id| frames.iter().filter(|f| f.id == id).count();
        assert_eq!(count(0x4A0), 100); // 10 Hz = one per solution
        assert_eq!(count(0x4A4), 100);
        assert!((49..=51).contains(&count(0x4A2)), "5 Hz: {}", count(0x4A2));
    }

    #[test]
    fn gnss_outage_turns_mode_and_bits() {
        let d = dbc();
        let mut out = CanOutput::new(dbc(), CanOutConfig::default()).unwrap();
        out.observe(&fix_event(10.0));
        let mut frames = Vec::new();
        out.push(&sol(15.0), &mut frames);
        let st = frames
            .iter()
            .find(|f| f.id == 0x4A4)
            .map(|f| decode(&d, f))
            .unwrap();
        assert_eq!(st["Mode"], f64::from(mode_code(NavMode::DeadReckoning)));
        assert_eq!(st["HealthGnssStale"], 1.0);
        assert!((st["OutageDuration"] - 5.0).abs() < 0.051);
        assert!((st["GnssAge"] - 5.0).abs() < 0.006);
        // A heartbeat much later with no solution reports NoSolution and a longer outage.
        frames.clear();
        out.heartbeat(30.0, &mut frames);
        let st = decode(&d, &frames[0]);
        assert_eq!(st["HealthNoSolution"], 1.0);
        assert!((st["OutageDuration"] - 20.0).abs() < 0.051);
        assert_eq!(st["Counter"], 1.0);
    }

    #[test]
    fn id_overrides_and_saturation() {
        let mut cfg = CanOutConfig::default();
        cfg.ids.insert("CANAV_Position".into(), 0x18FF_0100);
        let mut out = CanOutput::new(dbc(), cfg.clone()).unwrap();
        let mut s = sol(1.0);
        s.h_std_m = 5000.0;
        s.azimuth_deg = 359.999;
        let mut frames = Vec::new();
        out.push(&s, &mut frames);
        let pos = frames.iter().find(|f| f.id == 0x18FF_0100).unwrap();
        assert!(pos.extended);
        let d = dbc();
        let acc = frames
            .iter()
            .find(|f| f.id == 0x4A3)
            .map(|f| decode(&d, f))
            .unwrap();
        assert!((acc["HorizontalStd"] - 655.34).abs() < 1e-6);
        let vel = frames
            .iter()
            .find(|f| f.id == 0x4A1)
            .map(|f| decode(&d, f))
            .unwrap();
        assert_eq!(vel["Heading"], 0.0);
        cfg.ids.insert("NoSuchMessage".into(), 1);
        assert!(matches!(
            CanOutput::new(dbc(), cfg),
            Err(CanOutError::UnknownOverride(_))
        ));
        // NaN position: the message is skipped, not sent as garbage.
        let mut out = CanOutput::new(dbc(), CanOutConfig::default()).unwrap();
        s.lat_deg = f64::NAN;
        frames.clear();
        out.push(&s, &mut frames);
        assert!(frames.iter().all(|f| f.id != 0x4A0));
        assert_eq!(out.skipped_nonfinite, 1);
    }
}
