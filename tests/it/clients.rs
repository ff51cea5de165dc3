//! The gateway without a car, seen by the clients fleets already run: `canav run` on the
//! bundled sample logs (`[[can]] log`, `[gnss] log`) serving
//! - the gpsd JSON protocol to the real `gpspipe -w` (Debian gpsd-clients),
//! - NMEA 0183 over TCP to a real `gpsd -N -n tcp://...`, whose TPVs `gpspipe` reads,
//! - MQTT to a real `mosquitto` broker read by `mosquitto_sub`, across a broker restart.
//!
//! The expected positions come from an independent path: the same logs through the offline
//! replay (`canav::replay::run_replay`, no service, no clocks), plus the sample's truth. The
//! NMEA test removes 20 s of GNSS from the log, so the DR indicators (GGA quality 6, RMC mode
//! E) must reach gpsd and come back as gpsd's own DR status. Tools that are absent skip the
//! test with a SKIPPED line (a failure under CI=true; `.ci/run` installs them).

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use canav::nav::{NavConfig, Solution};
use canav::replay::{run_replay, ReplayInput};
use canav::vehicle::VehicleProfile;

use crate::common::root;

// ---------------------------------------------------------------------------------------------
// Helpers shared with `clients_rav4`.

/// The path of a system tool (PATH, then the sbin directories where gpsd and mosquitto live).
pub fn tool(name: &str) -> Option<PathBuf> {
    let path = std::env::var("PATH").unwrap_or_default();
    let found = path
        .split(':')
        .chain(["/usr/sbin", "/sbin", "/usr/bin", "/usr/local/sbin"])
        .map(|d| Path::new(d).join(name))
        .find(|p| p.is_file());
    found
}

/// The tools, or None after printing why the test is skipped (a panic under CI=true).
pub fn tools(test: &str, names: &[&str]) -> Option<Vec<PathBuf>> {
    let found: Vec<Option<PathBuf>> = names.iter().map(|n| tool(n)).collect();
    let missing: Vec<&str> = names
        .iter()
        .zip(&found)
        .filter(|(_, f)| f.is_none())
        .map(|(n, _)| *n)
        .collect();
    if missing.is_empty() {
        return Some(found.into_iter().flatten().collect());
    }
    let msg = format!(
        "SKIPPED {test}: {} not installed (apt-get install gpsd gpsd-clients mosquitto mosquitto-clients)",
        missing.join(", ")
    );
    if std::env::var("CI").as_deref() == Ok("true") {
        panic!("{msg} (CI=true: tools must be installed by .ci/run)");
    }
    eprintln!("{msg}");
    None
}

/// A loopback port nobody listens on now.
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("an ephemeral port")
}

pub fn wait_port(port: u16, timeout: Duration) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if TcpStream::connect(("127.0.0.1", port)).is_ok() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

