//! A RAV4-like drive through the Toyota RAV4 2017 profile, against simulated truth.
//!
//! There is no public RAV4 log with GNSS, so the test makes one: `canav sim` drives
//! `config/scenarios/esc_highway.toml` (ESC-grade sensors, 10 Hz consumer GNSS, 15–20 m/s), its
//! reference-vehicle frames are decoded, and every measurement is re-encoded into the frames a
//! RAV4 sends, through the opendbc RAV4 DBCs: WHEEL_SPEEDS (0.01 km/h, −67.67 km/h offset),
//! KINEMATICS (yaw rate 0.244 °/s steps with the DBC's −125 offset, ISO left-positive lateral
//! acceleration), ACCELEROMETER, and the ACC radar's TRACK_A_i/TRACK_B_i on a second bus and a
//! second log file. The replay with `config/vehicles/toyota_rav4_2017.toml` must then
//! - decode every frame (none rejected) and find the profile's sign conventions consistent;
//! - meet the real-car target: 2D error ≤ 2 m (max) through each 30 s outage that
//!   follows GNSS, and ≤ 1 m RMSE while GNSS is present.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::Command;

use canav::bus::candump::{read_candump_file, write_frame};
use canav::bus::{CanFrame, FrameKind};
use canav::dbc::{Dbc, Message, RangeCheck};
use canav::nav::{Measurement, NavConfig, SystemKind};
use canav::replay::{run_replay, Outage, ReplayInput};
use canav::sim::eval;
use canav::vehicle::{VehicleDecoder, VehicleProfile};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

struct Encoder<'a> {
    msg: &'a Message,
    idx: Vec<usize>,
}

impl<'a> Encoder<'a> {
    fn new(dbc: &'a Dbc, name: &str, signals: &[&str]) -> Self {
        let msg = dbc
            .message_by_name(name)
            .unwrap_or_else(|| panic!("{name} not in DBC"));
        let idx = signals
            .iter()
            .map(|s| msg.signal_index(s).unwrap_or_else(|| panic!("{name}.{s}")))
            .collect();
        Self { msg, idx }
    }

    fn frame(&self, t: f64, bus: &std::sync::Arc<str>, values: &[f64]) -> CanFrame {
        let mut buf = vec![0u8; self.msg.size()];
        let v: Vec<(usize, f64)> = self
            .idx
            .iter()
            .copied()
            .zip(values.iter().copied())
            .collect();
        // RAV4 DBC ranges are placeholders ([0|65535] for a signed m/s² value), so only the raw
        // width is enforced, as the real ECU does.
        self.msg
            .encode_with(&v, &mut buf, RangeCheck::RawOnly)
            .unwrap();
        CanFrame::new(
            t,
            bus.clone(),
            self.msg.id(),
            self.msg.extended(),
            FrameKind::Classic,
            &buf,
        )
        .unwrap()
    }
}

/// Re-encodes a reference-vehicle drive as RAV4 powertrain (can0) and radar (can1) logs.
fn retarget_to_rav4(reference_log: &Path, can0: &Path, can1: &Path) -> (usize, usize) {
    let profile =
        VehicleProfile::from_file(&root().join("config/vehicles/reference.toml")).unwrap();
    let mut dec = VehicleDecoder::new(&profile).unwrap();
    let (frames, _) = read_candump_file(reference_log).unwrap();
    let pt = Dbc::from_file(&root().join("dbc/opendbc/toyota_rav4_2017_pt_generated.dbc")).unwrap();
    let adas = Dbc::from_file(&root().join("dbc/opendbc/toyota_adas.dbc")).unwrap();
    let wheels = Encoder::new(
        &pt,
        "WHEEL_SPEEDS",
        &[
            "WHEEL_SPEED_FL",
            "WHEEL_SPEED_FR",
            "WHEEL_SPEED_RL",
            "WHEEL_SPEED_RR",
        ],
    );
    let kin = Encoder::new(&pt, "KINEMATICS", &["YAW_RATE", "ACCEL_Y"]);
    let acc = Encoder::new(&pt, "ACCELEROMETER", &["ACCEL_X"]);
    let tracks: Vec<Encoder> = (0..16)
        .map(|i| {
            Encoder::new(
                &adas,
                &format!("TRACK_A_{i}"),
                &["LONG_DIST", "LAT_DIST", "REL_SPEED", "VALID", "NEW_TRACK"],
            )
        })
        .collect();
    let scores: Vec<Encoder> = (0..16)
        .map(|i| Encoder::new(&adas, &format!("TRACK_B_{i}"), &["SCORE"]))
        .collect();
    let (b0, b1): (std::sync::Arc<str>, std::sync::Arc<str>) = ("can0".into(), "can1".into());
    let mut w0 = BufWriter::new(std::fs::File::create(can0).unwrap());
    let mut w1 = BufWriter::new(std::fs::File::create(can1).unwrap());
    let (mut n0, mut n1) = (0, 0);
    let mut f_x = 0.0;
    let mut events = Vec::new();
    for f in &frames {
        events.clear();
        dec.decode(f, &mut events);
        for e in &events {
            let kmh = 3.6;
            let out: Vec<(bool, CanFrame)> = match &e.m {
                Measurement::WheelSpeeds(w) => {
                    let v: Vec<f64> = w.iter().map(|x| x.unwrap_or(0.0) * kmh).collect();
                    vec![(false, wheels.frame(e.t, &b0, &v))]
                }
                // The real RAV4's ACCEL_Y is right-positive (measured on the comma2k19 drive,
                // tests/it/real_rav4.rs): it carries canav's f_x unchanged.
                Measurement::YawRate(wz) => {
                    vec![(false, kin.frame(e.t, &b0, &[wz.to_degrees(), f_x]))]
                }
                Measurement::AccelLat(a) => {
                    f_x = *a;
                    vec![]
                }
                Measurement::AccelLon(a) => vec![(false, acc.frame(e.t, &b0, &[*a]))],
                Measurement::Radar(targets) => {
                    let mut v = Vec::new();
                    for slot in 0..16u16 {
                        let t = targets.iter().find(|t| t.id == slot);
                        let vals = match t {
                            Some(t) => [
                                t.range_m.min(299.0),
                                t.lateral_m,
                                t.rel_speed_mps.unwrap_or(0.0),
                                1.0,
                                0.0,
                            ],
                            None => [255.0, 0.0, 0.0, 0.0, 0.0],
                        };
                        v.push((true, tracks[slot as usize].frame(e.t, &b1, &vals)));
                        let score = t.and_then(|t| t.score).unwrap_or(0.0);
                        v.push((true, scores[slot as usize].frame(e.t, &b1, &[score])));
                    }
                    v
                }
                _ => vec![],
            };
            for (radar, fr) in out {
                if radar {
                    write_frame(&mut w1, &fr).unwrap();
                    n1 += 1;
                } else {
                    write_frame(&mut w0, &fr).unwrap();
                    n0 += 1;
                }
            }
        }
    }
    w0.flush().unwrap();
    w1.flush().unwrap();
    (n0, n1)
}

