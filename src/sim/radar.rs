//! ACC radar world: what a production car's radar reports as its object list, per cycle in up
//! to 16 slots, built to look like the real RAV4 drive (`shared/fixtures/real/rav4_comma2k19`,
//! bus `can1`: ~10 occupied slots per 20 Hz cycle, stationary roadside objects about 6 m either
//! side, traffic in the own and neighbouring lanes; `tests/it/sim_radar_world.rs` compares).
//!
//! Objects:
//! - the lead vehicle, following the route ahead of the host with an ACC time gap (its speed is
//!   the host's, shifted and modulated by the slowly varying gap), occasionally lost;
//! - other traffic on lanes −1, 0, +1 (own lane: further ahead than the lead), each at its own
//!   speed relative to the host's, replaced by a new vehicle when it leaves the radar's reach;
//! - oncoming vehicles on the left, closing at the sum of both speeds;
//! - stationary roadside objects (poles, signs, posts) at `roadside_offset_m` either side and
//!   parked cars at the kerb, each with its own detection range (radar cross-section) and
//!   flickering detection, so tracks restart as on the real car (at `stationary_detect_prob`
//!   0.85 more often than there: docs/results.md, issue 9, session 16);
//! - the ground reflection at the fixed range R2 = h_r / sin(θ_3dB / 2) (spec §5.2) with a
//!   steady, weak level;
//! - multipath ghosts of the lead (double bounce: twice its range and range rate) and isolated
//!   spurious returns with no consistent range rate.
//!
//! Field of view: `fov_deg` at long range, `near_fov_deg` within `near_range_m`. Slots: an object
//! keeps its slot while it is seen; a new one (or one seen again) takes the lowest free slot.

use std::collections::BTreeMap;

use rand::Rng;
use rand_chacha::ChaCha20Rng;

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
    /// The object moves over ground (truth label, for tests).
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
const GHOST_ID: u32 = 2;
const ROADSIDE_BASE: u32 = 100;
const TRAFFIC_BASE: u32 = 50_000;
const OUTLIER_BASE: u32 = 100_000;
const SLOTS: usize = 16;
/// Score at or above which the radar flags a track valid.
const VALID_SCORE: f64 = 30.0;

const S_RADAR: u64 = 13;
/// The per-track bearing biases' own stream: drawing them from the radar's stream would move every
/// later draw, so a change of `track_bearing_sigma_deg` would also be a different drive.
const S_RADAR_BIAS: u64 = 16;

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

