//! Service configuration (`canav.toml`) for `canav run`.
//!
//! Owns the schema of the live gateway's configuration: which SocketCAN interfaces to read,
//! which serial device carries NMEA, where and how fast canav transmits its own messages
//! (`dbc/canav.dbc`), stale-input thresholds, channel sizes, the state directory and the metrics
//! bind address. The navigator's own settings live under `[nav]` and are handed to
//! `nav::NavConfig` unchanged. Unknown keys are errors, so a typo never silently falls back to a
//! default. Relative paths are resolved against the directory of the configuration file.
//! See `config/canav.toml` for a documented example.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// Why a configuration could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Parse {
        path: PathBuf,
        source: toml::de::Error,
    },
    #[error("{path}: {msg}")]
    Invalid { path: PathBuf, msg: String },
}

/// The whole `canav.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceConfig {
    /// Vehicle profile (TOML) that maps the car's DBC signals to measurements.
    pub vehicle: PathBuf,
    /// CAN interfaces to read, one receive task each.
    #[serde(default)]
    pub can: Vec<CanBusConfig>,
    /// Serial NMEA receiver; absent = no live GNSS.
    pub gnss: Option<GnssConfig>,
    #[serde(default)]
    pub output: OutputConfig,
    #[serde(default)]
    pub faults: FaultConfig,
    #[serde(default)]
    pub state: StateConfig,
    #[serde(default)]
    pub metrics: MetricsConfig,
    #[serde(default)]
    pub channels: ChannelConfig,
    /// gpsd JSON protocol server (`[gpsd]`); absent = off.
    pub gpsd: Option<crate::output::gpsd::GpsdConfig>,
    /// NMEA 0183 output over TCP and/or a pty (`[nmea_out]`); absent = off.
    pub nmea_out: Option<crate::output::nmea_out::NmeaOutConfig>,
    /// MQTT publishing (`[mqtt]`); absent = off.
    pub mqtt: Option<crate::output::mqtt::MqttConfig>,
    /// Passed through to `nav::NavConfig` (its own schema and defaults).
    #[serde(default)]
    pub nav: toml::Table,
}

/// How the inputs are timed: all live (kernel/receive timestamps) or all log replays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InputTiming {
    Live,
    /// Logs replayed at `speed` × their own pace.
    Logs {
        speed: f64,
    },
}

/// One CAN input: a SocketCAN interface (`iface`) or a candump log (`log`) replayed in real
/// time, so the gateway runs on a laptop without a car.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanBusConfig {
    /// Kernel interface name (`can0`, `vcan0`).
    pub iface: Option<String>,
    /// A candump `-L` log to replay instead of an interface.
    pub log: Option<PathBuf>,
    /// Bus name(s) the vehicle profile uses. For an interface: one name, defaulting to `iface`
    /// (a profile written for `can0` runs on `vcan0` with `bus = "can0"`). For a log: one name
    /// for all its frames, or a table mapping the log's interface names (`{ vcan0 = "can0" }`);
    /// by default the log's own interface names are the bus names.
    pub bus: Option<BusMap>,
    /// Open the socket in CAN FD mode (receives FD and classic frames).
    #[serde(default)]
    pub fd: bool,
    /// Have the kernel deliver only the frames the vehicle profile reads on this bus
    /// (CAN_RAW_FILTER from the profile's routes; error frames still come through). The other
    /// frames then cost canav nothing, but are not counted either
    /// (`canav_can_frames_received_total` counts the delivered ones). Interfaces only.
    #[serde(default = "default_true")]
    pub kernel_filter: bool,
    /// Size of the socket's receive queue in bytes (SO_RCVBUF; the kernel counts about 1 KiB
    /// per queued classic frame, skb overhead included). The default 1 MiB holds ≈ 1000
    /// frames, about 1 s of the frames the RAV4 profile reads and ≈ 0.1 s of a saturated
    /// 1 Mbit/s bus without the kernel filter; the kernel's own default (rmem_default,
    /// usually 208 KiB) is ≈ 200 frames. Set with SO_RCVBUFFORCE when canav has
    /// CAP_NET_ADMIN, else capped at net.core.rmem_max; the size obtained is exported as
    /// `canav_can_rx_buffer_bytes`. Interfaces only.
    #[serde(default = "default_rx_buffer_bytes")]
    pub rx_buffer_bytes: usize,
    /// Log replay pace: 1.0 = the log's own timing, 4.0 = four times faster.
    pub speed: Option<f64>,
}

