//! Encodes the simulator's sensor records into the frames a real car sends, through that
//! car's own DBCs, with the signal names and signs of the fixed table in
//! [`super::car_conventions`] (never a vehicle profile's): powertrain on `can0`, ACC radar on
//! `can1`, one candump `-L` log as the car's logger writes it.
//!
//! Values are saturated at what the signal's bits can hold (the RAV4 DBCs' declared ranges are
//! placeholders such as `[0|65535]` for a signed m/s² value); quantization is the DBC's
//! (rounding to the nearest raw step). Toyota checksums (byte sum + id + length) are filled.

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;
use std::sync::Arc;

use crate::bus::{candump::write_frame, CanFrame, FrameKind};
use crate::dbc::{Dbc, Message, RangeCheck};

use super::can_out::{Stamper, Stamping};
use super::car_conventions::CarTable;
use super::sensors::{Record, RecordKind};
use super::SimError;

/// A message of one of the car's DBCs with named signal indices.
struct Msg<'a> {
    m: &'a Message,
    idx: HashMap<&'static str, usize>,
}

impl<'a> Msg<'a> {
    fn new(dbc: &'a Dbc, name: &str, signals: &[&'static str]) -> Result<Self, SimError> {
        let m = dbc
            .message_by_name(name)
            .ok_or_else(|| SimError::Dbc(format!("message {name} missing")))?;
        let mut idx = HashMap::new();
        for s in signals {
            let i = m
                .signal_index(s)
                .ok_or_else(|| SimError::Dbc(format!("signal {name}.{s} missing")))?;
            idx.insert(*s, i);
        }
        Ok(Self { m, idx })
    }

    /// Frame payload with `values` (physical), saturated at the raw range of each signal.
    fn encode(&self, values: &[(&'static str, f64)]) -> Result<Vec<u8>, SimError> {
        let sigs = self.m.signals();
        let mut vals = Vec::with_capacity(values.len());
        for (name, v) in values {
            let i = self.idx[name];
            let s = &sigs[i];
            let n = f64::from(s.size());
            let (raw_lo, raw_hi) = if s.is_signed() {
                (-(2f64.powf(n - 1.0)), 2f64.powf(n - 1.0) - 1.0)
            } else {
                (0.0, 2f64.powf(n) - 1.0)
            };
            let (a, b) = (
                s.offset() + s.factor() * raw_lo,
                s.offset() + s.factor() * raw_hi,
            );
            vals.push((i, v.clamp(a.min(b), a.max(b))));
        }
        let mut buf = vec![0u8; self.m.size()];
        self.m
            .encode_with(&vals, &mut buf, RangeCheck::RawOnly)
            .map_err(|e| SimError::Dbc(e.to_string()))?;
        Ok(buf)
    }
}

/// Toyota's checksum in the last byte: sum of the other bytes, the id's two bytes and the
/// length, modulo 256 (openpilot's `toyota_checksum`).
pub fn toyota_checksum(id: u32, data: &[u8]) -> u8 {
    let n = data.len();
    let mut s = (id & 0xff) + ((id >> 8) & 0xff) + n as u32;
    for b in &data[..n.saturating_sub(1)] {
        s += u32::from(*b);
    }
    (s & 0xff) as u8
}

/// Loads the car's two DBCs from the repository root `root`.
pub fn load_dbcs(car: &CarTable, root: &Path) -> Result<(Dbc, Dbc), SimError> {
    let load = |rel: &str| {
        let p = root.join(rel);
        Dbc::from_file(&p).map_err(|e| SimError::Dbc(format!("{}: {e}", p.display())))
    };
    Ok((load(car.powertrain_dbc)?, load(car.radar_dbc)?))
}

/// Encodes every record as `car`'s frames, `start_unix` = logger time of scenario time 0;
/// returns the number of frames written.
pub fn write_candump_car(
    records: &[Record],
    start_unix: f64,
    car: &CarTable,
    dbcs: &(Dbc, Dbc),
    stamping: Stamping,
    w: &mut impl Write,
) -> Result<usize, SimError> {
    let (pt, adas) = dbcs;
    let same_msg = car.yaw_rate.message == car.accel_lat.message;
    let yaw = if same_msg {
        Msg::new(
            pt,
            car.yaw_rate.message,
            &[car.yaw_rate.signal, car.accel_lat.signal],
        )?
    } else {
        Msg::new(pt, car.yaw_rate.message, &[car.yaw_rate.signal])?
    };
    let lat = Msg::new(pt, car.accel_lat.message, &[car.accel_lat.signal])?;
    let lon = Msg::new(pt, car.accel_lon.message, &[car.accel_lon.signal])?;
    let wheels = Msg::new(pt, car.wheel_message, &car.wheels)?;
    let speed = Msg::new(pt, car.speed.message, &[car.speed.signal])?;
    let gear = Msg::new(pt, car.gear.0, &[car.gear.1])?;
    let r = &car.radar;
    let mut tracks = Vec::new();
    let mut scores = Vec::new();
    for i in 0..r.slots {
        let a = r.track_message.replace("{i}", &i.to_string());
        let b = r.score_message.replace("{i}", &i.to_string());
        tracks.push(Msg::new(
            adas,
            &a,
            &[
                r.range,
                r.lateral,
                r.rel_speed,
                r.valid,
                r.new_track,
                r.counter,
            ],
        )?);
        // TRACK_B carries its own COUNTER too (real drive: it advances by one per cycle, and
        // canav's counter check refuses a constant one).
        scores.push(Msg::new(adas, &b, &[r.score, r.counter])?);
    }
    let can0: Arc<str> = Arc::from("can0");
    let can1: Arc<str> = Arc::from("can1");
    let mut stamper = Stamper::new(stamping);
    let mut frames: Vec<CanFrame> = Vec::with_capacity(records.len() * 2);
    let mut emit = |t: f64, bus: &Arc<str>, m: &Message, mut data: Vec<u8>, sum: bool| {
        if sum {
            if let Some(last) = data.len().checked_sub(1) {
                data[last] = toyota_checksum(m.id(), &data);
            }
        }
        let t = stamper.stamp(t, u8::from(&**bus == "can1"), m.id());
        let t = (t * 1e6).round() / 1e6;
        CanFrame::new(
            t,
            bus.clone(),
            m.id(),
            m.extended(),
            FrameKind::Classic,
            &data,
        )
        .map(|f| frames.push(f))
        .ok_or_else(|| SimError::Dbc(format!("{} does not fit a classic frame", m.name())))
    };
    let (mut n_yaw, mut n_wheel) = (0u32, 0u32);
    let mut next_gear_t = f64::NEG_INFINITY;
    let mut new_slot = [true; 64];
    let mut radar_counter = 0u32;
    for rec in records {
        let t0 = start_unix + rec.t;
        match &rec.kind {
            RecordKind::YawAccel {
                yaw_dps,
                lon_mps2,
                lat_mps2,
            } => {
                let y = (car.yaw_rate.signal, car.yaw_rate.sign * yaw_dps);
                let l = (car.accel_lat.signal, car.accel_lat.sign * lat_mps2);
                if same_msg {
                    emit(t0 + 0.0008, &can0, yaw.m, yaw.encode(&[y, l])?, false)?;
                } else {
                    emit(t0 + 0.0008, &can0, yaw.m, yaw.encode(&[y])?, false)?;
                    emit(t0 + 0.0009, &can0, lat.m, lat.encode(&[l])?, false)?;
                }
                if n_yaw % car.accel_lon_divider.max(1) == 0 {
                    let d = lon.encode(&[(car.accel_lon.signal, car.accel_lon.sign * lon_mps2)])?;
                    emit(t0 + 0.0011, &can0, lon.m, d, false)?;
                }
                n_yaw += 1;
                if rec.t >= next_gear_t {
                    next_gear_t = rec.t + car.gear.3;
                    let d = gear.encode(&[(car.gear.1, car.gear.2)])?;
                    emit(t0 + 0.0041, &can0, gear.m, d, false)?;
                }
            }
            RecordKind::Wheels { kph, vehicle_kph } => {
                let v: Vec<(&'static str, f64)> = car
                    .wheels
                    .iter()
                    .copied()
                    .zip(kph.iter().copied())
                    .collect();
                emit(t0 + 0.0021, &can0, wheels.m, wheels.encode(&v)?, false)?;
                if n_wheel % car.speed_divider.max(1) == 0 {
                    let d = speed.encode(&[(car.speed.signal, car.speed.sign * vehicle_kph)])?;
                    emit(t0 + 0.0024, &can0, speed.m, d, true)?;
                }
                n_wheel += 1;
            }
            RecordKind::Radar(tr) => {
                let cnt = f64::from(radar_counter % 256);
                radar_counter += 1;
                // The real RAV4 sends the first half of its slots in order and the second half
                // backwards (0-7, then 15 down to 8; can1 of the comma2k19 drive), all with
                // the scan's COUNTER: the decoder must group by the counter, not end a cycle at
                // the highest slot.
                let half = r.slots / 2;
                let order = (0..half).chain((half..r.slots).rev());
                for (k, slot) in order.enumerate() {
                    let i = usize::from(slot);
                    let t = t0 + 0.0030 + 0.00025 * (2 * k + 1) as f64;
                    let vals = match tr.iter().find(|x| x.slot == slot) {
                        Some(x) => {
                            let nt = if new_slot[i] { 1.0 } else { 0.0 };
                            new_slot[i] = false;
                            [
                                (r.range, x.dist_m),
                                (r.lateral, r.lateral_sign * x.lat_m),
                                (r.rel_speed, r.rel_speed_sign * x.rel_speed_mps),
                                (r.valid, if x.valid { 1.0 } else { 0.0 }),
                                (r.new_track, nt),
                                (r.counter, cnt),
                            ]
                        }
                        None => {
                            new_slot[i] = true;
                            [
                                (r.range, r.empty_range_m),
                                (r.lateral, 0.0),
                                (r.rel_speed, 0.0),
                                (r.valid, 0.0),
                                (r.new_track, 0.0),
                                (r.counter, cnt),
                            ]
                        }
                    };
                    emit(t, &can1, tracks[i].m, tracks[i].encode(&vals)?, true)?;
                    let score = tr
                        .iter()
                        .find(|x| x.slot == slot)
                        .map(|x| x.score.round())
                        .unwrap_or(0.0);
                    let d = scores[i].encode(&[(r.score, score), (r.counter, cnt)])?;
                    emit(t + 0.00025, &can1, scores[i].m, d, true)?;
                }
            }
            // The car has no magnetometer or compass on its buses.
            RecordKind::Mag { .. } | RecordKind::Compass { .. } => {}
        }
    }
    frames.sort_by(|a, b| a.t.total_cmp(&b.t));
    let io = |e: std::io::Error| SimError::Io("can.candump.log".into(), e);
    for f in &frames {
        write_frame(w, f).map_err(io)?;
    }
    Ok(frames.len())
}
