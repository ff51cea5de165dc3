//! Korenberg's Fast Orthogonal Search (spec §6.2–6.3): greedy selection of candidate functions
//! by the MSE reduction Q, using the Cholesky-like recurrences on time averages only.
//!
//! The orthogonal functions w_m(n) are never formed. Per candidate the search keeps its row of
//! D(M,r) (r over the selected terms) and the running sums Σ α_{Mr} D(M,r) and Σ α_{Mr} C(r), so
//! one step costs one cross-average mean(p_c p_s) with the term just selected plus O(M) per
//! candidate (the spec's \[D\] caching).

use std::ops::Range;

use super::candidates::Term;
use super::{FosError, FosModel};

/// Search settings and the three stopping rules of spec §6.3.
#[derive(Debug, Clone, PartialEq)]
pub struct FosOptions {
    /// Rule 1: the largest number of terms in the model, the constant included.
    pub max_terms: usize,
    /// Rule 2: stop once MSE_M / mean(y²) falls below this (None disables the rule).
    pub mse_ratio_threshold: Option<f64>,
    /// Rule 3: stop when the best Q is below `noise_factor / N_r · MSE_{M−1}` (N_r = record
    /// length), i.e. when the best candidate reduces the MSE no more than a white-noise
    /// candidate would. Korenberg's usual factor is 4 (None disables the rule).
    pub noise_factor: Option<f64>,
    /// Near-collinearity guard: a candidate with D(M,M) ≤ ε_dep · mean(p²) is skipped.
    pub eps_dep: f64,
    /// Select the constant p_0 = 1 first, as in the thesis (it must be among the candidates).
    /// With `false` the constant competes like any other candidate (as in FROLS).
    pub force_constant: bool,
}

impl Default for FosOptions {
    fn default() -> Self {
        FosOptions {
            max_terms: 10,
            mse_ratio_threshold: Some(1e-12),
            noise_factor: Some(4.0),
            eps_dep: 1e-9,
            force_constant: true,
        }
    }
}

/// Why the search stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    /// Rule 1.
    MaxTerms,
    /// Rule 2.
    MseThreshold,
    /// Rule 3: the best remaining candidate is no better than noise.
    NoiseLevel,
    /// Every remaining candidate is collinear with the selected ones (or none is left).
    NoCandidates,
}

/// One accepted term, in order of selection.
#[derive(Debug, Clone, PartialEq)]
pub struct FosStep {
    /// Index into the candidate slice given to [`fos_search`].
    pub candidate: usize,
    /// Q_m = g_m² D(m,m), the MSE reduction of this term.
    pub q: f64,
    /// MSE after accepting the term (Eq. 5.20).
    pub mse: f64,
}

/// The result of a search: the model plus the per-step record.
#[derive(Debug, Clone, PartialEq)]
pub struct FosFit {
    pub model: FosModel,
    pub steps: Vec<FosStep>,
    /// mean(y²) over the record.
    pub mean_y2: f64,
    /// Sample variance of y over the record (the MSE % reference).
    pub var_y: f64,
    /// Number of record samples N_r (n = start + N0 .. end).
    pub n_record: usize,
    pub stop: StopReason,
}

impl FosFit {
    /// Final training MSE (Eq. 5.20, clamped at 0 against rounding).
    pub fn mse(&self) -> f64 {
        self.steps.last().map_or(self.mean_y2, |s| s.mse).max(0.0)
    }
}

/// Per-candidate state kept between steps.
struct CandState {
    /// mean(p²), mean(y p).
    p2: f64,
    yp: f64,
    /// D(M, r) for the selected r, in selection order.
    d_row: Vec<f64>,
    /// Σ_r α_{Mr} D(M,r) and Σ_r α_{Mr} C(r).
    sum_ad: f64,
    sum_ac: f64,
    selected: bool,
}