/// `bus = "name"` or `bus = { log_iface = "name", ... }`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum BusMap {
    One(String),
    Map(BTreeMap<String, String>),
}

impl CanBusConfig {
    /// The name frames from this interface carry (`CanFrame::bus`); for a log, the name of
    /// frames recorded on `log_iface`.
    pub fn bus_name_for<'a>(&'a self, log_iface: &'a str) -> &'a str {
        match &self.bus {
            Some(BusMap::One(b)) => b,
            Some(BusMap::Map(m)) => m.get(log_iface).map(String::as_str).unwrap_or(log_iface),
            None => log_iface,
        }
    }

    /// The bus name of an interface input (its `bus`, else the interface name).
    pub fn bus_name(&self) -> &str {
        self.bus_name_for(self.iface.as_deref().unwrap_or(""))
    }

    /// What the input is called in logs and metrics: the interface, or the log's file name.
    pub fn label(&self) -> String {
        match (&self.iface, &self.log) {
            (Some(i), _) => i.clone(),
            (None, Some(p)) => p.display().to_string(),
            (None, None) => String::new(),
        }
    }
}

/// The NMEA source: a serial device (a pseudo-terminal path works; tests use one), or an NMEA
/// log replayed in real time (`log`, on the same clock as the `[[can]] log` inputs).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssConfig {
    pub device: Option<PathBuf>,
    /// An NMEA log to replay instead of a device; each epoch is delivered at its UTC time.
    pub log: Option<PathBuf>,
    /// Log replay pace (must equal the CAN logs' `speed`; defaults to theirs).
    pub speed: Option<f64>,
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// Receiver output latency subtracted from the line's receive time (seconds). Live GNSS
    /// events are stamped with the receive time of the sentence that completed the epoch, on
    /// the same clock as the kernel CAN timestamps (the fix keeps its own UTC epoch).
    #[serde(default)]
    pub latency_s: f64,
    /// Silence after which the open epoch is complete (seconds): shorter than the gap
    /// between two epochs' bursts, longer than the gaps between sentences inside a burst.
    #[serde(default = "default_epoch_gap")]
    pub epoch_gap_s: f64,
    /// Date (`YYYY-MM-DD`) for receivers that send no RMC/ZDA (otherwise from the sentences).
    pub date: Option<String>,
}

impl GnssConfig {
    /// The configured date, validated at load time.
    pub fn date(&self) -> Option<chrono::NaiveDate> {
        self.date
            .as_deref()
            .and_then(|d| chrono::NaiveDate::parse_from_str(d, "%Y-%m-%d").ok())
    }
}

fn default_baud() -> u32 {
    9600
}
fn default_epoch_gap() -> f64 {
    0.02
}

/// What canav transmits, where, and how often.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Interface to transmit on (never one of the inputs: canav would read its own frames).
    #[serde(default = "default_out_iface")]
    pub iface: String,
    /// DBC that defines the transmitted messages.
    #[serde(default = "default_out_dbc")]
    pub dbc: PathBuf,
    #[serde(default)]
    pub rates: OutputRates,
    /// Message name -> CAN id, overriding the DBC's ids (ids above 0x7FF are extended).
    #[serde(default)]
    pub ids: BTreeMap<String, u32>,
    /// Write the frames to this candump log instead of transmitting on `iface` (which then
    /// only names the bus in the log).
    pub log: Option<PathBuf>,
    /// Never transmit on any bus (`canav run --listen-only` sets it too): the encoder still
    /// runs for the status gauges, no frame leaves canav.
    #[serde(default)]
    pub listen_only: bool,
    /// Hard ceiling on transmitted frames per second over all messages; frames above it are
    /// dropped and counted (`canav_can_tx_errors_total{reason="rate_limit"}`). At most
    /// [`MAX_TX_FRAMES_PER_S`]; the configured rates must fit under it.
    #[serde(default = "default_max_frames_per_s")]
    pub max_frames_per_s: f64,
}

/// The largest `[output] max_frames_per_s` accepted: 1000 classic frames/s of 8 bytes are about
/// 13 % of a 1 Mbit/s bus, 25 % of a 500 kbit/s powertrain bus.
pub const MAX_TX_FRAMES_PER_S: f64 = 1000.0;

fn default_rx_buffer_bytes() -> usize {
    1 << 20
}

fn default_true() -> bool {
    true
}

