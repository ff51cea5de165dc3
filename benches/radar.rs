//! The radar stationary-world fit (`nav::radar::doppler::fit_cycle`) on one ACC cycle the size
//! of the RAV4's: 16 track slots, 10 stationary roadside objects about 6 m either side between
//! 10 and 120 m, and 6 moving vehicles (lead, neighbour lanes, oncoming), with the range rates a
//! stationary world gives at 25 m/s and a 2 °/s yaw rate. Run with `cargo bench --bench radar`.

use std::hint::black_box;

use canav::nav::radar::doppler::{fit_cycle, Geometry};
use canav::nav::radar::RadarConfig;
use canav::nav::RadarTarget;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn cycle(geo: &Geometry, v: f64, w: f64) -> Vec<RadarTarget> {
    let mut out = Vec::new();
    for i in 0..10u16 {
        let range_m = 10.0 + 12.0 * f64::from(i);
        let lateral_m = if i % 2 == 0 { 6.0 } else { -6.2 };
        let (a, b) = geo.coefficients(range_m, lateral_m);
        out.push(RadarTarget {
            id: i,
            range_m,
            lateral_m,
            rel_speed_mps: Some(a * v + b * w),
            valid: true,
            score: None,
        });
    }
    // Moving: lead at the host's speed, neighbours faster/slower, one oncoming.
    for (k, (range_m, lateral_m, rel)) in [
        (35.0, 0.2, 0.0),
        (22.0, 3.6, 2.5),
        (60.0, -3.5, -4.0),
        (80.0, 3.4, 1.0),
        (45.0, -3.7, -1.5),
        (110.0, 7.5, -50.0),
    ]
    .into_iter()
    .enumerate()
    {
        out.push(RadarTarget {
            id: 10 + k as u16,
            range_m,
            lateral_m,
            rel_speed_mps: Some(rel),
            valid: true,
            score: None,
        });
    }
    out
}

fn bench(c: &mut Criterion) {
    let cfg = RadarConfig::default();
    let geo = Geometry::from_config(&cfg);
    let (v, w) = (25.0, 2f64.to_radians());
    let targets = cycle(&geo, v, w);
    // The bench measures a fit that works: check it once.
    let fit = fit_cycle(&targets, &geo, 1.0, w, v, &cfg.doppler).expect("fit");
    assert!((fit.v_mps - v).abs() < 1e-6, "{}", fit.v_mps);
    assert_eq!(fit.n_inliers, 10);
    let mut g = c.benchmark_group("radar");
    g.throughput(Throughput::Elements(1));
    g.bench_function("doppler_fit_cycle_16_tracks", |b| {
        b.iter(|| fit_cycle(black_box(&targets), &geo, 1.0, w, v, &cfg.doppler))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
