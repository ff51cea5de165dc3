//! Reference trajectory: turns a [`Route`] into a road geometry on a distance grid (curvature,
//! grade, speed limit per 0.1 m), plans a speed profile with acceleration/deceleration limits,
//! and integrates the truth on the WGS84 ellipsoid at 200 Hz. Also derives the inertial
//! quantities a perfect sensor would measure (body angular rate, specific force).
//!
//! Kinematics: the reference point is the rear-axle centre (its velocity is along body y, no
//! side slip); heading changes as dA/dt = −κ·v with κ > 0 for a left turn; the velocity follows
//! the road grade θ, while the body pitch adds suspension squat/dive and the body roll leans
//! outward in turns.

use rand::Rng;
use rand_chacha::ChaCha20Rng;

use super::geo::{self, cross, mat_t_vec, r_b_l, OMEGA_IE};
use super::scenario::{Route, Segment, Start, Vehicle};

/// Internal truth rate, Hz. Every sensor rate must divide it.
pub const TRUTH_HZ: f64 = 200.0;
/// Distance grid step, m.
const DS: f64 = 0.1;

/// One truth epoch.
#[derive(Debug, Clone, Copy, Default)]
pub struct TruthSample {
    /// Seconds since the scenario start.
    pub t: f64,
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub h_m: f64,
    /// ENU velocity, m/s.
    pub vel: [f64; 3],
    /// Azimuth, pitch, roll, rad.
    pub azimuth: f64,
    pub pitch: f64,
    pub roll: f64,
    /// Forward speed of the reference point, m/s, and its derivative.
    pub speed_mps: f64,
    pub accel_mps2: f64,
    /// Path curvature, 1/m, > 0 left.
    pub kappa: f64,
    /// Distance travelled, m.
    pub dist_m: f64,
    /// On a steel structure (magnetic disturbance).
    pub bridge: bool,
    /// Inertial angular rate in the body frame (x right, y forward, z up), rad/s.
    pub omega_ib_b: [f64; 3],
    /// Specific force in the body frame, m/s².
    pub f_b: [f64; 3],
}

/// One grid point of a drive leg.
#[derive(Debug, Clone, Copy)]
struct Cell {
    kappa: f64,
    grade: f64,
    vmax: f64,
    bridge: bool,
}

/// A leg between two stops, on the distance grid; `v[i]` is the planned speed at `i·DS`.
#[derive(Debug, Clone)]
struct Leg {
    cells: Vec<Cell>,
    v: Vec<f64>,
    /// Time from leg start at each grid point.
    t: Vec<f64>,
}

enum Phase {
    Stop(f64),
    Leg(Leg),
}

