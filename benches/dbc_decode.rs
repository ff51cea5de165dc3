//! Decode throughput: candump `-L` parsing, DBC decoding, and both together, in frames/s.
//!
//! The log is synthetic but realistic: the Honda Civic DBC's messages in round-robin with
//! random payloads (the real Honda log is GPL and not bundled; when the shared fixtures are
//! present it is benchmarked too). Run with `cargo bench --bench dbc_decode`.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use canav::bus::candump::{format_frame, CandumpReader};
use canav::bus::{CanFrame, FrameKind};
use canav::dbc::Dbc;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rand::{Rng, SeedableRng};

const FRAMES: usize = 100_000;

fn honda() -> Dbc {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/opendbc/honda_civic_hatchback_ex_2017_can_generated.dbc");
    Dbc::from_file(&p).expect("honda DBC")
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

fn real_log() -> Option<PathBuf> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    [
        std::env::var_os("CANAV_SHARED").map(PathBuf::from),
        Some(manifest.join("../shared")),
        Some(PathBuf::from("/work/shared")),
    ]
    .into_iter()
    .flatten()
    .map(|d| d.join("fixtures/can/honda_civic_2019_typer_turnonanddrive.candump.log"))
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

fn bench(c: &mut Criterion) {
    let dbc = honda();
    let text = synthetic_log(&dbc);
    let frames = parse_all(&text);
    let mut g = c.benchmark_group("honda_synthetic");
    g.throughput(Throughput::Elements(frames.len() as u64));
    g.sample_size(20);
    g.bench_function("candump_parse", |b| {
        b.iter(|| black_box(parse_all(black_box(&text))).len())
    });
    let mut out = Vec::with_capacity(64);
    g.bench_function("dbc_decode", |b| {
        b.iter(|| {
            let mut n = 0;
            for f in &frames {
                if let Some(m) = dbc.message_by_id(f.id, f.extended) {
                    out.clear();
                    if m.decode(f.data(), &mut out).is_ok() {
                        n += out.len();
                    }
                }
            }
            black_box(n)
        })
    });
    g.bench_function("parse_and_decode", |b| {
        b.iter(|| black_box(parse_and_decode(&dbc, black_box(&text), &mut out)))
    });
    g.finish();

    if let Some(p) = real_log() {
        let text = std::fs::read_to_string(p).expect("read log");
        let n = text.lines().count();
        let mut g = c.benchmark_group("honda_real_log");
        g.throughput(Throughput::Elements(n as u64));
        g.sample_size(20);
        g.bench_function("parse_and_decode", |b| {
            b.iter(|| black_box(parse_and_decode(&dbc, black_box(&text), &mut out)))
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
