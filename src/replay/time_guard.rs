//! Plausibility of one log source's timestamps, before its frames reach the time-ordered merge.
//!
//! A candump log is stamped by one clock and is nearly monotonic (frames of several buses read by
//! one logger may be a few milliseconds out of order). Two kinds of break happen in practice:
//! - **one bad line**: a single frame stamped years in the future, a timestamp field corrupted;
//! - **a clock step**: the logger's clock was set (NTP, GNSS time arriving), or a block of the
//!   log was written with a shifted clock; every later line follows the new base.
//!
//! Without a guard, one frame stamped +3 years holds the k-way merge back: every later GNSS fix
//! is released at once and the drive is lost. The guard keeps the source's time `t_out` (what it
//! last emitted) and compares each frame, shifted by the source's current correction, against it:
//! - within `[t_out − back_tol_s, t_out + jump_s]`: accepted;
//! - outside: held. If [`CONFIRM_FRAMES`] held frames agree with each other before any frame
//!   agrees with `t_out` again, the break is a clock step: a backward step is taken out of the
//!   source's time (its frames are re-stamped to continue where the source was, since time cannot
//!   run backwards), a forward step is kept as a gap unless it undoes an earlier backward step
//!   (then the correction returns to zero: the block in between was shifted, not the clock).
//!   Otherwise the held frames were isolated bad lines and are dropped.
//!
//! Every decision is counted in [`TimeGuardStats`], which the replay reports.
//!
//! The guard works on anything [`Stamped`]: CAN frames (per candump log) and GNSS epochs (the
//! NMEA log, whose epoch times come from the receiver: one corrupt date or time of day puts a
//! fix a year or hours away, which held every later fix back just as a CAN frame did).

use serde::Serialize;

use crate::bus::CanFrame;
use crate::gnss::GnssFix;

/// Held frames that must agree before a break counts as a clock step (CAN logs).
pub const CONFIRM_FRAMES: usize = 20;

/// An item with a log timestamp the guard may correct.
pub trait Stamped {
    fn t(&self) -> f64;
    fn set_t(&mut self, t: f64);
}

impl Stamped for CanFrame {
    fn t(&self) -> f64 {
        self.t
    }
    fn set_t(&mut self, t: f64) {
        self.t = t;
    }
}

impl Stamped for GnssFix {
    fn t(&self) -> f64 {
        self.t_unix
    }
    fn set_t(&mut self, t: f64) {
        self.t_unix = t;
    }
}

/// What the guard did to one source.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TimeGuardStats {
    /// Frames dropped as isolated bad timestamps (the frame itself stays counted as read).
    pub bad_timestamps: u64,
    /// The first few of them: (line-order index of the frame, its timestamp).
    pub first_bad: Vec<(u64, f64)>,
    /// Confirmed clock steps (backward ones re-stamped, forward ones kept as gaps).
    pub clock_steps: u64,
    /// Each step: (source time where it happened, step in seconds).
    pub steps: Vec<(f64, f64)>,
    /// Frames whose time was corrected by a backward step.
    pub restamped: u64,
}

const KEEP: usize = 20;

/// Per-source timestamp guard; see the module documentation.
#[derive(Debug, Clone)]
pub struct TimeGuard<T = CanFrame> {
    back_tol_s: f64,
    jump_s: f64,
    confirm: usize,
    /// Correction added to raw timestamps (non-zero after a backward step).
    offset_s: f64,
    t_out: Option<f64>,
    /// Last forward spacing of accepted items: a re-stamped block continues one spacing after
    /// the source's time (one GNSS epoch is 0.1-1 s: continuing *at* it would put a whole
    /// block one epoch early).
    dt_s: f64,
    held: Vec<T>,
    index: u64,
    held_first_index: u64,
    stats: TimeGuardStats,
}

impl<T: Stamped> TimeGuard<T> {
    /// `back_tol_s`: how far a frame may lag the source's time (logger reordering);
    /// `jump_s`: the largest forward gap accepted without confirmation.
    pub fn new(back_tol_s: f64, jump_s: f64) -> Self {
        Self {
            back_tol_s,
            jump_s,
            confirm: CONFIRM_FRAMES,
            offset_s: 0.0,
            t_out: None,
            dt_s: 0.0,
            held: Vec::new(),
            index: 0,
            held_first_index: 0,
            stats: TimeGuardStats::default(),
        }
    }

