//! MQTT publishing: JSON solutions at a configured rate, a health summary at a lower rate,
//! an `online` flag with a last will, for fleets that collect vehicle data through a broker.
//!
//! Owns the broker connection (rumqttc), its options (URL, QoS, client id, credentials and TLS
//! material read from files) and the behaviour while the broker is away: publications queue
//! in rumqttc's bounded request channel (`buffer` messages) and are sent, in order, after the
//! reconnect; when the queue is full the newest solution is dropped and counted
//! (`canav_channel_dropped_total{channel="output",source="mqtt"}`). Reconnects back off
//! exponentially (`reconnect_min_s` .. `reconnect_max_s`). Each solution carries a sequence
//! number (`seq`), so a subscriber can count what it missed.
//!
//! TLS goes through native-tls (the system OpenSSL): with `libssl-dev` present it compiles in
//! seconds, where rustls would build ring or aws-lc from C sources.

use std::path::{Path, PathBuf};
use std::time::Duration;

use rumqttc::{AsyncClient, Event, LastWill, MqttOptions, Packet, QoS, Transport};
use serde::{Deserialize, Serialize};
use tokio::sync::watch;
use tokio::task::JoinHandle;

use super::{Feed, Health, OutputError, RateGate};
use crate::nav::Solution;
use crate::service::metrics::Metrics;

/// `[mqtt]` in canav.toml. `{vehicle}` in topics and the client id is replaced by the vehicle
/// profile's name (lower case, `[a-z0-9_-]`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MqttConfig {
    /// `mqtt://host[:port]` (1883) or `mqtts://host[:port]` (TLS, 8883).
    pub url: String,
    #[serde(default = "default_topic")]
    pub topic: String,
    /// Health/metrics summary topic; absent = no health messages.
    pub health_topic: Option<String>,
    /// Retained `{"online":true}` after each connect; the broker publishes the last will
    /// `{"online":false}` here when canav disappears.
    #[serde(default = "default_online_topic")]
    pub online_topic: String,
    /// 0, 1 or 2.
    #[serde(default = "one_u8")]
    pub qos: u8,
    #[serde(default = "default_client_id")]
    pub client_id: String,
    /// Solutions per second (solution time base).
    #[serde(default = "one_f64")]
    pub rate_hz: f64,
    /// Seconds between health messages.
    #[serde(default = "default_health_interval")]
    pub health_interval_s: f64,
    /// Messages held while the broker is unreachable (then the newest are dropped).
    #[serde(default = "default_buffer")]
    pub buffer: usize,
    #[serde(default = "default_keep_alive")]
    pub keep_alive_s: f64,
    #[serde(default = "default_reconnect_min")]
    pub reconnect_min_s: f64,
    #[serde(default = "default_reconnect_max")]
    pub reconnect_max_s: f64,
    pub username: Option<String>,
    /// File whose content (trailing newline removed) is the password.
    pub password_file: Option<PathBuf>,
    /// PEM CA certificate(s) that sign the broker's certificate (mqtts://); absent = the
    /// system's trust store.
    pub ca_file: Option<PathBuf>,
    /// Client certificate and key as PKCS#12 (`openssl pkcs12 -export`), for brokers that
    /// require client certificates, and the file holding its password.
    pub client_p12_file: Option<PathBuf>,
    pub client_p12_password_file: Option<PathBuf>,
}

fn default_topic() -> String {
    "canav/{vehicle}/solution".into()
}
fn default_online_topic() -> String {
    "canav/{vehicle}/online".into()
}
fn default_client_id() -> String {
    "canav-{vehicle}".into()
}
fn one_u8() -> u8 {
    1
}
fn one_f64() -> f64 {
    1.0
}
fn default_health_interval() -> f64 {
    10.0
}
fn default_buffer() -> usize {
    1000
}
fn default_keep_alive() -> f64 {
    15.0
}
fn default_reconnect_min() -> f64 {
    0.5
}
fn default_reconnect_max() -> f64 {
    30.0
}

/// Where the broker is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BrokerUrl {
    pub host: String,
    pub port: u16,
    pub tls: bool,
}

