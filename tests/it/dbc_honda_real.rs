//! Real data: the Honda Civic Type R drive in `../shared/fixtures/can/` (GPL-3, read in place,
//! never copied; the test skips when it is absent) decoded with
//! `honda_civic_hatchback_ex_2017_can_generated.dbc`.
//!
//! Checks physical plausibility (wheel speeds 0..15 km/h in a turn-on-and-drive-off log, the four
//! wheels agreeing with each other and with the transmission speed), and compares per-signal
//! aggregates with those cantools computed from the same log (`honda_real_stats.json`).

use std::collections::BTreeMap;
use std::path::Path;

use canav::bus::candump::read_candump_file;
use canav::dbc::Dbc;
use serde_json::Value;

const LOG: &str = "fixtures/can/honda_civic_2019_typer_turnonanddrive.candump.log";

fn honda() -> Dbc {
    Dbc::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/opendbc/honda_civic_hatchback_ex_2017_can_generated.dbc"),
    )
    .unwrap()
}

#[derive(Debug, Default)]
struct Agg {
    n: u64,
    min: f64,
    max: f64,
    sum: f64,
}

#[test]
fn honda_drive_decodes_plausibly_and_matches_cantools_requires_shared() {
    let Some(log) = crate::common::shared_or_skip(LOG) else {
        return;
    };
    let dbc = honda();
    let (frames, stats) = read_candump_file(&log).unwrap();
    assert_eq!(stats.malformed, 0, "{:?}", stats.malformed_lines);
    assert!(frames.len() > 20_000);

    let ws = dbc.message_by_name("WHEEL_SPEEDS").unwrap();
    let idx: Vec<usize> = [
        "WHEEL_SPEED_FL",
        "WHEEL_SPEED_FR",
        "WHEEL_SPEED_RL",
        "WHEEL_SPEED_RR",
    ]
    .iter()
    .map(|n| ws.signal_index(n).unwrap())
    .collect();
    let engine = dbc.message_by_name("ENGINE_DATA").unwrap();
    let xmission = engine.signal_index("XMISSION_SPEED").unwrap();

    let mut aggs: BTreeMap<String, Agg> = BTreeMap::new();
    let (mut decoded, mut unknown, mut errors) = (0, 0, 0);
    let (mut wheel_frames, mut moving, mut max_spread, mut max_speed) = (0, 0, 0.0f64, 0.0f64);
    let (mut xm_compared, mut max_xm_dev) = (0, 0.0f64);
    let mut last_xmission: Option<(f64, f64)> = None;
    let mut out = Vec::new();
    for f in &frames {
        let Some(m) = dbc.message_by_id(f.id, f.extended) else {
            unknown += 1;
            continue;
        };
        out.clear();
        if m.decode(f.data(), &mut out).is_err() {
            errors += 1;
            continue;
        }
        decoded += 1;
        for &(i, v) in &out {
            let a = aggs
                .entry(format!("{}.{}", m.name(), m.signals()[i].name()))
                .or_insert(Agg {
                    min: f64::INFINITY,
                    max: f64::NEG_INFINITY,
                    ..Agg::default()
                });
            a.n += 1;
            a.min = a.min.min(v);
            a.max = a.max.max(v);
            a.sum += v;
        }
        if std::ptr::eq(m, engine) {
            last_xmission = Some((f.t, out.iter().find(|(i, _)| *i == xmission).unwrap().1));
        }
        if std::ptr::eq(m, ws) {
            wheel_frames += 1;
            let w: Vec<f64> = idx
                .iter()
                .map(|&i| out.iter().find(|(j, _)| *j == i).unwrap().1)
                .collect();
            for &v in &w {
                assert!(
                    (0.0..=15.0).contains(&v),
                    "wheel speed {v} km/h at t={}",
                    f.t
                );
                max_speed = max_speed.max(v);
            }
            let mean = w.iter().sum::<f64>() / 4.0;
            if mean > 2.0 {
                moving += 1;
                let spread = w.iter().map(|v| (v - mean).abs()).fold(0.0, f64::max);
                max_spread = max_spread.max(spread);
                assert!(spread <= 1.5, "wheels {w:?} disagree at t={}", f.t);
                // The transmission output speed reported within 50 ms must match the wheels.
                if let Some((t, xm)) = last_xmission {
                    if f.t - t < 0.05 {
                        xm_compared += 1;
                        max_xm_dev = max_xm_dev.max((xm - mean).abs());
                        assert!(
                            (xm - mean).abs() <= 1.5,
                            "transmission {xm} vs wheels {mean} at t={}",
                            f.t
                        );
                    }
                }
            }
        }
    }
    println!(
        "honda: {} frames, {decoded} decoded, {unknown} unknown ids, {errors} decode errors; WHEEL_SPEEDS {wheel_frames} \
         frames ({moving} moving, max {max_speed:.2} km/h, max wheel spread {max_spread:.2} km/h); \
         transmission vs wheels: {xm_compared} compared, max deviation {max_xm_dev:.2} km/h",
        frames.len()
    );
    assert_eq!(errors, 0);
    assert!(wheel_frames > 500 && moving > 100 && xm_compared > 100);
    assert!(max_speed > 5.0, "the car never moved?");

    // Same aggregates as cantools over the same log.
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/cantools/honda_real_stats.json");
    let expected: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(expected["decoded"].as_u64().unwrap(), decoded);
    let signals = expected["signals"].as_object().unwrap();
    assert_eq!(signals.len(), aggs.len());
    for (name, e) in signals {
        let a = aggs
            .get(name)
            .unwrap_or_else(|| panic!("{name} not decoded by canav"));
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1.0);
        assert_eq!(a.n, e["n"].as_u64().unwrap(), "{name}: count");
        assert!(
            close(a.min, e["min"].as_f64().unwrap()),
            "{name}: min {} vs {}",
            a.min,
            e["min"]
        );
        assert!(
            close(a.max, e["max"].as_f64().unwrap()),
            "{name}: max {} vs {}",
            a.max,
            e["max"]
        );
        assert!(
            close(a.sum, e["sum"].as_f64().unwrap()),
            "{name}: sum {} vs {}",
            a.sum,
            e["sum"]
        );
    }
}
