//! canav's decoder against python-cantools: zero disagreements over the frames and expected
//! values written by `tests/data/cantools/make_expectations.py` (see its docstring for how the
//! frames were chosen and which cantools version made them).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use canav::dbc::{Dbc, DecodeError, MuxRole};
use serde_json::Value;

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn dbc_path(name: &str) -> PathBuf {
    let own = data_dir().join("cantools").join(name);
    if own.is_file() {
        own
    } else {
        data_dir().join("opendbc").join(name)
    }
}

/// Equal within 1e-9 relative (and identical for non-finite values).
pub fn agrees(ours: f64, theirs: f64) -> bool {
    if ours.is_nan() || theirs.is_nan() {
        return ours.is_nan() && theirs.is_nan();
    }
    if ours.is_infinite() || theirs.is_infinite() {
        return ours == theirs;
    }
    (ours - theirs).abs() <= 1e-9 * ours.abs().max(theirs.abs()).max(1e-3)
}

fn expected_value(v: &Value) -> f64 {
    match v {
        Value::String(s) if s == "NaN" => f64::NAN,
        Value::String(s) if s == "Infinity" => f64::INFINITY,
        Value::String(s) if s == "-Infinity" => f64::NEG_INFINITY,
        other => other
            .as_f64()
            .unwrap_or_else(|| panic!("bad expected value {other}")),
    }
}

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

#[derive(Default, Debug)]
struct Tally {
    frames: usize,
    values: usize,
    short_frames: usize,
    undefined_pages: usize,
    disagreements: Vec<String>,
}

fn compare_file(dbc_name: &str, tally: &mut Tally) {
    let dbc = Dbc::from_file(&dbc_path(dbc_name)).unwrap();
    let stem = dbc_name.trim_end_matches(".dbc");
    let text =
        std::fs::read_to_string(data_dir().join("cantools").join(format!("{stem}.jsonl"))).unwrap();
    let mut out = Vec::new();
    for (lineno, line) in text.lines().enumerate() {
        let rec: Value = serde_json::from_str(line).unwrap();
        let id = rec["id"].as_u64().unwrap() as u32;
        let ext = rec["ext"].as_bool().unwrap();
        let data = hex(rec["data"].as_str().unwrap());
        let whence = format!("{dbc_name}:{} id {id:#X} data {}", lineno + 1, rec["data"]);
        tally.frames += 1;
        let Some(msg) = dbc.message_by_id(id, ext) else {
            tally
                .disagreements
                .push(format!("{whence}: message not found"));
            continue;
        };
        out.clear();
        let res = msg.decode(&data, &mut out);
        if let Some(err) = rec.get("error").and_then(Value::as_str) {
            if err.starts_with("Wrong data size") {
                tally.short_frames += 1;
                if !matches!(res, Err(DecodeError::TooShort { .. })) {
                    tally
                        .disagreements
                        .push(format!("{whence}: cantools: {err}; canav: {res:?}"));
                }
            } else if err.starts_with("expected multiplexer id") {
                // cantools refuses a page it does not know; canav decodes the signals every
                // page has (the plain ones and the switch).
                tally.undefined_pages += 1;
                let all_plain = out
                    .iter()
                    .all(|(i, _)| !matches!(msg.signals()[*i].mux(), MuxRole::Multiplexed(_)));
                let n_plain = msg
                    .signals()
                    .iter()
                    .filter(|s| !matches!(s.mux(), MuxRole::Multiplexed(_)))
                    .count();
                if res.is_err() || !all_plain || out.len() != n_plain {
                    tally.disagreements.push(format!(
                        "{whence}: undefined page, canav gave {out:?} / {res:?}"
                    ));
                }
            } else {
                tally
                    .disagreements
                    .push(format!("{whence}: unexpected cantools error {err}"));
            }
            continue;
        }
        if let Err(e) = res {
            tally
                .disagreements
                .push(format!("{whence}: canav error {e}"));
            continue;
        }
        let expected = rec["signals"].as_object().unwrap();
        let ours: BTreeMap<&str, f64> = out
            .iter()
            .map(|&(i, v)| (msg.signals()[i].name(), v))
            .collect();
        if ours.len() != expected.len() {
            let names: Vec<&String> = expected.keys().collect();
            tally.disagreements.push(format!(
                "{whence}: signals differ: canav {:?} cantools {names:?}",
                ours.keys()
            ));
        }
        for (name, v) in expected {
            let theirs = expected_value(v);
            tally.values += 1;
            match ours.get(name.as_str()) {
                Some(&mine) if agrees(mine, theirs) => {}
                other => tally.disagreements.push(format!(
                    "{whence}: {name}: canav {other:?} cantools {theirs}"
                )),
            }
        }
    }
}

#[test]
fn zero_disagreements_with_cantools() {
    let meta: Value = serde_json::from_str(
        &std::fs::read_to_string(data_dir().join("cantools/meta.json")).unwrap(),
    )
    .unwrap();
    let files = meta["files"].as_object().unwrap();
    assert!(files.len() >= 4);
    let mut total = Tally::default();
    for (name, info) in files {
        let mut t = Tally::default();
        compare_file(name, &mut t);
        println!(
            "{name}: {} frames, {} values compared, {} short frames, {} undefined mux pages, {} disagreements",
            t.frames,
            t.values,
            t.short_frames,
            t.undefined_pages,
            t.disagreements.len()
        );
        assert_eq!(
            t.values as u64,
            info["values"].as_u64().unwrap(),
            "{name}: value count"
        );
        total.frames += t.frames;
        total.values += t.values;
        total.short_frames += t.short_frames;
        total.undefined_pages += t.undefined_pages;
        total.disagreements.extend(t.disagreements);
    }
    println!(
        "TOTAL: {} frames, {} values compared, {} disagreements",
        total.frames,
        total.values,
        total.disagreements.len()
    );
    for d in total.disagreements.iter().take(30) {
        println!("  {d}");
    }
    assert!(total.values >= 10_000);
    assert!(total.short_frames > 0 && total.undefined_pages > 0);
    assert!(
        total.disagreements.is_empty(),
        "{} disagreements with cantools",
        total.disagreements.len()
    );
}
