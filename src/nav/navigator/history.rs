//! The navigator's short state history for delayed measurements ([`History`]): the mechanized
//! states of the last `history_s` seconds, kept consistent with every closed-loop correction
//! and position shift applied since each state was recorded.
//!
//! **Lazy corrections.** The navigator corrects its trajectory after every accepted update
//! (10 Hz GNSS, 20 Hz radar, stops), and the history must follow, or a fix compared with an
//! uncorrected past state re-applies the same correction. Applying each correction to all
//! ≈ 300 entries (3 s at 100 Hz; a `sin_cos` and a `wrap_2pi` each) was 13 % of a replay,
//! though a measurement reads only the two entries that bracket its epoch. So a correction is
//! appended to a log, and an entry replays the log records it has not seen yet when it is read.
//! The arithmetic per entry is the same operations on the same values in the same order as the
//! eager loop, so the states read are bit-identical to it.

use std::collections::VecDeque;

use super::{earth, RissState};

/// A mechanization state at its epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Stamped {
    pub t: f64,
    pub s: RissState,
}

/// One change to the recorded trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Correction {
    /// Closed-loop feedback (spec §3.7): the estimated errors are subtracted; in the extended
    /// model the odometer speed is rescaled by `k` and the velocity recomputed from it along
    /// the corrected azimuth before the δv estimates are subtracted.
    Feedback {
        d_lat: f64,
        d_lon: f64,
        d_h: f64,
        d_az: f64,
        d_ve: f64,
        d_vn: f64,
        d_vu: f64,
        k: f64,
        extended: bool,
    },
    /// A position shift that is added (a clock-offset change, a re-anchor).
    Shift { d_lat: f64, d_lon: f64 },
}

