//! The EKF time update P ← Φ P Φᵀ + Q exploiting the structure of Φ and P, with the same
//! result as the dense 12×12 products it replaces.
//!
//! Φ = I + FΔt has about 30 nonzero entries of 144 (spec §3.3: the position, azimuth and
//! Gauss–Markov rows), and the frozen states' rows and columns of P are exact zeros (three δv
//! states in the extended model, δs and δs_g in the thesis model, the magnetic state when
//! there is no magnetometer). The dense products were ≈ 11 k instructions per 100 Hz epoch,
//! most of a replay's filter time; loops over single entries of the structure brought that to
//! ≈ 6.8 k (the loop overhead of sums of one to four terms). Now each product runs as row
//! updates `acc += v · row` over all 12 lanes, one per entry of Φ's pattern, which the compiler
//! vectorizes (≈ 4 k, and the FOS replay runs five filters).
//!
//! **Why the result is the same double for double.** nalgebra computes each entry of a
//! product as the sum over k = 0, 1, …, N−1 of a[i,k]·b[k,j], accumulated left to right,
//! without fused multiply-adds. Here each entry is the same sum in the same order, leaving
//! out only terms that are exact zeros: those of the entries of Φ outside the model's pattern.
//! Adding ±0 to a sum changes nothing but possibly the sign of an exactly zero result, so
//! every entry is bit-identical up to the sign of zeros, and the unit tests below compare with
//! the dense expression exactly. Only the active block of the result is computed, because the
//! symmetrization that follows sets the frozen rows and columns to zero anyway; and a frozen
//! state whose row of P is not zero (a re-anchor widens δv before the next symmetrization) is
//! kept in the sums, as the dense product would keep it.

use super::discrete::{f_entries, Geo};
use super::{ErrorModel, ProcessNoise, StateMat, StateVec, N};
use crate::nav::riss::RissState;

/// The entries of Φ = I + FΔt that can be nonzero in a model: the diagonal and F's entries
/// (`discrete::f_entries` sets the same positions at every state), per row with the columns
/// ascending. An entry of the pattern whose value happens to be zero (a zero speed) adds an
/// exact ±0 term, which changes no sum but the sign of a zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Pattern {
    len: [u8; N],
    col: [[u8; N]; N],
}

impl Pattern {
    pub fn of(model: ErrorModel) -> Pattern {
        let mut nonzero = [[false; N]; N];
        for (i, row) in nonzero.iter_mut().enumerate() {
            row[i] = true;
        }
        // Any state and noise: only the positions `f_entries` writes are recorded.
        let geo = Geo {
            sl: 0.0,
            cl: 1.0,
            rm_h: 1.0,
            rn_h: 1.0,
        };
        let noise = ProcessNoise::default();
        f_entries(&RissState::default(), model, &noise, &geo, |i, j, _| {
            nonzero[i][j] = true
        });
        let mut p = Pattern {
            len: [0; N],
            col: [[0; N]; N],
        };
        for (i, row) in nonzero.iter().enumerate() {
            for (k, _) in row.iter().enumerate().filter(|(_, nz)| **nz) {
                p.col[i][p.len[i] as usize] = k as u8;
                p.len[i] += 1;
            }
        }
        p
    }

    /// The columns of row `i` that can be nonzero, ascending.
    fn row(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        self.col[i][..self.len[i] as usize]
            .iter()
            .map(|&k| k as usize)
    }
}

/// x ← Φ x: each entry the dense product's sum over its row's pattern, columns ascending (the
/// terms left out are 0·x_k, exact zeros for a finite x). Most epochs follow a feedback that
/// reset x to zero, and Φ·0 is 0.
pub(super) fn propagate_state(phi: &StateMat, pattern: &Pattern, x: &StateVec) -> StateVec {
    if x.iter().all(|v| *v == 0.0) {
        return *x;
    }
    StateVec::from_fn(|i, _| {
        let mut acc = 0.0;
        for k in pattern.row(i) {
            acc += phi[(i, k)] * x[k];
        }
        acc
    })
}

/// A row of N doubles: the products below work on whole rows, which the compiler turns into
/// vector instructions (each lane is still its own sum, in the same order).
type Row = [f64; N];

/// `acc += v · r`, lane by lane.
#[inline(always)]
pub(super) fn axpy(acc: &mut Row, v: f64, r: &Row) {
    for (a, x) in acc.iter_mut().zip(r) {
        *a += v * x;
    }
}

/// Whether P is exactly symmetric (NaNs compare equal to NaNs), which the products below
/// rely on to read its rows as its columns: every writer of P keeps it so. The two
/// covariance updates symmetrize their result entry by entry ((a + b)/2 is the same double
/// as (b + a)/2), the initial P is diagonal, and the other edits (`Ekf::add_variance`,
/// `Ekf::reset_state_variance`, the radar's correlated update) change the diagonal or a row
/// and its column together.
pub(super) fn is_symmetric(p: &StateMat) -> bool {
    (0..N).all(|i| {
        (0..i).all(|j| {
            let (a, b) = (p[(i, j)], p[(j, i)]);
            a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
        })
    })
}

