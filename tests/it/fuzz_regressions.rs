//! The fuzz targets' bodies (`fuzz/fuzz_targets/harness.rs`) on every kept input: the seeds of
//! each target (real DBCs, logs, profiles, configs, states) and every crash input found by
//! fuzzing (`fuzz/regressions/<target>/`, kept when the crash was fixed). The bodies check
//! round trips and invariants, not only the absence of panics (see the harness).

#[path = "../../fuzz/fuzz_targets/harness.rs"]
mod harness;

use crate::common::root;

fn replay(target: &str, f: fn(&[u8])) {
    let mut n = 0;
    for dir in ["seeds", "regressions"] {
        let d = root().join("fuzz").join(dir).join(target);
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        let mut paths: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        paths.sort();
        for p in paths {
            let data = std::fs::read(&p).unwrap();
            eprintln!("{target}: {}", p.display());
            f(&data);
            n += 1;
        }
    }
    assert!(n > 0, "no inputs for fuzz target {target}");
}

#[test]
fn candump_inputs() {
    replay("candump", harness::candump);
}

#[test]
fn dbc_inputs() {
    replay("dbc", harness::dbc);
}

#[test]
fn nmea_inputs() {
    replay("nmea", harness::nmea);
}

#[test]
fn profile_inputs() {
    replay("profile", harness::profile);
}

#[test]
fn config_inputs() {
    replay("config", harness::config);
}

#[test]
fn state_inputs() {
    replay("state", harness::state);
}
