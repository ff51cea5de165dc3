//! Log timestamps that lie (issue 11 item 1), on the real RAV4 drive: one frame stamped years
//! in the future, one with a 400-digit timestamp, and a 10,000-line block written 2 s early.
//! Each is detected and reported, and the solution stays within 0.5 m of the clean replay's.

use crate::common::{max_diff_m, rav4_replay_outputs as replay, shared_or_skip};

fn fixture() -> Option<(std::path::PathBuf, std::path::PathBuf)> {
    let d = shared_or_skip("fixtures/real/rav4_comma2k19")?;
    Some((d.join("rav4.candump.log"), d.join("rav4.nmea")))
}

#[test]
fn lying_timestamps_cost_at_most_half_a_metre_requires_shared() {
    let Some((can, nmea)) = fixture() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (_, clean, _) = replay(&can, &nmea, &dir.path().join("clean"));
    assert!(clean.len() > 500);
    let text = std::fs::read_to_string(&can).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let retime = |line: &str, f: &dyn Fn(f64) -> String| -> String {
        let (ts, rest) = line[1..].split_once(')').unwrap();
        format!("({}){rest}", f(ts.parse().unwrap()))
    };

    // (name, faulty log, expected bad timestamps, expected clock steps)
    let mid = lines.len() / 2;
    let future = {
        let mut v: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        v[mid] = retime(lines[mid], &|t| {
            format!("{:.6}", t + 3.0 * 365.25 * 86400.0)
        });
        v
    };
    let plus5 = {
        let mut v: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        v[mid] = retime(lines[mid], &|t| format!("{:.6}", t + 5.0));
        v
    };
    let huge = {
        let mut v: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        v[mid] = retime(lines[mid], &|_| "9".repeat(400));
        v
    };
    let block = {
        let mut v: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        for k in mid..mid + 10_000 {
            v[k] = retime(lines[k], &|t| format!("{:.6}", t - 2.0));
        }
        v
    };
    for (name, log, bad, steps, malformed) in [
        ("one frame +3 years", future, 1, 0, 0),
        ("one frame +5 s", plus5, 1, 0, 0),
        ("a 400-digit timestamp", huge, 0, 0, 1),
        ("10,000 lines 2 s early", block, 0, 2, 0),
    ] {
        let path = dir.path().join("faulty.log");
        std::fs::write(&path, log.join("\n") + "\n").unwrap();
        let out = dir.path().join("faulty");
        let (summary, rows, stderr) = replay(&path, &nmea, &out);
        let t = &summary["can_logs"][0]["time"];
        assert_eq!(t["bad_timestamps"], bad, "{name}: {t}");
        assert_eq!(t["clock_steps"], steps, "{name}: {t}");
        assert_eq!(summary["can_logs"][0]["malformed"], malformed, "{name}");
        assert!(
            stderr.contains("bad timestamps dropped"),
            "{name}: {stderr}"
        );
        let (worst, matched) = max_diff_m(&clean, &rows);
        eprintln!(
            "{name}: max 2D difference {worst:.3} m over {:.1}% of epochs",
            matched * 100.0
        );
        assert!(
            matched > 0.95,
            "{name}: only {matched} of the epochs came out"
        );
        assert!(worst <= 0.5, "{name}: solution moved {worst:.2} m");
    }
}
