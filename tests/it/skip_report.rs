//! The skip helper does what the handbook asks, checked on this test binary itself: a skipping
//! test prints `SKIPPED <test>: <reason>` to stderr in a plain run (no `--nocapture`), passes,
//! and fails under `CI=true`.

use std::process::Command;

const HELPER: &str = "skip_report::skip_helper_always_skips";

#[test]
#[ignore = "helper of skip_is_visible_and_fails_under_ci"]
fn skip_helper_always_skips() {
    crate::common::skip_or_fail("demo reason");
}

fn run_helper(ci: Option<&str>) -> (bool, String, String) {
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.args(["--ignored", "--exact", HELPER]).env_remove("CI");
    if let Some(v) = ci {
        c.env("CI", v);
    }
    let o = c.output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn skip_is_visible_and_fails_under_ci() {
    let (ok, out, err) = run_helper(None);
    assert!(ok, "{out}{err}");
    assert!(out.contains("1 passed"), "{out}");
    assert!(
        err.contains(&format!("SKIPPED {HELPER}: demo reason")),
        "stderr: {err}"
    );
    for ci in ["true", "1"] {
        let (ok, out, err) = run_helper(Some(ci));
        assert!(!ok, "CI={ci} must fail a skip: {out}{err}");
        assert!(out.contains("CI must not skip"), "{out}");
    }
}