/// Expands the route into explicit segments (generated urban grid / highway first).
pub fn expand_route(route: &Route, rng: &mut ChaCha20Rng) -> Vec<Segment> {
    let mut segs = Vec::new();
    if let Some(u) = &route.urban_grid {
        for _ in 0..u.blocks {
            let len = rng.gen_range(u.block_m[0]..=u.block_m[1].max(u.block_m[0]));
            if rng.gen_bool(u.hill_prob.clamp(0.0, 1.0)) {
                let g = rng.gen_range(-u.max_grade_pct..=u.max_grade_pct);
                segs.push(Segment::Hill {
                    length_m: len,
                    grade_pct: g,
                    speed_kph: u.speed_kph,
                    ramp_m: 20.0,
                });
            } else {
                let bridge = rng.gen_bool(u.bridge_prob.clamp(0.0, 1.0));
                segs.push(Segment::Straight {
                    length_m: len,
                    speed_kph: u.speed_kph,
                    grade_pct: 0.0,
                    bridge,
                });
            }
            if rng.gen_bool(u.stop_prob.clamp(0.0, 1.0)) {
                segs.push(Segment::Stop {
                    duration_s: rng.gen_range(u.stop_s[0]..=u.stop_s[1].max(u.stop_s[0])),
                });
            }
            if rng.gen_bool(u.turn_prob.clamp(0.0, 1.0)) {
                let left = rng.gen_bool(0.5);
                let r =
                    rng.gen_range(u.turn_radius_m[0]..=u.turn_radius_m[1].max(u.turn_radius_m[0]));
                segs.push(Segment::Turn {
                    angle_deg: if left { 90.0 } else { -90.0 },
                    radius_m: r,
                    speed_kph: 25.0,
                });
            }
        }
    }
    if let Some(h) = &route.highway {
        let total = h.length_km * 1000.0;
        let mut done = 0.0;
        segs.push(Segment::Straight {
            length_m: 400.0,
            speed_kph: h.speed_kph,
            grade_pct: 0.0,
            bridge: false,
        });
        done += 400.0;
        while done < total {
            let len = rng.gen_range(300.0..1500.0);
            let g = rng.gen_range(-h.max_grade_pct..=h.max_grade_pct);
            segs.push(Segment::Hill {
                length_m: len,
                grade_pct: g,
                speed_kph: h.speed_kph,
                ramp_m: 150.0,
            });
            done += len;
            if rng.gen_bool((h.lane_changes_per_km * len / 1000.0).clamp(0.0, 1.0)) {
                let off = if rng.gen_bool(0.5) { 3.5 } else { -3.5 };
                segs.push(Segment::LaneChange {
                    offset_m: off,
                    length_m: 120.0,
                    speed_kph: h.speed_kph,
                });
                done += 120.0;
            }
            let ang = rng
                .gen_range(h.curve_angle_deg[0]..=h.curve_angle_deg[1].max(h.curve_angle_deg[0]));
            let r =
                rng.gen_range(h.curve_radius_m[0]..=h.curve_radius_m[1].max(h.curve_radius_m[0]));
            let ang = if rng.gen_bool(0.5) { ang } else { -ang };
            segs.push(Segment::Turn {
                angle_deg: ang,
                radius_m: r,
                speed_kph: h.speed_kph,
            });
            done += r * ang.to_radians().abs();
        }
    }
    segs.extend(route.segments.iter().cloned());
    segs
}

fn push_const(cells: &mut Vec<Cell>, len: f64, kappa: f64, grade: f64, vmax: f64, bridge: bool) {
    let n = (len / DS).round().max(1.0) as usize;
    cells.extend(std::iter::repeat_n(
        Cell {
            kappa,
            grade,
            vmax,
            bridge,
        },
        n,
    ));
}

