//! Frame → measurement decoding for one vehicle: the profile resolved against its DBC files.
//!
//! Resolution happens once (names → message and signal indices, units → SI factors), so the per
//! frame path is a hash lookup plus the bit extraction of the few signals canav needs.
//!
//! The per-frame counters are plain integers kept by bus index and by checked-message slot
//! ([`BusCounters`], [`CheckedMessage`]); the name-keyed [`DecoderStats`] of `summary.json` and
//! `/metrics` is built from them only when asked for ([`VehicleDecoder::stats`]). With the
//! counters in `BTreeMap<String, _>`s every frame paid two to four string-keyed lookups
//! (≈ 20 % of a replay, callgrind).

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::Serialize;

use super::frame_check::{CheckFailure, ChecksumKind, MessageCheck};
use super::id_map::{FastMap, IdMap};
use super::profile::{si_factor, Dimension, SignalMap, VehicleProfile, YawRateMap};
use super::VehicleError;
use crate::bus::CanFrame;
use crate::dbc::{Dbc, Message, MuxRole, Payload};
use crate::nav::{Event, Measurement, RadarTarget};

/// Plausibility limits: a decoded value outside them is a bad frame, not a measurement.
const MAX_SPEED_MPS: f64 = 120.0;
const MAX_YAW_RATE_RPS: f64 = 3.0;
const MAX_ACCEL_MPS2: f64 = 50.0;
/// A radar cycle is complete when no track frame has come for this long (radars send all
/// their slots in one burst of a few ms per 50–100 ms cycle; some send only occupied slots,
/// so the highest slot number alone cannot end a cycle).
const RADAR_CYCLE_GAP_S: f64 = 0.03;

/// Per-bus counters, as reported in `summary.json` and on `/metrics`.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct BusStats {
    /// Frames seen on this bus.
    pub frames: u64,
    /// Frames whose id the DBC defines and that decoded.
    pub decoded: u64,
    /// Frames whose id the DBC does not define.
    pub unknown_id: u64,
    /// Frames of the messages the profile reads that decoded (0 on a busy bus: wrong DBC or
    /// wrong interface).
    pub routed: u64,
    /// Frames the DBC defines but that failed to decode or gave implausible values, by reason
    /// (`checksum` and `counter`: failed the message's own checks, see [`super::frame_check`]).
    pub rejected: BTreeMap<String, u64>,
    /// Checksum / counter checks of the messages the profile reads, by message name.
    pub checks: BTreeMap<String, MessageCheckStats>,
}

/// Checksum and counter results of one message (`summary.json`).
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct MessageCheckStats {
    /// Which checks the DBC makes possible.
    pub checksum: bool,
    pub counter: bool,
    pub passed: u64,
    pub checksum_failed: u64,
    /// Frames dropped while the counter kept breaking.
    pub counter_dropped: u64,
    /// Counter discontinuities (lost or injected frames), dropped or not.
    pub counter_jumps: u64,
}

/// Counters of the whole decoder.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct DecoderStats {
    pub buses: BTreeMap<String, BusStats>,
    /// Frames from interfaces the profile does not declare.
    pub unknown_bus_frames: u64,
    /// Measurement events produced, by kind.
    pub events: BTreeMap<&'static str, u64>,
}

#[derive(Debug, Clone, Copy)]
enum ScalarKind {
    VehicleSpeed,
    YawRate,
    AccelLon,
    AccelLat,
}

impl ScalarKind {
    fn dimension(self) -> Dimension {
        match self {
            ScalarKind::VehicleSpeed => Dimension::Speed,
            ScalarKind::YawRate => Dimension::AngularRate,
            ScalarKind::AccelLon | ScalarKind::AccelLat => Dimension::Accel,
        }
    }
    fn limit(self) -> f64 {
        match self {
            ScalarKind::VehicleSpeed => MAX_SPEED_MPS,
            ScalarKind::YawRate => MAX_YAW_RATE_RPS,
            ScalarKind::AccelLon | ScalarKind::AccelLat => MAX_ACCEL_MPS2,
        }
    }
    /// The rejection reason of a value past [`Self::limit`].
    fn out_of_range(self) -> &'static str {
        match self {
            ScalarKind::VehicleSpeed => "vehicle_speed out of range",
            ScalarKind::YawRate => "yaw_rate out of range",
            ScalarKind::AccelLon => "accel_lon out of range",
            ScalarKind::AccelLat => "accel_lat out of range",
        }
    }
}

/// Why a routed frame was dropped; its text (`Display`) is the `rejected` key of
/// [`BusStats`]. Made into a `String` only when a frame is rejected: as a `String` in every
/// signal's `Result` and every frame's outcome, the common path carried a 24-byte value with
/// a heap case through each return.
#[derive(Debug)]
enum Reject {
    Reason(&'static str),
    /// `decode: <the DBC's error>` (a frame shorter than its message).
    Decode(Box<crate::dbc::DecodeError>),
}

impl std::fmt::Display for Reject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reject::Reason(r) => f.write_str(r),
            Reject::Decode(e) => write!(f, "decode: {e}"),
        }
    }
}

/// A resolved signal: index into its message plus the affine map to SI.
#[derive(Debug, Clone, Copy)]
struct Lin {
    sig: usize,
    gain: f64,
    offset: f64,
}

impl Lin {
    /// Inlined: called for 2.5 M signals on the 31-min drive, its `Result` went through memory
    /// and the call was a third of its cost.
    #[inline(always)]
    fn apply(&self, msg: &Message, bits: &FrameBits<'_>) -> Result<Option<f64>, Reject> {
        match bits.signal(msg, self.sig) {
            Ok(Some(v)) if v.is_finite() => Ok(Some(v * self.gain + self.offset)),
            Ok(Some(_)) => Err(Reject::Reason("non-finite value")),
            Ok(None) => Ok(None),
            Err(e) => Err(Reject::Decode(Box::new(e))),
        }
    }
}

