//! Vehicle-sensor error models applied to the truth: vertical gyro and horizontal
//! accelerometers, wheel speeds, raw magnetometer with vehicle iron and transient disturbances,
//! and the compass module. Produces physical-unit records that `can_out` encodes through the
//! reference DBC.

use rand::Rng;
use rand_chacha::ChaCha20Rng;

use super::geo::{mat_t_vec, r_b_l, wrap_360};
use super::noise::{gauss, quantize, stream, GaussMarkov};
use super::scenario::{Sensors, Vehicle};
use super::trajectory::{TruthSample, TRUTH_HZ};

/// One sensor output in physical units, at `t` seconds since the scenario start.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    pub t: f64,
    pub kind: RecordKind,
}

/// What a record carries (units as in the DBC).
#[derive(Debug, Clone, PartialEq)]
pub enum RecordKind {
    /// Yaw rate deg/s (positive left), forward and right specific force m/s².
    YawAccel {
        yaw_dps: f64,
        lon_mps2: f64,
        lat_mps2: f64,
    },
    /// FL, FR, RL, RR in km/h, and the ESC vehicle speed (mean of the rear wheels).
    Wheels { kph: [f64; 4], vehicle_kph: f64 },
    /// Raw magnetometer, body frame, µT.
    Mag { x_ut: f64, y_ut: f64, z_ut: f64 },
    /// Compass heading, degrees from magnetic north.
    Compass { heading_deg: f64 },
    /// One radar cycle.
    Radar(Vec<super::radar::Track>),
}

/// Earth field in ENU (µT) plus declination (deg, east positive) at the start position/date.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EarthField {
    pub enu_ut: [f64; 3],
    pub declination_deg: f64,
    /// Date the model was evaluated at (WMM is valid 2020..2029; other dates are clamped).
    pub model_year: i32,
}

impl EarthField {
    /// World Magnetic Model field at the position and date.
    pub fn wmm(
        lat_deg: f64,
        lon_deg: f64,
        h_m: f64,
        year: i32,
        ordinal: u16,
    ) -> Option<EarthField> {
        use world_magnetic_model::time::Date;
        use world_magnetic_model::uom::si::angle::degree;
        use world_magnetic_model::uom::si::f32::{Angle, Length};
        use world_magnetic_model::uom::si::length::meter;
        use world_magnetic_model::uom::si::magnetic_flux_density::nanotesla;
        let y = year.clamp(2020, 2029);
        let date = Date::from_ordinal_date(y, ordinal.clamp(1, 365)).ok()?;
        let f = world_magnetic_model::GeomagneticField::new(
            Length::new::<meter>(h_m as f32),
            Angle::new::<degree>(lat_deg as f32),
            Angle::new::<degree>(lon_deg as f32),
            date,
        )
        .ok()?;
        let n = f64::from(f.x().get::<nanotesla>()) * 1e-3;
        let e = f64::from(f.y().get::<nanotesla>()) * 1e-3;
        let d = f64::from(f.z().get::<nanotesla>()) * 1e-3;
        Some(EarthField {
            enu_ut: [e, n, -d],
            declination_deg: f64::from(f.declination().get::<degree>()),
            model_year: y,
        })
    }
}

/// Stream ids (one independent RNG stream per sensor).
const S_IMU: u64 = 10;
const S_WHEEL: u64 = 11;
const S_MAG: u64 = 12;

fn stride(rate_hz: f64) -> usize {
    (TRUTH_HZ / rate_hz).round().max(1.0) as usize
}

/// The per-run constants drawn for the IMU (reported in the sim manifest).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct ImuDraw {
    pub gyro_bias_dps: f64,
    pub gyro_scale: f64,
    pub accel_bias_mps2: [f64; 2],
    pub accel_scale: [f64; 2],
}

