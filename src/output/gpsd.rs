//! gpsd JSON protocol server: canav as the GNSS source of gpsd clients (gpspipe, cgps, libgps
//! applications, chrony via gpsd-aware tools, Python `gps` module).
//!
//! Owns the subset of the protocol (gpsd_json(5), protocol 3.14 as gpsd 3.22) that real
//! clients use: `VERSION` on connect, `?WATCH={...}` (`enable`, `json`, `nmea`), `?POLL;`,
//! `?DEVICES;`, `?DEVICE;`, `?VERSION;`, and `TPV` reports at the configured rate. There is no
//! `SKY` (a fused solution has no satellites); clients accept TPV-only devices. Unknown
//! requests get an `ERROR` object, as from gpsd.
//!
//! Error estimates follow gpsd's convention of ~95 % bounds: `epx`/`epy`/`epv` are 1.96 σ of
//! the filter's east/north/up covariance, `eph` the 2-D 95 % radius (2.45 × the RMS of the
//! north and east σ). During dead reckoning `status` is gpsd's DR value (5), the value gpsd
//! itself reports for a receiver's GGA quality 6.

use std::fmt::Write as _;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use serde::Deserialize;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{broadcast, watch, Mutex};
use tokio::task::JoinHandle;

use super::{nmea_codec, Feed, OutputError, RateGate};
use crate::nav::{NavMode, Solution};
use crate::service::metrics::Metrics;

/// gpsd's TPV `status` for a dead-reckoning fix (gps.h `STATUS_DR`).
pub const STATUS_DR: u8 = 5;
/// Protocol revision of gpsd 3.22 (what libgps clients check).
const PROTO: (u32, u32) = (3, 14);
/// gpsd limits request lines to 80 characters; longer ones (up to this) are still read.
const MAX_REQUEST: usize = 1024;
/// A client that does not take a report within this time is disconnected.
const WRITE_TIMEOUT: Duration = Duration::from_secs(5);
const MAX_CLIENTS: usize = 64;

/// `[gpsd]` in canav.toml.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpsdConfig {
    /// TCP address to serve (gpsd's port is 2947; loopback unless clients are remote).
    #[serde(default = "default_bind")]
    pub bind: SocketAddr,
    /// TPV reports per second (on the solution time base; capped by the navigator's rate).
    #[serde(default = "one")]
    pub rate_hz: f64,
    /// The device name clients see (`device` of TPV, `path` of DEVICE).
    #[serde(default = "default_device")]
    pub device: String,
}

fn default_bind() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 2947))
}
fn one() -> f64 {
    1.0
}
fn default_device() -> String {
    "canav".into()
}

impl GpsdConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 100.0) {
            return Err(format!("rate_hz = {} must be in (0, 100]", self.rate_hz));
        }
        if self.device.is_empty() || self.device.contains(['"', '\\']) || !self.device.is_ascii() {
            return Err("device must be a non-empty ASCII name without quotes".into());
        }
        Ok(())
    }
}

/// ISO 8601 UTC with milliseconds, as gpsd writes `time`.
pub fn iso_time(t: f64) -> Option<String> {
    if !t.is_finite() {
        return None;
    }
    let ms = (t * 1000.0).round();
    if ms.abs() > 8.0e15 {
        return None;
    }
    let dt = chrono::DateTime::from_timestamp_millis(ms as i64)?;
    Some(dt.format("%Y-%m-%dT%H:%M:%S%.3fZ").to_string())
}

