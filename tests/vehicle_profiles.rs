//! Vehicle profiles against their DBCs and, where we have one, a real log.
//!
//! - Every shipped profile loads and resolves against its DBC files.
//! - Garbage profiles give a clear error, never a panic.
//! - The Honda Civic log (GPL-3, read from shared/ when present, skipped otherwise) decodes
//!   into plausible measurements, and its sign conventions hold physically: the KINEMATICS
//!   lateral acceleration, mapped right-positive, must agree with −v·ω from the rear wheels.

use std::path::{Path, PathBuf};

use canav::bus::candump::read_candump_file;
use canav::nav::{Event, Measurement};
use canav::vehicle::{VehicleDecoder, VehicleProfile};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn shared_file(rel: &str) -> Option<PathBuf> {
    let mut cands: Vec<PathBuf> = Vec::new();
    if let Ok(s) = std::env::var("CANAV_SHARED") {
        cands.push(PathBuf::from(s).join(rel));
    }
    cands.push(root().join("../shared").join(rel));
    cands.push(PathBuf::from("/work/shared").join(rel));
    cands.into_iter().find(|p| p.exists())
}

#[test]
fn every_shipped_profile_resolves_against_its_dbcs() {
    let dir = root().join("config/vehicles");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let profile = VehicleProfile::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        VehicleDecoder::new(&profile).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        n += 1;
    }
    assert!(n >= 3, "expected the RAV4, Honda and reference profiles, found {n}");
}

#[test]
fn garbage_profiles_are_clear_errors() {
    let base = root().join("config/vehicles");
    let cases: &[(&str, &str)] = &[
        ("not toml at all [[[", "not valid TOML"),
        ("[vehicle]\nname='x'\n", "missing field"),
        ("bus=[]\n[vehicle]\nname='x'\n", "at least one"),
        (
            "[vehicle]\nname='x'\n[[bus]]\nname='can0'\ndbc='../../dbc/opendbc/toyota_rav4_2017_pt_generated.dbc'\n[vehicle_speed]\nbus='can9'\nmessage='SPEED'\nsignal='SPEED'\n",
            "not declared",
        ),
        (
            "[vehicle]\nname='x'\n[[bus]]\nname='can0'\ndbc='../../dbc/opendbc/toyota_rav4_2017_pt_generated.dbc'\n[vehicle_speed]\nbus='can0'\nmessage='SPEED'\nsignal='SPEED'\nsign=2\n",
            "sign must be",
        ),
        (
            "[vehicle]\nname='x'\n[[bus]]\nname='can0'\ndbc='../../dbc/opendbc/toyota_rav4_2017_pt_generated.dbc'\n[yaw_rate]\nbus='can0'\nmessage='KINEMATICS'\nsignal='YAW_RATE'\n",
            "odometer",
        ),
    ];
    for (text, want) in cases {
        let err = VehicleProfile::parse(text, &base).expect_err(text).to_string();
        assert!(err.contains(want), "profile {text:?}: error {err:?} should mention {want:?}");
    }
    // Resolution errors: a signal or message the DBC does not have, a unit canav cannot convert.
    let resolve_cases: &[(&str, &str)] = &[
        ("message='NOPE'\nsignal='SPEED'", "not in the DBC"),
        ("message='SPEED'\nsignal='NOPE'", "not in message"),
        ("message='SPEED'\nsignal='ENCODER'", "unit"),
    ];
    for (sig, want) in resolve_cases {
        let text = format!(
            "[vehicle]\nname='x'\n[[bus]]\nname='can0'\ndbc='../../dbc/opendbc/toyota_rav4_2017_pt_generated.dbc'\n[vehicle_speed]\nbus='can0'\n{sig}\n"
        );
        let p = VehicleProfile::parse(&text, &base).unwrap();
        let err = VehicleDecoder::new(&p).err().expect("must fail").to_string();
        assert!(err.contains(want), "{sig}: error {err:?} should mention {want:?}");
    }
}

fn decode_all(profile: &Path, log: &Path) -> (Vec<Event>, VehicleDecoder) {
    let p = VehicleProfile::from_file(profile).unwrap();
    let mut dec = VehicleDecoder::new(&p).unwrap();
    let (frames, _stats) = read_candump_file(log).unwrap();
    let mut events = Vec::new();
    for f in &frames {
        dec.decode(f, &mut events);
    }
    dec.finish(&mut events);
    (events, dec)
}

#[test]
fn honda_civic_log_decodes_with_physical_conventions() {
    let Some(log) = shared_file("fixtures/can/honda_civic_2019_typer_turnonanddrive.candump.log") else {
        eprintln!("SKIPPED: Honda Civic candump log not found (set CANAV_SHARED)");
        return;
    };
    let (events, dec) = decode_all(&root().join("config/vehicles/honda_civic_hatchback_2017.toml"), &log);
    let st = dec.stats();
    let bus = &st.buses["can0"];
    // Counts from cantools on the same log (tests/data/cantools/honda_real_stats.json): 28,835
    // frames of which 16,032 have an id the DBC defines.
    assert_eq!((bus.frames, bus.decoded, bus.unknown_id), (28_835, 16_032, 12_803), "{bus:?}");
    assert_eq!(bus.rejected.values().sum::<u64>(), 0, "no Honda frame should be rejected: {bus:?}");
    // Events are time-ordered.
    assert!(events.windows(2).all(|w| w[0].t <= w[1].t));

    let mut wheels = 0;
    let mut v_od = 0.0;
    let mut omega = 0.0;
    let (mut agree, mut total) = (0, 0);
    let mut max_speed: f64 = 0.0;
    for e in &events {
        match &e.m {
            Measurement::WheelSpeeds(w) => {
                wheels += 1;
                let w: Vec<f64> = w.iter().map(|x| x.expect("all four wheels mapped")).collect();
                let mean = w.iter().sum::<f64>() / 4.0;
                max_speed = max_speed.max(mean);
                assert!(w.iter().all(|x| (0.0..=15.0 / 3.6).contains(x)), "wheel speeds 0-15 km/h: {w:?}");
                if mean > 1.0 {
                    assert!(w.iter().all(|x| (x - mean).abs() < 1.5 / 3.6), "wheels consistent: {w:?}");
                }
                v_od = mean;
            }
            Measurement::YawRate(w) => omega = *w,
            Measurement::AccelLat(f_x) => {
                let expected = -v_od * omega;
                if expected.abs() > 0.3 {
                    total += 1;
                    if f_x.signum() == expected.signum() {
                        agree += 1;
                    }
                }
            }
            _ => {}
        }
    }
    assert!(wheels > 700, "{wheels} wheel-speed events");
    assert!(max_speed > 2.0, "the car drives: max {max_speed} m/s");
    eprintln!("honda: lateral-accel sign agreement {agree}/{total}");
    assert!(total >= 20, "the drive has turns: {total} samples with |v*omega| > 0.3");
    assert!(agree as f64 >= 0.8 * total as f64, "lateral accel sign vs -v*omega: {agree}/{total}");
}
