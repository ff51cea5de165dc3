//! FOS against independent expectations: direct least squares on the selected terms (nalgebra
//! SVD), the MSE reductions of explicit refits, and the thesis's simulation (spec §6.4).

use nalgebra::{DMatrix, DVector};

use super::narx_sim::{eq_5_23, random_narx};
use super::*;

/// Least squares of `output` on `terms` over the record n = first..end; returns (coefs, MSE).
fn direct_ls(
    terms: &[Term],
    inputs: &[&[f64]],
    output: &[f64],
    first: usize,
    end: usize,
) -> (Vec<f64>, f64) {
    let nr = end - first;
    let a = DMatrix::from_fn(nr, terms.len(), |i, j| {
        terms[j].value(inputs, output, first + i)
    });
    let b = DVector::from_fn(nr, |i, _| output[first + i]);
    let sol = a
        .clone()
        .svd(true, true)
        .solve(&b, 1e-14)
        .expect("svd solve");
    let r = &b - &a * &sol;
    (sol.iter().copied().collect(), r.dot(&r) / nr as f64)
}

fn term(s: &str) -> Term {
    s.parse().unwrap()
}

#[test]
fn coefficients_and_mse_equal_direct_least_squares_on_the_selected_terms() {
    let spec = CandidateSpec::narx(3, 3, 2);
    let data = random_narx(&spec, 7, 800, 20.0, 11);
    let cands = spec.terms();
    let opts = FosOptions {
        max_terms: 9,
        noise_factor: None,
        ..FosOptions::default()
    };
    let fit = fos_search(&cands, &[&data.x], &data.y, 0..800, &opts).unwrap();
    assert_eq!(fit.model.terms.len(), 9);
    let (a, mse) = direct_ls(&fit.model.terms, &[&data.x], &data.y, 3, 800);
    for (got, want) in fit.model.coefs.iter().zip(&a) {
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
    }
    assert!(
        (fit.mse() - mse).abs() < 1e-12 * fit.mean_y2,
        "{} vs {mse}",
        fit.mse()
    );
}

#[test]
fn each_q_is_the_mse_reduction_of_an_explicit_refit_and_the_largest_available() {
    let spec = CandidateSpec::narx(2, 2, 2);
    let data = random_narx(&spec, 5, 500, 30.0, 5);
    let cands = spec.terms();
    let opts = FosOptions {
        max_terms: 5,
        noise_factor: None,
        ..FosOptions::default()
    };
    let fit = fos_search(&cands, &[&data.x], &data.y, 0..500, &opts).unwrap();
    let y2 = data.y[2..].iter().map(|v| v * v).sum::<f64>() / 498.0;
    let mut prev_mse = y2;
    for (m, step) in fit.steps.iter().enumerate() {
        let chosen = &fit.model.terms[..=m];
        let (_, mse) = direct_ls(chosen, &[&data.x], &data.y, 2, 500);
        assert!(
            (prev_mse - mse - step.q).abs() < 1e-10,
            "step {m}: Q {} vs {}",
            step.q,
            prev_mse - mse
        );
        // No other candidate would have reduced the MSE more (after the forced constant).
        if m > 0 {
            for c in &cands {
                if chosen.contains(c) {
                    continue;
                }
                let mut trial = chosen[..m].to_vec();
                trial.push(c.clone());
                let (_, alt) = direct_ls(&trial, &[&data.x], &data.y, 2, 500);
                assert!(
                    alt >= mse - 1e-12,
                    "{} beats the chosen {}",
                    c.display(1),
                    chosen[m].display(1)
                );
            }
        }
        prev_mse = mse;
    }
}