/// The TPV report of a solution (one JSON line without the newline); `None` for a solution
/// without a usable time or position.
pub fn tpv_json(s: &Solution, device: &str) -> Option<String> {
    let time = iso_time(s.t)?;
    if !(s.lat_deg.is_finite()
        && s.lon_deg.is_finite()
        && s.lat_deg.abs() <= 90.0
        && s.lon_deg.abs() <= 180.0)
    {
        return None;
    }
    let mut j = String::with_capacity(320);
    let _ = write!(j, "{{\"class\":\"TPV\",\"device\":\"{device}\"");
    if matches!(
        s.mode,
        NavMode::DeadReckoning | NavMode::Radar | NavMode::Fos
    ) {
        let _ = write!(j, ",\"status\":{STATUS_DR}");
    }
    let mode = if s.height_m.is_finite() { 3 } else { 2 };
    let _ = write!(
        j,
        ",\"mode\":{mode},\"time\":\"{time}\",\"ept\":0.005,\"lat\":{:.9},\"lon\":{:.9}",
        s.lat_deg, s.lon_deg
    );
    let mut num = |name: &str, v: f64, prec: usize| {
        if v.is_finite() {
            let _ = write!(j, ",\"{name}\":{v:.prec$}");
        }
    };
    num("altHAE", s.height_m, 3);
    num("epx", 1.96 * s.std_e_m, 3);
    num("epy", 1.96 * s.std_n_m, 3);
    num("epv", 1.96 * s.std_u_m, 3);
    let speed = s.vel_e_mps.hypot(s.vel_n_mps);
    let track = if speed > 0.1 {
        s.vel_e_mps
            .atan2(s.vel_n_mps)
            .to_degrees()
            .rem_euclid(360.0)
    } else {
        s.azimuth_deg
    };
    num("track", track, 4);
    num("speed", speed, 3);
    num("climb", s.vel_u_mps, 3);
    let rms_ne = ((s.std_n_m * s.std_n_m + s.std_e_m * s.std_e_m) / 2.0).sqrt();
    num("eph", 2.4477 * rms_ne, 3);
    j.push('}');
    Some(j)
}

fn version_json() -> String {
    format!(
        "{{\"class\":\"VERSION\",\"release\":\"3.22\",\"rev\":\"canav {}\",\"proto_major\":{},\"proto_minor\":{}}}",
        env!("CARGO_PKG_VERSION"),
        PROTO.0,
        PROTO.1
    )
}

fn device_json(cfg: &GpsdConfig, activated: &str) -> String {
    format!(
        "{{\"class\":\"DEVICE\",\"path\":\"{}\",\"driver\":\"canav\",\"activated\":\"{activated}\",\"flags\":1,\"native\":0,\"cycle\":{:.2}}}",
        cfg.device,
        1.0 / cfg.rate_hz
    )
}

/// What the client asked to receive.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Watch {
    pub enable: bool,
    pub json: bool,
    pub nmea: bool,
}

#[derive(Debug, Deserialize, Default)]
struct WatchArgs {
    enable: Option<bool>,
    json: Option<bool>,
    nmea: Option<bool>,
}

/// One parsed request of a request line.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    Version,
    Devices,
    Device,
    Poll,
    Watch(Option<serde_json::Value>),
    Unknown(String),
}

/// Splits a request line (`?WATCH={...};?POLL;`) into requests. Text that is not a request
/// becomes `Unknown` (answered with ERROR), never a panic.
pub fn parse_requests(line: &str) -> Vec<Request> {
    let mut out = Vec::new();
    let mut rest = line.trim();
    while let Some(r) = rest.strip_prefix(|c: char| c == ';' || c.is_whitespace()) {
        rest = r;
    }
    while !rest.is_empty() {
        let Some(body) = rest.strip_prefix('?') else {
            out.push(Request::Unknown(rest.chars().take(40).collect()));
            break;
        };
        let name_len = body
            .find(|c: char| !c.is_ascii_alphabetic())
            .unwrap_or(body.len());
        let name = &body[..name_len];
        let mut after = &body[name_len..];
        let mut arg = None;
        if let Some(a) = after.strip_prefix('=') {
            let mut de = serde_json::Deserializer::from_str(a).into_iter::<serde_json::Value>();
            match de.next() {
                Some(Ok(v)) => {
                    arg = Some(v);
                    after = &a[de.byte_offset()..];
                }
                _ => {
                    out.push(Request::Unknown(format!("{name}=")));
                    break;
                }
            }
        }
        out.push(match name {
            "VERSION" => Request::Version,
            "DEVICES" => Request::Devices,
            "DEVICE" => Request::Device,
            "POLL" => Request::Poll,
            "WATCH" => Request::Watch(arg),
            other => Request::Unknown(other.chars().take(40).collect()),
        });
        rest = after.trim_start_matches(|c: char| c == ';' || c.is_whitespace());
    }
    out
}

