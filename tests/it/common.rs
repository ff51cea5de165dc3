//! Helpers shared by the integration tests: repository and `../shared` paths, and the one place
//! a test may skip.
//!
//! Skips are visible and never silent in CI: a test that cannot run here (a `../shared` fixture
//! or a system tool missing) is named `..._requires_shared` / `..._requires_tools`, calls
//! [`skip_or_fail`] (or [`shared_or_skip`]) and returns. That prints `SKIPPED <test>: <reason>`
//! straight to stderr, past libtest's output capture, so it shows in a plain `cargo test`;
//! under `CI=true` it panics instead, because CI has every fixture and must never skip.

use std::io::Write;
use std::path::PathBuf;

/// `canav replay` of `can` + `nmea` with the shipped RAV4 profile into `out`, default system:
/// the real-drive fault tests run it on a clean and on a damaged copy of the same drive.
pub fn rav4_replay(
    can: &std::path::Path,
    nmea: &std::path::Path,
    out: &std::path::Path,
) -> std::process::Command {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_canav"));
    cmd.arg("replay")
        .arg("--vehicle")
        .arg(root().join("config/vehicles/toyota_rav4_2017.toml"))
        .arg("--can")
        .arg(can)
        .arg("--nmea")
        .arg(nmea)
        .arg("--out")
        .arg(out);
    cmd
}

/// The crate root (repository checkout).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Whether this run is CI (`CI=true`, as CI services and `.ci/run` set it; `CI=1` too).
pub fn ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v.eq_ignore_ascii_case("true") || v == "1")
}

/// A path under the project's `shared/` folder (fixtures that may not be copied into the repo,
/// such as the GPL Honda log): `$CANAV_SHARED`, then `<crate>/../shared` (CI), then
/// `/work/shared`. `None` when absent, so the calling test can skip.
pub fn shared_file(rel: &str) -> Option<PathBuf> {
    let mut cands: Vec<PathBuf> = Vec::new();
    if let Ok(s) = std::env::var("CANAV_SHARED") {
        cands.push(PathBuf::from(s).join(rel));
    }
    cands.push(root().join("../shared").join(rel));
    cands.push(PathBuf::from("/work/shared").join(rel));
    cands.into_iter().find(|p| p.exists())
}

/// [`shared_file`], or a visible skip (a failure under `CI=true`) when it is absent.
pub fn shared_or_skip(rel: &str) -> Option<PathBuf> {
    let found = shared_file(rel);
    if found.is_none() {
        skip_or_fail(&format!(
            "shared/{rel} not found (set CANAV_SHARED to the shared directory; see README \"../shared\")"
        ));
    }
    found
}

/// Records that the calling test skips for `reason`: prints `SKIPPED <test>: <reason>` to
/// stderr (not captured, so visible without `--nocapture`); panics under `CI=true`. The caller
/// returns right after.
pub fn skip_or_fail(reason: &str) {
    // libtest runs each test on a thread named after it.
    let name = std::thread::current()
        .name()
        .unwrap_or("<unnamed test>")
        .to_string();
    if ci() {
        panic!("CI=true: {name} would skip ({reason}); CI must not skip");
    }
    // io::stderr() directly: eprintln! would be captured and shown only on failure.
    let _ = writeln!(std::io::stderr(), "SKIPPED {name}: {reason}");
}

/// [`rav4_replay`] run to success: its `summary.json`, its solutions as (t, lat, lon) and its
/// stderr.
pub fn rav4_replay_outputs(
    can: &std::path::Path,
    nmea: &std::path::Path,
    out: &std::path::Path,
) -> (serde_json::Value, Vec<(f64, f64, f64)>, String) {
    let o = rav4_replay(can, nmea, out).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{stderr}");
    let summary =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let csv = std::fs::read_to_string(out.join("solution.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (ct, cla, clo) = (col("t_unix"), col("lat_deg"), col("lon_deg"));
    let rows = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[ct].parse().unwrap(),
                f[cla].parse().unwrap(),
                f[clo].parse().unwrap(),
            )
        })
        .collect();
    (summary, rows, stderr)
}

/// Largest horizontal distance between rows of equal time, and the share of clean rows matched.
pub fn max_diff_m(a: &[(f64, f64, f64)], b: &[(f64, f64, f64)]) -> (f64, f64) {
    let mut j = 0;
    let (mut worst, mut matched) = (0.0f64, 0usize);
    for &(t, la, lo) in a {
        while j < b.len() && b[j].0 < t - 1e-6 {
            j += 1;
        }
        if j < b.len() && (b[j].0 - t).abs() < 1e-6 {
            matched += 1;
            let dn = (b[j].1 - la).to_radians() * 6_371_000.0;
            let de = (b[j].2 - lo).to_radians() * 6_371_000.0 * la.to_radians().cos();
            worst = worst.max(dn.hypot(de));
        }
    }
    (worst, matched as f64 / a.len() as f64)
}

/// Seeds of the GNSS clock offset, s, for the real-drive outage gates: a replay per seed,
/// gated on the medians.
///
/// `rad-riss-gnss` on the real RAV4 drive is chaotic at the outage level: the seed is the
/// offset in use until the estimate converges, then a prior of weight ≈ 1 % (σ 0.1 s against
/// the estimate's 11 ms), so ±4 µs move the applied offset by at most ±4 µs and later by
/// ±50 ns, ≤ 0.1 mm of position at highway speed, yet that flips marginal landmark and
/// stationary-target decisions of the radar, and a 30 s outage's max error moves by ±0.3 m
/// (t0+25: 1.64–2.31 m over 31 seeds, median 2.00 m; docs/results.md). One replay is one draw
/// from that spread, so a gate on it fails or passes on rounding. Without the radar the
/// outages are the same to the centimetre for every seed.
pub const CLOCK_SEEDS_S: [f64; 9] = [-4e-6, -3e-6, -2e-6, -1e-6, 0.0, 1e-6, 2e-6, 3e-6, 4e-6];

/// The median of `v` (the mean of the middle two for an even count).
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}