/// A routed frame's payload read once for all the signals of its routes ([`Payload`]: the
/// first 8 bytes as two words, each signal a shift and a mask of one, as
/// [`Message::decode`] reads a whole frame), and the multiplexer page.
///
/// Per signal, [`Message::decode_signal`] checks the length, reads the page and folds the
/// signal's bytes into a `u128`: ≈ 90 instructions, for 2.5 M signals on the 31-min two-bus
/// drive (callgrind). [`Self::signal`] returns what `decode_signal` returns (same raw bits,
/// same `Signal::physical`), and leaves every case that is an error there (a frame shorter
/// than the message, an unknown signal index) to `decode_signal` itself, so the rejection
/// reasons are its messages. `tests::frame_bits_decode_as_decode_signal` checks it.
struct FrameBits<'a> {
    payload: Payload<'a>,
    /// The message's active page (`Some(None)` when not multiplexed); `None` when the
    /// payload is shorter than the message.
    page: Option<Option<u64>>,
}

impl<'a> FrameBits<'a> {
    fn new(msg: &Message, payload: Payload<'a>) -> Self {
        Self {
            payload,
            // `msg.active_page(data).ok()`, with the switch read from the words.
            page: (payload.data().len() >= msg.size()).then(|| {
                msg.multiplexor()
                    .and_then(|i| msg.signals().get(i))
                    .map(|s| s.raw_in(&payload))
            }),
        }
    }

    /// `msg.decode_signal(sig, data)`. Always inlined: left to the compiler it stayed a call
    /// for 1.8 M signals on the 31-min drive, ≈ 60 M instructions of call and `Result`
    /// traffic (callgrind).
    #[inline(always)]
    fn signal(&self, msg: &Message, sig: usize) -> Result<Option<f64>, crate::dbc::DecodeError> {
        let (Some(page), Some(s)) = (self.page, msg.signals().get(sig)) else {
            return msg.decode_signal(sig, self.payload.data());
        };
        if let MuxRole::Multiplexed(p) = s.mux() {
            if page != Some(p) {
                return Ok(None);
            }
        }
        Ok(Some(s.physical(s.raw_in(&self.payload))))
    }
}

#[derive(Debug, Clone)]
enum Route {
    Scalar {
        kind: ScalarKind,
        lin: Lin,
    },
    Wheels {
        lins: [Option<Lin>; 4],
        differential_track_m: Option<f64>,
    },
    Mag {
        axes: [Lin; 3],
    },
    Compass {
        lin: Lin,
        is_true: bool,
    },
    RadarTrack(Box<RadarRoute>),
    RadarScore {
        slot: u16,
        lin: Lin,
    },
    Gear {
        lin: Lin,
        reverse_values: Vec<i64>,
    },
}

#[derive(Debug, Clone)]
struct RadarRoute {
    slot: u16,
    /// When set, the slot number is read from the frame (one shared message for all slots).
    slot_lin: Option<Lin>,
    range: Lin,
    lateral: Lin,
    rel_speed: Option<Lin>,
    valid: Option<(Lin, f64)>,
    new_track: Option<Lin>,
    /// The scan number every frame of one cycle carries (profile `cycle_counter`).
    counter: Option<Lin>,
    /// Score carried in the track message itself.
    score: Option<Lin>,
    max_range_m: Option<f64>,
}

struct BusDecoder {
    name: Arc<str>,
    dbc: Dbc,
    /// The messages the profile reads on this bus, with what to extract from each.
    routed: Vec<RoutedMessage>,
    /// Standard id → index in `routed` ([`NO_ROUTE`] for none): one load per frame. Nearly
    /// every frame has an 11-bit id; the hash lookup it replaces was ≈ 30 instructions.
    std_routes: Box<[u16; STD_IDS]>,
    /// (id, extended) → index in `routed`, for extended ids.
    ext_routes: IdMap<usize>,
    /// The DBC's checksum algorithm (opendbc's file-name rule).
    checksum: Option<ChecksumKind>,
    /// Checksum / counter state and counters of the routed messages that have them, indexed
    /// by [`RoutedMessage::check`].
    checks: Vec<CheckedMessage>,
    counts: BusCounters,
}

/// Number of 11-bit identifiers.
const STD_IDS: usize = 0x800;
/// [`BusDecoder::std_routes`] of an id without route.
const NO_ROUTE: u16 = u16::MAX;

impl BusDecoder {
    /// The index in `routed` of the message with this id.
    #[inline]
    fn route_of(&self, id: u32, extended: bool) -> Option<usize> {
        match self.std_routes.get(id as usize) {
            Some(&i) if !extended => (i != NO_ROUTE).then_some(usize::from(i)),
            _ => self.ext_routes.get(&(id, extended)).copied(),
        }
    }
}

/// A message the profile reads.
#[derive(Debug, Clone)]
struct RoutedMessage {
    id: u32,
    extended: bool,
    /// Index of the message in the bus's DBC.
    msg_idx: usize,
    routes: Vec<Route>,
    /// Whether a route is a radar track. Without one, the frame's events go straight into
    /// the caller's vector (nothing of the radar cycle can come between them).
    has_tracks: bool,
    /// Slot in [`BusDecoder::checks`] when the message carries a checksum or counter.
    check: Option<usize>,
}

/// Checksum / counter state of one routed message with its counters.
struct CheckedMessage {
    check: MessageCheck,
    stats: MessageCheckStats,
}

/// The hot counters of one bus; [`BusStats`] without the per-message checks.
#[derive(Debug, Clone, Default)]
struct BusCounters {
    frames: u64,
    decoded: u64,
    unknown_id: u64,
    routed: u64,
    /// Rare (a rejected frame), so a name-keyed map costs nothing on the common path.
    rejected: BTreeMap<String, u64>,
}