#[test]
fn collinear_candidates_are_skipped_not_divided_by() {
    // x2 = 2·x1 exactly: x2(n-1) is collinear with x1(n-1) once that is selected.
    let x1: Vec<f64> = (0..300)
        .map(|n| ((n * 37 % 101) as f64 / 50.0) - 1.0)
        .collect();
    let x2: Vec<f64> = x1.iter().map(|v| 2.0 * v).collect();
    let y: Vec<f64> = (0..300)
        .map(|n| if n == 0 { 0.0 } else { 1.0 + 3.0 * x1[n - 1] })
        .collect();
    let cands = vec![
        Term::constant(),
        term("x1(n-1)"),
        term("x2(n-1)"),
        term("x1(n-1)"),
    ];
    let opts = FosOptions {
        max_terms: 4,
        mse_ratio_threshold: None,
        noise_factor: None,
        ..FosOptions::default()
    };
    let fit = fos_search(&cands, &[&x1, &x2], &y, 0..300, &opts).unwrap();
    assert_eq!(fit.stop, StopReason::NoCandidates);
    assert_eq!(fit.model.terms.len(), 2);
    let pred = fit.model.predict_at(&[&x1, &x2], &y, 100);
    assert!((pred - y[100]).abs() < 1e-9);
    assert!(fit.model.coefs.iter().all(|c| c.is_finite()));
}

#[test]
fn stopping_rules() {
    let spec = CandidateSpec::narx(3, 4, 2);
    let data = eq_5_23(1000, 0.0, 1);
    let cands = spec.terms();
    // Rule 1.
    let opts = FosOptions {
        max_terms: 3,
        ..FosOptions::default()
    };
    let f = fos_search(&cands, &[&data.x], &data.y, 0..1000, &opts).unwrap();
    assert_eq!((f.stop, f.model.terms.len()), (StopReason::MaxTerms, 3));
    // Rule 2: noise-free data are explained exactly by the six true terms.
    let opts = FosOptions {
        max_terms: 20,
        mse_ratio_threshold: Some(1e-12),
        noise_factor: None,
        ..FosOptions::default()
    };
    let f = fos_search(&cands, &[&data.x], &data.y, 0..1000, &opts).unwrap();
    assert_eq!((f.stop, f.model.terms.len()), (StopReason::MseThreshold, 6));
    // Rule 3: an output that is white noise independent of x. Each of the 35 non-constant
    // candidates then has Q·N/MSE ~ χ²(1), which exceeds 4 with probability 4.6 %, so about
    // 1.6 spurious terms are expected before the rule stops the search; each accepted term
    // passed the rule.
    let noise = eq_5_23(1000, 0.0, 2).x;
    let y: Vec<f64> = noise.iter().map(|v| 3.0 + v).collect();
    let f = fos_search(&cands, &[&data.x], &y, 0..1000, &FosOptions::default()).unwrap();
    assert_eq!(f.stop, StopReason::NoiseLevel);
    assert!(f.model.terms.len() <= 5, "{:?}", f.model.term_strings());
    for w in f.steps.windows(2) {
        assert!(w[1].q >= 4.0 / f.n_record as f64 * w[0].mse);
    }
    // With the rule off the same search runs on to max_terms.
    let opts = FosOptions {
        noise_factor: None,
        ..FosOptions::default()
    };
    let g = fos_search(&cands, &[&data.x], &y, 0..1000, &opts).unwrap();
    assert_eq!((g.stop, g.model.terms.len()), (StopReason::MaxTerms, 10));
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let cands = CandidateSpec::narx(2, 2, 2).terms();
    let x = vec![0.0; 10];
    let mut y = vec![1.0; 10];
    let opts = FosOptions::default();
    assert_eq!(
        fos_search(&cands, &[&x], &y[..9], 0..9, &opts),
        Err(FosError::LengthMismatch)
    );
    assert!(matches!(
        fos_search(&cands, &[&x], &y, 0..11, &opts),
        Err(FosError::BadRange { .. })
    ));
    assert!(matches!(
        fos_search(&cands, &[&x], &y, 0..2, &opts),
        Err(FosError::TooFewSamples { .. })
    ));
    assert_eq!(
        fos_search(&cands, &[], &y, 0..10, &opts),
        Err(FosError::NoSuchInput(1))
    );
    y[4] = f64::NAN;
    assert_eq!(
        fos_search(&cands, &[&x], &y, 0..10, &opts),
        Err(FosError::NonFinite)
    );
}

