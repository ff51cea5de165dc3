//! DCT-IDCT de-noising of the magnetometer axes (spec §4.2 stage 1, thesis Eq. 3.4).
//!
//! \[D\] (spec §8 row 19) The transform pair is the orthonormal DCT-II,
//! `y(k) = w(k) Σ x(n) cos(π k (2n+1) / 2N)` with `w(0) = √(1/N)`, `w(k) = √(2/N)`, and its exact
//! inverse DCT-III. Coefficient k corresponds to `f_k = k·f_s/(2N)`, so the low-pass keeps
//! `k ≤ 2N·f_c/f_s` (the lowest 20 % at f_c = 5 Hz, f_s = 50 Hz) and zeroes the rest.
//!
//! The thesis transforms the whole record offline. Online we slide a window of N samples and
//! re-transform it every `hop` samples; each transform contributes only the `hop` samples around
//! the window centre to the output stream, where the implicit even extension of the DCT is far
//! from both edges and the block-edge artefacts vanish. The output stream is therefore continuous
//! (each input sample is output exactly once, from the window in which it is most central) and
//! delayed by `N/2 + hop/2` samples at most (see [`SlidingDct::latency_samples`]).
//!
//! Optional shrinkage \[D\]: the thesis says the DCT "downgrades the coefficients related to quick
//! and sudden changes with high amplitude" (thesis.txt L2360-2364). Inside the kept band, the
//! coefficients above `shrink_from_hz` are hard-thresholded at `shrink_k · σ̂`, where σ̂ is a robust
//! (median / 0.6745) noise estimate from the zeroed band of the same window. White noise has the
//! same σ in every orthonormal coefficient, so σ̂ is unbiased for noise; a spike spreads its energy
//! evenly over all coefficients, so its kept-band share is below the threshold and is removed
//! together with the noise, while the slow vehicle-heading signal (large low-index coefficients)
//! passes untouched.

use std::collections::VecDeque;
use std::sync::Arc;

use rustdct::{DctPlanner, TransformType2And3};

/// Orthonormal DCT-II / DCT-III pair of a fixed length, built on rustdct's unnormalised transforms.
pub struct OrthoDct {
    n: usize,
    plan: Arc<dyn TransformType2And3<f64>>,
    scratch: Vec<f64>,
    w0: f64,
    wk: f64,
}

impl std::fmt::Debug for OrthoDct {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrthoDct").field("n", &self.n).finish()
    }
}

impl Clone for OrthoDct {
    fn clone(&self) -> Self {
        OrthoDct {
            n: self.n,
            plan: Arc::clone(&self.plan),
            scratch: self.scratch.clone(),
            w0: self.w0,
            wk: self.wk,
        }
    }
}

impl OrthoDct {
    /// A transform of length `n` (≥ 2).
    pub fn new(n: usize) -> Self {
        let n = n.max(2);
        let plan = DctPlanner::new().plan_dct2(n);
        let scratch = vec![0.0; plan.get_scratch_len()];
        OrthoDct {
            n,
            plan,
            scratch,
            w0: (1.0 / n as f64).sqrt(),
            wk: (2.0 / n as f64).sqrt(),
        }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        false
    }

    /// In-place orthonormal DCT-II. `x.len()` must equal [`Self::len`].
    pub fn forward(&mut self, x: &mut [f64]) {
        debug_assert_eq!(x.len(), self.n);
        self.plan.process_dct2_with_scratch(x, &mut self.scratch);
        x[0] *= self.w0;
        for v in x[1..].iter_mut() {
            *v *= self.wk;
        }
    }

    /// In-place orthonormal DCT-III (the exact inverse of [`Self::forward`]).
    pub fn inverse(&mut self, y: &mut [f64]) {
        debug_assert_eq!(y.len(), self.n);
        // rustdct's DCT-III computes Z_0/2 + Σ_{k≥1} Z_k cos(·); the orthonormal inverse is
        // w0·y_0 + Σ w_k·y_k cos(·), hence Z_0 = 2·w0·y_0 and Z_k = w_k·y_k.
        y[0] *= 2.0 * self.w0;
        for v in y[1..].iter_mut() {
            *v *= self.wk;
        }
        self.plan.process_dct3_with_scratch(y, &mut self.scratch);
    }
}

/// Parameters of the coefficient processing inside one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPassSpec {
    /// Cut-off, Hz.
    pub cutoff_hz: f64,
    /// Hard-threshold kept coefficients at or above this frequency (None = no shrinkage).
    pub shrink_from_hz: Option<f64>,
    /// Threshold in robust noise sigmas.
    pub shrink_k: f64,
}

