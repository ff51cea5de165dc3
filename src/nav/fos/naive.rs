//! The reference FOS is measured against: greedy forward selection that refits least squares
//! (QR) for every candidate at every step. Same selection rule — the largest MSE reduction —
//! at O(#candidates · N · M²) per step instead of FOS's O(#candidates · (N + M)). Used by the
//! benchmark and as a cross-check in tests; not part of the navigation pipeline.

use std::ops::Range;

use nalgebra::{DMatrix, DVector};

use super::Term;

/// Selected candidate indices (constant first if `force_constant`), at most `max_terms`.
#[doc(hidden)]
pub fn naive_forward_selection(
    candidates: &[Term],
    inputs: &[&[f64]],
    output: &[f64],
    range: Range<usize>,
    max_terms: usize,
    force_constant: bool,
) -> Vec<usize> {
    let n0 = candidates.iter().map(Term::max_lag).max().unwrap_or(0);
    let first = range.start + n0;
    let nr = range.end.saturating_sub(first);
    let y = DVector::from_fn(nr, |i, _| output[first + i]);
    let cols: Vec<DVector<f64>> = candidates
        .iter()
        .map(|t| DVector::from_fn(nr, |i, _| t.value(inputs, output, first + i)))
        .collect();
    let mut selected: Vec<usize> = Vec::new();
    if force_constant {
        if let Some(c) = candidates.iter().position(Term::is_constant) {
            selected.push(c);
        }
    }
    while selected.len() < max_terms {
        let mut best: Option<(usize, f64)> = None;
        for c in 0..candidates.len() {
            if selected.contains(&c) {
                continue;
            }
            let m = selected.len() + 1;
            let mut a = DMatrix::zeros(nr, m);
            for (j, &s) in selected.iter().chain(std::iter::once(&c)).enumerate() {
                a.set_column(j, &cols[s]);
            }
            let qr = a.clone().qr();
            let r = qr.r();
            // Rank-deficient refits (collinear candidate) are skipped, as FOS skips them.
            let diag_min = (0..m)
                .map(|i| r[(i, i)].abs())
                .fold(f64::INFINITY, f64::min);
            if diag_min <= 1e-9 * cols[c].norm().max(f64::MIN_POSITIVE) {
                continue;
            }
            let qty = qr.q().transpose() * &y;
            let Some(coef) = r.solve_upper_triangular(&qty) else {
                continue;
            };
            let resid = &y - &a * coef;
            let sse = resid.dot(&resid);
            if best.is_none_or(|b| sse < b.1) {
                best = Some((c, sse));
            }
        }
        match best {
            Some((c, _)) => selected.push(c),
            None => break,
        }
    }
    selected
}
