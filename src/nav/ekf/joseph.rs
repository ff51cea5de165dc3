//! The measurement update's covariance, P ← sym((I − KH) P (I − KH)ᵀ + K R Kᵀ) with the
//! frozen rows and columns set to zero, computed on whole rows and to the same doubles as the
//! dense products it replaces.
//!
//! With the three dense 12×12 products `Ekf::update` took 356 M instructions for the 18,658
//! GNSS updates of the 31-min simulated drive (≈ 19 k each). Here, as in
//! [`propagate`](super::propagate), every entry is the same sum in the same order (k ascending,
//! no fused multiply-adds) less its terms that are exact zeros, those of the zero entries of
//! I − KH (the frozen states' columns, whose H entries are zero), so the result equals the
//! dense one up to the sign of zeros. Only the active block is formed: the symmetrization that
//! follows zeroes the rest. Each product runs as row updates `acc += v · row` over 12 lanes,
//! which the compiler vectorizes: the whole update is 302 M on that drive. A structured loop
//! over single entries was tried first and was slower than the dense products (417 M).

use nalgebra::SMatrix;

use super::propagate::{axpy, is_symmetric, transpose};
use super::{StateMat, N};

/// sym((I − KH) P (I − KH)ᵀ + K R Kᵀ), frozen rows and columns zero: what `Ekf::update`
/// computed with dense products and the symmetrization that followed them. Inlined into
/// `Ekf::update`'s AVX2 and baseline copies (`nav::wide`).
#[inline(always)]
pub(super) fn joseph<const M: usize>(
    i_kh: &StateMat,
    p: &StateMat,
    k: &SMatrix<f64, N, M>,
    r: &SMatrix<f64, M, M>,
    frozen: &[bool; N],
) -> StateMat {
    // Column-major storage: `i_kh_c[c][i]` is (I − KH)[i, c]; `p_rows[c]` is row c of P,
    // its column c (P is symmetric, `propagate::is_symmetric`).
    debug_assert!(is_symmetric(p), "P is not symmetric");
    let i_kh_c = &i_kh.data.0;
    let p_rows = &p.data.0;
    // A = (I − KH) P on the active rows: row i is Σ_c (I − KH)[i, c]·P[c, ·], c ascending.
    let mut a = [[0.0; N]; N];
    for i in (0..N).filter(|&i| !frozen[i]) {
        for c in 0..N {
            let v = i_kh_c[c][i];
            if v != 0.0 {
                axpy(&mut a[i], v, &p_rows[c]);
            }
        }
    }
    // B = A (I − KH)ᵀ on the active columns: column j is Σ_c A[·, c]·(I − KH)[j, c].
    let a_cols = transpose(&a);
    let mut b_cols = [[0.0; N]; N];
    for j in (0..N).filter(|&j| !frozen[j]) {
        for c in 0..N {
            let v = i_kh_c[c][j];
            if v != 0.0 {
                axpy(&mut b_cols[j], v, &a_cols[c]);
            }
        }
    }
    // K R Kᵀ as the dense product forms it: (K R) first, then Σ_l (KR)[i, l]·K[j, l].
    let kr = k * r;
    let krk = |i: usize, j: usize| {
        let mut acc = 0.0;
        for l in 0..M {
            acc += kr[(i, l)] * k[(j, l)];
        }
        acc
    };
    // P = B + K R Kᵀ, then sym(P)[i, j] = (P[i, j] + P[j, i])/2 (the same double in either
    // order; on the diagonal P[i, i] itself).
    let mut out = StateMat::zeros();
    for j in (0..N).filter(|&j| !frozen[j]) {
        for i in (0..N).filter(|&i| !frozen[i] && i <= j) {
            let v = if i == j {
                b_cols[j][j] + krk(j, j)
            } else {
                ((b_cols[j][i] + krk(i, j)) + (b_cols[i][j] + krk(j, i))) * 0.5
            };
            out[(i, j)] = v;
            out[(j, i)] = v;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::propagate::{self, tests::Rng};
    use super::super::{idx, Ekf, ErrorModel, ProcessNoise, UpdateOutcome};
    use super::*;
    use nalgebra::SVector;

    /// The update as `Ekf::update` computed it before, from the same P, H and R.
    fn dense<const M: usize>(
        p: &StateMat,
        h: &SMatrix<f64, M, N>,
        r: &SMatrix<f64, M, M>,
        frozen: &[bool; N],
    ) -> (StateMat, StateMat, SMatrix<f64, N, M>) {
        let pht = p * h.transpose();
        let s = h * pht + r;
        let s_inv = s.cholesky().expect("S is positive definite").inverse();
        let k = pht * s_inv;
        let i_kh = StateMat::identity() - k * h;
        let mut m = i_kh * p * i_kh.transpose() + k * r * k.transpose();
        m = (m + m.transpose()) * 0.5;
        for i in (0..N).filter(|&i| frozen[i]) {
            for j in 0..N {
                m[(i, j)] = 0.0;
                m[(j, i)] = 0.0;
            }
        }
        (m, i_kh, k)
    }

    /// `propagate`'s random covariance made positive definite on the active states (S must
    /// have a Cholesky factor).
    fn random_p(rng: &mut Rng, frozen: &[bool; N]) -> StateMat {
        propagate::tests::random_p(rng, frozen)
            + StateMat::from_fn(|i, j| if i == j && !frozen[i] { 1e-9 } else { 0.0 })
    }

    fn check<const M: usize>(rng: &mut Rng, rows: [usize; M], frozen: &[bool; N]) {
        let p = random_p(rng, frozen);
        // GNSS-like rows: a unit entry on the measured state plus small couplings (lever arm,
        // velocity on the heading), some on frozen states as the navigator's H has them.
        let h = SMatrix::<f64, M, N>::from_fn(|m, c| {
            if c == rows[m] {
                1.0
            } else if rng.next() > 0.6 {
                0.1 * rng.next()
            } else {
                0.0
            }
        });
        let r =
            SMatrix::<f64, M, M>::from_fn(|i, j| if i == j { 0.5 + rng.next().abs() } else { 0.0 });
        let (expected, i_kh, k) = dense(&p, &h, &r, frozen);
        let got = joseph(&i_kh, &p, &k, &r, frozen);
        assert_eq!(got, expected, "rows {rows:?}");
        // Through `Ekf::update`, whose copy for AVX2 runs where the CPU has it: bit for bit
        // (zero signs included) the kernel as built for the baseline target.
        let mut ekf = Ekf::new(ErrorModel::Extended, ProcessNoise::default(), &[1.0; N]);
        ekf.p = p;
        ekf.frozen = *frozen;
        let outcome = ekf.update(&SVector::<f64, M>::zeros(), &h, &r, 0.0);
        assert!(
            matches!(outcome, UpdateOutcome::Accepted { .. }),
            "{outcome:?}"
        );
        assert!(
            ekf.p
                .iter()
                .zip(got.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "rows {rows:?}"
        );
    }

    #[test]
    fn row_form_equals_dense_products_exactly() {
        let mut rng = Rng(0x2545_f491_4f6c_dd1d);
        for model in [ErrorModel::Extended, ErrorModel::Thesis9] {
            for case in 0..200 {
                let mut frozen = [false; N];
                for &i in model.frozen() {
                    frozen[i] = true;
                }
                frozen[idx::MAG] = case % 2 == 0;
                check(&mut rng, [idx::AZ], &frozen);
                check(&mut rng, [idx::LAT, idx::LON, idx::H], &frozen);
                check(
                    &mut rng,
                    [idx::LAT, idx::LON, idx::H, idx::VE, idx::VN],
                    &frozen,
                );
            }
        }
    }
}
