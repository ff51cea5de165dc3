//! Bodies of the fuzz targets, shared with `cargo test` (`tests/it/fuzz_regressions.rs`), which
//! replays every input kept under `fuzz/regressions/<target>/` through the same function.
//!
//! Each body feeds arbitrary bytes to one of canav's input loaders and checks what a loader
//! must guarantee beyond "no panic": parsed frames round-trip through the writer, GNSS fixes are
//! finite and on the globe, a saved state that loads saves back to the same text and loads again.

#![allow(dead_code)]

use std::io::Cursor;
use std::path::{Path, PathBuf};

use canav::bus::candump::{format_frame, parse_line, Line};
use canav::bus::CandumpReader;
use canav::dbc::{Dbc, RangeCheck};
use canav::gnss::{GnssFix, NmeaLogReader, NmeaParser};
use canav::nav::{Event, Measurement, NavConfig, Pipeline, Solution, SystemKind};

/// The canav checkout: the fuzz crate's parent, or the crate itself under `cargo test`.
fn repo() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    if here.ends_with("fuzz") {
        here.join("..")
    } else {
        here.to_path_buf()
    }
}

/// candump `-L` lines: the streaming reader over the whole input, and every frame it yields
/// written back and parsed again to the same frame.
pub fn candump(data: &[u8]) {
    let mut reader = CandumpReader::new(Cursor::new(data));
    while let Some(f) = reader.next_frame() {
        assert!(f.t.is_finite() && f.t >= 0.0, "timestamp {}", f.t);
        assert!(f.len() <= 64);
        assert!(if f.extended {
            f.id <= 0x1FFF_FFFF
        } else {
            f.id <= 0x7FF
        });
        let line = format_frame(&f);
        match parse_line(&line) {
            Ok(Line::Frame(g)) => {
                let tol = 1e-6 + f.t.abs() * 4.0 * f64::EPSILON;
                assert!((g.t - f.t).abs() <= tol, "{line}: t {} vs {}", g.t, f.t);
                assert_eq!(
                    (g.id, g.extended, g.kind),
                    (f.id, f.extended, f.kind),
                    "{line}"
                );
                assert_eq!(g.data(), f.data(), "{line}");
                assert_eq!(&*g.bus, &*f.bus, "{line}");
            }
            other => panic!("written frame {line:?} does not parse back: {other:?}"),
        }
    }
    let st = reader.stats();
    assert!(st.frames + st.error_frames + st.malformed + st.empty <= st.lines);
}

/// DBC text (UTF-8 or, like `Dbc::from_file`, Windows-1252) loaded and linted; every message
/// decoded from payload bytes taken from the input, re-encoded raw, and encoded from the
/// decoded physical values.
pub fn dbc(data: &[u8]) {
    let text = match std::str::from_utf8(data) {
        Ok(t) => std::borrow::Cow::Borrowed(t),
        Err(_) => match can_dbc_decode(data) {
            Some(t) => std::borrow::Cow::Owned(t),
            None => return,
        },
    };
    let Ok(dbc) = Dbc::parse(&text) else { return };
    let _ = canav::dbc::check::lint(&dbc);
    let mut values = Vec::new();
    let mut raw = Vec::new();
    for (k, m) in dbc.messages().iter().enumerate().take(64) {
        // Payload bytes from the input itself, so that the fuzzer steers them.
        let n = m.size().min(64);
        let payload: Vec<u8> = (0..n)
            .map(|i| {
                data.get((k * 7 + i * 13) % data.len().max(1))
                    .copied()
                    .unwrap_or(0)
            })
            .collect();
        values.clear();
        raw.clear();
        let decoded = m.decode(&payload, &mut values);
        let decoded_raw = m.decode_raw(&payload, &mut raw);
        assert_eq!(decoded.is_ok(), decoded_raw.is_ok());
        let _ = m.active_page(&payload);
        let _ = m.covered_bits(None);
        if decoded_raw.is_ok() {
            let mut buf = vec![0u8; m.size()];
            m.encode_raw(&raw, &mut buf)
                .expect("raw bits from decode_raw re-encode");
            let named: Vec<(&str, f64)> = values
                .iter()
                .map(|&(i, v)| (m.signals()[i].name(), v))
                .collect();
            let _ = m.encode(&named);
            let indexed: Vec<(usize, f64)> = values.clone();
            let mut buf2 = vec![0u8; m.size()];
            let _ = m.encode_with(&indexed, &mut buf2, RangeCheck::RawOnly);
        }
        for (i, s) in m.signals().iter().enumerate() {
            let _ = m.decode_signal(i, &payload);
            for v in [s.min(), s.max(), 0.0, f64::NAN, 1e300] {
                let _ = s.to_bits(v, RangeCheck::Declared);
                let _ = s.to_bits(v, RangeCheck::RawOnly);
            }
        }
    }
}

fn can_dbc_decode(data: &[u8]) -> Option<String> {
    can_dbc::decode_cp1252(data).map(|c| c.into_owned())
}

