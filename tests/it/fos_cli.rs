//! `canav fos fit` on a CSV of the thesis's system Eq. 5.23: it must recover the true model.

use std::process::Command;

use canav::nav::fos::narx_sim::eq_5_23;
use canav::nav::fos::Term;
use serde_json::Value;

fn canav() -> Command {
    Command::new(env!("CARGO_BIN_EXE_canav"))
}

fn eq_5_23_csv(dir: &std::path::Path, noise_pp: f64) -> std::path::PathBuf {
    let d = eq_5_23(3000, noise_pp, 523);
    let mut s = String::from("time_s,u,out\n");
    for (n, (x, y)) in d.x.iter().zip(&d.y).enumerate() {
        s.push_str(&format!("{n},{x:.17e},{y:.17e}\n"));
    }
    let p = dir.join("eq523.csv");
    std::fs::write(&p, s).unwrap();
    p
}

#[test]
fn fos_fit_recovers_eq_5_23_from_csv() {
    let dir = tempfile::tempdir().unwrap();
    let csv = eq_5_23_csv(dir.path(), 0.0);
    let out = canav()
        .args(["fos", "fit", "--data"])
        .arg(&csv)
        .args([
            "--output",
            "out",
            "--input",
            "u",
            "--max-delay-in",
            "3",
            "--max-delay-out",
            "4",
        ])
        .args([
            "--max-order",
            "2",
            "--max-terms",
            "10",
            "--fit-rows",
            "0..1000",
            "--test-rows",
            "2000..3000",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let got: Vec<(Term, f64)> = v["terms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["term"].as_str().unwrap().parse().unwrap(),
                t["coef"].as_f64().unwrap(),
            )
        })
        .collect();
    let truth = eq_5_23(10, 0.0, 0).model;
    assert_eq!(got.len(), truth.terms.len(), "{v}");
    for (t, a) in truth.terms.iter().zip(&truth.coefs) {
        let (_, c) = got
            .iter()
            .find(|(g, _)| g == t)
            .unwrap_or_else(|| panic!("{} missing: {v}", t.display(1)));
        assert!((c - a).abs() < 1e-3, "{}: {c} vs {a}", t.display(1));
    }
    assert_eq!(v["terms"][0]["term"], "1");
    assert_eq!(v["stop"], "mse-threshold");
    assert_eq!(v["n_candidates"], 36);
    assert_eq!(v["n_record"], 996);
    assert!(v["test"]["mse_percent"].as_f64().unwrap() < 1e-6, "{v}");

    // The table form names the same terms.
    let out = canav()
        .args(["fos", "fit", "--data"])
        .arg(&csv)
        .args([
            "--output",
            "out",
            "--input",
            "u",
            "--max-delay-in",
            "3",
            "--max-delay-out",
            "4",
        ])
        .args(["--fit-rows", "0..1000"])
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    for t in ["x(n-1)*x(n-2)", "y(n-1)*y(n-2)", "x(n-2)*y(n-1)", "y(n-3)"] {
        assert!(text.contains(t), "{t} missing in:\n{text}");
    }
}

#[test]
fn fos_fit_rejects_bad_input_with_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let csv = eq_5_23_csv(dir.path(), 0.0);
    let run = |extra: &[&str]| {
        let out = canav()
            .args(["fos", "fit", "--data"])
            .arg(&csv)
            .args(["--max-delay-in", "2", "--max-delay-out", "2"])
            .args(extra)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{extra:?} accepted");
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    assert!(run(&["--output", "nope", "--input", "u"]).contains("no column \"nope\""));
    assert!(run(&["--output", "out", "--input", "u", "--fit-rows", "0..5000"]).contains("beyond"));
    assert!(
        run(&["--output", "out", "--input", "u", "--fit-rows", "5..5"]).contains("empty row range")
    );
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "u,out\n1,2\n3,abc\n").unwrap();
    let out = canav()
        .args(["fos", "fit", "--data"])
        .arg(&bad)
        .args([
            "--output",
            "out",
            "--input",
            "u",
            "--max-delay-in",
            "1",
            "--max-delay-out",
            "1",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("data row 1"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
