//! Vehicle profiles against their DBCs and, where we have one, a real log.
//!
//! - Every shipped profile loads and resolves against its DBC files.
//! - Garbage profiles give a clear error, never a panic.
//! - The Honda Civic log (GPL-3, read from shared/ when present, skipped otherwise) decodes
//!   into plausible measurements, and its sign conventions hold physically: the KINEMATICS
//!   lateral acceleration, mapped right-positive, must agree with −v·ω from the rear wheels.

use crate::common::{root, shared_or_skip};

use std::path::Path;

use canav::bus::candump::read_candump_file;
use canav::nav::{Event, Measurement};
use canav::vehicle::{VehicleDecoder, VehicleProfile};

#[test]
fn every_shipped_profile_resolves_against_its_dbcs() {
    let dir = root().join("config/vehicles");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let profile =
            VehicleProfile::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        VehicleDecoder::new(&profile).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        n += 1;
    }
    assert!(
        n >= 3,
        "expected the RAV4, Honda and reference profiles, found {n}"
    );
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
        let err = VehicleProfile::parse(text, &base)
            .expect_err(text)
            .to_string();
        assert!(
            err.contains(want),
            "profile {text:?}: error {err:?} should mention {want:?}"
        );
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
        let err = VehicleDecoder::new(&p)
            .err()
            .expect("must fail")
            .to_string();
        assert!(
            err.contains(want),
            "{sig}: error {err:?} should mention {want:?}"
        );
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
fn honda_civic_log_decodes_with_physical_conventions_requires_shared() {
    let Some(log) =
        shared_or_skip("fixtures/can/honda_civic_2019_typer_turnonanddrive.candump.log")
    else {
        return;
    };
    let (events, dec) = decode_all(
        &root().join("config/vehicles/honda_civic_hatchback_2017.toml"),
        &log,
    );
    let st = dec.stats();
    let bus = &st.buses["can0"];
    // Counts from cantools on the same log (tests/data/cantools/honda_real_stats.json): 28,835
    // frames of which 16,032 have an id the DBC defines.
    assert_eq!(
        (bus.frames, bus.decoded, bus.unknown_id),
        (28_835, 16_032, 12_803),
        "{bus:?}"
    );
    assert_eq!(
        bus.rejected.values().sum::<u64>(),
        0,
        "no Honda frame should be rejected: {bus:?}"
    );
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
                let w: Vec<f64> = w
                    .iter()
                    .map(|x| x.expect("all four wheels mapped"))
                    .collect();
                let mean = w.iter().sum::<f64>() / 4.0;
                max_speed = max_speed.max(mean);
                assert!(
                    w.iter().all(|x| (0.0..=15.0 / 3.6).contains(x)),
                    "wheel speeds 0-15 km/h: {w:?}"
                );
                if mean > 1.0 {
                    assert!(
                        w.iter().all(|x| (x - mean).abs() < 1.5 / 3.6),
                        "wheels consistent: {w:?}"
                    );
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
    assert!(
        total >= 20,
        "the drive has turns: {total} samples with |v*omega| > 0.3"
    );
    assert!(
        agree as f64 >= 0.8 * total as f64,
        "lateral accel sign vs -v*omega: {agree}/{total}"
    );
}

/// Radar track frames of one cycle become one `Radar` event with the valid targets, also when
/// the radar sends only its occupied slots (the cycle then ends by the time gap).
#[test]
fn radar_cycles_are_assembled_from_track_frames() {
    use canav::bus::{CanFrame, FrameKind};
    use canav::dbc::Dbc;
    let p = VehicleProfile::from_file(&root().join("config/vehicles/reference.toml")).unwrap();
    let mut dec = VehicleDecoder::new(&p).unwrap();
    let dbc = Dbc::from_file(&root().join("dbc/reference_vehicle.dbc")).unwrap();
    let track = dbc.message_by_name("RADAR_TRACK").unwrap();
    let wheels = dbc.message_by_name("WHEEL_SPEEDS").unwrap();
    let can1: std::sync::Arc<str> = "can1".into();
    let can0: std::sync::Arc<str> = "can0".into();
    let mk_track = |t: f64, slot: f64, dist: f64, valid: f64| {
        let data = track
            .encode(&[
                ("TRACK_ID", slot),
                ("TRACK_VALID", valid),
                ("TRACK_DIST", dist),
                ("TRACK_REL_SPEED", -0.5),
                ("TRACK_LAT_OFFSET", 0.4),
                ("TRACK_SCORE", 80.0),
            ])
            .unwrap();
        CanFrame::new(
            t,
            can1.clone(),
            track.id(),
            false,
            FrameKind::Classic,
            &data,
        )
        .unwrap()
    };
    let wheel = |t: f64| {
        let data = wheels
            .encode(&[
                ("WHL_SPD_FL", 36.0),
                ("WHL_SPD_FR", 36.0),
                ("WHL_SPD_RL", 36.0),
                ("WHL_SPD_RR", 36.0),
            ])
            .unwrap();
        CanFrame::new(
            t,
            can0.clone(),
            wheels.id(),
            false,
            FrameKind::Classic,
            &data,
        )
        .unwrap()
    };
    let mut events = Vec::new();
    // Cycle 1: slots 2 and 5 occupied, slot 7 sent but empty.
    for f in [
        mk_track(10.000, 2.0, 25.0, 1.0),
        mk_track(10.001, 5.0, 60.0, 1.0),
        mk_track(10.002, 7.0, 0.0, 0.0),
    ] {
        dec.decode(&f, &mut events);
    }
    assert!(events.is_empty(), "the cycle is still open: {events:?}");
    dec.decode(&wheel(10.010), &mut events);
    assert_eq!(events.len(), 1, "{events:?}");
    dec.decode(&wheel(10.040), &mut events);
    let radar: Vec<_> = events
        .iter()
        .filter_map(|e| match &e.m {
            Measurement::Radar(r) => Some((e.t, r.clone())),
            _ => None,
        })
        .collect();
    assert_eq!(radar.len(), 1, "one cycle: {events:?}");
    let (t, targets) = &radar[0];
    // The cycle's time is its last track frame, moved forward only as far as needed to keep
    // the event stream in time order (a wheel frame at 10.010 was emitted before it closed).
    assert!((10.002..=10.010 + 1e-9).contains(t), "cycle time {t}");
    assert_eq!(targets.iter().map(|x| x.id).collect::<Vec<_>>(), vec![2, 5]);
    assert!((targets[0].range_m - 25.0).abs() < 0.05 && (targets[1].range_m - 60.0).abs() < 0.05);
    assert!(
        (targets[0].lateral_m - 0.4).abs() < 0.02
            && targets[0]
                .rel_speed_mps
                .is_some_and(|v| (v + 0.5).abs() < 0.05)
    );
    assert_eq!(targets[0].score, Some(80.0));
    // Cycle 2 ends because slot 2 repeats, not by the gap.
    events.clear();
    dec.decode(&mk_track(10.100, 2.0, 24.0, 1.0), &mut events);
    dec.decode(&mk_track(10.101, 2.0, 23.9, 1.0), &mut events);
    let n = events
        .iter()
        .filter(|e| matches!(e.m, Measurement::Radar(_)))
        .count();
    assert_eq!(n, 1, "a repeated slot closes the cycle: {events:?}");
}

/// The kernel filter canav's receive sockets ask for (`VehicleDecoder::routed_ids`) must not
/// change what the decoder makes of a real drive: decoding only the routed frames gives exactly
/// the events of decoding every frame, while about half the drive's frames are left out.
#[test]
fn routed_ids_keep_every_event_of_the_real_rav4_drive_requires_shared() {
    let Some(log) = shared_or_skip("fixtures/real/rav4_comma2k19/rav4.candump.log") else {
        return;
    };
    let profile = root().join("config/vehicles/toyota_rav4_2017.toml");
    let (all_events, dec) = decode_all(&profile, &log);
    let routed: Vec<(String, Vec<(u32, bool)>)> = dec
        .bus_names()
        .map(|b| (b.to_string(), dec.routed_ids(b).unwrap()))
        .collect();
    assert!(dec.routed_ids("no-such-bus").is_none());
    let mut filtered = VehicleDecoder::new(&VehicleProfile::from_file(&profile).unwrap()).unwrap();
    let (frames, _) = read_candump_file(&log).unwrap();
    let mut events = Vec::new();
    let mut kept = 0usize;
    for f in &frames {
        // A bus the profile does not declare gets no filter in canav: every frame passes.
        let pass = routed
            .iter()
            .find(|(b, _)| *b == *f.bus)
            .is_none_or(|(_, ids)| ids.binary_search(&(f.id, f.extended)).is_ok());
        if pass {
            kept += 1;
            filtered.decode(f, &mut events);
        }
    }
    filtered.finish(&mut events);
    assert!(!all_events.is_empty());
    assert!(
        events == all_events,
        "{} events from the routed frames, {} from all",
        events.len(),
        all_events.len()
    );
    eprintln!(
        "routed ids keep {kept} of {} frames: {routed:?}",
        frames.len()
    );
    // Measured: 50,901 of 98,800 (can0: 4 ids of its powertrain traffic; can1: the radar's 32
    // track slots, nearly all of that bus).
    assert!(
        kept * 100 < frames.len() * 55,
        "the filter keeps {kept} of {} frames",
        frames.len()
    );
}
