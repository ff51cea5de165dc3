//! `canav run` through the binary on interfaces that do not exist, with stderr a pipe (as
//! under systemd or `2> file`): no ANSI colour codes in the log; on a kernel without SocketCAN
//! (this project's CI host) one clear message naming deploy/can-setup.sh and the log-input
//! mode instead of a retry line per interface; elsewhere one "cannot open" line per interface;
//! SIGTERM ends it with exit 0 and a shutdown line whose frames_out is 0 (nothing could be sent).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::common::root;

/// Whether this kernel lacks SocketCAN: socket(PF_CAN) fails with EAFNOSUPPORT. Independent
/// of canav's own probe (libc directly).
fn kernel_without_can() -> bool {
    // SAFETY: plain socket(2)/close(2) on integers; the descriptor is closed right away.
    unsafe {
        let fd = libc::socket(libc::AF_CAN, libc::SOCK_RAW, libc::CAN_RAW);
        if fd >= 0 {
            libc::close(fd);
            return false;
        }
        *libc::__errno_location() == libc::EAFNOSUPPORT
    }
}

#[test]
fn run_without_can_explains_once_and_logs_plain_text() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("canav.toml");
    std::fs::write(
        &cfg,
        format!(
            r#"
vehicle = "{vehicle}"
[[can]]
iface = "canavnone0"
bus = "can0"
[[can]]
iface = "canavnone2"
bus = "can1"
[output]
iface = "canavnone1"
dbc = "{dbc}"
[state]
dir = "{state}"
[metrics]
bind = "127.0.0.1:0"
[faults]
reopen_min_s = 0.05
reopen_max_s = 0.2
"#,
            vehicle = root().join("config/vehicles/reference.toml").display(),
            dbc = root().join("dbc/canav.dbc").display(),
            state = dir.path().join("state").display(),
        ),
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["run", "--config"])
        .arg(&cfg)
        .env_remove("RUST_LOG")
        .env_remove("NO_COLOR")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let log = Arc::new(Mutex::new(String::new()));
    let reader = {
        let log = log.clone();
        let stderr = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let mut l = log.lock().unwrap();
                l.push_str(&line);
                l.push('\n');
            }
        })
    };
    let no_can = kernel_without_can();
    let t0 = Instant::now();
    loop {
        let text = log.lock().unwrap().clone();
        let seen = if no_can {
            text.contains("no SocketCAN support")
        } else {
            text.matches("cannot open CAN").count() >= 3
        };
        if seen && text.contains("canav running") {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no startup/CAN messages:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // Several backoff periods: a retry must not repeat the message.
    std::thread::sleep(Duration::from_millis(1000));
    // SAFETY: signalling our own child by pid.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) },
        0
    );
    let status = child.wait().unwrap();
    reader.join().unwrap();
    let text = log.lock().unwrap().clone();
    assert!(status.success(), "exit {status:?}:\n{text}");
    assert!(
        !text.contains('\u{1b}'),
        "ANSI escapes in a piped log:\n{text}"
    );
    if no_can {
        assert_eq!(text.matches("no SocketCAN support").count(), 1, "{text}");
        for want in ["deploy/can-setup.sh", "[[can]] log = ", "canav replay"] {
            assert!(
                text.contains(want),
                "the message should mention {want}:\n{text}"
            );
        }
        assert!(
            !text.contains("cannot open CAN"),
            "per-interface noise:\n{text}"
        );
    } else {
        for iface in ["canavnone0", "canavnone2", "canavnone1"] {
            let n = text
                .lines()
                .filter(|l| l.contains("cannot open CAN") && l.contains(iface))
                .count();
            assert_eq!(n, 1, "{iface}:\n{text}");
        }
    }
    let stop = text
        .lines()
        .find(|l| l.contains("canav stopped"))
        .unwrap_or_else(|| panic!("no shutdown line:\n{text}"));
    assert!(stop.contains("frames_out=0 "), "{stop}");
    let not_sent: u64 = stop
        .split("frames_not_sent=")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no frames_not_sent in {stop}"));
    assert!(
        not_sent > 0,
        "status frames were encoded but not sent: {stop}"
    );
}
