//! Stationary-object landmarks: radar odometry of the heading.
//!
//! A track the Doppler fit labels stationary in `min_stationary_cycles` consecutive cycles is a
//! landmark. Between a key cycle at t0 and a cycle at t1 ≥ t0 + `window_s`, the landmarks seen
//! at both ends (same slot, continuously tracked and stationary) fix the host's planar motion:
//! with positions p relative to the reference point (forward, left) and a host that turns by
//! Δψ (positive left) while its reference point moves along a circular arc of chord s (a car's
//! reference point has no sideways velocity, so the chord points at Δψ/2),
//!
//! ```text
//! p1 = R(−Δψ) (p0 − s (cos Δψ/2, sin Δψ/2))
//! ```
//!
//! solved for (s, Δψ) by weighted Gauss–Newton over all common landmarks, the worst landmark
//! dropped while its normalized residual exceeds `residual_gate`. The lateral offsets carry the
//! heading: a landmark x ahead drifts sideways by ≈ x·Δψ. The heading change goes to the filter
//! as [`RadarAid::HeadingChange`] (azimuth change = −Δψ), independent of the gyro. Windows do
//! not overlap (the end cycle becomes the next key), so no radar sample is used twice.
//!
//! A slot whose position jumps by more than the host motion explains (the radar reassigned it
//! to another object) starts a new track.

use std::collections::HashMap;

use super::config::LandmarkConfig;
use super::doppler::Geometry;
use super::{RadarAid, RadarContext};
use crate::nav::RadarTarget;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Track {
    t: f64,
    p: [f64; 2],
    /// Consecutive stationary labels.
    streak: u32,
    /// Time the current stationary streak began.
    since: f64,
}

#[derive(Debug, Clone, PartialEq)]
struct Key {
    t: f64,
    points: Vec<(u16, [f64; 2], f64)>,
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
}

/// Follows landmarks and emits heading changes.
#[derive(Debug, Clone)]
pub struct LandmarkTracker {
    cfg: LandmarkConfig,
    geo: Geometry,
    tracks: HashMap<u16, Track>,
    key: Option<Key>,
    windows: u64,
    fits: u64,
    too_few: u64,
    slot_reuse: u64,
    dropped: u64,
}

impl LandmarkTracker {
    pub fn new(cfg: LandmarkConfig, geo: Geometry) -> Self {
        LandmarkTracker {
            cfg,
            geo,
            tracks: HashMap::new(),
            key: None,
            windows: 0,
            fits: 0,
            too_few: 0,
            slot_reuse: 0,
            dropped: 0,
        }
    }

