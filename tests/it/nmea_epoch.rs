//! Epoch assembly properties on real receiver output (gpsd's u-blox NEO-M9N log):
//! - a cycle's fix does not depend on the order its sentences arrive in (fresh parser: time-less
//!   sentences wait for the cycle's first timed sentence);
//! - a live source that calls `flush()` at every quiet gap between cycles gets exactly the fixes
//!   a file reader gets from time changes alone.

use std::path::PathBuf;

use canav::gnss::{GnssFix, NmeaParser};
use proptest::prelude::*;

fn cycles() -> Vec<Vec<String>> {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/gpsd/ublox-neo-m9n-nmea.log");
    let text = std::fs::read_to_string(path).unwrap();
    // This receiver starts every cycle with RMC.
    let mut out: Vec<Vec<String>> = Vec::new();
    for l in text.lines().filter(|l| l.starts_with('$')) {
        if l.starts_with("$GNRMC") || out.is_empty() {
            out.push(Vec::new());
        }
        if let Some(c) = out.last_mut() {
            c.push(l.to_string());
        }
    }
    out
}

fn run(lines: &[String], flush_after: impl Fn(usize) -> bool) -> Vec<GnssFix> {
    let mut p = NmeaParser::new(None);
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        out.extend(p.push_line(l));
        if flush_after(i) {
            out.extend(p.flush());
        }
    }
    out.extend(p.finish());
    out
}

#[test]
fn log_has_complete_cycles() {
    let c = cycles();
    assert_eq!(c.len(), 61);
    assert!(c.iter().all(|c| c.len() > 10));
}

#[test]
fn flush_at_every_gap_gives_the_same_fixes_as_time_changes() {
    let c = cycles();
    let mut ends = Vec::new();
    let mut lines = Vec::new();
    for cycle in &c {
        lines.extend(cycle.iter().cloned());
        ends.push(lines.len() - 1);
    }
    let by_time = run(&lines, |_| false);
    let by_flush = run(&lines, |i| ends.contains(&i));
    assert_eq!(by_time.len(), 61);
    assert_eq!(by_time, by_flush);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn a_cycle_is_order_independent(idx in 0usize..61, seed in any::<u64>()) {
        let cycle = cycles().swap_remove(idx);
        let reference = run(&cycle, |_| false);
        prop_assert_eq!(reference.len(), 1);
        // Fisher-Yates with a tiny LCG: proptest shrinks the seed, not the permutation.
        let mut shuffled = cycle.clone();
        let mut s = seed;
        for i in (1..shuffled.len()).rev() {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            shuffled.swap(i, (s >> 33) as usize % (i + 1));
        }
        prop_assert_eq!(run(&shuffled, |_| false), reference);
    }
}
