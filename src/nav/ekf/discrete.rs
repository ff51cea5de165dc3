//! The discrete time update's per-interval terms, computed as cheaply as the 100 Hz rate asks
//! and to the same doubles as [`Ekf::transition`](super::Ekf::transition) and
//! [`Ekf::process_noise`](super::Ekf::process_noise):
//!
//! - the Gauss–Markov factors e^{−Δt/τ} of Φ and σ²(1 − e^{−2Δt/τ}) of Q stay six `exp` per
//!   update (a cache keyed by Δt's bits was tried: bus timestamps jitter by microseconds, so
//!   on the simulated 31-min drive it missed nearly always and cost 411 instructions a call);
//! - one sine and cosine of the latitude serve R_M, R_N, gravity, F and Q (the reference
//!   functions each take their own sine of the same latitude);
//! - Φ = I + FΔt is written on F's nonzero entries only: each entry is δ_ij + F_ij·Δt, the
//!   double the dense sum makes (the entries left out are exactly δ_ij + 0·Δt = δ_ij).

use super::{ErrorModel, ProcessNoise, StateMat, StateVec};
use crate::nav::earth::{gravity_of_sin, r_m_of_sin, r_n_of_sin, OMEGA_IE};
use crate::nav::riss::RissState;

/// The latitude terms F and Q share: sin φ, cos φ, R_M + h and R_N + h.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Geo {
    pub sl: f64,
    pub cl: f64,
    pub rm_h: f64,
    pub rn_h: f64,
}

impl Geo {
    pub fn at(s: &RissState) -> Geo {
        let (sl, cl) = s.lat_rad.sin_cos();
        Geo {
            sl,
            cl,
            rm_h: r_m_of_sin(sl) + s.height_m,
            rn_h: r_n_of_sin(sl) + s.height_m,
        }
    }
}

/// The nonzero entries of the continuous-time F (spec §3.3) at the mechanization state `s`,
/// each passed once to `set(row, column, value)` (no entry twice).
pub(super) fn f_entries(
    s: &RissState,
    model: ErrorModel,
    noise: &ProcessNoise,
    geo: &Geo,
    mut set: impl FnMut(usize, usize, f64),
) {
    use super::idx::*;
    let Geo { sl, cl, rm_h, rn_h } = *geo;
    let tl = sl / cl;
    let (ve, vn, vu) = (s.v_e, s.v_n, s.v_u);
    let a_dot = s.azimuth_rate_rps;
    let sec2 = 1.0 / (cl * cl);
    let f71 = OMEGA_IE * cl + ve * sec2 / rn_h;

    // Position block.
    set(LAT, VN, 1.0 / rm_h);
    set(LON, LAT, ve * tl / (rn_h * cl));
    set(LON, VE, 1.0 / (rn_h * cl));
    set(H, VU, 1.0);
    // Azimuth row.
    set(AZ, LAT, f71);
    set(AZ, VE, tl / rn_h);
    set(AZ, BZ, 1.0);
    // Gauss–Markov sensor errors.
    set(AOD, AOD, -1.0 / noise.aod_gm_tau_s);
    set(BZ, BZ, -1.0 / noise.gyro_gm_tau_s);
    set(MAG, MAG, -1.0 / noise.mag_gm_tau_s);

    match model {
        ErrorModel::Thesis9 => {
            let (sa, ca) = s.azimuth_rad.sin_cos();
            let (sp, cp) = s.pitch_rad.sin_cos();
            // Odometer-acceleration error integrates into velocity (F48, F58, F68).
            set(VE, AOD, sa * cp);
            set(VN, AOD, ca * cp);
            set(VU, AOD, sp);
            // Derivative form of the heading/bias coupling (spec §3.3 table).
            set(VE, LAT, vn * f71);
            set(VN, LAT, -ve * f71);
            set(VE, VE, vn * tl / rn_h);
            set(VE, VN, a_dot);
            set(VN, VE, -a_dot - ve * tl / rn_h);
            set(VE, AZ, s.a_od * ca * cp);
            set(VN, AZ, -s.a_od * sa * cp);
            set(VE, BZ, vn);
            set(VN, BZ, -ve);
        }
        ErrorModel::Extended => {
            // Algebraic heading and scale errors enter the position rates directly.
            set(LAT, AZ, -ve / rm_h);
            set(LAT, SCALE, vn / rm_h);
            set(LON, AZ, vn / (rn_h * cl));
            set(LON, SCALE, ve / (rn_h * cl));
            set(H, SCALE, vu);
            // δ(dA/dt) = −ω_c δs_g.
            set(AZ, GSCALE, -s.yaw_rate_corr_rps);
            // a_od enters the mechanization only through pitch (Eq. 2.5):
            // δp = −δa_od/(g cos p), so δv_U = −v_od δa_od / g and the height drifts.
            let g = gravity_of_sin(sl, s.height_m);
            set(H, AOD, -s.v_od / g);
        }
    }
}

