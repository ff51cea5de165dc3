//! Yaw-rate conditioning: the sign the car actually uses, the quantization of the signal and
//! what it costs in heading noise, and the standstill statistics behind the initial bias and
//! ZARU (spec §8 #13, #14).
//!
//! **Quantization.** ESC yaw sensors on CAN are coarse: Toyota's KINEMATICS.YAW_RATE has
//! 0.244 °/s steps, more than the whole highway signal of a lane change. The sensor's own noise
//! is below a step, so the output sits on one level for a few tenths of a second and the
//! quantization error e = Q(ω) − ω is neither white nor small: its variance is q²/12 and it is
//! correlated over the dwell time τ_q on a level (≈ 0.3 s measured on the RAV4 drive). Over a
//! window much longer than τ_q it integrates like angle random walk with PSD 2τ_q·q²/12
//! (heading variance grows as 2τ_q·q²/12·T); on the RAV4 that is 0.054 °/√s, three times the
//! default ARW, which matches the spread of 5-s bias estimates on the real drive (0.024 °/s).
//! The step is detected from the data (the smallest step between successive distinct samples,
//! once most steps are integer multiples of it) unless the profile states it.
//!
//! **ZARU without reusing data.** Each zero-angular-rate update uses only the samples since the
//! previous one, so the bias is never "measured" twice from the same samples. A block whose
//! samples never leave one level carries the full quantization uncertainty q/√12 whatever its
//! length (averaging a constant does not remove the error of rounding it); a toggling
//! (dithered) block averages down with its effective number of independent samples
//! duration/τ_q.

use serde::{Deserialize, Serialize};

/// Yaw-rate options.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct YawRateConfig {
    /// Quantization step of the yaw-rate signal, rad/s; `None` = detect it from the data.
    pub quantization_rps: Option<f64>,
    /// Detect the step when it is not configured.
    pub detect_quantization: bool,
    /// Correlation time of the quantization error until it is measured, s. It is then the
    /// time-weighted mean dwell on one level, Σr²/Σr over the runs r (a dithered signal that
    /// toggles every sample has a tiny one; the RAV4's measures 0.28 s; a continuous signal's
    /// is its sample interval: [`YawRate::correlation_s`]).
    pub quantization_correlation_s: f64,
}

impl Default for YawRateConfig {
    fn default() -> Self {
        YawRateConfig {
            quantization_rps: None,
            detect_quantization: true,
            quantization_correlation_s: 0.3,
        }
    }
}

/// Steps needed before a detected quantization is believed.
const MIN_STEPS: u32 = 30;

/// Sign, quantization and standstill statistics of the yaw-rate stream.
#[derive(Debug, Clone, PartialEq)]
pub struct YawRate {
    cfg: YawRateConfig,
    /// Multiplier applied to the decoded signal (−1 after a detected sign error).
    sign: f64,
    last_raw: Option<f64>,
    min_step: f64,
    steps: u32,
    multiples: u32,
    detected_q: Option<f64>,
    /// Start of the current run on one level, and Σr, Σr², count of finished runs.
    run_start: Option<f64>,
    dwell: (f64, f64, u32),
}

/// Runs needed before the measured dwell replaces the configured correlation time.
const MIN_RUNS: u32 = 30;

impl YawRate {
    pub fn new(cfg: YawRateConfig) -> Self {
        YawRate {
            cfg,
            sign: 1.0,
            last_raw: None,
            min_step: f64::INFINITY,
            steps: 0,
            multiples: 0,
            detected_q: None,
            run_start: None,
            dwell: (0.0, 0.0, 0),
        }
    }

    pub fn sign(&self) -> f64 {
        self.sign
    }

    /// Flip the sign applied to the decoded signal (self-calibration found it inverted).
    pub fn flip_sign(&mut self) {
        self.sign = -self.sign;
    }

    /// The quantization step in use, rad/s (configured, else detected).
    pub fn quantization_rps(&self) -> Option<f64> {
        self.cfg
            .quantization_rps
            .filter(|q| q.is_finite() && *q > 0.0)
            .or(self.detected_q)
    }

    /// Condition one decoded sample: returns the signed rate and whether the quantization
    /// estimate changed (the caller then updates the filter's heading noise).
    pub fn push(&mut self, t: f64, raw: f64) -> (f64, bool) {
        let before = (self.quantization_rps(), self.correlation_s());
        if self.cfg.detect_quantization && self.cfg.quantization_rps.is_none() {
            self.detect(raw);
        }
        match (self.last_raw, self.run_start) {
            (Some(prev), Some(t0)) if (raw - prev).abs() > 1e-9 => {
                let r = (t - t0).max(0.0);
                self.dwell.0 += r;
                self.dwell.1 += r * r;
                self.dwell.2 += 1;
                self.run_start = Some(t);
            }
            (_, None) => self.run_start = Some(t),
            _ => {}
        }
        self.last_raw = Some(raw);
        (
            raw * self.sign,
            (self.quantization_rps(), self.correlation_s()) != before,
        )
    }