/// Per-frame scratch space of [`VehicleDecoder::decode`], kept between frames so that no frame
/// allocates (a `Vec` per frame was ≈ 5 % of a replay in `malloc`/`free`).
#[derive(Default)]
struct Scratch {
    produced: Vec<Event>,
    tracks: Vec<(u16, RadarTarget, bool, Option<i64>)>,
    scores: Vec<(u16, f64)>,
}

/// Collects the track messages of one radar cycle into a single [`Measurement::Radar`] event.
///
/// Radars send every slot once per cycle, but not always in slot order: the RAV4 sends its 16
/// TRACK_A slots as 0–7 then 15 down to 8 (sometimes 0–6 then 15..7, or shuffled), so the
/// highest slot number does not end a scan. A cycle ends
/// - when a frame carries another scan number than the cycle's (profile `cycle_counter`),
/// - when every slot of the profile's slot range has come (without a range: at slot
///   `last_slot`, the old in-order rule),
/// - when a slot repeats (a lost frame must not merge two cycles),
/// - or when no track frame has come for [`RADAR_CYCLE_GAP_S`] (radars that send only
///   occupied slots).
#[derive(Default)]
struct RadarCycle {
    last_slot: u16,
    /// Slots per cycle from the profile's slot range (0 = unknown).
    n_slots: usize,
    /// Scan number of the pending cycle, when the profile names one.
    counter: Option<i64>,
    pending: Vec<RadarTarget>,
    /// Bit `k` set when slot `k` < 128 is in `pending`: the repeat check of every track frame
    /// without a scan of the pending targets.
    pending_low: u128,
    t_last: f64,
    scores: FastMap<u16, f64>,
}

impl RadarCycle {
    /// Whether a target of `slot` is pending.
    #[inline]
    fn has_pending(&self, slot: u16) -> bool {
        match self.pending_low.checked_shr(u32::from(slot)) {
            Some(bits) => bits & 1 != 0,
            None => self.pending.iter().any(|p| p.id == slot),
        }
    }

    #[inline]
    fn push_pending(&mut self, target: RadarTarget) {
        if let Some(bit) = 1u128.checked_shl(u32::from(target.id)) {
            self.pending_low |= bit;
        }
        self.pending.push(target);
    }
}

/// Turns CAN frames into navigation [`Event`]s according to a [`VehicleProfile`].
pub struct VehicleDecoder {
    buses: Vec<BusDecoder>,
    unknown_bus_frames: u64,
    /// Events emitted, by [`measurement_slot`].
    events: [u64; MEASUREMENT_NAMES.len()],
    radar: RadarCycle,
    scratch: Scratch,
    last_t: f64,
    /// Interface names already resolved, with their bus (see [`Self::bus_of`]).
    seen_names: Vec<(Arc<str>, Option<usize>)>,
}

/// Most interface-name `Arc`s [`VehicleDecoder::bus_of`] remembers.
const MAX_SEEN_NAMES: usize = 16;

impl VehicleDecoder {
    /// Loads every bus's DBC and resolves the profile's signal names, units and signs.
    pub fn new(profile: &VehicleProfile) -> Result<Self, VehicleError> {
        let mut buses = Vec::with_capacity(profile.buses.len());
        for b in &profile.buses {
            let path = profile.dbc_path(b);
            let dbc = Dbc::from_file(&path).map_err(|source| VehicleError::Dbc {
                path: path.clone(),
                source,
            })?;
            buses.push(BusDecoder {
                name: Arc::from(b.name.as_str()),
                dbc,
                routed: Vec::new(),
                std_routes: Box::new([NO_ROUTE; STD_IDS]),
                ext_routes: IdMap::default(),
                checksum: ChecksumKind::for_dbc(&path),
                checks: Vec::new(),
                counts: BusCounters::default(),
            });
        }
        let mut dec = VehicleDecoder {
            buses,
            unknown_bus_frames: 0,
            events: [0; MEASUREMENT_NAMES.len()],
            radar: RadarCycle::default(),
            scratch: Scratch::default(),
            last_t: f64::NEG_INFINITY,
            seen_names: Vec::new(),
        };
        dec.resolve(profile)?;
        dec.setup_checks();
        dec.radar.last_slot = profile
            .radar
            .as_ref()
            .and_then(|r| r.slots)
            .map(|s| s[1])
            .unwrap_or(0);
        dec.radar.n_slots = profile
            .radar
            .as_ref()
            .and_then(|r| r.slots)
            .map(|s| usize::from(s[1].saturating_sub(s[0])) + 1)
            .unwrap_or(0);
        Ok(dec)
    }

    fn bus_index(&self, name: &str) -> Result<usize, VehicleError> {
        self.buses
            .iter()
            .position(|b| &*b.name == name)
            .ok_or_else(|| VehicleError::Invalid(format!("bus '{name}' is not declared")))
    }

    /// Resolves `message`.`signal` on `bus` with the dimension's SI factor, sign and scale.
    fn lin(
        &self,
        bus: usize,
        message: &str,
        signal: &str,
        unit: Option<&str>,
        dim: Dimension,
        (gain, offset): (f64, f64),
    ) -> Result<(usize, Lin), VehicleError> {
        let dbc = &self.buses[bus].dbc;
        let msg_idx = dbc
            .messages()
            .iter()
            .position(|m| m.name() == message)
            .ok_or_else(|| {
                VehicleError::Invalid(format!(
                    "message '{message}' is not in the DBC of bus '{}'",
                    self.buses[bus].name
                ))
            })?;
        let msg = &dbc.messages()[msg_idx];
        let sig = msg.signal_index(signal).ok_or_else(|| {
            VehicleError::Invalid(format!("signal '{signal}' is not in message '{message}'"))
        })?;
        let declared = msg.signals()[sig].unit();
        let u = unit.unwrap_or(declared);
        let f = si_factor(u, dim).ok_or_else(|| {
            VehicleError::Invalid(format!(
                "{message}.{signal}: unit '{u}' is not a known {dim:?} unit (set `unit = \"...\"` in the profile)"
            ))
        })?;
        Ok((
            msg_idx,
            Lin {
                sig,
                gain: f * gain,
                offset,
            },
        ))
    }

