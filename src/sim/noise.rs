//! Random-process building blocks of the error models: seeded independent streams, white
//! Gaussian noise, first-order Gauss-Markov processes (exact discretization, spec §3.4 [T-fix])
//! and quantization.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;
use rand_distr::StandardNormal;

/// Independent random stream `stream` of a scenario seed: changing one sensor's parameters
/// never changes another sensor's noise.
pub fn stream(seed: u64, stream: u64) -> ChaCha20Rng {
    let mut r = ChaCha20Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// One standard-normal draw.
pub fn gauss(rng: &mut ChaCha20Rng) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

/// First-order Gauss-Markov process x_k = e^{−Δt/τ} x_{k−1} + σ √(1 − e^{−2Δt/τ}) w_k,
/// started from its stationary distribution.
#[derive(Debug, Clone)]
pub struct GaussMarkov {
    pub x: f64,
    phi: f64,
    drive: f64,
}

impl GaussMarkov {
    pub fn new(sigma: f64, tau_s: f64, dt_s: f64, rng: &mut ChaCha20Rng) -> Self {
        let phi = if tau_s > 0.0 {
            (-dt_s / tau_s).exp()
        } else {
            0.0
        };
        let drive = sigma * (1.0 - phi * phi).max(0.0).sqrt();
        Self {
            x: sigma * gauss(rng),
            phi,
            drive,
        }
    }

    pub fn step(&mut self, rng: &mut ChaCha20Rng) -> f64 {
        self.x = self.phi * self.x + self.drive * gauss(rng);
        self.x
    }
}

/// Rounds to the nearest multiple of `q` (no-op for q ≤ 0).
pub fn quantize(x: f64, q: f64) -> f64 {
    if q > 0.0 {
        (x / q).round() * q
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_markov_has_its_stationary_variance_and_correlation() {
        let mut rng = stream(7, 0);
        let (sigma, tau, dt) = (2.0, 10.0, 0.1);
        let mut gm = GaussMarkov::new(sigma, tau, dt, &mut rng);
        let n = 400_000;
        let mut xs = Vec::with_capacity(n);
        for _ in 0..n {
            xs.push(gm.step(&mut rng));
        }
        let var = xs.iter().map(|x| x * x).sum::<f64>() / n as f64;
        assert!((var.sqrt() - sigma).abs() < 0.1, "sigma {}", var.sqrt());
        // Autocorrelation at lag τ should be e^{-1}.
        let lag = (tau / dt) as usize;
        let c = xs.iter().zip(&xs[lag..]).map(|(a, b)| a * b).sum::<f64>() / (n - lag) as f64 / var;
        assert!((c - (-1.0f64).exp()).abs() < 0.05, "corr {c}");
    }

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<f64> = (0..5).map(|_| gauss(&mut stream(1, 3))).collect();
        let b: Vec<f64> = (0..5).map(|_| gauss(&mut stream(1, 3))).collect();
        assert_eq!(a, b);
        assert_ne!(gauss(&mut stream(1, 3)), gauss(&mut stream(1, 4)));
    }

    #[test]
    fn quantize_rounds_to_step() {
        assert_eq!(quantize(0.26, 0.25), 0.25);
        assert_eq!(quantize(-0.38, 0.25), -0.5);
        assert_eq!(quantize(1.2345, 0.0), 1.2345);
    }
}