    fn detect(&mut self, raw: f64) {
        let Some(prev) = self.last_raw else {
            return;
        };
        let d = (raw - prev).abs();
        if d <= 1e-9 {
            return;
        }
        if d < self.min_step * 0.99 {
            // A finer step: recount against it.
            self.min_step = d;
            self.steps = 0;
            self.multiples = 0;
        }
        self.steps += 1;
        let k = d / self.min_step;
        if (k - k.round()).abs() < 0.02 {
            self.multiples += 1;
        }
        // Believed once almost every step is a multiple; a continuous signal never is.
        self.detected_q = (self.steps >= MIN_STEPS && self.multiples * 100 >= self.steps * 95)
            .then_some(self.min_step);
    }

    /// Effective angle-random-walk density, rad/√s: the configured gyro ARW plus the
    /// integrated quantization error (see the module docs).
    pub fn effective_arw(&self, arw_rad_per_sqrt_s: f64) -> f64 {
        let q = self.quantization_rps().unwrap_or(0.0);
        let tau = self.correlation_s().max(0.0);
        (arw_rad_per_sqrt_s.powi(2) + 2.0 * tau * q * q / 12.0).sqrt()
    }

    /// Correlation time of the signal's error, s: the measured time-weighted dwell on one value
    /// once enough runs were seen, else the configured value. The dwell is measured on every
    /// signal, quantized or not: a continuous one changes at every sample, so its dwell is
    /// the sample interval and a ZARU block counts its samples as independent. (Before, the
    /// configured 0.3 s stood for every signal without a detected step: a ZARU block of a
    /// gyro sampled every 10 ms counted one sample in 30, its σ √30 too large, and the
    /// simulated `xbow` drives lost the bias at stops: urban_extended's 10-min outage went
    /// from 14 to 242 m RMSE at 9ce62f8; docs/results.md.)
    pub fn correlation_s(&self) -> f64 {
        let (s1, s2, n) = self.dwell;
        if n >= MIN_RUNS && s1 > 0.0 {
            s2 / s1
        } else {
            self.cfg.quantization_correlation_s
        }
    }
}

/// Standstill bookkeeping for the initial bias (whole standstill) and ZARU (disjoint blocks).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Standstill {
    pub since: Option<f64>,
    pub last_update_t: f64,
    whole: Moments,
    block: Moments,
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Moments {
    sum: f64,
    sum2: f64,
    n: u64,
    t_first: f64,
    t_last: f64,
    min: f64,
    max: f64,
}

impl Moments {
    fn push(&mut self, t: f64, w: f64) {
        if self.n == 0 {
            self.t_first = t;
            self.min = w;
            self.max = w;
        }
        self.t_last = t;
        self.sum += w;
        self.sum2 += w * w;
        self.n += 1;
        self.min = self.min.min(w);
        self.max = self.max.max(w);
    }

    fn mean_std(&self) -> Option<(f64, f64)> {
        (self.n >= 2).then(|| {
            let n = self.n as f64;
            let m = self.sum / n;
            (m, (self.sum2 / n - m * m).max(0.0).sqrt())
        })
    }

    /// Mean and its 1-sigma, honest about quantization and correlation.
    fn mean_sigma(&self, q: Option<f64>, tau_s: f64) -> Option<(f64, f64)> {
        let (m, std) = self.mean_std()?;
        let dur = (self.t_last - self.t_first).max(1e-3);
        let n_eff = (dur / tau_s.max(1e-3)).clamp(1.0, self.n as f64);
        let mut sigma = std / n_eff.sqrt();
        if let Some(q) = q {
            if self.max - self.min < 0.5 * q {
                // One level throughout: rounding error, not noise.
                sigma = sigma.max(q / 12f64.sqrt());
            } else {
                // Dithered: the quantization error averages like noise of variance q²/12.
                sigma = sigma.max(q / 12f64.sqrt() / n_eff.sqrt());
            }
        }
        Some((m, sigma))
    }
}

impl Standstill {
    /// One yaw-rate sample with whether the car is stopped now.
    pub fn sample(&mut self, t: f64, w: f64, stopped: bool) {
        if !stopped {
            self.since = None;
            return;
        }
        if self.since.is_none() {
            *self = Standstill {
                since: Some(t),
                last_update_t: t,
                ..Standstill::default()
            };
        }
        self.whole.push(t, w);
        self.block.push(t, w);
    }

    /// Duration of the current (or last) standstill, s.
    pub fn duration_s(&self) -> f64 {
        self.whole.t_last - self.whole.t_first
    }

    /// Mean yaw rate over the whole standstill and its 1-sigma (initial bias).
    pub fn whole_mean(&self, q: Option<f64>, tau_s: f64) -> Option<(f64, f64)> {
        self.whole.mean_sigma(q, tau_s)
    }

    /// Mean of the samples since the last call, then start a new block (ZARU).
    pub fn take_block(&mut self, q: Option<f64>, tau_s: f64) -> Option<(f64, f64)> {
        let r = self.block.mean_sigma(q, tau_s);
        if r.is_some() {
            self.block = Moments::default();
        }
        r
    }

