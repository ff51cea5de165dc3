//! `canav run` on real SocketCAN (vcan0 in, vcan1 out), end to end. One test binary, so one VM
//! boot runs all of it (`tests/vm/run-vcan-tests.sh`).
//!
//! The tests that need vcan0/vcan1 are `#[ignore]`d, so a plain `cargo test` on a host without
//! CAN lists them as `ignored` (with the reason) instead of reporting a pass it did not earn;
//! `tests/vm/run-vcan-tests.sh` runs them inside the VM with `--include-ignored`. Run by hand
//! where vcan is missing they print `SKIPPED <test>: <reason>` (a failure under `CI=true`),
//! and inside the VM (`VCAN_VM_GUEST=1`) a missing vcan is always a failure.
//!
//! The test drive: the sample drive in `data/sample/` (candump + NMEA + its vehicle profile),
//! cut to its first `CANAV_VCAN_SECONDS` (default 60) seconds of CAN traffic on the profile's
//! first bus. It runs in three phases against one live service:
//! 1. canplayer replays the log on vcan0 in real time while a pty feeds the NMEA epochs at the
//!    matching wall-clock times; canav's output on vcan1 is captured with `candump -L` and its
//!    CANAV_Position frames must decode (through dbc/canav.dbc) to the positions
//!    `canav replay --can-out` writes for the same log, within a small tolerance; /metrics must
//!    count exactly the frames canplayer sent and canav transmitted.
//! 2. Fault: vcan0 is deleted and recreated while frames flow; the service reopens it, counts
//!    the reopen, and keeps publishing afterwards.
//! 3. Restart: SIGTERM (exit 0, state saved), start again: the state is restored (metric and
//!    the HealthStateRestored bit on the bus).

#[allow(dead_code)]
#[path = "it/common.rs"]
mod common;
#[path = "vm/drive.rs"]
mod drive;
#[path = "vm/load.rs"]
mod load;
#[path = "vm/support.rs"]
mod support;

use std::fs;
use std::io::{BufRead, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

use canav::bus::candump::read_candump_file;
use canav::bus::CanFrame;
use canav::dbc::Dbc;
use support::{http_get, sample, Pty};

const METRICS: &str = "127.0.0.1:19898";

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Some(()) when vcan0/vcan1 exist; None (after [`common::skip_or_fail`]) when the test must skip.
fn vcan_or_skip() -> Option<()> {
    let guest = std::env::var("VCAN_VM_GUEST").as_deref() == Ok("1");
    for i in ["vcan0", "vcan1"] {
        if !Path::new("/sys/class/net").join(i).exists() {
            if guest {
                // In the VM a missing interface is a failure; try to create it first.
                let ok = sh(&format!(
                    "ip link add dev {i} type vcan && ip link set up {i}"
                ));
                assert!(
                    ok,
                    "VCAN_VM_GUEST=1 but {i} is missing and cannot be created"
                );
            } else {
                common::skip_or_fail(&format!(
                    "no {i} on this machine (its kernel may have no CAN); run tests/vm/run-vcan-tests.sh"
                ));
                return None;
            }
        }
    }
    Some(())
}

fn sh(cmd: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(cmd)
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

fn canav_bin() -> PathBuf {
    std::env::var_os("CANAV_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_canav")))
}

/// The test drive: (candump log, NMEA log, vehicle profile, profile bus name played on vcan0).
struct Drive {
    can_log: PathBuf,
    nmea_log: PathBuf,
    vehicle: PathBuf,
    bus: String,
}

/// The sample drive when present, else a generated one written into `tmp`.
fn find_drive(tmp: &Path, seconds: f64) -> Drive {
    let dir = crate_dir().join("data/sample");
    let have_sample = dir.join("can.candump.log").exists() && dir.join("gnss.nmea").exists();
    if std::env::var_os("CANAV_VCAN_CAN_LOG").is_none() && !have_sample {
        let (can_log, nmea_log) = drive::write_drive(tmp, seconds + 5.0);
        eprintln!(
            "vcan test: no data/sample; using a generated {:.0} s drive",
            seconds + 5.0
        );
        return Drive {
            can_log,
            nmea_log,
            vehicle: crate_dir().join("config/vehicles/reference.toml"),
            bus: "can0".into(),
        };
    }
    let pick = |exts: &[&str]| -> Option<PathBuf> {
        let mut v: Vec<PathBuf> = fs::read_dir(&dir)
            .ok()?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| exts.iter().any(|x| n.ends_with(x)))
            })
            .collect();
        v.sort();
        v.into_iter().next()
    };
    let can_log = std::env::var_os("CANAV_VCAN_CAN_LOG")
        .map(PathBuf::from)
        .or_else(|| pick(&["candump.log", ".candump"]))
        .expect("no candump log in data/sample (or CANAV_VCAN_CAN_LOG)");
    let nmea_log = std::env::var_os("CANAV_VCAN_NMEA_LOG")
        .map(PathBuf::from)
        .or_else(|| pick(&[".nmea"]))
        .expect("no NMEA log in data/sample (or CANAV_VCAN_NMEA_LOG)");
    let vehicle = std::env::var_os("CANAV_VCAN_VEHICLE")
        .map(PathBuf::from)
        .unwrap_or_else(|| crate_dir().join("config/vehicles/reference.toml"));
    let bus = std::env::var("CANAV_VCAN_BUS").unwrap_or_else(|_| "can0".into());
    Drive {
        can_log,
        nmea_log,
        vehicle,
        bus,
    }
}

/// Writes the first `seconds` of `bus` traffic as a candump file; returns (frames, first t,
/// last t).
fn cut_log(d: &Drive, seconds: f64, out: &Path) -> (usize, f64, f64) {
    let (frames, _) = read_candump_file(&d.can_log).unwrap();
    let frames: Vec<&CanFrame> = frames.iter().filter(|f| *f.bus == *d.bus).collect();
    let t0 = frames.first().expect("no frames on the test bus").t;
    let mut w = std::io::BufWriter::new(fs::File::create(out).unwrap());
    let mut n = 0;
    let mut t_last = t0;
    for f in frames.iter().take_while(|f| f.t < t0 + seconds) {
        canav::bus::candump::write_frame(&mut w, f).unwrap();
        n += 1;
        t_last = f.t;
    }
    w.flush().unwrap();
    (n, t0, t_last)
}

/// NMEA epochs of the log: (UTC epoch seconds, lines), in order.
fn nmea_epochs(path: &Path) -> Vec<(f64, Vec<String>)> {
    let text = fs::read_to_string(path).unwrap();
    let mut parser = canav::gnss::NmeaParser::new(None);
    let mut epochs: Vec<(f64, Vec<String>)> = Vec::new();
    let mut pending: Vec<String> = Vec::new();
    for line in text.lines() {
        if let Some(fix) = parser.push_line(line) {
            // This line opened the next epoch; the lines before it were the closed one.
            epochs.push((fix.t_unix, std::mem::take(&mut pending)));
        }
        pending.push(line.to_string());
    }
    if let Some(fix) = parser.finish() {
        epochs.push((fix.t_unix, pending));
    }
    epochs
}