fn check_fix(f: &GnssFix) {
    assert!(f.t_unix.is_finite(), "t {}", f.t_unix);
    assert!((-90.0..=90.0).contains(&f.lat_deg), "lat {}", f.lat_deg);
    assert!((-180.0..=180.0).contains(&f.lon_deg), "lon {}", f.lon_deg);
    for v in [
        f.alt_msl_m,
        f.alt_hae_m,
        f.geoid_sep_m,
        f.hdop,
        f.speed_mps,
        f.course_deg,
        f.heading_deg,
        f.sigma_lat_m,
        f.sigma_lon_m,
        f.sigma_alt_m,
    ]
    .into_iter()
    .flatten()
    {
        assert!(v.is_finite(), "{f:?}");
    }
}

/// NMEA 0183: the log reader (bounded lines, with and without a date for GGA-only logs) and the
/// line parser with checksums required; every fix is finite and on the globe.
pub fn nmea(data: &[u8]) {
    for date in [None, chrono::NaiveDate::from_ymd_opt(2018, 8, 2)] {
        let mut r = NmeaLogReader::new(Cursor::new(data), date);
        while let Ok(Some(f)) = r.next_fix() {
            check_fix(&f);
        }
    }
    let mut p = NmeaParser::new(None).require_checksum(true);
    for line in data.split(|&b| b == b'\n') {
        if let Some(f) = p.push_line_bytes(line) {
            check_fix(&f);
        }
    }
    if let Some(f) = p.finish() {
        check_fix(&f);
    }
}

/// A vehicle profile (relative DBC paths resolve in `config/vehicles/`, so the fuzzer can name
/// the shipped DBCs); a profile that loads builds its decoder and decodes frames from the input.
pub fn profile(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let base = repo().join("config/vehicles");
    let Ok(p) = canav::vehicle::VehicleProfile::parse(text, &base) else {
        return;
    };
    let _ = p.accel_lon_gravity();
    let Ok(mut dec) = canav::vehicle::VehicleDecoder::new(&p) else {
        return;
    };
    let mut events = Vec::new();
    for (k, chunk) in data.chunks(8).enumerate().take(256) {
        for b in &p.buses {
            let id = u32::from(chunk[0]) << 3 | u32::from(*chunk.last().unwrap_or(&0)) & 7;
            let Some(f) = canav::bus::CanFrame::new(
                k as f64 * 0.01,
                b.name.as_str().into(),
                id & 0x7FF,
                false,
                canav::bus::FrameKind::Classic,
                chunk,
            ) else {
                continue;
            };
            dec.decode(&f, &mut events);
        }
    }
    dec.finish(&mut events);
    for ev in &events {
        assert!(ev.t.is_finite());
    }
}

/// The service configuration (`canav.toml`), and what `canav run` derives from it first.
pub fn config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cfg) = canav::config::ServiceConfig::parse(text, Path::new("/nonexistent")) else {
        return;
    };
    let _ = cfg.input_timing();
}

/// A saved navigator state (`--state-in`, plain or as `canav run` wraps it). One that loads
/// must save back to the same text, load again, and drive both engines without harm.
pub fn state(data: &[u8]) {
    let Ok(st) = canav::service::state::parse_nav_state(data) else {
        return;
    };
    let text = serde_json::to_string(&st).expect("a loaded state serializes");
    let again = canav::service::state::parse_nav_state(text.as_bytes())
        .unwrap_or_else(|e| panic!("saved state does not load back: {e}\n{text}"));
    let text2 = serde_json::to_string(&again).expect("serializes");
    assert_eq!(text, text2, "state does not round-trip");
    for system in [SystemKind::MagRissGnss, SystemKind::FosRadRissGnss] {
        let mut nav = Pipeline::new(NavConfig {
            system,
            ..NavConfig::default()
        });
        nav.restore(st.clone());
        let mut out: Vec<Solution> = Vec::new();
        for ev in drive(3.0) {
            nav.push(&ev, &mut out);
        }
        for s in &out {
            assert!(s.lat_deg.is_finite() && s.lon_deg.is_finite(), "{s:?}");
        }
        let saved = nav.persistent_state();
        if let Err(e) = saved.validate() {
            panic!("the navigator produced a state it would refuse: {e}");
        }
    }
}

/// A few seconds of straight driving at 10 m/s with 1 Hz GNSS, enough to initialize.
fn drive(seconds: f64) -> Vec<Event> {
    let t0 = 1.5e9;
    let mut evs = Vec::new();
    let n = (seconds * 50.0) as usize;
    for k in 0..=n {
        let t = t0 + k as f64 * 0.02;
        evs.push(Event {
            t,
            m: Measurement::WheelSpeeds([Some(10.0); 4]),
        });
        evs.push(Event {
            t,
            m: Measurement::YawRate(0.0),
        });
        evs.push(Event {
            t,
            m: Measurement::AccelLon(0.0),
        });
        if k % 50 == 0 {
            let dt = t - t0;
            evs.push(Event {
                t,
                m: Measurement::gnss(GnssFix {
                    t_unix: t,
                    lat_deg: 37.0 + dt * 10.0 / 111_000.0,
                    lon_deg: -122.0,
                    alt_msl_m: Some(10.0),
                    alt_hae_m: None,
                    geoid_sep_m: None,
                    mode: canav::gnss::FixMode::Fix3d,
                    quality: 1,
                    sats: Some(10),
                    hdop: Some(0.8),
                    speed_mps: Some(10.0),
                    course_deg: Some(0.0),
                    heading_deg: None,
                    sigma_lat_m: None,
                    sigma_lon_m: None,
                    sigma_alt_m: None,
                }),
            });
        }
    }
    evs
}
