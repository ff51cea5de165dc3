//! Re-running the filter from the start when self-calibration corrects a convention.
//!
//! A wrong yaw-rate sign, lateral sign or gravity declaration is found by
//! [`crate::nav::selfcal`] only after several seconds of GNSS (≈ 10 s on the real RAV4 drive).
//! Corrected in place, the heading and gyro bias learned until then on the inverted signal have
//! to be unlearned from a reset, and a 30 s outage that begins 10 s later still carries that
//! (measured on the real drive with a wrong profile, radar-aided: 1.53 m RMSE / 2.55 m max at
//! t0+20 against 0.65 / 0.94 with the right profile). So the navigator keeps the events it has
//! consumed since its first one, and on a correction re-runs them from its initial state with
//! the corrected conventions: from then on it is the navigator a right profile would have given.
//! The solutions already emitted stay as they were (a live bus cannot take them back); only the
//! epochs after the last one emitted come from the re-run.
//!
//! The buffer is bounded by `sensors.rerun_window_s` of event time (memory and the cost of one
//! re-run: ≈ 600 events/s on the RAV4's two buses); once the window has passed, or every
//! convention is decided, it is dropped and later corrections are applied in place as before.

use super::{Event, Navigator, Solution};

/// The events since the navigator's first one and its state before it.
#[derive(Debug, Clone)]
pub(super) struct Rerun {
    /// The navigator as it was before its first event (configuration and restored state).
    start: Box<Navigator>,
    events: Vec<Event>,
    t_first: f64,
}

/// At most this many events are kept, whatever the window (a flooded bus).
const MAX_EVENTS: usize = 400_000;

impl Navigator {
    /// Consume one event; append any solutions whose epochs have passed.
    pub fn push(&mut self, ev: &Event, out: &mut Vec<Solution>) {
        if self.rerun_state == RerunState::Armed {
            self.rerun_state = RerunState::Recording;
            let s = &self.cfg.sensors;
            if s.self_calibrate && s.rerun_window_s > 0.0 && ev.t.is_finite() {
                let mut start = self.clone();
                start.rerun_state = RerunState::Off;
                self.rerun = Some(Box::new(Rerun {
                    start: Box::new(start),
                    events: Vec::new(),
                    t_first: ev.t,
                }));
            }
        }
        let mark = out.len();
        let last_emitted = self.last_emitted_t;
        let conventions = self.conventions();
        self.push_event(ev, out);
        if let Some(s) = out[mark..].last() {
            self.last_emitted_t = Some(s.t);
        }
        let Some(mut r) = self.rerun.take() else {
            return;
        };
        let in_window = ev.t - r.t_first <= self.cfg.sensors.rerun_window_s;
        if !in_window || r.events.len() >= MAX_EVENTS {
            // Corrections from now on are applied in place; the record is dropped.
            return;
        }
        r.events.push(ev.clone());
        if self.conventions() != conventions {
            let (fresh, sols) = self.rerun_with_current_conventions(&r);
            *self = fresh;
            self.stats.convention_reruns += 1;
            out.truncate(mark);
            out.extend(
                sols.into_iter()
                    .filter(|s| last_emitted.is_none_or(|t| s.t > t)),
            );
            self.last_emitted_t = out[mark..].last().map(|s| s.t).or(last_emitted);
        }
        if !self.selfcal.all_decided() {
            self.rerun = Some(r);
        }
    }

    /// (yaw-rate sign, lateral sign, gravity) in use.
    fn conventions(&self) -> (f64, f64, bool) {
        (self.yaw.sign(), self.lat_sign, self.accel_lon_gravity)
    }

    /// The initial navigator with this one's conventions, fed every recorded event, and the
    /// solutions it gave.
    fn rerun_with_current_conventions(&self, r: &Rerun) -> (Navigator, Vec<Solution>) {
        let mut fresh = (*r.start).clone();
        if fresh.yaw.sign() != self.yaw.sign() {
            fresh.yaw.flip_sign();
            fresh.stand.flip();
        }
        fresh.lat_sign = self.lat_sign;
        fresh.accel_lon_gravity = self.accel_lon_gravity;
        // The re-run sees the corrected signals, on which the tests would find nothing to
        // correct; the verdicts (and the tests still undecided) are this navigator's.
        fresh.rerun_state = RerunState::Replaying;
        let mut sols = Vec::new();
        for e in &r.events {
            fresh.push_event(e, &mut sols);
        }
        fresh.selfcal = self.selfcal.clone();
        fresh.rerun_state = RerunState::Recording;
        fresh.stats.convention_reruns = self.stats.convention_reruns;
        (fresh, sols)
    }

    /// Whether self-calibration may act now (not while re-running recorded events).
    pub(super) fn selfcal_acts(&self) -> bool {
        self.cfg.sensors.self_calibrate && self.rerun_state != RerunState::Replaying
    }

    /// What a restart (new time base) must carry over: the record and the emitted epochs.
    pub(super) fn take_rerun(&mut self) -> (Option<Box<Rerun>>, RerunState, Option<f64>) {
        (self.rerun.take(), self.rerun_state, self.last_emitted_t)
    }

    pub(super) fn put_rerun(&mut self, kept: (Option<Box<Rerun>>, RerunState, Option<f64>)) {
        (self.rerun, self.rerun_state, self.last_emitted_t) = kept;
    }
}

/// Where the navigator is in the record / re-run cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(super) enum RerunState {
    /// Before the first event: the next push takes the snapshot.
    #[default]
    Armed,
    Recording,
    /// Feeding recorded events to a fresh navigator.
    Replaying,
    /// A snapshot (never records itself).
    Off,
}
