//! DCT-IDCT de-noising of one track's range series (spec §5.2 step 2, thesis L3714-3750) and
//! the range rate taken from the de-noised series (spec §8 row 23).
//!
//! The thesis low-passes its (time × range-bin) RSS image with a 2-D DCT; an object-list radar
//! has already extracted the range, so the same operation becomes a 1-D DCT low-pass along time
//! of each track's range (the option the spec names). \[D\] Online, the window is the last `N`
//! cycles, transformed with the orthonormal DCT-II of [`crate::nav::mag::dct::OrthoDct`]
//! (rustdct), the coefficients above `keep_fraction · N` zeroed, and transformed back with the
//! DCT-III. The DCT's implicit even extension flattens a ramp at the window edges (a closing
//! range is a ramp), which would bias the newest sample and its slope; the least-squares line
//! of the window is therefore removed before the transform and added back after it, so the DCT
//! only sees the zero-mean, edge-friendly residual.
//!
//! The relative speed is the slope of a least-squares line through the last `rate_window_s` of
//! the de-noised ranges (the thesis's radar ran in distance mode and gave no Doppler).

use std::collections::{HashMap, VecDeque};

use crate::nav::mag::dct::OrthoDct;

/// Window and cut-off of the de-noiser.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DenoiseConfig {
    /// Sliding-window length N, cycles.
    pub window_cycles: usize,
    /// Fraction of the DCT coefficients kept (spec §5.2: ρ = 0.2).
    pub keep_fraction: f64,
    /// Fewest samples before a de-noised value is produced.
    pub min_cycles: usize,
    /// Span of the line fit that gives the range rate, s (spec §8 row 23: 1 s).
    pub rate_window_s: f64,
}

impl Default for DenoiseConfig {
    fn default() -> Self {
        Self {
            // 2 s at 20 Hz.
            window_cycles: 40,
            keep_fraction: 0.2,
            min_cycles: 10,
            rate_window_s: 1.0,
        }
    }
}

/// Least-squares line through (t, y): (value at `t_eval`, slope). `None` for fewer than two
/// distinct times.
pub fn line_fit(t: &[f64], y: &[f64], t_eval: f64) -> Option<(f64, f64)> {
    let n = t.len().min(y.len());
    if n < 2 {
        return None;
    }
    let tm = t[..n].iter().sum::<f64>() / n as f64;
    let ym = y[..n].iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for i in 0..n {
        sxy += (t[i] - tm) * (y[i] - ym);
        sxx += (t[i] - tm) * (t[i] - tm);
    }
    if sxx <= 1e-12 || !sxx.is_finite() {
        return None;
    }
    let b = sxy / sxx;
    Some((ym + b * (t_eval - tm), b))
}

/// Plans of the orthonormal DCT, one per window length (tracks start with short windows).
#[derive(Debug, Default, Clone)]
pub struct DctBank {
    plans: HashMap<usize, OrthoDct>,
}

impl DctBank {
    /// Low-passes `x` in place: orthonormal DCT-II, zero the coefficients with index above
    /// `keep_fraction · len`, DCT-III. Keeps at least the DC term.
    pub fn lowpass(&mut self, x: &mut [f64], keep_fraction: f64) {
        let n = x.len();
        if n < 2 {
            return;
        }
        let dct = self.plans.entry(n).or_insert_with(|| OrthoDct::new(n));
        dct.forward(x);
        let keep = ((keep_fraction.clamp(0.0, 1.0) * n as f64).floor() as usize).max(1);
        for v in x.iter_mut().skip(keep) {
            *v = 0.0;
        }
        dct.inverse(x);
    }

    /// De-noises the series `(t, r)`: removes the least-squares line, low-passes the residual,
    /// adds the line back. Returns the de-noised series (same length).
    pub fn denoise_detrended(&mut self, t: &[f64], r: &[f64], keep_fraction: f64) -> Vec<f64> {
        let n = t.len().min(r.len());
        let t_last = t.get(n.wrapping_sub(1)).copied().unwrap_or(0.0);
        let Some((r_last, slope)) = line_fit(&t[..n], &r[..n], t_last) else {
            return r[..n].to_vec();
        };
        let line = |ti: f64| r_last + slope * (ti - t_last);
        let mut res: Vec<f64> = (0..n).map(|i| r[i] - line(t[i])).collect();
        self.lowpass(&mut res, keep_fraction);
        (0..n).map(|i| res[i] + line(t[i])).collect()
    }
}

/// One track's recent ranges and their de-noised estimate.
#[derive(Debug, Clone, Default)]
pub struct RangeSeries {
    t: VecDeque<f64>,
    r: VecDeque<f64>,
}

/// The de-noised range of the newest cycle and the range rate (m/s, + = opening).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothed {
    pub range_m: f64,
    pub rate_mps: f64,
}

impl RangeSeries {
    pub fn len(&self) -> usize {
        self.r.len()
    }

    pub fn is_empty(&self) -> bool {
        self.r.is_empty()
    }

    pub fn clear(&mut self) {
        self.t.clear();
        self.r.clear();
    }

    /// Newest raw sample.
    pub fn last(&self) -> Option<(f64, f64)> {
        Some((*self.t.back()?, *self.r.back()?))
    }

    /// Appends a cycle (times must increase; an older or equal time restarts the series).
    pub fn push(&mut self, cfg: &DenoiseConfig, t: f64, range_m: f64) {
        if self.t.back().is_some_and(|&tl| t <= tl) {
            self.clear();
        }
        if self.r.len() >= cfg.window_cycles.max(2) {
            self.t.pop_front();
            self.r.pop_front();
        }
        self.t.push_back(t);
        self.r.push_back(range_m);
    }