/// The Gauss–Markov terms of one Δt: Φ's diagonal e^{−Δt/τ} and Q's σ²(1 − e^{−2Δt/τ}) for
/// the odometer-acceleration, gyro-drift and magnetic states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct GaussMarkov {
    pub phi: [f64; 3],
    pub q: [f64; 3],
}

impl GaussMarkov {
    /// The terms computed afresh (the expressions of `transition` and `process_noise`).
    pub fn of(n: &ProcessNoise, dt: f64) -> GaussMarkov {
        Self::of_needed(n, dt, [true; 3])
    }

    /// The terms of the states with `needed[i]`; the others hold (Φ = 1, Q = 0) without the
    /// two `exp`s. The time update passes a frozen state whose estimate is zero as not
    /// needed: its row and column of P are set to zero whatever Φ and Q hold, and its
    /// diagonal entry of Φ is the only one of its row (sensor errors are driven by nothing
    /// else), so it multiplies only that zero estimate.
    pub fn of_needed(n: &ProcessNoise, dt: f64, needed: [bool; 3]) -> GaussMarkov {
        let taus = [n.aod_gm_tau_s, n.gyro_gm_tau_s, n.mag_gm_tau_s];
        let sig = [n.aod_gm_sigma_mps2, n.gyro_gm_sigma_rps, n.mag_gm_sigma_rad];
        GaussMarkov {
            phi: std::array::from_fn(|i| {
                if needed[i] {
                    (-dt / taus[i]).exp()
                } else {
                    1.0
                }
            }),
            q: std::array::from_fn(|i| {
                if needed[i] {
                    sig[i].powi(2) * (1.0 - (-2.0 * dt / taus[i]).exp())
                } else {
                    0.0
                }
            }),
        }
    }
}

/// Φ = I + FΔt with the exact Gauss–Markov diagonal, built on F's nonzero entries.
pub(super) fn transition(
    s: &RissState,
    model: ErrorModel,
    noise: &ProcessNoise,
    geo: &Geo,
    dt: f64,
    gm: &GaussMarkov,
) -> StateMat {
    use super::idx::*;
    let mut phi = StateMat::identity();
    f_entries(s, model, noise, geo, |i, j, v| {
        phi[(i, j)] = (if i == j { 1.0 } else { 0.0 }) + v * dt;
    });
    phi[(AOD, AOD)] = gm.phi[0];
    phi[(BZ, BZ)] = gm.phi[1];
    phi[(MAG, MAG)] = gm.phi[2];
    phi
}

/// Q_k of `Ekf::process_noise` from the shared latitude terms and the Gauss–Markov terms.
pub(super) fn process_noise(
    model: ErrorModel,
    n: &ProcessNoise,
    geo: &Geo,
    dt: f64,
    gm: &GaussMarkov,
) -> StateVec {
    use super::idx::*;
    let mut q = StateVec::zeros();
    let rm_h = geo.rm_h;
    let rn_h = geo.rn_h * geo.cl;
    let qv = n.velocity_noise_mps_per_sqrt_s.powi(2) * dt;
    let mut qp = n.position_noise_m_per_sqrt_s.powi(2) * dt;
    if model == ErrorModel::Extended {
        // White odometer speed noise integrates into a position random walk.
        qp += qv;
    } else {
        q[VE] = qv;
        q[VN] = qv;
        q[VU] = qv;
    }
    q[LAT] = qp / (rm_h * rm_h);
    q[LON] = qp / (rn_h * rn_h);
    q[H] = qp;
    q[AZ] = n.gyro_arw_rad_per_sqrt_s.powi(2) * dt;
    q[AOD] = gm.q[0];
    q[BZ] = gm.q[1];
    q[MAG] = gm.q[2];
    if model == ErrorModel::Extended {
        q[SCALE] = n.odo_scale_rw_per_sqrt_s.powi(2) * dt;
        q[GSCALE] = n.gyro_scale_rw_per_sqrt_s.powi(2) * dt;
    }
    q
}

#[cfg(test)]
mod tests {
    use super::super::{f_matrix, idx, Ekf, ErrorModel, ProcessNoise, StateMat, StateVec, N};
    use super::*;
    use crate::nav::earth::{r_m, r_n};