impl Watch {
    /// Applies `?WATCH=` arguments (gpsd: `enable` defaults to true, `json` to true when
    /// neither json nor nmea is given).
    pub fn apply(&mut self, arg: Option<&serde_json::Value>) {
        let a: WatchArgs = arg
            .and_then(|v| serde_json::from_value(v.clone()).ok())
            .unwrap_or_default();
        self.enable = a.enable.unwrap_or(true);
        if let Some(j) = a.json {
            self.json = j;
        }
        if let Some(n) = a.nmea {
            self.nmea = n;
        }
        if self.enable && !self.json && !self.nmea {
            self.json = true;
        }
    }

    fn to_json(self) -> String {
        format!(
            "{{\"class\":\"WATCH\",\"enable\":{},\"json\":{},\"nmea\":{},\"raw\":0,\"scaled\":false,\"timing\":false,\"split24\":false,\"pps\":false}}",
            self.enable, self.json, self.nmea
        )
    }
}

struct Shared {
    cfg: GpsdConfig,
    activated: String,
    /// Last gated solution, for `?POLL;`.
    last: Mutex<Option<Solution>>,
}

/// Binds the listener, then serves clients until shutdown.
pub async fn start(
    cfg: &GpsdConfig,
    feed: &Feed,
    metrics: &Metrics,
    shutdown: watch::Receiver<bool>,
) -> Result<(SocketAddr, JoinHandle<()>), OutputError> {
    let listener = TcpListener::bind(cfg.bind)
        .await
        .map_err(|source| OutputError::Bind {
            what: "gpsd",
            addr: cfg.bind,
            source,
        })?;
    let addr = listener.local_addr().map_err(|source| OutputError::Bind {
        what: "gpsd",
        addr: cfg.bind,
        source,
    })?;
    tracing::info!(%addr, "serving the gpsd JSON protocol");
    let shared = Arc::new(Shared {
        cfg: cfg.clone(),
        activated: iso_time(crate::service::now_unix()).unwrap_or_default(),
        last: Mutex::new(None),
    });
    let task = tokio::spawn(accept_loop(
        listener,
        shared,
        feed.clone(),
        metrics.clone(),
        shutdown,
    ));
    Ok((addr, task))
}