impl BrokerUrl {
    pub fn parse(url: &str) -> Result<Self, String> {
        let (tls, rest) = if let Some(r) = url.strip_prefix("mqtt://") {
            (false, r)
        } else if let Some(r) = url.strip_prefix("mqtts://") {
            (true, r)
        } else {
            return Err(format!("url {url:?} must start with mqtt:// or mqtts://"));
        };
        let rest = rest.trim_end_matches('/');
        if rest.contains(['/', '@', '?', '#']) {
            return Err(format!(
                "url {url:?}: only mqtt[s]://host[:port] (credentials go in username/password_file)"
            ));
        }
        let (host, port) = match rest.rsplit_once(':') {
            Some((h, p)) if !h.ends_with(']') || h.starts_with('[') => {
                let port: u16 = p
                    .parse()
                    .map_err(|_| format!("url {url:?}: bad port {p:?}"))?;
                (h, port)
            }
            _ => (rest, if tls { 8883 } else { 1883 }),
        };
        let host = host.trim_start_matches('[').trim_end_matches(']');
        if host.is_empty() {
            return Err(format!("url {url:?} has no host"));
        }
        Ok(Self {
            host: host.to_string(),
            port,
            tls,
        })
    }
}

/// Topic-safe form of a vehicle name.
pub fn vehicle_slug(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() {
        "vehicle".into()
    } else {
        s
    }
}

impl MqttConfig {
    pub fn validate(&self) -> Result<(), String> {
        let url = BrokerUrl::parse(&self.url)?;
        if self.qos > 2 {
            return Err(format!("qos = {} must be 0, 1 or 2", self.qos));
        }
        for (name, t) in [
            ("topic", Some(&self.topic)),
            ("health_topic", self.health_topic.as_ref()),
            ("online_topic", Some(&self.online_topic)),
        ] {
            if let Some(t) = t {
                if t.is_empty() || t.contains(['+', '#', '\0']) {
                    return Err(format!(
                        "{name} {t:?} must be a non-empty topic without wildcards"
                    ));
                }
            }
        }
        if self.client_id.is_empty() {
            return Err("client_id must not be empty".into());
        }
        for (name, v) in [
            ("rate_hz", self.rate_hz),
            ("health_interval_s", self.health_interval_s),
            ("keep_alive_s", self.keep_alive_s),
            ("reconnect_min_s", self.reconnect_min_s),
            ("reconnect_max_s", self.reconnect_max_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v} must be positive"));
            }
        }
        if self.keep_alive_s < 1.0 {
            return Err("keep_alive_s must be at least 1 s".into());
        }
        if self.reconnect_max_s < self.reconnect_min_s {
            return Err("reconnect_max_s must be >= reconnect_min_s".into());
        }
        if self.buffer == 0 {
            return Err("buffer must be at least 1".into());
        }
        let tls_files = self.ca_file.is_some() || self.client_p12_file.is_some();
        if tls_files && !url.tls {
            return Err("ca_file/client_p12_file need an mqtts:// url".into());
        }
        if self.client_p12_password_file.is_some() && self.client_p12_file.is_none() {
            return Err("client_p12_password_file needs client_p12_file".into());
        }
        if self.password_file.is_some() && self.username.is_none() {
            return Err("password_file needs a username".into());
        }
        Ok(())
    }

    pub fn resolve_paths(&mut self, base: &Path) {
        for p in [
            &mut self.password_file,
            &mut self.ca_file,
            &mut self.client_p12_file,
            &mut self.client_p12_password_file,
        ]
        .into_iter()
        .flatten()
        {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
    }

    /// Replaces `{vehicle}` in the topics and the client id.
    pub fn set_vehicle(&mut self, vehicle_name: &str) {
        let slug = vehicle_slug(vehicle_name);
        for s in [&mut self.topic, &mut self.online_topic, &mut self.client_id] {
            *s = s.replace("{vehicle}", &slug);
        }
        if let Some(h) = self.health_topic.as_mut() {
            *h = h.replace("{vehicle}", &slug);
        }
    }

    fn qos(&self) -> QoS {
        match self.qos {
            0 => QoS::AtMostOnce,
            1 => QoS::AtLeastOnce,
            _ => QoS::ExactlyOnce,
        }
    }

    /// The client options, reading the credential and TLS files.
    fn options(&self) -> Result<MqttOptions, String> {
        let url = BrokerUrl::parse(&self.url)?;
        let mut o = MqttOptions::new(&self.client_id, &url.host, url.port);
        o.set_keep_alive(Duration::from_secs_f64(self.keep_alive_s));
        o.set_clean_session(true);
        o.set_last_will(LastWill::new(
            &self.online_topic,
            r#"{"online":false}"#,
            QoS::AtLeastOnce,
            true,
        ));
        if let Some(user) = &self.username {
            let pass = match &self.password_file {
                Some(p) => std::fs::read_to_string(p)
                    .map_err(|e| format!("password_file {}: {e}", p.display()))?
                    .trim_end_matches(['\r', '\n'])
                    .to_string(),
                None => String::new(),
            };
            o.set_credentials(user, pass);
        }
        if url.tls {
            o.set_transport(Transport::Tls(self.tls()?));
        }
        Ok(o)
    }

    /// TLS material, checked now (a bad file fails at start, not at every reconnect).
    fn tls(&self) -> Result<rumqttc::TlsConfiguration, String> {
        let read = |p: &PathBuf, what: &str| {
            std::fs::read(p).map_err(|e| format!("{what} {}: {e}", p.display()))
        };
        let Some(ca_path) = &self.ca_file else {
            if self.client_p12_file.is_some() {
                return Err("client_p12_file needs ca_file (the broker's CA)".into());
            }
            return Ok(rumqttc::TlsConfiguration::Native);
        };
        let ca = read(ca_path, "ca_file")?;
        native_tls::Certificate::from_pem(&ca)
            .map_err(|e| format!("ca_file {}: {e}", ca_path.display()))?;
        let client_auth = match &self.client_p12_file {
            Some(p) => {
                let der = read(p, "client_p12_file")?;
                let password = match &self.client_p12_password_file {
                    Some(pw) => String::from_utf8_lossy(&read(pw, "client_p12_password_file")?)
                        .trim_end_matches(['\r', '\n'])
                        .to_string(),
                    None => String::new(),
                };
                native_tls::Identity::from_pkcs12(&der, &password)
                    .map_err(|e| format!("client_p12_file {}: {e}", p.display()))?;
                Some((der, password))
            }
            None => None,
        };
        Ok(rumqttc::TlsConfiguration::SimpleNative { ca, client_auth })
    }
}

