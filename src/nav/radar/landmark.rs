//! Stationary-object landmarks: radar odometry of the heading.
//!
//! A track the Doppler fit labels stationary in `min_stationary_cycles` consecutive cycles is a
//! landmark. The tracker keeps a **key frame**: the radar-frame positions of every landmark at
//! one cycle. A later cycle that still sees some of them fixes the host's planar motion since
//! the key: with positions p relative to the reference point (forward, left) and a host that
//! turns by Δψ (positive left) while its reference point moves along a circular arc of chord s
//! (a car's reference point has no sideways velocity, so the chord points at Δψ/2),
//!
//! ```text
//! p1 = R(−Δψ) (p0 − s (cos Δψ/2, sin Δψ/2))
//! ```
//!
//! solved jointly over all landmarks common to both frames by weighted Gauss–Newton with the
//! odometer distance as a prior on s (the lateral drift carries the heading: a landmark x ahead
//! moves sideways by ≈ x·Δψ). The heading change goes to the filter as
//! [`RadarAid::HeadingChange`] (azimuth change = −Δψ), independent of the gyro.
//!
//! Windows are **chained and never overlap**: the end of one is the key frame of the next
//! (with every landmark seen there), so each window's innovation contains the gyro's azimuth
//! random walk of that window exactly once, as the filter's update assumes
//! ([`super::update::heading_change`]). Where a window ends is chosen for the information it
//! carries: over landmarks i common to both ends, at mean forward distance x̄ᵢ and position 1σ
//! σ₀ᵢ, σ₁ᵢ at the ends, the heading change has variance V ≈ 1 / I with I = Σ x̄ᵢ² / (σ₀ᵢ² +
//! σ₁ᵢ²), whatever the window's length T (the landmark noise is at the ends, not
//! accumulated). Chained over a drive of length D the radar's azimuth then walks with variance
//! D / (T·I), and a window tells the gyro bias with precision T²·I, i.e. T·I per second —
//! both say: end the window where T·I is largest. The tracker keeps the frames since the key
//! and, once the window can grow no more (none of its landmarks seen for `FLICKER_S`, or
//! `max_window_s` reached), closes it at the frame of largest T·I among those at least
//! `min_window_s` after the key; the frames after it are judged again against the new key.
//! Losing one of several landmarks, or a detection missing for a cycle, therefore does not cut
//! a window short; the aid comes at most `max_window_s` late,
//! inside the navigator's state history.
//!
//! The noise of one landmark position is lateral
//! `lateral_sigma_m` + range × `bearing_sigma_rad` and `range_sigma_m` along; measured on the
//! real RAV4 drive against comma's reference trajectory (world-fixed objects, 20–120 m) the
//! lateral error is 0.09 m at 30 m, 0.10 m at 50 m, 0.12 m at 70 m — about 0.1° of bearing,
//! smoothed by the radar's tracker (lag-one correlation 0.6–0.9 at 20 Hz) — so one landmark
//! gives a heading change to about 0.15° whatever the window length, and the radar's heading
//! aid is worth as much as the windows are long and the landmarks many.
//!
//! **Per-track bearing bias.** A radar may report each object at a bearing off by an amount of
//! its own, constant along the track (the simulator can add one: `track_bearing_sigma_deg`). A
//! bias β of a landmark approached by s over a window at mean distance x̄ moves it sideways by
//! β·s, which the fit reads as a heading change g·β, g = ∂Δψ/∂β ≈ s/x̄. β cannot be separated
//! from the gyro bias on one track: the landmark's lateral residual under a gyro-bias error δb
//! is r₀·δb·t − v·δb·t²/2 and under β it is r₀·β − v·β·t, the constant absorbed by the
//! landmark's unknown lateral offset, the linear terms equal for δb = −v·β/r₀ — differencing
//! bearings or offsets along the track does not cancel it; only the quadratic term (the host's
//! own lateral drift) and other tracks, with independent biases, tell them apart. The windows
//! of one track share one β, so their heading-change errors add up along the track (G·β after
//! windows with sensitivities g₁…g_K, G = Σg): each window is charged the *increment* of that
//! variance, σ_β²((G + g)² − G²), so the chained windows of a track, which the filter takes as
//! independent, carry together exactly the variance of the track's whole heading change, and a
//! long track tells the gyro no more than its bias allows (σ_β = `track_bearing_sigma_rad`,
//! from the profile; 0: none). Treating each window's σ_β·g as independent instead would let a
//! track spanning many windows average its own bias away. On the real RAV4 drive the bias is
//! not distinguishable from zero: the heading change over each world-fixed track's life
//! (34 tracks, 5–120 m) against comma's reference has variance 0.23² + (0.18 g)² deg², the
//! 0.18° with a 90 % bootstrap interval reaching 0 (`bench/real/radar_boresight.py`), so the
//! profile leaves σ_β at 0.
//!
//! A slot whose position jumps by more than the host motion explains (the radar reassigned it
//! to another object) starts a new track. A track whose Doppler says stationary but which does
//! not stay put in the world is no landmark either: each track carries an anchor, a point fixed
//! in the world moved with the host's motion since it was set (re-set every `ANCHOR_S`), and
//! the stationary streak restarts when the track leaves it by more than its noise and the
//! odometer's error allow. That is the ground reflection: a return at an almost fixed range
//! ahead (spec §5.2 step 1) whose range rate is the ground's, −v cos θ. In simulation
//! (urban_6x60, xbow, seed 1) it made a third of all windows (153 of 478): one "landmark" about
//! 5 m ahead of the radar that stays there while the car drives 10–27 m, each window refused
//! by the residual gate. The real RAV4's radar suppresses it (no valid track at that range).

