//! The navigation core, one operation at a time: one RISS mechanization step, one EKF
//! prediction (F, Φ, Q and Φ P Φᵀ on the 12-state layout), each measurement update the
//! navigator runs (1-D azimuth/ZUPT-style, 3-D GNSS position, 5-D GNSS position + velocity,
//! and the navigator's own GNSS update with its gates), and the whole `Navigator` over a
//! simulated 10-minute highway drive (`nav::testgen`: 100 Hz ESC sensors, 10 Hz GNSS), for
//! both RISS/GNSS and Mag/RISS/GNSS. Run with `cargo bench --bench nav`.

use std::hint::black_box;

use canav::gnss::{FixMode, GnssFix};
use canav::nav::earth::Geodetic;
use canav::nav::ekf::{idx, Ekf, ErrorModel, ProcessNoise, N};
use canav::nav::riss::{Riss, RissConfig, RissCorrections, RissInput, RissState};
use canav::nav::testgen::{generate, seg, SensorSpec};
use canav::nav::{Measurement, NavConfig, Navigator, SystemKind};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use nalgebra::{SMatrix, SVector};

const T0: f64 = 1_786_000_000.0;

fn state() -> RissState {
    RissState {
        lat_rad: 44.2312f64.to_radians(),
        lon_rad: (-76.486f64).to_radians(),
        height_m: 95.0,
        v_e: 10.0,
        v_n: 12.0,
        v_u: 0.1,
        azimuth_rad: 0.7,
        pitch_rad: 0.01,
        roll_rad: -0.02,
        v_od: 15.6,
        a_od: 0.2,
        azimuth_rate_rps: 0.01,
        yaw_rate_corr_rps: 0.01,
    }
}

fn ekf() -> Ekf {
    let mut p0 = [1e-2; N];
    p0[idx::LAT] = 1e-12;
    p0[idx::LON] = 1e-12;
    p0[idx::MAG] = 0.0;
    Ekf::new(ErrorModel::Extended, ProcessNoise::default(), &p0)
}

fn bench_core(c: &mut Criterion) {
    let mut g = c.benchmark_group("nav_core");
    g.throughput(Throughput::Elements(1));
    let mut riss = Riss::new(state(), RissConfig::default());
    let u = RissInput {
        yaw_rate_rps: 0.01,
        yaw_rate_prev_rps: 0.0099,
        f_x: 0.1,
        f_y: 0.3,
        v_od: 15.6,
        a_od: 0.2,
        pitch_rad: None,
    };
    let corr = RissCorrections::default();
    g.bench_function("riss_step", |b| {
        b.iter(|| {
            riss.step(black_box(0.01), black_box(&u), &corr);
            black_box(riss.state.azimuth_rad)
        })
    });
    let s = state();
    let mut e = ekf();
    g.bench_function("ekf_predict", |b| {
        b.iter(|| {
            e.predict(black_box(&s), black_box(0.01));
            // Keep P from growing without bound over millions of iterations.
            e.reset_state_variance(idx::BZ, 1e-6);
        })
    });
    fn update_bench<const M: usize>(
        c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
        name: &str,
        rows: [usize; M],
        sigma: f64,
    ) {
        let mut h = SMatrix::<f64, M, N>::zeros();
        for (k, &i) in rows.iter().enumerate() {
            h[(k, i)] = 1.0;
        }
        let r = SMatrix::<f64, M, M>::from_diagonal_element(sigma * sigma);
        let dz = SVector::<f64, M>::from_element(0.5 * sigma);
        let base = ekf();
        c.bench_function(name, |b| {
            b.iter_batched_ref(
                || base.clone(),
                |e| black_box(e.update(black_box(&dz), &h, &r, 0.0)),
                criterion::BatchSize::SmallInput,
            )
        });
    }
    update_bench::<1>(&mut g, "ekf_update_azimuth_1d", [idx::AZ], 0.02);
    update_bench::<3>(
        &mut g,
        "ekf_update_position_3d",
        [idx::LAT, idx::LON, idx::H],
        1e-6,
    );
    update_bench::<5>(
        &mut g,
        "ekf_update_posvel_5d",
        [idx::LAT, idx::LON, idx::H, idx::VE, idx::VN],
        1e-6,
    );
    let fix = GnssFix {
        t_unix: T0,
        lat_deg: 44.2312 + 1e-6,
        lon_deg: -76.486,
        alt_msl_m: Some(95.5),
        alt_hae_m: Some(95.5),
        geoid_sep_m: Some(0.0),
        mode: FixMode::Fix3d,
        quality: 1,
        sats: Some(9),
        hdop: Some(0.9),
        speed_mps: Some(15.6),
        course_deg: Some(40.0),
        heading_deg: None,
        sigma_lat_m: Some(0.8),
        sigma_lon_m: Some(0.8),
        sigma_alt_m: Some(1.5),
    };
    let nav_cfg = NavConfig::default();
    let base = ekf();
    g.bench_function("gnss_update_navigator", |b| {
        b.iter_batched_ref(
            || base.clone(),
            |e| {
                black_box(canav::nav::gnss_update::update(
                    e,
                    &nav_cfg.gnss,
                    canav::nav::gnss_update::Gates {
                        pos3: 0.0,
                        posvel5: 0.0,
                    },
                    &fix,
                    &s,
                ))
            },
            criterion::BatchSize::SmallInput,
        )
    });
    g.finish();
}

fn bench_navigator(c: &mut Criterion) {
    let segments: Vec<_> = (0..10)
        .flat_map(|k| {
            let s = if k % 2 == 0 { 1.0 } else { -1.0 };
            [
                seg(15.0, 0.0, 0.0),
                seg(10.0, 0.5, 0.3 * s),
                seg(20.0, 0.0, 1.5 * s),
                seg(15.0, -0.5, 0.0),
            ]
        })
        .collect();
    let start = Geodetic::from_deg(44.2312, -76.4860, 95.0);
    let d = generate(1, T0, start, 0.5, 15.0, &segments, &SensorSpec::esc_car());
    let span = d.events.last().map_or(0.0, |e| e.t) - d.events[0].t;
    let mut g = c.benchmark_group("navigator_drive");
    g.sample_size(10);
    g.throughput(Throughput::Elements(d.events.len() as u64));
    eprintln!(
        "navigator_drive: {:.0} s simulated, {} events ({} GNSS)",
        span,
        d.events.len(),
        d.events
            .iter()
            .filter(|e| matches!(e.m, Measurement::Gnss(_)))
            .count()
    );
    for system in [SystemKind::RissGnss, SystemKind::MagRissGnss] {
        let cfg = NavConfig {
            system,
            ..NavConfig::default()
        };
        g.bench_function(system.as_str(), |b| {
            b.iter(|| {
                let mut nav = Navigator::new(cfg.clone());
                let mut sols = Vec::with_capacity(16);
                let mut n = 0usize;
                let mut mi = 0;
                for ev in &d.events {
                    if cfg.uses_mag() {
                        while mi < d.mag.len() && d.mag[mi].0 <= ev.t {
                            let (t, a, s) = d.mag[mi];
                            nav.push_azimuth(t, a, s);
                            mi += 1;
                        }
                    }
                    sols.clear();
                    nav.push(ev, &mut sols);
                    n += sols.len();
                }
                black_box(n)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_core, bench_navigator);
criterion_main!(benches);
