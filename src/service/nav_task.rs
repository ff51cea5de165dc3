//! The navigator task: the only owner of the decoder, the navigator and the CAN output encoder.
//!
//! Owns the order of work on one input: decode the frame, keep event time monotonic (GNSS
//! epochs wait until the CAN stream reaches their receive time, at most 0.2 s), feed the
//! events to [`CanOutput::observe`] and to the navigator (synchronously; the nav code is pure),
//! turn the solutions into frames and hand them to the transmit task. A 100 ms wall-clock tick
//! keeps the status message alive when no solution flows, refreshes gauges, mirrors the
//! decoder's and navigator's cumulative counters into metrics, and saves state periodically.
//! Every solution also goes to the client outputs' [`Feed`], and each tick publishes the
//! health snapshot they report. "Now" comes from the service [`Clock`] (the log time that a
//! log replay has reached, else the wall clock). On shutdown it drains what is already
//! queued, saves state and returns.

use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use prometheus_client::metrics::counter::Counter;
use tokio::sync::{mpsc, watch};

use super::clock::Clock;
use super::http::Readiness;
use super::metrics::{BusReasonLabel, FlagLabel, Metrics, UpdateLabel, UpdateResult};
use super::pipeline::{BusCounts, FrameDecoder, NavEngine, UpdateCount};
use super::state::StateError;
use super::state_saver::StateSaver;
use super::{Input, OutBatch, RunSummary};
use crate::bus::CanFrame;
use crate::canout::{CanOutput, HealthFlags};
use crate::nav::{Event, Solution};
use crate::output::{Feed, Health};

/// Name of the navigator's state file in the state directory.
pub const NAV_STATE: &str = "nav";

const TICK: Duration = Duration::from_millis(100);
/// Most queue items taken per wake-up (then the shutdown and tick branches get their turn).
const INBOX_MAX: usize = 32;

/// Longest a GNSS epoch waits for the CAN stream to catch up with its receive time (seconds).
/// Frames stamped before the epoch arrived may still be queued behind it; feeding the epoch
/// first would push them out of time order. When CAN is silent the epoch goes after this.
const GNSS_HOLD_S: f64 = 0.2;
/// Bound on held epochs (at 20 Hz GNSS, the hold never needs more than a few).
const GNSS_HOLD_MAX: usize = 16;

pub struct NavLoop<N: NavEngine, D: FrameDecoder> {
    pub nav: N,
    pub decoder: D,
    pub canout: Option<CanOutput>,
    pub metrics: Metrics,
    pub ready: Arc<Readiness>,
    pub saver: StateSaver,
    pub save_interval: Duration,
    pub out_tx: Option<mpsc::Sender<OutBatch>>,
    pub gnss_configured: bool,
    pub state_restored: bool,
    clock: Clock,
    feed: Feed,
    last_t: f64,
    held_gnss: std::collections::VecDeque<Event>,
    events: Vec<Event>,
    sols: Vec<Solution>,
    frames: Vec<CanFrame>,
    /// Last mirrored (decoded, undecodable) per bus, and errors per (bus, reason).
    bus_seen: HashMap<String, (u64, u64)>,
    err_seen: HashMap<(String, String), u64>,
    upd_seen: HashMap<String, (u64, u64)>,
    count_buf: Vec<BusCounts>,
    upd_buf: Vec<UpdateCount>,
    drops_seen: u64,
    /// Frames dropped by checksum / counter checks, and integrity events, already reported.
    checks_seen: u64,
    integrity_seen: u64,
    out_dropped: Counter,
    summary: RunSummary,
}