/// Low-pass (and optionally shrink) one block in place; returns the robust noise sigma σ̂ of the
/// zeroed band (0 when that band is empty). `scratch` is reused working memory.
pub fn denoise_block(
    dct: &mut OrthoDct,
    x: &mut [f64],
    fs_hz: f64,
    spec: &LowPassSpec,
    scratch: &mut Vec<f64>,
) -> f64 {
    let n = x.len();
    dct.forward(x);
    let keep = keep_index(n, fs_hz, spec.cutoff_hz);
    scratch.clear();
    scratch.extend(x[keep + 1..].iter().map(|v| v.abs()));
    let discarded = scratch;
    let sigma = if discarded.is_empty() {
        0.0
    } else {
        let mid = discarded.len() / 2;
        let (_, median, _) = discarded.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
        *median / 0.6745
    };
    for v in x[keep + 1..].iter_mut() {
        *v = 0.0;
    }
    if let Some(f_shrink) = spec.shrink_from_hz {
        let k0 = ((2.0 * n as f64 * f_shrink / fs_hz).ceil() as usize).max(1);
        let tau = spec.shrink_k * sigma;
        if k0 <= keep && tau > 0.0 {
            for v in x[k0..=keep].iter_mut() {
                if v.abs() < tau {
                    *v = 0.0;
                }
            }
        }
    }
    dct.inverse(x);
    sigma
}

/// Highest kept coefficient index, `floor(2N·f_c/f_s)` clamped to `[1, N−1]`.
pub fn keep_index(n: usize, fs_hz: f64, cutoff_hz: f64) -> usize {
    let k = (2.0 * n as f64 * cutoff_hz / fs_hz).floor();
    if k.is_finite() {
        (k.max(1.0) as usize).min(n.saturating_sub(1).max(1))
    } else {
        n.saturating_sub(1).max(1)
    }
}

/// One de-noised sample, with the payload that entered with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Denoised<P> {
    pub t: f64,
    pub xyz: [f64; 3],
    pub payload: P,
    /// Largest per-axis robust noise sigma of the window this sample came from (sensor units).
    pub noise_sigma: f64,
}

/// Sliding-window DCT-IDCT de-noiser for three axes, carrying a payload (the navigator context of
/// each sample) through the latency so that later stages see the attitude of the sample's own time.
#[derive(Debug, Clone)]
pub struct SlidingDct<P> {
    n: usize,
    hop: usize,
    spec: LowPassSpec,
    dct: OrthoDct,
    ring: VecDeque<(f64, [f64; 3], P)>,
    since_output: usize,
    work: Vec<f64>,
    coef_scratch: Vec<f64>,
    filtered: Vec<[f64; 3]>,
}

impl<P: Copy> SlidingDct<P> {
    /// `n` window length (≥ 4), `hop` samples between transforms (1..=n/2).
    pub fn new(n: usize, hop: usize, spec: LowPassSpec) -> Self {
        let n = n.max(4);
        let hop = hop.clamp(1, n / 2);
        SlidingDct {
            n,
            hop,
            spec,
            dct: OrthoDct::new(n),
            ring: VecDeque::with_capacity(n + 1),
            since_output: 0,
            work: vec![0.0; n],
            coef_scratch: Vec::with_capacity(n),
            filtered: vec![[0.0; 3]; hop],
        }
    }

    /// Index of the first output sample inside the window.
    fn first_out(&self) -> usize {
        self.n / 2 - self.hop / 2
    }

    /// Worst-case delay between a sample's arrival and its output, in samples.
    pub fn latency_samples(&self) -> usize {
        self.n - 1 - self.first_out()
    }

    /// Drop the window (after a time gap: the DCT assumes uniform sampling).
    pub fn reset(&mut self) {
        self.ring.clear();
        self.since_output = 0;
    }