    fn lin_map(&self, s: &SignalMap, dim: Dimension) -> Result<(usize, usize, Lin), VehicleError> {
        let bus = self.bus_index(&s.bus)?;
        let (msg, lin) = self.lin(
            bus,
            &s.message,
            &s.signal,
            s.unit.as_deref(),
            dim,
            (s.sign * s.scale, s.offset),
        )?;
        Ok((bus, msg, lin))
    }

    fn add_route(&mut self, bus: usize, msg_idx: usize, route: Route) {
        let b = &mut self.buses[bus];
        let m = &b.dbc.messages()[msg_idx];
        let (id, extended) = (m.id(), m.extended());
        let i = match b.route_of(id, extended) {
            Some(i) => i,
            None => {
                let i = b.routed.len();
                b.routed.push(RoutedMessage {
                    id,
                    extended,
                    msg_idx,
                    routes: Vec::new(),
                    has_tracks: false,
                    check: None,
                });
                match b.std_routes.get_mut(id as usize) {
                    // Far fewer than u16::MAX messages in a DBC.
                    Some(slot) if !extended && i < usize::from(NO_ROUTE) => *slot = i as u16,
                    _ => {
                        b.ext_routes.insert((id, extended), i);
                    }
                }
                i
            }
        };
        b.routed[i].has_tracks |= matches!(route, Route::RadarTrack(_));
        b.routed[i].routes.push(route);
    }

    fn resolve(&mut self, p: &VehicleProfile) -> Result<(), VehicleError> {
        let mut scalars: Vec<(ScalarKind, &SignalMap)> = Vec::new();
        if let Some(s) = &p.vehicle_speed {
            // With wheel speeds mapped, they are the odometer; the speed signal stays unused.
            if p.wheel_speeds.is_none() {
                scalars.push((ScalarKind::VehicleSpeed, s));
            }
        }
        if let Some(YawRateMap::Signal(s)) = &p.yaw_rate {
            scalars.push((ScalarKind::YawRate, s));
        }
        if let Some(s) = &p.accel_lon {
            scalars.push((ScalarKind::AccelLon, s));
        }
        if let Some(s) = &p.accel_lat {
            scalars.push((ScalarKind::AccelLat, s));
        }
        for (kind, s) in scalars {
            let (bus, msg, lin) = self.lin_map(s, kind.dimension())?;
            self.add_route(bus, msg, Route::Scalar { kind, lin });
        }
        if let Some(w) = &p.wheel_speeds {
            let bus = self.bus_index(&w.bus)?;
            let mut lins = [None; 4];
            let mut msg_idx = None;
            for (i, name) in [&w.fl, &w.fr, &w.rl, &w.rr].into_iter().enumerate() {
                if let Some(name) = name {
                    let (m, lin) = self.lin(
                        bus,
                        &w.message,
                        name,
                        w.unit.as_deref(),
                        Dimension::Speed,
                        (w.scale, 0.0),
                    )?;
                    msg_idx = Some(m);
                    lins[i] = Some(lin);
                }
            }
            let differential_track_m = match &p.yaw_rate {
                Some(YawRateMap::WheelDifferential { .. }) => p.vehicle.track_width_m,
                _ => None,
            };
            if let Some(m) = msg_idx {
                self.add_route(
                    bus,
                    m,
                    Route::Wheels {
                        lins,
                        differential_track_m,
                    },
                );
            }
        }
        if let Some(mag) = &p.magnetometer {
            let (bx, mx, lx) = self.lin_map(&mag.x, Dimension::Magnetic)?;
            let (by, my, ly) = self.lin_map(&mag.y, Dimension::Magnetic)?;
            let (bz, mz, lz) = self.lin_map(&mag.z, Dimension::Magnetic)?;
            if (bx, mx) != (by, my) || (bx, mx) != (bz, mz) {
                return Err(VehicleError::Invalid(
                    "magnetometer: x, y and z must come from one message".into(),
                ));
            }
            self.add_route(bx, mx, Route::Mag { axes: [lx, ly, lz] });
        }
        if let Some(c) = &p.compass {
            let (bus, msg, lin) = self.lin_map(&c.signal, Dimension::Angle)?;
            self.add_route(
                bus,
                msg,
                Route::Compass {
                    lin,
                    is_true: c.is_true,
                },
            );
        }
        if let Some(g) = &p.gear {
            let bus = self.bus_index(&g.bus)?;
            let (m, lin) = self.lin(
                bus,
                &g.message,
                &g.signal,
                None,
                Dimension::Unitless,
                (1.0, 0.0),
            )?;
            let mut reverse_values = g.reverse_values.clone();
            if let Some(name) = &g.reverse {
                let sig = &self.buses[bus].dbc.messages()[m].signals()[lin.sig];
                let found: Vec<i64> = sig
                    .value_names()
                    .iter()
                    .filter(|(_, n)| n.eq_ignore_ascii_case(name))
                    .map(|(v, _)| *v)
                    .collect();
                if found.is_empty() {
                    return Err(VehicleError::Invalid(format!(
                        "gear: {}.{} has no value named '{name}' in the DBC (use reverse_values)",
                        g.message, g.signal
                    )));
                }
                reverse_values.extend(found);
            }
            // Compare raw values: undo the DBC's factor/offset on the physical value.
            let sig = &self.buses[bus].dbc.messages()[m].signals()[lin.sig];
            let (factor, offset) = (sig.factor(), sig.offset());
            let lin = Lin {
                sig: lin.sig,
                gain: 1.0 / if factor != 0.0 { factor } else { 1.0 },
                offset: -offset / if factor != 0.0 { factor } else { 1.0 },
            };
            self.add_route(
                bus,
                m,
                Route::Gear {
                    lin,
                    reverse_values,
                },
            );
        }
        if let Some(r) = &p.radar {
            let bus = self.bus_index(&r.bus)?;
            let slots: Vec<u16> = match (r.slots, &r.slot_signal) {
                (Some([a, b]), None) => (a..=b).collect(),
                _ => vec![0],
            };
            for slot in slots {
                let name = r.message.replace("{i}", &slot.to_string());
                let (m, range) =
                    self.lin(bus, &name, &r.range, None, Dimension::Length, (1.0, 0.0))?;
                let slot_lin = match &r.slot_signal {
                    Some(s) => Some(
                        self.lin(bus, &name, s, None, Dimension::Unitless, (1.0, 0.0))?
                            .1,
                    ),
                    None => None,
                };
                let (_, lateral) = self.lin(
                    bus,
                    &name,
                    &r.lateral,
                    None,
                    Dimension::Length,
                    (r.lateral_sign, 0.0),
                )?;
                let rel_speed = match &r.rel_speed {
                    Some(s) => Some(
                        self.lin(bus, &name, s, None, Dimension::Speed, (1.0, 0.0))?
                            .1,
                    ),
                    None => None,
                };
                let valid = match &r.valid {
                    Some(s) => Some((
                        self.lin(bus, &name, s, None, Dimension::Unitless, (1.0, 0.0))?
                            .1,
                        r.valid_value,
                    )),
                    None => None,
                };
                let new_track = match &r.new_track {
                    Some(s) => Some(
                        self.lin(bus, &name, s, None, Dimension::Unitless, (1.0, 0.0))?
                            .1,
                    ),
                    None => None,
                };
                let counter = match &r.cycle_counter {
                    Some(s) => Some(
                        self.lin(bus, &name, s, None, Dimension::Unitless, (1.0, 0.0))?
                            .1,
                    ),
                    None => None,
                };
                let mut score = None;
                if let Some(s) = &r.score {
                    let sname = r
                        .score_message
                        .as_deref()
                        .unwrap_or(&r.message)
                        .replace("{i}", &slot.to_string());
                    let (m2, lin) =
                        self.lin(bus, &sname, s, None, Dimension::Unitless, (1.0, 0.0))?;
                    if m2 == m {
                        score = Some(lin);
                    } else {
                        self.add_route(bus, m2, Route::RadarScore { slot, lin });
                    }
                }
                self.add_route(
                    bus,
                    m,
                    Route::RadarTrack(Box::new(RadarRoute {
                        slot,
                        slot_lin,
                        range,
                        lateral,
                        rel_speed,
                        valid,
                        new_track,
                        counter,
                        score,
                        max_range_m: r.max_range_m,
                    })),
                );
            }
        }
        Ok(())
    }