/// Gyro and accelerometers at the gyro rate.
pub fn imu(
    truth: &[TruthSample],
    s: &Sensors,
    veh: &Vehicle,
    seed: u64,
    out: &mut Vec<Record>,
) -> ImuDraw {
    let mut rng = stream(seed, S_IMU);
    let g = &s.gyro;
    let a = &s.accel;
    let dt = 1.0 / g.rate_hz;
    let draw = ImuDraw {
        gyro_bias_dps: g.turn_on_bias_dps * gauss(&mut rng),
        gyro_scale: g.scale_factor * gauss(&mut rng),
        accel_bias_mps2: [a.bias_mps2 * gauss(&mut rng), a.bias_mps2 * gauss(&mut rng)],
        accel_scale: [
            a.scale_factor * gauss(&mut rng),
            a.scale_factor * gauss(&mut rng),
        ],
    };
    let mut gyro_gm = GaussMarkov::new(g.bias_instability_dps, g.bias_tau_s, dt, &mut rng);
    let mut acc_gm = [
        GaussMarkov::new(a.bias_instability_mps2, a.bias_tau_s, dt, &mut rng),
        GaussMarkov::new(a.bias_instability_mps2, a.bias_tau_s, dt, &mut rng),
    ];
    // ARW (deg/√h) → white rate noise per sample: σ = ARW/60 · 1/√Δt  (deg/s).
    let arw_sigma = g.arw_dph / 60.0 / dt.sqrt();
    for ts in truth.iter().step_by(stride(g.rate_hz)) {
        let w_true = ts.omega_ib_b[2].to_degrees();
        let yaw = w_true * (1.0 + draw.gyro_scale)
            + g.zero_offset_dps
            + draw.gyro_bias_dps
            + gyro_gm.step(&mut rng)
            + arw_sigma * gauss(&mut rng);
        let vib = veh.vibration_mps2 * (ts.speed_mps / 13.9);
        // Body x (right) is index 0 (lateral), body y (forward) index 1. A gravity-free
        // longitudinal channel reports the path acceleration dv/dt instead of f_y.
        let ideal = [
            ts.f_b[0],
            if a.lon_gravity {
                ts.f_b[1]
            } else {
                ts.accel_mps2
            },
        ];
        let mut f = [0.0; 2];
        for i in 0..2 {
            f[i] = ideal[i] * (1.0 + draw.accel_scale[i])
                + draw.accel_bias_mps2[i]
                + acc_gm[i].step(&mut rng)
                + a.noise_mps2 * gauss(&mut rng)
                + vib * gauss(&mut rng);
        }
        out.push(Record {
            t: ts.t,
            kind: RecordKind::YawAccel {
                yaw_dps: quantize(yaw - g.quant_origin_dps, g.quant_dps) + g.quant_origin_dps,
                lon_mps2: quantize(f[1], a.quant_mps2),
                lat_mps2: quantize(f[0], a.quant_mps2),
            },
        });
    }
    draw
}

/// Ground speed of each wheel (FL, FR, RL, RR) for a rear-axle reference point: the wheel at
/// body position (x, y) moves with v_y + ω × (x, y) where ω = κ v is the yaw rate over ground.
pub fn wheel_ground_speeds(ts: &TruthSample, veh: &Vehicle) -> [f64; 4] {
    let v = ts.speed_mps;
    let w = ts.kappa * v;
    let half = 0.5 * veh.track_m;
    let l = veh.wheelbase_m;
    let sp = |x: f64, y: f64| {
        let vx = -w * y;
        let vy = v + w * x;
        (vx * vx + vy * vy).sqrt()
    };
    [sp(-half, l), sp(half, l), sp(-half, 0.0), sp(half, 0.0)]
}

/// Wheel speeds and the ESC vehicle speed at the wheel rate.
pub fn wheels(
    truth: &[TruthSample],
    s: &Sensors,
    veh: &Vehicle,
    seed: u64,
    out: &mut Vec<Record>,
) -> [f64; 4] {
    let mut rng = stream(seed, S_WHEEL);
    let w = &s.wheel;
    let scale: [f64; 4] =
        std::array::from_fn(|_| 1.0 + w.scale_factor + w.wheel_spread * gauss(&mut rng));
    let lag = (w.latency_s * TRUTH_HZ).round() as usize;
    for (k, ts) in truth.iter().enumerate().step_by(stride(w.rate_hz)) {
        let src = &truth[k.saturating_sub(lag)];
        let ground = wheel_ground_speeds(src, veh);
        let mut kph = [0.0; 4];
        for i in 0..4 {
            let raw = ground[i] * 3.6 * scale[i]
                + if ground[i] > 0.0 {
                    w.noise_kph * gauss(&mut rng)
                } else {
                    0.0
                };
            kph[i] = if raw < w.cutoff_kph {
                0.0
            } else {
                quantize(raw, w.quant_kph)
            };
        }
        let vehicle_kph = quantize(0.5 * (kph[2] + kph[3]), w.quant_kph);
        out.push(Record {
            t: ts.t,
            kind: RecordKind::Wheels { kph, vehicle_kph },
        });
    }
    scale
}

/// A transient magnetic disturbance in the body frame.
#[derive(Debug, Clone, Copy)]
struct Transient {
    t0: f64,
    dur: f64,
    vec_ut: [f64; 3],
}

