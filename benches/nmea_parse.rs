//! NMEA parsing throughput: the u-blox NEO-M9N gpsd log (GSV-heavy multi-GNSS output, 1414
//! lines per 61 epochs) through `NmeaParser::push_line`, reported in bytes/s. A 10 Hz
//! multi-constellation receiver produces ~40 kB/s; the parser should be three orders of
//! magnitude above that so replaying a day-long log takes seconds.

use std::hint::black_box;

use canav::gnss::NmeaParser;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn bench(c: &mut Criterion) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/gpsd/ublox-neo-m9n-nmea.log"
    );
    let text = std::fs::read_to_string(path).expect("gpsd test log");
    let lines: Vec<&str> = text.lines().collect();
    let mut g = c.benchmark_group("nmea");
    g.throughput(Throughput::Bytes(text.len() as u64));
    g.bench_function("push_line/ublox-neo-m9n", |b| {
        b.iter(|| {
            let mut p = NmeaParser::new(None);
            let mut n = 0usize;
            for l in &lines {
                n += usize::from(p.push_line(black_box(l)).is_some());
            }
            n += usize::from(p.finish().is_some());
            assert_eq!(n, 61);
            n
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
