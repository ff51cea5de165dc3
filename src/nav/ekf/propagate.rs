//! The EKF time update P ← Φ P Φᵀ + Q exploiting the structure of Φ and P, with the same
//! result as the dense 12×12 products it replaces.
//!
//! Φ = I + FΔt has about 30 nonzero entries of 144 (spec §3.3: the position, azimuth and
//! Gauss–Markov rows), and the frozen states' rows and columns of P are exact zeros (three δv
//! states in the extended model, δs and δs_g in the thesis model, the magnetic state when
//! there is no magnetometer). The dense products were ≈ 11 k instructions per 100 Hz epoch,
//! most of a replay's filter time.
//!
//! **Why the result is the same double for double.** nalgebra computes each entry of a
//! product as the sum over k = 0, 1, …, N−1 of a[i,k]·b[k,j], accumulated left to right,
//! without fused multiply-adds. Here each entry is the same sum in the same order, leaving
//! out only terms that are exact zeros: a zero entry of Φ, or a row of P that is zero.
//! Adding ±0 to a sum changes nothing but possibly the sign of an exactly zero result, so
//! every entry is bit-identical up to the sign of zeros, and the unit tests below compare with
//! the dense expression exactly. Only the active block of the result is computed, because the
//! symmetrization that follows sets the frozen rows and columns to zero anyway; and a frozen
//! state whose row of P is not zero (a re-anchor widens δv before the next symmetrization) is
//! kept in the sums, as the dense product would keep it.

use super::{StateMat, StateVec, N};

/// x ← Φ x (the dense product: 144 multiply-adds, not worth a structure).
pub(super) fn propagate_state(phi: &StateMat, x: &StateVec) -> StateVec {
    phi * x
}

/// Indices `k` with `keep[k]`, ascending, in a fixed-size list (no allocation, no zeroing
/// beyond `N` bytes: this runs at the 100 Hz prediction rate).
struct IndexList {
    len: usize,
    idx: [u8; N],
}

impl IndexList {
    fn of(keep: impl Fn(usize) -> bool) -> IndexList {
        let mut l = IndexList {
            len: 0,
            idx: [0; N],
        };
        for k in 0..N {
            if keep(k) {
                l.idx[l.len] = k as u8;
                l.len += 1;
            }
        }
        l
    }

    fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.idx[..self.len].iter().map(|&k| k as usize)
    }
}

