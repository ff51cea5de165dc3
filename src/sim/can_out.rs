//! Encodes the simulator's sensor records into CAN frames through the reference DBC
//! (`dbc/reference_vehicle.dbc`) and writes them as a candump `-L` log. Chassis messages go on
//! `can0`, the radar on `can1`. Values outside a signal's declared range saturate at the range
//! limit (as the sensor would). Counters and the YAW_ACCEL checksum are filled as the DBC
//! comments document.
//!
//! Bus timing: the ECUs are not synchronized, so each message has a fixed transmit phase after
//! its sample instant (a few ms), and the radar's frames of one cycle follow each other every
//! 0.25 ms (one 8-byte frame at 500 kbit/s). A logger's stamping jitter can be added
//! ([`Stamping`]). Frames are written in timestamp order.

use std::io::Write;
use std::sync::Arc;

use crate::bus::{candump::write_frame, CanFrame, FrameKind};
use crate::dbc::{Dbc, Message};

use super::sensors::{Record, RecordKind};
use super::SimError;

/// A message of the DBC with the indices of the signals we fill, by name.
struct Msg<'a> {
    m: &'a Message,
    idx: Vec<usize>,
}

impl<'a> Msg<'a> {
    fn new(dbc: &'a Dbc, name: &str, signals: &[&str]) -> Result<Self, SimError> {
        let m = dbc
            .message_by_name(name)
            .ok_or_else(|| SimError::Dbc(format!("message {name} missing")))?;
        let idx = signals
            .iter()
            .map(|s| {
                m.signal_index(s)
                    .ok_or_else(|| SimError::Dbc(format!("signal {name}.{s} missing")))
            })
            .collect::<Result<_, _>>()?;
        Ok(Self { m, idx })
    }

    /// Encodes `values` (same order as the signal names), saturating at the declared ranges.
    fn encode(&self, values: &[f64]) -> Result<Vec<u8>, SimError> {
        let sigs = self.m.signals();
        let vals: Vec<(usize, f64)> = self
            .idx
            .iter()
            .zip(values)
            .map(|(&i, &v)| {
                let s = &sigs[i];
                let v = if s.min() < s.max() {
                    v.clamp(s.min(), s.max())
                } else {
                    v
                };
                (i, v)
            })
            .collect();
        let mut buf = vec![0u8; self.m.size()];
        self.m
            .encode_indexed(&vals, &mut buf)
            .map_err(|e| SimError::Dbc(e.to_string()))?;
        Ok(buf)
    }
}

/// How the logger stamps frames: `jitter_s` (1σ) scatters every stamp around its nominal
/// transmit time, as USB/driver batching does, while each message's frames keep their order
/// (a logger reads them from one FIFO). Zero jitter leaves the nominal times untouched.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stamping {
    pub jitter_s: f64,
    pub seed: u64,
}

/// Stream id of the timestamp jitter.
const S_JITTER: u64 = 15;

/// Applies [`Stamping`] frame by frame.
pub(crate) struct Stamper {
    jitter_s: f64,
    rng: rand_chacha::ChaCha20Rng,
    last: std::collections::HashMap<(u8, u32), f64>,
}

impl Stamper {
    pub(crate) fn new(s: Stamping) -> Self {
        Self {
            jitter_s: s.jitter_s,
            rng: super::noise::stream(s.seed, S_JITTER),
            last: Default::default(),
        }
    }

    /// The logged time of a frame of message `id` on bus number `bus` sent at `t`.
    pub(crate) fn stamp(&mut self, t: f64, bus: u8, id: u32) -> f64 {
        if self.jitter_s <= 0.0 {
            return t;
        }
        let j = self.jitter_s * super::noise::gauss(&mut self.rng);
        let last = self.last.entry((bus, id)).or_insert(f64::NEG_INFINITY);
        // 10 µs after the previous frame of the same message at the earliest.
        let t = (t + j).max(*last + 1e-5);
        *last = t;
        t
    }
}

/// XOR of payload bytes 0..6 (the YAW_ACCEL checksum).
pub fn yaw_accel_checksum(data: &[u8]) -> u8 {
    data.iter().take(7).fold(0u8, |c, b| c ^ b)
}