/// One published solution: the solution's fields plus a sequence number and ISO time.
#[derive(Serialize)]
struct SolutionMsg<'a> {
    seq: u64,
    time: String,
    #[serde(flatten)]
    s: &'a Solution,
    speed_mps: f64,
}

#[derive(Serialize)]
struct HealthMsg<'a> {
    online: bool,
    time: String,
    /// Solutions published since start / dropped because the queue was full.
    published: u64,
    dropped: u64,
    #[serde(flatten)]
    h: &'a Health,
}

/// Reads the credential/TLS files and starts the publisher; a bad file fails at start.
pub fn start(
    cfg: &MqttConfig,
    feed: &Feed,
    metrics: &Metrics,
    shutdown: watch::Receiver<bool>,
) -> Result<JoinHandle<()>, OutputError> {
    let opts = cfg.options().map_err(OutputError::Mqtt)?;
    let (client, eventloop) = AsyncClient::new(opts, cfg.buffer);
    tracing::info!(url = %cfg.url, topic = %cfg.topic, client_id = %cfg.client_id, "publishing solutions over MQTT");
    Ok(tokio::spawn(run(
        cfg.clone(),
        client,
        eventloop,
        feed.clone(),
        metrics.clone(),
        shutdown,
    )))
}

async fn run(
    cfg: MqttConfig,
    client: AsyncClient,
    eventloop: rumqttc::EventLoop,
    feed: Feed,
    metrics: Metrics,
    mut shutdown: watch::Receiver<bool>,
) {
    // The event loop runs in its own task: a connect or TLS handshake in progress must not be
    // cancelled every time a solution arrives.
    let mut driver = tokio::spawn(drive(
        eventloop,
        cfg.clone(),
        client.clone(),
        shutdown.clone(),
    ));
    let dropped = metrics.drop_counter("output", "mqtt");
    let mut rx = feed.subscribe();
    let health = feed.health();
    let mut gate = RateGate::new(cfg.rate_hz);
    let qos = cfg.qos();
    let mut seq = 0u64;
    let mut n_dropped = 0u64;
    let mut health_tick = tokio::time::interval(Duration::from_secs_f64(cfg.health_interval_s));
    health_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut feed_open = true;
    loop {
        tokio::select! {
            _ = shutdown.changed() => break,
            s = super::next_solution(&mut rx, &dropped), if feed_open => {
                let Some(s) = s else {
                    feed_open = false;
                    continue;
                };
                if !gate.pass(s.t) {
                    continue;
                }
                let msg = SolutionMsg {
                    seq,
                    time: super::gpsd::iso_time(s.t).unwrap_or_default(),
                    s: &s,
                    speed_mps: s.vel_e_mps.hypot(s.vel_n_mps),
                };
                seq += 1;
                let Ok(payload) = serde_json::to_vec(&msg) else { continue };
                if client.try_publish(&cfg.topic, qos, false, payload).is_err() {
                    dropped.inc();
                    n_dropped += 1;
                }
            }
            _ = health_tick.tick(), if cfg.health_topic.is_some() => {
                let Some(topic) = &cfg.health_topic else { continue };
                let h = health.borrow().clone();
                let msg = HealthMsg {
                    online: true,
                    time: super::gpsd::iso_time(crate::service::now_unix()).unwrap_or_default(),
                    published: seq - n_dropped.min(seq),
                    dropped: n_dropped,
                    h: &h,
                };
                if let Ok(payload) = serde_json::to_vec(&msg) {
                    if client.try_publish(topic, QoS::AtMostOnce, false, payload).is_err() {
                        dropped.inc();
                    }
                }
            }
        }
    }
    // A clean disconnect: the broker does not publish the last will, so say it ourselves;
    // the driver sends what is queued, then the DISCONNECT (bounded wait).
    let _ = client.try_publish(
        &cfg.online_topic,
        QoS::AtLeastOnce,
        true,
        r#"{"online":false}"#,
    );
    let _ = client.try_disconnect();
    if tokio::time::timeout(Duration::from_secs(2), &mut driver)
        .await
        .is_err()
    {
        driver.abort();
    }
}

