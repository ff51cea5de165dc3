//! canav's FOS against SysIdentPy's FROLS (an independent implementation of orthogonal forward
//! selection, by Householder transforms instead of FOS's recurrences on time averages).
//!
//! Why the two must pick the same terms in the same order: at step M, FROLS picks the regressor
//! with the largest error-reduction ratio ERR = (w·y)² / ((w·w)(y·y)), w the candidate made
//! orthogonal to the selected ones. In FOS's notation w·y/N = C(M) and w·w/N = D(M,M), so
//! ERR = C(M)²/D(M,M) / mean(y²) = Q / mean(y²): the same criterion divided by a constant of
//! the record, hence the same argmax (FROLS's additive eps does not change it either). Both
//! then fit the selected terms by least squares (FOS by back-substitution through α and g,
//! Eqs. 5.18–5.19; FROLS by `LeastSquares` on the original regressors), so the coefficients
//! agree to rounding. The conventions are matched: FROLS does not force the constant (so
//! `force_constant = false`), its record starts at max(xlag, ylag) (our N0), its candidates are
//! all monomials of degree ≤ 2 in {1, y(k−1..ylag), x(k−1..xlag)} (our `CandidateSpec::narx`,
//! in the same order, which only matters for exact ties), and `n_terms` counts the constant.
//!
//! The oracle needs `sysidentpy` in a venv (`.ci/run` installs it into `target/pyenv`; or set
//! `CANAV_PYTHON`). Without it the test prints SKIPPED, except under `CI=true` where it fails.

use std::path::PathBuf;
use std::process::Command;

use canav::nav::fos::narx_sim::{eq_5_23, random_narx, NarxData};
use canav::nav::fos::{fos_search, CandidateSpec, FosOptions, Term};
use serde_json::Value;

use crate::common::root;

fn python() -> Option<PathBuf> {
    let cand = std::env::var_os("CANAV_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target/pyenv/bin/python"));
    let ok = Command::new(&cand)
        .args(["-c", "import sysidentpy"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    ok.then_some(cand)
}

fn write_csv(dir: &std::path::Path, name: &str, d: &NarxData) -> PathBuf {
    let path = dir.join(name);
    let mut s = String::from("x,y\n");
    for (x, y) in d.x.iter().zip(&d.y) {
        s.push_str(&format!("{x:.17e},{y:.17e}\n"));
    }
    std::fs::write(&path, s).unwrap();
    path
}

fn compare(
    py: &PathBuf,
    csv: &PathBuf,
    d: &NarxData,
    l: usize,
    k: usize,
    n_terms: usize,
    label: &str,
) {
    let out = Command::new(py)
        .arg(root().join("tests/fos/sysidentpy_oracle.py"))
        .arg(csv)
        .args([
            "--xlag",
            &l.to_string(),
            "--ylag",
            &k.to_string(),
            "--n-terms",
            &n_terms.to_string(),
        ])
        .output()
        .expect("run oracle");
    assert!(
        out.status.success(),
        "oracle failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("oracle JSON");
    let their_terms: Vec<Term> = v["terms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap().parse().unwrap())
        .collect();
    let their_coefs: Vec<f64> = v["coefs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_f64().unwrap())
        .collect();

    let opts = FosOptions {
        max_terms: n_terms,
        mse_ratio_threshold: None,
        noise_factor: None,
        force_constant: false,
        ..FosOptions::default()
    };
    let fit = fos_search(
        &CandidateSpec::narx(l, k, 2).terms(),
        &[&d.x],
        &d.y,
        0..d.y.len(),
        &opts,
    )
    .unwrap();
    let ours = fit.model.term_strings();
    let theirs: Vec<String> = their_terms
        .iter()
        .map(|t| t.display(1).to_string())
        .collect();
    assert_eq!(ours, theirs, "{label}: selection order differs");
    for ((t, a), b) in ours.iter().zip(&fit.model.coefs).zip(&their_coefs) {
        assert!(
            (a - b).abs() < 1e-6,
            "{label}: {t}: canav {a} vs SysIdentPy {b}"
        );
    }
    eprintln!("{label}: same {n_terms} terms in the same order: {ours:?}");
}

#[test]
fn fos_matches_sysidentpy_frols_requires_tools() {
    let Some(py) = python() else {
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("sysidentpy venv missing under CI=true (run .ci/run or set CANAV_PYTHON)");
        }
        eprintln!("SKIPPED fos_matches_sysidentpy_frols_requires_tools: no python with sysidentpy (target/pyenv or CANAV_PYTHON)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // Eq. 5.23, noise-free, on the thesis's first (fit) third, delay model 1 (l = 3, k = 4).
    let eq = eq_5_23(1000, 0.0, 523);
    compare(
        &py,
        &write_csv(dir.path(), "eq523.csv", &eq),
        &eq,
        3,
        4,
        6,
        "Eq. 5.23 noise-free",
    );
    // Eq. 5.23 with 100 % noise: the later picks are decided by small ERR differences.
    let noisy = eq_5_23(1000, 100.0, 524);
    compare(
        &py,
        &write_csv(dir.path(), "eq523n.csv", &noisy),
        &noisy,
        3,
        4,
        6,
        "Eq. 5.23 PP=100",
    );
    // A random nonlinear ARX model from the same candidate set, same number of terms.
    let rnd = random_narx(&CandidateSpec::narx(3, 4, 2), 6, 1000, 10.0, 77);
    compare(
        &py,
        &write_csv(dir.path(), "random.csv", &rnd),
        &rnd,
        3,
        4,
        6,
        "random NARX",
    );
}
