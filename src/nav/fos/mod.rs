//! Fast Orthogonal Search (Korenberg; spec §6): identifies a sparse functional expansion
//! y(n) = Σ a_m p_m(n) from a generic candidate set by greedy orthogonal selection.
//!
//! [`candidates`] owns the candidate functions and their notation (`x(n-1)*y(n-2)`), [`search`]
//! the recurrences, the MSE-reduction criterion and the stopping rules, [`narx_sim`] the
//! thesis's validation system (Eq. 5.23), [`naive`] the refit-everything reference selection. This module owns the identified [`FosModel`] and how
//! it predicts, plus the delay-model selection on held-out samples used by the thesis (§6.4).
//! Pure: no I/O.

pub mod candidates;
pub mod naive;
pub mod narx_sim;
pub mod search;

use std::ops::Range;

use serde::{Deserialize, Serialize};

pub use candidates::{CandidateSpec, Factor, Term};
pub use search::{fos_search, FosFit, FosOptions, FosStep, StopReason};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FosError {
    #[error("input and output series have different lengths")]
    LengthMismatch,
    #[error("sample range {start}..{end} is outside the data (0..{len})")]
    BadRange {
        start: usize,
        end: usize,
        len: usize,
    },
    #[error("a candidate uses input x{0}, which was not given")]
    NoSuchInput(usize),
    #[error("the record has {have} samples but the largest delay needs at least {need}")]
    TooFewSamples { have: usize, need: usize },
    #[error("the data contain NaN or infinite values")]
    NonFinite,
    #[error("max_terms must be at least 1")]
    NoTerms,
    #[error("the constant is forced first but is not among the candidates")]
    NoConstant,
    #[error("cannot parse term {0:?} (expected e.g. x(n-1)*y(n-2), x(n-1)^2 or 1)")]
    BadTerm(String),
    #[error("no delay model could be fitted")]
    NoDelayModel,
}

/// An identified model ŷ(n) = Σ a_m p_m(n), terms in order of selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FosModel {
    pub terms: Vec<Term>,
    pub coefs: Vec<f64>,
    pub n_inputs: usize,
}

impl FosModel {
    pub fn new(terms: Vec<Term>, coefs: Vec<f64>, n_inputs: usize) -> Self {
        FosModel {
            terms,
            coefs,
            n_inputs,
        }
    }

    /// The largest delay of any term: the first sample the model can be evaluated at.
    pub fn max_lag(&self) -> usize {
        self.terms.iter().map(Term::max_lag).max().unwrap_or(0)
    }

    /// ŷ(n) from the given series (for a one-step prediction `output` holds measured values;
    /// for a free run, the caller's earlier predictions). `n ≥ max_lag()`.
    pub fn predict_at(&self, inputs: &[&[f64]], output: &[f64], n: usize) -> f64 {
        self.terms
            .iter()
            .zip(&self.coefs)
            .map(|(t, a)| a * t.value(inputs, output, n))
            .sum()
    }

    /// Mean squared one-step prediction error over n = range.start + lag .. range.end, where
    /// `lag` is the record offset the model was fitted with (so records line up across models).
    pub fn one_step_mse(
        &self,
        inputs: &[&[f64]],
        output: &[f64],
        range: Range<usize>,
        lag: usize,
    ) -> f64 {
        let first = range.start + lag.max(self.max_lag());
        if first >= range.end {
            return f64::NAN;
        }
        let sum: f64 = (first..range.end)
            .map(|n| {
                let e = output[n] - self.predict_at(inputs, output, n);
                e * e
            })
            .sum();
        sum / (range.end - first) as f64
    }

    /// Free-run simulation: y(n) = ŷ(n) + e(n) for n ≥ max_lag, with the first `max_lag`
    /// outputs taken from `y_init` (zero past its end) and `e` an optional equation error.
    pub fn simulate(&self, inputs: &[&[f64]], y_init: &[f64], e: Option<&[f64]>) -> Vec<f64> {
        let len = inputs.first().map_or(y_init.len(), |x| x.len());
        let lag = self.max_lag();
        let mut y = vec![0.0; len];
        for (n, v) in y.iter_mut().enumerate().take(lag) {
            *v = y_init.get(n).copied().unwrap_or(0.0);
        }
        for n in lag..len {
            y[n] = self.predict_at(inputs, &y, n) + e.map_or(0.0, |e| e[n]);
        }
        y
    }

    /// The terms as text, in order of selection.
    pub fn term_strings(&self) -> Vec<String> {
        self.terms
            .iter()
            .map(|t| t.display(self.n_inputs).to_string())
            .collect()
    }
}

/// MSE % as in the thesis: 100 · MSE / var(reference output) (spec §6.4 \[D\]).
pub fn mse_percent(mse: f64, output: &[f64]) -> f64 {
    let n = output.len() as f64;
    if output.len() < 2 {
        return f64::NAN;
    }
    let mean = output.iter().sum::<f64>() / n;
    let var = output.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    100.0 * mse / var
}

/// One delay model tried by [`select_delay_model`].
#[derive(Debug, Clone, PartialEq)]
pub struct DelayTrial {
    pub spec: CandidateSpec,
    pub fit: FosFit,
    /// One-step MSE on the selection range.
    pub select_mse: f64,
}

/// The thesis's protocol (§6.4): fit every delay model on `fit`, score each by its one-step
/// prediction MSE on `select`, and return all trials with the index of the best.
pub fn select_delay_model(
    specs: &[CandidateSpec],
    inputs: &[&[f64]],
    output: &[f64],
    fit: Range<usize>,
    select: Range<usize>,
    opts: &FosOptions,
) -> Result<(usize, Vec<DelayTrial>), FosError> {
    let mut trials = Vec::new();
    for spec in specs {
        let terms = spec.terms();
        let Ok(f) = fos_search(&terms, inputs, output, fit.clone(), opts) else {
            continue;
        };
        let select_mse = f
            .model
            .one_step_mse(inputs, output, select.clone(), spec.max_lag());
        trials.push(DelayTrial {
            spec: spec.clone(),
            fit: f,
            select_mse,
        });
    }
    let best = trials
        .iter()
        .enumerate()
        .filter(|(_, t)| t.select_mse.is_finite())
        .min_by(|a, b| a.1.select_mse.total_cmp(&b.1.select_mse))
        .map(|(i, _)| i)
        .ok_or(FosError::NoDelayModel)?;
    Ok((best, trials))
}

#[cfg(test)]
mod tests;
