//! Integrity monitoring (issue 11 items 3 and 4): whom to believe when the chi-square gate keeps
//! rejecting GNSS, and the health flags that say so.
//!
//! A run of gate rejections means the filter and the receiver disagree by more than the
//! covariance admits. Either GNSS is wrong (a step, a spoofing drift) or the dead reckoning is
//! (a bad wheel-speed or yaw-rate stream pulled the position away while the covariance, which
//! trusts those inputs, stayed small). The [`super::gnss_guard`] verdict separates the two:
//!
//! - **GNSS suspect** (a jump or drift of the receiver's own track within `reanchor_min_s`):
//!   the fixes stay rejected; the filter re-anchors to them only after the gate has rejected a
//!   self-consistent track for `reanchor_min_s` (sustained, mutually consistent evidence).
//!   Flags `GNSS_INCONSISTENT` / `GNSS_DRIFT`, then `GNSS_REANCHORED`.
//! - **Dead reckoning suspect** (the receiver's track is self-consistent and its HDOP and
//!   satellites passed validity): after `dr_suspect_after_s` and `dr_suspect_min_fixes`
//!   rejections the position covariance is inflated by the squared innovation (and the heading
//!   and velocity uncertainty reset to their initial values), so the next fix passes the gate
//!   and the filter converges through ordinary updates. Flag `DEAD_RECKONING_SUSPECT`.
//!
//! A single fix — for example the first after an outage — never re-anchors or inflates on its
//! own. Nothing here does I/O: transitions are recorded as [`IntegrityEvent`]s, which the
//! replay prints and the live gateway logs at WARN.

use serde::{Deserialize, Serialize};

use super::gnss_guard::{FixCheck, GnssGuard, GuardStats};

/// Tuning of the dead-reckoning monitor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IntegrityConfig {
    /// Rejections of a self-consistent GNSS track for this long make the dead reckoning
    /// suspect, s.
    pub dr_suspect_after_s: f64,
    /// ... and at least this many rejected fixes.
    pub dr_suspect_min_fixes: u32,
    /// A raised flag stays up this long after its last cause, s.
    pub flag_hold_s: f64,
    /// While the receiver drifts, fixes further than this from the filter are held back, m.
    pub drift_hold_m: f64,
}

impl Default for IntegrityConfig {
    fn default() -> Self {
        IntegrityConfig {
            dr_suspect_after_s: 2.0,
            dr_suspect_min_fixes: 5,
            flag_hold_s: 10.0,
            drift_hold_m: 2.0,
        }
    }
}

impl IntegrityConfig {
    pub(super) fn validate(&self) -> Result<(), (&'static str, f64)> {
        for (name, v) in [
            ("integrity.dr_suspect_after_s", self.dr_suspect_after_s),
            ("integrity.flag_hold_s", self.flag_hold_s),
            ("integrity.drift_hold_m", self.drift_hold_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((name, v));
            }
        }
        if self.dr_suspect_min_fixes < 2 {
            return Err((
                "integrity.dr_suspect_min_fixes",
                f64::from(self.dr_suspect_min_fixes),
            ));
        }
        Ok(())
    }
}

/// Integrity flags of a solution (bit set; `Solution::integrity`, CANAV_Status bits 48..51).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(transparent)]
pub struct IntegrityFlags(pub u8);

impl IntegrityFlags {
    /// The receiver's track jumped and the gate rejects it: GNSS is not followed.
    pub const GNSS_INCONSISTENT: IntegrityFlags = IntegrityFlags(1 << 0);
    /// The receiver's position drifts away from its own velocity (spoofing-like).
    pub const GNSS_DRIFT: IntegrityFlags = IntegrityFlags(1 << 1);
    /// The filter re-anchored to GNSS after sustained consistent evidence.
    pub const GNSS_REANCHORED: IntegrityFlags = IntegrityFlags(1 << 2);
    /// Persistent rejections of a healthy receiver: the dead-reckoning inputs are suspect and
    /// the covariance was inflated.
    pub const DEAD_RECKONING_SUSPECT: IntegrityFlags = IntegrityFlags(1 << 3);