fn write_config(dir: &Path, d: &Drive, pty: &Path) -> PathBuf {
    let cfg = format!(
        r#"
vehicle = "{vehicle}"
[[can]]
iface = "vcan0"
bus = "{bus}"
[gnss]
device = "{pty}"
baud = 115200
epoch_gap_s = {gap}
[output]
iface = "vcan1"
dbc = "{dbc}"
[state]
dir = "{state}"
save_interval_s = 5
[metrics]
bind = "{METRICS}"
[faults]
reopen_min_s = 0.05
reopen_max_s = 0.5
[nav.gnss]
latency_s = 0.0
"#,
        vehicle = d.vehicle.display(),
        bus = d.bus,
        pty = pty.display(),
        dbc = crate_dir().join("dbc/canav.dbc").display(),
        state = dir.join("state").display(),
        gap = std::env::var("CANAV_VCAN_EPOCH_GAP").unwrap_or_else(|_| "0.02".into()),
    );
    let p = dir.join("canav.toml");
    fs::write(&p, cfg).unwrap();
    p
}

struct Service {
    child: Child,
    log: PathBuf,
}

impl Service {
    fn start(cfg: &Path, log: &Path) -> Service {
        Self::start_with(cfg, log, &[])
    }

    fn start_with(cfg: &Path, log: &Path, args: &[&str]) -> Service {
        let f = fs::File::create(log).unwrap();
        let child = Command::new(canav_bin())
            .args(["run", "--config"])
            .arg(cfg)
            .args(args)
            .env("RUST_LOG", "info")
            .stdout(f.try_clone().unwrap())
            .stderr(f)
            .spawn()
            .unwrap();
        let s = Service {
            child,
            log: log.to_owned(),
        };
        s.wait_metrics("metrics endpoint", |_| true);
        s
    }

    fn addr() -> SocketAddr {
        METRICS.parse().unwrap()
    }

    fn metrics(&self) -> Option<String> {
        match http_get(Self::addr(), "/metrics") {
            Ok((200, body)) => Some(body),
            _ => None,
        }
    }