/// Polls the event loop: connects, reconnects with backoff, publishes the online flag after
/// every CONNACK. Ends at shutdown (once the DISCONNECT is out, when connected).
async fn drive(
    mut eventloop: rumqttc::EventLoop,
    cfg: MqttConfig,
    client: AsyncClient,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut backoff =
        crate::service::can_io::Backoff::new(cfg.reconnect_min_s, cfg.reconnect_max_s);
    let mut connected = false;
    let mut stopping = false;
    let mut last_err: Option<String> = None;
    loop {
        let ev = tokio::select! {
            ev = eventloop.poll() => ev,
            _ = shutdown.changed(), if !stopping => {
                stopping = true;
                if !connected {
                    return;
                }
                continue;
            }
        };
        match ev {
            Ok(Event::Incoming(Packet::ConnAck(_))) => {
                tracing::info!(url = %cfg.url, "MQTT broker connected");
                connected = true;
                last_err = None;
                backoff.reset();
                let _ = client.try_publish(
                    &cfg.online_topic,
                    QoS::AtLeastOnce,
                    true,
                    r#"{"online":true}"#,
                );
            }
            Ok(Event::Outgoing(rumqttc::Outgoing::Disconnect)) if stopping => return,
            Ok(_) => {}
            Err(e) => {
                if stopping {
                    return;
                }
                let msg = e.to_string();
                if connected {
                    tracing::warn!(url = %cfg.url, error = %msg, "MQTT connection lost; reconnecting with backoff");
                } else if last_err.as_deref() != Some(&msg) {
                    tracing::warn!(url = %cfg.url, error = %msg, "MQTT broker unreachable; retrying with backoff");
                }
                last_err = Some(msg);
                connected = false;
                tokio::select! {
                    _ = tokio::time::sleep(backoff.next_delay()) => {}
                    _ = shutdown.changed(), if !stopping => return,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_parse_with_default_ports() {
        assert_eq!(
            BrokerUrl::parse("mqtt://127.0.0.1:1884").unwrap(),
            BrokerUrl {
                host: "127.0.0.1".into(),
                port: 1884,
                tls: false
            }
        );
        assert_eq!(BrokerUrl::parse("mqtts://broker.local").unwrap().port, 8883);
        assert_eq!(BrokerUrl::parse("mqtt://[::1]:1883").unwrap().host, "::1");
        assert!(BrokerUrl::parse("http://x").is_err());
        assert!(BrokerUrl::parse("mqtt://user:pw@host").is_err());
        assert!(BrokerUrl::parse("mqtt://host:99999").is_err());
        assert!(BrokerUrl::parse("mqtt://").is_err());
    }

    #[test]
    fn vehicle_placeholder_and_validation() {
        let mut c: MqttConfig = toml::from_str("url = \"mqtt://127.0.0.1\"").unwrap();
        c.set_vehicle("Toyota RAV4 2017");
        assert_eq!(c.topic, "canav/toyota_rav4_2017/solution");
        assert_eq!(c.client_id, "canav-toyota_rav4_2017");
        assert!(c.validate().is_ok());
        c.qos = 3;
        assert!(c.validate().is_err());
        let tls_on_plain: MqttConfig =
            toml::from_str("url = \"mqtt://h\"\nca_file = \"ca.pem\"").unwrap();
        assert!(tls_on_plain.validate().is_err());
        let wildcard: MqttConfig = toml::from_str("url = \"mqtt://h\"\ntopic = \"a/#\"").unwrap();
        assert!(wildcard.validate().is_err());
    }
}