/// Raw magnetometer and compass. Field model: m = S·(C_n^b h^n + d) + b + noise, with S the
/// soft-iron matrix, b the hard iron, d the transient disturbances (trucks, rails, bridges).
pub fn magnetometer(
    truth: &[TruthSample],
    s: &Sensors,
    field: &EarthField,
    seed: u64,
    out: &mut Vec<Record>,
) {
    let mut rng = stream(seed, S_MAG);
    let m = &s.mag;
    let dur_total = truth.last().map(|t| t.t).unwrap_or(0.0);
    let mut transients = Vec::new();
    let mut poisson =
        |rate_per_h: f64, dur: f64, amp: f64, vertical: bool, rng: &mut ChaCha20Rng| {
            if rate_per_h <= 0.0 {
                return;
            }
            let mut t = 0.0;
            loop {
                let u: f64 = rng.gen_range(1e-12..1.0);
                t += -u.ln() * 3600.0 / rate_per_h;
                if t >= dur_total {
                    break;
                }
                let ang = rng.gen_range(0.0..std::f64::consts::TAU);
                let a = amp * (0.5 + rng.gen_range(0.0..1.0));
                let v = if vertical {
                    [0.3 * a * ang.cos(), 0.3 * a * ang.sin(), a]
                } else {
                    [a * ang.cos(), a * ang.sin(), 0.3 * a * gauss(rng)]
                };
                transients.push(Transient {
                    t0: t,
                    dur,
                    vec_ut: v,
                });
            }
        };
    poisson(m.trucks_per_hour, 2.5, m.truck_ut, false, &mut rng);
    poisson(m.rails_per_hour, 0.6, m.rail_ut, true, &mut rng);
    let bridge_phase: [f64; 3] = std::array::from_fn(|_| rng.gen_range(0.0..std::f64::consts::TAU));
    let mut comp_valid_t = f64::NEG_INFINITY;
    for ts in truth.iter().step_by(stride(m.rate_hz)) {
        let c = r_b_l(ts.azimuth, ts.pitch, ts.roll);
        let h_b = mat_t_vec(&c, field.enu_ut);
        let mut d = [0.0; 3];
        for tr in &transients {
            let x = (ts.t - tr.t0) / (0.25 * tr.dur);
            if x.abs() < 4.0 {
                let bell = (-0.5 * x * x).exp();
                for (di, v) in d.iter_mut().zip(tr.vec_ut) {
                    *di += v * bell;
                }
            }
        }
        if ts.bridge {
            // Steel girders: a field that varies with distance along the bridge (~10 m period).
            for (i, ph) in bridge_phase.iter().enumerate() {
                d[i] += m.bridge_ut
                    * (ts.dist_m * std::f64::consts::TAU / (9.0 + 3.0 * i as f64) + ph).sin();
            }
        }
        let hd = [h_b[0] + d[0], h_b[1] + d[1], h_b[2] + d[2]];
        let si = &m.soft_iron;
        let mut raw = [0.0; 3];
        for i in 0..3 {
            raw[i] = si[3 * i] * hd[0]
                + si[3 * i + 1] * hd[1]
                + si[3 * i + 2] * hd[2]
                + m.hard_iron_ut[i]
                + m.noise_ut * gauss(&mut rng);
            raw[i] = quantize(raw[i], m.quant_ut);
        }
        out.push(Record {
            t: ts.t,
            kind: RecordKind::Mag {
                x_ut: raw[0],
                y_ut: raw[1],
                z_ut: raw[2],
            },
        });
        // Compass module at 10 Hz: calibrated for the vehicle's own iron, tilt-compensated with the
        // true attitude, so it sees the Earth field plus the transient disturbances only.
        if ts.t - comp_valid_t >= 0.1 - 1e-9 {
            comp_valid_t = ts.t;
            let dl = super::geo::mat_vec(&c, d);
            let e = field.enu_ut[0] + dl[0];
            let n = field.enu_ut[1] + dl[1];
            // Heading of body y from magnetic north: true azimuth − declination, perturbed by the
            // horizontal disturbance rotating the apparent north.
            let north_rot =
                e.atan2(n).to_degrees() - field.enu_ut[0].atan2(field.enu_ut[1]).to_degrees();
            let hdg = ts.azimuth.to_degrees() - field.declination_deg - north_rot
                + m.compass_noise_deg * gauss(&mut rng);
            out.push(Record {
                t: ts.t,
                kind: RecordKind::Compass {
                    heading_deg: wrap_360(quantize(hdg, m.compass_quant_deg)),
                },
            });
        }
    }
}