    /// Add a sample; appends the samples that became final to `out`.
    pub fn push(&mut self, t: f64, xyz: [f64; 3], payload: P, out: &mut Vec<Denoised<P>>) {
        self.ring.push_back((t, xyz, payload));
        if self.ring.len() > self.n {
            self.ring.pop_front();
        }
        if self.ring.len() < self.n {
            return;
        }
        self.since_output += 1;
        // The first full window outputs at once; later ones every `hop` samples, so the output
        // blocks [first_out, first_out + hop) tile the stream without gaps or repeats.
        if self.since_output != 1 && self.since_output <= self.hop {
            return;
        }
        self.since_output = 1;
        let span = self.ring[self.n - 1].0 - self.ring[0].0;
        let fs_hz = if span > 0.0 {
            (self.n - 1) as f64 / span
        } else {
            return;
        };
        let c0 = self.first_out();
        let filtered = &mut self.filtered;
        let mut noise_sigma = 0.0f64;
        for axis in 0..3 {
            for (w, s) in self.work.iter_mut().zip(self.ring.iter()) {
                *w = s.1[axis];
            }
            let sigma = denoise_block(
                &mut self.dct,
                &mut self.work,
                fs_hz,
                &self.spec,
                &mut self.coef_scratch,
            );
            noise_sigma = noise_sigma.max(sigma);
            for (i, f) in filtered.iter_mut().enumerate() {
                f[axis] = self.work[c0 + i];
            }
        }
        for (i, f) in self.filtered.iter().copied().enumerate() {
            let (t, _, payload) = self.ring[c0 + i];
            out.push(Denoised {
                t,
                xyz: f,
                payload,
                noise_sigma,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};
    use std::f64::consts::PI;

    /// Direct-sum orthonormal DCT-II (the textbook definition, independent of rustdct).
    fn naive_dct2(x: &[f64]) -> Vec<f64> {
        let n = x.len();
        (0..n)
            .map(|k| {
                let w = if k == 0 {
                    (1.0 / n as f64).sqrt()
                } else {
                    (2.0 / n as f64).sqrt()
                };
                w * x
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v * (PI * k as f64 * (2 * i + 1) as f64 / (2 * n) as f64).cos())
                    .sum::<f64>()
            })
            .collect()
    }

    #[test]
    fn ortho_dct_matches_definition_and_inverts() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let nd = Normal::new(0.0, 1.0).unwrap();
        for n in [8usize, 64, 100] {
            let x: Vec<f64> = (0..n).map(|_| nd.sample(&mut rng)).collect();
            let mut dct = OrthoDct::new(n);
            let mut y = x.clone();
            dct.forward(&mut y);
            for (a, b) in y.iter().zip(naive_dct2(&x)) {
                assert!((a - b).abs() < 1e-10, "{a} vs {b}");
            }
            // Parseval: orthonormal transforms preserve energy.
            let ex: f64 = x.iter().map(|v| v * v).sum();
            let ey: f64 = y.iter().map(|v| v * v).sum();
            assert!((ex - ey).abs() < 1e-9 * ex);
            dct.inverse(&mut y);
            for (a, b) in y.iter().zip(&x) {
                assert!((a - b).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn keep_index_follows_spec() {
        // f_s = 50 Hz, f_c = 5 Hz: keep the lowest 20 %.
        assert_eq!(keep_index(64, 50.0, 5.0), 12);
        assert_eq!(keep_index(128, 50.0, 5.0), 25);
        assert_eq!(keep_index(512, 50.0, 5.0), 102);
        assert_eq!(keep_index(64, 50.0, 100.0), 63);
        assert_eq!(keep_index(64, 50.0, 0.0), 1);
    }

    fn run_stream(
        spec: LowPassSpec,
        n: usize,
        hop: usize,
        x: &[f64],
        fs: f64,
    ) -> Vec<Denoised<usize>> {
        let mut f = SlidingDct::new(n, hop, spec);
        let mut out = Vec::new();
        for (i, v) in x.iter().enumerate() {
            f.push(i as f64 / fs, [*v, 0.0, -*v], i, &mut out);
        }
        out
    }

    const NO_SHRINK: LowPassSpec = LowPassSpec {
        cutoff_hz: 5.0,
        shrink_from_hz: None,
        shrink_k: 3.0,
    };

    #[test]
    fn stream_is_continuous_and_delayed_as_documented() {
        let fs = 50.0;
        let x: Vec<f64> = (0..1000).map(|i| (i as f64 * 0.01).sin()).collect();
        let n = 64;
        let hop = 8;
        let out = run_stream(NO_SHRINK, n, hop, &x, fs);
        // Every sample from index first_out on is emitted exactly once, in order.
        let first = out[0].payload;
        assert_eq!(first, n / 2 - hop / 2);
        for (j, d) in out.iter().enumerate() {
            assert_eq!(d.payload, first + j);
            assert_eq!(d.t, d.payload as f64 / fs);
        }
        let f: SlidingDct<usize> = SlidingDct::new(n, hop, NO_SHRINK);
        assert_eq!(f.latency_samples(), n - 1 - (n / 2 - hop / 2));
        // The last emitted sample is no older than the documented latency.
        let last = out.last().unwrap().payload;
        assert!(x.len() - 1 - last <= f.latency_samples());
    }

    #[test]
    fn white_noise_reduced_by_kept_fraction() {
        // 0.5 Hz sinusoid + white noise. Orthonormal coefficients of white noise all have the
        // same variance, so keeping K+1 of N leaves a residual RMS of σ·√((K+1)/N).
        let fs = 50.0;
        let sigma = 0.2;
        let n = 64;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let nd = Normal::new(0.0, sigma).unwrap();
        let clean: Vec<f64> = (0..20_000)
            .map(|i| 10.0 * (2.0 * PI * 0.5 * i as f64 / fs).sin())
            .collect();
        let noisy: Vec<f64> = clean.iter().map(|c| c + nd.sample(&mut rng)).collect();
        let out = run_stream(NO_SHRINK, n, 8, &noisy, fs);
        let rms = (out
            .iter()
            .map(|d| (d.xyz[0] - clean[d.payload]).powi(2))
            .sum::<f64>()
            / out.len() as f64)
            .sqrt();
        let expected = sigma * ((keep_index(n, fs, 5.0) + 1) as f64 / n as f64).sqrt();
        assert!(
            (rms / expected - 1.0).abs() < 0.08,
            "residual {rms:.4}, expected {expected:.4}"
        );
        assert!(rms < 0.5 * sigma);
        // The noise estimate of the zeroed band recovers σ.
        let s_hat = out.iter().map(|d| d.noise_sigma).sum::<f64>() / out.len() as f64;
        assert!((s_hat / sigma - 1.0).abs() < 0.15, "σ̂ {s_hat}");
    }

    #[test]
    fn low_frequency_signal_passes_within_one_percent() {
        let fs = 50.0;
        // Block-DCT leakage grows towards the cut-off (a non-periodic segment's spectrum decays
        // like 1/k²): < 1 % up to 1 Hz, a few % at 2 Hz with N = 64.
        for (f_sig, tol) in [(0.05, 0.1), (0.5, 0.1), (1.0, 0.1), (2.0, 0.3)] {
            let clean: Vec<f64> = (0..3000)
                .map(|i| 20.0 + 10.0 * (2.0 * PI * f_sig * i as f64 / fs).cos())
                .collect();
            let out = run_stream(NO_SHRINK, 64, 8, &clean, fs);
            let max_err = out
                .iter()
                .map(|d| (d.xyz[0] - clean[d.payload]).abs())
                .fold(0.0, f64::max);
            // Errors relative to the amplitude 10.
            assert!(max_err < tol, "f = {f_sig} Hz: max error {max_err}");
            // The z axis (−x) is filtered identically.
            assert!(out.iter().all(|d| (d.xyz[2] + d.xyz[0]).abs() < 1e-9));
        }
    }

    #[test]
    fn spike_is_attenuated_and_shrinkage_removes_more() {
        let fs = 50.0;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let nd = Normal::new(0.0, 0.05).unwrap();
        let spike_at = 500;
        let spike = 10.0;
        let x: Vec<f64> = (0..1000)
            .map(|i| {
                let base = 5.0 * (2.0 * PI * 0.2 * i as f64 / fs).sin() + nd.sample(&mut rng);
                if i == spike_at {
                    base + spike
                } else {
                    base
                }
            })
            .collect();
        let clean = |i: usize| 5.0 * (2.0 * PI * 0.2 * i as f64 / fs).sin();
        let peak = |out: &[Denoised<usize>]| {
            out.iter()
                .filter(|d| d.payload.abs_diff(spike_at) < 40)
                .map(|d| (d.xyz[0] - clean(d.payload)).abs())
                .fold(0.0, f64::max)
        };
        let plain = peak(&run_stream(NO_SHRINK, 64, 8, &x, fs));
        // Low-pass alone keeps (K+1)/N ≈ 20 % of a unit impulse at its peak.
        assert!(plain < 0.3 * spike, "plain peak {plain}");
        let shrunk = peak(&run_stream(
            LowPassSpec {
                cutoff_hz: 5.0,
                shrink_from_hz: Some(1.0),
                shrink_k: 3.0,
            },
            64,
            8,
            &x,
            fs,
        ));
        assert!(shrunk < 0.1 * spike, "shrunk peak {shrunk}");
        assert!(shrunk < 0.6 * plain);
    }
}