pub fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("canav-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A child process whose stdout lines are collected; SIGTERM then SIGKILL on drop.
pub struct Proc {
    /// For messages (and the name of its stderr file).
    pub name: String,
    pub child: Child,
    pub lines: Arc<Mutex<Vec<String>>>,
    pub stderr_path: PathBuf,
}

impl Proc {
    pub fn spawn(name: &str, cmd: &mut Command, dir: &Path) -> Proc {
        let stderr_path = dir.join(format!("{name}.stderr"));
        let err = std::fs::File::create(&stderr_path).unwrap();
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(err))
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        let lines = Arc::new(Mutex::new(Vec::new()));
        let out = child.stdout.take().unwrap();
        let l = lines.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                l.lock().unwrap().push(line);
            }
        });
        Proc {
            name: name.into(),
            child,
            lines,
            stderr_path,
        }
    }

    pub fn lines(&self) -> Vec<String> {
        self.lines.lock().unwrap().clone()
    }

    /// Waits until `pred` holds for the collected lines.
    pub fn wait_for(&self, timeout: Duration, pred: impl Fn(&[String]) -> bool) -> bool {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if pred(&self.lines.lock().unwrap()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        pred(&self.lines.lock().unwrap())
    }

    pub fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    pub fn stderr(&self) -> String {
        format!(
            "--- {} stderr ---\n{}",
            self.name,
            std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
        )
    }

    pub fn signal(&self, sig: i32) {
        unsafe {
            libc::kill(self.child.id() as i32, sig);
        }
    }

    /// SIGTERM, wait up to `timeout`, then SIGKILL; the exit status.
    pub fn stop(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        if let Ok(Some(st)) = self.child.try_wait() {
            return Some(st);
        }
        self.signal(libc::SIGTERM);
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Ok(Some(st)) = self.child.try_wait() {
                return Some(st);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        self.child.wait().ok()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.alive() {
            self.stop(Duration::from_secs(3));
        }
    }
}

/// Starts `canav run --config CONFIG`.
pub fn canav_run(config: &Path, dir: &Path) -> Proc {
    Proc::spawn(
        "canav",
        Command::new(env!("CARGO_BIN_EXE_canav"))
            .args(["run", "--config"])
            .arg(config)
            .env("RUST_LOG", "info"),
        dir,
    )
}

/// A real gpsd reading canav's NMEA TCP output, serving on `port` (no control socket, no
/// daemonizing, polling the device without waiting for a client).
pub fn real_gpsd(gpsd: &Path, nmea_port: u16, port: u16, dir: &Path) -> Proc {
    real_gpsd_on(gpsd, &format!("tcp://127.0.0.1:{nmea_port}"), port, dir)
}

/// A real gpsd on any device (a tcp:// URL or a serial device path).
pub fn real_gpsd_on(gpsd: &Path, device: &str, port: u16, dir: &Path) -> Proc {
    Proc::spawn(
        "gpsd",
        Command::new(gpsd)
            .args(["-N", "-n", "-b", "-S"])
            .arg(port.to_string())
            .arg(device),
        dir,
    )
}

/// `gpspipe -w` on a gpsd-protocol port.
pub fn gpspipe(gpspipe: &Path, port: u16, dir: &Path, name: &str) -> Proc {
    Proc::spawn(
        name,
        Command::new(gpspipe)
            .arg("-w")
            .arg(format!("127.0.0.1:{port}")),
        dir,
    )
}

/// A TPV with a position, as gpspipe printed it.
#[derive(Debug, Clone)]
pub struct Tpv {
    pub t: f64,
    pub lat: f64,
    pub lon: f64,
    pub alt_hae: Option<f64>,
    pub speed: Option<f64>,
    pub track: Option<f64>,
    pub status: Option<u64>,
    pub mode: u64,
    pub epx: Option<f64>,
    pub device: String,
}

pub fn tpvs(lines: &[String]) -> Vec<Tpv> {
    lines
        .iter()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|j| j["class"] == "TPV" && j["lat"].is_number())
        .filter_map(|j| {
            let time = j["time"].as_str()?;
            let t = chrono::DateTime::parse_from_rfc3339(time).ok()?;
            Some(Tpv {
                t: t.timestamp_millis() as f64 / 1000.0,
                lat: j["lat"].as_f64()?,
                lon: j["lon"].as_f64()?,
                alt_hae: j["altHAE"].as_f64(),
                speed: j["speed"].as_f64(),
                track: j["track"].as_f64(),
                status: j["status"].as_u64(),
                mode: j["mode"].as_u64().unwrap_or(0),
                epx: j["epx"].as_f64(),
                device: j["device"].as_str().unwrap_or("").to_string(),
            })
        })
        .collect()
}

/// Horizontal distance, metres (local flat earth; fine at these separations).
pub fn dist_m(lat1: f64, lon1: f64, lat2: f64, lon2: f64) -> f64 {
    let r = 6_371_000.0;
    let dn = (lat2 - lat1).to_radians() * r;
    let de = (lon2 - lon1).to_radians() * r * lat1.to_radians().cos();
    dn.hypot(de)
}

/// The solution at exactly time `t` (solutions are on a 10 Hz grid; 1 ms tolerance).
pub fn at(sols: &[Solution], t: f64) -> Option<&Solution> {
    let i = sols.partition_point(|s| s.t < t - 0.001);
    sols.get(i).filter(|s| (s.t - t).abs() <= 0.001)
}