    /// (flag, name), in bit order.
    pub const ALL: [(IntegrityFlags, &'static str); 4] = [
        (Self::GNSS_INCONSISTENT, "gnss_inconsistent"),
        (Self::GNSS_DRIFT, "gnss_drift"),
        (Self::GNSS_REANCHORED, "gnss_reanchored"),
        (Self::DEAD_RECKONING_SUSPECT, "dead_reckoning_suspect"),
    ];

    pub fn contains(self, other: IntegrityFlags) -> bool {
        self.0 & other.0 == other.0
    }

    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// `gnss_drift|dead_reckoning_suspect`, or empty.
    pub fn names(self) -> String {
        Self::ALL
            .iter()
            .filter(|(f, _)| self.contains(*f))
            .map(|(_, n)| *n)
            .collect::<Vec<_>>()
            .join("|")
    }
}

impl std::ops::BitOrAssign for IntegrityFlags {
    fn bitor_assign(&mut self, rhs: IntegrityFlags) {
        self.0 |= rhs.0;
    }
}

/// What kind of transition an [`IntegrityEvent`] records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum IntegrityEventKind {
    GnssJump,
    GnssDriftStart,
    GnssDriftEnd,
    GnssReanchor,
    DeadReckoningSuspect,
}

/// One transition, with the bus time and a human-readable detail.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IntegrityEvent {
    pub t: f64,
    pub kind: IntegrityEventKind,
    pub detail: String,
}

/// Events kept in the report (the counters keep counting past it).
pub const MAX_EVENTS: usize = 32;

/// `summary.json` `navigator.integrity`.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct IntegrityReport {
    pub guard: GuardStats,
    /// Fixes not used because the receiver was drifting.
    pub gnss_held_drift: u64,
    /// Covariance inflations for suspect dead-reckoning inputs.
    pub dead_reckoning_suspect: u64,
    /// Re-anchors after sustained consistent GNSS evidence.
    pub reanchors: u64,
    /// Longest run of consecutive gate rejections, s.
    pub longest_rejection_s: f64,
    /// Events in total (the list holds the first [`MAX_EVENTS`]).
    pub events_total: u64,
    pub events: Vec<IntegrityEvent>,
}

/// What the navigator must do with a rejected fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Keep rejecting.
    Hold,
    /// Inflate the position variance by these (m², north and east), the velocity variance by
    /// `var_v_m2s2` ((m/s)²) and reset heading uncertainty: the dead reckoning is suspect.
    Inflate {
        var_n_m2: f64,
        var_e_m2: f64,
        var_v_m2s2: f64,
    },
    /// Re-anchor position and heading to the fix.
    Reanchor,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Episode {
    t_start: f64,
    fixes: u32,
}

/// See the module docs.
#[derive(Debug, Clone)]
pub struct Integrity {
    cfg: IntegrityConfig,
    guard: GnssGuard,
    episode: Option<Episode>,
    was_drifting: bool,
    last_inflate_t: Option<f64>,
    last_reanchor_t: Option<f64>,
    report: IntegrityReport,
}

impl Integrity {
    pub fn new(cfg: IntegrityConfig, guard: GnssGuard) -> Self {
        Integrity {
            cfg,
            guard,
            episode: None,
            was_drifting: false,
            last_inflate_t: None,
            last_reanchor_t: None,
            report: IntegrityReport::default(),
        }
    }

    /// The report so far (guard counters included).
    pub fn report(&self) -> IntegrityReport {
        let mut r = self.report.clone();
        r.guard = *self.guard.stats();
        r
    }

    /// Carry the counters and events over a navigator restart.
    pub fn continue_report(&mut self, previous: IntegrityReport) {
        self.report = previous;
    }

    fn event(&mut self, t: f64, kind: IntegrityEventKind, detail: String) {
        self.report.events_total += 1;
        if self.report.events.len() < MAX_EVENTS {
            self.report.events.push(IntegrityEvent { t, kind, detail });
        }
    }

    /// Checks a valid fix with the GNSS guard (before the update), `innov_m` = its horizontal
    /// distance from the filter at its epoch. Returns the verdict and whether the fix must be
    /// held back: the receiver's position leaves its velocity *and* the dead reckoning more
    /// than `drift_hold_m`. (A receiver whose velocity lags its position while accelerating
    /// also fails the drift test, but its position agrees with the dead reckoning.)
    pub fn check_fix(
        &mut self,
        t: f64,
        t_tag: f64,
        lat_rad: f64,
        lon_rad: f64,
        vel: Option<(f64, f64)>,
        innov_m: f64,
    ) -> (FixCheck, bool) {
        let c = self.guard.check(t, t_tag, lat_rad, lon_rad, vel);
        if c.jump {
            let r = c.residual_m.unwrap_or(0.0);
            self.event(
                t,
                IntegrityEventKind::GnssJump,
                format!("GNSS position jumped {r:.1} m against its own velocity"),
            );
        }
        if c.drifting && !self.was_drifting {
            let rate = c.drift_mps.unwrap_or(0.0);
            self.event(
                t,
                IntegrityEventKind::GnssDriftStart,
                format!(
                    "GNSS position drifts {rate:.2} m/s away from its velocity: fixes off the dead reckoning held"
                ),
            );
        } else if !c.drifting && self.was_drifting {
            self.event(
                t,
                IntegrityEventKind::GnssDriftEnd,
                "GNSS drift ended".to_string(),
            );
        }
        self.was_drifting = c.drifting;
        let held = c.drifting && (innov_m > self.cfg.drift_hold_m || innov_m.is_nan());
        if held {
            self.report.gnss_held_drift += 1;
        }
        (c, held)
    }