use std::collections::HashMap;

use super::config::LandmarkConfig;
use super::doppler::Geometry;
use super::{RadarAid, RadarContext};
use crate::nav::RadarTarget;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Track {
    /// Latest sample (any label).
    t: f64,
    p: [f64; 2],
    /// Consecutive stationary labels.
    streak: u32,
    /// Bumped when the slot is taken by another object (its key-frame positions are void).
    generation: u32,
    /// Where a world-fixed object seen at `anchor_t` would be now, and the host's distance
    /// travelled since.
    anchor: [f64; 2],
    anchor_t: f64,
    anchor_dist_m: f64,
}

/// One object's life in a slot: (slot id, generation).
type TrackKey = (u16, u32);

/// How long an anchor is kept before it is re-set to the latest position, s (the odometer's
/// and the gyro's errors grow with it, a reflection's offset with the distance driven).
const ANCHOR_S: f64 = 2.0;

/// A stationary-labelled track that left its anchor by more than this is not world-fixed:
/// 4σ of the position difference (two samples of ~0.2 m range noise) plus 2 % of the distance
/// travelled since the anchor (odometer scale and heading errors), m.
fn anchor_tolerance(range_m: f64, dist_m: f64) -> f64 {
    0.8 + 0.01 * range_m.abs() + 0.02 * dist_m.abs()
}

/// How long none of a window's landmarks may be seen before the window can grow no more, s
/// (a few cycles: the RAV4 radar and the simulated one drop a seen object for single cycles).
const FLICKER_S: f64 = 0.3;

/// The landmarks of one cycle: time, filter azimuth, GNSS held the filter, odometer distance
/// since the tracker started, and per landmark (slot, generation, radar-frame position
/// forward/left).
#[derive(Debug, Clone, PartialEq)]
struct Frame {
    t: f64,
    azimuth_rad: f64,
    gnss: bool,
    odo_m: f64,
    marks: Vec<(u16, u32, [f64; 2])>,
}

impl Frame {
    fn common(&self, other: &Frame) -> usize {
        self.marks
            .iter()
            .filter(|(id, g, _)| other.marks.iter().any(|(i, h, _)| i == id && h == g))
            .count()
    }
}

/// Online boresight misalignment: Δψ_radar(α) ≈ Δψ_radar(0) + g α is fitted to the filter's
/// heading change while GNSS holds it (weighted, exponentially forgotten, prior from the
/// profile).
///
/// Its 1σ is the fit's formal one scaled by the Birge ratio √(χ²/(n − 1)) when that exceeds 1:
/// the windows' variances are modelled, and where the residuals scatter more than they say
/// (a filter heading that is itself off while its gyro bias converges, landmark errors the
/// model lacks), the formal σ would claim a boresight known better than it is. Every window
/// of an outage then reads that error through its g, so an overconfident σ_α sends the
/// heading wrong by Σg·δα (the simulated twin with real-length tracks: docs/results.md,
/// issue 9, session 16). On the real RAV4 drive it barely acts: the outage replays' medians
/// over the clock seeds are unchanged, and with GNSS throughout σ_α ends at 0.0927° for 0.0915°.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Misalignment {
    prior: f64,
    prior_w: f64,
    /// Forgotten sums over the windows k: g²/v, g·e/v, e²/v and the count.
    sgg: f64,
    sge: f64,
    see: f64,
    sn: f64,
    last_t: Option<f64>,
    samples: u64,
}

impl Misalignment {
    fn new(prior: f64, sigma: f64) -> Self {
        Misalignment {
            prior,
            prior_w: 1.0 / sigma.max(1e-5).powi(2),
            sgg: 0.0,
            sge: 0.0,
            see: 0.0,
            sn: 0.0,
            last_t: None,
            samples: 0,
        }
    }

    /// One window ending at `t`: e = g α + noise of variance `var`; older windows are
    /// forgotten with time constant `tau_s`.
    fn add(&mut self, t: f64, g: f64, e: f64, var: f64, tau_s: f64) {
        if let Some(t0) = self.last_t {
            let k = (-(t - t0).max(0.0) / tau_s).exp();
            self.sgg *= k;
            self.sge *= k;
            self.see *= k;
            self.sn *= k;
        }
        self.last_t = Some(t);
        if e.is_finite() && g.is_finite() && var > 0.0 {
            self.sgg += g * g / var;
            self.sge += g * e / var;
            self.see += e * e / var;
            self.sn += 1.0;
            self.samples += 1;
        }
    }