    /// Checksum / counter checks for every routed message that carries them.
    fn setup_checks(&mut self) {
        for b in &mut self.buses {
            for routed in &mut b.routed {
                let msg = &b.dbc.messages()[routed.msg_idx];
                if let Some(c) = MessageCheck::for_message(msg, b.checksum) {
                    routed.check = Some(b.checks.len());
                    b.checks.push(CheckedMessage {
                        stats: MessageCheckStats {
                            checksum: c.has_checksum(),
                            counter: c.has_counter(),
                            ..Default::default()
                        },
                        check: c,
                    });
                }
            }
        }
    }

    /// Counters so far, by bus and message name (built from the decoder's indexed counters;
    /// call it for a summary or a metrics tick, not per frame).
    pub fn stats(&self) -> DecoderStats {
        let mut stats = DecoderStats {
            unknown_bus_frames: self.unknown_bus_frames,
            ..Default::default()
        };
        for b in &self.buses {
            let st = stats.buses.entry(b.name.to_string()).or_default();
            let c = &b.counts;
            st.frames += c.frames;
            st.decoded += c.decoded;
            st.unknown_id += c.unknown_id;
            st.routed += c.routed;
            for (reason, n) in &c.rejected {
                *st.rejected.entry(reason.clone()).or_insert(0) += n;
            }
            for routed in &b.routed {
                let Some(ci) = routed.check else { continue };
                let name = b.dbc.messages()[routed.msg_idx].name().to_string();
                let (m, e) = (&b.checks[ci].stats, st.checks.entry(name).or_default());
                e.checksum = m.checksum;
                e.counter = m.counter;
                e.passed += m.passed;
                e.checksum_failed += m.checksum_failed;
                e.counter_dropped += m.counter_dropped;
                e.counter_jumps += m.counter_jumps;
            }
        }
        for (name, &n) in MEASUREMENT_NAMES.iter().zip(&self.events) {
            if n > 0 {
                stats.events.insert(name, n);
            }
        }
        stats
    }

    /// The (id, extended) pairs of the messages the profile reads on `bus`, sorted; None for
    /// a bus the profile does not declare. Every other frame on that bus is only counted
    /// (`decoded` when the DBC defines it, else `unknown_id`), so a receiver may drop the
    /// rest before decoding without changing any event.
    pub fn routed_ids(&self, bus: &str) -> Option<Vec<(u32, bool)>> {
        let b = self.buses.iter().find(|b| &*b.name == bus)?;
        let mut ids: Vec<(u32, bool)> = b.routed.iter().map(|r| (r.id, r.extended)).collect();
        ids.sort_unstable();
        Some(ids)
    }

    /// Names of the profile's buses, in declaration order.
    pub fn bus_names(&self) -> impl Iterator<Item = &str> {
        self.buses.iter().map(|b| &*b.name)
    }