    /// Q as `Ekf::process_noise` computed it before the shared terms (its own sines, its
    /// own `exp`s).
    fn reference_q(model: ErrorModel, n: &ProcessNoise, s: &RissState, dt: f64) -> StateVec {
        use idx::*;
        let mut q = StateVec::zeros();
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
        let qv = n.velocity_noise_mps_per_sqrt_s.powi(2) * dt;
        let mut qp = n.position_noise_m_per_sqrt_s.powi(2) * dt;
        if model == ErrorModel::Extended {
            qp += qv;
        } else {
            q[VE] = qv;
            q[VN] = qv;
            q[VU] = qv;
        }
        q[LAT] = qp / (rm_h * rm_h);
        q[LON] = qp / (rn_h * rn_h);
        q[H] = qp;
        q[AZ] = n.gyro_arw_rad_per_sqrt_s.powi(2) * dt;
        q[AOD] = n.aod_gm_sigma_mps2.powi(2) * (1.0 - (-2.0 * dt / n.aod_gm_tau_s).exp());
        q[BZ] = n.gyro_gm_sigma_rps.powi(2) * (1.0 - (-2.0 * dt / n.gyro_gm_tau_s).exp());
        q[MAG] = n.mag_gm_sigma_rad.powi(2) * (1.0 - (-2.0 * dt / n.mag_gm_tau_s).exp());
        if model == ErrorModel::Extended {
            q[SCALE] = n.odo_scale_rw_per_sqrt_s.powi(2) * dt;
            q[GSCALE] = n.gyro_scale_rw_per_sqrt_s.powi(2) * dt;
        }
        q
    }

    /// The dense Φ: I + FΔt with e^{−Δt/τ} on the Gauss–Markov diagonal.
    fn dense_phi(ekf: &Ekf, s: &RissState, dt: f64) -> StateMat {
        let n = ekf.noise();
        let mut phi = StateMat::identity() + f_matrix(s, ekf.model(), n) * dt;
        phi[(idx::AOD, idx::AOD)] = (-dt / n.aod_gm_tau_s).exp();
        phi[(idx::BZ, idx::BZ)] = (-dt / n.gyro_gm_tau_s).exp();
        phi[(idx::MAG, idx::MAG)] = (-dt / n.mag_gm_tau_s).exp();
        phi
    }

    fn state(k: usize) -> RissState {
        let x = k as f64;
        let v = if k.is_multiple_of(7) {
            0.0
        } else {
            12.0 + (0.37 * x).sin() * 9.0
        };
        let az = (1.3 * x).rem_euclid(std::f64::consts::TAU);
        let pitch = 0.04 * (0.11 * x).sin();
        RissState {
            lat_rad: 0.2 + 0.9 * (0.05 * x).sin(),
            lon_rad: 1.0,
            height_m: 50.0 + 400.0 * (0.21 * x).cos(),
            v_e: v * az.sin() * pitch.cos(),
            v_n: v * az.cos() * pitch.cos(),
            v_u: v * pitch.sin(),
            azimuth_rad: az,
            pitch_rad: pitch,
            roll_rad: 0.01,
            v_od: v,
            a_od: (0.7 * x).cos(),
            azimuth_rate_rps: 0.3 * (0.9 * x).sin(),
            yaw_rate_corr_rps: 0.3 * (0.8 * x).cos(),
        }
    }

    fn bits(m: &[f64]) -> Vec<u64> {
        m.iter().map(|v| v.to_bits()).collect()
    }

    /// Φ on F's entries is I + FΔt bit for bit (including the sign of zeros), and Q from the
    /// shared terms is the reference Q bit for bit, on states of both error models (zero
    /// speed included, where F has signed zeros).
    #[test]
    fn sparse_phi_and_shared_term_q_equal_the_direct_ones_bit_for_bit() {
        let noise = ProcessNoise {
            mag_gm_sigma_rad: 0.03,
            ..ProcessNoise::default()
        };
        let dts = |k: usize| match k % 9 {
            0..=3 => 0.01,
            4 => 0.010_000_000_000_000_002,
            5 => 0.01,
            6 => 0.02,
            7 => 0.010_000_000_000_000_002,
            _ => 0.001 * (1 + k % 13) as f64,
        };
        for model in [ErrorModel::Extended, ErrorModel::Thesis9] {
            let ekf = Ekf::new(model, noise, &[1.0; N]);
            for k in 0..500 {
                let (s, dt) = (state(k), dts(k));
                let geo = Geo::at(&s);
                let gm = GaussMarkov::of(&noise, dt);
                let phi = transition(&s, model, &noise, &geo, dt, &gm);
                assert_eq!(
                    bits(phi.as_slice()),
                    bits(dense_phi(&ekf, &s, dt).as_slice())
                );
                assert_eq!(
                    bits(phi.as_slice()),
                    bits(ekf.transition(&s, dt).as_slice())
                );
                let q = process_noise(model, &noise, &geo, dt, &gm);
                let want = reference_q(model, &noise, &s, dt);
                assert_eq!(bits(q.as_slice()), bits(want.as_slice()), "{model:?} {k}");
                assert_eq!(
                    bits(ekf.process_noise(&s, dt).as_slice()),
                    bits(want.as_slice())
                );
            }
        }
    }
}