    fn value(&self) -> f64 {
        (self.prior_w * self.prior + self.sge) / (self.prior_w + self.sgg)
    }

    fn sigma(&self) -> f64 {
        let a = self.value();
        // Σ (e − g a)²/v over the windows (the prior's own term left out).
        let chi2 = self.see - 2.0 * a * self.sge + a * a * self.sgg;
        let birge = if self.sn > 2.0 {
            (chi2 / (self.sn - 1.0)).max(1.0)
        } else {
            1.0
        };
        (birge / (self.prior_w + self.sgg)).sqrt()
    }
}

/// Heading change of one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingFit {
    /// Heading change, rad, positive left (counter-clockwise).
    pub d_psi_rad: f64,
    pub var: f64,
    /// Chord of the reference point's path, m.
    pub chord_m: f64,
    pub used: usize,
    pub dropped: usize,
    /// Largest normalized residual of the landmarks kept (odometer prior included).
    pub max_z: f64,
}

/// Follows landmarks and emits heading changes over chained key-frame windows.
#[derive(Debug, Clone)]
pub struct LandmarkTracker {
    cfg: LandmarkConfig,
    geo: Geometry,
    tracks: HashMap<u16, Track>,
    key: Option<Frame>,
    /// Frames after the key, oldest first (candidate window ends).
    after: Vec<Frame>,
    last_t: Option<f64>,
    odo_m: f64,
    align: Misalignment,
    windows: u64,
    fits: u64,
    short: u64,
    slot_reuse: u64,
    not_fixed: u64,
    rejected: u64,
    landmarks_used: u64,
    /// Heading changes (and their landmark pairs) emitted without GNSS at the window's end:
    /// on a replay with one outage, the landmark aid that outage got.
    fits_no_gnss: u64,
    landmarks_used_no_gnss: u64,
    /// Per track (slot, generation): Σ g of its windows so far (module doc, per-track bearing
    /// bias).
    spent_g: HashMap<TrackKey, f64>,
    /// Σ over emitted windows of the per-track bias variance charged, rad² (report).
    track_bias_var: f64,
}

impl LandmarkTracker {
    /// `yaw_sigma_rad`: prior 1σ of the boresight misalignment (its prior value is the
    /// geometry's).
    pub fn new(cfg: LandmarkConfig, geo: Geometry, yaw_sigma_rad: f64) -> Self {
        LandmarkTracker {
            cfg,
            geo,
            tracks: HashMap::new(),
            key: None,
            after: Vec::new(),
            last_t: None,
            odo_m: 0.0,
            align: Misalignment::new(geo.yaw_left_rad, yaw_sigma_rad),
            windows: 0,
            fits: 0,
            short: 0,
            slot_reuse: 0,
            not_fixed: 0,
            rejected: 0,
            landmarks_used: 0,
            fits_no_gnss: 0,
            landmarks_used_no_gnss: 0,
            spent_g: HashMap::new(),
            track_bias_var: 0.0,
        }
    }