#[test]
fn rav4_profile_meets_the_real_car_target_on_a_rav4_like_drive() {
    let dir = tempfile::tempdir().unwrap();
    let sim_dir = dir.path().join("sim");
    let st = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["sim", "--scenario"])
        .arg(root().join("config/scenarios/esc_highway.toml"))
        .arg("--out")
        .arg(&sim_dir)
        .status()
        .unwrap();
    assert!(st.success());
    let (can0, can1) = (
        dir.path().join("rav4_can0.log"),
        dir.path().join("rav4_can1.log"),
    );
    let (n0, n1) = retarget_to_rav4(&sim_dir.join("can.candump.log"), &can0, &can1);
    assert!(
        n0 > 50_000 && n1 > 50_000,
        "{n0} powertrain, {n1} radar frames"
    );

    let outages: Vec<Outage> = eval::read_outages(&sim_dir)
        .unwrap()
        .iter()
        .map(|o| Outage {
            start_unix: o.start_unix,
            duration_s: o.duration_s,
        })
        .collect();
    assert_eq!(outages.len(), 2);
    let input = ReplayInput {
        profile: VehicleProfile::from_file(&root().join("config/vehicles/toyota_rav4_2017.toml"))
            .unwrap(),
        can_logs: vec![can0, can1],
        nmea: Some(sim_dir.join("gnss.nmea")),
        nmea_date: None,
        outages: outages.clone(),
        nav: NavConfig {
            system: SystemKind::RissGnss,
            ..NavConfig::default()
        },
        initial_state: None,
    };
    let out = run_replay(&input, &mut (), |_, _| {}).unwrap();
    let s = &out.summary;
    for (bus, b) in &s.decoder.buses {
        assert_eq!(b.rejected.values().sum::<u64>(), 0, "{bus}: {b:?}");
        assert_eq!(b.unknown_id, 0, "{bus}: {b:?}");
        assert!(b.decoded > 50_000, "{bus}: {b:?}");
    }
    assert!(
        s.decoder.events.get("radar").copied().unwrap_or(0) > 3_000,
        "radar cycles assembled: {:?}",
        s.decoder.events
    );
    assert_eq!(
        s.conventions.yaw_rate_sign.verdict, "consistent",
        "{:?}",
        s.conventions
    );
    assert_eq!(
        s.conventions.accel_lat_sign.verdict, "consistent",
        "{:?}",
        s.conventions
    );

    let truth = eval::read_truth_csv(&sim_dir.join("truth.csv")).unwrap();
    let eval_outages: Vec<eval::Outage> = outages
        .iter()
        .map(|o| eval::Outage {
            start_unix: o.start_unix,
            duration_s: o.duration_s,
        })
        .collect();
    let report = eval::evaluate(
        "riss-gnss",
        &eval::solution_rows(&out.solutions),
        &truth,
        &eval_outages,
    )
    .unwrap();
    for (i, o) in report.outages.iter().enumerate() {
        let m = o.metrics.as_ref().expect("outage evaluated");
        eprintln!(
            "RAV4-like outage {}: RMSE {:.2} m, max {:.2} m",
            i + 1,
            m.rmse_2d_m,
            m.max_2d_m
        );
        assert!(
            m.max_2d_m <= 2.0,
            "outage {} max {:.2} m > 2 m",
            i + 1,
            m.max_2d_m
        );
    }
    let g = report.with_gnss.as_ref().unwrap();
    eprintln!(
        "RAV4-like while GNSS: RMSE {:.2} m, max {:.2} m",
        g.rmse_2d_m, g.max_2d_m
    );
    assert!(
        g.rmse_2d_m <= 1.0,
        "while-GNSS RMSE {:.2} m > 1 m",
        g.rmse_2d_m
    );
}