    /// The gate accepted a fix: any rejection episode is over.
    pub fn on_accepted(&mut self) {
        self.episode = None;
    }

    /// The gate rejected a fix at `t` whose innovation (fix − filter) is `innov_ne_m` with
    /// fix sigma `sigma_m`, and `innov_v_mps` in velocity (0 when the fix has none).
    pub fn on_rejected(
        &mut self,
        t: f64,
        innov_ne_m: (f64, f64),
        innov_v_mps: f64,
        sigma_m: f64,
    ) -> Verdict {
        let ep = self.episode.get_or_insert(Episode {
            t_start: t,
            fixes: 0,
        });
        ep.fixes += 1;
        let ep = *ep;
        let dur = t - ep.t_start;
        self.report.longest_rejection_s = self.report.longest_rejection_s.max(dur);
        let off = innov_ne_m.0.hypot(innov_ne_m.1);
        let min_s = self.guard.config().reanchor_min_s;
        let gnss_suspect = self
            .guard
            .last_inconsistent_t()
            .is_some_and(|ti| t - ti < min_s);
        if gnss_suspect {
            // Evidence against the receiver is recent: keep dead-reckoning.
            return Verdict::Hold;
        }
        if self
            .guard
            .last_inconsistent_t()
            .is_some_and(|ti| ti >= ep.t_start - min_s)
        {
            // The receiver misbehaved during this episode (or just before it) and has been
            // consistent for reanchor_min_s since, while still rejected: the new track is real.
            self.episode = None;
            self.last_reanchor_t = Some(t);
            self.report.reanchors += 1;
            self.event(
                t,
                IntegrityEventKind::GnssReanchor,
                format!(
                    "re-anchored to GNSS {off:.1} m away after {dur:.0} s of consistent rejected fixes"
                ),
            );
            return Verdict::Reanchor;
        }
        if dur >= self.cfg.dr_suspect_after_s && ep.fixes >= self.cfg.dr_suspect_min_fixes {
            self.episode = None;
            self.last_inflate_t = Some(t);
            self.report.dead_reckoning_suspect += 1;
            self.event(
                t,
                IntegrityEventKind::DeadReckoningSuspect,
                format!(
                    "{} consecutive GNSS fixes over {dur:.1} s rejected with a consistent receiver, {off:.1} m from the solution: dead-reckoning inputs suspect, covariance inflated",
                    ep.fixes
                ),
            );
            let s2 = sigma_m * sigma_m;
            return Verdict::Inflate {
                var_n_m2: innov_ne_m.0 * innov_ne_m.0 + s2,
                var_e_m2: innov_ne_m.1 * innov_ne_m.1 + s2,
                var_v_m2s2: innov_v_mps * innov_v_mps,
            };
        }
        Verdict::Hold
    }