    fn wait_metrics(&self, what: &str, ok: impl Fn(&str) -> bool) -> String {
        let t0 = Instant::now();
        loop {
            if let Some(m) = self.metrics() {
                if ok(&m) {
                    return m;
                }
            }
            if t0.elapsed() > Duration::from_secs(60) {
                panic!(
                    "timed out waiting for {what}; canav log:\n{}",
                    fs::read_to_string(&self.log).unwrap_or_default()
                );
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// SIGTERM, then the exit status.
    fn stop(mut self) -> std::process::ExitStatus {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                return st;
            }
            if t0.elapsed() > Duration::from_secs(20) {
                let _ = self.child.kill();
                panic!("canav did not exit within 20 s of SIGTERM");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

fn spawn_candump(args: &[&str], out: &Path) -> Child {
    // A 4 MiB socket buffer (root may exceed rmem_max): under software emulation candump is
    // descheduled for long stretches and must not drop what it is there to count.
    Command::new("candump")
        .args(["-r", "4194304"])
        .args(args)
        .stdout(fs::File::create(out).unwrap())
        .stderr(Stdio::null())
        .spawn()
        .expect("candump (can-utils) not found")
}

fn stop_child(mut c: Child) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(c.id() as i32, libc::SIGINT) };
    let _ = c.wait();
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// First capture line of `iface`: its timestamp (polls the file while candump writes it).
fn first_capture_time(path: &Path, iface: &str, timeout: Duration) -> Option<f64> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if let Ok(f) = fs::File::open(path) {
            for line in std::io::BufReader::new(f).lines().map_while(Result::ok) {
                let mut it = line.split_whitespace();
                let (Some(ts), Some(i)) = (it.next(), it.next()) else {
                    continue;
                };
                if i == iface {
                    return ts.trim_matches(|c| c == '(' || c == ')').parse().ok();
                }
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

/// (solution epoch, lat, lon, frame time) of every CANAV_Position frame in a candump log; the
/// epoch comes from the CANAV_Time frame that precedes it on the same bus. A capture started
/// while canav is sending may begin between a solution's CANAV_Time and its CANAV_Position:
/// a Position before the capture's first Time is skipped; any later one without its Time fails.
fn positions(dbc: &Dbc, log: &Path, bus: Option<&str>) -> Vec<(f64, f64, f64, f64)> {
    let (frames, _) = read_candump_file(log).unwrap();
    let msg = dbc.message_by_name("CANAV_Position").unwrap();
    let time = dbc.message_by_name("CANAV_Time").unwrap();
    let (ilat, ilon) = (
        msg.signal_index("Latitude").unwrap(),
        msg.signal_index("Longitude").unwrap(),
    );
    let itime = time.signal_index("SolutionTime").unwrap();
    let mut epoch: Option<f64> = None;
    let mut seen_time = false;
    let mut out = Vec::new();
    for f in frames.iter().filter(|f| bus.is_none_or(|b| &*f.bus == b)) {
        if f.id == time.id() {
            epoch = time.decode_signal(itime, f.data()).unwrap();
            seen_time = true;
        } else if f.id == msg.id() && !seen_time {
            continue;
        } else if f.id == msg.id() {
            let lat = msg.decode_signal(ilat, f.data()).unwrap().unwrap();
            let lon = msg.decode_signal(ilon, f.data()).unwrap().unwrap();
            out.push((
                epoch
                    .take()
                    .expect("CANAV_Position without a preceding CANAV_Time"),
                lat,
                lon,
                f.t,
            ));
        }
    }
    out
}

/// Solution epochs whose CANAV_Status reports mode `init` (the navigator is not initialized and
/// its position is the last raw fix, a step function not worth comparing at its edges).
fn init_epochs(dbc: &Dbc, log: &Path) -> Vec<f64> {
    let (frames, _) = read_candump_file(log).unwrap();
    let time = dbc.message_by_name("CANAV_Time").unwrap();
    let status = dbc.message_by_name("CANAV_Status").unwrap();
    let (itime, imode) = (
        time.signal_index("SolutionTime").unwrap(),
        status.signal_index("Mode").unwrap(),
    );
    let mut epoch = None;
    let mut out = Vec::new();
    for f in &frames {
        if f.id == time.id() {
            epoch = time.decode_signal(itime, f.data()).unwrap();
        } else if f.id == status.id() {
            if let (Some(t), Ok(Some(0.0))) = (epoch.take(), status.decode_signal(imode, f.data()))
            {
                out.push(t);
            }
        }
    }
    out
}

/// Horizontal distance in metres between two nearby geodetic points (local flat earth).
fn dist_m(lat1: f64, lon1: f64, lat2: f64, lon2: f64) -> f64 {
    let r = 6_371_000.0;
    let dn = (lat2 - lat1).to_radians() * r;
    let de = (lon2 - lon1).to_radians() * r * lat1.to_radians().cos();
    dn.hypot(de)
}

/// Frames the kernel dropped from its per-CPU receive backlogs (`/proc/net/softnet_stat`,
/// second column, hex): a frame lost there is lost for every reader of the interface.
fn softnet_drops() -> Option<u64> {
    let stat = fs::read_to_string("/proc/net/softnet_stat").ok()?;
    stat.lines()
        .map(|l| {
            let col = l.split_whitespace().nth(1)?;
            u64::from_str_radix(col, 16).ok()
        })
        .sum()
}

fn count_frames(log: &Path, iface: &str, id: Option<u32>) -> usize {
    let (frames, _) = read_candump_file(log).unwrap();
    frames
        .iter()
        .filter(|f| &*f.bus == iface && id.is_none_or(|i| f.id == i))
        .count()
}

#[test]
#[ignore = "needs vcan0/vcan1: run by tests/vm/run-vcan-tests.sh"]
fn live_gateway_on_vcan_requires_vcan() {
    if vcan_or_skip().is_none() {
        return;
    }
    // deploy/systemd/canav.service grants no capabilities: a raw CAN socket must work for an
    // unprivileged user without any (open + send as uid 65534, all capability sets empty).
    assert!(
        sh("setpriv --reuid=65534 --regid=65534 --clear-groups --inh-caps=-all --bounding-set=-all cansend vcan1 7FF#00"),
        "CAN_RAW needs a capability on this kernel: deploy/systemd/canav.service must grant CAP_NET_RAW"
    );
    // Artifacts (logs, captures, configs) stay in $VCAN_VM_SCRATCH when the VM script shares
    // one, so a failure can be inspected on the host.
    let tmp = tempfile::tempdir().unwrap();
    let keep = std::env::var_os("VCAN_VM_SCRATCH").map(|d| PathBuf::from(d).join("vcan-test"));
    if let Some(k) = &keep {
        let _ = fs::remove_dir_all(k);
        fs::create_dir_all(k).unwrap();
    }
    let dir = keep.as_deref().unwrap_or(tmp.path());
    let seconds: f64 = std::env::var("CANAV_VCAN_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    let drive = find_drive(dir, seconds);
    let cut = dir.join("input.log");
    let (n_frames, log_t0, log_t1) = cut_log(&drive, seconds, &cut);
    // Epochs inside the CAN window only: the replay does not feed fixes after the last frame
    // (nothing could propagate them), so neither does the live feed.
    let epochs: Vec<(f64, Vec<String>)> = nmea_epochs(&drive.nmea_log)
        .into_iter()
        .filter(|(t, _)| *t > log_t0 + 0.05 && *t < log_t1)
        .collect();
    assert!(
        epochs.len() as f64 >= seconds * 0.5,
        "too few GNSS epochs in the test window: {}",
        epochs.len()
    );
    let nmea_cut = dir.join("input.nmea");
    fs::write(
        &nmea_cut,
        epochs
            .iter()
            .flat_map(|(_, l)| l.iter().map(|x| format!("{x}\r\n")))
            .collect::<String>(),
    )
    .unwrap();
    let dbc = Dbc::from_file(&crate_dir().join("dbc/canav.dbc")).unwrap();

    // Reference: the same input through `canav replay --can-out`.
    let replay_out = dir.join("replay-out.log");
    let st = Command::new(canav_bin())
        .arg("replay")
        .arg("--can")
        .arg(&cut)
        .arg("--nmea")
        .arg(&nmea_cut)
        .arg("--vehicle")
        .arg(&drive.vehicle)
        .arg("--can-out")
        .arg(&replay_out)
        .arg("--out")
        .arg(dir.join("replay"))
        .status()
        .unwrap();
    assert!(st.success(), "canav replay failed");
    let reference = positions(&dbc, &replay_out, None);
    assert!(
        reference.len() as f64 > seconds * 5.0,
        "replay produced only {} positions",
        reference.len()
    );

    // ---- Phase 1: live run over the same input.
    let mut pty = Pty::open().unwrap();
    let cfg = write_config(dir, &drive, &pty.slave_path);
    // The capture starts first, so it holds every frame canav ever sends (status heartbeats
    // begin at start-up) and every replayed frame.
    let capture = dir.join("capture-1.log");
    let dump = spawn_candump(&["-L", "vcan0", "vcan1"], &capture);
    std::thread::sleep(Duration::from_millis(300)); // receiver first (see the recipe's pitfalls)
    let svc = Service::start(&cfg, &dir.join("canav-1.log"));
    svc.wait_metrics("vcan0 up and serial open", |m| {
        sample(m, &format!("canav_can_bus_up{{bus=\"{}\"}}", drive.bus)) == Some(1.0)
            && sample(m, "canav_gnss_serial_up") == Some(1.0)
    });
    let player = Command::new("canplayer")
        .arg("-I")
        .arg(&cut)
        .arg(format!("vcan0={}", drive.bus))
        .spawn()
        .expect("canplayer (can-utils) not found");
    // GNSS paced on the replay's own clock: offset = first replayed frame's kernel time − log t0.
    let first_rx = first_capture_time(&capture, "vcan0", Duration::from_secs(10))
        .expect("no frame seen on vcan0");
    let offset = first_rx - log_t0;
    for (t, lines) in &epochs {
        let due = t + offset;
        let wait = due - unix_now();
        if wait > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(wait));
        }
        // Stamped on the live clock (a receiver synchronized with the logger), so the
        // navigator uses the fixes' own epochs, as in the replay, not their receive time.
        for l in lines {
            pty.write_line(&support::restamp_nmea(l, t + offset))
                .unwrap();
        }
    }
    let st = player.wait_with_output().unwrap();
    assert!(st.status.success(), "canplayer failed");
    std::thread::sleep(Duration::from_millis(1500));
    let t_scrape = unix_now();
    let m = svc.metrics().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    // candump may still have replayed frames queued on its socket (under emulation on a loaded
    // host it lagged: 12039 of 15600 written at the SIGINT once); it is stopped once its file
    // holds all of them, or after 10 s. Not "once the file stops growing": canav's heartbeats
    // on vcan1 keep it growing, and a 30 s wait before phase 2 is a silence past
    // `time_jump_s`, after which the navigator starts over and waits for GNSS.
    let t_stop = Instant::now();
    while count_frames(&capture, "vcan0", None) < n_frames
        && t_stop.elapsed() < Duration::from_secs(10)
    {
        std::thread::sleep(Duration::from_millis(250));
    }
    stop_child(dump);

    let played = count_frames(&capture, "vcan0", None);
    assert_eq!(
        played,
        n_frames,
        "candump saw {played} of {n_frames} replayed frames; kernel backlog drops: {:?}",
        softnet_drops()
    );
    let rx = sample(
        &m,
        &format!("canav_can_frames_received_total{{bus=\"{}\"}}", drive.bus),
    )
    .unwrap();
    // canav asks the kernel for the ids its profile reads only (`[[can]] kernel_filter`, on by
    // default), so it receives exactly the replayed frames with those ids, every one of them.
    let profile = canav::vehicle::VehicleProfile::from_file(&drive.vehicle).unwrap();
    let routed = canav::vehicle::VehicleDecoder::new(&profile)
        .unwrap()
        .routed_ids(&drive.bus)
        .unwrap_or_default();
    let (sent, _) = read_candump_file(&cut).unwrap();
    let n_routed = sent
        .iter()
        .filter(|f| routed.contains(&(f.id, f.extended)))
        .count();
    assert!(
        n_routed > 0,
        "no replayed frame has an id the profile reads"
    );
    assert_eq!(
        rx as usize, n_routed,
        "canav counted {rx} frames, canplayer sent {n_routed} with ids the profile reads ({n_frames} in all)"
    );
    let filter_ids = sample(
        &m,
        &format!("canav_can_rx_filter_ids{{bus=\"{}\"}}", drive.bus),
    )
    .unwrap_or(0.0);
    assert_eq!(filter_ids as usize, routed.len(), "kernel filter size");
    // The default `rx_buffer_bytes` (1 MiB) as the kernel reports it: as root in the VM,
    // SO_RCVBUFFORCE is not capped at rmem_max (208 KiB by default).
    let rcvbuf = sample(
        &m,
        &format!("canav_can_rx_buffer_bytes{{bus=\"{}\"}}", drive.bus),
    );
    assert_eq!(rcvbuf, Some(1048576.0), "receive queue limit");
    // Every received frame reached the navigator's queue inside a batch (service::rx_batch,
    // one queue send per wake-up): the batch sizes add up to the frames received, and the
    // queue dropped none.
    let batched = sample(&m, "canav_can_rx_batch_frames_sum").unwrap_or(0.0);
    let batches = sample(&m, "canav_can_rx_batch_frames_count").unwrap_or(0.0);
    assert_eq!(batched, rx, "frames in batches vs frames received");
    assert!(
        batches >= 1.0 && batches <= rx,
        "{batches} batches for {rx} frames"
    );
    let queue_drops = sample(
        &m,
        &format!(
            "canav_channel_dropped_total{{channel=\"input\",source=\"{}\"}}",
            drive.bus
        ),
    )
    .unwrap_or(0.0);
    assert_eq!(queue_drops, 0.0, "frames dropped at the navigator's queue");
    eprintln!(
        "receive batches: {batches} sends for {rx} frames ({:.2} frames per wake-up)",
        rx / batches
    );
    let decoded = sample(
        &m,
        &format!("canav_can_frames_decoded_total{{bus=\"{}\"}}", drive.bus),
    )
    .unwrap_or(0.0);
    assert!(
        decoded > 0.9 * n_routed as f64,
        "only {decoded} of {n_routed} frames decoded"
    );
    // Status heartbeats keep flowing at 10 Hz: count what was on vcan1 up to the scrape (a
    // frame in flight at that very moment may land on either side).
    let (cap, _) = read_candump_file(&capture).unwrap();
    for l in m.lines().filter(|l| {
        l.starts_with("canav_nav_updates_total") || l.starts_with("canav_nav_events_reordered")
    }) {
        eprintln!("live: {l}");
    }
    if let Ok(j) = fs::read_to_string(dir.join("replay/summary.json")) {
        let v: serde_json::Value = serde_json::from_str(&j).unwrap();
        eprintln!("replay: navigator gnss {} ", v["navigator"]["gnss"]);
    }
    let tx_live = cap
        .iter()
        .filter(|f| &*f.bus == "vcan1" && f.t <= t_scrape)
        .count() as f64;
    let tx_metric = sample(&m, "canav_can_tx_frames_total{bus=\"vcan1\"}").unwrap();
    assert!(
        (tx_metric - tx_live).abs() <= 1.0,
        "tx metric {tx_metric} vs {tx_live} frames seen on vcan1"
    );
    let positions_live = cap
        .iter()
        .filter(|f| &*f.bus == "vcan1" && f.id == 0x4A0)
        .count();
    eprintln!(
        "phase 1: {n_frames} frames replayed, {tx_metric} transmitted ({positions_live} positions)"
    );
    assert!(sample(&m, "canav_loop_latency_seconds_count").unwrap() > 0.0);
    let q = |p| {
        canav::service::metrics::histogram_quantile(&m, "canav_loop_latency_seconds", p)
            .unwrap_or(f64::NAN)
    };
    eprintln!(
        "loop latency frame in -> solution out on vcan: p50 {:.3} ms, p99 {:.3} ms",
        q(0.5) * 1e3,
        q(0.99) * 1e3
    );

    // Live positions vs replay positions on the replay's time base (live t − offset),
    // interpolating the live track linearly to each reference epoch.
    let live_raw = positions(&dbc, &capture, Some("vcan1"));
    // Age of each solution when it reached the bus (capture time - solution epoch): the
    // loop latency seen from outside, including the navigator's output-epoch wait.
    let mut ages: Vec<f64> = live_raw.iter().map(|p| p.3 - p.0).collect();
    ages.sort_by(f64::total_cmp);
    eprintln!(
        "solution age on the bus (candump time - CANAV_Time): p50 {:.1} ms, p99 {:.1} ms",
        ages[ages.len() / 2] * 1e3,
        ages[ages.len() * 99 / 100] * 1e3
    );
    let live: Vec<(f64, f64, f64)> = live_raw
        .iter()
        .map(|&(t, a, b, _)| (t - offset, a, b))
        .collect();
    assert!(
        live.len() as f64 > 0.8 * reference.len() as f64,
        "live {} vs replay {} positions",
        live.len(),
        reference.len()
    );
    // Per reference epoch: the live track interpolated to it, as a local (east, north) offset,
    // and the reference velocity. The two runs differ by a small timing skew: the replay feeds
    // a fix before the CAN frame of the same timestamp, so the navigator compares it with the
    // state one IMU period old, while live fixes arrive a few ms after their epoch and meet a
    // history that covers it. So fit one time lag tau (least squares, d = -tau * v) and require
    // it to be within two IMU periods, and the rest of the difference to be centimetres.
    let r = 6_371_000.0f64;
    let mut rows = Vec::new(); // (de, dn, ve, vn)
    let init = init_epochs(&dbc, &replay_out);
    for k in 0..reference.len().saturating_sub(1) {
        let (t, lat, lon, _) = reference[k];
        if init.iter().any(|&e| (e - t).abs() < 1e-3) {
            continue;
        }
        let i = live.partition_point(|p| p.0 <= t);
        if i == 0 || i >= live.len() {
            continue;
        }
        let (a, b) = (live[i - 1], live[i]);
        if b.0 - a.0 > 0.25 {
            continue; // a gap in the live output: nothing to interpolate
        }
        let w = (t - a.0) / (b.0 - a.0);
        let (la, lo) = (a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2));
        let coslat = lat.to_radians().cos();
        let dn = (la - lat).to_radians() * r;
        let de = (lo - lon).to_radians() * r * coslat;
        let (t2, lat2, lon2, _) = reference[k + 1];
        let vn = (lat2 - lat).to_radians() * r / (t2 - t);
        let ve = (lon2 - lon).to_radians() * r * coslat / (t2 - t);
        rows.push((de, dn, ve, vn));
    }
    assert!(
        rows.len() as f64 > 0.8 * (reference.len() - init.len()) as f64 && rows.len() > 100,
        "only {} comparable epochs",
        rows.len()
    );
    let (num, den) = rows.iter().fold((0.0, 0.0), |(n, d), &(de, dn, ve, vn)| {
        (n + de * ve + dn * vn, d + ve * ve + vn * vn)
    });
    let tau = -num / den;
    let pct = |mut v: Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * q) as usize]
    };
    let raw: Vec<f64> = rows.iter().map(|&(de, dn, _, _)| de.hypot(dn)).collect();
    let res: Vec<f64> = rows
        .iter()
        .map(|&(de, dn, ve, vn)| (de + tau * ve).hypot(dn + tau * vn))
        .collect();
    eprintln!(
        "live vs replay positions over {} epochs: raw median {:.3} m, max {:.3} m; time lag {:+.1} ms; after the lag: median {:.3} m, p95 {:.3} m, max {:.3} m",
        rows.len(),
        pct(raw.clone(), 0.5),
        pct(raw, 1.0),
        tau * 1e3,
        pct(res.clone(), 0.5),
        pct(res.clone(), 0.95),
        pct(res.clone(), 1.0)
    );
    assert!(
        tau.abs() < 0.045,
        "live and replay differ by a time lag of {:.1} ms",
        tau * 1e3
    );
    assert!(
        pct(res.clone(), 0.5) < 0.1 && pct(res.clone(), 0.95) < 0.3 && pct(res, 1.0) < 1.0,
        "live and replay positions differ beyond a time lag"
    );

    // ---- Phase 2: vcan0 deleted and recreated while frames flow.
    let capture2 = dir.join("capture-2.log");
    let dump2 = spawn_candump(&["-L", "vcan1"], &capture2);
    let reopens0 = sample(
        &m,
        &format!("canav_can_reopens_total{{bus=\"{}\"}}", drive.bus),
    )
    .unwrap_or(0.0);
    let loop_player = || {
        Command::new("canplayer")
            .args(["-l", "i", "-I"])
            .arg(&cut)
            .arg(format!("vcan0={}", drive.bus))
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let p = loop_player();
    std::thread::sleep(Duration::from_secs(2));
    assert!(sh("ip link del dev vcan0"), "ip link del vcan0");
    svc.wait_metrics("vcan0 reported down", |m| {
        sample(m, &format!("canav_can_bus_up{{bus=\"{}\"}}", drive.bus)) == Some(0.0)
    });
    stop_child(p); // canplayer exits by itself on ENODEV; make sure
    std::thread::sleep(Duration::from_secs(1));
    assert!(
        sh("ip link add dev vcan0 type vcan && ip link set up vcan0"),
        "recreate vcan0"
    );
    let t_back = unix_now();
    let m2 = svc.wait_metrics("vcan0 reopened", |m| {
        sample(m, &format!("canav_can_bus_up{{bus=\"{}\"}}", drive.bus)) == Some(1.0)
            && sample(
                m,
                &format!("canav_can_reopens_total{{bus=\"{}\"}}", drive.bus),
            )
            .unwrap_or(0.0)
                > reopens0
    });
    let rx_before = sample(
        &m2,
        &format!("canav_can_frames_received_total{{bus=\"{}\"}}", drive.bus),
    )
    .unwrap();
    let p = loop_player();
    std::thread::sleep(Duration::from_secs(4));
    stop_child(p);
    std::thread::sleep(Duration::from_millis(500));
    let m3 = svc.metrics().unwrap();
    stop_child(dump2);
    let rx_after = sample(
        &m3,
        &format!("canav_can_frames_received_total{{bus=\"{}\"}}", drive.bus),
    )
    .unwrap();
    assert!(
        rx_after > rx_before + 100.0,
        "no frames received after vcan0 came back ({rx_before} -> {rx_after})"
    );
    let after: Vec<_> = positions(&dbc, &capture2, Some("vcan1"))
        .into_iter()
        .filter(|p| p.3 > t_back + 0.5)
        .collect();
    assert!(
        after.len() >= 10,
        "only {} position frames published after vcan0 came back",
        after.len()
    );

    // ---- Phase 3: graceful stop saves state; a restart restores it.
    let st = svc.stop();
    assert!(st.success(), "canav exited with {st:?} on SIGTERM");
    let state_file = dir.join("state/nav.json");
    let saved: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&state_file).unwrap()).unwrap();
    assert_eq!(saved["format"], "canav-state");
    // candump runs for the whole second service run, so it sees every frame canav sends.
    let capture3 = dir.join("capture-3.log");
    let dump3 = spawn_candump(&["-L", "vcan1"], &capture3);
    std::thread::sleep(Duration::from_millis(500));
    let log2 = dir.join("canav-2.log");
    let svc = Service::start(&cfg, &log2);
    let m = svc.wait_metrics("state restored", |m| {
        sample(m, "canav_state_restored") == Some(1.0)
    });
    assert_eq!(sample(&m, "canav_state_restored"), Some(1.0));
    std::thread::sleep(Duration::from_millis(800));
    let st = svc.stop();
    assert!(st.success());
    std::thread::sleep(Duration::from_millis(300));
    stop_child(dump3);
    let status = dbc.message_by_name("CANAV_Status").unwrap();
    let bit = status.signal_index("HealthStateRestored").unwrap();
    let (frames, _) = read_candump_file(&capture3).unwrap();
    let flags: Vec<f64> = frames
        .iter()
        .filter(|f| f.id == status.id())
        .filter_map(|f| status.decode_signal(bit, f.data()).ok().flatten())
        .collect();
    assert!(
        !flags.is_empty() && flags.iter().all(|&v| v == 1.0),
        "HealthStateRestored on the bus: {flags:?}"
    );
    // The shutdown line's frames_out counts exactly what reached the bus (it once counted
    // frames queued for the transmitter, sent or not).
    let text = fs::read_to_string(&log2).unwrap();
    assert!(
        !text.contains('\u{1b}'),
        "ANSI escapes in the log file:\n{text}"
    );
    let stop_line = text
        .lines()
        .find(|l| l.contains("canav stopped"))
        .unwrap_or_else(|| panic!("no shutdown line:\n{text}"));
    let frames_out: usize = stop_line
        .split("frames_out=")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no frames_out in {stop_line}"));
    let on_bus = frames.iter().filter(|f| &*f.bus == "vcan1").count();
    assert!(
        frames_out.abs_diff(on_bus) <= 1 && frames_out > 0,
        "shutdown says frames_out={frames_out}, candump saw {on_bus} frames on vcan1"
    );
}