fn default_max_frames_per_s() -> f64 {
    200.0
}

fn yes() -> bool {
    true
}
fn default_out_iface() -> String {
    "can1".into()
}
fn default_out_dbc() -> PathBuf {
    PathBuf::from("dbc/canav.dbc")
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            iface: default_out_iface(),
            dbc: default_out_dbc(),
            rates: OutputRates::default(),
            ids: BTreeMap::new(),
            log: None,
            listen_only: false,
            max_frames_per_s: default_max_frames_per_s(),
        }
    }
}

/// Transmit rates in Hz per message (0 = do not send). Messages are scheduled on the solution
/// time base, so a rate above the navigator's output rate sends one frame per solution.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OutputRates {
    pub position_hz: f64,
    pub velocity_hz: f64,
    pub height_attitude_hz: f64,
    pub accuracy_hz: f64,
    pub status_hz: f64,
}

impl Default for OutputRates {
    fn default() -> Self {
        Self {
            position_hz: 10.0,
            velocity_hz: 10.0,
            height_attitude_hz: 5.0,
            accuracy_hz: 5.0,
            status_hz: 10.0,
        }
    }
}

/// Stale-input thresholds and reopen backoff.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// No wheel/vehicle speed for this long sets HealthWheelSpeedStale.
    pub wheel_speed_stale_s: f64,
    /// No yaw rate for this long sets HealthYawRateStale.
    pub yaw_rate_stale_s: f64,
    /// No valid GNSS fix for this long sets HealthGnssStale and starts the outage clock.
    pub gnss_stale_s: f64,
    /// First reopen delay after a CAN interface or the serial device fails.
    pub reopen_min_s: f64,
    /// Backoff doubles up to this delay.
    pub reopen_max_s: f64,
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            wheel_speed_stale_s: 0.5,
            yaw_rate_stale_s: 0.5,
            gnss_stale_s: 2.0,
            reopen_min_s: 0.1,
            reopen_max_s: 5.0,
        }
    }
}

/// Where calibration state persists.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StateConfig {
    /// systemd's StateDirectory=canav gives /var/lib/canav ($STATE_DIRECTORY).
    pub dir: PathBuf,
    /// Periodic save interval (seconds of wall time); state is also saved at shutdown.
    pub save_interval_s: f64,
}

impl Default for StateConfig {
    fn default() -> Self {
        Self {
            dir: PathBuf::from("/var/lib/canav"),
            save_interval_s: 60.0,
        }
    }
}

/// The HTTP endpoint serving /metrics, /healthz, /readyz.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsConfig {
    pub bind: SocketAddr,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 9898)),
        }
    }
}

/// Bounded channel sizes. When a consumer lags, producers drop and count (never grow).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ChannelConfig {
    /// Frames + GNSS fixes waiting for the navigator.
    pub input_capacity: usize,
    /// Solution frame batches waiting for the transmit task.
    pub output_capacity: usize,
}

impl Default for ChannelConfig {
    fn default() -> Self {
        Self {
            input_capacity: 8192,
            output_capacity: 256,
        }
    }
}