    pub fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![
            ("landmark_windows", self.windows),
            ("landmark_fits", self.fits),
            ("landmark_short", self.short),
            ("landmark_slot_reuse", self.slot_reuse),
            ("landmark_not_world_fixed", self.not_fixed),
            ("landmark_rejected", self.rejected),
            ("landmark_pairs_used", self.landmarks_used),
            ("landmark_fits_no_gnss", self.fits_no_gnss),
            ("landmark_pairs_used_no_gnss", self.landmarks_used_no_gnss),
            ("misalignment_samples", self.align.samples),
        ]
    }

    /// Σ of the per-track bearing-bias variance charged to the emitted windows, rad².
    pub fn track_bias_var(&self) -> f64 {
        self.track_bias_var
    }

    /// Boresight misalignment estimate and its 1σ, rad (positive: looking left).
    pub fn misalignment(&self) -> (f64, f64) {
        (self.align.value(), self.align.sigma())
    }

    /// Solves the window from the key frame `a` to `b` and emits its heading change.
    fn close(&mut self, a: &Frame, b: &Frame, out: &mut Vec<RadarAid>) {
        if b.t - a.t < self.cfg.min_window_s {
            self.short += 1;
            return;
        }
        let common: Vec<(TrackKey, [f64; 2], [f64; 2])> = a
            .marks
            .iter()
            .filter_map(|(id, g, ma)| {
                b.marks
                    .iter()
                    .find(|(i, h, _)| i == id && h == g)
                    .map(|(_, _, mb)| ((*id, *g), *ma, *mb))
            })
            .collect();
        if common.is_empty() {
            return;
        }
        self.windows += 1;
        let cfg = self.cfg;
        let s0 = b.odo_m - a.odo_m;
        // `only`: perturb the bearing of that landmark alone (its own bias), else of all (the
        // common boresight).
        let solve = |yaw: f64, eps: f64, only: Option<usize>| {
            let pairs: Vec<_> = common
                .iter()
                .enumerate()
                .map(|(k, (_, ma, mb))| {
                    let y = if only.is_none_or(|j| j == k) {
                        yaw + eps
                    } else {
                        yaw
                    };
                    (
                        self.geo.body_position(*ma, y),
                        self.geo.body_position(*mb, y),
                    )
                })
                .collect();
            solve_heading(&pairs, &cfg, s0)
        };
        let (yaw, yaw_sigma) = self.misalignment();
        let eps = 1e-3;
        let (Some(f), Some(f_eps)) = (solve(yaw, 0.0, None), solve(yaw, eps, None)) else {
            self.rejected += 1;
            return;
        };
        if f.max_z > cfg.residual_gate {
            self.rejected += 1;
            return;
        }
        let g = (f_eps.d_psi_rad - f.d_psi_rad) / eps;
        // Per-track bias: each landmark's sensitivity g_k, charged as the increment of its
        // track's accumulated variance (module doc). A landmark the fit dropped has g_k ≈ 0.
        let sb2 = cfg.track_bearing_sigma_rad.powi(2);
        let mut var_track = 0.0;
        if sb2 > 0.0 {
            for (k, (key, _, _)) in common.iter().enumerate() {
                let Some(fk) = solve(yaw, eps, Some(k)) else {
                    continue;
                };
                let gk = (fk.d_psi_rad - f.d_psi_rad) / eps;
                if !gk.is_finite() {
                    continue;
                }
                let spent = self.spent_g.entry(*key).or_insert(0.0);
                var_track += sb2 * ((*spent + gk).powi(2) - spent.powi(2)).max(0.0);
                *spent += gk;
            }
        }
        if a.gnss && b.gnss {
            // Calibrate α against the GNSS-held filter: ψ(α) = ψ(yaw) + g (α − yaw).
            let psi_filter = -crate::nav::earth::wrap_pi(b.azimuth_rad - a.azimuth_rad);
            let e = psi_filter - f.d_psi_rad + g * yaw;
            let var = f.var + var_track + (self.cfg.filter_heading_sigma_rad).powi(2);
            self.align.add(b.t, g, e, var, self.cfg.misalignment_tau_s);
        }
        if self.cfg.outages_only && b.gnss {
            return;
        }
        self.fits += 1;
        self.landmarks_used += f.used as u64;
        if !b.gnss {
            self.fits_no_gnss += 1;
            self.landmarks_used_no_gnss += f.used as u64;
        }
        self.track_bias_var += var_track;
        out.push(RadarAid::HeadingChange {
            t0: a.t,
            t1: b.t,
            d_azimuth_rad: -f.d_psi_rad,
            var: f.var + (g * yaw_sigma).powi(2) + var_track,
        });
    }

    /// One cycle; `stationary` are the Doppler labels (empty: no fit this cycle).
    pub fn cycle(
        &mut self,
        targets: &[RadarTarget],
        stationary: &[bool],
        ctx: &RadarContext,
        out: &mut Vec<RadarAid>,
    ) {
        let t = ctx.t;
        if !(t.is_finite() && ctx.speed_mps.is_finite() && ctx.yaw_rate_rps.is_finite()) {
            return;
        }
        let c = self.cfg;
        let dt_cycle = self.last_t.map_or(0.0, |p| t - p);
        self.last_t = Some(t);
        if !(0.0..0.5).contains(&dt_cycle) {
            // A gap in the radar (or time going back): no window spans it.
            self.key = None;
            self.after.clear();
        } else {
            self.odo_m += ctx.speed_mps * dt_cycle;
        }
        let mut marks = Vec::with_capacity(targets.len());
        let mut seen: Vec<u16> = Vec::with_capacity(targets.len());
        for (i, tg) in targets.iter().enumerate() {
            if !(tg.valid && tg.range_m.is_finite() && tg.lateral_m.is_finite()) {
                continue;
            }
            let m = [tg.range_m, -tg.lateral_m];
            let p = self.geo.position(tg);
            let in_range = (c.min_range_m..=c.max_range_m).contains(&p[0]);
            let st = stationary.get(i).copied().unwrap_or(false) && in_range;
            seen.push(tg.id);
            let mut tr = match self.tracks.get(&tg.id).copied() {
                Some(old) => {
                    let dt = t - old.t;
                    // Where a stationary object would be now, from the host's motion.
                    let dpsi = ctx.yaw_rate_rps * dt;
                    let dx = ctx.speed_mps * dt;
                    let q = [
                        old.p[0] - dx + dpsi * old.p[1],
                        old.p[1] - dpsi * (old.p[0] - dx),
                    ];
                    let jump = (p[0] - q[0]).hypot(p[1] - q[1]);
                    let tol = 1.5 + 0.03 * p[0].abs();
                    if dt > 0.0 && dt < 0.5 && jump < tol {
                        let a = [
                            old.anchor[0] - dx + dpsi * old.anchor[1],
                            old.anchor[1] - dpsi * (old.anchor[0] - dx),
                        ];
                        let dist = old.anchor_dist_m + dx.abs();
                        let off = (p[0] - a[0]).hypot(p[1] - a[1]);
                        if off > anchor_tolerance(p[0], dist) {
                            if old.streak > 0 {
                                self.not_fixed += 1;
                            }
                            Track {
                                t,
                                p,
                                streak: 0,
                                anchor: p,
                                anchor_t: t,
                                anchor_dist_m: 0.0,
                                ..old
                            }
                        } else if t - old.anchor_t > ANCHOR_S {
                            Track {
                                t,
                                p,
                                anchor: p,
                                anchor_t: t,
                                anchor_dist_m: 0.0,
                                ..old
                            }
                        } else {
                            Track {
                                t,
                                p,
                                anchor: a,
                                anchor_dist_m: dist,
                                ..old
                            }
                        }
                    } else {
                        if old.streak >= c.min_stationary_cycles && jump >= tol {
                            self.slot_reuse += 1;
                        }
                        Track {
                            t,
                            p,
                            streak: 0,
                            generation: old.generation.wrapping_add(1),
                            anchor: p,
                            anchor_t: t,
                            anchor_dist_m: 0.0,
                        }
                    }
                }
                None => Track {
                    t,
                    p,
                    streak: 0,
                    generation: 0,
                    anchor: p,
                    anchor_t: t,
                    anchor_dist_m: 0.0,
                },
            };
            if st {
                tr.streak += 1;
                if tr.streak >= c.min_stationary_cycles {
                    marks.push((tg.id, tr.generation, m));
                }
            } else if stationary.is_empty() {
                // No Doppler fit this cycle (too few returns, a stop): nothing is known about
                // the label, so an established landmark stays one (the jump test above still
                // catches a reassigned slot, the fit's residual gate an object that moved).
                if in_range && tr.streak >= c.min_stationary_cycles {
                    marks.push((tg.id, tr.generation, m));
                }
            } else {
                tr.streak = 0;
            }
            self.tracks.insert(tg.id, tr);
        }
        self.tracks
            .retain(|id, tr| seen.contains(id) || t - tr.t < 0.5);
        // A track's bias budget ends with the track (a new object in the slot has its own).
        let tracks = &self.tracks;
        self.spent_g
            .retain(|(id, g), _| tracks.get(id).is_some_and(|tr| tr.generation == *g));
        let now = Frame {
            t,
            azimuth_rad: ctx.azimuth_rad,
            gnss: ctx.gnss_valid,
            odo_m: self.odo_m,
            marks,
        };
        if self.key.is_none() {
            self.key = (!now.marks.is_empty()).then_some(now);
            return;
        }
        self.after.push(now);
        self.settle(out);
    }

    /// Information on the heading change between frames `a` and `b` (module doc: I).
    fn info(&self, a: &Frame, b: &Frame) -> f64 {
        let c = &self.cfg;
        let var =
            |m: &[f64; 2]| (c.lateral_sigma_m + m[0].hypot(m[1]) * c.bearing_sigma_rad).powi(2);
        a.marks
            .iter()
            .filter_map(|(id, g, ma)| {
                b.marks
                    .iter()
                    .find(|(i, h, _)| i == id && h == g)
                    .map(|(_, _, mb)| (0.5 * (ma[0] + mb[0])).powi(2) / (var(ma) + var(mb)))
            })
            .sum()
    }

    /// Closes windows that can grow no more, each at its frame of largest T·I (module doc).
    fn settle(&mut self, out: &mut Vec<RadarAid>) {
        let c = self.cfg;
        loop {
            let (Some(key), Some(last)) = (self.key.as_ref(), self.after.last()) else {
                return;
            };
            // A landmark missing for a cycle or two is a detection that flickered, not an
            // object gone: the window still grows while one was seen within FLICKER_S.
            let t_seen = self
                .after
                .iter()
                .rev()
                .find(|f| f.common(key) > 0)
                .map_or(key.t, |f| f.t);
            if last.t - t_seen < FLICKER_S && last.t - key.t < c.max_window_s {
                return;
            }
            let best = self
                .after
                .iter()
                .enumerate()
                .filter(|(_, f)| f.t - key.t >= c.min_window_s)
                .map(|(j, f)| (j, (f.t - key.t) * self.info(key, f)))
                .filter(|(_, score)| *score > 0.0)
                .max_by(|x, y| x.1.total_cmp(&y.1));
            match best {
                Some((j, _)) => {
                    let key = key.clone();
                    let end = self.after[j].clone();
                    self.close(&key, &end, out);
                    self.after.drain(..=j);
                    self.key = Some(end);
                }
                None => {
                    // Every landmark of the key went within `min_window_s`: start again at
                    // the latest frame.
                    self.short += 1;
                    let last = self.after.pop();
                    self.after.clear();
                    self.key = last.filter(|f| !f.marks.is_empty());
                }
            }
        }
    }
}