impl<N: NavEngine, D: FrameDecoder> NavLoop<N, D> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        nav: N,
        decoder: D,
        canout: Option<CanOutput>,
        metrics: Metrics,
        ready: Arc<Readiness>,
        saver: StateSaver,
        save_interval: Duration,
        out_tx: Option<mpsc::Sender<OutBatch>>,
        gnss_configured: bool,
        clock: Clock,
        feed: Feed,
    ) -> Self {
        let out_dropped = metrics.drop_counter("output", "nav");
        Self {
            nav,
            decoder,
            canout,
            metrics,
            ready,
            saver,
            save_interval,
            out_tx,
            gnss_configured,
            state_restored: false,
            clock,
            feed,
            last_t: f64::NEG_INFINITY,
            held_gnss: std::collections::VecDeque::new(),
            events: Vec::new(),
            sols: Vec::new(),
            frames: Vec::new(),
            bus_seen: HashMap::new(),
            err_seen: HashMap::new(),
            upd_seen: HashMap::new(),
            count_buf: Vec::new(),
            upd_buf: Vec::new(),
            drops_seen: 0,
            checks_seen: 0,
            integrity_seen: 0,
            out_dropped,
            summary: RunSummary::default(),
        }
    }

    /// Loads persisted state into the navigator; a corrupt file is reported, moved aside and
    /// ignored.
    pub fn restore_state(&mut self) {
        let loaded = self
            .saver
            .store()
            .load::<N::State>(NAV_STATE)
            .and_then(|s| match s {
                Some(s) => {
                    N::check_state(&s)
                        .map(|()| Some(s))
                        .map_err(|reason| StateError::Corrupt {
                            path: self.saver.store().path(NAV_STATE),
                            reason,
                        })
                }
                None => Ok(None),
            });
        match loaded {
            Ok(Some(s)) => {
                self.nav.restore(s);
                self.state_restored = true;
                self.metrics.state_restored.set(1);
                tracing::info!(path = %self.saver.store().path(NAV_STATE).display(), "restored navigator state");
            }
            Ok(None) => {
                tracing::info!(dir = %self.saver.store().dir().display(), "no saved navigator state; starting fresh")
            }
            Err(e @ StateError::Corrupt { .. }) => {
                tracing::error!(error = %e, "ignoring corrupt navigator state; starting fresh");
                match self.saver.store().quarantine(NAV_STATE) {
                    Ok(p) => {
                        tracing::warn!(moved_to = %p.display(), "corrupt state file kept for inspection")
                    }
                    Err(e) => {
                        tracing::warn!(error = %e, "could not move the corrupt state file aside")
                    }
                }
            }
            Err(e) => tracing::error!(error = %e, "cannot read navigator state; starting fresh"),
        }
    }

    /// Snapshots the navigator's state and has it written in the background
    /// ([`StateSaver`]: the disk's fsyncs never stall frame processing).
    pub fn save_state(&mut self) {
        let state = self.nav.persistent_state();
        let checked = N::check_state(&state);
        self.saver.save_in_background(state, checked);
    }

    pub async fn run(
        mut self,
        mut rx: mpsc::Receiver<Input>,
        mut shutdown: watch::Receiver<bool>,
    ) -> RunSummary {
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut last_save = Instant::now();
        let mut inbox = Vec::with_capacity(INBOX_MAX);
        loop {
            tokio::select! {
                biased;
                _ = shutdown.changed() => break,
                // Everything queued at this wake-up (both buses' batches, GNSS epochs), in order.
                n = rx.recv_many(&mut inbox, INBOX_MAX) => {
                    if n == 0 {
                        break;
                    }
                    for input in inbox.drain(..) {
                        self.handle(input);
                    }
                }
                _ = tick.tick() => {
                    self.on_tick();
                    if last_save.elapsed() >= self.save_interval {
                        self.save_state();
                        last_save = Instant::now();
                    }
                }
            }
        }
        // Flush: what is already queued is processed (the queue is bounded), then state saved.
        rx.close();
        while let Ok(input) = rx.try_recv() {
            self.handle(input);
        }
        self.release_gnss(f64::INFINITY);
        self.on_tick();
        let state = self.nav.persistent_state();
        let checked = N::check_state(&state);
        self.saver.save_and_wait(state, checked).await;
        self.summary.state_saves = self.saver.saves_ok();
        self.out_tx = None;
        self.summary
    }

    fn handle(&mut self, input: Input) {
        let started = Instant::now();
        // One wall-clock read per queue item for the queue wait of all its frames: under the
        // VM's emulation a clock read costs about 12 µs, a tenth of a frame's whole budget.
        let wall_now = || self.clock.is_wall().then(super::now_unix);
        match input {
            Input::Frame(f) => {
                let now = wall_now();
                self.frame(f, now);
            }
            Input::Frames(frames) => {
                let n = frames.len();
                let now = wall_now();
                for f in frames {
                    self.frame(f, now);
                }
                // Per-frame step time, the batch's time spread evenly (one clock pair per batch).
                let per_frame = started.elapsed().as_secs_f64() / n.max(1) as f64;
                for _ in 0..n {
                    self.metrics.nav_step_seconds.observe(per_frame);
                }
                return;
            }
            Input::Gnss(ev) => {
                if self.held_gnss.len() >= GNSS_HOLD_MAX {
                    self.release_gnss(f64::INFINITY);
                }
                self.held_gnss.push_back(ev);
            }
        }
        self.metrics
            .nav_step_seconds
            .observe(started.elapsed().as_secs_f64());
    }

    /// One CAN frame: decode, feed its events. `now`: the wall clock when the frame was taken
    /// from the queue (None under a log clock, whose timestamps are not wall time).
    fn frame(&mut self, f: CanFrame, now: Option<f64>) {
        if let Some(now) = now {
            self.metrics
                .input_wait_seconds
                .observe((now - f.t).max(0.0));
        }
        self.summary.frames_in += 1;
        self.release_gnss(f.t);
        self.events.clear();
        self.decoder.decode(&f, &mut self.events);
        let events = std::mem::take(&mut self.events);
        // Loop latency is a wall-clock measure; log timestamps are not wall time.
        let t_in = now.map(|_| f.t);
        for ev in &events {
            self.process(ev.clone(), t_in);
        }
        self.events = events;
    }

    /// Feeds held GNSS epochs received at or before `t` (the CAN stream has reached them).
    fn release_gnss(&mut self, t: f64) {
        while self.held_gnss.front().is_some_and(|ev| ev.t <= t) {
            if let Some(ev) = self.held_gnss.pop_front() {
                self.process(ev, None);
            }
        }
    }

    fn process(&mut self, mut ev: Event, t_in: Option<f64>) {
        if !ev.t.is_finite() {
            return;
        }
        // Sources are merged as they arrive: a GNSS line stamped at receive time can be newer
        // than a CAN frame still queued. The navigator needs monotonic time; clamping by the
        // (sub-millisecond) difference is cheaper than a reorder buffer's added latency.
        if ev.t < self.last_t {
            self.metrics.nav_events_reordered.inc();
            ev.t = self.last_t;
        }
        self.last_t = ev.t;
        if let Some(c) = self.canout.as_mut() {
            c.observe(&ev);
        }
        self.sols.clear();
        self.nav.push(&ev, &mut self.sols);
        if self.sols.is_empty() {
            return;
        }
        self.frames.clear();
        for s in &self.sols {
            self.summary.solutions += 1;
            self.metrics.nav_solutions.inc();
            self.metrics.nav_horizontal_std_meters.set(s.h_std_m);
            if let Some(tau) = self.nav.clock_offset_s() {
                self.metrics.nav_gnss_clock_offset_seconds.set(tau);
            }
            self.feed.publish(s);
            if let Some(c) = self.canout.as_mut() {
                c.push(s, &mut self.frames);
            }
        }
        self.ready.solution_at(super::now_unix());
        self.send_frames(t_in);
    }

    fn send_frames(&mut self, t_in: Option<f64>) {
        if self.frames.is_empty() {
            return;
        }
        let Some(tx) = self.out_tx.as_ref() else {
            return;
        };
        let frames = std::mem::take(&mut self.frames);
        let n = frames.len() as u64;
        // frames_out is set from what the transmitter really wrote (service::start).
        if tx.try_send(OutBatch { frames, t_in }).is_err() {
            self.out_dropped.inc_by(n);
            self.summary.frames_not_sent += n;
        }
    }

    /// Whether more frames failed their checksum / counter checks since the last tick.
    fn frame_checks_failed(&mut self) -> bool {
        self.decoder.counts(&mut self.count_buf);
        let n: u64 = self
            .count_buf
            .iter()
            .flat_map(|b| b.errors.iter())
            .filter(|(r, _)| r == "checksum" || r == "counter")
            .map(|(_, n)| *n)
            .sum();
        let failed = n > self.checks_seen;
        self.checks_seen = n;
        failed
    }

    /// Integrity transitions of the navigator (suspect dead reckoning, GNSS jumps, drift,
    /// re-anchors) at WARN, once each.
    fn log_integrity(&mut self) {
        let Some(rep) = self.nav.integrity() else {
            return;
        };
        if rep.events_total <= self.integrity_seen {
            return;
        }
        let listed = rep.events.len() as u64;
        for e in rep
            .events
            .iter()
            .skip(self.integrity_seen.min(listed) as usize)
        {
            tracing::warn!(t = e.t, kind = ?e.kind, "integrity: {}", e.detail);
        }
        if rep.events_total > listed.max(self.integrity_seen) {
            tracing::warn!(
                "integrity: {} more events (dead reckoning suspect {} times, {} re-anchors)",
                rep.events_total - listed.max(self.integrity_seen),
                rep.dead_reckoning_suspect,
                rep.reanchors
            );
        }
        self.integrity_seen = rep.events_total;
    }

    fn on_tick(&mut self) {
        let now = self.clock.now();
        self.release_gnss(now - GNSS_HOLD_S);
        let mut ext = HealthFlags::default();
        if self.ready.inputs.iter().any(|f| !f.load(Ordering::Relaxed)) {
            ext |= HealthFlags::INPUT_BUS_DOWN;
        }
        if self.gnss_configured && !self.ready.serial_up.load(Ordering::Relaxed) {
            ext |= HealthFlags::GNSS_SERIAL_DOWN;
        }
        if self.state_restored {
            ext |= HealthFlags::STATE_RESTORED;
        }
        let drops = self.ready.input_drops.load(Ordering::Relaxed);
        if drops != self.drops_seen {
            ext |= HealthFlags::INPUT_DROPS;
            self.drops_seen = drops;
        }
        if self.frame_checks_failed() {
            ext |= HealthFlags::FRAME_CHECKS;
        }
        self.log_integrity();
        if let Some(c) = self.canout.as_mut() {
            c.set_external_health(ext);
            self.frames.clear();
            c.heartbeat(now, &mut self.frames);
            let st = c.status(now);
            self.metrics.set_mode(st.mode);
            self.metrics
                .gnss_fix_age_seconds
                .set(st.gnss_age_s.unwrap_or(f64::INFINITY));
            self.metrics.nav_gnss_outage_seconds.set(st.outage_s);
            for (flag, _, label) in HealthFlags::ALL {
                self.metrics
                    .health_flag
                    .get_or_create(&FlagLabel { flag: label.into() })
                    .set(i64::from(st.health.contains(flag)));
            }
            self.send_frames(None);
            self.feed.set_health(Health {
                t: now,
                mode: Some(st.mode),
                system: st.system.as_str().to_string(),
                gnss_age_s: st.gnss_age_s,
                outage_s: st.outage_s,
                flags: HealthFlags::ALL
                    .iter()
                    .filter(|(f, _, _)| st.health.contains(*f))
                    .map(|(_, _, label)| *label)
                    .collect(),
                frames_in: self.summary.frames_in,
                solutions: self.summary.solutions,
                h_std_m: Some(self.metrics.nav_horizontal_std_meters.get()),
            });
        }
        // Mirror cumulative counters of the pure code into Prometheus counters (by delta).
        self.decoder.counts(&mut self.count_buf);
        for b in &self.count_buf {
            let errors: u64 = b.errors.iter().map(|e| e.1).sum();
            let undecodable = b.unknown_id + errors;
            let seen = self.bus_seen.entry(b.bus.clone()).or_insert((0, 0));
            let l = Metrics::bus(&b.bus);
            if b.decoded > seen.0 {
                self.metrics
                    .can_frames_decoded
                    .get_or_create(&l)
                    .inc_by(b.decoded - seen.0);
            }
            if undecodable > seen.1 {
                self.metrics
                    .can_frames_undecodable
                    .get_or_create(&l)
                    .inc_by(undecodable - seen.1);
            }
            *seen = (b.decoded.max(seen.0), undecodable.max(seen.1));
            for (reason, count) in b
                .errors
                .iter()
                .map(|(r, n)| (r.as_str(), *n))
                .chain([("unknown_id", b.unknown_id)])
            {
                let seen = self
                    .err_seen
                    .entry((b.bus.clone(), reason.to_string()))
                    .or_insert(0);
                if count > *seen {
                    self.metrics
                        .can_decode_errors
                        .get_or_create(&BusReasonLabel {
                            bus: b.bus.clone(),
                            reason: reason.to_string(),
                        })
                        .inc_by(count - *seen);
                    *seen = count;
                }
            }
        }
        self.nav.update_counts(&mut self.upd_buf);
        for u in &self.upd_buf {
            let seen = self.upd_seen.entry(u.source.clone()).or_insert((0, 0));
            for (now_v, seen_v, result) in [
                (u.accepted, &mut seen.0, UpdateResult::Accepted),
                (u.rejected, &mut seen.1, UpdateResult::Rejected),
            ] {
                if now_v > *seen_v {
                    self.metrics
                        .nav_updates
                        .get_or_create(&UpdateLabel {
                            source: u.source.clone(),
                            result,
                        })
                        .inc_by(now_v - *seen_v);
                    *seen_v = now_v;
                }
            }
        }
    }
}