    /// Decodes one frame and appends the measurements it carries to `out`.
    ///
    /// Unknown buses and ids are counted; frames that fail to decode or give implausible values
    /// are counted by reason and produce nothing. Never panics on frame content.
    pub fn decode(&mut self, frame: &CanFrame, out: &mut Vec<Event>) {
        let Some(bi) = self.bus_of(&frame.bus) else {
            self.unknown_bus_frames += 1;
            return;
        };
        let t = frame.t;
        if !t.is_finite() {
            self.reject(bi, "non-finite timestamp");
            return;
        }
        if !self.radar.pending.is_empty() && t - self.radar.t_last > RADAR_CYCLE_GAP_S {
            self.flush_radar(out);
        }
        let bus = &mut self.buses[bi];
        bus.counts.frames += 1;
        let Some(routed) = bus
            .route_of(frame.id, frame.extended)
            .map(|i| &bus.routed[i])
        else {
            if bus.dbc.message_by_id(frame.id, frame.extended).is_some() {
                bus.counts.decoded += 1;
            } else {
                bus.counts.unknown_id += 1;
            }
            return;
        };
        let payload = Payload::new(frame.data());
        let msg = &bus.dbc.messages()[routed.msg_idx];
        if let Some(ci) = routed.check {
            let c = &mut bus.checks[ci];
            let jumps_before = c.check.counter_jumps;
            let verdict = c.check.check(msg, t, frame.id, frame.extended, &payload);
            c.stats.counter_jumps += c.check.counter_jumps - jumps_before;
            let reason = match verdict {
                Ok(()) => {
                    c.stats.passed += 1;
                    None
                }
                Err(CheckFailure::Checksum) => {
                    c.stats.checksum_failed += 1;
                    Some("checksum")
                }
                Err(CheckFailure::Counter) => {
                    c.stats.counter_dropped += 1;
                    Some("counter")
                }
            };
            if let Some(reason) = reason {
                *bus.counts.rejected.entry(reason.to_string()).or_insert(0) += 1;
                return;
            }
        }
        let bits = FrameBits::new(msg, payload);
        let Scratch {
            produced,
            tracks,
            scores,
        } = &mut self.scratch;
        let start = out.len();
        // Events of a frame without radar tracks are written where they end up, not moved
        // through the scratch vector (an event is 80 bytes: a `memcpy` each).
        let direct = !routed.has_tracks;
        let events = if direct { &mut *out } else { produced };
        let error = eval_routes(&routed.routes, msg, &bits, t, events, tracks, scores);
        let counts = &mut bus.counts;
        if let Some(reason) = error {
            // A frame with any bad field is dropped whole: its other fields share its fate.
            *counts.rejected.entry(reason.to_string()).or_insert(0) += 1;
            out.truncate(start);
            self.scratch.clear();
            return;
        }
        counts.decoded += 1;
        counts.routed += 1;
        for &(slot, s) in &self.scratch.scores {
            self.radar.scores.insert(slot, s);
        }
        // Taken out of the scratch space for the loop, which needs `self` whole; put back
        // (keeping its capacity) below and cleared with the rest of it. Only track frames
        // have any: for the others the take and the put-back (a drop of the empty vector left
        // in its place) were ≈ 15 instructions a frame (callgrind). The tracks are `Copy` and
        // read in place: a `drain` was a call of its drop per track frame (≈ 26 instructions).
        if !self.scratch.tracks.is_empty() {
            let tracks = std::mem::take(&mut self.scratch.tracks);
            for &(slot, mut target, skip, counter) in &tracks {
                let new_scan = counter.is_some() && counter != self.radar.counter;
                if new_scan || self.radar.has_pending(slot) {
                    self.flush_radar(out);
                }
                self.radar.counter = counter;
                if target.score.is_none() {
                    target.score = self.radar.scores.get(&slot).copied();
                }
                if !skip {
                    self.radar.push_pending(target);
                } else {
                    // Keep the slot as seen so the cycle boundary logic still works.
                    self.radar.push_pending(RadarTarget {
                        valid: false,
                        ..target
                    });
                }
                self.radar.t_last = t;
                let n = self.radar.n_slots;
                if (n > 0 && self.radar.pending.len() >= n)
                    || (n == 0 && slot == self.radar.last_slot)
                {
                    self.flush_radar(out);
                }
            }
            self.scratch.tracks = tracks;
        }
        if direct {
            for e in &mut out[start..] {
                self.emitted(e);
            }
        } else if !self.scratch.produced.is_empty() {
            // Put out in order as `emit` does, then moved over in one copy (a `drain` was a
            // call of its drop per track frame, which has none).
            let mut produced = std::mem::take(&mut self.scratch.produced);
            for e in &mut produced {
                self.emitted(e);
            }
            out.append(&mut produced);
            self.scratch.produced = produced;
        }
        self.scratch.clear();
    }

    /// The index of the profile's bus named `name`.
    ///
    /// A reader interns each interface name in one `Arc` of its own (not the decoder's), so the
    /// names are compared once per `Arc` seen and the answer kept with that `Arc`: afterwards a
    /// pointer compare decides. Comparing with the decoder's own `Arc`s never matched, and every
    /// frame paid one or two name compares (`memcmp`, ≈ 50 M instructions on the 31-min drive).
    /// The kept clone holds its allocation alive, so a pointer cannot be reused for another
    /// name; at most [`MAX_SEEN_NAMES`] are kept (frames whose every name is a new `Arc` are
    /// compared by name, as before).
    #[inline]
    fn bus_of(&mut self, name: &Arc<str>) -> Option<usize> {
        if let Some((_, bi)) = self.seen_names.iter().find(|(n, _)| Arc::ptr_eq(n, name)) {
            return *bi;
        }
        let bi = self.buses.iter().position(|b| *b.name == **name);
        if self.seen_names.len() < MAX_SEEN_NAMES {
            self.seen_names.push((name.clone(), bi));
        }
        bi
    }

    /// Emits a radar cycle that is still being assembled (call at end of input).
    pub fn finish(&mut self, out: &mut Vec<Event>) {
        self.flush_radar(out);
    }