    /// Held items that must agree before a break counts as a clock step (default
    /// [`CONFIRM_FRAMES`]; a 1-10 Hz GNSS log needs fewer, or a real gap would hold seconds).
    pub fn with_confirm(mut self, n: usize) -> Self {
        self.confirm = n.max(2);
        self
    }

    pub fn stats(&self) -> &TimeGuardStats {
        &self.stats
    }

    fn fits(&self, t_out: f64, t: f64) -> bool {
        t >= t_out - self.back_tol_s && t <= t_out + self.jump_s
    }

    /// Feeds one frame in log order; accepted frames (re-stamped where needed) go to `out`.
    pub fn push(&mut self, mut f: T, out: &mut Vec<T>) {
        let idx = self.index;
        self.index += 1;
        let Some(t_out) = self.t_out else {
            self.start(f, idx, out);
            return;
        };
        if self.offset_s != 0.0 && self.fits(t_out, f.t()) {
            // The raw clock is back where the source is: the block before was shifted, not the
            // clock. Checked before the corrected time, which may fit too when the shift was
            // smaller than `jump_s` (it would then shift the rest of the log).
            self.stats.clock_steps += 1;
            if self.stats.steps.len() < KEEP {
                self.stats.steps.push((t_out, self.offset_s));
            }
            self.offset_s = 0.0;
        }
        let t = f.t() + self.offset_s;
        if self.fits(t_out, t) {
            self.drop_held();
            f.set_t(t);
            self.stats.restamped += u64::from(self.offset_s != 0.0);
            if t > t_out {
                self.dt_s = t - t_out;
            }
            self.t_out = Some(t_out.max(t));
            out.push(f);
            return;
        }
        let joins_held = self
            .held
            .last()
            .is_some_and(|h| self.fits(h.t(), f.t()) || self.fits(f.t(), h.t()));
        if !joins_held {
            self.drop_held();
            self.held_first_index = idx;
        }
        self.held.push(f);
        if self.held.len() >= self.confirm {
            self.confirm_step(t_out, out);
        }
    }

    /// [`Self::push`] for the common frame, without the output vector: when nothing is held,
    /// no correction is active and the frame fits the source's time, it is accepted as it is
    /// (`Ok`, with `push`'s bookkeeping); any other frame comes back (`Err`) for `push`. The
    /// merge tries this first for every frame ([`Self::pass_time`]: a frame through `push`'s
    /// vector and the merge's queue was ≈ 10 % of a replay), so its decisions must be exactly
    /// `push`'s.
    pub fn pass(&mut self, mut f: T) -> Result<T, T> {
        match self.pass_time(f.t()) {
            Some(t) => {
                f.set_t(t);
                Ok(f)
            }
            None => Err(f),
        }
    }

    /// [`Self::pass`] on an item's time alone, for a caller that keeps the item in place (the
    /// merge refills each log's frame where it lies): the corrected time when the item is
    /// accepted as it is, with `pass`'s bookkeeping; `None` (nothing changed) when the item
    /// must go through [`Self::push`].
    #[inline]
    pub fn pass_time(&mut self, t_raw: f64) -> Option<f64> {
        let t_out = self.t_out?;
        let t = t_raw + self.offset_s;
        if self.offset_s != 0.0 || !self.held.is_empty() || !self.fits(t_out, t) {
            return None;
        }
        self.index += 1;
        if t > t_out {
            self.dt_s = t - t_out;
        }
        self.t_out = Some(t_out.max(t));
        Some(t)
    }

    /// Before the source has a time: its first frames must agree, so that a bad first line
    /// cannot become the base every good frame is then measured against.
    fn start(&mut self, f: T, idx: u64, out: &mut Vec<T>) {
        let joins = self
            .held
            .last()
            .is_none_or(|h| self.fits(h.t(), f.t()) || self.fits(f.t(), h.t()));
        if joins {
            if self.held.is_empty() {
                self.held_first_index = idx;
            }
            self.held.push(f);
        } else if self.held.len() == 1 {
            // Two frames that disagree: nothing says which is bad; the later one starts over.
            self.drop_held();
            self.held_first_index = idx;
            self.held.push(f);
        } else {
            self.bad(idx, f.t());
        }
        if self.held.len() >= self.confirm {
            self.emit_held_as_base(out);
        }
    }

