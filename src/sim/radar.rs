//! ACC radar model: a lead vehicle following the route ahead of the host with an ACC time gap
//! (its speed is the host's, shifted and modulated by the varying gap), stationary roadside
//! objects, the ground reflection at the fixed range R2 = h_r / sin(θ_3dB / 2) (spec §5.2),
//! spurious outlier tracks, field-of-view limits (the lead is lost in sharp turns) and random
//! track loss. Tracks are reported per radar cycle in up to 16 slots.

use std::collections::BTreeMap;

use rand::Rng;

use super::geo::{self, mat_t_vec, mat_vec, r_b_l};
use super::noise::{gauss, stream, GaussMarkov};
use super::scenario::Radar;
use super::sensors::{Record, RecordKind};
use super::trajectory::{TruthSample, TRUTH_HZ};

/// One reported track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    pub slot: u8,
    pub valid: bool,
    pub moving: bool,
    /// Longitudinal distance from the radar, m (body y).
    pub dist_m: f64,
    /// Range rate, m/s, positive = opening.
    pub rel_speed_mps: f64,
    /// Lateral offset, m, positive right (body x).
    pub lat_m: f64,
    pub score: f64,
}

/// What object a track belongs to (for tests and the manifest).
pub const LEAD_ID: u32 = 0;
const CLUTTER_ID: u32 = 1;
const ROADSIDE_BASE: u32 = 100;
const OUTLIER_BASE: u32 = 100_000;

const S_RADAR: u64 = 13;

/// Local ENU coordinates of every truth sample relative to the first one.
fn local_enu(truth: &[TruthSample]) -> Vec<[f64; 3]> {
    let Some(t0) = truth.first() else {
        return Vec::new();
    };
    let (lat0, lon0, h0) = (t0.lat_rad.to_degrees(), t0.lon_rad.to_degrees(), t0.h_m);
    truth
        .iter()
        .map(|s| {
            let (e, n) = geo::en_offset_m(
                lat0,
                lon0,
                h0,
                s.lat_rad.to_degrees(),
                s.lon_rad.to_degrees(),
            );
            [e, n, s.h_m - h0]
        })
        .collect()
}

/// Path point (ENU) at travelled distance `d`, or None past the end of the route.
fn point_at_dist(truth: &[TruthSample], enu: &[[f64; 3]], d: f64) -> Option<[f64; 3]> {
    let last = truth.last()?;
    if d > last.dist_m {
        return None;
    }
    let i = truth.partition_point(|s| s.dist_m < d);
    let i = i.min(truth.len() - 1);
    if i == 0 {
        return Some(enu[0]);
    }
    let (a, b) = (&truth[i - 1], &truth[i]);
    let span = b.dist_m - a.dist_m;
    let f = if span > 1e-9 {
        (d - a.dist_m) / span
    } else {
        1.0
    };
    Some(std::array::from_fn(|j| {
        enu[i - 1][j] + f * (enu[i][j] - enu[i - 1][j])
    }))
}

/// Body-frame position (x right, y forward) of an ENU point seen from the radar at sample k.
fn body_of(
    truth: &[TruthSample],
    enu: &[[f64; 3]],
    k: usize,
    p: [f64; 3],
    lever: [f64; 3],
) -> [f64; 3] {
    let s = &truth[k];
    let c = r_b_l(s.azimuth, s.pitch, s.roll);
    let arm = mat_vec(&c, lever);
    let rel = [
        p[0] - enu[k][0] - arm[0],
        p[1] - enu[k][1] - arm[1],
        p[2] - enu[k][2] - arm[2],
    ];
    mat_t_vec(&c, rel)
}

/// A candidate object of one cycle: id, body position now, body position one truth step
/// earlier (None = no range rate, an outlier), moving over ground, score.
type Object = (u32, [f64; 3], Option<[f64; 3]>, bool, f64);