/// Builds the legs (separated by stops) on the distance grid.
fn build_phases(route: &Route, segs: &[Segment], veh: &Vehicle) -> Vec<Phase> {
    let kph = 1.0 / 3.6;
    let mut phases = Vec::new();
    if route.initial_stop_s > 0.0 {
        phases.push(Phase::Stop(route.initial_stop_s));
    }
    let mut cells: Vec<Cell> = Vec::new();
    let flush = |cells: &mut Vec<Cell>, phases: &mut Vec<Phase>| {
        if !cells.is_empty() {
            phases.push(Phase::Leg(plan_leg(std::mem::take(cells), veh)));
        }
    };
    for seg in segs {
        match *seg {
            Segment::Straight {
                length_m,
                speed_kph,
                grade_pct,
                bridge,
            } => push_const(
                &mut cells,
                length_m,
                0.0,
                grade_pct / 100.0,
                speed_kph * kph,
                bridge,
            ),
            Segment::Turn {
                angle_deg,
                radius_m,
                speed_kph,
            } => {
                let k = angle_deg.signum() / radius_m.max(1.0);
                let ang = angle_deg.to_radians().abs();
                // Transition length: short relative to the arc, so the heading change is exact.
                let lt = (0.25 * ang * radius_m).min(10.0 * radius_m.sqrt());
                let v = speed_kph * kph;
                let n = (lt / DS).round().max(1.0) as usize;
                let lt = n as f64 * DS;
                // Integral of the two ramps is k·lt; the hold supplies the rest of the angle.
                let hold_n = (((ang / k.abs()) - lt) / DS).round().max(0.0) as usize;
                for i in 0..n {
                    cells.push(Cell {
                        kappa: k * (i as f64 + 0.5) / n as f64,
                        grade: 0.0,
                        vmax: v,
                        bridge: false,
                    });
                }
                cells.extend(std::iter::repeat_n(
                    Cell {
                        kappa: k,
                        grade: 0.0,
                        vmax: v,
                        bridge: false,
                    },
                    hold_n,
                ));
                for i in 0..n {
                    cells.push(Cell {
                        kappa: k * (n as f64 - i as f64 - 0.5) / n as f64,
                        grade: 0.0,
                        vmax: v,
                        bridge: false,
                    });
                }
            }
            Segment::Stop { duration_s } => {
                flush(&mut cells, &mut phases);
                phases.push(Phase::Stop(duration_s));
            }
            Segment::StopAndGo {
                cycles,
                go_m,
                stop_s,
                speed_kph,
            } => {
                for _ in 0..cycles {
                    push_const(&mut cells, go_m, 0.0, 0.0, speed_kph * kph, false);
                    flush(&mut cells, &mut phases);
                    phases.push(Phase::Stop(stop_s));
                }
            }
            Segment::Hill {
                length_m,
                grade_pct,
                speed_kph,
                ramp_m,
            } => {
                let n = (length_m / DS).round().max(1.0) as usize;
                let nr = ((ramp_m / DS).round() as usize).min(n / 2).max(1);
                let g = grade_pct / 100.0;
                for i in 0..n {
                    let f = if i < nr {
                        (i as f64 + 0.5) / nr as f64
                    } else if i >= n - nr {
                        (n - i) as f64 / nr as f64
                    } else {
                        1.0
                    };
                    cells.push(Cell {
                        kappa: 0.0,
                        grade: g * f,
                        vmax: speed_kph * kph,
                        bridge: false,
                    });
                }
            }
            Segment::LaneChange {
                offset_m,
                length_m,
                speed_kph,
            } => {
                // y(s) = d/2 (1 − cos(π s / L)) ⇒ κ ≈ y'' = d π² / (2 L²) cos(π s / L); ∫κ = 0.
                let n = (length_m / DS).round().max(1.0) as usize;
                let l = n as f64 * DS;
                for i in 0..n {
                    let s = (i as f64 + 0.5) * DS;
                    let k = offset_m * std::f64::consts::PI.powi(2) / (2.0 * l * l)
                        * (std::f64::consts::PI * s / l).cos();
                    cells.push(Cell {
                        kappa: k,
                        grade: 0.0,
                        vmax: speed_kph * kph,
                        bridge: false,
                    });
                }
            }
        }
    }
    flush(&mut cells, &mut phases);
    if route.final_stop_s > 0.0 {
        phases.push(Phase::Stop(route.final_stop_s));
    }
    phases
}

/// Moving average over `half` cells each side; preserves the sum (so turn angles stay exact).
fn smooth(x: &[f64], half: usize) -> Vec<f64> {
    let n = x.len();
    let mut pre = vec![0.0; n + 1];
    for i in 0..n {
        pre[i + 1] = pre[i] + x[i];
    }
    (0..n)
        .map(|i| {
            let a = i.saturating_sub(half);
            let b = (i + half + 1).min(n);
            (pre[b] - pre[a]) / (b - a) as f64
        })
        .collect()
}

fn plan_leg(mut cells: Vec<Cell>, veh: &Vehicle) -> Leg {
    // Grade changes over ~20 m (vertical curves); the curvature smoothing is light (1 m).
    let grade = smooth(&cells.iter().map(|c| c.grade).collect::<Vec<_>>(), 100);
    let kappa = smooth(&cells.iter().map(|c| c.kappa).collect::<Vec<_>>(), 5);
    for (i, c) in cells.iter_mut().enumerate() {
        c.grade = grade[i];
        c.kappa = kappa[i];
    }
    let n = cells.len();
    // v[i] at the start of cell i; v[n] at the end (0: every leg ends in a stop).
    let mut v = vec![0.0; n + 1];
    for c in cells.iter_mut() {
        if c.kappa.abs() > 1e-9 {
            c.vmax = c.vmax.min((veh.max_lat_accel_mps2 / c.kappa.abs()).sqrt());
        }
    }
    for i in 0..n {
        let lim = if i + 1 < n {
            cells[i + 1].vmax.min(cells[i].vmax)
        } else {
            0.0
        };
        v[i + 1] = lim.min((v[i] * v[i] + 2.0 * veh.max_accel_mps2 * DS).sqrt());
    }
    v[n] = 0.0;
    for i in (0..n).rev() {
        v[i] = v[i].min((v[i + 1] * v[i + 1] + 2.0 * veh.max_decel_mps2 * DS).sqrt());
    }
    v[0] = 0.0;
    let mut t = vec![0.0; n + 1];
    for i in 0..n {
        t[i + 1] = t[i] + 2.0 * DS / (v[i] + v[i + 1]).max(1e-9);
    }
    Leg { cells, v, t }
}