    fn emit_held_as_base(&mut self, out: &mut Vec<T>) {
        let mut t_max = f64::NEG_INFINITY;
        for h in self.held.drain(..) {
            t_max = t_max.max(h.t());
            out.push(h);
        }
        self.t_out = Some(t_max);
    }

    fn bad(&mut self, idx: u64, t: f64) {
        self.stats.bad_timestamps += 1;
        if self.stats.first_bad.len() < KEEP {
            self.stats.first_bad.push((idx, t));
        }
    }

    /// The held frames agree with each other: a clock step.
    fn confirm_step(&mut self, t_out: f64, out: &mut Vec<T>) {
        let raw0 = self.held[0].t();
        let step = raw0 + self.offset_s - t_out;
        self.stats.clock_steps += 1;
        if self.stats.steps.len() < KEEP {
            self.stats.steps.push((t_out, step));
        }
        if step < 0.0 || (self.offset_s != 0.0 && self.fits(t_out, raw0)) {
            // Backward: continue from where the source was. Forward but continuous with the
            // raw clock: an earlier backward correction is undone.
            self.offset_s = if step < 0.0 {
                t_out + self.dt_s - raw0
            } else {
                0.0
            };
        }
        // A forward step with no correction to undo is a gap: times stay as logged.
        let mut t_max = t_out;
        for mut h in self.held.drain(..) {
            h.set_t(h.t() + self.offset_s);
            self.stats.restamped += u64::from(self.offset_s != 0.0);
            t_max = t_max.max(h.t());
            out.push(h);
        }
        self.t_out = Some(t_max);
    }

    fn drop_held(&mut self) {
        let first = self.held_first_index;
        let held = std::mem::take(&mut self.held);
        for (k, h) in held.iter().enumerate() {
            self.bad(first + k as u64, h.t());
        }
    }