/// Host-side (no vcan needed): the generated drive through `canav replay --can-out`; the
/// CANAV_Position frames must decode to a track that follows the generator's truth.
#[test]
fn generated_drive_replays_to_can_out() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let (can_log, nmea_log) = drive::write_drive(dir, 40.0);
    let out = dir.join("can-out.log");
    let st = Command::new(canav_bin())
        .arg("replay")
        .arg("--vehicle")
        .arg(crate_dir().join("config/vehicles/reference.toml"))
        .arg("--can")
        .arg(&can_log)
        .arg("--nmea")
        .arg(&nmea_log)
        .arg("--can-out")
        .arg(&out)
        .arg("--out")
        .arg(dir.join("replay"))
        .status()
        .unwrap();
    assert!(st.success());
    let dbc = Dbc::from_file(&crate_dir().join("dbc/canav.dbc")).unwrap();
    let pos = positions(&dbc, &out, None);
    assert!(
        pos.len() > 300,
        "{} positions for a 40 s drive at 10 Hz",
        pos.len()
    );
    // Independent expectation: the generator's GNSS fixes (truth + a few decimetres of noise).
    let fixes = canav::gnss::read_nmea_file(&nmea_log, None).unwrap().0;
    let mut worst: f64 = 0.0;
    for &(t, lat, lon, _) in &pos {
        let i = fixes.partition_point(|f| f.t_unix <= t);
        if i == 0 || i >= fixes.len() {
            continue;
        }
        let f = &fixes[i - 1];
        let d = dist_m(lat, lon, f.lat_deg, f.lon_deg);
        // Between two 10 Hz fixes the car moves at most ~1.5 m at these speeds.
        worst = worst.max(d - 1.5);
    }
    assert!(
        worst < 3.0,
        "replayed positions stray {worst:.2} m beyond the GNSS track"
    );
}