impl Leg {
    fn duration(&self) -> f64 {
        *self.t.last().unwrap_or(&0.0)
    }

    /// Distance, speed, acceleration and cell index at time `tau` since leg start (constant
    /// acceleration inside a grid cell, so this is exact for the planned profile).
    fn at(&self, tau: f64) -> (f64, f64, f64, usize) {
        let n = self.cells.len();
        let i = match self.t.binary_search_by(|x| x.total_cmp(&tau)) {
            Ok(i) => i.min(n - 1),
            Err(i) => i.saturating_sub(1).min(n - 1),
        };
        let (v0, v1) = (self.v[i], self.v[i + 1]);
        let a = (v1 * v1 - v0 * v0) / (2.0 * DS);
        let dt = (tau - self.t[i]).clamp(0.0, self.t[i + 1] - self.t[i]);
        let s = i as f64 * DS + v0 * dt + 0.5 * a * dt * dt;
        let v = (v0 + a * dt).max(0.0);
        (s.min((i + 1) as f64 * DS), v, a, i)
    }
}

/// The integrated reference trajectory.
pub struct Trajectory {
    pub samples: Vec<TruthSample>,
}

/// Generates the truth for `route` starting at `start`.
pub fn generate(start: &Start, route: &Route, veh: &Vehicle, rng: &mut ChaCha20Rng) -> Trajectory {
    let segs = expand_route(route, rng);
    let phases = build_phases(route, &segs, veh);
    let dt = 1.0 / TRUTH_HZ;
    let total: f64 = phases
        .iter()
        .map(|p| match p {
            Phase::Stop(d) => *d,
            Phase::Leg(l) => l.duration(),
        })
        .sum();
    let n = (total * TRUTH_HZ).ceil() as usize + 1;
    let mut out = Vec::with_capacity(n);
    let (mut lat, mut lon, mut h) = (
        start.lat_deg.to_radians(),
        start.lon_deg.to_radians(),
        start.height_m,
    );
    let mut az = start.azimuth_deg.to_radians();
    let mut dist_total = 0.0;
    let mut phase_idx = 0usize;
    let mut phase_t0 = 0.0;
    let mut prev_s_in_leg = 0.0;
    let mut prev_vel = [0.0; 3];
    let k_roll = veh.roll_per_lat_accel_deg.to_radians();
    let k_pitch = veh.pitch_per_lon_accel_deg.to_radians();
    // Suspension dynamics: body pitch/roll follow the accelerations through a first-order lag
    // (τ = 0.3 s) instead of stepping with the planned acceleration.
    let lag = 1.0 - (-dt / 0.3f64).exp();
    let (mut susp_pitch, mut susp_roll) = (0.0f64, 0.0f64);
    for k in 0..n {
        let t = k as f64 * dt;
        // Advance to the phase containing t.
        while phase_idx < phases.len() {
            let d = match &phases[phase_idx] {
                Phase::Stop(d) => *d,
                Phase::Leg(l) => l.duration(),
            };
            if t < phase_t0 + d || phase_idx + 1 == phases.len() {
                break;
            }
            phase_t0 += d;
            phase_idx += 1;
            prev_s_in_leg = 0.0;
        }
        let (speed, accel, kappa, grade, bridge, ds) = match phases.get(phase_idx) {
            Some(Phase::Leg(l)) => {
                let (s, v, a, i) = l.at(t - phase_t0);
                let c = l.cells[i];
                let ds = (s - prev_s_in_leg).max(0.0);
                prev_s_in_leg = s;
                (v, a, c.kappa, c.grade, c.bridge, ds)
            }
            _ => (0.0, 0.0, 0.0, 0.0, false, 0.0),
        };
        az = (az - kappa * ds).rem_euclid(std::f64::consts::TAU);
        dist_total += ds;
        let theta = grade.atan();
        let vel = [
            speed * az.sin() * theta.cos(),
            speed * az.cos() * theta.cos(),
            speed * theta.sin(),
        ];
        if k > 0 {
            // Trapezoidal position update on the ellipsoid (spec §2.6 with the right radii).
            let ve = 0.5 * (prev_vel[0] + vel[0]);
            let vn = 0.5 * (prev_vel[1] + vel[1]);
            let vu = 0.5 * (prev_vel[2] + vel[2]);
            let lat_mid = lat + 0.5 * dt * vn / (geo::r_m(lat) + h);
            let h_mid = h + 0.5 * dt * vu;
            lat += dt * vn / (geo::r_m(lat_mid) + h_mid);
            lon += dt * ve / ((geo::r_n(lat_mid) + h_mid) * lat_mid.cos());
            // Keep longitude in (−π, π] across the antimeridian.
            if lon > std::f64::consts::PI {
                lon -= std::f64::consts::TAU;
            } else if lon <= -std::f64::consts::PI {
                lon += std::f64::consts::TAU;
            }
            h += dt * vu;
        }
        prev_vel = vel;
        let lat_acc = speed * speed * kappa;
        susp_pitch += lag * (k_pitch * accel - susp_pitch);
        susp_roll += lag * (k_roll * lat_acc - susp_roll);
        out.push(TruthSample {
            t,
            lat_rad: lat,
            lon_rad: lon,
            h_m: h,
            vel,
            azimuth: az,
            pitch: theta + susp_pitch,
            roll: susp_roll,
            speed_mps: speed,
            accel_mps2: accel,
            kappa,
            dist_m: dist_total,
            bridge,
            omega_ib_b: [0.0; 3],
            f_b: [0.0; 3],
        });
    }
    derive_inertial(&mut out);
    Trajectory { samples: out }
}