/// Runs FOS on `output` (and `inputs`) over the sample range `range`: the record is
/// n = range.start + N0 .. range.end, N0 the largest delay among the candidates, so no delay
/// reaches outside the range.
pub fn fos_search(
    candidates: &[Term],
    inputs: &[&[f64]],
    output: &[f64],
    range: Range<usize>,
    opts: &FosOptions,
) -> Result<FosFit, FosError> {
    let n_inputs = inputs.len();
    let len = output.len();
    if inputs.iter().any(|x| x.len() != len) {
        return Err(FosError::LengthMismatch);
    }
    if range.end > len || range.start > range.end {
        return Err(FosError::BadRange {
            start: range.start,
            end: range.end,
            len,
        });
    }
    for t in candidates {
        for f in t.factors() {
            if let super::Factor::Input { input, .. } = f {
                if *input >= n_inputs {
                    return Err(FosError::NoSuchInput(*input + 1));
                }
            }
        }
    }
    if opts.max_terms == 0 {
        return Err(FosError::NoTerms);
    }
    let n0 = candidates.iter().map(Term::max_lag).max().unwrap_or(0);
    let first = range.start + n0;
    if first >= range.end {
        return Err(FosError::TooFewSamples {
            have: range.end - range.start,
            need: n0 + 1,
        });
    }
    let nr = range.end - first;
    let inv_n = 1.0 / nr as f64;
    for n in (range.start..range.end).map(|n| output[n]) {
        if !n.is_finite() {
            return Err(FosError::NonFinite);
        }
    }
    for x in inputs {
        if x[range.clone()].iter().any(|v| !v.is_finite()) {
            return Err(FosError::NonFinite);
        }
    }

    let y = &output[first..range.end];
    // Candidate values p_c(n) over the record, candidate-major. These are the given functions,
    // not the orthogonal ones; each is needed for its cross-averages with the selected terms.
    let mut p = vec![0.0f64; candidates.len() * nr];
    for (c, t) in candidates.iter().enumerate() {
        let col = &mut p[c * nr..(c + 1) * nr];
        for (i, v) in col.iter_mut().enumerate() {
            *v = t.value(inputs, output, first + i);
        }
        if col.iter().any(|v| !v.is_finite()) {
            return Err(FosError::NonFinite);
        }
    }
    let col = |c: usize| &p[c * nr..(c + 1) * nr];
    let mean_dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(u, v)| u * v).sum::<f64>() * inv_n;

    let mean_y2 = mean_dot(y, y);
    let mean_y = y.iter().sum::<f64>() * inv_n;
    let var_y = (mean_y2 - mean_y * mean_y).max(0.0) * nr as f64 / (nr.max(2) - 1) as f64;

    let mut state: Vec<CandState> = (0..candidates.len())
        .map(|c| CandState {
            p2: mean_dot(col(c), col(c)),
            yp: mean_dot(y, col(c)),
            d_row: Vec::with_capacity(opts.max_terms),
            sum_ad: 0.0,
            sum_ac: 0.0,
            selected: false,
        })
        .collect();

    // Selected terms: candidate index, D(m,m), C(m), g_m and the α_{m r} row.
    let mut sel: Vec<usize> = Vec::new();
    let mut d_sel: Vec<f64> = Vec::new();
    let mut c_sel: Vec<f64> = Vec::new();
    let mut g_sel: Vec<f64> = Vec::new();
    let mut alpha: Vec<Vec<f64>> = Vec::new();
    let mut steps: Vec<FosStep> = Vec::new();
    let mut mse = mean_y2;

    let constant = candidates.iter().position(Term::is_constant);
    if opts.force_constant && constant.is_none() {
        return Err(FosError::NoConstant);
    }

    let stop = loop {
        if sel.len() >= opts.max_terms {
            break StopReason::MaxTerms;
        }
        // Bring every unselected candidate's D row up to date with the last selected term
        // (Eq. 5.13) and accumulate the α-weighted sums used by D(M,M) and C(M) (Eq. 5.16).
        if let Some(&s) = sel.last() {
            let r = sel.len() - 1;
            let ps = col(s);
            let a_r = &alpha[r];
            for (c, st) in state.iter_mut().enumerate() {
                if st.selected {
                    continue;
                }
                let mut d = mean_dot(&p[c * nr..(c + 1) * nr], ps);
                for (i, a) in a_r.iter().enumerate() {
                    d -= a * st.d_row[i];
                }
                let a_cr = d / d_sel[r];
                st.d_row.push(d);
                st.sum_ad += a_cr * d;
                st.sum_ac += a_cr * c_sel[r];
            }
        }

        let forced = if sel.is_empty() && opts.force_constant {
            constant
        } else {
            None
        };
        let mut best: Option<(usize, f64, f64, f64)> = None; // (c, Q, D, C)
        for (c, st) in state.iter().enumerate() {
            if st.selected || forced.is_some_and(|f| f != c) {
                continue;
            }
            let d_mm = st.p2 - st.sum_ad;
            if st.p2 <= 0.0 || d_mm <= opts.eps_dep * st.p2 {
                continue;
            }
            let c_m = st.yp - st.sum_ac;
            let q = c_m * c_m / d_mm;
            if best.is_none_or(|b| q > b.1) {
                best = Some((c, q, d_mm, c_m));
            }
        }
        let Some((c, q, d_mm, c_m)) = best else {
            break StopReason::NoCandidates;
        };
        if forced.is_none() {
            if let Some(k) = opts.noise_factor {
                if q < k * inv_n * mse {
                    break StopReason::NoiseLevel;
                }
            }
        }

        // Accept: α_{M r} = D(M,r)/D(r,r), g_M = C(M)/D(M,M), MSE_M = MSE_{M−1} − Q (Eq. 5.20).
        let st = &mut state[c];
        st.selected = true;
        alpha.push(st.d_row.iter().zip(&d_sel).map(|(d, dr)| d / dr).collect());
        sel.push(c);
        d_sel.push(d_mm);
        c_sel.push(c_m);
        g_sel.push(c_m / d_mm);
        mse -= q;
        steps.push(FosStep {
            candidate: c,
            q,
            mse,
        });
        if let Some(thr) = opts.mse_ratio_threshold {
            if mean_y2 > 0.0 && mse / mean_y2 < thr {
                break StopReason::MseThreshold;
            }
        }
    };

    let coefs = back_compute(&g_sel, &alpha);
    Ok(FosFit {
        model: FosModel::new(
            sel.iter().map(|&c| candidates[c].clone()).collect(),
            coefs,
            n_inputs,
        ),
        steps,
        mean_y2,
        var_y,
        n_record: nr,
        stop,
    })
}

/// a_m = Σ_{i=m}^{M} g_i v_i with v_m = 1, v_i = −Σ_{r=m}^{i−1} α_{i r} v_r (Eqs. 5.18–5.19).
fn back_compute(g: &[f64], alpha: &[Vec<f64>]) -> Vec<f64> {
    let m_count = g.len();
    let mut a = vec![0.0; m_count];
    let mut v = vec![0.0; m_count];
    for m in 0..m_count {
        v[m] = 1.0;
        let mut am = g[m];
        for i in m + 1..m_count {
            let vi = -(m..i).map(|r| alpha[i][r] * v[r]).sum::<f64>();
            v[i] = vi;
            am += g[i] * vi;
        }
        a[m] = am;
    }
    a
}