/// Latency/memory benchmark of the live path (not a pass/fail test; `bench/latency/run.sh`
/// runs it in the VM). The Toyota RAV4 profile on two input buses (vcan0 = can0 powertrain,
/// vcan1 = can1 radar), GNSS on a pty, solutions out on vcan2. Scenarios
/// (`CANAV_BENCH_SCENARIOS`, comma-separated, default `real,real-sat`):
/// - `real`: the real RAV4 drive (../shared, 60 s, both buses at the car's own rates);
/// - `sim`: a simulated RAV4 drive (`CANAV_BENCH_SIM_DIR`, written by `canav sim --car
///   toyota_rav4_2017`), its first `CANAV_BENCH_SECONDS` (default 300);
/// - `-sat` on either: the same drive plus filler frames so that each bus carries
///   `CANAV_BENCH_RATE` (default 8900) frames/s, a saturated 1 Mbit/s bus;
/// - `-nofilter` after either: canav with `kernel_filter = false` (every frame delivered).
///
/// For each it prints canav's loop latency (its histogram: kernel rx timestamp of the
/// triggering frame -> solution frames written), the same sockets' latency for a plain reader
/// running alongside (kernel rx timestamp -> read() returns), the rate each bus really carried
/// (counted by that reader), drops (kernel -> canav: frames written minus frames canav
/// received; canav's own queue; output), canav's CPU time and RSS.
#[test]
#[ignore = "benchmark, needs vcan0/vcan1/vcan2: run by bench/latency/run.sh"]
fn bench_latency_and_memory_requires_vcan() {
    if vcan_or_skip().is_none() {
        return;
    }
    if !Path::new("/sys/class/net/vcan2").exists() {
        assert!(
            sh("ip link add dev vcan2 type vcan && ip link set up vcan2"),
            "vcan2 (the output bus) is missing and cannot be created"
        );
    }
    let scenarios =
        std::env::var("CANAV_BENCH_SCENARIOS").unwrap_or_else(|_| "real,real-sat".into());
    let rate: f64 = std::env::var("CANAV_BENCH_RATE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(8900.0);
    let sim_seconds: f64 = std::env::var("CANAV_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(300.0);
    for sc in scenarios
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
    {
        // `-nofilter`: `kernel_filter = false`, every frame up to canav (the filter's effect).
        let (sc_base, filter) = match sc.strip_suffix("-nofilter") {
            Some(b) => (b, false),
            None => (sc, true),
        };
        let (base, sat) = match sc_base.strip_suffix("-sat") {
            Some(b) => (b, true),
            None => (sc_base, false),
        };
        let (can_log, nmea_log, seconds) = match base {
            "real" => {
                let Some(can) =
                    common::shared_or_skip("fixtures/real/rav4_comma2k19/rav4.candump.log")
                else {
                    continue;
                };
                let nmea = can.with_file_name("rav4.nmea");
                (can, nmea, 60.0)
            }
            "sim" => {
                let dir = PathBuf::from(
                    std::env::var_os("CANAV_BENCH_SIM_DIR")
                        .expect("scenario sim needs CANAV_BENCH_SIM_DIR (bench/latency/run.sh)"),
                );
                (
                    dir.join("can.candump.log"),
                    dir.join("gnss.nmea"),
                    sim_seconds,
                )
            }
            other => panic!("unknown scenario {other} (real, sim, real-sat, sim-sat)"),
        };
        bench_scenario(
            sc,
            &can_log,
            &nmea_log,
            seconds,
            sat.then_some(rate),
            filter,
        );
    }
}

/// Filler ids for one bus: ids its DBC defines and ids it does not (a real bus carries
/// both), none that the profile reads or that the drive itself sends.
fn filler_ids(
    dbc: &Dbc,
    routed: &[(u32, bool)],
    in_drive: &std::collections::BTreeSet<(u32, bool)>,
) -> Vec<load::FillerId> {
    let free = |k: (u32, bool)| !routed.contains(&k) && !in_drive.contains(&k);
    let mut ids: Vec<load::FillerId> = dbc
        .messages()
        .iter()
        .filter(|m| !m.extended() && free((m.id(), false)))
        .take(48)
        .map(|m| load::FillerId {
            id: m.id(),
            extended: false,
            len: m.size().min(8) as u8,
        })
        .collect();
    ids.extend(
        (0x700..0x800u32)
            .filter(|&i| dbc.message_by_id(i, false).is_none() && free((i, false)))
            .take(16)
            .map(|id| load::FillerId {
                id,
                extended: false,
                len: 8,
            }),
    );
    ids
}

fn proc_stat_cpu_s(pid: u32) -> f64 {
    let s = fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the parenthesised command name: utime and stime are the 12th and 13th.
    let rest = s.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<f64> = rest
        .split_whitespace()
        .skip(11)
        .take(2)
        .filter_map(|x| x.parse().ok())
        .collect();
    f.iter().sum::<f64>() / 100.0
}

fn proc_rss_kib(pid: u32) -> (u64, u64) {
    let s = fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let kb = |k: &str| {
        s.lines()
            .find(|l| l.starts_with(k))
            .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
            .unwrap_or(0)
    };
    (kb("VmRSS:"), kb("VmHWM:"))
}

fn bench_scenario(
    name: &str,
    can_log: &Path,
    nmea_log: &Path,
    seconds: f64,
    rate: Option<f64>,
    kernel_filter: bool,
) {
    let profile_path = crate_dir().join("config/vehicles/toyota_rav4_2017.toml");
    let profile = canav::vehicle::VehicleProfile::from_file(&profile_path).unwrap();
    let decoder = canav::vehicle::VehicleDecoder::new(&profile).unwrap();
    let buses = ["can0", "can1"];
    let ifaces = ["vcan0", "vcan1"];

    let (all, _) = read_candump_file(can_log).unwrap();
    let log_t0 = all
        .iter()
        .filter(|f| buses.contains(&&*f.bus))
        .map(|f| f.t)
        .fold(f64::INFINITY, f64::min);
    let routed: Vec<Vec<(u32, bool)>> = buses
        .iter()
        .map(|b| decoder.routed_ids(b).unwrap_or_default())
        .collect();
    let mut frames: Vec<load::LoadFrame> = Vec::new();
    let mut in_drive = vec![std::collections::BTreeSet::new(); buses.len()];
    for f in &all {
        let Some(b) = buses.iter().position(|b| **b == *f.bus) else {
            continue;
        };
        if f.t >= log_t0 + seconds || f.kind != canav::bus::FrameKind::Classic {
            continue;
        }
        in_drive[b].insert((f.id, f.extended));
        let mut data = [0u8; 8];
        data[..f.data().len()].copy_from_slice(f.data());
        frames.push(load::LoadFrame {
            t: f.t - log_t0,
            bus: b,
            id: f.id,
            extended: f.extended,
            len: f.data().len() as u8,
            data,
            routed: routed[b].contains(&(f.id, f.extended)),
        });
    }
    frames.sort_by(|a, b| a.t.total_cmp(&b.t));
    let span = frames.last().map_or(0.0, |f| f.t);
    let epochs: Vec<(f64, Vec<String>)> = nmea_epochs(nmea_log)
        .into_iter()
        .filter(|(t, _)| *t > log_t0 && *t < log_t0 + span)
        .collect();
    let filler: Vec<Vec<load::FillerId>> = profile
        .buses
        .iter()
        .take(buses.len())
        .enumerate()
        .map(|(i, b)| {
            let dbc = Dbc::from_file(&profile.dbc_path(b)).unwrap();
            let routed = decoder.routed_ids(&b.name).unwrap_or_default();
            filler_ids(&dbc, &routed, &in_drive[i])
        })
        .collect();

    // Under target/ (shared with the host by the VM): canav's log can be read while it runs.
    let scratch = crate_dir().join("target/bench-latency");
    fs::create_dir_all(&scratch).unwrap();
    let tmp = tempfile::tempdir_in(&scratch).unwrap();
    let dir = tmp.path();
    eprintln!(
        "bench [{name}]: {} frames to play over {span:.0} s, working in {}",
        frames.len(),
        dir.display()
    );
    let mut pty = Pty::open().unwrap();
    let cfg = format!(
        r#"
vehicle = "{vehicle}"
[[can]]
iface = "vcan0"
bus = "can0"
kernel_filter = {kf}
[[can]]
iface = "vcan1"
bus = "can1"
kernel_filter = {kf}
[gnss]
device = "{pty}"
baud = 115200
epoch_gap_s = 0.02
[output]
iface = "vcan2"
dbc = "{dbc}"
[state]
dir = "{state}"
save_interval_s = 5
[metrics]
bind = "{METRICS}"
"#,
        vehicle = profile_path.display(),
        pty = pty.slave_path.display(),
        dbc = crate_dir().join("dbc/canav.dbc").display(),
        state = dir.join("state").display(),
        kf = kernel_filter,
    );
    let cfg_path = dir.join("canav.toml");
    fs::write(&cfg_path, cfg).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    // CANAV_BENCH_THREADS: canav's `--threads` (runtime worker threads; its default otherwise).
    let threads = std::env::var("CANAV_BENCH_THREADS").ok();
    let extra: Vec<&str> = threads
        .as_deref()
        .map(|t| vec!["--threads", t])
        .unwrap_or_default();
    let svc = Service::start_with(&cfg_path, &dir.join("canav.log"), &extra);
    svc.wait_metrics("inputs up and serial open", |m| {
        buses
            .iter()
            .all(|b| sample(m, &format!("canav_can_bus_up{{bus=\"{b}\"}}")) == Some(1.0))
            && sample(m, "canav_gnss_serial_up") == Some(1.0)
    });
    eprintln!("bench [{name}]: canav up");
    let pid = svc.child.id();
    let rss_start = proc_rss_kib(pid);
    let cpu_start = proc_stat_cpu_s(pid);
    let rx_dropped = |i: &str| {
        fs::read_to_string(format!("/sys/class/net/{i}/statistics/rx_dropped"))
            .ok()
            .and_then(|s| s.trim().parse::<u64>().ok())
            .unwrap_or(0)
    };
    let rx_dropped_start: Vec<u64> = ifaces.iter().map(|i| rx_dropped(i)).collect();
    let out_dbc = Dbc::from_file(&crate_dir().join("dbc/canav.dbc")).unwrap();
    let (time_id, position_id) = (
        out_dbc.message_by_name("CANAV_Time").unwrap().id(),
        out_dbc.message_by_name("CANAV_Position").unwrap().id(),
    );

    let start = unix_now() + 1.0;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let readers: Vec<_> = ifaces
        .iter()
        .enumerate()
        .map(|(b, i)| {
            let (i, stop) = (i.to_string(), stop.clone());
            let filter = kernel_filter.then(|| routed[b].clone());
            std::thread::spawn(move || load::read_plain(&i, filter, start, stop))
        })
        .collect();
    let client = {
        let stop = stop.clone();
        std::thread::spawn(move || load::read_solutions("vcan2", time_id, position_id, stop))
    };
    let gen = {
        let filler = filler.clone();
        std::thread::spawn(move || load::generate(&ifaces, &frames, rate, &filler, start))
    };
    let offset = start - log_t0;
    for (t, lines) in &epochs {
        let wait = t + offset - unix_now();
        if wait > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(wait));
        }
        for l in lines {
            pty.write_line(&support::restamp_nmea(l, t + offset))
                .unwrap();
        }
    }
    eprintln!("bench [{name}]: GNSS written");
    let gen = gen.join().unwrap().expect("generator failed");
    eprintln!("bench [{name}]: generator done");
    std::thread::sleep(Duration::from_secs(1));
    let m = svc.metrics().unwrap();
    let cpu = proc_stat_cpu_s(pid) - cpu_start;
    let rss_end = proc_rss_kib(pid);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let reads: Vec<load::ReadReport> = readers
        .into_iter()
        .map(|r| r.join().unwrap().expect("plain reader failed"))
        .collect();
    let seen = client.join().unwrap().expect("solution client failed");
    let (mut e2e, not_can) = load::end_to_end_us(&gen.routed_writes, &seen);
    e2e.sort_unstable();
    let eq = |p| load::quantile(&e2e, p) / 1e3;
    let rx_dropped_end: Vec<u64> = ifaces.iter().map(|i| rx_dropped(i)).collect();
    assert!(svc.stop().success(), "canav did not exit cleanly");
    // canav's own log outlives the scenario's temporary directory, for a look afterwards.
    let _ = fs::copy(
        dir.join("canav.log"),
        scratch.join(format!("{name}.canav.log")),
    );

    let q = |p| {
        canav::service::metrics::histogram_quantile(&m, "canav_loop_latency_seconds", p)
            .unwrap_or(f64::NAN)
            * 1e3
    };
    let mut lat: Vec<u32> = reads
        .iter()
        .flat_map(|r| r.latency_us.iter().copied())
        .collect();
    lat.sort_unstable();
    let rq = |p| load::quantile(&lat, p) / 1e3;
    // From the client's reads, not a candump capture: under this load candump itself loses
    // frames, and a CANAV_Position whose CANAV_Time was lost has no epoch.
    let mut ages: Vec<f64> = seen.iter().map(|s| (s.read_at - s.epoch) * 1e3).collect();
    ages.sort_by(f64::total_cmp);
    let pick = |q: f64| {
        ages.get(((ages.len().max(1) - 1) as f64 * q) as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    let rates: Vec<String> = reads
        .iter()
        .zip(buses)
        .map(|(r, b)| {
            // Whole seconds only: the first and last are partial.
            let mut s: Vec<u64> = r
                .per_second
                .iter()
                .copied()
                .skip(1)
                .take(r.per_second.len().saturating_sub(2))
                .collect();
            s.sort_unstable();
            let med = s.get(s.len() / 2).copied().unwrap_or(0);
            let min = s.first().copied().unwrap_or(0);
            format!("{b} median {med}/s (min {min}/s)")
        })
        .collect();
    let received = |b: &str| {
        sample(
            &m,
            &format!("canav_can_frames_received_total{{bus=\"{b}\"}}"),
        )
        .unwrap_or(0.0) as u64
    };
    // With its kernel filter canav's socket gets the routed frames only.
    let kernel_drops: Vec<String> = buses
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let filtered = sample(&m, &format!("canav_can_rx_filter_ids{{bus=\"{b}\"}}"))
                .is_some_and(|n| n > 0.0);
            let expected = if filtered {
                gen.routed_sent[i]
            } else {
                gen.sent[i]
            };
            format!(
                "{b} {} of {expected}{}",
                expected.saturating_sub(received(b)),
                if filtered { " (kernel filter on)" } else { "" }
            )
        })
        .collect();
    let netdev_drops: Vec<String> = ifaces
        .iter()
        .enumerate()
        .map(|(i, n)| format!("{n} {}", rx_dropped_end[i] - rx_dropped_start[i]))
        .collect();
    let reader_drops: Vec<String> = buses
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let expected = if kernel_filter {
                gen.routed_sent[i]
            } else {
                gen.sent[i]
            };
            format!("{b} {}", expected.saturating_sub(reads[i].frames))
        })
        .collect();
    let tx_errors: f64 = m
        .lines()
        .filter(|l| l.starts_with("canav_can_tx_errors_total{"))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum();
    // Which reason refused them (rate limit, ENOBUFS, ...): the saturated runs had output
    // errors that the total alone could not explain.
    let tx_reasons: Vec<String> = m
        .lines()
        .filter(|l| l.starts_with("canav_can_tx_errors_total{"))
        .filter_map(|l| {
            let reason = l.split("reason=\"").nth(1)?.split('"').next()?;
            let n = l.rsplit(' ').next()?.parse::<f64>().ok()?;
            (n > 0.0).then(|| format!("{reason} {}", n as u64))
        })
        .collect();
    let input_queue: f64 = buses
        .iter()
        .map(|b| {
            sample(
                &m,
                &format!("canav_channel_dropped_total{{channel=\"input\",source=\"{b}\"}}"),
            )
            .unwrap_or(0.0)
        })
        .sum();
    println!(
        "BENCH [{name}] input {:.0} s: sent {:?} frames ({:?} of them the drive's, the rest filler), {} retries, drive frames at most {:.1} ms late; written {:?} frames/s; frames/s delivered to the plain reader (after its filter): {}",
        gen.wall_s,
        gen.sent,
        gen.drive_sent,
        gen.retries,
        gen.max_lag_ms,
        gen.sent
            .iter()
            .map(|&n| (n as f64 / gen.wall_s.max(1e-9)).round() as u64)
            .collect::<Vec<_>>(),
        rates.join(", ")
    );
    println!(
        "BENCH [{name}] canav loop latency (kernel rx timestamp -> solution frames written): p50 {:.3} ms, p90 {:.3} ms, p99 {:.3} ms, n {}",
        q(0.5),
        q(0.9),
        q(0.99),
        sample(&m, "canav_loop_latency_seconds_count").unwrap_or(0.0)
    );
    let stage = |h: &str, p: f64| {
        canav::service::metrics::histogram_quantile(&m, h, p).unwrap_or(f64::NAN) * 1e3
    };
    println!(
        "BENCH [{name}] canav stages: input wait (kernel rx timestamp -> navigator task takes the frame) p50 {:.3} ms, p99 {:.3} ms; navigator step per input p50 {:.3} ms, p99 {:.3} ms, max <= {:.3} ms; receive queue limit {} / {} bytes",
        stage("canav_input_wait_seconds", 0.5),
        stage("canav_input_wait_seconds", 0.99),
        stage("canav_nav_step_seconds", 0.5),
        stage("canav_nav_step_seconds", 0.99),
        stage("canav_nav_step_seconds", 1.0),
        sample(&m, "canav_can_rx_buffer_bytes{bus=\"can0\"}").unwrap_or(0.0),
        sample(&m, "canav_can_rx_buffer_bytes{bus=\"can1\"}").unwrap_or(0.0),
    );
    println!(
        "BENCH [{name}] end to end (generator write of the triggering frame -> client read() of CANAV_Position on vcan2): p50 {:.3} ms, p90 {:.3} ms, p99 {:.3} ms, max {:.3} ms, n {} ({} solutions of {} read not CAN-triggered)",
        eq(0.5),
        eq(0.9),
        eq(0.99),
        eq(1.0),
        e2e.len(),
        not_can,
        seen.len()
    );
    println!(
        "BENCH [{name}] plain reader latency (kernel rx timestamp -> read() returned, both buses): p50 {:.3} ms, p90 {:.3} ms, p99 {:.3} ms, max {:.3} ms, n {}",
        rq(0.5),
        rq(0.9),
        rq(0.99),
        rq(1.0),
        lat.len()
    );
    println!(
        "BENCH [{name}] solution age at the client (read() - CANAV_Time): p50 {:.1} ms, p99 {:.1} ms",
        pick(0.5),
        pick(0.99)
    );
    println!(
        "BENCH [{name}] drops: kernel -> canav {}; netdev rx_dropped {}; canav input queue {input_queue}; output queue {}, tx errors {} ({}); kernel -> plain reader {}",
        kernel_drops.join(", "),
        netdev_drops.join(", "),
        sample(
            &m,
            "canav_channel_dropped_total{channel=\"output\",source=\"nav\"}"
        )
        .unwrap_or(0.0),
        tx_errors as u64,
        if tx_reasons.is_empty() {
            "none".to_string()
        } else {
            tx_reasons.join(", ")
        },
        reader_drops.join(", ")
    );
    println!(
        "BENCH [{name}] canav (--threads {}) CPU {:.1} s in {:.0} s ({:.0} % of one vCPU); RSS start {} KiB, end {} KiB, peak (VmHWM) {} KiB",
        threads.as_deref().unwrap_or("default"),
        cpu,
        gen.wall_s + 1.0,
        cpu / (gen.wall_s + 1.0) * 100.0,
        rss_start.0,
        rss_end.0,
        rss_end.1
    );
}