async fn accept_loop(
    listener: TcpListener,
    shared: Arc<Shared>,
    feed: Feed,
    metrics: Metrics,
    mut shutdown: watch::Receiver<bool>,
) {
    let clients = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    // The POLL cache follows the stream even with no client connected.
    let mut poll_rx = feed.subscribe();
    let mut poll_gate = RateGate::new(shared.cfg.rate_hz);
    let dropped = metrics.drop_counter("output", "gpsd");
    loop {
        tokio::select! {
            _ = shutdown.changed() => break,
            s = super::next_solution(&mut poll_rx, &dropped) => match s {
                Some(s) if poll_gate.pass(s.t) => *shared.last.lock().await = Some(s),
                Some(_) => {}
                None => {
                    // Navigator gone: keep serving requests until shutdown.
                    let _ = shutdown.wait_for(|v| *v).await;
                    break;
                }
            },
            r = listener.accept() => match r {
                Ok((sock, peer)) => {
                    let n = clients.load(std::sync::atomic::Ordering::Relaxed);
                    if n >= MAX_CLIENTS {
                        tracing::warn!(%peer, "gpsd: too many clients; refusing");
                        continue;
                    }
                    clients.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let c = clients.clone();
                    let fut = client(sock, shared.clone(), feed.subscribe(), dropped.clone(), shutdown.clone());
                    tokio::spawn(async move {
                        if let Err(e) = fut.await {
                            tracing::debug!(%peer, error = %e, "gpsd client ended");
                        }
                        c.fetch_sub(1, std::sync::atomic::Ordering::Relaxed);
                    });
                }
                Err(e) => {
                    tracing::warn!(error = %e, "gpsd: accept failed");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        }
    }
}

async fn send(w: &mut tokio::net::tcp::OwnedWriteHalf, text: &str) -> std::io::Result<()> {
    match tokio::time::timeout(WRITE_TIMEOUT, w.write_all(text.as_bytes())).await {
        Ok(r) => r,
        Err(_) => Err(std::io::Error::new(
            std::io::ErrorKind::TimedOut,
            "client does not read",
        )),
    }
}

async fn client(
    sock: TcpStream,
    shared: Arc<Shared>,
    mut rx: broadcast::Receiver<Solution>,
    dropped: prometheus_client::metrics::counter::Counter,
    mut shutdown: watch::Receiver<bool>,
) -> std::io::Result<()> {
    let _ = sock.set_nodelay(true);
    let (r, mut w) = sock.into_split();
    let mut lines = BufReader::new(r.take(u64::MAX));
    send(&mut w, &(version_json() + "\r\n")).await?;
    let mut watch = Watch::default();
    let mut gate = RateGate::new(shared.cfg.rate_hz);
    let mut line = String::new();
    loop {
        line.clear();
        tokio::select! {
            _ = shutdown.changed() => return Ok(()),
            n = read_request(&mut lines, &mut line) => {
                if n? == 0 {
                    return Ok(());
                }
                let mut reply = String::new();
                for req in parse_requests(&line) {
                    answer(&req, &shared, &mut watch, &mut reply).await;
                }
                if !reply.is_empty() {
                    send(&mut w, &reply).await?;
                }
            }
            s = super::next_solution(&mut rx, &dropped) => {
                let Some(s) = s else {
                    let _ = shutdown.wait_for(|v| *v).await;
                    return Ok(());
                };
                if !(watch.enable && gate.pass(s.t)) {
                    continue;
                }
                let mut out = String::new();
                if watch.json {
                    if let Some(j) = tpv_json(&s, &shared.cfg.device) {
                        out.push_str(&j);
                        out.push_str("\r\n");
                    }
                }
                if watch.nmea {
                    if let Some(n) = nmea_codec::epoch_sentences(&s) {
                        out.push_str(&n);
                    }
                }
                if !out.is_empty() {
                    send(&mut w, &out).await?;
                }
            }
        }
    }
}

/// Reads one request line, bounded (a client sending endless garbage is cut off).
async fn read_request(
    r: &mut BufReader<tokio::io::Take<tokio::net::tcp::OwnedReadHalf>>,
    line: &mut String,
) -> std::io::Result<usize> {
    r.get_mut().set_limit(MAX_REQUEST as u64);
    let n = r.read_line(line).await?;
    if n > 0 && !line.ends_with('\n') && n >= MAX_REQUEST {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "request line too long",
        ));
    }
    Ok(n)
}

