//! Data generators for validating FOS: the thesis's system Eq. 5.23 (spec §6.4) and random
//! stable NARX models drawn from a candidate set. Deterministic for a given seed.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

use super::{CandidateSpec, FosModel, Term};

/// A simulated input/output record.
#[derive(Debug, Clone, PartialEq)]
pub struct NarxData {
    pub x: Vec<f64>,
    /// The output used for identification (with equation noise if any).
    pub y: Vec<f64>,
    /// The noise-free output for the same input (Y_ref of the thesis).
    pub y_ref: Vec<f64>,
    /// Variance of the equation noise N(n).
    pub noise_var: f64,
    pub model: FosModel,
}

/// The true system of Eq. 5.23:
/// y(n) = 0.5 + 0.18 x(n−1) − 0.09 y(n−3) + 0.023 x(n−2)x(n−1) + 0.01 y(n−1)y(n−2)
///        + 0.015 x(n−2)y(n−1) + N(n).
pub fn eq_5_23_model() -> FosModel {
    let terms = [
        "1",
        "x(n-1)",
        "y(n-3)",
        "x(n-1)*x(n-2)",
        "y(n-1)*y(n-2)",
        "x(n-2)*y(n-1)",
    ];
    FosModel::new(
        terms
            .iter()
            .map(|s| s.parse::<Term>().expect("static term"))
            .collect(),
        vec![0.5, 0.18, -0.09, 0.023, 0.01, 0.015],
        1,
    )
}

/// Eq. 5.23 driven by x ~ N(0,1) (spec §6.4 \[D\]); `noise_pp` is the noise power in percent of
/// var(Y_ref) (the thesis's PP; 100 gives an ideal MSE % of about 50).
pub fn eq_5_23(n_samples: usize, noise_pp: f64, seed: u64) -> NarxData {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let std_normal = Normal::new(0.0, 1.0).expect("unit normal");
    let x: Vec<f64> = (0..n_samples)
        .map(|_| std_normal.sample(&mut rng))
        .collect();
    simulate_with_noise(eq_5_23_model(), x, noise_pp, &mut rng)
}

fn simulate_with_noise(
    model: FosModel,
    x: Vec<f64>,
    noise_pp: f64,
    rng: &mut ChaCha8Rng,
) -> NarxData {
    let y_ref = model.simulate(&[&x], &[], None);
    let mean = y_ref.iter().sum::<f64>() / y_ref.len().max(1) as f64;
    let var_ref =
        y_ref.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (y_ref.len().max(2) - 1) as f64;
    let noise_var = noise_pp / 100.0 * var_ref;
    let y = if noise_var > 0.0 {
        let nd = Normal::new(0.0, noise_var.sqrt()).expect("positive variance");
        let e: Vec<f64> = (0..x.len()).map(|_| nd.sample(rng)).collect();
        model.simulate(&[&x], &[], Some(&e))
    } else {
        y_ref.clone()
    };
    NarxData {
        x,
        y,
        y_ref,
        noise_var,
        model,
    }
}

/// A random model with `n_terms` distinct terms from `spec`'s candidates (the constant always
/// among them), driven by x ~ U(−1,1). Coefficients are drawn with random sign and magnitude
/// 0.1..0.6 for input-only terms and 0.05..0.3 divided by the number of output factors
/// otherwise; draws whose free run is not bounded are rejected.
pub fn random_narx(
    spec: &CandidateSpec,
    n_terms: usize,
    n_samples: usize,
    noise_pp: f64,
    seed: u64,
) -> NarxData {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let all = spec.terms();
    let x_dist = Uniform::new(-1.0, 1.0);
    loop {
        let mut pool: Vec<&Term> = all.iter().filter(|t| !t.is_constant()).collect();
        pool.shuffle(&mut rng);
        let mut terms = vec![Term::constant()];
        terms.extend(pool.into_iter().take(n_terms.saturating_sub(1)).cloned());
        let coefs: Vec<f64> = terms
            .iter()
            .map(|t| {
                let n_out = t
                    .factors()
                    .iter()
                    .filter(|f| matches!(f, super::Factor::Output { .. }))
                    .count();
                let mag = if n_out == 0 {
                    rng.gen_range(0.1..0.6)
                } else {
                    rng.gen_range(0.05..0.3) / n_out as f64
                };
                if rng.gen_bool(0.5) {
                    mag
                } else {
                    -mag
                }
            })
            .collect();
        let model = FosModel::new(terms, coefs, 1);
        let x: Vec<f64> = (0..n_samples).map(|_| x_dist.sample(&mut rng)).collect();
        let data = simulate_with_noise(model, x, noise_pp, &mut rng);
        if data.y.iter().all(|v| v.is_finite() && v.abs() < 10.0) {
            return data;
        }
    }
}
