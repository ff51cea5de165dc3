//! FOS fit time against a naive forward selection that refits least squares (QR) for every
//! candidate at every step, on N = 1000 samples of Eq. 5.23 with 100 % noise, 10 terms, the
//! noise stopping rule off so both do the same amount of selection. Two candidate sets: the
//! second-order NARX sets with (l, k) = (6, 6) → 91 candidates and (21, 22) → 990 candidates.
//! Before timing, the bench checks that both select the same terms and prints the ratio of
//! median times; it also writes the data and canav's times to target/fos-bench/ for
//! `bench/fos/compare.sh` (the SysIdentPy comparison).

use std::hint::black_box;
use std::time::Instant;

use canav::nav::fos::naive::naive_forward_selection;
use canav::nav::fos::narx_sim::eq_5_23;
use canav::nav::fos::{fos_search, CandidateSpec, FosOptions};
use criterion::{criterion_group, criterion_main, Criterion};

const N: usize = 1000;
const TERMS: usize = 10;

fn median_secs(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn bench(c: &mut Criterion) {
    let data = eq_5_23(N, 100.0, 2024);
    let out_dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/fos-bench");
    std::fs::create_dir_all(&out_dir).expect("target/fos-bench");
    let mut csv = String::from("x,y\n");
    for (x, y) in data.x.iter().zip(&data.y) {
        csv.push_str(&format!("{x:.17e},{y:.17e}\n"));
    }
    std::fs::write(out_dir.join("eq523_pp100_n1000.csv"), csv).expect("write csv");
    let opts = FosOptions {
        max_terms: TERMS,
        mse_ratio_threshold: None,
        noise_factor: None,
        // As FROLS, so the SysIdentPy comparison does the same selection.
        force_constant: false,
        ..FosOptions::default()
    };
    let mut times = Vec::new();
    let mut g = c.benchmark_group("fos");
    g.sample_size(10);
    for (l, k) in [(6usize, 6usize), (21, 22)] {
        let cands = CandidateSpec::narx(l, k, 2).terms();
        let nc = cands.len();
        let fit = fos_search(&cands, &[&data.x], &data.y, 0..N, &opts).expect("fos");
        let fos_sel: Vec<usize> = fit.steps.iter().map(|s| s.candidate).collect();
        let naive_sel = naive_forward_selection(&cands, &[&data.x], &data.y, 0..N, TERMS, false);
        assert_eq!(
            fos_sel, naive_sel,
            "FOS and naive selection differ ({nc} candidates)"
        );
        let t_fos = median_secs(15, || {
            black_box(fos_search(&cands, &[&data.x], &data.y, 0..N, &opts).expect("fos"));
        });
        let t_naive = median_secs(3, || {
            black_box(naive_forward_selection(
                &cands,
                &[&data.x],
                &data.y,
                0..N,
                TERMS,
                false,
            ));
        });
        eprintln!(
            "fos: N={N}, {nc} candidates, {TERMS} terms (same terms: yes): FOS {:.3} ms, naive {:.1} ms, naive/FOS = {:.0}x",
            t_fos * 1e3,
            t_naive * 1e3,
            t_naive / t_fos
        );
        times.push(format!(
            "{{\"xlag\":{l},\"ylag\":{k},\"candidates\":{nc},\"terms\":{TERMS},\"fos_s\":{t_fos:e},\"naive_s\":{t_naive:e},\"selected\":{:?}}}",
            fit.model.term_strings()
        ));
        g.bench_function(format!("fos/{nc}-candidates"), |b| {
            b.iter(|| fos_search(black_box(&cands), &[&data.x], &data.y, 0..N, &opts).expect("fos"))
        });
        g.bench_function(format!("naive/{nc}-candidates"), |b| {
            b.iter(|| {
                naive_forward_selection(black_box(&cands), &[&data.x], &data.y, 0..N, TERMS, false)
            })
        });
    }
    g.finish();
    std::fs::write(
        out_dir.join("canav_times.json"),
        format!("[{}]\n", times.join(",\n")),
    )
    .expect("write times");
}

criterion_group!(benches, bench);
criterion_main!(benches);
