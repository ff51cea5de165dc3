//! A small generated test drive for the vcan test when `data/sample/` is absent: the
//! navigator's deterministic drive generator (`nav::testgen`), encoded into the reference
//! vehicle's CAN frames (dbc/reference_vehicle.dbc, bus can0) as a candump log, and its GNSS
//! fixes written as GGA+RMC sentences as an NMEA log, both on the same UTC time base.
#![allow(dead_code)]

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use canav::bus::{CanFrame, FrameKind};
use canav::dbc::Dbc;
use canav::nav::earth::Geodetic;
use canav::nav::testgen::{generate, seg, SensorSpec};
use canav::nav::Measurement;

use super::support::{nmea, nmea_coord};

/// 2024-05-01 00:00:00 UTC.
const DAY0_UNIX: f64 = 1_714_521_600.0;

fn nmea_time(t_unix: f64) -> (String, String) {
    let sod = (t_unix - DAY0_UNIX).rem_euclid(86_400.0);
    let h = (sod / 3600.0).floor();
    let m = ((sod - h * 3600.0) / 60.0).floor();
    let s = sod - h * 3600.0 - m * 60.0;
    (
        format!("{:02}{:02}{:05.2}", h as u32, m as u32, s),
        "010524".into(),
    )
}

/// Writes `can.candump.log` and `gnss.nmea` into `dir`; returns their paths.
pub fn write_drive(dir: &Path, seconds: f64) -> (PathBuf, PathBuf) {
    let t0 = DAY0_UNIX + 10.0 * 3600.0;
    let start = Geodetic {
        lat_rad: 45.5017f64.to_radians(),
        lon_rad: (-73.5673f64).to_radians(),
        height_m: 50.0,
    };
    // Speed up and slow down for at most 10 s each (5 -> 15 -> 10 m/s), cruise in a turn in
    // between, so a long drive stays at road speeds.
    let ramp = (seconds / 3.0).min(10.0);
    let segs = [
        seg(ramp, 1.0, 0.0),
        seg(seconds - 2.0 * ramp, 0.0, 6.0),
        seg(ramp, -0.5, -3.0),
    ];
    let drive = generate(
        7,
        t0,
        start,
        30f64.to_radians(),
        5.0,
        &segs,
        &SensorSpec::esc_car(),
    );

    let dbc =
        Dbc::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/reference_vehicle.dbc"))
            .unwrap();
    let wheels = dbc.message_by_name("WHEEL_SPEEDS").unwrap();
    let vspeed = dbc.message_by_name("VEHICLE_SPEED").unwrap();
    let imu = dbc.message_by_name("YAW_ACCEL").unwrap();
    let bus: Arc<str> = Arc::from("can0");
    let can_path = dir.join("can.candump.log");
    let nmea_path = dir.join("gnss.nmea");
    let mut frames: Vec<CanFrame> = Vec::new();
    let mut gnss = BufWriter::new(File::create(&nmea_path).unwrap());
    let (mut accel_lon, mut accel_lat, mut counter) = (0.0, 0.0, 0u8);
    let kmh = |v: Option<f64>| v.unwrap_or(0.0).max(0.0) * 3.6;
    for ev in &drive.events {
        let frame = match &ev.m {
            Measurement::AccelLon(a) => {
                accel_lon = *a;
                None
            }
            Measurement::AccelLat(a) => {
                accel_lat = *a;
                None
            }
            Measurement::YawRate(w) => {
                let mut data = imu
                    .encode(&[
                        ("YAW_RATE", w.to_degrees()),
                        ("ACCEL_LON", accel_lon),
                        ("ACCEL_LAT", accel_lat),
                        ("YAW_ACCEL_COUNTER", f64::from(counter)),
                    ])
                    .unwrap();
                counter = (counter + 1) % 16;
                data[7] = data[..7].iter().fold(0, |a, b| a ^ b);
                Some((imu.id(), data))
            }
            Measurement::WheelSpeeds(ws) => {
                let data = wheels
                    .encode(&[
                        ("WHL_SPD_FL", kmh(ws[0])),
                        ("WHL_SPD_FR", kmh(ws[1])),
                        ("WHL_SPD_RL", kmh(ws[2])),
                        ("WHL_SPD_RR", kmh(ws[3])),
                    ])
                    .unwrap();
                // The vehicle reference speed: mean of the rear wheels, in the same cycle.
                let v = (kmh(ws[2]) + kmh(ws[3])) / 2.0;
                let vs = vspeed.encode(&[("VEH_SPEED", v)]).unwrap();
                frames.push(
                    CanFrame::new(
                        ev.t + 0.0005,
                        bus.clone(),
                        vspeed.id(),
                        false,
                        FrameKind::Classic,
                        &vs,
                    )
                    .unwrap(),
                );
                Some((wheels.id(), data))
            }
            Measurement::Gnss(fix) => {
                let (t, d) = nmea_time(fix.t_unix);
                let (la, lo) = (
                    nmea_coord(fix.lat_deg, true),
                    nmea_coord(fix.lon_deg, false),
                );
                let alt = fix.alt_msl_m.unwrap_or(50.0);
                let kn = fix.speed_mps.unwrap_or(0.0) / 0.514_444;
                let cog = fix.course_deg.unwrap_or(0.0);
                writeln!(
                    gnss,
                    "{}\r",
                    nmea(&format!("GPGGA,{t},{la},{lo},1,10,0.9,{alt:.2},M,0.0,M,,"))
                )
                .unwrap();
                writeln!(
                    gnss,
                    "{}\r",
                    nmea(&format!("GPRMC,{t},A,{la},{lo},{kn:.3},{cog:.2},{d},,,A"))
                )
                .unwrap();
                None
            }
            _ => None,
        };
        if let Some((id, data)) = frame {
            frames.push(
                CanFrame::new(ev.t, bus.clone(), id, false, FrameKind::Classic, &data).unwrap(),
            );
        }
    }
    frames.sort_by(|a, b| a.t.total_cmp(&b.t));
    let mut can = BufWriter::new(File::create(&can_path).unwrap());
    for f in &frames {
        canav::bus::candump::write_frame(&mut can, f).unwrap();
    }
    can.flush().unwrap();
    gnss.flush().unwrap();
    (can_path, nmea_path)
}