    fn flush_radar(&mut self, out: &mut Vec<Event>) {
        if self.radar.pending.is_empty() {
            return;
        }
        self.radar.pending_low = 0;
        let targets: Vec<RadarTarget> = self.radar.pending.drain(..).filter(|p| p.valid).collect();
        let t = self.radar.t_last;
        self.emit(
            Event {
                t,
                m: Measurement::Radar(targets),
            },
            out,
        );
    }

    fn emit(&mut self, mut e: Event, out: &mut Vec<Event>) {
        self.emitted(&mut e);
        out.push(e);
    }

    /// The bookkeeping of an event put out: its time and its count.
    #[inline]
    fn emitted(&mut self, e: &mut Event) {
        // Events leave in time order even when a radar cycle closes late.
        if e.t < self.last_t {
            e.t = self.last_t;
        }
        self.last_t = e.t;
        self.events[measurement_slot(&e.m)] += 1;
    }

    fn reject(&mut self, bi: usize, reason: &str) {
        let c = &mut self.buses[bi].counts;
        c.frames += 1;
        *c.rejected.entry(reason.to_string()).or_insert(0) += 1;
    }
}

impl Scratch {
    fn clear(&mut self) {
        self.produced.clear();
        self.tracks.clear();
        self.scores.clear();
    }
}

/// Evaluates one frame's routes into `produced`, `radar_tracks` and `radar_scores`; the reason
/// when a field is bad, in which case the frame is dropped whole.
fn eval_routes(
    routes: &[Route],
    msg: &Message,
    bits: &FrameBits<'_>,
    t: f64,
    produced: &mut Vec<Event>,
    radar_tracks: &mut Vec<(u16, RadarTarget, bool, Option<i64>)>,
    radar_scores: &mut Vec<(u16, f64)>,
) -> Option<Reject> {
    let mut error: Option<Reject> = None;
    for route in routes {
        match route {
            Route::Scalar { kind, lin } => match lin.apply(msg, bits) {
                Ok(Some(v)) if v.abs() <= kind.limit() => {
                    let m = match kind {
                        ScalarKind::VehicleSpeed => Measurement::VehicleSpeed(v),
                        ScalarKind::YawRate => Measurement::YawRate(v),
                        ScalarKind::AccelLon => Measurement::AccelLon(v),
                        ScalarKind::AccelLat => Measurement::AccelLat(v),
                    };
                    produced.push(Event { t, m });
                }
                Ok(Some(_)) => error = Some(Reject::Reason(kind.out_of_range())),
                Ok(None) => {}
                Err(e) => error = Some(e),
            },
            Route::Wheels {
                lins,
                differential_track_m,
            } => {
                let mut w = [None; 4];
                let mut bad = false;
                for (i, lin) in lins.iter().enumerate() {
                    if let Some(lin) = lin {
                        match lin.apply(msg, bits) {
                            Ok(Some(v)) if (-1.0..=MAX_SPEED_MPS).contains(&v) => {
                                w[i] = Some(v.max(0.0))
                            }
                            Ok(Some(_)) => bad = true,
                            Ok(None) => {}
                            Err(e) => error = Some(e),
                        }
                    }
                }
                if bad {
                    error = Some(Reject::Reason("wheel speed out of range"));
                } else if w.iter().any(Option::is_some) {
                    // ω = (v_RR − v_RL)/track: the outer wheel runs faster; a left turn
                    // (positive yaw) has the right wheel outside.
                    if let (Some(tw), Some(rl), Some(rr)) = (differential_track_m, w[2], w[3]) {
                        produced.push(Event {
                            t,
                            m: Measurement::YawRate((rr - rl) / tw),
                        });
                    }
                    produced.push(Event {
                        t,
                        m: Measurement::WheelSpeeds(w),
                    });
                }
            }
            Route::Mag { axes } => {
                let mut v = [0.0; 3];
                let mut ok = true;
                for (i, lin) in axes.iter().enumerate() {
                    match lin.apply(msg, bits) {
                        Ok(Some(x)) => v[i] = x,
                        Ok(None) => ok = false,
                        Err(e) => {
                            error = Some(e);
                            ok = false;
                        }
                    }
                }
                if ok {
                    produced.push(Event {
                        t,
                        m: Measurement::Magnetometer {
                            x: v[0],
                            y: v[1],
                            z: v[2],
                        },
                    });
                }
            }
            Route::Compass { lin, is_true } => match lin.apply(msg, bits) {
                Ok(Some(h)) => {
                    let heading_rad = h.rem_euclid(std::f64::consts::TAU);
                    produced.push(Event {
                        t,
                        m: Measurement::CompassHeading {
                            heading_rad,
                            is_true: *is_true,
                        },
                    });
                }
                Ok(None) => {}
                Err(e) => error = Some(e),
            },
            Route::RadarTrack(r) => {
                let slot = match &r.slot_lin {
                    None => Ok(r.slot),
                    Some(l) => match l.apply(msg, bits) {
                        Ok(Some(v)) if (0.0..=u16::MAX as f64).contains(&v) => Ok(v.round() as u16),
                        Ok(_) => Err(Reject::Reason("radar slot out of range")),
                        Err(e) => Err(e),
                    },
                };
                let counter = match &r.counter {
                    None => Ok(None),
                    Some(l) => l.apply(msg, bits).map(|c| c.map(|c| c.round() as i64)),
                };
                match slot.and_then(|slot| {
                    let d = decode_track(r, slot, msg, bits)?;
                    Ok((slot, d, counter?))
                }) {
                    Ok((slot, Some((target, is_new)), c)) => {
                        radar_tracks.push((slot, target, is_new, c))
                    }
                    Ok((slot, None, c)) => radar_tracks.push((slot, empty_target(slot), true, c)),
                    Err(e) => error = Some(e),
                }
            }
            Route::Gear {
                lin,
                reverse_values,
            } => match lin.apply(msg, bits) {
                Ok(Some(raw)) => produced.push(Event {
                    t,
                    m: Measurement::ReverseGear(reverse_values.contains(&(raw.round() as i64))),
                }),
                Ok(None) => {}
                Err(e) => error = Some(e),
            },
            Route::RadarScore { slot, lin } => match lin.apply(msg, bits) {
                Ok(Some(s)) => radar_scores.push((*slot, s)),
                Ok(None) => {}
                Err(e) => error = Some(e),
            },
        }
    }
    error
}