/// Path point (ENU) at travelled distance `d` shifted `lat` metres to the right of the path.
/// Beyond either end the road continues straight along the end's azimuth (traffic does not
/// vanish where the simulated route stops).
fn point_at(truth: &[TruthSample], enu: &[[f64; 3]], d: f64, lat: f64) -> Option<[f64; 3]> {
    let (first, last) = (truth.first()?, truth.last()?);
    let on_line = |p: [f64; 3], az: f64, along: f64| {
        let (s, c) = az.sin_cos();
        // Forward = (sin A, cos A), right = (cos A, −sin A).
        [p[0] + along * s + lat * c, p[1] + along * c - lat * s, p[2]]
    };
    if d >= last.dist_m {
        return Some(on_line(*enu.last()?, last.azimuth, d - last.dist_m));
    }
    if d <= first.dist_m {
        return Some(on_line(*enu.first()?, first.azimuth, d - first.dist_m));
    }
    let i = truth
        .partition_point(|s| s.dist_m < d)
        .clamp(1, truth.len() - 1);
    let (a, b) = (&truth[i - 1], &truth[i]);
    let span = b.dist_m - a.dist_m;
    let f = if span > 1e-9 {
        (d - a.dist_m) / span
    } else {
        1.0
    };
    let p = std::array::from_fn(|j| enu[i - 1][j] + f * (enu[i][j] - enu[i - 1][j]));
    Some(on_line(p, a.azimuth, 0.0))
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

/// A candidate return of one cycle.
struct Object {
    id: u32,
    /// Body position now.
    b: [f64; 3],
    /// Range rate, m/s (None: derive from `b_prev`).
    rate: Option<f64>,
    /// Body position one truth step earlier (for the range rate).
    b_prev: Option<[f64; 3]>,
    moving: bool,
    score: f64,
}

/// A stationary object beside the road.
#[derive(Clone, Copy)]
struct Fixed {
    p: [f64; 3],
    /// Detected up to this range (its radar cross-section), m.
    det_range_m: f64,
    score: f64,
}

/// A vehicle driving along the route: its path coordinate relative to the host and its lane.
struct Vehicle {
    id: u32,
    /// Path distance ahead of the host's reference point, m.
    ahead_m: f64,
    lat_m: f64,
    /// Speed relative to the host as a fraction of the host speed (traffic), or its own
    /// ground speed against the host's direction (oncoming, m/s).
    rel_frac: f64,
    oncoming_mps: Option<f64>,
    score: f64,
}

fn side(rng: &mut ChaCha20Rng) -> f64 {
    if rng.gen_bool(0.5) {
        1.0
    } else {
        -1.0
    }
}

/// Where and how visible a class of stationary objects is.
struct Placement {
    n: usize,
    /// Lateral distance from the path (either side) and its spread, m.
    offset_m: f64,
    sigma_m: f64,
    /// Detection range and score, uniform in these intervals.
    det: (f64, f64),
    score: (f64, f64),
}

fn place_fixed(
    truth: &[TruthSample],
    enu: &[[f64; 3]],
    rng: &mut ChaCha20Rng,
    pl: &Placement,
) -> Vec<Fixed> {
    let Placement {
        n,
        offset_m,
        sigma_m,
        det,
        score,
    } = *pl;
    let route_len = truth.last().map(|s| s.dist_m).unwrap_or(0.0).max(1.0);
    (0..n)
        .filter_map(|_| {
            let d = rng.gen_range(0.0..route_len);
            let lat = side(rng) * (offset_m + sigma_m * gauss(rng)).max(1.0);
            let p = point_at(truth, enu, d, lat)?;
            Some(Fixed {
                p: [p[0], p[1], p[2] + 0.5],
                det_range_m: rng.gen_range(det.0..det.1),
                score: rng.gen_range(score.0..score.1),
            })
        })
        .collect()
}

fn new_traffic(r: &Radar, rng: &mut ChaCha20Rng, id: u32, initial: bool) -> Vehicle {
    // More traffic on the right than the left (a left-of-centre host lane, as on the real
    // drive: 3182 returns on the right lane, 1093 on the left).
    let w = r
        .lane_weights
        .map(|x| if x.is_finite() { x.max(0.0) } else { 0.0 });
    let u: f64 = rng.gen_range(0.0..1.0) * w.iter().sum::<f64>();
    let lane = if u < w[0] {
        -1
    } else if u < w[0] + w[1] || w.iter().sum::<f64>() <= 0.0 {
        0
    } else {
        1
    };
    // A replacement appears anywhere in reach (it comes out of occlusion or changes lane into
    // view), so the number of vehicles in view stays steady; own-lane traffic is beyond the lead.
    let rel_frac = r.traffic_speed_sigma * gauss(rng);
    let far = r.max_range_m.min(160.0);
    let near = if initial { 20.0 } else { 30.0 };
    // Nearer vehicles are seen more often (less occlusion): density falling with range.
    let u: f64 = rng.gen_range(0.0..1.0);
    let ahead_m = near + (far - near).max(1.0) * u.powf(1.5);
    let ahead_m = if lane == 0 {
        ahead_m.max(r.standstill_gap_m + 20.0 * r.time_gap_s + 10.0)
    } else {
        ahead_m
    };
    Vehicle {
        id,
        ahead_m,
        lat_m: f64::from(lane) * r.lane_width_m + 0.2 * gauss(rng),
        rel_frac,
        oncoming_mps: None,
        score: rng.gen_range(60.0..100.0),
    }
}

/// Simulates the radar cycles.
pub fn radar(truth: &[TruthSample], r: &Radar, seed: u64, out: &mut Vec<Record>) {
    if !r.enabled || truth.len() < 2 {
        return;
    }
    let mut rng = stream(seed, S_RADAR);
    let enu = local_enu(truth);
    let dt = 1.0 / r.rate_hz;
    let stride = (TRUTH_HZ / r.rate_hz).round().max(1.0) as usize;
    let route_len = truth.last().map(|s| s.dist_m).unwrap_or(0.0);
    let per_km = |x: f64| (route_len / 1000.0 * x.max(0.0)).round() as usize;
    let mut fixed = place_fixed(
        truth,
        &enu,
        &mut rng,
        &Placement {
            n: per_km(r.roadside_per_km),
            offset_m: r.roadside_offset_m,
            sigma_m: r.roadside_offset_sigma_m,
            det: (30.0, r.max_range_m.max(31.0)),
            score: (40.0, 80.0),
        },
    );
    fixed.extend(place_fixed(
        truth,
        &enu,
        &mut rng,
        &Placement {
            n: per_km(r.parked_per_km),
            offset_m: r.parked_offset_m,
            sigma_m: 0.3,
            det: (60.0, r.max_range_m.max(61.0)),
            score: (50.0, 95.0),
        },
    ));
    let mut traffic: Vec<Vehicle> = (0..r.traffic_vehicles.min(32))
        .map(|i| new_traffic(r, &mut rng, TRAFFIC_BASE + i as u32, true))
        .collect();
    let mut next_vehicle_id = TRAFFIC_BASE + 1000;
    let oncoming_rate_per_m = r.oncoming_per_km.max(0.0) / 1000.0;
    let r2 = r.mount_height_m / (0.5 * r.beamwidth_deg.to_radians()).sin();
    let clutter_score = rng.gen_range(32.0..40.0);
    let mut gap_gm = GaussMarkov::new(r.gap_variation_s, 20.0, dt, &mut rng);
    let mut lead_lost = false;
    let mut clutter_on = false;
    let mut ghost_left = 0u32;
    let mut slots: BTreeMap<u32, u8> = BTreeMap::new();
    let half_fov = 0.5 * r.fov_deg.to_radians();
    let half_near = 0.5 * r.near_fov_deg.to_radians().max(r.fov_deg.to_radians());
    let mut outlier_n = 0u32;
    let p_det = r.stationary_detect_prob.clamp(0.0, 1.0);
    // Lateral error per object: Gauss–Markov at the cycle rate (the radar's tracker smooths
    // the bearing, so the error of one object wanders rather than jumps).
    let a_lat = (-dt / r.lateral_noise_tau_s.max(1e-6)).exp();
    let mut lat_z: BTreeMap<u32, f64> = BTreeMap::new();
    let mut bearing_bias: BTreeMap<u32, f64> = BTreeMap::new();
    let mut bias_rng = stream(seed, S_RADAR_BIAS);
    for k in (stride..truth.len()).step_by(stride) {
        let s = &truth[k];
        let v = s.speed_mps;
        let step_m = v * dt;
        let tau = (r.time_gap_s + gap_gm.step(&mut rng)).max(0.3);
        let mut objs: Vec<Object> = Vec::new();
        let vehicle_at = |j: usize, ahead: f64, lat: f64| {
            let p = point_at(truth, &enu, truth[j].dist_m + r.lever_arm_m[1] + ahead, lat)?;
            Some(body_of(truth, &enu, j, p, r.lever_arm_m))
        };
        if r.lead {
            lead_lost = if lead_lost {
                !rng.gen_bool(0.3)
            } else {
                rng.gen_bool(r.lead_dropout_prob.clamp(0.0, 1.0))
            };
            let gap = |j: usize| r.standstill_gap_m + tau * truth[j].speed_mps;
            if let (Some(b), Some(bp)) = (
                vehicle_at(k, gap(k), 0.0),
                vehicle_at(k - 1, gap(k - 1), 0.0),
            ) {
                let score = rng.gen_range(85.0..100.0);
                if !lead_lost {
                    objs.push(Object {
                        id: LEAD_ID,
                        b,
                        rate: None,
                        b_prev: Some(bp),
                        moving: true,
                        score,
                    });
                }
                if ghost_left == 0 && rng.gen_bool(r.ghost_prob.clamp(0.0, 1.0)) {
                    ghost_left = rng.gen_range(2..8);
                }
                if ghost_left > 0 {
                    ghost_left -= 1;
                    let range = |x: [f64; 3]| (x[0] * x[0] + x[1] * x[1]).sqrt();
                    let rate = (range(b) - range(bp)) * TRUTH_HZ;
                    objs.push(Object {
                        id: GHOST_ID,
                        b: [2.0 * b[0], 2.0 * b[1], b[2]],
                        rate: Some(2.0 * rate),
                        b_prev: None,
                        moving: true,
                        score: rng.gen_range(30.0..50.0),
                    });
                }
            }
        }
        // The ground return comes and goes in episodes (road surface), ~2 s on average, present
        // for `clutter_prob` of the cycles.
        let p_c = r.clutter_prob.clamp(0.0, 1.0);
        let leave = 1.0 / (2.0 * r.rate_hz).max(1.0);
        clutter_on = if clutter_on {
            !rng.gen_bool(leave)
        } else {
            p_c > 0.0 && rng.gen_bool((leave * p_c / (1.0 - p_c).max(1e-3)).clamp(0.0, 1.0))
        };
        if clutter_on {
            // Ground reflection: fixed range, steady weak level, the road's Doppler −v.
            objs.push(Object {
                id: CLUTTER_ID,
                b: [0.0, r2, 0.0],
                rate: Some(-v),
                b_prev: None,
                moving: false,
                score: clutter_score + 0.5 * gauss(&mut rng),
            });
        }
        for (i, f) in fixed.iter().enumerate() {
            let (dx, dy) = (f.p[0] - enu[k][0], f.p[1] - enu[k][1]);
            if dx * dx + dy * dy > (f.det_range_m + 5.0).powi(2) || !rng.gen_bool(p_det) {
                continue;
            }
            let b = body_of(truth, &enu, k, f.p, r.lever_arm_m);
            if (b[0] * b[0] + b[1] * b[1]).sqrt() > f.det_range_m {
                continue;
            }
            let bp = body_of(truth, &enu, k - 1, f.p, r.lever_arm_m);
            objs.push(Object {
                id: ROADSIDE_BASE + i as u32,
                b,
                rate: None,
                b_prev: Some(bp),
                moving: false,
                score: f.score + 2.0 * gauss(&mut rng),
            });
        }
        // Traffic moves relative to the host; replace the ones out of reach.
        let far = r.max_range_m.min(160.0) + 15.0;
        for veh in traffic.iter_mut() {
            veh.ahead_m += veh.rel_frac * step_m;
            if veh.ahead_m > far || veh.ahead_m < -15.0 {
                *veh = new_traffic(r, &mut rng, next_vehicle_id, false);
                next_vehicle_id += 1;
            }
        }
        if v > 1.0 && rng.gen_bool((oncoming_rate_per_m * 2.0 * step_m).clamp(0.0, 1.0)) {
            traffic.push(Vehicle {
                id: next_vehicle_id,
                ahead_m: r.max_range_m.min(160.0),
                lat_m: -r.oncoming_offset_m + 0.3 * gauss(&mut rng),
                rel_frac: 0.0,
                oncoming_mps: Some(rng.gen_range(0.7..1.2) * v),
                score: rng.gen_range(60.0..100.0),
            });
            next_vehicle_id += 1;
        }
        traffic.retain_mut(|veh| match veh.oncoming_mps {
            Some(u) => {
                veh.ahead_m -= (u + v) * dt;
                veh.ahead_m > -10.0
            }
            None => true,
        });
        for veh in &traffic {
            let (back_m, rate) = match veh.oncoming_mps {
                Some(u) => ((u + v) / TRUTH_HZ, None),
                None => (-veh.rel_frac * v / TRUTH_HZ, None),
            };
            // Occlusion: far vehicles, and own-lane ones behind the lead, are seen less often.
            let behind_lead = r.lead && veh.lat_m.abs() < 0.5 * r.lane_width_m;
            let p_seen = (1.0 - 0.5 * ((veh.ahead_m - 40.0) / 110.0).clamp(0.0, 1.0))
                * if behind_lead { 0.7 } else { 1.0 };
            if !rng.gen_bool(p_seen.clamp(0.0, 1.0)) {
                continue;
            }
            if let (Some(b), Some(bp)) = (
                vehicle_at(k, veh.ahead_m, veh.lat_m),
                vehicle_at(k - 1, veh.ahead_m + back_m, veh.lat_m),
            ) {
                objs.push(Object {
                    id: veh.id,
                    b,
                    rate,
                    b_prev: Some(bp),
                    moving: true,
                    score: veh.score + 2.0 * gauss(&mut rng),
                });
            }
        }
        if rng.gen_bool(r.outlier_prob.clamp(0.0, 1.0)) {
            outlier_n += 1;
            let rg = rng.gen_range(r.min_range_m..r.max_range_m.min(60.0).max(r.min_range_m + 1.0));
            objs.push(Object {
                id: OUTLIER_BASE + outlier_n,
                b: [rng.gen_range(-3.0..3.0), rg, 0.0],
                rate: Some(rng.gen_range(-20.0..20.0)),
                b_prev: None,
                moving: rng.gen_bool(0.5),
                score: rng.gen_range(5.0..50.0),
            });
        }
        // Field of view, range limits and measurement noise.
        let mut seen: Vec<(u32, Track)> = Vec::new();
        let mut lat_z_now: BTreeMap<u32, f64> = BTreeMap::new();
        for o in objs {
            let b = o.b;
            let range = (b[0] * b[0] + b[1] * b[1]).sqrt();
            let ang = b[0].atan2(b[1]).abs();
            let half = if range <= r.near_range_m {
                half_near
            } else {
                half_fov
            };
            if b[1] <= 0.0 || ang > half || range < r.min_range_m || range > r.max_range_m {
                continue;
            }
            let rel = match (o.rate, o.b_prev) {
                (Some(rate), _) => rate,
                (None, Some(bp)) => (range - (bp[0] * bp[0] + bp[1] * bp[1]).sqrt()) * TRUTH_HZ,
                (None, None) => 0.0,
            };
            let lat_sigma = r.lateral_sigma_m + r.lateral_sigma_per_m * range;
            let n_dist = gauss(&mut rng);
            let n_rel = gauss(&mut rng);
            let n_lat = gauss(&mut rng);
            let z = match lat_z.get(&o.id) {
                Some(z) => a_lat * z + (1.0 - a_lat * a_lat).sqrt() * n_lat,
                None => n_lat,
            };
            lat_z_now.insert(o.id, z);
            // From its own stream, in the order the objects are first seen (which the radar's
            // stream decides), so that σ = 0, 0.18° and 0.6° are the same drive with the
            // biases scaled.
            let bias = if r.track_bearing_sigma_deg > 0.0 {
                *bearing_bias.entry(o.id).or_insert_with(|| {
                    r.track_bearing_sigma_deg.to_radians() * gauss(&mut bias_rng)
                })
            } else {
                0.0
            };
            seen.push((
                o.id,
                Track {
                    slot: 0,
                    valid: o.score >= VALID_SCORE,
                    moving: o.moving,
                    dist_m: (b[1] + r.range_sigma_m * n_dist).max(0.0),
                    rel_speed_mps: rel + r.rel_speed_sigma_mps * n_rel,
                    lat_m: b[0] + lat_sigma * z + bias * b[1],
                    score: o.score.clamp(0.0, 100.0),
                },
            ));
        }
        lat_z = lat_z_now;
        seen.sort_by(|a, b| a.1.dist_m.total_cmp(&b.1.dist_m));
        seen.truncate(SLOTS);
        // Slot allocation: objects keep their slot while tracked; new ones take the lowest free.
        slots.retain(|id, _| seen.iter().any(|(i, _)| i == id));
        let mut tracks = Vec::with_capacity(seen.len());
        for (id, mut tr) in seen {
            let slot = match slots.get(&id) {
                Some(s) => *s,
                None => {
                    let used: Vec<u8> = slots.values().copied().collect();
                    let free = (0u8..SLOTS as u8).find(|x| !used.contains(x)).unwrap_or(15);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight, level, constant-speed drive due north along a meridian: on the ENU plane the
    /// path is the line e = 0, so every stationary object keeps its true lateral offset.
    fn straight_drive(len_m: f64, v: f64) -> Vec<TruthSample> {
        let lat0 = 48.0_f64.to_radians();
        // `en_offset_m` maps latitude to north linearly with the meridian radius at the start.
        let rm = geo::r_m(lat0);
        let n = (len_m / v * TRUTH_HZ) as usize + 1;
        (0..n)
            .map(|k| {
                let t = k as f64 / TRUTH_HZ;
                let d = v * t;
                TruthSample {
                    t,
                    lat_rad: lat0 + d / rm,
                    lon_rad: 11.0_f64.to_radians(),
                    vel: [0.0, v, 0.0],
                    speed_mps: v,
                    dist_m: d,
                    ..Default::default()
                }
            })
            .collect()
    }

    /// Only stationary roadside objects and parked cars, always detected, no measurement noise
    /// but the per-track bearing bias; a FOV wide enough that each object stays in view from
    /// its detection range down to ~15 m, so each object is one uninterrupted track.
    fn quiet_radar(bearing_sigma_deg: f64) -> Radar {
        Radar {
            range_sigma_m: 0.0,
            rel_speed_sigma_mps: 0.0,
            lateral_sigma_m: 0.0,
            lateral_sigma_per_m: 0.0,
            track_bearing_sigma_deg: bearing_sigma_deg,
            lead: false,
            clutter_prob: 0.0,
            outlier_prob: 0.0,
            ghost_prob: 0.0,
            traffic_vehicles: 0,
            oncoming_per_km: 0.0,
            stationary_detect_prob: 1.0,
            fov_deg: 30.0,
            near_fov_deg: 30.0,
            ..Radar::default()
        }
    }

    /// Least-squares line lat = a + b·dist over one track: (slope b, max |residual|).
    fn line_fit(pts: &[(f64, f64)]) -> (f64, f64) {
        let n = pts.len() as f64;
        let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
        let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
        let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let b = sxy / sxx;
        let a = my - b * mx;
        let res = pts
            .iter()
            .map(|p| (p.1 - a - b * p.0).abs())
            .fold(0.0, f64::max);
        (b, res)
    }

    /// Fitted (slope in degrees, max residual in m) of every track spanning >= 15 m of range.
    /// A track is one slot's run over consecutive cycles while the object closes in at the host's
    /// step; a slot handed to a new object shows as a jump in distance.
    fn track_slopes(r: &Radar, seed: u64) -> Vec<(f64, f64)> {
        let v = 20.0;
        let truth = straight_drive(4000.0, v);
        let mut out = Vec::new();
        radar(&truth, r, seed, &mut out);
        let step = v / r.rate_hz;
        let mut open: BTreeMap<u8, Vec<(f64, f64)>> = BTreeMap::new();
        let mut done: Vec<Vec<(f64, f64)>> = Vec::new();
        for rec in &out {
            let RecordKind::Radar(tracks) = &rec.kind else {
                continue;
            };
            let mut still: BTreeMap<u8, Vec<(f64, f64)>> = BTreeMap::new();
            for tr in tracks {
                let mut pts = open.remove(&tr.slot).unwrap_or_default();
                if let Some(&(d_prev, _)) = pts.last() {
                    if (d_prev - step - tr.dist_m).abs() > 0.1 * step {
                        done.push(std::mem::take(&mut pts));
                    }
                }
                pts.push((tr.dist_m, tr.lat_m));
                still.insert(tr.slot, pts);
            }
            done.extend(std::mem::replace(&mut open, still).into_values());
        }
        done.extend(open.into_values());
        done.iter()
            .filter(|p| p.len() >= 5 && p[0].0 - p[p.len() - 1].0 >= 15.0)
            .map(|p| {
                let (b, res) = line_fit(p);
                (b.atan().to_degrees(), res)
            })
            .collect()
    }

    fn mean_sd(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let m = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, var.sqrt())
    }

    /// The bearing biases come from a stream of their own: with every noise and object of the
    /// default radar on, σ = 0.6° and σ = 0 give the same cycles, slots, ranges, range rates,
    /// flags and scores, and lateral offsets that differ by a bias times the distance. (When
    /// the biases were drawn from the radar's stream, the first draw moved everything after
    /// it, and the drive with the bias was another drive.)
    #[test]
    fn the_bearing_bias_changes_only_the_lateral_offsets() {
        let truth = straight_drive(4000.0, 20.0);
        let run = |sigma_deg: f64| {
            let mut out = Vec::new();
            let r = Radar {
                track_bearing_sigma_deg: sigma_deg,
                ..Radar::default()
            };
            radar(&truth, &r, 3, &mut out);
            out
        };
        let (with, without) = (run(0.6), run(0.0));
        assert_eq!(with.len(), without.len());
        let (mut tracks, mut moved) = (0usize, 0usize);
        for (a, b) in with.iter().zip(&without) {
            assert_eq!(a.t, b.t);
            let (RecordKind::Radar(ta), RecordKind::Radar(tb)) = (&a.kind, &b.kind) else {
                continue;
            };
            assert_eq!(ta.len(), tb.len(), "t = {}", a.t);
            for (x, y) in ta.iter().zip(tb) {
                let key = |t: &Track| {
                    (
                        t.slot,
                        t.valid,
                        t.moving,
                        t.dist_m,
                        t.rel_speed_mps,
                        t.score,
                    )
                };
                assert_eq!(key(x), key(y));
                // |bias| < 5σ = 3°: the offsets differ by less than tan(3°) × the distance.
                assert!((x.lat_m - y.lat_m).abs() <= 0.0525 * x.dist_m.abs() + 1e-9);
                tracks += 1;
                moved += usize::from(x.lat_m != y.lat_m);
            }
        }
        eprintln!("{moved} of {tracks} tracks' lateral offsets moved");
        // Measured: 13,372 tracks, every one moved (a bias or a distance of exactly 0 would not).
        assert!(
            tracks > 10_000 && moved * 100 >= tracks * 99,
            "{moved} of {tracks}"
        );
    }

    /// `lat_m` = true lateral + bias·dist with a bias drawn once per object: on a straight drive
    /// each track's lateral is a straight line in its distance, with slope tan(bias), and the
    /// slopes across tracks spread with the configured σ.
    #[test]
    fn track_bearing_bias_is_a_constant_slope_per_track_with_configured_spread() {
        let sigma_deg = 0.6;
        let fits = track_slopes(&quiet_radar(sigma_deg), 7);
        let n = fits.len();
        let slopes: Vec<f64> = fits.iter().map(|f| f.0).collect();
        let max_res = fits.iter().map(|f| f.1).fold(0.0, f64::max);
        let (mean, sd) = mean_sd(&slopes);
        eprintln!("bias 0.6°: {n} tracks, slope mean {mean:.4}° sd {sd:.4}°, max residual {max_res:.2e} m");
        // Measured (seed 7): 132 tracks, slope mean 0.0718°, sd 0.5924° (tolerance ±0.111°,
        // mean ±0.157°), max residual 3.1e-15 m; with the option at 0 max |slope| 5e-29°.
        assert!(n >= 30, "{n} tracks");
        // The bias does not change over a track's life: the line fits to rounding error.
        assert!(max_res < 1e-12, "residual {max_res} m");
        // Sampling error of an sd over N draws ≈ σ/√(2N), of a mean σ/√N; allow 3 of each.
        let n_f = n as f64;
        assert!(
            (sd - sigma_deg).abs() < 3.0 * sigma_deg / (2.0 * n_f).sqrt(),
            "sd {sd}° over {n} tracks"
        );
        assert!(mean.abs() < 3.0 * sigma_deg / n_f.sqrt(), "mean {mean}°");

        // Without the option the same tracks are straight lines parallel to the path.
        let fits0 = track_slopes(&quiet_radar(0.0), 7);
        let worst = fits0.iter().map(|f| f.0.abs()).fold(0.0, f64::max);
        eprintln!("bias 0: {} tracks, max |slope| {worst:.2e}°", fits0.len());
        assert!(fits0.len() >= 30);
        assert!(worst < 1e-12, "slope {worst}° without bias");
    }
}