    /// De-noised newest range and its rate, once `min_cycles` samples are in.
    pub fn smoothed(&self, cfg: &DenoiseConfig, bank: &mut DctBank) -> Option<Smoothed> {
        if self.r.len() < cfg.min_cycles.max(3) {
            return None;
        }
        let t: Vec<f64> = self.t.iter().copied().collect();
        let r: Vec<f64> = self.r.iter().copied().collect();
        let d = bank.denoise_detrended(&t, &r, cfg.keep_fraction);
        let t_last = *t.last()?;
        let from = t.partition_point(|&ti| ti < t_last - cfg.rate_window_s);
        let from = from.min(t.len().saturating_sub(3));
        let (range_m, rate_mps) = line_fit(&t[from..], &d[from..], t_last)?;
        Some(Smoothed { range_m, rate_mps })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn gauss(rng: &mut ChaCha8Rng) -> f64 {
        // Box-Muller.
        let u1: f64 = rng.gen_range(1e-12..1.0);
        let u2: f64 = rng.gen_range(0.0..1.0);
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    #[test]
    fn lowpass_keeps_a_slow_cosine_and_removes_white_noise() {
        // x = cos(π·3(2n+1)/2N) is DCT basis vector 3 exactly: kept untouched at ρ = 0.2
        // (N = 64 keeps 12 coefficients); white noise of σ keeps only its 12/64 share of the
        // energy, so the residual noise σ·√(12/64) ≈ 0.43σ.
        let n = 64;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let clean: Vec<f64> = (0..n)
            .map(|i| 2.0 * (std::f64::consts::PI * 3.0 * (2 * i + 1) as f64 / (2 * n) as f64).cos())
            .collect();
        let mut bank = DctBank::default();
        let mut c = clean.clone();
        bank.lowpass(&mut c, 0.2);
        let err0 = c
            .iter()
            .zip(&clean)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err0 < 1e-12, "basis vector altered by {err0}");
        let (mut e_in, mut e_out) = (0.0, 0.0);
        for trial in 0..200 {
            let noise: Vec<f64> = (0..n).map(|_| 0.5 * gauss(&mut rng)).collect();
            let mut x: Vec<f64> = clean.iter().zip(&noise).map(|(a, b)| a + b).collect();
            bank.lowpass(&mut x, 0.2);
            let _ = trial;
            e_in += noise.iter().map(|v| v * v).sum::<f64>();
            e_out += x
                .iter()
                .zip(&clean)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>();
        }
        let ratio = (e_out / e_in).sqrt();
        let expect = (12.0f64 / 64.0).sqrt();
        assert!(
            (ratio - expect).abs() < 0.03,
            "noise ratio {ratio}, expected {expect}"
        );
    }

    #[test]
    fn detrended_denoising_gives_the_closing_speed_of_a_noisy_ramp() {
        // A lead closing at 1.5 m/s from 30 m, 20 Hz, 0.3 m range noise. The 1 s slope of raw
        // samples has σ = 0.3·√(12/(n³−n))·20 ≈ 0.22 m/s (n = 21); the de-noised one must be
        // unbiased and no worse, and the newest de-noised range far less noisy than a raw one.
        let cfg = DenoiseConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut bank = DctBank::default();
        let mut s = RangeSeries::default();
        let (mut bias, mut sq, mut sq_raw, mut sq_r, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..2000 {
            let t = i as f64 * 0.05;
            s.push(&cfg, t, 30.0 - 1.5 * t + 0.3 * gauss(&mut rng));
            if i >= 40 {
                let sm = s.smoothed(&cfg, &mut bank).unwrap();
                let e = sm.rate_mps + 1.5;
                bias += e;
                sq += e * e;
                let tt: Vec<f64> = s.t.iter().copied().skip(19).collect();
                let rr: Vec<f64> = s.r.iter().copied().skip(19).collect();
                let raw = line_fit(&tt, &rr, t).unwrap().1 + 1.5;
                sq_raw += raw * raw;
                n += 1.0;
                sq_r += (sm.range_m - (30.0 - 1.5 * t)).powi(2);
            }
        }
        let (bias, rms, rms_raw) = (bias / n, (sq / n).sqrt(), (sq_raw / n).sqrt());
        let rms_r = (sq_r / n).sqrt();
        eprintln!("rate bias {bias} rms {rms} raw {rms_raw}; newest range rms {rms_r}");
        assert!(bias.abs() < 0.02, "rate bias {bias}");
        assert!((rms_raw - 0.216).abs() < 0.03, "raw slope rms {rms_raw}");
        assert!(rms < rms_raw, "de-noised {rms} vs raw {rms_raw}");
        assert!(rms_r < 0.5 * 0.3, "newest range rms {rms_r}");
    }

    #[test]
    fn short_or_degenerate_series_give_nothing_and_do_not_panic() {
        let cfg = DenoiseConfig::default();
        let mut bank = DctBank::default();
        let mut s = RangeSeries::default();
        assert!(s.smoothed(&cfg, &mut bank).is_none());
        for i in 0..5 {
            s.push(&cfg, i as f64, 10.0);
        }
        assert!(s.smoothed(&cfg, &mut bank).is_none());
        // Time going backwards restarts the series.
        s.push(&cfg, 0.0, 10.0);
        assert_eq!(s.len(), 1);
        assert!(line_fit(&[1.0, 1.0], &[2.0, 3.0], 1.0).is_none());
        let mut one = [5.0];
        bank.lowpass(&mut one, 0.2);
        assert_eq!(one, [5.0]);
    }
}