/// P ← sym(Φ P Φᵀ + diag(q)) with the frozen rows and columns set to zero, where
/// sym(M) = (M + Mᵀ)/2: what `Ekf::predict` computed with dense products and
/// `Ekf::symmetrize`.
pub(super) fn propagate_covariance(
    phi: &StateMat,
    p: &StateMat,
    q: &StateVec,
    frozen: &[bool; N],
) -> StateMat {
    // States whose row or column of P may be nonzero.
    let live =
        IndexList::of(|k| !frozen[k] || (0..N).any(|j| p[(k, j)] != 0.0 || p[(j, k)] != 0.0));
    let active = IndexList::of(|k| !frozen[k]);
    // Row i of Φ restricted to its nonzero entries in live columns, ascending (the rows the
    // active block of the result needs).
    let mut row_len = [0usize; N];
    let mut row_col = [[0u8; N]; N];
    let mut row_val = [[0.0f64; N]; N];
    for i in active.iter() {
        let mut n = 0;
        for k in live.iter() {
            let v = phi[(i, k)];
            if v != 0.0 {
                row_col[i][n] = k as u8;
                row_val[i][n] = v;
                n += 1;
            }
        }
        row_len[i] = n;
    }
    // A = Φ P on the active rows and live columns (the other columns of A are zero: P's
    // columns there are), row-major by state index. Each entry still receives its terms in
    // ascending k, as in the dense product.
    let mut a = [[0.0f64; N]; N];
    for i in active.iter() {
        let ai = &mut a[i];
        for n in 0..row_len[i] {
            let (k, v) = (row_col[i][n] as usize, row_val[i][n]);
            for j in live.iter() {
                ai[j] += v * p[(k, j)];
            }
        }
    }
    // B = A Φᵀ on the active block: B[i,j] = Σ_k A[i,k] Φ[j,k] (the dense product's order:
    // A[i,k]·Φ[j,k], k ascending).
    let mut b = [[0.0f64; N]; N];
    for i in active.iter() {
        let ai = &a[i];
        for j in active.iter() {
            let mut acc = 0.0;
            for n in 0..row_len[j] {
                acc += ai[row_col[j][n] as usize] * row_val[j][n];
            }
            b[i][j] = acc;
        }
        b[i][i] += q[i];
    }
    // Symmetrize: (B[i,j] + B[j,i])/2 is the same double in either order of the sum, so the
    // upper triangle is mirrored.
    let mut out = StateMat::zeros();
    for i in active.iter() {
        for j in active.iter().filter(|&j| j >= i) {
            let v = (b[i][j] + b[j][i]) * 0.5;
            out[(i, j)] = v;
            out[(j, i)] = v;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::{idx, Ekf, ErrorModel, ProcessNoise};
    use super::*;
    use crate::nav::riss::RissState;

    /// xorshift64*: a fixed stream of uniform numbers in [-1, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let u = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11;
            u as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// The dense time update as `Ekf::predict` computed it before.
    fn dense(phi: &StateMat, p: &StateMat, q: &StateVec, frozen: &[bool; N]) -> StateMat {
        let mut m = phi * p * phi.transpose();
        for i in 0..N {
            m[(i, i)] += q[i];
        }
        let mut m = (m + m.transpose()) * 0.5;
        for i in (0..N).filter(|&i| frozen[i]) {
            for j in 0..N {
                m[(i, j)] = 0.0;
                m[(j, i)] = 0.0;
            }
        }
        m
    }

    fn random_state(rng: &mut Rng) -> RissState {
        let v = 15.0 + 10.0 * rng.next();
        let (az, pitch) = (3.0 * rng.next(), 0.05 * rng.next());
        RissState {
            lat_rad: 0.7 + 0.5 * rng.next(),
            lon_rad: 2.0 * rng.next(),
            height_m: 100.0 + 50.0 * rng.next(),
            v_e: v * az.sin() * pitch.cos(),
            v_n: v * az.cos() * pitch.cos(),
            v_u: v * pitch.sin(),
            azimuth_rad: az.rem_euclid(std::f64::consts::TAU),
            pitch_rad: pitch,
            roll_rad: 0.0,
            v_od: v,
            a_od: rng.next(),
            azimuth_rate_rps: 0.2 * rng.next(),
            yaw_rate_corr_rps: 0.2 * rng.next(),
        }
    }

    /// A random covariance L Lᵀ of widely different scales, zero in the frozen rows, like
    /// the filter's.
    fn random_p(rng: &mut Rng, frozen: &[bool; N]) -> StateMat {
        let scale = [
            1e-7, 1e-7, 3.0, 0.2, 0.2, 0.2, 0.02, 0.1, 1e-4, 1e-2, 1e-2, 0.03,
        ];
        let l = StateMat::from_fn(|i, j| {
            if j <= i && !frozen[i] && !frozen[j] {
                scale[i] * rng.next()
            } else {
                0.0
            }
        });
        l * l.transpose()
    }

    #[test]
    fn structured_update_equals_dense_products_exactly() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let noise = ProcessNoise {
            mag_gm_sigma_rad: 0.03,
            ..ProcessNoise::default()
        };
        for model in [ErrorModel::Extended, ErrorModel::Thesis9] {
            for case in 0..400 {
                let mut ekf = Ekf::new(model, noise, &[1.0; N]);
                if case % 2 == 0 {
                    ekf.freeze(idx::MAG);
                }
                let s = random_state(&mut rng);
                let dt = 0.01 * (1.0 + rng.next().abs());
                let phi = ekf.transition(&s, dt);
                let q = ekf.process_noise(&s, dt);
                let mut p = random_p(&mut rng, &ekf.frozen);
                if case % 5 == 0 {
                    // A frozen state widened by a re-anchor, not yet symmetrized away.
                    let i = model.frozen()[0];
                    p[(i, i)] = 0.04;
                }
                let x = StateVec::from_fn(|_, _| rng.next());
                assert_eq!(propagate_state(&phi, &x), phi * x, "{model:?} case {case}");
                assert_eq!(
                    propagate_covariance(&phi, &p, &q, &ekf.frozen),
                    dense(&phi, &p, &q, &ekf.frozen),
                    "{model:?} case {case}"
                );
            }
        }
    }

    #[test]
    fn predict_uses_the_structured_update() {
        let mut rng = Rng(7);
        let mut ekf = Ekf::new(ErrorModel::Extended, ProcessNoise::default(), &[1e-2; N]);
        ekf.freeze(idx::MAG);
        let s = random_state(&mut rng);
        let (phi, q) = (ekf.transition(&s, 0.01), ekf.process_noise(&s, 0.01));
        let expected = dense(&phi, &ekf.p, &q, &ekf.frozen);
        ekf.predict(&s, 0.01);
        assert_eq!(ekf.p, expected);
        assert!(ekf.p.row(idx::VE).iter().all(|v| *v == 0.0));
    }
}