/// Simulates the radar cycles.
pub fn radar(truth: &[TruthSample], r: &Radar, seed: u64, out: &mut Vec<Record>) {
    if !r.enabled || truth.len() < 2 {
        return;
    }
    let mut rng = stream(seed, S_RADAR);
    let enu = local_enu(truth);
    let dt = 1.0 / r.rate_hz;
    let stride = (TRUTH_HZ / r.rate_hz).round().max(1.0) as usize;
    // Roadside objects: poles, parked cars.
    let route_len = truth.last().map(|s| s.dist_m).unwrap_or(0.0);
    let n_obj = (route_len / 1000.0 * r.roadside_per_km).round() as usize;
    let mut roadside = Vec::with_capacity(n_obj);
    for _ in 0..n_obj {
        let d = rng.gen_range(0.0..route_len.max(1.0));
        let side = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
        let off = side * rng.gen_range(2.5..6.0);
        let i = truth.partition_point(|s| s.dist_m < d).min(truth.len() - 1);
        let a = truth[i].azimuth;
        // Perpendicular to the path, right = (cos A, −sin A).
        roadside.push([
            enu[i][0] + off * a.cos(),
            enu[i][1] - off * a.sin(),
            enu[i][2] + 0.5,
        ]);
    }
    let r2 = r.mount_height_m / (0.5 * r.beamwidth_deg.to_radians()).sin();
    let mut gap_gm = GaussMarkov::new(r.gap_variation_s, 20.0, dt, &mut rng);
    let mut lead_lost = false;
    let mut slots: BTreeMap<u32, u8> = BTreeMap::new();
    let half_fov = 0.5 * r.fov_deg.to_radians();
    let mut outlier_n = 0u32;
    for k in (stride..truth.len()).step_by(stride) {
        let s = &truth[k];
        let tau = (r.time_gap_s + gap_gm.step(&mut rng)).max(0.3);
        // (object id, body position now, body position 1 truth step earlier, moving, score)
        let mut objs: Vec<Object> = Vec::new();
        if r.lead {
            lead_lost = if lead_lost {
                !rng.gen_bool(0.3)
            } else {
                rng.gen_bool(r.lead_dropout_prob.clamp(0.0, 1.0))
            };
            let lead_d = |j: usize| {
                truth[j].dist_m + r.lever_arm_m[1] + r.standstill_gap_m + tau * truth[j].speed_mps
            };
            if let (Some(p), Some(pp)) = (
                point_at_dist(truth, &enu, lead_d(k)),
                point_at_dist(truth, &enu, lead_d(k - 1)),
            ) {
                if !lead_lost {
                    let b = body_of(truth, &enu, k, p, r.lever_arm_m);
                    let bp = body_of(truth, &enu, k - 1, pp, r.lever_arm_m);
                    objs.push((LEAD_ID, b, Some(bp), true, rng.gen_range(85.0..100.0)));
                }
            }
        }
        if rng.gen_bool(r.clutter_prob.clamp(0.0, 1.0)) {
            // Ground reflection: fixed range, rel speed −v (the road is stationary).
            let v = s.speed_mps;
            objs.push((
                CLUTTER_ID,
                [0.0, r2, 0.0],
                Some([0.0, r2 + v / TRUTH_HZ, 0.0]),
                false,
                rng.gen_range(15.0..35.0),
            ));
        }
        for (i, p) in roadside.iter().enumerate() {
            let dx = p[0] - enu[k][0];
            let dy = p[1] - enu[k][1];
            if dx * dx + dy * dy < (r.max_range_m + 5.0).powi(2) {
                let b = body_of(truth, &enu, k, *p, r.lever_arm_m);
                let bp = body_of(truth, &enu, k - 1, *p, r.lever_arm_m);
                objs.push((
                    ROADSIDE_BASE + i as u32,
                    b,
                    Some(bp),
                    false,
                    rng.gen_range(40.0..80.0),
                ));
            }
        }
        if rng.gen_bool(r.outlier_prob.clamp(0.0, 1.0)) {
            outlier_n += 1;
            let rg = rng.gen_range(r.min_range_m..r.max_range_m.min(60.0).max(r.min_range_m + 1.0));
            objs.push((
                OUTLIER_BASE + outlier_n,
                [rng.gen_range(-3.0..3.0), rg, 0.0],
                None,
                rng.gen_bool(0.5),
                rng.gen_range(5.0..50.0),
            ));
        }
        // Field of view and range limits.
        let mut seen: Vec<(u32, Track)> = Vec::new();
        for (id, b, bp, moving, score) in objs {
            let range = (b[0] * b[0] + b[1] * b[1]).sqrt();
            let ang = b[0].atan2(b[1]);
            if b[1] <= 0.0 || ang.abs() > half_fov || range < r.min_range_m || range > r.max_range_m
            {
                continue;
            }
            let rel = match bp {
                Some(bp) => (range - (bp[0] * bp[0] + bp[1] * bp[1]).sqrt()) * TRUTH_HZ,
                None => rng.gen_range(-20.0..20.0),
            };
            let lat_sigma = r.lateral_sigma_m + 0.005 * range;
            seen.push((
                id,
                Track {
                    slot: 0,
                    valid: score >= 30.0,
                    moving,
                    dist_m: (b[1] + r.range_sigma_m * gauss(&mut rng)).max(0.0),
                    rel_speed_mps: rel + r.rel_speed_sigma_mps * gauss(&mut rng),
                    lat_m: b[0] + lat_sigma * gauss(&mut rng),
                    score,
                },
            ));
        }
        seen.sort_by(|a, b| a.1.dist_m.total_cmp(&b.1.dist_m));
        seen.truncate(16);
        // Slot allocation: objects keep their slot while tracked; new ones take the lowest free.
        slots.retain(|id, _| seen.iter().any(|(i, _)| i == id));
        let mut tracks = Vec::with_capacity(seen.len());
        for (id, mut tr) in seen {
            let slot = match slots.get(&id) {
                Some(s) => *s,
                None => {
                    let used: Vec<u8> = slots.values().copied().collect();
                    let free = (0u8..16).find(|x| !used.contains(x)).unwrap_or(15);
                    slots.insert(id, free);
                    free
                }
            };
            tr.slot = slot;
            tracks.push(tr);
        }
        tracks.sort_by_key(|t| t.slot);
        out.push(Record {
            t: s.t,
            kind: RecordKind::Radar(tracks),
        });
    }
}