impl Correction {
    fn apply(&self, s: &mut RissState) {
        match *self {
            Correction::Feedback {
                d_lat,
                d_lon,
                d_h,
                d_az,
                d_ve,
                d_vn,
                d_vu,
                k,
                extended,
            } => {
                s.lat_rad -= d_lat;
                s.lon_rad -= d_lon;
                s.height_m -= d_h;
                s.azimuth_rad = earth::wrap_2pi(s.azimuth_rad - d_az);
                if extended {
                    s.v_od *= k;
                    let (sa, ca) = s.azimuth_rad.sin_cos();
                    let (sp, cp) = s.pitch_rad.sin_cos();
                    s.v_e = s.v_od * sa * cp;
                    s.v_n = s.v_od * ca * cp;
                    s.v_u = s.v_od * sp;
                }
                s.v_e -= d_ve;
                s.v_n -= d_vn;
                s.v_u -= d_vu;
            }
            Correction::Shift { d_lat, d_lon } => {
                s.lat_rad += d_lat;
                s.lon_rad += d_lon;
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    at: Stamped,
    /// Sequence number of the first log record this entry has not had applied.
    applied: u64,
    /// The same at the time it was recorded (records before it never concern it).
    recorded: u64,
}

/// The state history with its pending corrections.
#[derive(Debug, Clone)]
pub(super) struct History {
    entries: VecDeque<Entry>,
    /// Corrections not yet applied to every entry; `log[i]` has sequence number
    /// `next_seq - log.len() + i`.
    log: VecDeque<Correction>,
    next_seq: u64,
}

impl History {
    pub fn with_capacity(n: usize) -> History {
        History {
            entries: VecDeque::with_capacity(n),
            log: VecDeque::new(),
            next_seq: 0,
        }
    }

    pub fn clear(&mut self) {
        self.entries.clear();
        self.log.clear();
    }

    /// Record the current state (it has every correction so far).
    pub fn push(&mut self, at: Stamped) {
        self.entries.push_back(Entry {
            at,
            applied: self.next_seq,
            recorded: self.next_seq,
        });
    }

    /// Drop the entries older than `max_age_s` before `t`, and the log records no remaining
    /// entry needs (those older than the oldest entry: every entry has applied at least what
    /// existed when it was recorded, and entries are recorded in time order).
    pub fn evict(&mut self, t: f64, max_age_s: f64) {
        while self.entries.front().is_some_and(|e| t - e.at.t > max_age_s) {
            self.entries.pop_front();
        }
        let needed_from = self.entries.front().map_or(self.next_seq, |e| e.recorded);
        let base = self.next_seq - self.log.len() as u64;
        let drop = needed_from.saturating_sub(base).min(self.log.len() as u64) as usize;
        self.log.drain(..drop);
    }

    /// Apply `c` to every entry (lazily: each entry applies it when it is next read).
    pub fn correct(&mut self, c: Correction) {
        if self.entries.is_empty() {
            return;
        }
        self.log.push_back(c);
        self.next_seq += 1;
    }

    /// Replace the newest entry's state by `s` (which already has every correction).
    pub fn set_last(&mut self, s: RissState) {
        let seq = self.next_seq;
        if let Some(e) = self.entries.back_mut() {
            e.at.s = s;
            e.applied = seq;
        }
    }

    /// Time of the oldest entry.
    pub fn first_t(&self) -> Option<f64> {
        self.entries.front().map(|e| e.at.t)
    }

    /// Number of entries with time ≤ `t` (times are non-decreasing).
    pub fn count_at_or_before(&self, t: f64) -> usize {
        self.entries.partition_point(|e| e.at.t <= t)
    }

    /// Entry `i` (0 = oldest) with every correction applied.
    pub fn get(&mut self, i: usize) -> Option<Stamped> {
        let base = self.next_seq - self.log.len() as u64;
        let next = self.next_seq;
        let e = self.entries.get_mut(i)?;
        // `applied >= base` always: records are dropped only below the oldest entry's
        // `recorded`, which is at most any entry's `applied`.
        let from = e.applied.saturating_sub(base) as usize;
        for c in self.log.range(from..) {
            c.apply(&mut e.at.s);
        }
        e.applied = next;
        Some(e.at)
    }

    pub fn first(&mut self) -> Option<Stamped> {
        self.get(0)
    }

    pub fn last(&mut self) -> Option<Stamped> {
        self.get(self.entries.len().checked_sub(1)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(i: usize) -> RissState {
        let x = i as f64;
        RissState {
            lat_rad: 0.6 + 1e-6 * x,
            lon_rad: -2.1 + 2e-6 * x,
            height_m: 30.0 + 0.01 * x,
            azimuth_rad: (0.3 * x).rem_euclid(std::f64::consts::TAU),
            pitch_rad: 0.01 * (0.1 * x).sin(),
            v_od: 10.0 + 0.1 * x,
            v_e: 1.0,
            v_n: 2.0,
            v_u: 0.1,
            ..RissState::default()
        }
    }

    fn feedback(j: usize, extended: bool) -> Correction {
        let y = j as f64 + 1.0;
        Correction::Feedback {
            d_lat: 1e-7 * y,
            d_lon: -3e-7 * y,
            d_h: 0.1 * y.sin(),
            d_az: 0.01 * (1.7 * y).cos(),
            d_ve: if extended { 0.0 } else { 0.01 * y },
            d_vn: -0.02,
            d_vu: 0.003,
            k: 1.0 / (1.0 + 1e-3 * y.sin()),
            extended,
        }
    }

    /// The lazy history against the eager loop it replaces: entries recorded, corrected,
    /// shifted, replaced and evicted in an interleaving, and every entry read at random times,
    /// equal bit for bit.
    #[test]
    fn lazy_corrections_equal_eager_application() {
        for extended in [true, false] {
            let mut lazy = History::with_capacity(8);
            let mut eager: VecDeque<Stamped> = VecDeque::new();
            let mut rng = 0x2545_f491_4f6c_dd1d_u64;
            let mut next = || {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng
            };
            for i in 0..3000 {
                let t = i as f64 * 0.01;
                let at = Stamped { t, s: state(i) };
                lazy.push(at);
                eager.push_back(at);
                lazy.evict(t, 0.5);
                while eager.front().is_some_and(|e| t - e.t > 0.5) {
                    eager.pop_front();
                }
                match next() % 10 {
                    0..=2 => {
                        let c = feedback(i, extended);
                        lazy.correct(c);
                        eager.iter_mut().for_each(|e| c.apply(&mut e.s));
                        if next() % 2 == 0 {
                            let s = state(i + 7);
                            lazy.set_last(s);
                            eager.back_mut().expect("just pushed").s = s;
                        }
                    }
                    3 => {
                        let c = Correction::Shift {
                            d_lat: 1e-8 * i as f64,
                            d_lon: -2e-8,
                        };
                        lazy.correct(c);
                        eager.iter_mut().for_each(|e| c.apply(&mut e.s));
                    }
                    _ => {}
                }
                assert_eq!(lazy.entries.len(), eager.len());
                for _ in 0..(next() % 3) {
                    let k = (next() as usize) % eager.len();
                    assert_eq!(lazy.get(k), Some(eager[k]), "entry {k} at step {i}");
                }
                assert!(
                    lazy.log.len() <= 51,
                    "log bounded by the window: {}",
                    lazy.log.len()
                );
            }
            for (k, e) in eager.iter().enumerate() {
                assert_eq!(lazy.get(k), Some(*e));
            }
            assert_eq!(lazy.last(), eager.back().copied());
            assert_eq!(lazy.first(), eager.front().copied());
        }
    }

    #[test]
    fn corrections_do_not_reach_later_entries_and_clear_empties() {
        let mut h = History::with_capacity(4);
        h.correct(feedback(0, true)); // nothing recorded yet: nothing to correct
        h.push(Stamped {
            t: 0.0,
            s: state(0),
        });
        h.correct(Correction::Shift {
            d_lat: 1.0,
            d_lon: 2.0,
        });
        h.push(Stamped {
            t: 0.1,
            s: state(1),
        });
        assert_eq!(h.get(1).map(|e| e.s), Some(state(1)));
        let first = h.first().map(|e| e.s.lat_rad);
        assert_eq!(first, Some(state(0).lat_rad + 1.0));
        assert_eq!(h.count_at_or_before(0.05), 1);
        assert_eq!(h.first_t(), Some(0.0));
        h.clear();
        assert!(h.entries.is_empty() && h.log.is_empty());
        assert_eq!(h.last(), None);
    }
}