/// Encodes and writes every record; returns the number of frames.
pub fn write_candump(
    records: &[Record],
    start_unix: f64,
    dbc: &Dbc,
    stamping: Stamping,
    w: &mut impl Write,
) -> Result<usize, SimError> {
    let mut stamper = Stamper::new(stamping);
    let can0: Arc<str> = Arc::from("can0");
    let can1: Arc<str> = Arc::from("can1");
    let wheels = Msg::new(
        dbc,
        "WHEEL_SPEEDS",
        &["WHL_SPD_FL", "WHL_SPD_FR", "WHL_SPD_RL", "WHL_SPD_RR"],
    )?;
    let vspeed = Msg::new(
        dbc,
        "VEHICLE_SPEED",
        &["VEH_SPEED", "VEH_SPEED_COUNTER", "VEH_STANDSTILL"],
    )?;
    let yaw = Msg::new(
        dbc,
        "YAW_ACCEL",
        &[
            "YAW_RATE",
            "ACCEL_LON",
            "ACCEL_LAT",
            "YAW_ACCEL_COUNTER",
            "YAW_ACCEL_CHECKSUM",
        ],
    )?;
    let mag = Msg::new(dbc, "MAGNETOMETER", &["MAG_X", "MAG_Y", "MAG_Z"])?;
    let compass = Msg::new(dbc, "COMPASS", &["COMPASS_HEADING", "COMPASS_VALID"])?;
    let status = Msg::new(
        dbc,
        "RADAR_STATUS",
        &["RADAR_NUM_TRACKS", "RADAR_STATUS_CYCLE"],
    )?;
    let track = Msg::new(
        dbc,
        "RADAR_TRACK",
        &[
            "TRACK_ID",
            "TRACK_VALID",
            "TRACK_MOVING",
            "TRACK_DIST",
            "TRACK_REL_SPEED",
            "TRACK_LAT_OFFSET",
            "TRACK_SCORE",
            "TRACK_CYCLE",
        ],
    )?;
    let (mut c_yaw, mut c_vs, mut c_radar) = (0u32, 0u32, 0u32);
    let mut n = 0usize;
    let io = |e: std::io::Error| SimError::Io("can.candump.log".into(), e);
    let mut frames: Vec<CanFrame> = Vec::with_capacity(records.len() * 2);
    let mut emit = |t: f64,
                    bus: &Arc<str>,
                    m: &Message,
                    data: &[u8],
                    frames: &mut Vec<CanFrame>|
     -> Result<(), SimError> {
        let t = stamper.stamp(t, u8::from(&**bus == "can1"), m.id());
        // Microsecond timestamps, as candump prints them.
        let t = (t * 1e6).round() / 1e6;
        let f = CanFrame::new(
            t,
            bus.clone(),
            m.id(),
            m.extended(),
            FrameKind::Classic,
            data,
        )
        .ok_or_else(|| SimError::Dbc(format!("{} does not fit a classic frame", m.name())))?;
        n += 1;
        frames.push(f);
        Ok(())
    };
    let sink = &mut frames;
    for r in records {
        let t0 = start_unix + r.t;
        match &r.kind {
            RecordKind::YawAccel {
                yaw_dps,
                lon_mps2,
                lat_mps2,
            } => {
                let mut d =
                    yaw.encode(&[*yaw_dps, *lon_mps2, *lat_mps2, f64::from(c_yaw % 16), 0.0])?;
                d[7] = yaw_accel_checksum(&d);
                c_yaw += 1;
                emit(t0 + 0.0008, &can0, yaw.m, &d, sink)?;
            }
            RecordKind::Wheels { kph, vehicle_kph } => {
                let d = wheels.encode(kph)?;
                emit(t0 + 0.0021, &can0, wheels.m, &d, sink)?;
                let standstill = if *vehicle_kph <= 0.0 { 1.0 } else { 0.0 };
                let d = vspeed.encode(&[*vehicle_kph, f64::from(c_vs % 16), standstill])?;
                c_vs += 1;
                emit(t0 + 0.0024, &can0, vspeed.m, &d, sink)?;
            }
            RecordKind::Mag { x_ut, y_ut, z_ut } => {
                let d = mag.encode(&[*x_ut, *y_ut, *z_ut])?;
                emit(t0 + 0.0047, &can0, mag.m, &d, sink)?;
            }
            RecordKind::Compass { heading_deg } => {
                let d = compass.encode(&[heading_deg.rem_euclid(360.0).min(359.99), 1.0])?;
                emit(t0 + 0.0063, &can0, compass.m, &d, sink)?;
            }
            RecordKind::Radar(tracks) => {
                let cyc = f64::from(c_radar % 16);
                c_radar += 1;
                let d = status.encode(&[tracks.len() as f64, cyc])?;
                emit(t0 + 0.0030, &can1, status.m, &d, sink)?;
                for slot in 0u8..16 {
                    let d = match tracks.iter().find(|tr| tr.slot == slot) {
                        Some(tr) => track.encode(&[
                            f64::from(slot),
                            if tr.valid { 1.0 } else { 0.0 },
                            if tr.moving { 1.0 } else { 0.0 },
                            tr.dist_m,
                            tr.rel_speed_mps,
                            tr.lat_m,
                            tr.score.round(),
                            cyc,
                        ])?,
                        None => {
                            track.encode(&[f64::from(slot), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, cyc])?
                        }
                    };
                    emit(
                        t0 + 0.0030 + 0.00025 * f64::from(slot + 1),
                        &can1,
                        track.m,
                        &d,
                        sink,
                    )?;
                }
            }
        }
    }
    // Stable: frames with equal timestamps keep their generation order.
    frames.sort_by(|a, b| a.t.total_cmp(&b.t));
    for f in &frames {
        write_frame(w, f).map_err(io)?;
    }
    Ok(n)
}