    /// The flags at time `t`.
    pub fn flags(&self, t: f64) -> IntegrityFlags {
        let hold = self.cfg.flag_hold_s;
        let recent = |x: Option<f64>| x.is_some_and(|x| t >= x - 1e-9 && t - x <= hold);
        let mut f = IntegrityFlags::default();
        let min_s = self.guard.config().reanchor_min_s;
        let rejecting = self.episode.is_some();
        if recent(self.guard.last_jump_t())
            || (rejecting && self.guard.last_jump_t().is_some_and(|tj| t - tj < min_s))
        {
            f |= IntegrityFlags::GNSS_INCONSISTENT;
        }
        if self.guard.drifting() {
            f |= IntegrityFlags::GNSS_DRIFT;
        }
        if recent(self.last_reanchor_t) {
            f |= IntegrityFlags::GNSS_REANCHORED;
        }
        if recent(self.last_inflate_t) {
            f |= IntegrityFlags::DEAD_RECKONING_SUSPECT;
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::super::gnss_guard::GuardConfig;
    use super::*;

    fn monitor() -> Integrity {
        Integrity::new(
            IntegrityConfig::default(),
            GnssGuard::new(GuardConfig::default()),
        )
    }

    /// Fixes of a car going north at 20 m/s from t = 0, `offset(t)` metres north of the truth,
    /// with the true velocity; each one rejected by the (imagined) gate while `rejected(t)`.
    fn feed(
        m: &mut Integrity,
        secs: f64,
        offset: impl Fn(f64) -> f64,
        rejected: impl Fn(f64) -> bool,
    ) -> Vec<(f64, Verdict)> {
        let rm = super::super::earth::r_m(0.6);
        let mut out = Vec::new();
        for k in 0..(secs * 10.0) as usize {
            let t = k as f64 * 0.1;
            let lat = 0.6 + (20.0 * t + offset(t)) / rm;
            let (_, held) = m.check_fix(t, t, lat, 0.1, Some((0.0, 20.0)), offset(t).abs());
            if held {
                continue;
            }
            if rejected(t) {
                out.push((t, m.on_rejected(t, (offset(t), 0.0), 0.0, 2.5)));
            } else {
                m.on_accepted();
            }
        }
        out
    }

    #[test]
    fn a_step_is_held_for_thirty_seconds_then_reanchored_once() {
        let mut m = monitor();
        // After the re-anchor at t0+50 the filter sits on the new track: the gate accepts.
        let v = feed(
            &mut m,
            70.0,
            |t| if t >= 20.0 { 500.0 } else { 0.0 },
            |t| (20.0..50.15).contains(&t),
        );
        let first = v.iter().find(|(_, d)| *d != Verdict::Hold).copied();
        assert_eq!(first.map(|f| f.1), Some(Verdict::Reanchor));
        let t = first.map_or(0.0, |f| f.0);
        assert!((50.0..50.15).contains(&t), "re-anchored at {t}");
        assert!(m.flags(25.0).contains(IntegrityFlags::GNSS_INCONSISTENT));
        assert!(m.flags(55.0).contains(IntegrityFlags::GNSS_REANCHORED));
        assert_eq!(m.report().reanchors, 1);
        assert_eq!(m.report().dead_reckoning_suspect, 0);
    }

    #[test]
    fn a_consistent_receiver_rejected_for_two_seconds_inflates_once_per_episode() {
        let mut m = monitor();
        // The filter is 14 m off (the receiver is fine): every fix from t = 20 is rejected.
        let v = feed(&mut m, 30.0, |_| 0.0, |t| t >= 20.0);
        let acts: Vec<(f64, Verdict)> =
            v.into_iter().filter(|(_, d)| *d != Verdict::Hold).collect();
        // 20.0 .. 22.0 is 2 s and 21 fixes; then a new episode starts, again 2 s later, ...
        assert_eq!(acts.len(), 4, "{acts:?}");
        assert!((22.0..22.15).contains(&acts[0].0), "{acts:?}");
        assert!(matches!(acts[0].1, Verdict::Inflate { .. }));
        let f = |t: f64| m.flags(t).contains(IntegrityFlags::DEAD_RECKONING_SUSPECT);
        assert!(f(29.0));
        // Held flag_hold_s after the last inflation (t0+28.3), then down.
        assert!(!f(38.5));
        assert!(!m.flags(29.0).contains(IntegrityFlags::GNSS_INCONSISTENT));
    }

    #[test]
    fn a_single_rejected_fix_does_nothing() {
        let mut m = monitor();
        let v = feed(
            &mut m,
            10.0,
            |t| if (5.0..5.05).contains(&t) { 30.0 } else { 0.0 },
            |_| false,
        );
        assert!(v.is_empty());
        assert_eq!(m.on_rejected(11.0, (30.0, 0.0), 0.0, 2.5), Verdict::Hold);
        m.on_accepted();
        assert_eq!(m.report().dead_reckoning_suspect, 0);
        assert_eq!(m.report().reanchors, 0);
    }

    #[test]
    fn drifting_fixes_are_held_and_flagged() {
        let mut m = monitor();
        let mut held = 0;
        let rm = super::super::earth::r_m(0.6);
        for k in 0..400 {
            let t = k as f64 * 0.1;
            let off = (t - 10.0).max(0.0);
            let (_, h) = m.check_fix(
                t,
                t,
                0.6 + (20.0 * t + off) / rm,
                0.1,
                Some((0.0, 20.0)),
                off,
            );
            held += usize::from(h);
        }
        // Flagged 4 s into the drift, held from then on.
        assert!((255..=262).contains(&held), "held {held}");
        assert!(m.flags(39.9).contains(IntegrityFlags::GNSS_DRIFT));
        assert_eq!(
            m.report().events[0].kind,
            IntegrityEventKind::GnssDriftStart
        );
    }
}