async fn answer(req: &Request, shared: &Shared, watch: &mut Watch, reply: &mut String) {
    let devices = || {
        format!(
            "{{\"class\":\"DEVICES\",\"devices\":[{}]}}\r\n",
            device_json(&shared.cfg, &shared.activated)
        )
    };
    match req {
        Request::Version => {
            reply.push_str(&version_json());
            reply.push_str("\r\n");
        }
        Request::Devices => reply.push_str(&devices()),
        Request::Device => {
            reply.push_str(&device_json(&shared.cfg, &shared.activated));
            reply.push_str("\r\n");
        }
        Request::Watch(arg) => {
            watch.apply(arg.as_ref());
            if watch.enable {
                reply.push_str(&devices());
            }
            reply.push_str(&watch.to_json());
            reply.push_str("\r\n");
        }
        Request::Poll => {
            let last = shared.last.lock().await.clone();
            let tpv = last
                .as_ref()
                .and_then(|s| tpv_json(s, &shared.cfg.device))
                .unwrap_or_default();
            let time = iso_time(crate::service::now_unix()).unwrap_or_default();
            let _ = write!(
                reply,
                "{{\"class\":\"POLL\",\"time\":\"{time}\",\"active\":{},\"tpv\":[{tpv}],\"sky\":[]}}\r\n",
                u8::from(last.is_some())
            );
        }
        Request::Unknown(what) => {
            let what: String = what
                .chars()
                .filter(|c| c.is_ascii_graphic() && *c != '"' && *c != '\\')
                .collect();
            let _ = write!(
                reply,
                "{{\"class\":\"ERROR\",\"message\":\"Unrecognized request '{what}'\"}}\r\n"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::SystemKind;
    use proptest::prelude::*;

    fn sol(mode: NavMode) -> Solution {
        Solution {
            t: 1533226488.3,
            lat_deg: 37.721,
            lon_deg: -122.4723,
            height_m: 31.6,
            vel_e_mps: 0.0,
            vel_n_mps: 8.0,
            vel_u_mps: 0.1,
            azimuth_deg: 0.5,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            h_std_m: 1.0,
            std_n_m: 0.6,
            std_e_m: 0.8,
            std_u_m: 1.5,
            mode,
            system: SystemKind::RissGnss,
            integrity: Default::default(),
        }
    }

    #[test]
    fn tpv_carries_the_solution_and_95_percent_errors() {
        let j: serde_json::Value =
            serde_json::from_str(&tpv_json(&sol(NavMode::Gnss), "canav").unwrap()).unwrap();
        assert_eq!(j["class"], "TPV");
        assert_eq!(j["mode"], 3);
        assert_eq!(j["time"], "2018-08-02T16:14:48.300Z");
        assert!(j.get("status").is_none());
        assert!((j["lat"].as_f64().unwrap() - 37.721).abs() < 1e-9);
        assert!((j["epx"].as_f64().unwrap() - 1.568).abs() < 1e-9);
        assert!((j["epy"].as_f64().unwrap() - 1.176).abs() < 1e-9);
        assert!((j["speed"].as_f64().unwrap() - 8.0).abs() < 1e-9);
        assert!(j["track"].as_f64().unwrap().abs() < 1e-9);
        let dr: serde_json::Value =
            serde_json::from_str(&tpv_json(&sol(NavMode::DeadReckoning), "x").unwrap()).unwrap();
        assert_eq!(dr["status"], 5);
        let mut bad = sol(NavMode::Gnss);
        bad.lat_deg = f64::NAN;
        assert!(tpv_json(&bad, "x").is_none());
    }

    #[test]
    fn requests_parse_like_gpsd_reads_them() {
        assert_eq!(
            parse_requests("?WATCH={\"enable\":true,\"json\":true};?POLL;\r\n"),
            vec![
                Request::Watch(Some(serde_json::json!({"enable":true,"json":true}))),
                Request::Poll
            ]
        );
        assert_eq!(parse_requests("?DEVICES;"), vec![Request::Devices]);
        assert_eq!(
            parse_requests("?FOO;"),
            vec![Request::Unknown("FOO".into())]
        );
        assert_eq!(
            parse_requests("hello"),
            vec![Request::Unknown("hello".into())]
        );
        assert_eq!(
            parse_requests("?WATCH={bad"),
            vec![Request::Unknown("WATCH=".into())]
        );
        let mut w = Watch::default();
        w.apply(Some(&serde_json::json!({"enable":true,"nmea":true})));
        assert_eq!(
            w,
            Watch {
                enable: true,
                json: false,
                nmea: true
            }
        );
        w.apply(Some(&serde_json::json!({"enable":false})));
        assert!(!w.enable);
    }

    proptest! {
        #[test]
        fn request_parser_never_panics(s in "\\PC{0,200}") {
            let _ = parse_requests(&s);
        }
    }
}