fn empty_target(slot: u16) -> RadarTarget {
    RadarTarget {
        id: slot,
        range_m: 0.0,
        lateral_m: 0.0,
        rel_speed_mps: None,
        valid: false,
        score: None,
    }
}

/// Decodes one track message; `Ok(None)` when the slot is empty (invalid or no-object marker).
fn decode_track(
    r: &RadarRoute,
    slot: u16,
    msg: &Message,
    bits: &FrameBits<'_>,
) -> Result<Option<(RadarTarget, bool)>, Reject> {
    if let Some((lin, want)) = &r.valid {
        match lin.apply(msg, bits)? {
            Some(v) if (v - want).abs() < 0.5 => {}
            _ => return Ok(None),
        }
    }
    let Some(range_m) = r.range.apply(msg, bits)? else {
        return Ok(None);
    };
    if range_m <= 0.0 || r.max_range_m.is_some_and(|m| range_m >= m) {
        return Ok(None);
    }
    let lateral_m = r.lateral.apply(msg, bits)?.unwrap_or(0.0);
    let rel_speed_mps = match &r.rel_speed {
        Some(l) => l.apply(msg, bits)?,
        None => None,
    };
    let is_new = match &r.new_track {
        Some(l) => l.apply(msg, bits)?.is_some_and(|v| v > 0.5),
        None => false,
    };
    let score = match &r.score {
        Some(l) => l.apply(msg, bits)?,
        None => None,
    };
    Ok(Some((
        RadarTarget {
            id: slot,
            range_m,
            lateral_m,
            rel_speed_mps,
            valid: true,
            score,
        },
        is_new,
    )))
}

/// Names of the measurement kinds, indexed by [`measurement_slot`].
const MEASUREMENT_NAMES: [&str; 10] = [
    "wheel_speeds",
    "vehicle_speed",
    "yaw_rate",
    "accel_lon",
    "accel_lat",
    "magnetometer",
    "compass",
    "radar",
    "gnss",
    "gear",
];

/// Index of a measurement kind in [`MEASUREMENT_NAMES`] (the decoder's event counters).
fn measurement_slot(m: &Measurement) -> usize {
    match m {
        Measurement::WheelSpeeds(_) => 0,
        Measurement::VehicleSpeed(_) => 1,
        Measurement::YawRate(_) => 2,
        Measurement::AccelLon(_) => 3,
        Measurement::AccelLat(_) => 4,
        Measurement::Magnetometer { .. } => 5,
        Measurement::CompassHeading { .. } => 6,
        Measurement::Radar(_) => 7,
        Measurement::Gnss(_) => 8,
        Measurement::ReverseGear(_) => 9,
    }
}

/// Short stable name of a measurement kind (for counters).
pub fn measurement_name(m: &Measurement) -> &'static str {
    MEASUREMENT_NAMES[measurement_slot(m)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Every message of the repository's opendbc files (Intel and Motorola, signed, 1..=64
    /// bits), a multiplexed message and a CAN FD message with signals past byte 8.
    fn dbcs() -> &'static [Dbc] {
        static DBCS: std::sync::OnceLock<Vec<Dbc>> = std::sync::OnceLock::new();
        DBCS.get_or_init(load_dbcs)
    }

    fn load_dbcs() -> Vec<Dbc> {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/opendbc");
        let mut out: Vec<Dbc> = [
            "toyota_rav4_2017_pt_generated.dbc",
            "toyota_adas.dbc",
            "honda_civic_hatchback_ex_2017_can_generated.dbc",
        ]
        .iter()
        .map(|f| Dbc::from_file(&dir.join(f)).expect("repository DBC"))
        .collect();
        out.push(
            Dbc::parse(
                r#"VERSION ""

BU_: A

BO_ 2 MUXED: 3 A
 SG_ S M : 0|2@1+ (1,0) [0|3] "" A
 SG_ P0 m0 : 8|8@1+ (0.5,-3) [0|0] "" A
 SG_ P1 m1 : 15|12@0- (1,0) [0|0] "" A
 SG_ P3 m3 : 2|6@1- (2,1) [0|0] "" A

BO_ 3 FD: 16 A
 SG_ LOW : 60|9@1+ (1,0) [0|0] "" A
 SG_ HIGH : 100|20@1- (0.01,0) [0|0] "" A
 SG_ BE : 71|16@0+ (1,0) [0|0] "" A
"#,
            )
            .expect("test DBC"),
        );
        out
    }

    proptest! {
        /// `FrameBits::signal` gives `Message::decode_signal`'s result, bit for bit, and its
        /// errors: every signal of every message (and an index past the last), on payloads
        /// shorter than, as long as and longer than the message.
        #[test]
        fn frame_bits_decode_as_decode_signal(
            bytes in proptest::collection::vec(any::<u8>(), 0..=20),
        ) {
            for dbc in dbcs() {
                for msg in dbc.messages() {
                    let bits = FrameBits::new(msg, Payload::new(&bytes));
                    for sig in 0..=msg.signals().len() {
                        let want = msg.decode_signal(sig, &bytes).map(|v| v.map(f64::to_bits));
                        let got = bits.signal(msg, sig).map(|v| v.map(f64::to_bits));
                        prop_assert_eq!(got, want, "{} signal {}", msg.name(), sig);
                    }
                }
            }
        }
    }
}
