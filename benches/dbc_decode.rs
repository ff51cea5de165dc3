//! Decode throughput: candump `-L` parsing, DBC decoding per frame, both together, and the
//! JSONL/CSV lines of `canav dbc decode`, in frames/s.
//!
//! Three DBCs: Honda Civic, Toyota RAV4 powertrain, and Hyundai's multiplexed C-CAN. Each log
//! is synthetic but realistic: the DBC's messages in round-robin with random payloads. When
//! the shared fixtures are present, the real Honda log and the real RAV4 drive are benchmarked
//! too. Run with `cargo bench --bench dbc_decode`.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use canav::bus::candump::{format_frame, CandumpReader};
use canav::bus::{CanFrame, FrameKind};
use canav::dbc::Dbc;
use canav::text::decoded::{DecodedWriter, Format, RowError};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rand::{Rng, SeedableRng};

const FRAMES: usize = 100_000;

fn opendbc(name: &str) -> Dbc {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/opendbc")
        .join(name);
    Dbc::from_file(&p).expect("bundled DBC")
}

fn synthetic_log(dbc: &Dbc) -> String {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let bus: Arc<str> = Arc::from("can0");
    let msgs: Vec<_> = dbc
        .messages()
        .iter()
        .filter(|m| m.id() <= 0x7FF && !m.extended())
        .collect();
    let mut text = String::with_capacity(FRAMES * 48);
    for k in 0..FRAMES {
        let m = msgs[k % msgs.len()];
        let data: Vec<u8> = (0..m.size()).map(|_| rng.gen()).collect();
        let t = 1_674_148_739.0 + k as f64 * 1e-4;
        let f =
            CanFrame::new(t, bus.clone(), m.id(), false, FrameKind::Classic, &data).expect("frame");
        text.push_str(&format_frame(&f));
        text.push('\n');
    }
    text
}

fn real_log(rel: &str) -> Option<PathBuf> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    [
        std::env::var_os("CANAV_SHARED").map(PathBuf::from),
        Some(manifest.join("../shared")),
        Some(PathBuf::from("/work/shared")),
    ]
    .into_iter()
    .flatten()
    .map(|d| d.join("fixtures").join(rel))
    .find(|p| p.is_file())
}

fn parse_all(text: &str) -> Vec<CanFrame> {
    let mut r = CandumpReader::new(text.as_bytes());
    std::iter::from_fn(|| r.next_frame()).collect()
}

fn parse_and_decode(dbc: &Dbc, text: &str, out: &mut Vec<(usize, f64)>) -> usize {
    let mut r = CandumpReader::new(text.as_bytes());
    let mut n = 0;
    while let Some(f) = r.next_frame() {
        if let Some(m) = dbc.message_by_id(f.id, f.extended) {
            out.clear();
            if m.decode(f.data(), out).is_ok() {
                n += out.len();
            }
        }
    }
    n
}

fn decode_all(dbc: &Dbc, frames: &[CanFrame], out: &mut Vec<(usize, f64)>) -> usize {
    let mut n = 0;
    for f in frames {
        if let Some(m) = dbc.message_by_id(f.id, f.extended) {
            out.clear();
            if m.decode(f.data(), out).is_ok() {
                n += out.len();
            }
        }
    }
    n
}

fn write_all(dbc: &Dbc, frames: &[CanFrame], format: Format, sink: &mut Vec<u8>) -> usize {
    sink.clear();
    let mut w = DecodedWriter::new(sink, dbc, format, false);
    for f in frames {
        if let Some(i) = dbc.message_index(f.id, f.extended) {
            match w.frame(f, i) {
                Ok(()) | Err(RowError::Decode(_)) => {}
                Err(RowError::Io(e)) => panic!("write to memory: {e}"),
            }
        }
    }
    w.finish().expect("write to memory").len()
}

fn bench_dbc(c: &mut Criterion, group: &str, dbc: &Dbc, text: &str) {
    let frames = parse_all(text);
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(frames.len() as u64));
    g.sample_size(20);
    g.bench_function("candump_parse", |b| {
        b.iter(|| black_box(parse_all(black_box(text))).len())
    });
    let mut out = Vec::with_capacity(64);
    g.bench_function("dbc_decode", |b| {
        b.iter(|| black_box(decode_all(dbc, black_box(&frames), &mut out)))
    });
    g.bench_function("parse_and_decode", |b| {
        b.iter(|| black_box(parse_and_decode(dbc, black_box(text), &mut out)))
    });
    let mut sink = Vec::with_capacity(text.len() * 3);
    for (name, format) in [("write_jsonl", Format::Jsonl), ("write_csv", Format::Csv)] {
        g.bench_function(name, |b| {
            b.iter(|| black_box(write_all(dbc, black_box(&frames), format, &mut sink)))
        });
    }
    g.finish();
}

fn bench(c: &mut Criterion) {
    for (group, file) in [
        (
            "honda_synthetic",
            "honda_civic_hatchback_ex_2017_can_generated.dbc",
        ),
        ("toyota_rav4_synthetic", "toyota_rav4_2017_pt_generated.dbc"),
        ("hyundai_multiplexed_synthetic", "hyundai_2015_ccan.dbc"),
    ] {
        let dbc = opendbc(file);
        let text = synthetic_log(&dbc);
        bench_dbc(c, group, &dbc, &text);
    }
    for (group, file, log) in [
        (
            "honda_real_log",
            "honda_civic_hatchback_ex_2017_can_generated.dbc",
            "can/honda_civic_2019_typer_turnonanddrive.candump.log",
        ),
        (
            "rav4_real_drive",
            "toyota_rav4_2017_pt_generated.dbc",
            "real/rav4_comma2k19/rav4.candump.log",
        ),
    ] {
        match real_log(log) {
            Some(p) => {
                let text = std::fs::read_to_string(p).expect("read log");
                bench_dbc(c, group, &opendbc(file), &text);
            }
            None => eprintln!("SKIPPED {group}: shared fixture {log} not found"),
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