/// p1 predicted from p0 for a host motion (chord s, heading change ψ).
fn predict(p0: [f64; 2], s: f64, psi: f64) -> [f64; 2] {
    let (sh, ch) = (0.5 * psi).sin_cos();
    let d = [p0[0] - s * ch, p0[1] - s * sh];
    let (sp, cp) = psi.sin_cos();
    [cp * d[0] + sp * d[1], -sp * d[0] + cp * d[1]]
}

/// Weighted Gauss–Newton for (s, Δψ) over landmark pairs (p0 at the key, p1 now), dropping
/// the worst landmark while its normalized residual exceeds the gate.
/// `s0` is the odometer's distance over the window, a prior on the chord with 1σ
/// `odo_sigma_frac` × s0 + 0.05 m (it makes a single landmark usable; the heading rests on the
/// landmarks' lateral drift either way).
pub fn solve_heading(
    pairs: &[([f64; 2], [f64; 2])],
    cfg: &LandmarkConfig,
    s0: f64,
) -> Option<HeadingFit> {
    let s_var = (cfg.odo_sigma_frac * s0.abs() + 0.05).powi(2);
    let mut active: Vec<bool> = vec![true; pairs.len()];
    let sig = |p: &[f64; 2]| {
        let r = p[0].hypot(p[1]);
        let lat = cfg.lateral_sigma_m + r * cfg.bearing_sigma_rad;
        // Both ends are noisy.
        (2.0 * cfg.range_sigma_m.powi(2), 2.0 * lat.powi(2).max(1e-8))
    };
    let mut dropped = 0;
    loop {
        let used: Vec<usize> = (0..pairs.len()).filter(|&i| active[i]).collect();
        if used.is_empty() {
            return None;
        }
        let (mut s, mut psi) = (if s0.is_finite() { s0 } else { 0.0 }, 0.0);
        let mut info = [[0.0; 2]; 2];
        for _ in 0..8 {
            let mut jtj = [[0.0; 2]; 2];
            let mut jtr = [0.0; 2];
            for &i in &used {
                let (p0, p1) = pairs[i];
                let (vx, vy) = sig(&p0);
                let q = predict(p0, s, psi);
                let eps = 1e-6;
                let qs = predict(p0, s + eps, psi);
                let qp = predict(p0, s, psi + eps);
                for (k, w) in [(0usize, 1.0 / vx), (1, 1.0 / vy)] {
                    let r = p1[k] - q[k];
                    let j = [(qs[k] - q[k]) / eps, (qp[k] - q[k]) / eps];
                    for a in 0..2 {
                        jtr[a] += w * j[a] * r;
                        for b in 0..2 {
                            jtj[a][b] += w * j[a] * j[b];
                        }
                    }
                }
            }
            if s0.is_finite() {
                jtj[0][0] += 1.0 / s_var;
                jtr[0] += (s0 - s) / s_var;
            }
            let det = jtj[0][0] * jtj[1][1] - jtj[0][1] * jtj[1][0];
            if !(det.is_finite() && det > 0.0) {
                return None;
            }
            let ds = (jtj[1][1] * jtr[0] - jtj[0][1] * jtr[1]) / det;
            let dp = (jtj[0][0] * jtr[1] - jtj[1][0] * jtr[0]) / det;
            s += ds;
            psi += dp;
            info = jtj;
            if ds.abs() < 1e-6 && dp.abs() < 1e-9 {
                break;
            }
        }
        if !(s.is_finite() && psi.is_finite() && psi.abs() < 1.0) {
            return None;
        }
        // Normalized residuals; chi² for the variance scale.
        let mut chi2 = if s0.is_finite() {
            (s - s0).powi(2) / s_var
        } else {
            0.0
        };
        let mut worst: Option<(usize, f64)> = None;
        for &i in &used {
            let (p0, p1) = pairs[i];
            let (vx, vy) = sig(&p0);
            let q = predict(p0, s, psi);
            let e = (p1[0] - q[0]).powi(2) / vx + (p1[1] - q[1]).powi(2) / vy;
            chi2 += e;
            let z = e.sqrt();
            if worst.is_none_or(|(_, wz)| z > wz) {
                worst = Some((i, z));
            }
        }
        if let Some((i, z)) = worst {
            if z > cfg.residual_gate && used.len() > 1 {
                active[i] = false;
                dropped += 1;
                continue;
            }
        }
        let det = info[0][0] * info[1][1] - info[0][1] * info[1][0];
        let dof = (2 * used.len() + usize::from(s0.is_finite())).saturating_sub(2);
        let inflate = if dof > 0 {
            (chi2 / dof as f64).max(1.0)
        } else {
            1.0
        };
        let var = info[0][0] / det * inflate;
        if !(var.is_finite() && var > 0.0) {
            return None;
        }
        return Some(HeadingFit {
            d_psi_rad: psi,
            var,
            chord_m: s,
            used: used.len(),
            dropped,
            max_z: worst.map_or(0.0, |w| w.1).max(if s0.is_finite() {
                (s - s0).abs() / s_var.sqrt()
            } else {
                0.0
            }),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;

    /// The boresight's 1σ covers the estimate's actual error as a 1σ should (68 % for a
    /// Gaussian; ≈ 67 % for a t with 19 degrees of freedom) when the windows scatter 3× more
    /// than their variances say, where the formal σ covers it in only P(|z| < 1/3) ≈ 26 %;
    /// and where they scatter as modelled the σ stays near the formal one (the ratio is floored at
    /// 1, so a fit whose χ² happens to exceed n − 1 is widened a little: 6 % on average here).
    #[test]
    fn boresight_sigma_covers_its_error_when_the_windows_scatter_more() {
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(5);
        let (alpha, sd_model) = (0.3f64.to_radians(), 0.1f64.to_radians());
        let trials = 4000;
        let mut cover = [0usize; 2];
        let mut cover_formal = 0usize;
        let mut ratio_consistent = Vec::new();
        for _ in 0..trials {
            for (case, scale) in [(0usize, 3.0), (1, 1.0)] {
                let mut m = Misalignment::new(0.0, 10f64.to_radians());
                for k in 0..20 {
                    let g: f64 = rng.gen_range(0.1..1.0);
                    let n: f64 = rng.sample(StandardNormal);
                    let e = g * alpha + scale * sd_model * n;
                    m.add(f64::from(k), g, e, sd_model.powi(2), 600.0);
                }
                let err = (m.value() - alpha).abs();
                cover[case] += usize::from(err < m.sigma());
                let formal = (1.0 / (m.prior_w + m.sgg)).sqrt();
                if case == 0 {
                    cover_formal += usize::from(err < formal);
                } else {
                    ratio_consistent.push(m.sigma() / formal);
                }
            }
        }
        let frac = |c: usize| c as f64 / trials as f64;
        let mean_ratio = ratio_consistent.iter().sum::<f64>() / trials as f64;
        eprintln!(
            "coverage: 3x scatter {:.3} (formal {:.3}), as modelled {:.3}; sigma / formal as modelled {mean_ratio:.3}",
            frac(cover[0]),
            frac(cover_formal),
            frac(cover[1])
        );
        // Measured: 0.662 (formal 0.270), 0.712, ratio 1.059 (the ratio is floored at 1, so a
        // consistent fit's σ grows a little where its χ² happens to exceed n − 1).
        assert!((frac(cover[0]) - 0.67).abs() < 0.03, "{}", frac(cover[0]));
        assert!(frac(cover_formal) < 0.32, "{}", frac(cover_formal));
        assert!((frac(cover[1]) - 0.70).abs() < 0.04, "{}", frac(cover[1]));
        assert!(mean_ratio < 1.15, "{mean_ratio}");
    }

    #[test]
    fn heading_change_of_a_known_arc_is_recovered() {
        // Host turns 2° left over a 20 m arc; landmarks on both road sides.
        let psi = 2f64.to_radians();
        let s = 20.0;
        let lm = [[40.0, 6.0], [60.0, -6.0], [90.0, 7.0], [35.0, -5.5]];
        let pairs: Vec<_> = lm.iter().map(|p| (*p, predict(*p, s, psi))).collect();
        let f = solve_heading(&pairs, &LandmarkConfig::default(), 20.0).expect("fit");
        assert!((f.d_psi_rad - psi).abs() < 1e-6, "{}", f.d_psi_rad);
        assert!((f.chord_m - s).abs() < 1e-4);
        // An object that moved 3 m sideways between the ends is dropped.
        let mut bad = pairs.clone();
        bad.push(([50.0, 3.0], [30.0, 0.0]));
        let f = solve_heading(&bad, &LandmarkConfig::default(), 20.0).expect("fit");
        assert_eq!(f.dropped, 1);
        assert!((f.d_psi_rad - psi).abs() < 1e-6);
    }

    /// A straight drive past posts whose detections flicker: the windows still run for
    /// seconds (until the posts of the key pass out of range), chained end to key, and report
    /// no turn.
    #[test]
    fn flickering_landmarks_give_full_chained_windows() {
        let cfg = LandmarkConfig::default();
        let geo = Geometry {
            x_fwd_m: 0.0,
            y_left_m: 0.0,
            yaw_left_rad: 0.0,
            kind: Default::default(),
        };
        let mut lt = LandmarkTracker::new(cfg, geo, 0.01);
        // Posts every 25 m, 6 m either side; host at 20 m/s, 20 Hz.
        let posts: Vec<[f64; 2]> = (0..40)
            .map(|k| {
                [
                    30.0 + 25.0 * f64::from(k),
                    if k % 2 == 0 { 6.0 } else { -6.0 },
                ]
            })
            .collect();
        let mut out = Vec::new();
        for n in 0..200u32 {
            let t = 0.05 * f64::from(n);
            let x = 20.0 * t;
            let mut targets = Vec::new();
            for (k, p) in posts.iter().enumerate() {
                let fwd = p[0] - x;
                // Every post misses one cycle in five (at a different phase).
                if !(10.0..100.0).contains(&fwd) || (n as usize + k).is_multiple_of(5) {
                    continue;
                }
                targets.push(RadarTarget {
                    id: k as u16,
                    range_m: fwd,
                    lateral_m: -p[1],
                    rel_speed_mps: Some(-20.0),
                    valid: true,
                    score: None,
                });
            }
            let stationary = vec![true; targets.len()];
            let ctx = RadarContext {
                t,
                speed_mps: 20.0,
                ..Default::default()
            };
            lt.cycle(&targets, &stationary, &ctx, &mut out);
        }
        let w: Vec<(f64, f64, f64)> = out
            .iter()
            .filter_map(|a| match a {
                RadarAid::HeadingChange {
                    t0,
                    t1,
                    d_azimuth_rad,
                    ..
                } => Some((*t0, *t1, *d_azimuth_rad)),
                _ => None,
            })
            .collect();
        assert!(w.len() >= 3, "{w:?}");
        for (i, (t0, t1, d)) in w.iter().enumerate() {
            // The old rule (close when a landmark goes) ended every window at min_window_s.
            assert!(t1 - t0 >= 3.0 * cfg.min_window_s, "window {i}: {t0}..{t1}");
            assert!(t1 - t0 <= cfg.max_window_s + 1e-9, "window {i}: {t0}..{t1}");
            assert!(d.abs() < 1e-6, "{d}");
            if i > 0 {
                assert!((w[i - 1].1 - t0).abs() < 1e-9, "not chained: {w:?}");
            }
        }
    }

    /// One post approached head-on over several chained windows, with a per-track bearing
    /// bias σ_β: the variance the windows are charged for it adds up to σ_β²·G², G = Σ s/x̄ over
    /// the windows (the lateral error of a biased bearing is β × range, so a window that closes
    /// in by s at mean distance x̄ reads β·s/x̄ of heading) — the track's whole heading change,
    /// not Σ σ_β² (s/x̄)², which would let it average its own bias away.
    #[test]
    fn a_tracks_windows_share_one_bearing_bias() {
        let geo = Geometry {
            x_fwd_m: 0.0,
            y_left_m: 0.0,
            yaw_left_rad: 0.0,
            kind: Default::default(),
        };
        let sb = 0.4f64.to_radians();
        let run = |sigma: f64| {
            let cfg = LandmarkConfig {
                track_bearing_sigma_rad: sigma,
                ..LandmarkConfig::default()
            };
            let mut lt = LandmarkTracker::new(cfg, geo, 0.01);
            let mut out = Vec::new();
            for n in 0..300u32 {
                let t = 0.05 * f64::from(n);
                let fwd = 150.0 - 10.0 * t;
                let targets = if (10.0..120.0).contains(&fwd) {
                    vec![RadarTarget {
                        id: 3,
                        range_m: fwd,
                        lateral_m: -6.0,
                        rel_speed_mps: Some(-10.0),
                        valid: true,
                        score: None,
                    }]
                } else {
                    Vec::new()
                };
                let stationary = vec![true; targets.len()];
                let ctx = RadarContext {
                    t,
                    speed_mps: 10.0,
                    ..Default::default()
                };
                lt.cycle(&targets, &stationary, &ctx, &mut out);
            }
            out.iter()
                .filter_map(|a| match a {
                    RadarAid::HeadingChange { t0, t1, var, .. } => Some((*t0, *t1, *var)),
                    _ => None,
                })
                .collect::<Vec<_>>()
        };
        let plain = run(0.0);
        let biased = run(sb);
        assert!(plain.len() >= 3, "{plain:?}");
        assert_eq!(plain.len(), biased.len());
        let mut g_sum = 0.0;
        let mut charged = 0.0;
        for (k, ((t0, t1, v0), (_, _, v1))) in plain.iter().zip(&biased).enumerate() {
            let (r0, r1) = (150.0 - 10.0 * t0, 150.0 - 10.0 * t1);
            let g = (r0 - r1) / (0.5 * (r0 + r1));
            let inc = v1 - v0;
            // Later windows of the track pay more than their own σ_β² g² (the earlier ones
            // already spent the bias).
            if k > 0 {
                assert!(
                    inc > 1.5 * (sb * g).powi(2),
                    "window {k}: {inc} vs {}",
                    (sb * g).powi(2)
                );
            }
            g_sum += g;
            charged += inc;
        }
        let want = (sb * g_sum).powi(2);
        assert!((charged / want - 1.0).abs() < 0.03, "{charged} vs {want}");
    }

    #[test]
    fn degenerate_input_gives_none() {
        let c = LandmarkConfig::default();
        assert!(solve_heading(&[], &c, 10.0).is_none());
        let nan = [([f64::NAN, 0.0], [1.0, 0.0]), ([2.0, 1.0], [1.0, 1.0])];
        assert!(solve_heading(&nan, &c, 10.0).is_none());
    }
}
