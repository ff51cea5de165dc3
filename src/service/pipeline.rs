//! The synchronous pieces the service drives, seen through small traits: a frame decoder
//! (the vehicle profile), a navigator, and an NMEA line parser.
//!
//! The service owns the async plumbing and faults; these traits are the seam to the pure code
//! (`vehicle::VehicleDecoder`, `nav::Navigator`, `gnss::nmea::NmeaParser`, implemented in
//! `impls`), and let the plumbing be tested with small deterministic stand-ins.

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::bus::CanFrame;
use crate::gnss::GnssFix;
use crate::nav::{Event, Solution};

/// Cumulative decode counts of one bus.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct BusCounts {
    pub bus: String,
    /// Frames of messages the profile knows that decoded.
    pub decoded: u64,
    /// Frames whose id the profile's DBC does not define.
    pub unknown_id: u64,
    /// Frames that failed to decode or gave implausible values, by reason.
    pub errors: Vec<(String, u64)>,
}

/// Cumulative accepted/rejected measurement updates for one source (gnss, mag, radar, ...).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UpdateCount {
    pub source: String,
    pub accepted: u64,
    pub rejected: u64,
}

/// CAN frames -> measurement events.
pub trait FrameDecoder: Send + 'static {
    /// Appends the events the frame carries (none for unknown ids / errors).
    fn decode(&mut self, frame: &CanFrame, out: &mut Vec<Event>);
    /// Cumulative counts per bus (replaced, not appended, into `out`).
    fn counts(&self, out: &mut Vec<BusCounts>);
    /// The (id, extended) pairs whose frames can produce events on `bus`; None when every
    /// frame may matter. A receiver may have the kernel drop all others.
    fn routed_ids(&self, _bus: &str) -> Option<Vec<(u32, bool)>> {
        None
    }
}

/// Events -> solutions, with persistent calibration state.
pub trait NavEngine: Send + 'static {
    type State: Serialize + DeserializeOwned + Send + 'static;
    fn push(&mut self, ev: &Event, out: &mut Vec<Solution>);
    fn persistent_state(&self) -> Self::State;
    fn restore(&mut self, state: Self::State);
    /// Range check of a state read from disk or about to be saved (a state that fails it is
    /// neither restored nor written).
    fn check_state(_state: &Self::State) -> Result<(), String> {
        Ok(())
    }
    /// Cumulative update counts per source (replaced into `out`).
    fn update_counts(&self, out: &mut Vec<UpdateCount>);
    /// The GNSS clock offset applied to fixes, s (None when the engine has none).
    fn clock_offset_s(&self) -> Option<f64> {
        None
    }
    /// The navigator's integrity report (GNSS guard, suspect dead reckoning), if it has one.
    fn integrity(&self) -> Option<&crate::nav::IntegrityReport> {
        None
    }
}

/// NMEA lines -> completed GNSS epochs.
pub trait LineParser: Send + 'static {
    fn push_line(&mut self, line: &str) -> Option<GnssFix>;
    /// Closes the open epoch (the serial task calls this after a quiet gap, so an epoch is
    /// delivered when its burst of sentences ends, not when the next epoch begins).
    fn flush(&mut self) -> Option<GnssFix>;
}

impl LineParser for crate::gnss::NmeaParser {
    fn push_line(&mut self, line: &str) -> Option<GnssFix> {
        crate::gnss::NmeaParser::push_line(self, line)
    }
    fn flush(&mut self) -> Option<GnssFix> {
        crate::gnss::NmeaParser::flush(self)
    }
}

impl NavEngine for crate::nav::Navigator {
    type State = crate::nav::NavState;
    fn push(&mut self, ev: &Event, out: &mut Vec<Solution>) {
        crate::nav::Navigator::push(self, ev, out)
    }
    fn persistent_state(&self) -> Self::State {
        crate::nav::Navigator::persistent_state(self)
    }
    fn restore(&mut self, state: Self::State) {
        crate::nav::Navigator::restore(self, state)
    }
    fn check_state(state: &Self::State) -> Result<(), String> {
        state.validate().map_err(|e| e.to_string())
    }
    fn clock_offset_s(&self) -> Option<f64> {
        Some(crate::nav::Navigator::clock_offset_s(self))
    }
    fn integrity(&self) -> Option<&crate::nav::IntegrityReport> {
        Some(&self.stats().integrity)
    }
    fn update_counts(&self, out: &mut Vec<UpdateCount>) {
        let s = self.stats();
        out.clear();
        for (source, st) in [
            ("gnss", &s.gnss),
            ("mag", &s.mag),
            ("position", &s.position),
        ] {
            out.push(UpdateCount {
                source: source.into(),
                accepted: st.accepted,
                rejected: st.rejected_gate + st.rejected_invalid,
            });
        }
    }
}

/// The engine `canav run` uses: one navigator or the EKF/FOS pipeline, per the configured
/// system (its counters are EKF1's).
impl NavEngine for crate::nav::Pipeline {
    type State = crate::nav::FusionState;
    fn push(&mut self, ev: &Event, out: &mut Vec<Solution>) {
        crate::nav::Pipeline::push(self, ev, out)
    }
    fn persistent_state(&self) -> Self::State {
        crate::nav::Pipeline::persistent_state(self)
    }
    fn restore(&mut self, state: Self::State) {
        crate::nav::Pipeline::restore(self, state)
    }
    fn check_state(state: &Self::State) -> Result<(), String> {
        state.validate().map_err(|e| e.to_string())
    }
    fn update_counts(&self, out: &mut Vec<UpdateCount>) {
        NavEngine::update_counts(self.navigator(), out)
    }
    fn clock_offset_s(&self) -> Option<f64> {
        Some(self.navigator().clock_offset_s())
    }
    fn integrity(&self) -> Option<&crate::nav::IntegrityReport> {
        Some(&self.navigator().stats().integrity)
    }
}

impl FrameDecoder for crate::vehicle::VehicleDecoder {
    fn decode(&mut self, frame: &CanFrame, out: &mut Vec<Event>) {
        crate::vehicle::VehicleDecoder::decode(self, frame, out)
    }
    fn routed_ids(&self, bus: &str) -> Option<Vec<(u32, bool)>> {
        crate::vehicle::VehicleDecoder::routed_ids(self, bus)
    }
    fn counts(&self, out: &mut Vec<BusCounts>) {
        out.clear();
        for (bus, b) in &self.stats().buses {
            out.push(BusCounts {
                bus: bus.clone(),
                decoded: b.decoded,
                unknown_id: b.unknown_id,
                errors: b.rejected.iter().map(|(r, n)| (r.clone(), *n)).collect(),
            });
        }
    }
}
