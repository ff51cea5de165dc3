//! Helpers shared by canav's service and vcan integration tests (included with `#[path]`):
//! a pseudo-terminal standing in for the GNSS receiver's serial port, NMEA sentence
//! formatting with checksums, and a minimal HTTP GET for scraping /metrics.
#![allow(dead_code)]

use std::ffi::CStr;
use std::fs::File;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::fd::FromRawFd;
use std::path::PathBuf;
use std::time::Duration;

/// A pty pair: write NMEA into `master`; the service opens `slave_path` as its serial device.
pub struct Pty {
    pub master: File,
    /// Held open so the pty does not hang up between service restarts.
    _slave: File,
    pub slave_path: PathBuf,
}

impl Pty {
    pub fn open() -> std::io::Result<Pty> {
        let (mut m, mut s) = (0, 0);
        // SAFETY: openpty writes two fds into the out-pointers; the NULL name/termios/winsize
        // arguments are allowed.
        let rc = unsafe {
            libc::openpty(
                &mut m,
                &mut s,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
        // ttyname_r, not ttyname: ttyname returns a static buffer shared by every thread, and the
        // test harness opens ptys from parallel tests. With ttyname two tests could get the same
        // path, so one service opened the other test's pty: EBUSY (serial ports are opened
        // exclusively) or EOF once the other test closed it — the old flaky
        // `metrics_readiness_state_and_dashboard` (serial never up, 100 reopens).
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: `name` is a writable buffer of the length passed; `s` is the fd openpty returned.
        let rc = unsafe { libc::ttyname_r(s, name.as_mut_ptr(), name.len()) };
        if rc != 0 {
            return Err(std::io::Error::from_raw_os_error(rc));
        }
        let slave_path = PathBuf::from(
            // SAFETY: ttyname_r succeeded, so `name` holds a NUL-terminated string.
            unsafe { CStr::from_ptr(name.as_ptr()) }
                .to_string_lossy()
                .into_owned(),
        );
        // SAFETY: both fds were just returned by openpty and are owned by nobody else.
        let (master, slave) = unsafe { (File::from_raw_fd(m), File::from_raw_fd(s)) };
        // Raw mode on the slave so CR/LF arrive unchanged even before the service sets it.
        let mut tio: libc::termios = unsafe { std::mem::zeroed() };
        unsafe {
            libc::tcgetattr(s, &mut tio);
            libc::cfmakeraw(&mut tio);
            libc::tcsetattr(s, libc::TCSANOW, &tio);
        }
        Ok(Pty {
            master,
            _slave: slave,
            slave_path,
        })
    }

    /// Device number of the slave end, as the kernel sees the held fd.
    pub fn slave_rdev(&self) -> std::io::Result<u64> {
        use std::os::unix::fs::MetadataExt;
        Ok(self._slave.metadata()?.rdev())
    }

    pub fn write_line(&mut self, line: &str) -> std::io::Result<()> {
        self.master.write_all(line.as_bytes())?;
        self.master.write_all(b"\r\n")
    }
}

/// `$<body>*HH` with the NMEA XOR checksum.
pub fn nmea(body: &str) -> String {
    let ck = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{ck:02X}")
}

/// ddmm.mmmmm,N / dddmm.mmmmm,E fields for a coordinate in degrees.
pub fn nmea_coord(deg: f64, lat: bool) -> String {
    let hemi = match (lat, deg >= 0.0) {
        (true, true) => "N",
        (true, false) => "S",
        (false, true) => "E",
        (false, false) => "W",
    };
    let a = deg.abs();
    let d = a.floor();
    let m = (a - d) * 60.0;
    if lat {
        format!("{:02}{:08.5},{hemi}", d as u32, m)
    } else {
        format!("{:03}{:08.5},{hemi}", d as u32, m)
    }
}

/// A GGA + RMC epoch at `sod` seconds of day on 2024-05-01.
pub fn epoch(sod: f64, lat: f64, lon: f64) -> [String; 2] {
    let h = (sod / 3600.0).floor();
    let mi = ((sod - h * 3600.0) / 60.0).floor();
    let s = sod - h * 3600.0 - mi * 60.0;
    let t = format!("{:02}{:02}{:05.2}", h as u32, mi as u32, s);
    let (la, lo) = (nmea_coord(lat, true), nmea_coord(lon, false));
    [
        nmea(&format!("GPGGA,{t},{la},{lo},1,09,0.9,100.0,M,-30.0,M,,")),
        nmea(&format!("GPRMC,{t},A,{la},{lo},0.0,0.0,010524,,,A")),
    ]
}

/// GET `path`; returns (status code, body).
pub fn http_get(addr: SocketAddr, path: &str) -> std::io::Result<(u16, String)> {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5))?;
    s.set_read_timeout(Some(Duration::from_secs(10)))?;
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )?;
    let mut resp = String::new();
    s.read_to_string(&mut resp)?;
    let status = resp
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = resp
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    Ok((status, body))
}