impl ServiceConfig {
    /// Reads, parses, validates, and resolves relative paths against the file's directory.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_owned(),
            source,
        })?;
        let base = path.parent().unwrap_or_else(|| Path::new("."));
        Self::parse(&text, base).map_err(|e| match e {
            ConfigError::Parse { source, .. } => ConfigError::Parse {
                path: path.to_owned(),
                source,
            },
            ConfigError::Invalid { msg, .. } => ConfigError::Invalid {
                path: path.to_owned(),
                msg,
            },
            other => other,
        })
    }

    /// Parses TOML text; relative paths are resolved against `base`.
    pub fn parse(text: &str, base: &Path) -> Result<Self, ConfigError> {
        let mut cfg: ServiceConfig = toml::from_str(text).map_err(|source| ConfigError::Parse {
            path: PathBuf::new(),
            source,
        })?;
        cfg.validate().map_err(|msg| ConfigError::Invalid {
            path: PathBuf::new(),
            msg,
        })?;
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        resolve(&mut cfg.vehicle);
        resolve(&mut cfg.output.dbc);
        resolve(&mut cfg.state.dir);
        if let Some(g) = cfg.gnss.as_mut() {
            g.device
                .iter_mut()
                .chain(g.log.iter_mut())
                .for_each(resolve);
        }
        cfg.can
            .iter_mut()
            .filter_map(|c| c.log.as_mut())
            .for_each(resolve);
        cfg.output.log.iter_mut().for_each(resolve);
        if let Some(m) = cfg.mqtt.as_mut() {
            m.resolve_paths(base);
        }
        if let Some(n) = cfg.nmea_out.as_mut() {
            n.pty.iter_mut().for_each(resolve);
        }
        Ok(cfg)
    }

    /// An output interface that is also an input is refused while canav transmits (call again
    /// after a command-line flag such as `--listen-only` changed the output).
    pub fn check_output_iface(&self) -> Result<(), String> {
        if self.transmits() {
            if let Some(c) = self
                .can
                .iter()
                .find(|c| c.iface.as_deref() == Some(self.output.iface.as_str()))
            {
                return Err(format!(
                    "output.iface {:?} is also an input ([[can]] iface {:?}): canav would read its own frames back; transmit on another interface, or set [output] log or listen_only",
                    self.output.iface,
                    c.iface.as_deref().unwrap_or_default()
                ));
            }
        }
        Ok(())
    }

    /// Whether canav transmits on a CAN interface (output enabled, not to a log, not
    /// listen-only).
    pub fn transmits(&self) -> bool {
        self.output.enabled && self.output.log.is_none() && !self.output.listen_only
    }

    /// Live or log timing of the inputs; mixing live and log inputs, or logs at different
    /// speeds, is an error (their clocks could not be merged).
    pub fn input_timing(&self) -> Result<InputTiming, String> {
        let mut live = Vec::new();
        let mut speeds = Vec::new();
        for c in &self.can {
            match &c.iface {
                Some(i) => live.push(format!("can.iface {i:?}")),
                None => speeds.push(c.speed),
            }
        }
        if let Some(g) = &self.gnss {
            match &g.device {
                Some(d) => live.push(format!("gnss.device {}", d.display())),
                None => speeds.push(g.speed),
            }
        }
        if speeds.is_empty() {
            return Ok(InputTiming::Live);
        }
        if let Some(l) = live.first() {
            return Err(format!(
                "{l} is a live input but other inputs are logs; logs and live inputs cannot be mixed (their clocks differ)"
            ));
        }
        let given: Vec<f64> = speeds.iter().flatten().copied().collect();
        let speed = given.first().copied().unwrap_or(1.0);
        if !(speed.is_finite() && (0.01..=1000.0).contains(&speed)) {
            return Err(format!("log replay speed {speed} must be in 0.01..=1000"));
        }
        if given.iter().any(|s| *s != speed) {
            return Err(format!(
                "log inputs have different `speed`s ({given:?}); they share one clock, give one speed"
            ));
        }
        Ok(InputTiming::Logs { speed })
    }

    fn validate(&self) -> Result<(), String> {
        let iface_ok = |s: &str| !s.is_empty() && s.len() < 16 && !s.contains(['/', ' ', '\0']);
        let mut seen = std::collections::BTreeSet::new();
        for c in &self.can {
            match (&c.iface, &c.log) {
                (Some(iface), None) => {
                    if !iface_ok(iface) {
                        return Err(format!(
                            "can.iface {iface:?} is not a valid interface name (1..15 chars)"
                        ));
                    }
                    if !seen.insert(iface.clone()) {
                        return Err(format!("can.iface {iface:?} is listed twice"));
                    }
                    if matches!(c.bus, Some(BusMap::Map(_))) {
                        return Err(format!(
                            "can.bus for interface {iface:?} must be one name, not a table"
                        ));
                    }
                    if c.speed.is_some() {
                        return Err(format!(
                            "can.speed only applies to a log input, not to interface {iface:?}"
                        ));
                    }
                }
                (None, Some(_)) => {
                    if c.fd {
                        return Err("can.fd only applies to an interface, not to a log".into());
                    }
                }
                _ => return Err("each [[can]] needs exactly one of `iface` or `log`".into()),
            }
        }
        self.input_timing()?;
        if self.output.enabled && !iface_ok(&self.output.iface) {
            return Err(format!(
                "output.iface {:?} is not a valid interface name",
                self.output.iface
            ));
        }
        let r = &self.output.rates;
        for (name, v) in [
            ("position_hz", r.position_hz),
            ("velocity_hz", r.velocity_hz),
            ("height_attitude_hz", r.height_attitude_hz),
            ("accuracy_hz", r.accuracy_hz),
            ("status_hz", r.status_hz),
        ] {
            if !(v.is_finite() && (0.0..=1000.0).contains(&v)) {
                return Err(format!("output.rates.{name} = {v} must be in 0..=1000 Hz"));
            }
        }
        for (name, id) in &self.output.ids {
            if *id > 0x1FFF_FFFF {
                return Err(format!(
                    "output.ids.{name} = {id:#x} does not fit a 29-bit CAN id"
                ));
            }
        }
        let max = self.output.max_frames_per_s;
        if !(max.is_finite() && max > 0.0 && max <= MAX_TX_FRAMES_PER_S) {
            return Err(format!(
                "output.max_frames_per_s = {max} must be in (0, {MAX_TX_FRAMES_PER_S}]"
            ));
        }
        // CANAV_Time goes with every position frame.
        let total = 2.0 * r.position_hz
            + r.velocity_hz
            + r.height_attitude_hz
            + r.accuracy_hz
            + r.status_hz;
        if self.output.enabled && total > max {
            return Err(format!(
                "output.rates ask for {total} frames/s (CANAV_Time counts with each position), above output.max_frames_per_s = {max}"
            ));
        }
        let f = &self.faults;
        for (name, v) in [
            ("wheel_speed_stale_s", f.wheel_speed_stale_s),
            ("yaw_rate_stale_s", f.yaw_rate_stale_s),
            ("gnss_stale_s", f.gnss_stale_s),
            ("reopen_min_s", f.reopen_min_s),
            ("reopen_max_s", f.reopen_max_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "faults.{name} = {v} must be a positive number of seconds"
                ));
            }
        }
        if f.reopen_max_s < f.reopen_min_s {
            return Err("faults.reopen_max_s must be >= reopen_min_s".into());
        }
        if !(self.state.save_interval_s.is_finite() && self.state.save_interval_s > 0.0) {
            return Err("state.save_interval_s must be positive".into());
        }
        if self.channels.input_capacity == 0 || self.channels.output_capacity == 0 {
            return Err("channels capacities must be at least 1".into());
        }
        for (name, r) in [
            ("gpsd", self.gpsd.as_ref().map(|g| g.validate())),
            ("nmea_out", self.nmea_out.as_ref().map(|n| n.validate())),
            ("mqtt", self.mqtt.as_ref().map(|m| m.validate())),
        ] {
            if let Some(Err(e)) = r {
                return Err(format!("[{name}] {e}"));
            }
        }
        if let Some(g) = &self.gnss {
            if g.device.is_some() == g.log.is_some() {
                return Err("[gnss] needs exactly one of `device` or `log`".into());
            }
            if g.baud == 0 {
                return Err("gnss.baud must be positive".into());
            }
            if !(g.latency_s.is_finite() && (0.0..=1.0).contains(&g.latency_s)) {
                return Err("gnss.latency_s must be in 0..=1 s".into());
            }
            if !(g.epoch_gap_s.is_finite() && (0.001..=1.0).contains(&g.epoch_gap_s)) {
                return Err("gnss.epoch_gap_s must be in 0.001..=1 s".into());
            }
            if let Some(d) = &g.date {
                if g.date().is_none() {
                    return Err(format!("gnss.date {d:?} is not a YYYY-MM-DD date"));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
vehicle = "vehicles/reference.toml"
[[can]]
iface = "vcan0"
bus = "can0"
[gnss]
device = "/dev/ttyACM0"
baud = 115200
[output]
iface = "vcan1"
ids = { CANAV_Position = 0x18FF0100 }
"#;

    #[test]
    fn parses_and_resolves_relative_paths() {
        let cfg = ServiceConfig::parse(MINIMAL, Path::new("/etc/canav")).unwrap();
        assert_eq!(cfg.vehicle, Path::new("/etc/canav/vehicles/reference.toml"));
        assert_eq!(cfg.output.dbc, Path::new("/etc/canav/dbc/canav.dbc"));
        assert_eq!(
            cfg.gnss.as_ref().unwrap().device.as_deref(),
            Some(Path::new("/dev/ttyACM0"))
        );
        assert_eq!(cfg.input_timing(), Ok(InputTiming::Live));
        assert_eq!(cfg.can[0].bus_name(), "can0");
        assert_eq!(cfg.output.ids["CANAV_Position"], 0x18FF0100);
        assert_eq!(cfg.metrics.bind.port(), 9898);
        assert_eq!(cfg.faults.wheel_speed_stale_s, 0.5);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_errors() {
        let typo = MINIMAL.replace("baud", "baudrate");
        assert!(matches!(
            ServiceConfig::parse(&typo, Path::new(".")),
            Err(ConfigError::Parse { .. })
        ));
        let bad_rate = format!("{MINIMAL}\n[output.rates]\nposition_hz = -1\n");
        // [output.rates] after [output] table keys is valid TOML; the value is not.
        assert!(matches!(
            ServiceConfig::parse(&bad_rate, Path::new(".")),
            Err(ConfigError::Invalid { .. })
        ));
        let long_iface = MINIMAL.replace("iface = \"vcan0\"", "iface = \"a-very-long-interface\"");
        assert!(matches!(
            ServiceConfig::parse(&long_iface, Path::new(".")),
            Err(ConfigError::Invalid { .. })
        ));
        let dup = format!("{MINIMAL}\n[[can]]\niface = \"vcan0\"\n");
        assert!(ServiceConfig::parse(&dup, Path::new(".")).is_err());
    }

    #[test]
    fn nav_table_reaches_the_navigator_config() {
        let text =
            format!("{MINIMAL}\n[nav]\nsystem = \"mag-riss-gnss\"\n[nav.gnss]\nlatency_s = 0.0\n");
        let cfg = ServiceConfig::parse(&text, Path::new(".")).unwrap();
        let nav: crate::nav::NavConfig = toml::Value::Table(cfg.nav).try_into().unwrap();
        assert_eq!(nav.system, crate::nav::SystemKind::MagRissGnss);
        assert_eq!(nav.gnss.latency_s, 0.0);
        assert_eq!(
            nav.output_rate_hz,
            crate::nav::NavConfig::default().output_rate_hz
        );
    }

    #[test]
    fn log_inputs_share_one_clock_and_never_mix_with_live_ones() {
        let logs = r#"
vehicle = "v.toml"
[[can]]
log = "a.log"
bus = { vcan0 = "can0" }
speed = 4
[[can]]
log = "b.log"
bus = "radar"
[gnss]
log = "g.nmea"
[output]
log = "out.log"
"#;
        let cfg = ServiceConfig::parse(logs, Path::new("/d")).unwrap();
        assert_eq!(cfg.input_timing(), Ok(InputTiming::Logs { speed: 4.0 }));
        assert_eq!(cfg.can[0].log.as_deref(), Some(Path::new("/d/a.log")));
        assert_eq!(cfg.can[0].bus_name_for("vcan0"), "can0");
        assert_eq!(cfg.can[0].bus_name_for("can1"), "can1");
        assert_eq!(cfg.can[1].bus_name_for("anything"), "radar");
        assert_eq!(cfg.output.log.as_deref(), Some(Path::new("/d/out.log")));
        let mixed = logs.replace("log = \"b.log\"", "iface = \"vcan1\"");
        let e = ServiceConfig::parse(&mixed, Path::new(".")).unwrap_err();
        assert!(e.to_string().contains("cannot be mixed"), "{e}");
        let speeds = logs.replace("bus = \"radar\"", "bus = \"radar\"\nspeed = 2");
        assert!(ServiceConfig::parse(&speeds, Path::new(".")).is_err());
        let both = logs.replace("log = \"g.nmea\"", "log = \"g.nmea\"\ndevice = \"/dev/x\"");
        assert!(ServiceConfig::parse(&both, Path::new(".")).is_err());
    }

    #[test]
    fn shipped_sample_gateway_config_runs_on_the_bundled_logs() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/canav-sample.toml");
        let cfg = ServiceConfig::from_file(&path).unwrap();
        assert_eq!(cfg.input_timing(), Ok(InputTiming::Logs { speed: 1.0 }));
        for p in cfg.can.iter().filter_map(|c| c.log.as_ref()) {
            assert!(p.exists(), "{}", p.display());
        }
        assert!(cfg
            .gnss
            .as_ref()
            .and_then(|g| g.log.as_ref())
            .unwrap()
            .exists());
        assert!(cfg.vehicle.exists() && cfg.output.dbc.exists());
        assert!(cfg.gpsd.is_some() && cfg.nmea_out.is_some());
    }

    #[test]
    fn shipped_example_config_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/canav.toml");
        let cfg = ServiceConfig::from_file(&path).unwrap();
        assert!(!cfg.can.is_empty());
        assert!(cfg.output.dbc.exists(), "{}", cfg.output.dbc.display());
    }
}