/// The transpose of an N×N array (nalgebra's storage is column-major: `m.data.0[j][i]` is
/// M[i, j], so this turns columns into rows and back).
#[inline(always)]
pub(super) fn transpose(m: &[Row; N]) -> [Row; N] {
    let mut t = [[0.0; N]; N];
    for (j, col) in m.iter().enumerate() {
        for (row, v) in t.iter_mut().zip(col) {
            row[j] = *v;
        }
    }
    t
}

crate::nav::wide::dispatch! {
    /// P ← sym(Φ P Φᵀ + diag(q)) with the frozen rows and columns set to zero, where
    /// sym(M) = (M + Mᵀ)/2, in place: what `Ekf::predict` computed with dense products and a
    /// symmetrization (the kernel: [`propagate_covariance_rows`]).
    pub(super) fn propagate_covariance(
        phi: &StateMat,
        pattern: &Pattern,
        p: &mut StateMat,
        q: &StateVec,
        frozen: &[bool; N],
    ) => propagate_covariance_rows
}

/// Φ M on the active rows, given M by its rows: row i is Σ_k Φ[i, k]·M[k, ·] over row i's
/// pattern, k ascending (a frozen i gives a zero row). Both products of the time update are
/// this: A = Φ P from P's rows, and B = A Φᵀ by columns, column j being Σ_k Φ[j, k]·A[·, k].
/// Each accumulator is built in registers and written once.
#[inline(always)]
fn phi_times_rows(
    phi: &StateMat,
    pattern: &Pattern,
    frozen: &[bool; N],
    m_rows: &[Row; N],
) -> [Row; N] {
    std::array::from_fn(|i| {
        let mut acc = [0.0; N];
        if !frozen[i] {
            for k in pattern.row(i) {
                axpy(&mut acc, phi[(i, k)], &m_rows[k]);
            }
        }
        acc
    })
}

#[inline(always)]
fn propagate_covariance_rows(
    phi: &StateMat,
    pattern: &Pattern,
    p: &mut StateMat,
    q: &StateVec,
    frozen: &[bool; N],
) {
    // Rows of P (P[k, ·] is `p_rows[k]`): its columns, P being symmetric.
    debug_assert!(is_symmetric(p), "P is not symmetric");
    let p_rows = &p.data.0;
    // A = Φ P on the active rows: row i is Σ_k Φ[i, k]·P[k, ·] over the pattern, k ascending,
    // so each entry is the dense product's sum less its exact-zero terms. A frozen state's
    // row of P is kept in the sums, as the dense product keeps it (a re-anchor may have
    // widened it before the next symmetrization).
    let a = phi_times_rows(phi, pattern, frozen, p_rows);
    // B = A Φᵀ on the active columns: column j is Σ_k A[·, k]·Φ[j, k] over row j's pattern,
    // k ascending (the dense product's order; a·b is b·a exactly).
    let a_cols = transpose(&a);
    let b_cols = phi_times_rows(phi, pattern, frozen, &a_cols);
    // sym(B + diag q) on the active block, zero elsewhere. (B[i, j] + B[j, i])/2 is the same
    // double in either order of the sum; on the diagonal it is B[i, i] + q[i] exactly. Whole
    // columns at a time against Bᵀ, the frozen rows cleared by a bit mask (an exact +0, as
    // the per-entry branch wrote): a tenth of the instructions of the loop over entries.
    let b_t = transpose(&b_cols);
    let row_mask: [u64; N] = std::array::from_fn(|i| if frozen[i] { 0 } else { u64::MAX });
    for (j, col) in p.data.0.iter_mut().enumerate() {
        if frozen[j] {
            *col = [0.0; N];
            continue;
        }
        for (((out, b), bt), m) in col.iter_mut().zip(&b_cols[j]).zip(&b_t[j]).zip(&row_mask) {
            *out = f64::from_bits(((b + bt) * 0.5).to_bits() & m);
        }
        col[j] = b_cols[j][j] + q[j];
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::super::{idx, Ekf, ErrorModel, ProcessNoise};
    use super::*;
    use crate::nav::riss::RissState;

    /// xorshift64*: a fixed stream of uniform numbers in [-1, 1).
    pub(in crate::nav::ekf) struct Rng(pub(in crate::nav::ekf) u64);
    impl Rng {
        pub(in crate::nav::ekf) fn next(&mut self) -> f64 {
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
    pub(in crate::nav::ekf) fn random_p(rng: &mut Rng, frozen: &[bool; N]) -> StateMat {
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
                let pattern = Pattern::of(model);
                assert_eq!(
                    propagate_state(&phi, &pattern, &x),
                    phi * x,
                    "{model:?} case {case}"
                );
                let mut got = p;
                propagate_covariance(&phi, &pattern, &mut got, &q, &ekf.frozen);
                assert_eq!(
                    got,
                    dense(&phi, &p, &q, &ekf.frozen),
                    "{model:?} case {case}"
                );
                // The kernel as built for the baseline target, bit for bit (zero signs
                // included) what the dispatched copy (AVX2 where the CPU has it) computed.
                let mut baseline = p;
                propagate_covariance_rows(&phi, &pattern, &mut baseline, &q, &ekf.frozen);
                assert!(
                    got.iter()
                        .zip(baseline.iter())
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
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