    /// End of the source. Frames still held after a break never reached confirmation and are
    /// bad lines; a source too short to confirm its start (under [`CONFIRM_FRAMES`] frames)
    /// is emitted as it is.
    pub fn finish(&mut self, out: &mut Vec<T>) {
        if self.t_out.is_none() {
            self.emit_held_as_base(out);
        } else {
            self.drop_held();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::FrameKind;

    fn frame(t: f64) -> CanFrame {
        CanFrame::new(t, "can0".into(), 0x123, false, FrameKind::Classic, &[1, 2]).unwrap()
    }

    /// Feeds frames stamped `ts` and returns the times that came out.
    fn run(ts: &[f64]) -> (Vec<f64>, TimeGuardStats) {
        let mut g = TimeGuard::new(0.25, 1.0);
        let mut out = Vec::new();
        for &t in ts {
            g.push(frame(t), &mut out);
        }
        g.finish(&mut out);
        (out.iter().map(|f| f.t).collect(), g.stats().clone())
    }

    /// `pass` first and `push` for what it refuses gives what `push` alone gives, frame for
    /// frame and in every counter, on logs with bad lines, steps back and forward, and
    /// re-stamped blocks.
    #[test]
    fn pass_then_push_equals_push() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let mut seen = TimeGuardStats::default();
        for case in 0..300 {
            let mut ts = Vec::new();
            let mut t = 1000.0;
            for _ in 0..400 {
                t += (rnd() % 20) as f64 * 0.001;
                let r = rnd() % 1000;
                let shift = match r {
                    0..=4 => 1e6,    // one bad line
                    5..=7 => -30.0,  // a step back
                    8..=9 => 40.0,   // a step forward
                    10..=14 => -0.2, // reordering
                    _ => 0.0,
                };
                if matches!(r, 5..=9) {
                    t += shift;
                    ts.push(t);
                } else {
                    ts.push(t + shift);
                }
            }
            let (want, want_stats) = run(&ts);
            let mut g = TimeGuard::new(0.25, 1.0);
            let mut out = Vec::new();
            for &t in &ts {
                match g.pass(frame(t)) {
                    Ok(f) => out.push(f),
                    Err(f) => g.push(f, &mut out),
                }
            }
            g.finish(&mut out);
            let got: Vec<f64> = out.iter().map(|f| f.t).collect();
            assert_eq!(got, want, "case {case}");
            assert_eq!(g.stats(), &want_stats, "case {case}");
            seen.bad_timestamps += want_stats.bad_timestamps;
            seen.clock_steps += want_stats.clock_steps;
            seen.restamped += want_stats.restamped;
        }
        // The logs did exercise every path of the guard.
        assert!(seen.bad_timestamps > 100, "{seen:?}");
        assert!(seen.clock_steps > 100, "{seen:?}");
        assert!(seen.restamped > 1000, "{seen:?}");
    }

    fn ramp(t0: f64, n: usize) -> Vec<f64> {
        (0..n).map(|k| t0 + k as f64 * 0.01).collect()
    }

    #[test]
    fn clean_log_passes_unchanged() {
        let ts = ramp(100.0, 500);
        let (out, st) = run(&ts);
        assert_eq!(out, ts);
        assert_eq!(st, TimeGuardStats::default());
    }

    #[test]
    fn one_future_frame_is_dropped_and_counted() {
        for bad in [100.0 + 3.0 * 365.25 * 86400.0, 105.0, 1e12] {
            let mut ts = ramp(100.0, 500);
            ts[250] = bad;
            let (out, st) = run(&ts);
            let mut want = ramp(100.0, 500);
            want.remove(250);
            assert_eq!(out, want, "bad = {bad}");
            assert_eq!(st.bad_timestamps, 1);
            assert_eq!(st.first_bad, vec![(250, bad)]);
            assert_eq!(st.clock_steps, 0);
        }
    }

    #[test]
    fn a_bad_first_line_does_not_become_the_base() {
        let mut ts = ramp(100.0, 500);
        ts[0] = 5e9;
        let (out, st) = run(&ts);
        assert_eq!(out, ramp(100.0, 500)[1..].to_vec());
        assert_eq!(st.bad_timestamps, 1);
    }

    #[test]
    fn a_block_moved_back_is_restamped_and_reported() {
        // Frames 200..400 were written 2 s early: the block is put back on the source's
        // time, where it continues from the last good frame, and the clock returns after it.
        let mut ts = ramp(100.0, 600);
        for t in &mut ts[200..400] {
            *t -= 2.0;
        }
        let (out, st) = run(&ts);
        assert_eq!(out.len(), 600);
        assert!(out.windows(2).all(|w| w[1] >= w[0]), "not monotonic");
        let truth = ramp(100.0, 600);
        let worst = out
            .iter()
            .zip(&truth)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // Re-stamped to continue one spacing after the last good frame: the block's own times.
        assert!(worst <= 1e-9, "worst {worst}");
        assert_eq!(st.clock_steps, 2);
        assert_eq!(st.restamped, 200);
        assert_eq!(st.bad_timestamps, 0);
    }

    #[test]
    fn a_block_moved_back_by_less_than_the_jump_limit_does_not_shift_the_rest() {
        // 0.5 s back: after the block the corrected time would still fit (0.5 < jump_s), so
        // only the raw clock's return can end the correction.
        let mut ts = ramp(100.0, 600);
        for t in &mut ts[200..400] {
            *t -= 0.5;
        }
        let (out, st) = run(&ts);
        assert_eq!(out.len(), 600);
        assert_eq!(&out[400..], &ramp(100.0, 600)[400..]);
        assert_eq!(st.clock_steps, 2);
        assert_eq!(st.restamped, 200);
    }

    #[test]
    fn a_forward_gap_is_kept() {
        // The logger stopped for 30 s: a real gap, confirmed by the frames after it.
        let mut ts = ramp(100.0, 300);
        ts.extend(ramp(133.0, 300));
        let (out, st) = run(&ts);
        assert_eq!(out, ts);
        assert_eq!(st.clock_steps, 1);
        assert!(st.steps[0].1 > 29.0);
        assert_eq!(st.restamped, 0);
    }

    #[test]
    fn a_backward_clock_step_keeps_time_monotonic() {
        // The clock was set back by an hour for good.
        let mut ts = ramp(5000.0, 300);
        ts.extend(ramp(5000.0 + 3.0 - 3600.0, 300));
        let (out, st) = run(&ts);
        assert_eq!(out.len(), 600);
        assert!(out.windows(2).all(|w| w[1] >= w[0]));
        assert!(
            (out[599] - (5000.0 + 2.99 + 3.0)).abs() < 0.02,
            "{}",
            out[599]
        );
        assert_eq!(st.clock_steps, 1);
        assert_eq!(st.restamped, 300);
    }

    #[test]
    fn a_short_log_is_emitted_whole() {
        let ts = ramp(1.0, 5);
        assert_eq!(run(&ts).0, ts);
    }
}