/// The delay models of the thesis (model 2 is not recoverable from the text).
fn thesis_delay_models() -> Vec<CandidateSpec> {
    [(3, 4), (4, 5), (5, 6), (6, 7), (7, 9), (8, 10)]
        .iter()
        .map(|&(l, k)| CandidateSpec::narx(l, k, 2))
        .collect()
}

#[test]
fn eq_5_23_noise_free_recovers_all_six_terms() {
    let data = eq_5_23(3000, 0.0, 523);
    let opts = FosOptions {
        max_terms: 12,
        ..FosOptions::default()
    };
    let (best, trials) = select_delay_model(
        &thesis_delay_models(),
        &[&data.x],
        &data.y,
        0..1000,
        1000..2000,
        &opts,
    )
    .unwrap();
    assert_eq!(trials.len(), 6);
    let model = &trials[best].fit.model;
    let truth = &data.model;
    assert_eq!(model.terms.len(), 6, "{:?}", model.term_strings());
    for (t, a) in truth.terms.iter().zip(&truth.coefs) {
        let i = model
            .terms
            .iter()
            .position(|m| m == t)
            .unwrap_or_else(|| panic!("{} not found", t.display(1)));
        assert!(
            (model.coefs[i] - a).abs() < 1e-3,
            "{}: {} vs {a}",
            t.display(1),
            model.coefs[i]
        );
    }
    let lag = trials[best].spec.max_lag();
    let test_mse = model.one_step_mse(&[&data.x], &data.y, 2000..3000, lag);
    // The thesis's noise-free test MSE is 1.255e-7 (0.000382 %); exact arithmetic gives ~0.
    assert!(
        mse_percent(test_mse, &data.y[2000..]) < 3.82e-4,
        "test MSE {test_mse}"
    );
}

#[test]
fn eq_5_23_with_100_percent_noise_reaches_the_ideal_mse_percent() {
    let data = eq_5_23(3000, 100.0, 523);
    let opts = FosOptions {
        max_terms: 12,
        ..FosOptions::default()
    };
    let (best, trials) = select_delay_model(
        &thesis_delay_models(),
        &[&data.x],
        &data.y,
        0..1000,
        1000..2000,
        &opts,
    )
    .unwrap();
    let model = &trials[best].fit.model;
    let lag = trials[best].spec.max_lag();
    let test_mse = model.one_step_mse(&[&data.x], &data.y, 2000..3000, lag);
    let pct = mse_percent(test_mse, &data.y[2000..]);
    // Ideal: the true model's one-step error, i.e. the noise realized on the test third (its
    // sample variance differs from the nominal one by a few % for 1000 samples), about half
    // the output variance at PP = 100 (thesis: 50 % ideal, 50.498 % achieved).
    let ideal = mse_percent(
        data.model
            .one_step_mse(&[&data.x], &data.y, 2000..3000, lag),
        &data.y[2000..],
    );
    assert!((45.0..55.0).contains(&ideal), "ideal {ideal}");
    assert!(
        pct >= ideal - 0.5 && pct < ideal + 1.5,
        "test MSE% {pct} vs ideal {ideal} ({:?})",
        model.term_strings()
    );
    // The dominant true terms survive the noise.
    for t in ["1", "x(n-1)", "x(n-1)*x(n-2)", "y(n-3)"] {
        assert!(
            model.terms.contains(&term(t)),
            "{t} missing: {:?}",
            model.term_strings()
        );
    }
}

#[test]
fn naive_refit_selection_picks_the_same_terms() {
    let spec = CandidateSpec::narx(3, 4, 2);
    let data = eq_5_23(1000, 100.0, 9);
    let cands = spec.terms();
    let opts = FosOptions {
        max_terms: 8,
        mse_ratio_threshold: None,
        noise_factor: None,
        ..FosOptions::default()
    };
    let fit = fos_search(&cands, &[&data.x], &data.y, 0..1000, &opts).unwrap();
    let fos: Vec<usize> = fit.steps.iter().map(|s| s.candidate).collect();
    let naive =
        super::naive::naive_forward_selection(&cands, &[&data.x], &data.y, 0..1000, 8, true);
    assert_eq!(fos, naive);
}