/// Fills the ideal gyro and accelerometer outputs by central differences of the truth attitude
/// and velocity: ω_ib^b = ω_nb^b + C_n^b (ω_ie^n + ω_en^n) and
/// f^b = C_n^b (v̇^n + (2 ω_ie^n + ω_en^n) × v^n − g^n), with g^n = [0, 0, −g].
fn derive_inertial(s: &mut [TruthSample]) {
    let n = s.len();
    if n < 3 {
        return;
    }
    let dt = 1.0 / TRUTH_HZ;
    for k in 0..n {
        let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
        let span = (b - a) as f64 * dt;
        let c = r_b_l(s[k].azimuth, s[k].pitch, s[k].roll);
        let ca = r_b_l(s[a].azimuth, s[a].pitch, s[a].roll);
        let cb = r_b_l(s[b].azimuth, s[b].pitch, s[b].roll);
        // Ω_nb^b = C^T Ċ; take the skew part.
        let mut w = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                let mut acc = 0.0;
                for m in 0..3 {
                    acc += c[m][i] * (cb[m][j] - ca[m][j]) / span;
                }
                w[i][j] = acc;
            }
        }
        let omega_nb = [
            0.5 * (w[2][1] - w[1][2]),
            0.5 * (w[0][2] - w[2][0]),
            0.5 * (w[1][0] - w[0][1]),
        ];
        let (lat, h) = (s[k].lat_rad, s[k].h_m);
        let v = s[k].vel;
        let rm = geo::r_m(lat) + h;
        let rn = geo::r_n(lat) + h;
        let w_ie = [0.0, OMEGA_IE * lat.cos(), OMEGA_IE * lat.sin()];
        let w_en = [-v[1] / rm, v[0] / rn, v[0] * lat.tan() / rn];
        let w_in_b = mat_t_vec(
            &c,
            [w_ie[0] + w_en[0], w_ie[1] + w_en[1], w_ie[2] + w_en[2]],
        );
        let vdot: [f64; 3] = std::array::from_fn(|i| (s[b].vel[i] - s[a].vel[i]) / span);
        let cor = cross(
            [
                2.0 * w_ie[0] + w_en[0],
                2.0 * w_ie[1] + w_en[1],
                2.0 * w_ie[2] + w_en[2],
            ],
            v,
        );
        let g = geo::gravity(lat, h);
        let f_n = [vdot[0] + cor[0], vdot[1] + cor[1], vdot[2] + cor[2] + g];
        s[k].omega_ib_b = [
            omega_nb[0] + w_in_b[0],
            omega_nb[1] + w_in_b[1],
            omega_nb[2] + w_in_b[2],
        ];
        s[k].f_b = mat_t_vec(&c, f_n);
    }
}
