//! The simulated CAN log decoded back: through `canav::dbc` the signals equal the simulator's
//! records within the DBC resolution, counters and checksums are right, and through the
//! reference vehicle profile the navigation measurements match the truth within the modelled
//! noise.

use std::path::Path;

use canav::bus::candump::CandumpReader;
use canav::dbc::Dbc;
use canav::nav::Measurement;
use canav::sim::can_out::{write_candump, yaw_accel_checksum};
use canav::sim::scenario::Scenario;
use canav::sim::sensors::RecordKind;
use canav::sim::{simulate, SimOutput};
use canav::vehicle::{VehicleDecoder, VehicleProfile};

fn crate_path(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn sim() -> (SimOutput, Vec<canav::bus::CanFrame>) {
    let s = Scenario::parse(
        "seed = 3\n[route]\ninitial_stop_s = 20.0\n[route.urban_grid]\nblocks = 8\n",
    )
    .unwrap();
    let sim = simulate(&s, None, None).unwrap();
    let dbc = Dbc::from_file(&crate_path("dbc/reference_vehicle.dbc")).unwrap();
    let mut buf = Vec::new();
    let n = write_candump(
        &sim.records,
        sim.logger_unix(0.0),
        &dbc,
        sim.stamping(),
        &mut buf,
    )
    .unwrap();
    let mut rd = CandumpReader::new(&buf[..]);
    let mut frames = Vec::new();
    while let Some(f) = rd.next_frame() {
        frames.push(f);
    }
    assert_eq!(frames.len(), n);
    assert_eq!(rd.stats().malformed, 0);
    (sim, frames)
}

#[test]
fn dbc_decoded_signals_equal_records_within_resolution() {
    let (sim, frames) = sim();
    let dbc = Dbc::from_file(&crate_path("dbc/reference_vehicle.dbc")).unwrap();
    let yaw_m = dbc.message_by_name("YAW_ACCEL").unwrap();
    let wheel_m = dbc.message_by_name("WHEEL_SPEEDS").unwrap();
    let mag_m = dbc.message_by_name("MAGNETOMETER").unwrap();
    let get = |m: &canav::dbc::Message, name: &str, d: &[u8]| {
        m.decode_signal(m.signal_index(name).unwrap(), d)
            .unwrap()
            .unwrap()
    };
    let mut yaw_frames = frames
        .iter()
        .filter(|f| f.id == yaw_m.id() && &*f.bus == "can0");
    let mut wheel_frames = frames.iter().filter(|f| f.id == wheel_m.id());
    let mut mag_frames = frames.iter().filter(|f| f.id == mag_m.id());
    let mut counter = None;
    let (mut ny, mut nw, mut nm) = (0, 0, 0);
    let mut last_t = f64::NEG_INFINITY;
    for f in &frames {
        assert!(f.t >= last_t, "frames out of order");
        last_t = f.t;
    }
    for r in &sim.records {
        match &r.kind {
            RecordKind::YawAccel {
                yaw_dps,
                lon_mps2,
                lat_mps2,
            } => {
                let f = yaw_frames.next().unwrap();
                let d = f.data();
                assert!((f.t - (sim.start_unix + r.t)).abs() < 0.01);
                assert!(
                    (get(yaw_m, "YAW_RATE", d) - yaw_dps.clamp(-327.68, 327.67)).abs()
                        <= 0.005 + 1e-9
                );
                assert!((get(yaw_m, "ACCEL_LON", d) - lon_mps2).abs() <= 0.0005 + 1e-9);
                assert!((get(yaw_m, "ACCEL_LAT", d) - lat_mps2).abs() <= 0.0005 + 1e-9);
                assert_eq!(d[7], yaw_accel_checksum(d));
                let c = get(yaw_m, "YAW_ACCEL_COUNTER", d) as u32;
                if let Some(p) = counter {
                    assert_eq!(c, (p + 1) % 16);
                }
                counter = Some(c);
                ny += 1;
            }
            RecordKind::Wheels { kph, .. } => {
                let d = wheel_frames.next().unwrap().data();
                for (i, n) in ["WHL_SPD_FL", "WHL_SPD_FR", "WHL_SPD_RL", "WHL_SPD_RR"]
                    .iter()
                    .enumerate()
                {
                    assert!((get(wheel_m, n, d) - kph[i]).abs() <= 0.005 + 1e-9);
                }
                nw += 1;
            }
            RecordKind::Mag { x_ut, y_ut, z_ut } => {
                let d = mag_frames.next().unwrap().data();
                for (n, v) in [("MAG_X", x_ut), ("MAG_Y", y_ut), ("MAG_Z", z_ut)] {
                    assert!((get(mag_m, n, d) - v).abs() <= 0.005 + 1e-9);
                }
                nm += 1;
            }
            _ => {}
        }
    }
    assert!(ny > 1000 && nw > 500 && nm > 500);
    // Radar: 1 header + 16 slots per cycle on can1.
    let can1 = frames.iter().filter(|f| &*f.bus == "can1").count();
    let cycles = sim
        .records
        .iter()
        .filter(|r| matches!(r.kind, RecordKind::Radar(_)))
        .count();
    assert_eq!(can1, cycles * 17);
}

#[test]
fn profile_decoded_measurements_match_truth_within_noise() {
    let (sim, frames) = sim();
    let profile = VehicleProfile::from_file(&crate_path("config/vehicles/reference.toml")).unwrap();
    let mut dec = VehicleDecoder::new(&profile).unwrap();
    let mut events = Vec::new();
    for f in &frames {
        dec.decode(f, &mut events);
    }
    dec.finish(&mut events);
    let truth_at = |t: f64| {
        let k = (((t - sim.start_unix) * 200.0).floor() as usize).min(sim.truth.len() - 1);
        &sim.truth[k]
    };
    let g = &sim.sensors.gyro;
    let arw = g.arw_dph / 60.0 * g.rate_hz.sqrt();
    let (mut res, mut wheel_n, mut lead_n) = (Vec::new(), 0, 0);
    for ev in &events {
        let s = truth_at(ev.t);
        match &ev.m {
            Measurement::YawRate(w) => {
                let expect = s.omega_ib_b[2].to_degrees() * (1.0 + sim.imu.gyro_scale)
                    + sim.imu.gyro_bias_dps;
                res.push(w.to_degrees() - expect);
            }
            Measurement::WheelSpeeds(ws) if s.speed_mps > 1.0 && s.kappa == 0.0 => {
                let rl = ws[2].unwrap();
                let expect = s.speed_mps * sim.wheel_scale[2];
                // Latency 20 ms × max accel 2.5 m/s² + noise.
                assert!(
                    (rl - expect).abs() < 0.06 + 5.0 * sim.sensors.wheel.noise_kph / 3.6,
                    "{rl} vs {expect}"
                );
                wheel_n += 1;
            }
            Measurement::Radar(ts) => {
                for t in ts.iter().filter(|t| t.valid && t.range_m > 0.0) {
                    assert!(t.range_m < sim.scenario.radar.max_range_m + 1.0);
                    lead_n += 1;
                }
            }
            _ => {}
        }
    }
    let n = res.len() as f64;
    let mean = res.iter().sum::<f64>() / n;
    let sd = (res.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(n > 1000.0);
    assert!(
        mean.abs() < 4.0 * g.bias_instability_dps + 0.02,
        "mean {mean}"
    );
    assert!(
        sd < 1.1 * (arw * arw + g.bias_instability_dps.powi(2)).sqrt() && sd > 0.9 * arw,
        "sd {sd}"
    );
    assert!(wheel_n > 300 && lead_n > 100, "{wheel_n} {lead_n}");
}