    pub fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![
            ("landmark_windows", self.windows),
            ("landmark_fits", self.fits),
            ("landmark_too_few", self.too_few),
            ("landmark_slot_reuse", self.slot_reuse),
            ("landmark_dropped", self.dropped),
        ]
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
        if !t.is_finite() {
            return;
        }
        let mut seen: Vec<u16> = Vec::with_capacity(targets.len());
        for (i, tg) in targets.iter().enumerate() {
            if !(tg.valid && tg.range_m.is_finite() && tg.lateral_m.is_finite()) {
                continue;
            }
            let p = self.geo.position(tg);
            let st = stationary.get(i).copied().unwrap_or(false);
            seen.push(tg.id);
            let entry = self.tracks.get(&tg.id).copied();
            let mut streak = if st { 1 } else { 0 };
            let mut since = t;
            if let Some(old) = entry {
                let dt = t - old.t;
                // Where a stationary object would be now, from the host's motion.
                let dpsi = ctx.yaw_rate_rps * dt;
                let dx = ctx.speed_mps * dt;
                let q = [
                    old.p[0] - dx + dpsi * old.p[1],
                    old.p[1] - dpsi * (old.p[0] - dx),
                ];
                let jump = (p[0] - q[0]).hypot(p[1] - q[1]);
                let tol = 1.5 + 0.03 * p[0].abs() + 2.0 * dt.max(0.0);
                if dt > 0.0 && dt < 0.5 && jump < tol {
                    if st {
                        streak = old.streak + 1;
                        since = if old.streak > 0 { old.since } else { t };
                    }
                } else if dt > 0.0 && old.streak > 0 && jump >= tol {
                    self.slot_reuse += 1;
                }
            }
            self.tracks.insert(
                tg.id,
                Track {
                    t,
                    p,
                    streak,
                    since,
                },
            );
        }
        self.tracks
            .retain(|id, tr| seen.contains(id) || t - tr.t < 0.5);
        let c = self.cfg;
        let landmarks: Vec<(u16, [f64; 2], f64)> = self
            .tracks
            .iter()
            .filter(|(id, tr)| {
                seen.contains(id)
                    && tr.streak >= c.min_stationary_cycles
                    && tr.p[0] >= c.min_range_m
                    && tr.p[0] <= c.max_range_m
            })
            .map(|(id, tr)| (*id, tr.p, tr.since))
            .collect();
        let moving = ctx.speed_mps.abs() >= 1.0;
        let Some(key) = self.key.as_ref() else {
            if moving {
                self.key = Some(Key {
                    t,
                    points: landmarks,
                });
            }
            return;
        };
        let age = t - key.t;
        if !moving || !(0.0..=3.0 * c.window_s).contains(&age) {
            self.key = moving.then_some(Key {
                t,
                points: landmarks,
            });
            return;
        }
        if age < c.window_s {
            return;
        }
        self.windows += 1;
        let mut pairs: Vec<([f64; 2], [f64; 2])> = Vec::new();
        for (id, p1, since) in &landmarks {
            // Continuously stationary since before the key: the same object at both ends.
            if *since > key.t {
                continue;
            }
            if let Some((_, p0, _)) = key.points.iter().find(|(k, _, _)| k == id) {
                pairs.push((*p0, *p1));
            }
        }
        let t0 = key.t;
        self.key = Some(Key {
            t,
            points: landmarks,
        });
        if pairs.len() < c.min_landmarks {
            self.too_few += 1;
            return;
        }
        let s0 = ctx.speed_mps * age;
        if let Some(f) = solve_heading(&pairs, &c, s0) {
            self.dropped += f.dropped as u64;
            if f.used >= c.min_landmarks && !(c.outages_only && ctx.gnss_valid) {
                self.fits += 1;
                out.push(RadarAid::HeadingChange {
                    t0,
                    t1: t,
                    d_azimuth_rad: -f.d_psi_rad,
                    var: f.var,
                });
            }
        } else {
            self.too_few += 1;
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
pub fn solve_heading(
    pairs: &[([f64; 2], [f64; 2])],
    cfg: &LandmarkConfig,
    s0: f64,
) -> Option<HeadingFit> {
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
        if used.len() < cfg.min_landmarks.max(1) {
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
        let mut chi2 = 0.0;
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
            if z > cfg.residual_gate && used.len() > cfg.min_landmarks.max(2) {
                active[i] = false;
                dropped += 1;
                continue;
            }
        }
        let det = info[0][0] * info[1][1] - info[0][1] * info[1][0];
        let dof = (2 * used.len()).saturating_sub(2);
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
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heading_change_of_a_known_arc_is_recovered() {
        // Host turns 2° left over a 20 m arc; landmarks on both road sides.
        let psi = 2f64.to_radians();
        let s = 20.0;
        let lm = [[40.0, 6.0], [60.0, -6.0], [90.0, 7.0], [35.0, -5.5]];
        let pairs: Vec<_> = lm.iter().map(|p| (*p, predict(*p, s, psi))).collect();
        let f = solve_heading(&pairs, &LandmarkConfig::default(), 19.0).expect("fit");
        assert!((f.d_psi_rad - psi).abs() < 1e-6, "{}", f.d_psi_rad);
        assert!((f.chord_m - s).abs() < 1e-4);
        // An object that moved 3 m sideways between the ends is dropped.
        let mut bad = pairs.clone();
        bad.push(([50.0, 3.0], [30.0, 0.0]));
        let f = solve_heading(&bad, &LandmarkConfig::default(), 19.0).expect("fit");
        assert_eq!(f.dropped, 1);
        assert!((f.d_psi_rad - psi).abs() < 1e-6);
    }

    #[test]
    fn degenerate_input_gives_none() {
        let c = LandmarkConfig::default();
        assert!(solve_heading(&[], &c, 10.0).is_none());
        let nan = [([f64::NAN, 0.0], [1.0, 0.0]), ([2.0, 1.0], [1.0, 1.0])];
        assert!(solve_heading(&nan, &c, 10.0).is_none());
    }
}