/// `canav.toml` text for log inputs plus the given output sections.
pub fn log_config(
    vehicle: &Path,
    can_log: &Path,
    nmea_log: &Path,
    speed: f64,
    dir: &Path,
    outputs: &str,
) -> PathBuf {
    let text = format!(
        r#"vehicle = "{}"
[[can]]
log = "{}"
speed = {speed}
[gnss]
log = "{}"
[output]
iface = "can9"
log = "{}"
dbc = "{}"
[state]
dir = "{}"
[metrics]
bind = "127.0.0.1:{}"
[nav]
system = "riss-gnss"
{outputs}
"#,
        vehicle.display(),
        can_log.display(),
        nmea_log.display(),
        dir.join("canav-out.candump.log").display(),
        root().join("dbc/canav.dbc").display(),
        dir.join("state").display(),
        free_port(),
    );
    let path = dir.join("canav.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The offline replay of the same logs (the independent expectation).
/// With the system `log_config` pins, riss-gnss. These tests compare the service with the
/// offline replay to 1 mm, which holds for a system whose every update is applied at its own
/// epoch; the radar methods take the filter's azimuth, GNSS status and latest GNSS speed as
/// they are at each radar cycle, which live depends on when the serial line delivered the
/// latest fix (measured: 3.7 mm apart with the reference vehicle's default system).
pub fn replay(vehicle: &Path, can_log: &Path, nmea_log: &Path) -> Vec<Solution> {
    let profile = VehicleProfile::from_file(vehicle).unwrap();
    let nav = NavConfig {
        system: canav::nav::SystemKind::RissGnss,
        ..NavConfig::default()
    };
    let input = ReplayInput {
        profile,
        can_logs: vec![can_log.to_path_buf()],
        nmea: Some(nmea_log.to_path_buf()),
        nmea_date: None,
        outages: Vec::new(),
        nav,
        initial_state: None,
    };
    run_replay(&input, &mut (), |_, _| {}).unwrap().solutions
}

// ---------------------------------------------------------------------------------------------

fn sample(name: &str) -> PathBuf {
    root().join("data/sample").join(name)
}

fn reference_vehicle() -> PathBuf {
    root().join("config/vehicles/reference.toml")
}

/// The sample NMEA log without its sentences in [t0 + from_s, t0 + to_s) (a GNSS outage).
fn nmea_with_outage(dir: &Path, from_s: f64, to_s: f64) -> (PathBuf, f64, f64) {
    let text = std::fs::read_to_string(sample("gnss.nmea")).unwrap();
    let sod = |l: &str| -> Option<f64> {
        let f = l.split(',').nth(1)?;
        if f.len() < 6 {
            return None;
        }
        let h: f64 = f[0..2].parse().ok()?;
        let m: f64 = f[2..4].parse().ok()?;
        let s: f64 = f[4..].parse().ok()?;
        Some(h * 3600.0 + m * 60.0 + s)
    };
    let t0 = text.lines().find_map(sod).unwrap();
    let mut out = String::new();
    let mut current = t0;
    for l in text.lines() {
        // VTG has no time: it belongs to the epoch of the sentences before it.
        if !l.contains("VTG") {
            if let Some(t) = sod(l) {
                current = t;
            }
        }
        let rel = current - t0;
        if rel >= from_s && rel < to_s {
            continue;
        }
        out.push_str(l);
        out.push('\n');
    }
    let p = dir.join("gnss-outage.nmea");
    std::fs::write(&p, out).unwrap();
    // The sample starts at 2017-08-21 21:00:00 UTC.
    let t0_unix = 1503349200.0 + (t0 - 21.0 * 3600.0);
    (p, t0_unix + from_s, t0_unix + to_s)
}

#[test]
fn gpspipe_gets_tpvs_that_match_the_solution_requires_tools() {
    let Some(t) = tools(
        "gpspipe_gets_tpvs_that_match_the_solution_requires_tools",
        &["gpspipe"],
    ) else {
        return;
    };
    let dir = tmpdir("gpsd-proto");
    let gpsd_port = free_port();
    let cfg = log_config(
        &reference_vehicle(),
        &sample("can.candump.log"),
        &sample("gnss.nmea"),
        8.0,
        &dir,
        &format!("[gpsd]\nbind = \"127.0.0.1:{gpsd_port}\"\nrate_hz = 2\n"),
    );
    let expected = replay(
        &reference_vehicle(),
        &sample("can.candump.log"),
        &sample("gnss.nmea"),
    );
    let mut canav = canav_run(&cfg, &dir);
    assert!(
        wait_port(gpsd_port, Duration::from_secs(20)),
        "canav did not open its gpsd port: {}",
        canav.stderr()
    );
    // A raw client first: VERSION on connect, then ?WATCH / ?DEVICES / ?POLL replies.
    let mut raw = TcpStream::connect(("127.0.0.1", gpsd_port)).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut rd = BufReader::new(raw.try_clone().unwrap());
    let mut line = String::new();
    rd.read_line(&mut line).unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["class"], "VERSION");
    assert_eq!(v["proto_major"], 3);

    let pipe = gpspipe(&t[0], gpsd_port, &dir, "gpspipe");
    // Until 25 s of drive after the filter initialized (the sample starts standing still).
    let t_init = expected
        .iter()
        .find(|s| s.mode != canav::nav::NavMode::Init)
        .map(|s| s.t)
        .unwrap();
    let got = pipe.wait_for(Duration::from_secs(60), |l| {
        tpvs(l).last().is_some_and(|p| p.t >= t_init + 25.0)
    });

    raw.write_all(b"?DEVICES;?POLL;?NOSUCH;\n").unwrap();
    let mut replies = Vec::new();
    for _ in 0..3 {
        line.clear();
        rd.read_line(&mut line).unwrap();
        replies.push(serde_json::from_str::<serde_json::Value>(&line).unwrap());
    }
    assert_eq!(replies[0]["class"], "DEVICES");
    assert_eq!(replies[0]["devices"][0]["path"], "canav");
    assert_eq!(replies[1]["class"], "POLL");
    assert_eq!(replies[1]["active"], 1, "{}", replies[1]);
    assert_eq!(replies[1]["tpv"][0]["class"], "TPV");
    assert_eq!(replies[2]["class"], "ERROR");

    assert!(canav.alive(), "canav died: {}", canav.stderr());
    let tpv = tpvs(&pipe.lines());
    let pipe_err = pipe.stderr();
    drop(pipe);
    let st = canav.stop(Duration::from_secs(10));
    assert!(st.is_some_and(|s| s.success()), "canav exit {st:?}");
    assert!(got, "gpspipe got too few TPVs ({}): {pipe_err}", tpv.len());
    let mut max_d: f64 = 0.0;
    let mut initialized = 0;
    for p in &tpv {
        // 2 Hz on the solution time base: every TPV on a half second.
        assert!(((p.t * 2.0) - (p.t * 2.0).round()).abs() < 1e-6, "{}", p.t);
        let s = at(&expected, p.t).unwrap_or_else(|| panic!("no replay solution at {}", p.t));
        let d = dist_m(s.lat_deg, s.lon_deg, p.lat, p.lon);
        max_d = max_d.max(d);
        initialized += usize::from(s.mode != canav::nav::NavMode::Init);
        assert_eq!(p.mode, 3);
        assert!(p.epx.is_some_and(|e| e > 0.0 && e < 50.0), "{p:?}");
        assert!(
            (p.alt_hae.unwrap() - s.height_m).abs() < 0.05,
            "{p:?} vs {s:?}"
        );
        let sp = s.vel_e_mps.hypot(s.vel_n_mps);
        assert!((p.speed.unwrap() - sp).abs() < 0.05, "{p:?} vs {s:?}");
    }
    eprintln!(
        "gpspipe: {} TPVs ({initialized} from the initialized filter), max distance to the offline replay's solution {max_d:.5} m",
        tpv.len()
    );
    // 2 Hz over the 25 s after initialization.
    assert!(initialized >= 48, "{initialized}");
    // The same solutions: TPV prints 1e-9 degrees (0.1 mm).
    assert!(max_d < 0.001, "max {max_d} m");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn real_gpsd_on_the_nmea_output_reports_the_same_fixes_and_dr_requires_tools() {
    let Some(t) = tools(
        "real_gpsd_on_the_nmea_output_reports_the_same_fixes_and_dr_requires_tools",
        &["gpsd", "gpspipe"],
    ) else {
        return;
    };
    let dir = tmpdir("nmea-gpsd");
    let (nmea, out_start, out_end) = nmea_with_outage(&dir, 30.0, 50.0);
    let nmea_port = free_port();
    let gpsd_port = free_port();
    let cfg = log_config(
        &reference_vehicle(),
        &sample("can.candump.log"),
        &nmea,
        6.0,
        &dir,
        &format!("[nmea_out]\nbind = \"127.0.0.1:{nmea_port}\"\nrate_hz = 1\n"),
    );
    let expected = replay(&reference_vehicle(), &sample("can.candump.log"), &nmea);
    let mut canav = canav_run(&cfg, &dir);
    assert!(
        wait_port(nmea_port, Duration::from_secs(20)),
        "canav did not open its NMEA port: {}",
        canav.stderr()
    );
    let gpsd = real_gpsd(&t[0], nmea_port, gpsd_port, &dir);
    assert!(
        wait_port(gpsd_port, Duration::from_secs(10)),
        "gpsd did not start: {}",
        gpsd.stderr()
    );
    let pipe = gpspipe(&t[1], gpsd_port, &dir, "gpspipe");
    let enough = |l: &[String]| tpvs(l).iter().any(|p| p.t > out_end + 8.0);
    let got = pipe.wait_for(Duration::from_secs(60), enough);
    assert!(canav.alive(), "canav died: {}", canav.stderr());
    let tpv = tpvs(&pipe.lines());
    drop(pipe);
    drop(gpsd);
    canav.stop(Duration::from_secs(10));
    assert!(got, "gpsd reported too little: {tpv:?}");

    let (mut n, mut n_dr, mut max_d) = (0, 0, 0.0f64);
    let mut n_stale_track = 0;
    for p in &tpv {
        assert!(p.device.starts_with("tcp://"), "{p:?}");
        let Some(s) = at(&expected, p.t) else {
            panic!("gpsd reported {} where canav has no solution", p.t)
        };
        n += 1;
        // Same fix: NMEA carries 1e-6 arc-minutes (2 mm) and millimetres of height.
        let d = dist_m(s.lat_deg, s.lon_deg, p.lat, p.lon);
        max_d = max_d.max(d);
        if let Some(h) = p.alt_hae {
            assert!((h - s.height_m).abs() < 0.01, "{p:?} vs {s:?}");
        }
        let speed = s.vel_e_mps.hypot(s.vel_n_mps);
        if let Some(sp) = p.speed {
            assert!((sp - speed).abs() < 0.01, "{p:?}");
        }
        if let (Some(tr), true) = (p.track, speed > 1.0) {
            let off = |s: &Solution| {
                let c = s.vel_e_mps.atan2(s.vel_n_mps).to_degrees();
                let d = (tr - c).rem_euclid(360.0);
                d.min(360.0 - d)
            };
            // gpsd groups sentences into a cycle by arrival time: when a loaded machine
            // delays the RMC behind the next GGA, one report carries the previous epoch's
            // course (1 Hz output). That is gpsd's cycle boundary, not canav's value, so it
            // may match the epoch before, and only rarely.
            if off(s) >= 0.01 {
                let prev = at(&expected, p.t - 1.0).map(off);
                assert!(prev.is_some_and(|d| d < 0.01), "{p:?} vs {s:?}");
                n_stale_track += 1;
            }
        }
        let dr = s.mode == canav::nav::NavMode::DeadReckoning;
        // gpsd's own DR status (gps.h STATUS_DR = 5) from GGA quality 6 / RMC mode E.
        assert_eq!(p.status == Some(5), dr, "{p:?} vs {:?}", s.mode);
        if dr {
            n_dr += 1;
            assert!(
                p.t >= out_start && p.t < out_end + 3.0,
                "DR outside the outage: {p:?}"
            );
        }
    }
    eprintln!(
        "real gpsd: {n} TPVs ({n_dr} dead reckoning, {n_stale_track} with the previous epoch's track), max distance to canav's solution {max_d:.4} m"
    );
    assert!(n >= 20, "{n}");
    assert!(
        n_stale_track * 10 <= n,
        "{n_stale_track} of {n} tracks stale"
    );
    assert!(n_dr >= 10, "{n_dr} DR epochs in a 20 s outage");
    // NMEA carries 1e-6 arc-minutes: under 2 mm of latitude.
    assert!(max_d < 0.005, "max {max_d} m");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A mosquitto broker on a loopback port with its own config and persistence directory.
pub fn mosquitto(bin: &Path, port: u16, dir: &Path, name: &str) -> Proc {
    // Started as root, mosquitto drops to the `mosquitto` user: it must be able to write its
    // persistence file here.
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o777)).unwrap();
    let conf = dir.join("mosquitto.conf");
    std::fs::write(
        &conf,
        format!(
            "listener {port} 127.0.0.1\nallow_anonymous true\npersistence true\npersistence_location {}/\nlog_dest stderr\n",
            dir.display()
        ),
    )
    .unwrap();
    Proc::spawn(name, Command::new(bin).arg("-c").arg(&conf), dir)
}

/// `mosquitto_sub` on `canav/#` with a persistent session, printing `topic payload`.
pub fn mosquitto_sub(bin: &Path, port: u16, dir: &Path) -> Proc {
    Proc::spawn(
        "mosquitto_sub",
        Command::new(bin).args([
            "-h",
            "127.0.0.1",
            "-p",
            &port.to_string(),
            "-t",
            "canav/#",
            "-q",
            "1",
            "-v",
            "-c",
            "-i",
            &format!("canav-test-{}", std::process::id()),
        ]),
        dir,
    )
}

/// The JSON solutions a subscriber received (payloads on `.../solution`).
pub fn mqtt_solutions(lines: &[String]) -> Vec<serde_json::Value> {
    lines
        .iter()
        .filter_map(|l| l.split_once(' '))
        .filter(|(topic, _)| topic.ends_with("/solution"))
        .filter_map(|(_, p)| serde_json::from_str(p).ok())
        .collect()
}

#[test]
fn mosquitto_sub_receives_solutions_across_a_broker_restart_requires_tools() {
    let Some(t) = tools(
        "mosquitto_sub_receives_solutions_across_a_broker_restart_requires_tools",
        &["mosquitto", "mosquitto_sub"],
    ) else {
        return;
    };
    let dir = tmpdir("mqtt");
    let port = free_port();
    let broker = mosquitto(&t[0], port, &dir, "mosquitto");
    assert!(
        wait_port(port, Duration::from_secs(10)),
        "mosquitto did not start: {}",
        broker.stderr()
    );
    let sub = mosquitto_sub(&t[1], port, &dir);
    std::thread::sleep(Duration::from_millis(500));
    let cfg = log_config(
        &reference_vehicle(),
        &sample("can.candump.log"),
        &sample("gnss.nmea"),
        4.0,
        &dir,
        &format!(
            "[mqtt]\nurl = \"mqtt://127.0.0.1:{port}\"\nrate_hz = 5\nqos = 1\nhealth_topic = \"canav/{{vehicle}}/health\"\nhealth_interval_s = 1\nreconnect_min_s = 0.2\nreconnect_max_s = 1.0\n"
        ),
    );
    let expected = replay(
        &reference_vehicle(),
        &sample("can.candump.log"),
        &sample("gnss.nmea"),
    );
    let mut canav = canav_run(&cfg, &dir);
    assert!(
        sub.wait_for(Duration::from_secs(30), |l| mqtt_solutions(l).len() >= 15),
        "no solutions before the restart; canav: {}\nbroker: {}",
        canav.stderr(),
        broker.stderr()
    );
    // Broker restart: SIGTERM (it saves sessions and queued messages), 2 s away, same port.
    let mut broker = broker;
    broker.stop(Duration::from_secs(5));
    let before = mqtt_solutions(&sub.lines()).len();
    std::thread::sleep(Duration::from_secs(2));
    let broker2 = mosquitto(&t[0], port, &dir, "mosquitto2");
    assert!(
        wait_port(port, Duration::from_secs(10)),
        "{}",
        broker2.stderr()
    );
    let restarted_at = Instant::now();
    assert!(
        sub.wait_for(Duration::from_secs(30), |l| mqtt_solutions(l).len()
            >= before + 25),
        "no solutions after the restart; canav: {}",
        canav.stderr()
    );
    let recovery_s = restarted_at.elapsed().as_secs_f64();
    assert!(canav.alive(), "canav died: {}", canav.stderr());
    // Last will: killed without a clean disconnect, the broker announces canav offline.
    canav.signal(libc::SIGKILL);
    let offline = sub.wait_for(Duration::from_secs(40), |l| {
        l.iter().any(|x| x.ends_with("/online {\"online\":false}"))
    });
    let lines = sub.lines();
    drop(sub);
    drop(broker2);

    let sols = mqtt_solutions(&lines);
    let seqs: std::collections::BTreeSet<u64> =
        sols.iter().filter_map(|j| j["seq"].as_u64()).collect();
    let (first, last) = (*seqs.first().unwrap(), *seqs.last().unwrap());
    let lost = (last - first + 1) as usize - seqs.len();
    let gaps: Vec<(u64, u64)> = seqs
        .iter()
        .zip(seqs.iter().skip(1))
        .filter(|(a, b)| **b > **a + 1)
        .map(|(a, b)| (a + 1, b - 1))
        .collect();
    eprintln!("mqtt: missing seq ranges {gaps:?}");
    let dups = sols.len() - seqs.len();
    eprintln!(
        "mqtt: {} solutions received (seq {first}..={last}), {lost} lost, {dups} duplicates, {} before the restart, recovered {recovery_s:.1} s after the broker returned",
        sols.len(),
        before
    );
    assert!(before >= 15 && sols.len() >= before + 25);
    // QoS 1, canav's buffer while the broker is away, a persistent subscriber session: nothing lost.
    assert_eq!(lost, 0, "solutions lost across the restart: {gaps:?}");
    let mut max_d: f64 = 0.0;
    for j in &sols {
        let tt = j["t"].as_f64().unwrap();
        assert!(
            ((tt * 5.0) - (tt * 5.0).round()).abs() < 1e-6,
            "5 Hz slots: {tt}"
        );
        let s = at(&expected, tt).unwrap_or_else(|| panic!("no replay solution at {tt}"));
        max_d = max_d.max(dist_m(
            s.lat_deg,
            s.lon_deg,
            j["lat_deg"].as_f64().unwrap(),
            j["lon_deg"].as_f64().unwrap(),
        ));
        assert!(j["mode"].is_string() && j["time"].is_string(), "{j}");
    }
    eprintln!("mqtt: max distance to the offline replay's solution {max_d:.4} m");
    assert!(max_d < 0.05, "{max_d}");
    assert!(
        lines
            .iter()
            .any(|l| l.contains("/health ") && l.contains("\"online\":true")),
        "no health message"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.ends_with("/online {\"online\":true}")),
        "no online flag"
    );
    assert!(offline, "no last will after SIGKILL");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_on_logs_writes_the_can_output_and_rejects_mixed_inputs() {
    let dir = tmpdir("run-logs");
    let cfg = log_config(
        &reference_vehicle(),
        &sample("can.candump.log"),
        &sample("gnss.nmea"),
        20.0,
        &dir,
        "",
    );
    let mut canav = canav_run(&cfg, &dir);
    let out = dir.join("canav-out.candump.log");
    let end = Instant::now() + Duration::from_secs(30);
    let mut n = 0;
    while Instant::now() < end {
        n = std::fs::read_to_string(&out)
            .map(|s| s.lines().filter(|l| l.contains(" can9 4A0#")).count())
            .unwrap_or(0);
        if n >= 20 {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let st = canav.stop(Duration::from_secs(10));
    assert!(
        st.is_some_and(|s| s.success()),
        "{st:?}: {}",
        canav.stderr()
    );
    assert!(n >= 20, "{n} CANAV_Position frames: {}", canav.stderr());
    // Frames carry the drive's own time (2017), not the wall clock.
    let text = std::fs::read_to_string(&out).unwrap();
    let first: f64 = text.lines().next().unwrap()[1..18].parse().unwrap();
    assert!((1503349200.0..1503349500.0).contains(&first), "{first}");

    let bad = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[gnss]\nlog", "[gnss]\ndevice = \"/dev/null\"\n#log");
    std::fs::write(dir.join("mixed.toml"), bad).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["run", "--check", "--config"])
        .arg(dir.join("mixed.toml"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("cannot be mixed"), "{err}");
    // The error is printed once, not again under "Caused by".
    assert_eq!(err.matches("cannot be mixed").count(), 1, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mqtt_over_tls_verifies_the_brokers_ca_requires_tools() {
    let test = "mqtt_over_tls_verifies_the_brokers_ca_requires_tools";
    let Some(t) = tools(test, &["mosquitto", "mosquitto_sub", "openssl"]) else {
        return;
    };
    let dir = tmpdir("mqtt-tls");
    let ssl = |args: &[&str]| {
        let o = Command::new(&t[2])
            .args(args)
            .current_dir(&dir)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    // A throwaway CA and a server certificate for 127.0.0.1 (IP SAN, what the client checks).
    ssl(&[
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=canav test CA",
    ]);
    ssl(&[
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "server.key",
        "-out",
        "server.csr",
        "-subj",
        "/CN=127.0.0.1",
    ]);
    std::fs::write(dir.join("san.cnf"), "subjectAltName=IP:127.0.0.1\n").unwrap();
    ssl(&[
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "server.pem",
        "-days",
        "2",
        "-extfile",
        "san.cnf",
    ]);
    ssl(&[
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "other.key",
        "-out",
        "other-ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=some other CA",
    ]);
    use std::os::unix::fs::PermissionsExt;
    for f in ["ca.pem", "server.pem", "server.key"] {
        std::fs::set_permissions(dir.join(f), std::fs::Permissions::from_mode(0o644)).unwrap();
    }
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
    let port = free_port();
    let conf = dir.join("mosquitto-tls.conf");
    std::fs::write(
        &conf,
        format!(
            "listener {port} 127.0.0.1\nallow_anonymous true\ncafile {d}/ca.pem\ncertfile {d}/server.pem\nkeyfile {d}/server.key\nlog_dest stderr\n",
            d = dir.display()
        ),
    )
    .unwrap();
    let broker = Proc::spawn("mosquitto", Command::new(&t[0]).arg("-c").arg(&conf), &dir);
    assert!(
        wait_port(port, Duration::from_secs(10)),
        "{}",
        broker.stderr()
    );
    let cafile = dir.join("ca.pem");
    let sub = Proc::spawn(
        "mosquitto_sub",
        Command::new(&t[1])
            .args([
                "-h",
                "127.0.0.1",
                "-p",
                &port.to_string(),
                "-t",
                "canav/#",
                "-v",
                "--cafile",
            ])
            .arg(&cafile),
        &dir,
    );
    std::thread::sleep(Duration::from_millis(500));
    let run = |ca: &str, sub_dir: &str| {
        let d = dir.join(sub_dir);
        std::fs::create_dir_all(&d).unwrap();
        let cfg = log_config(
            &reference_vehicle(),
            &sample("can.candump.log"),
            &sample("gnss.nmea"),
            8.0,
            &d,
            &format!(
                "[mqtt]\nurl = \"mqtts://127.0.0.1:{port}\"\nca_file = \"{}\"\nrate_hz = 2\nclient_id = \"canav-{sub_dir}\"\ntopic = \"canav/{sub_dir}/solution\"\n",
                dir.join(ca).display()
            ),
        );
        canav_run(&cfg, &d)
    };
    // Signed by another CA: the broker's certificate must be refused (nothing published).
    let mut wrong = run("other-ca.pem", "wrong");
    let mut right = run("ca.pem", "right");
    let t_start = Instant::now();
    let got = sub.wait_for(Duration::from_secs(30), |l| {
        l.iter()
            .filter(|x| x.starts_with("canav/right/solution "))
            .count()
            >= 10
    });
    eprintln!(
        "mqtt tls: 10 solutions after {:.1} s",
        t_start.elapsed().as_secs_f64()
    );
    std::thread::sleep(Duration::from_secs(1));
    let lines = sub.lines();
    right.stop(Duration::from_secs(10));
    wrong.stop(Duration::from_secs(10));
    assert!(
        got,
        "no solutions over TLS: {}\n{}",
        right.stderr(),
        broker.stderr()
    );
    assert!(
        !lines.iter().any(|l| l.starts_with("canav/wrong/")),
        "a client that does not trust the broker's CA published anyway"
    );
    assert!(
        wrong.stderr().contains("MQTT broker unreachable"),
        "{}",
        wrong.stderr()
    );
    let sols = mqtt_solutions(&lines);
    assert!(sols.iter().all(|j| j["lat_deg"]
        .as_f64()
        .is_some_and(|v| (44.0..44.5).contains(&v))));
    drop(sub);
    drop(broker);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nmea_pty_is_a_serial_device_a_real_gpsd_reads_requires_tools() {
    let Some(t) = tools(
        "nmea_pty_is_a_serial_device_a_real_gpsd_reads_requires_tools",
        &["gpsd", "gpspipe"],
    ) else {
        return;
    };
    let dir = tmpdir("nmea-pty");
    let pty = dir.join("gnss0");
    let gpsd_port = free_port();
    let cfg = log_config(
        &reference_vehicle(),
        &sample("can.candump.log"),
        &sample("gnss.nmea"),
        8.0,
        &dir,
        &format!("[nmea_out]\npty = \"{}\"\nrate_hz = 1\n", pty.display()),
    );
    let expected = replay(
        &reference_vehicle(),
        &sample("can.candump.log"),
        &sample("gnss.nmea"),
    );
    let mut canav = canav_run(&cfg, &dir);
    let end = Instant::now() + Duration::from_secs(20);
    while !pty.exists() && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(50));
    }
    let target = std::fs::read_link(&pty).unwrap_or_else(|e| panic!("{e}: {}", canav.stderr()));
    assert!(target.starts_with("/dev/pts/"), "{}", target.display());
    let gpsd = real_gpsd_on(&t[0], &pty.display().to_string(), gpsd_port, &dir);
    assert!(
        wait_port(gpsd_port, Duration::from_secs(10)),
        "{}",
        gpsd.stderr()
    );
    let pipe = gpspipe(&t[1], gpsd_port, &dir, "gpspipe");
    let got = pipe.wait_for(Duration::from_secs(40), |l| tpvs(l).len() >= 10);
    let tpv = tpvs(&pipe.lines());
    drop(pipe);
    drop(gpsd);
    assert!(canav.alive(), "{}", canav.stderr());
    canav.stop(Duration::from_secs(10));
    assert!(
        got,
        "gpsd read {} TPVs from the pty: {}",
        tpv.len(),
        canav.stderr()
    );
    let mut max_d: f64 = 0.0;
    for p in &tpv {
        let s = at(&expected, p.t).unwrap_or_else(|| panic!("no solution at {}", p.t));
        max_d = max_d.max(dist_m(s.lat_deg, s.lon_deg, p.lat, p.lon));
    }
    eprintln!(
        "pty: gpsd reported {} TPVs, max distance {max_d:.4} m",
        tpv.len()
    );
    assert!(max_d < 0.005, "{max_d}");
    // The link goes with the process.
    assert!(std::fs::symlink_metadata(&pty).is_err(), "stale pty link");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cgps_shows_canavs_fix_requires_tools() {
    use std::io::Read;
    use std::os::fd::AsRawFd;
    use std::os::unix::process::CommandExt;

    let Some(t) = tools("cgps_shows_canavs_fix_requires_tools", &["cgps"]) else {
        return;
    };
    let dir = tmpdir("cgps");
    let gpsd_port = free_port();
    let cfg = log_config(
        &reference_vehicle(),
        &sample("can.candump.log"),
        &sample("gnss.nmea"),
        8.0,
        &dir,
        &format!("[gpsd]\nbind = \"127.0.0.1:{gpsd_port}\"\nrate_hz = 1\n"),
    );
    let expected = replay(
        &reference_vehicle(),
        &sample("can.candump.log"),
        &sample("gnss.nmea"),
    );
    let mut canav = canav_run(&cfg, &dir);
    assert!(
        wait_port(gpsd_port, Duration::from_secs(20)),
        "{}",
        canav.stderr()
    );
    // cgps is a curses program: it gets a terminal of its own, an 80x24 pty whose master this
    // test reads. (It used to run under `script`, which takes its window size and behaviour on
    // stdin EOF from the caller's terminal; under CI, with no terminal at all, `script` printed
    // nothing.)
    let pty = crate::support::Pty::open().expect("openpty");
    let ws = libc::winsize {
        ws_row: 24,
        ws_col: 80,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: TIOCSWINSZ reads one winsize from the pointer; the fd is the open pty master.
    unsafe {
        libc::ioctl(pty.master.as_raw_fd(), libc::TIOCSWINSZ, &ws);
        let fl = libc::fcntl(pty.master.as_raw_fd(), libc::F_GETFL);
        libc::fcntl(pty.master.as_raw_fd(), libc::F_SETFL, fl | libc::O_NONBLOCK);
    }
    let term = || {
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&pty.slave_path)
            .expect("open pty slave")
    };
    let mut cmd = Command::new(&t[0]);
    cmd.args(["-s", &format!("127.0.0.1:{gpsd_port}")])
        .env("TERM", "xterm")
        .env("LINES", "24")
        .env("COLUMNS", "80")
        .stdin(term())
        .stdout(term())
        .stderr(term());
    // SAFETY: setsid and ioctl are async-signal-safe; the child makes the pty on its stdin its
    // controlling terminal, as a login shell would.
    unsafe {
        cmd.pre_exec(|| {
            libc::setsid();
            libc::ioctl(0, libc::TIOCSCTTY, 0);
            Ok(())
        });
    }
    let mut cgps = cmd.spawn().expect("spawn cgps");
    let mut master = &pty.master;
    let mut raw = Vec::new();
    let shown_in = |screen: &str| {
        // The latitudes cgps printed (8 decimals, hemisphere) that are canav's solutions.
        expected
            .iter()
            .filter(|s| screen.contains(&format!("{:.8} N", s.lat_deg)))
            .count()
    };
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut buf = [0u8; 4096];
    loop {
        match master.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => raw.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(50))
            }
            // EIO: every slave fd is closed (cgps died).
            Err(_) => break,
        }
        let screen = String::from_utf8_lossy(&raw);
        if (shown_in(&screen) >= 3 && screen.contains("3D")) || Instant::now() > deadline {
            break;
        }
        if let Ok(Some(_)) = cgps.try_wait() {
            break;
        }
    }
    let status = cgps.try_wait().ok().flatten();
    let _ = cgps.kill();
    let _ = cgps.wait();
    canav.stop(Duration::from_secs(10));
    let screen = String::from_utf8_lossy(&raw);
    let shown = shown_in(&screen);
    eprintln!("cgps showed {shown} of canav's latitudes");
    assert!(
        shown >= 3,
        "cgps (exit {status:?}) screen ({} bytes): {screen}",
        raw.len()
    );
    assert!(
        screen.contains("3D"),
        "no 3D fix on the cgps screen: {screen}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