    /// The yaw sign was flipped: the stored samples change sign with it.
    pub fn flip(&mut self) {
        for m in [&mut self.whole, &mut self.block] {
            m.sum = -m.sum;
            let (a, b) = (-m.max, -m.min);
            m.min = a;
            m.max = b;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detects_toyota_step_and_not_a_continuous_signal() {
        let q = 0.244f64.to_radians();
        let mut y = YawRate::new(YawRateConfig::default());
        for k in 0..400 {
            // Levels −0.072 + k q (the DBC offset −125 °/s makes no level exactly zero),
            // each held for 7 samples of 10 ms.
            let level = ((k / 7) % 5) as f64 - 2.0;
            y.push(k as f64 * 0.01, -0.072f64.to_radians() + level * q);
        }
        let d = y.quantization_rps().expect("step detected");
        assert!((d - q).abs() < 1e-9, "{d} vs {q}");
        let mut c = YawRate::new(YawRateConfig::default());
        for k in 0..400 {
            c.push(k as f64 * 0.01, (k as f64 * 0.37).sin() * 0.01);
        }
        assert_eq!(c.quantization_rps(), None);
        // Runs of 7 samples: the measured dwell is 70 ms (time-weighted, all runs equal).
        assert!(
            (y.correlation_s() - 0.07).abs() < 1e-9,
            "{}",
            y.correlation_s()
        );
        // The effective ARW: 2·τ·q²/12 on top of the configured density.
        let arw = y.effective_arw(3e-4);
        let expect = (9e-8 + 2.0 * 0.07 * q * q / 12.0).sqrt();
        assert!((arw - expect).abs() < 1e-12);
    }

    #[test]
    fn zaru_blocks_are_disjoint_and_a_flat_block_keeps_rounding_error() {
        let q = 0.004;
        let mut s = Standstill::default();
        for k in 0..100 {
            s.sample(k as f64 * 0.01, 0.002, true);
        }
        let (m, sig) = s.take_block(Some(q), 0.3).unwrap();
        assert!((m - 0.002).abs() < 1e-12);
        assert!((sig - q / 12f64.sqrt()).abs() < 1e-12, "{sig}");
        // Nothing new since: no second measurement from the same samples.
        assert!(s.take_block(Some(q), 0.3).is_none());
        // A dithered block averages down.
        for k in 0..300 {
            let w = if k % 2 == 0 { 0.0 } else { q };
            s.sample(1.0 + k as f64 * 0.01, w, true);
        }
        let (m2, sig2) = s.take_block(Some(q), 0.3).unwrap();
        assert!((m2 - q / 2.0).abs() < 1e-3);
        // n_eff = 3 s / 0.3 s = 10 independent samples of std q/2.
        assert!((sig2 - q / 2.0 / 10f64.sqrt()).abs() < 1e-3 * q, "{sig2}");
        assert!(sig2 < q / 12f64.sqrt());
        assert!(s.whole_mean(Some(q), 0.3).is_some());
        // Moving again ends the standstill.
        s.sample(5.0, 0.0, false);
        assert!(s.since.is_none());
    }

    /// A continuous gyro (no step detected) changes at every sample: its correlation time is
    /// the 10 ms sample interval, not the configured 0.3 s, so a ZARU block of white noise
    /// has the σ of a mean of independent samples, std/√n (here from the samples
    /// themselves), instead of √30 times that.
    #[test]
    fn a_continuous_signals_zaru_block_counts_every_sample() {
        let mut y = YawRate::new(YawRateConfig::default());
        let mut st = Standstill::default();
        // Deterministic white-ish noise of a few 0.01 °/s around a 0.3 °/s bias.
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        let mut samples = Vec::new();
        for k in 0..301 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let u = (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            let raw = 0.3f64.to_radians() + 1e-3 * u;
            let t = k as f64 * 0.01;
            let (w, _) = y.push(t, raw);
            st.sample(t, w, true);
            samples.push(w);
        }
        assert_eq!(y.quantization_rps(), None);
        assert!(
            (y.correlation_s() - 0.01).abs() < 1e-9,
            "{}",
            y.correlation_s()
        );
        let n = samples.len() as f64;
        let mean = samples.iter().sum::<f64>() / n;
        let std = (samples.iter().map(|w| (w - mean).powi(2)).sum::<f64>() / n).sqrt();
        let (m, sigma) = st
            .take_block(y.quantization_rps(), y.correlation_s())
            .unwrap();
        assert!((m - mean).abs() < 1e-15);
        // The block spans 3.00 s of 301 samples: n_eff = 300.
        let want = std / 300f64.sqrt();
        assert!((sigma - want).abs() < 1e-9 * want, "{sigma} vs {want}");
        // Its effective ARW is the configured one: no quantization to integrate.
        assert_eq!(y.effective_arw(3e-4), 3e-4);
    }
}