/// Value of the first sample line starting with `series` (exact name + labels), if present.
pub fn sample(exposition: &str, series: &str) -> Option<f64> {
    exposition.lines().find_map(|l| {
        let rest = l.strip_prefix(series)?;
        let v = rest.strip_prefix(' ')?;
        v.split(' ').next()?.parse().ok()
    })
}

/// Family names declared by `# TYPE` lines.
pub fn declared_families(exposition: &str) -> Vec<String> {
    exposition
        .lines()
        .filter_map(|l| l.strip_prefix("# TYPE "))
        .filter_map(|l| l.split(' ').next())
        .map(str::to_string)
        .collect()
}

/// Re-stamps one NMEA sentence of the epoch whose UTC is `t_unix_new`: the time of day of
/// GGA/RMC/GLL/GST/ZDA and the date of RMC/ZDA, keeping each field's decimals, with a fresh
/// checksum. Other sentences are returned unchanged. Used to put a recorded log on the live
/// clock, as a receiver synchronized with the logger would stamp it.
pub fn restamp_nmea(line: &str, t_unix_new: f64) -> String {
    let Some(body) = line.trim().strip_prefix('$') else {
        return line.to_string();
    };
    let body = body.split('*').next().unwrap_or(body);
    let mut f: Vec<String> = body.split(',').map(str::to_string).collect();
    let kind = f[0]
        .get(f[0].len().saturating_sub(3)..)
        .unwrap_or("")
        .to_string();
    let time_field = match kind.as_str() {
        "GGA" | "RMC" | "GST" | "ZDA" => Some(1),
        "GLL" => Some(5),
        _ => None,
    };
    let Some(ti) = time_field else {
        return line.to_string();
    };
    if f.len() <= ti || f[ti].is_empty() {
        return line.to_string();
    }
    let decimals = f[ti].split_once('.').map_or(0, |(_, d)| d.len());
    let scale = 10f64.powi(decimals as i32);
    let t = (t_unix_new * scale).round() / scale;
    let Some(dt) = chrono::DateTime::from_timestamp(
        t.floor() as i64,
        ((t - t.floor()) * 1e9).round().min(999_999_999.0) as u32,
    ) else {
        return line.to_string();
    };
    use chrono::{Datelike, Timelike};
    let secs = f64::from(dt.second()) + f64::from(dt.nanosecond()) * 1e-9;
    let sec_s = if decimals > 0 {
        format!("{:0w$.p$}", secs, w = 3 + decimals, p = decimals)
    } else {
        format!("{:02}", secs.round() as u32)
    };
    f[ti] = format!("{:02}{:02}{}", dt.hour(), dt.minute(), sec_s);
    if kind == "RMC" && f.len() > 9 && !f[9].is_empty() {
        f[9] = format!("{:02}{:02}{:02}", dt.day(), dt.month(), dt.year() % 100);
    }
    if kind == "ZDA" && f.len() > 4 {
        f[2] = format!("{:02}", dt.day());
        f[3] = format!("{:02}", dt.month());
        f[4] = format!("{:04}", dt.year());
    }
    nmea(&f.join(","))
}

#[cfg(test)]
mod restamp_tests {
    #[test]
    fn restamped_sentences_parse_to_the_new_epoch() {
        let line = super::nmea("GPRMC,235959.95,A,4530.1020,N,07334.0380,W,10.0,45.0,311224,,,A");
        let mut p = canav::gnss::NmeaParser::new(None);
        let t_new = 1_800_000_000.25; // 2027-01-15 08:00:00.25 UTC
        assert!(p.push_line(&super::restamp_nmea(&line, t_new)).is_none());
        let fix = p.finish().unwrap();
        assert!((fix.t_unix - t_new).abs() < 1e-6, "{}", fix.t_unix);
    }
}
