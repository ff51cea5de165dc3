//! Closed-loop error-state EKF on the 3D-RISS (spec §3): state layout, F (§3.3), Gauss–Markov
//! discretization and Q (§3.4, §3.9), a generic gated Joseph-form update (§3.6) and the
//! covariance bookkeeping. Measurement construction lives with the navigator; feedback of the
//! estimate into the mechanization is [`Ekf::take_correction`] (§3.7).
//!
//! Sign convention (spec §3.1): δx = estimate − truth, innovation δz = x_RISS − x_meas, and the
//! correction is x ← x − δx̂.
//!
//! Two error models share one fixed 10-state layout (no allocation, one `SMatrix` size):
//! - [`ErrorModel::Thesis9`]: the thesis's 9 states with F exactly as the §3.3 table; the
//!   extra states (odometer and gyro scale) are frozen at zero variance, so the filter is the
//!   9-state one.
//! - [`ErrorModel::Extended`] \[D\]: adds δk (odometer scale error, v_est = v_true(1 + δk)), δs_g
//!   (yaw-rate scale error, ω_est = ω_true(1 + δs_g); ESC yaw sensors are specified to a few
//!   percent, which in a 90° turn is several degrees of heading), and
//!   treats the velocity errors caused by δA and δk *algebraically*: the RISS recomputes
//!   velocity from the odometer every epoch, so its true velocity error is
//!   `v·δk + [v_N, −v_E, 0]·δA + δv_residual`. In the thesis model δA reaches velocity only
//!   through a_od (zero at constant speed), which leaves heading unobservable from GNSS velocity
//!   on a straight road; in the extended model GNSS velocity observes δA and δk directly, and the
//!   position rows integrate the same algebraic terms. The δv states are frozen (zero variance):
//!   a velocity error the closed loop "corrects" for one epoch reappears at the next, because
//!   velocity is recomputed from the odometer, so a δv state would be reset without its cause
//!   being removed — measured on simulated decelerations, that inconsistency flips the sign of
//!   the heading gain and the filter diverges. Odometer speed noise enters as position process
//!   noise instead. δa_od, which the mechanization uses only for pitch (Eq. 2.5), couples
//!   through the pitch error into the height rate instead of integrating into velocity.
//!
//! **Lower-rate covariance propagation \[D\]** (`[ekf] covariance_interval_s`, the usual INS
//! trade-off). The mechanization integrates every yaw-rate sample; the error-state time update
//! x ← Φx, P ← ΦPΦᵀ + Q may instead run once per accumulated interval ΔT = Σδt_k, with
//! Φ = I + F·ΔT (F at the latest mechanized state) and Q(ΔT) of [`Ekf::process_noise`] (the
//! random walks linear in ΔT, the Gauss–Markov terms exact). Against the product of the
//! per-sample transitions the error is O((FΔT)²) per interval (the F²ΔT²/2 term of e^{FΔT},
//! e.g. the position error a heading error of rate δb_z builds up, ½·v·δb_z·ΔT², lags by
//! ΔT/2) plus the change of F over ΔT; F's time constants are the Gauss–Markov ones (100 s,
//! 300 s) and the heading/position coupling v/R, so at ΔT ≤ 0.1 s both are small against what
//! the measurements correct at 10 Hz. Anything that reads or writes the covariance or the
//! error state first brings them to the current time ([`Ekf::flush`]): `x` and `p` are private,
//! and every method that touches them flushes, so no caller can see a stale P. ΔT = 0 runs
//! the update at every sample, bit for bit as before.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use super::earth::{r_m, r_n};
use super::riss::RissState;

mod discrete;
mod joseph;
mod propagate;

/// Number of error states in the shared layout.
pub const N: usize = 12;
pub type StateVec = SVector<f64, N>;
pub type StateMat = SMatrix<f64, N, N>;

/// State indices (spec §3.1; `SCALE` and `GSCALE` are the extended model's odometer and
/// gyro scale errors).
pub mod idx {
    pub const LAT: usize = 0;
    pub const LON: usize = 1;
    pub const H: usize = 2;
    pub const VE: usize = 3;
    pub const VN: usize = 4;
    pub const VU: usize = 5;
    pub const AZ: usize = 6;
    pub const AOD: usize = 7;
    pub const BZ: usize = 8;
    pub const SCALE: usize = 9;
    pub const GSCALE: usize = 10;
    /// Slowly varying magnetic-azimuth error (Gauss–Markov), a measurement-error state.
    pub const MAG: usize = 11;
}

/// Which error model the filter runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ErrorModel {
    /// The thesis's 9-state model (reference).
    Thesis9,
    /// 9 states + odometer and gyro scale, algebraic velocity errors \[D\].
    #[default]
    Extended,
}

/// Process-noise and Gauss–Markov parameters (spec §3.4, §3.9 \[D\]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProcessNoise {
    /// Gyro angle random walk on δA, rad/√s. \[D\] The thesis puts no noise on δA (spec §8 #8);
    /// 0 reproduces that.
    pub gyro_arw_rad_per_sqrt_s: f64,
    /// GM gyro drift σ_z, rad/s, and correlation time 1/β_z, s.
    pub gyro_gm_sigma_rps: f64,
    pub gyro_gm_tau_s: f64,
    /// GM odometer-acceleration error σ_od, m/s², and correlation time 1/γ_od, s.
    pub aod_gm_sigma_mps2: f64,
    pub aod_gm_tau_s: f64,
    /// Odometer speed noise on δv (random-walk PSD), m/s/√s. \[D\] 0 = thesis-literal.
    pub velocity_noise_mps_per_sqrt_s: f64,
    /// Odometer scale random walk (extended model), 1/√s.
    pub odo_scale_rw_per_sqrt_s: f64,
    /// Yaw-rate scale random walk (extended model), 1/√s.
    pub gyro_scale_rw_per_sqrt_s: f64,
    /// Tiny horizontal position random walk, m/√s, that keeps P well conditioned.
    pub position_noise_m_per_sqrt_s: f64,
    /// Correlated part of the magnetic-azimuth error (spec §3.5 (b), Eq. 3.15, augmented as a
    /// state \[D\]): σ in rad and correlation time in s. Residual calibration errors depend on
    /// heading and local disturbances on place, so the error persists for tens of seconds; a
    /// filter that treats it as white over-trusts 1 Hz azimuths. σ = 0 (default, the thesis's
    /// choice: σ²_Amag in R only) disables the state. Measured on the simulated urban drive with
    /// 3° white + 1° (20 s) magnetic error: σ = 2°, τ = 30 s makes the magnetometer harmless in
    /// 60 s outages (0.59 vs 0.60 m average RMSE without it, 0.73 m with the white model) but
    /// trusts it less over 10 min (14.5 m vs 4.5 m RMSE), so it is off by default.
    pub mag_gm_sigma_rad: f64,
    pub mag_gm_tau_s: f64,
}

impl Default for ProcessNoise {
    fn default() -> Self {
        ProcessNoise {
            gyro_arw_rad_per_sqrt_s: 3.0e-4,
            gyro_gm_sigma_rps: 0.01f64.to_radians(),
            gyro_gm_tau_s: 300.0,
            aod_gm_sigma_mps2: 0.05,
            aod_gm_tau_s: 100.0,
            velocity_noise_mps_per_sqrt_s: 0.02,
            odo_scale_rw_per_sqrt_s: 2.0e-5,
            gyro_scale_rw_per_sqrt_s: 1.0e-5,
            position_noise_m_per_sqrt_s: 0.01,
            mag_gm_sigma_rad: 0.0,
            mag_gm_tau_s: 30.0,
        }
    }
}

/// Outcome of one gated update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// Applied; normalized innovation squared.
    Accepted { nis: f64 },
    /// Failed the chi-square gate.
    Rejected { nis: f64 },
    /// Non-finite input or a singular innovation covariance.
    Invalid,
}

/// Filter settings that are not error-model parameters (`[ekf]` of the navigator config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct EkfConfig {
    /// Covariance propagation interval ΔT, s (module doc): the time update of P and δx runs
    /// once per ΔT of accumulated mechanization epochs, and whenever something reads or
    /// updates them; 0 = at every yaw-rate sample. Unset: [`EkfConfig::interval_s`].
    pub covariance_interval_s: Option<f64>,
}

impl EkfConfig {
    /// ΔT in use for `model`: the configured one, else 0.05 s for the extended model and 0 for
    /// the thesis's 9-state model.
    ///
    /// 0.05 s is half the 10 Hz GNSS and output interval: on the 31-min simulated drive the
    /// time update runs ≈ 59 k instead of 186 k times (replay instructions −11 %) and the
    /// outage errors are equal to 0.1 mm; on the real RAV4 drive the outages stay
    /// within the spread that µs-level clock seeds give at ΔT = 0 (docs/performance.md,
    /// "Tenth round"). The thesis's 9-state model keeps the thesis's own per-sample scheme:
    /// its gyro-bias estimate is chaotic on `nav_drives::gyro_bias_and_odometer_scale_converge`
    /// (it ends 0.030 °/s off per sample, but 0.122 or −0.324 °/s with the Gauss–Markov σ of
    /// the bias 1 % lower or higher), so any change of schedule moves it like such a
    /// perturbation (−0.307, 0.120, 0.034 °/s at ΔT = 0.03, 0.05, 0.1 s); the extended
    /// model's ends −0.0013 °/s at every one of these ΔT.
    pub fn interval_s(&self, model: ErrorModel) -> f64 {
        self.covariance_interval_s.unwrap_or(match model {
            ErrorModel::Extended => 0.05,
            ErrorModel::Thesis9 => 0.0,
        })
    }
}

/// The error-state filter. The estimate and covariance are private: every accessor brings them
/// to the current time first (module doc, lower-rate propagation).
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf {
    model: ErrorModel,
    /// States held at zero variance (the model's, plus any frozen by the caller).
    frozen: [bool; N],
    noise: ProcessNoise,
    /// Error-state estimate (zero after every feedback in closed loop), at `t − pending_dt`.
    x: StateVec,
    /// Its covariance, at the same time as `x`.
    p: StateMat,
    /// Covariance propagation interval ΔT, s (0 = every epoch).
    interval_s: f64,
    /// Mechanization time not yet propagated into `x` and `p`, s, and the latest mechanized
    /// state, at which F and Q of the pending interval are evaluated.
    pending_dt: f64,
    pending_state: RissState,
    /// Where the model's Φ can be nonzero (the time update's sums run over it).
    pattern: propagate::Pattern,
}

/// Continuous-time F (spec §3.3) at the mechanization state `s` (its entries are
/// [`discrete::f_entries`]).
pub fn f_matrix(s: &RissState, model: ErrorModel, noise: &ProcessNoise) -> StateMat {
    let mut f = StateMat::zeros();
    discrete::f_entries(s, model, noise, &discrete::Geo::at(s), |i, j, v| {
        f[(i, j)] = v
    });
    f
}

impl ErrorModel {
    /// States held at zero variance in this model.
    pub fn frozen(self) -> &'static [usize] {
        match self {
            ErrorModel::Thesis9 => &[idx::SCALE, idx::GSCALE, idx::MAG],
            ErrorModel::Extended => &[idx::VE, idx::VN, idx::VU],
        }
    }

    /// Number of active error states.
    pub fn active_states(self) -> usize {
        N - self.frozen().len()
    }
}

impl Ekf {
    pub fn new(model: ErrorModel, noise: ProcessNoise, p0_diag: &[f64; N]) -> Self {
        let mut p = StateMat::zeros();
        for i in 0..N {
            p[(i, i)] = p0_diag[i];
        }
        let mut frozen = [false; N];
        for &i in model.frozen() {
            frozen[i] = true;
        }
        if noise.mag_gm_sigma_rad.is_nan() || noise.mag_gm_sigma_rad <= 0.0 {
            frozen[idx::MAG] = true;
        }
        for i in 0..N {
            if frozen[i] {
                p[(i, i)] = 0.0;
            }
        }
        Ekf {
            model,
            frozen,
            noise,
            x: StateVec::zeros(),
            p,
            interval_s: 0.0,
            pending_dt: 0.0,
            pending_state: RissState::default(),
            pattern: propagate::Pattern::of(model),
        }
    }

    /// The same filter with covariance propagation interval ΔT = `s` seconds (non-finite or
    /// negative = 0, every epoch).
    pub fn with_covariance_interval(mut self, s: f64) -> Self {
        self.flush();
        self.interval_s = if s.is_finite() { s.max(0.0) } else { 0.0 };
        self
    }

    pub fn model(&self) -> ErrorModel {
        self.model
    }

    pub fn noise(&self) -> &ProcessNoise {
        &self.noise
    }

    /// States held at zero variance.
    pub fn frozen(&self) -> &[bool; N] {
        &self.frozen
    }

    /// Change the heading noise density (a detected yaw-rate quantization). Not a flush: the
    /// navigator refines this estimate at most samples (its quantization correlation time is a
    /// running measurement; flushing on each change ran the time update at 40 % of the samples
    /// of the RAV4 drive), so a pending interval takes the density in force at its end, as it
    /// takes F at its latest state; the density moves by far less than itself over ΔT.
    pub fn set_gyro_arw(&mut self, arw_rad_per_sqrt_s: f64) {
        self.noise.gyro_arw_rad_per_sqrt_s = arw_rad_per_sqrt_s;
    }

    /// Bring δx and P to the current time: one time update over the pending interval
    /// (nothing when none is pending).
    pub fn flush(&mut self) {
        if self.pending_dt > 0.0 {
            let (s, dt) = (self.pending_state, self.pending_dt);
            self.pending_dt = 0.0;
            // Φ and Q as `transition` and `process_noise` compute them, with the shared
            // latitude terms and Φ built on F's entries (`discrete`).
            let geo = discrete::Geo::at(&s);
            let needed = [idx::AOD, idx::BZ, idx::MAG].map(|i| !self.frozen[i] || self.x[i] != 0.0);
            let gm = discrete::GaussMarkov::of_needed(&self.noise, dt, needed);
            let phi = discrete::transition(&s, self.model, &self.noise, &geo, dt, &gm);
            let q = discrete::process_noise(self.model, &self.noise, &geo, dt, &gm);
            // x ← Φx, P ← sym(ΦPΦᵀ + Q) on the nonzero structure (the same doubles as the
            // dense products; see `propagate`).
            self.x = propagate::propagate_state(&phi, &self.pattern, &self.x);
            propagate::propagate_covariance(&phi, &self.pattern, &mut self.p, &q, &self.frozen);
        }
    }

    /// δx at the current time.
    pub fn estimate(&mut self) -> &StateVec {
        self.flush();
        &self.x
    }

    /// P at the current time.
    pub fn p(&mut self) -> &StateMat {
        self.flush();
        &self.p
    }

    /// δx and P at the current time, to update in place (measurement models that do not fit
    /// [`Ekf::update`]; they must keep the frozen states at zero and P exactly symmetric,
    /// which the covariance products rely on: `propagate::is_symmetric`).
    pub fn state_mut(&mut self) -> (&mut StateVec, &mut StateMat) {
        self.flush();
        (&mut self.x, &mut self.p)
    }

    /// P at the current time without changing the filter (a copy propagated over the pending
    /// interval): for read-only observers; the navigator's own reads use [`Ekf::p`].
    pub fn covariance(&self) -> StateMat {
        if self.pending_dt > 0.0 {
            let mut e = self.clone();
            e.flush();
            e.p
        } else {
            self.p
        }
    }

    /// Variance of state `i` at the current time (read-only, see [`Ekf::covariance`]).
    pub fn variance(&self, i: usize) -> f64 {
        self.covariance()[(i, i)]
    }

    /// Add `var` to the variance of state `i` at the current time.
    pub fn add_variance(&mut self, i: usize, var: f64) {
        self.flush();
        self.p[(i, i)] += var;
    }

    /// Discrete transition Φ ≈ I + FΔt, with the exact Gauss–Markov factor e^{−βΔt} on the
    /// sensor-error diagonal (spec §3.4 \[T-fix\]).
    pub fn transition(&self, s: &RissState, dt: f64) -> StateMat {
        let f = f_matrix(s, self.model, &self.noise);
        let mut phi = StateMat::identity() + f * dt;
        phi[(idx::AOD, idx::AOD)] = (-dt / self.noise.aod_gm_tau_s).exp();
        phi[(idx::BZ, idx::BZ)] = (-dt / self.noise.gyro_gm_tau_s).exp();
        phi[(idx::MAG, idx::MAG)] = (-dt / self.noise.mag_gm_tau_s).exp();
        phi
    }

    /// Discrete process noise Q_k (diagonal; GM terms exact: σ²(1 − e^{−2βΔt})).
    pub fn process_noise(&self, s: &RissState, dt: f64) -> StateVec {
        let gm = discrete::GaussMarkov::of(&self.noise, dt);
        discrete::process_noise(self.model, &self.noise, &discrete::Geo::at(s), dt, &gm)
    }

    /// Time update over `dt` ending at mechanization state `s`: accumulated, and applied once
    /// the pending interval reaches ΔT (to the nearest epoch: the epoch that brings it closest
    /// to ΔT closes it, so irregular sample times average to ΔT). With ΔT = 0 every call
    /// propagates.
    pub fn predict(&mut self, s: &RissState, dt: f64) {
        if !(dt > 0.0 && dt.is_finite()) {
            return;
        }
        self.pending_dt += dt;
        self.pending_state = *s;
        if self.pending_dt + 0.5 * dt >= self.interval_s {
            self.flush();
        }
    }

    /// Take state `i` out of the filter (zero variance and correlations from now on).
    pub fn freeze(&mut self, i: usize) {
        if i < N {
            self.flush();
            self.frozen[i] = true;
            self.reset_state_variance(i, 0.0);
        }
    }

    /// Set the variance of state `i` to `var` and drop its correlations, used after a reset.
    pub fn reset_state_variance(&mut self, i: usize, var: f64) {
        self.flush();
        for j in 0..N {
            self.p[(i, j)] = 0.0;
            self.p[(j, i)] = 0.0;
        }
        self.p[(i, i)] = var;
    }

    /// Gated measurement update δz = H δx + ε, ε ~ N(0, R), Joseph form. `gate` is the
    /// chi-square threshold for M degrees of freedom (≤ 0 disables the gate).
    pub fn update<const M: usize>(
        &mut self,
        dz: &SVector<f64, M>,
        h: &SMatrix<f64, M, N>,
        r: &SMatrix<f64, M, M>,
        gate: f64,
    ) -> UpdateOutcome {
        update_wide(self, dz, h, r, gate)
    }

    /// [`Ekf::update`]'s body: the products, the Cholesky factor and the Joseph form, inlined
    /// into an AVX2 and a baseline copy (`super::wide`).
    #[inline(always)]
    fn update_rows<const M: usize>(
        &mut self,
        dz: &SVector<f64, M>,
        h: &SMatrix<f64, M, N>,
        r: &SMatrix<f64, M, M>,
        gate: f64,
    ) -> UpdateOutcome {
        if !dz.iter().all(|v| v.is_finite())
            || !h.iter().all(|v| v.is_finite())
            || !r.iter().all(|v| v.is_finite())
        {
            return UpdateOutcome::Invalid;
        }
        self.flush();
        let y = dz - h * self.x;
        let pht = self.p * h.transpose();
        let s = h * pht + r;
        let Some(chol) = s.cholesky() else {
            return UpdateOutcome::Invalid;
        };
        let s_inv = chol.inverse();
        let nis = (y.transpose() * s_inv * y)[(0, 0)];
        if !nis.is_finite() {
            return UpdateOutcome::Invalid;
        }
        if gate > 0.0 && nis > gate {
            return UpdateOutcome::Rejected { nis };
        }
        let k = pht * s_inv;
        self.x += k * y;
        let i_kh = StateMat::identity() - k * h;
        // The Joseph form, symmetrized, on whole rows (`joseph`: the dense products' doubles).
        self.p = joseph::joseph(&i_kh, &self.p, &k, r, &self.frozen);
        UpdateOutcome::Accepted { nis }
    }

    /// Hand the estimate to the mechanization and zero it (closed loop, spec §3.7).
    pub fn take_correction(&mut self) -> StateVec {
        self.flush();
        let x = self.x;
        self.x = StateVec::zeros();
        x
    }

    /// Horizontal 1-sigma position, metres: sqrt(σ_N² + σ_E²).
    pub fn horizontal_std_m(&mut self, s: &RissState) -> f64 {
        self.flush();
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
        let v =
            self.p[(idx::LAT, idx::LAT)] * rm_h * rm_h + self.p[(idx::LON, idx::LON)] * rn_h * rn_h;
        v.max(0.0).sqrt()
    }

    /// North, east and up 1-sigma position, metres (the diagonal of P in metres).
    pub fn position_std_m(&mut self, s: &RissState) -> [f64; 3] {
        self.flush();
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = (r_n(s.lat_rad) + s.height_m) * s.lat_rad.cos();
        let sd = |v: f64| v.max(0.0).sqrt();
        [
            sd(self.p[(idx::LAT, idx::LAT)]) * rm_h,
            sd(self.p[(idx::LON, idx::LON)]) * rn_h.abs(),
            sd(self.p[(idx::H, idx::H)]),
        ]
    }

    /// Smallest eigenvalue of the active block of P (frozen states removed).
    pub fn min_eigenvalue(&self) -> f64 {
        let p = self.covariance();
        let active: Vec<usize> = (0..N).filter(|&i| !self.frozen[i]).collect();
        let n_active = active.len();
        let m = nalgebra::DMatrix::from_fn(n_active, n_active, |i, j| p[(active[i], active[j])]);
        m.symmetric_eigenvalues()
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min)
    }
}

super::wide::dispatch! {
    fn update_wide[const M: usize](
        ekf: &mut Ekf,
        dz: &SVector<f64, M>,
        h: &SMatrix<f64, M, N>,
        r: &SMatrix<f64, M, M>,
        gate: f64,
    ) -> UpdateOutcome => Ekf::update_rows
}

/// Chi-square quantile for `dof` degrees of freedom at probability `prob`, by bisection on the
/// exact CDF P(k/2, x/2) (regularized lower incomplete gamma, power series; exact Γ for the
/// integer and half-integer shapes that occur).
pub fn chi2_quantile(dof: usize, prob: f64) -> f64 {
    let k = dof.max(1) as f64;
    let prob = prob.clamp(1e-9, 1.0 - 1e-12);
    let (mut lo, mut hi) = (0.0, 10.0 * k + 100.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_cdf(k, mid) < prob {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Chi-square CDF for k degrees of freedom.
pub fn chi2_cdf(k: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let a = 0.5 * k;
    let z = 0.5 * x;
    // Γ(a + 1) for a a positive multiple of 1/2: Γ(½)·½·(3/2)…a or 1·2…a.
    let half = (a.fract() - 0.5).abs() < 1e-12;
    let mut gamma = if half {
        std::f64::consts::PI.sqrt()
    } else {
        1.0
    };
    let mut v = if half { 0.5 } else { 1.0 };
    while v <= a + 1e-9 {
        gamma *= v;
        v += 1.0;
    }
    let mut term = 1.0 / gamma;
    let mut sum = term;
    for n in 1..2000 {
        term *= z / (a + n as f64);
        sum += term;
        if term < sum * 1e-17 {
            break;
        }
    }
    ((-z + a * z.ln()).exp() * sum).clamp(0.0, 1.0)
}

/// Standard normal quantile (Acklam's rational approximation, relative error < 1.2e-9).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let p_low = 0.02425;
    if p < p_low {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - p_low {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::earth::OMEGA_IE;
    use idx::*;

    fn sample_state() -> RissState {
        RissState {
            lat_rad: 0.77,
            lon_rad: -1.3,
            height_m: 120.0,
            v_e: 12.0 * 0.6f64.sin() * 0.02f64.cos(),
            v_n: 12.0 * 0.6f64.cos() * 0.02f64.cos(),
            v_u: 12.0 * 0.02f64.sin(),
            azimuth_rad: 0.6,
            pitch_rad: 0.02,
            roll_rad: 0.0,
            v_od: 12.0,
            a_od: 0.8,
            azimuth_rate_rps: 0.0,
            yaw_rate_corr_rps: 0.0,
        }
    }

    /// The continuous-time kinematics the thesis linearizes (§2.4–2.6), as a function of the
    /// 9 states (φ, λ, h, v_E, v_N, v_U, A, a_od, b_z); radii frozen at the nominal latitude, as
    /// the thesis's F neglects dR/dφ.
    fn kinematics(x: &[f64; 9], omega: f64, rm_h: f64, rn_h: f64, p: f64) -> [f64; 9] {
        let (lat, ve, vn, az, aod, bz) = (x[0], x[3], x[4], x[6], x[7], x[8]);
        let a_dot = -(omega - bz - OMEGA_IE * lat.sin() - ve * lat.tan() / rn_h);
        [
            vn / rm_h,
            ve / (rn_h * lat.cos()),
            x[5],
            aod * az.sin() * p.cos() + vn * a_dot,
            aod * az.cos() * p.cos() - ve * a_dot,
            aod * p.sin(),
            a_dot,
            0.0,
            0.0,
        ]
    }

    #[test]
    fn thesis_f_matches_numerical_jacobian() {
        let mut s = sample_state();
        let omega = 0.05;
        let bz = 0.003;
        s.azimuth_rate_rps = -(omega
            - bz
            - OMEGA_IE * s.lat_rad.sin()
            - s.v_e * s.lat_rad.tan() / (r_n(s.lat_rad) + s.height_m));
        let noise = ProcessNoise::default();
        let f = f_matrix(&s, ErrorModel::Thesis9, &noise);
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = r_n(s.lat_rad) + s.height_m;
        let x0 = [
            s.lat_rad,
            s.lon_rad,
            s.height_m,
            s.v_e,
            s.v_n,
            s.v_u,
            s.azimuth_rad,
            s.a_od,
            bz,
        ];
        let steps = [1e-7, 1e-7, 1e-3, 1e-5, 1e-5, 1e-5, 1e-7, 1e-5, 1e-8];
        for j in 0..9 {
            let mut xp = x0;
            let mut xm = x0;
            xp[j] += steps[j];
            xm[j] -= steps[j];
            let fp = kinematics(&xp, omega, rm_h, rn_h, s.pitch_rad);
            let fm = kinematics(&xm, omega, rm_h, rn_h, s.pitch_rad);
            for i in 0..7 {
                let num = (fp[i] - fm[i]) / (2.0 * steps[j]);
                let ana = f[(i, j)];
                let scale = num.abs().max(ana.abs()).max(1e-12);
                assert!(
                    (num - ana).abs() / scale < 1e-4 || (num - ana).abs() < 1e-12,
                    "F({},{}) analytic {ana} numeric {num}",
                    i + 1,
                    j + 1
                );
            }
        }
        assert_eq!(f[(AOD, AOD)], -1.0 / noise.aod_gm_tau_s);
        assert_eq!(f[(BZ, BZ)], -1.0 / noise.gyro_gm_tau_s);
        assert!(f.column(SCALE).iter().all(|v| *v == 0.0));
        assert!(f.column(GSCALE).iter().all(|v| *v == 0.0));
    }

    #[test]
    fn extended_position_rows_match_algebraic_velocity_error() {
        // Position rate as a function of (φ, A, k) with v = k·v_od along the heading.
        let s = sample_state();
        let f = f_matrix(&s, ErrorModel::Extended, &ProcessNoise::default());
        let rm_h = r_m(s.lat_rad) + s.height_m;
        let rn_h = r_n(s.lat_rad) + s.height_m;
        let rate = |az: f64, k: f64| {
            let v = s.v_od * k;
            let ve = v * az.sin() * s.pitch_rad.cos();
            let vn = v * az.cos() * s.pitch_rad.cos();
            [
                vn / rm_h,
                ve / (rn_h * s.lat_rad.cos()),
                v * s.pitch_rad.sin(),
            ]
        };
        let da = 1e-6;
        let (p, m) = (rate(s.azimuth_rad + da, 1.0), rate(s.azimuth_rad - da, 1.0));
        for i in 0..2 {
            let num = (p[i] - m[i]) / (2.0 * da);
            assert!((num - f[(i, AZ)]).abs() < 1e-6 * num.abs().max(1e-9));
        }
        // Azimuth rate −(ω_c(1 + δs_g) − …) as a function of the gyro scale error.
        let mut s2 = s;
        s2.yaw_rate_corr_rps = 0.12;
        let f2 = f_matrix(&s2, ErrorModel::Extended, &ProcessNoise::default());
        let a_dot = |ds: f64| -(0.12 * (1.0 + ds));
        let num = (a_dot(1e-6) - a_dot(-1e-6)) / 2e-6;
        assert!((num - f2[(AZ, GSCALE)]).abs() < 1e-9);
        let dk = 1e-6;
        let (p, m) = (rate(s.azimuth_rad, 1.0 + dk), rate(s.azimuth_rad, 1.0 - dk));
        for i in 0..3 {
            let num = (p[i] - m[i]) / (2.0 * dk);
            assert!((num - f[(i, SCALE)]).abs() < 1e-6 * num.abs().max(1e-9));
        }
    }

    #[test]
    fn joseph_update_keeps_p_spd_and_reduces_variance() {
        let s = sample_state();
        let mut p0 = [0.0; N];
        for (i, v) in p0.iter_mut().enumerate() {
            *v = [
                1e-12, 1e-12, 4.0, 0.04, 0.04, 0.04, 1e-3, 1e-2, 1e-6, 1e-4, 1e-4, 1e-3,
            ][i];
        }
        let mut ekf = Ekf::new(ErrorModel::Extended, ProcessNoise::default(), &p0);
        for _ in 0..100 {
            ekf.predict(&s, 0.01);
        }
        let before = ekf.p[(LAT, LAT)];
        let mut h = SMatrix::<f64, 1, N>::zeros();
        h[(0, LAT)] = 1.0;
        let r = SMatrix::<f64, 1, 1>::new(1e-13);
        let out = ekf.update(&SVector::<f64, 1>::new(1e-7), &h, &r, 0.0);
        assert!(matches!(out, UpdateOutcome::Accepted { .. }));
        assert!(ekf.p[(LAT, LAT)] < before);
        assert!(ekf.min_eigenvalue() > 0.0);
        assert!((ekf.p - ekf.p.transpose()).abs().max() == 0.0);
        // NaN is refused, not propagated.
        let out = ekf.update(&SVector::<f64, 1>::new(f64::NAN), &h, &r, 0.0);
        assert_eq!(out, UpdateOutcome::Invalid);
        assert!(ekf.p.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn chi2_quantiles_close_to_tables() {
        // Published chi-square 99.9 % points.
        for (dof, q) in [
            (1, 10.828),
            (2, 13.816),
            (3, 16.266),
            (5, 20.515),
            (6, 22.458),
        ] {
            let a = chi2_quantile(dof, 0.999);
            assert!((a - q).abs() / q < 1e-3, "dof {dof}: {a} vs {q}");
        }
        assert!((normal_quantile(0.975) - 1.959_964).abs() < 1e-5);
    }
}

#[cfg(test)]
mod feedback_sign_tests {
    use super::*;
    use crate::nav::riss::{Riss, RissConfig, RissCorrections, RissInput};

    /// Spec §3.7: with dA/dt = −(ω_z − b_z − …), F(7,9) = +1 means δb_z = b_est − b_true, so
    /// the feedback must be b_z ← b_z − δb̂_z. Mechanize with a wrong bias, let the filter see
    /// the azimuth error, and check the feedback moves the bias toward the truth.
    #[test]
    fn gyro_bias_feedback_sign() {
        let b_true = 0.01;
        let start = RissState {
            lat_rad: 0.8,
            v_od: 10.0,
            ..RissState::default()
        };
        let mut truth = Riss::new(start, RissConfig::default());
        let mut est = Riss::new(start, RissConfig::default());
        let c_true = RissCorrections {
            gyro_bias_rps: b_true,
            ..RissCorrections::default()
        };
        let c_est = RissCorrections::default();
        let mut p0 = [0.0; N];
        p0[idx::LAT] = 1e-12;
        p0[idx::LON] = 1e-12;
        p0[idx::H] = 1.0;
        p0[idx::AZ] = 1e-6;
        p0[idx::AOD] = 1e-4;
        p0[idx::BZ] = (0.02f64).powi(2);
        p0[idx::SCALE] = 1e-4;
        p0[idx::GSCALE] = 1e-4;
        p0[idx::MAG] = 1e-3;
        let mut ekf = Ekf::new(ErrorModel::Extended, ProcessNoise::default(), &p0);
        let w = b_true; // true rate zero (apart from Earth rate, identical in both)
        for _ in 0..1000 {
            let u = RissInput {
                yaw_rate_rps: w,
                yaw_rate_prev_rps: w,
                v_od: 10.0,
                ..RissInput::default()
            };
            truth.step(0.01, &u, &c_true);
            est.step(0.01, &u, &c_est);
            ekf.predict(&est.state, 0.01);
        }
        let d_az = crate::nav::earth::wrap_pi(est.state.azimuth_rad - truth.state.azimuth_rad);
        // δA rate = δb = b_est − b_true = −0.01 rad/s over 10 s.
        assert!((d_az + 0.1).abs() < 1e-6, "{d_az}");
        let mut h = SMatrix::<f64, 1, N>::zeros();
        h[(0, idx::AZ)] = 1.0;
        let out = ekf.update(
            &SVector::<f64, 1>::new(d_az),
            &h,
            &SMatrix::<f64, 1, 1>::new(1e-8),
            0.0,
        );
        assert!(matches!(out, UpdateOutcome::Accepted { .. }));
        let dx = ekf.take_correction();
        assert!(dx[idx::BZ] < 0.0);
        let b_new = c_est.gyro_bias_rps - dx[idx::BZ];
        assert!((b_new - b_true).abs() < 0.3 * b_true, "b_new {b_new}");
        assert_eq!(ekf.x, StateVec::zeros());
    }
}

#[cfg(test)]
mod interval_tests {
    //! Lower-rate covariance propagation against independent references: the matrix
    //! exponential for a time-invariant F, and the per-sample filter on a simulated drive.
    use super::*;
    use crate::nav::earth::wrap_pi;
    use crate::nav::riss::{Riss, RissConfig, RissCorrections, RissInput};

    /// e^A by its Taylor series (‖A‖ ≲ 0.5 here: 40 terms are far below f64 resolution).
    fn expm(a: &StateMat) -> StateMat {
        let mut sum = StateMat::identity();
        let mut term = StateMat::identity();
        for k in 1..40 {
            term = term * a / k as f64;
            sum += term;
        }
        sum
    }

    /// Maximum absolute row sum (the induced ∞-norm).
    fn norm_inf(a: &StateMat) -> f64 {
        (0..N)
            .map(|i| a.row(i).iter().map(|v| v.abs()).sum::<f64>())
            .fold(0.0, f64::max)
    }

    /// |A_ij − B_ij| / sqrt(A_ii A_jj), largest over the active block.
    fn scaled_diff(a: &StateMat, b: &StateMat, frozen: &[bool; N]) -> f64 {
        let mut worst: f64 = 0.0;
        for i in (0..N).filter(|&i| !frozen[i]) {
            for j in (0..N).filter(|&j| !frozen[j]) {
                let s = (a[(i, i)] * a[(j, j)]).sqrt();
                worst = worst.max((a[(i, j)] - b[(i, j)]).abs() / s);
            }
        }
        worst
    }

    fn turning_state() -> RissState {
        RissState {
            lat_rad: 0.77,
            lon_rad: -1.3,
            height_m: 120.0,
            v_e: 15.0 * 0.6f64.sin(),
            v_n: 15.0 * 0.6f64.cos(),
            v_u: 0.3,
            azimuth_rad: 0.6,
            pitch_rad: 0.02,
            roll_rad: 0.0,
            v_od: 15.0,
            a_od: 0.5,
            azimuth_rate_rps: -0.2,
            yaw_rate_corr_rps: 0.2,
        }
    }

    fn p0() -> [f64; N] {
        [
            1e-12, 1e-12, 4.0, 0.04, 0.04, 0.04, 1e-3, 1e-2, 1e-6, 1e-4, 1e-4, 1e-3,
        ]
    }

    /// For a time-invariant F, one step over ΔT with the exact Φ = e^{FΔT} equals N steps of
    /// e^{FΔT/N}; the first-order Φ = I + FΔT the filter uses over ΔT stays within the
    /// Taylor-remainder bound ‖e^A − I − A‖ ≤ ‖A‖²/2 · e^{‖A‖} of it.
    #[test]
    fn one_exact_step_equals_n_small_steps_for_constant_f() {
        let noise = ProcessNoise {
            mag_gm_sigma_rad: 0.03,
            ..ProcessNoise::default()
        };
        let s = turning_state();
        let f = f_matrix(&s, ErrorModel::Extended, &noise);
        let (big, n) = (0.1, 10);
        let phi_exact = expm(&(f * big));
        let phi_small = expm(&(f * (big / n as f64)));
        let mut product = StateMat::identity();
        for _ in 0..n {
            product = phi_small * product;
        }
        assert!((phi_exact - product).abs().max() < 1e-14);

        let ekf0 = Ekf::new(ErrorModel::Extended, noise, &p0());
        let mut p_steps = ekf0.p;
        for _ in 0..n {
            p_steps = phi_small * p_steps * phi_small.transpose();
        }
        let p_exact = phi_exact * ekf0.p * phi_exact.transpose();
        assert!(scaled_diff(&p_exact, &p_steps, &ekf0.frozen) < 1e-12);

        // The filter's one-step transition over ΔT (GM diagonal exact, the rest first order).
        let phi1 = ekf0.transition(&s, big);
        let a = f * big;
        let bound = norm_inf(&a).powi(2) / 2.0 * norm_inf(&a).exp();
        let err = (phi1 - phi_exact).abs().max();
        assert!(err <= bound, "{err} > {bound}");
        // ...and it is first order: the error is the F²ΔT²/2 term to within the cubic rest.
        let second = a * a / 2.0;
        assert!((phi1 + second - phi_exact).abs().max() < norm_inf(&a).powi(3));
    }

    /// With ΔT > 0 nothing is propagated until the interval is full, but every read sees the
    /// covariance at the current time: the deferred filter and one that propagated the same
    /// interval explicitly agree exactly.
    #[test]
    fn reads_flush_the_pending_interval() {
        let s = turning_state();
        let mut e = Ekf::new(ErrorModel::Extended, ProcessNoise::default(), &p0())
            .with_covariance_interval(0.1);
        let p_start = e.p;
        for _ in 0..4 {
            e.predict(&s, 0.01);
        }
        assert_eq!(e.p, p_start, "propagated before the interval was full");
        let mut explicit = Ekf::new(ErrorModel::Extended, ProcessNoise::default(), &p0());
        // The same four additions the pending interval made.
        explicit.predict(&s, (0..4).fold(0.0, |acc, _| acc + 0.01));
        assert_eq!(e.covariance(), explicit.p);
        assert_eq!(e.p, p_start, "covariance() must not change the filter");
        assert_eq!(*e.p(), explicit.p);
        // The interval closes at the epoch nearest ΔT.
        for _ in 0..10 {
            e.predict(&s, 0.01);
        }
        assert_eq!(e.pending_dt, 0.0);
    }

    /// A 120 s turning, accelerating drive with a 0.02°/s gyro bias, open loop (δx carried through the
    /// time updates), position fixes at 10 Hz placed 30 ms into each 0.1 s interval (so every
    /// update needs a flush) and a heading fix every second: the filter propagating P every
    /// 0.1 s ends with the same posterior as the one propagating every 10 ms sample: σ to
    /// 0.2 %, δx to 0.15 σ (open loop, δx is far from zero through every interval).
    #[test]
    fn flush_before_update_matches_per_sample_posterior() {
        let b_true = 0.02f64.to_radians();
        let start = RissState {
            lat_rad: 0.8,
            azimuth_rad: 0.3,
            v_od: 10.0,
            ..RissState::default()
        };
        let mut truth = Riss::new(start, RissConfig::default());
        let mut est = Riss::new(start, RissConfig::default());
        truth.refresh_velocity();
        est.refresh_velocity();
        let c_true = RissCorrections {
            gyro_bias_rps: b_true,
            ..RissCorrections::default()
        };
        let c_est = RissCorrections::default();
        let mut p0 = p0();
        p0[idx::BZ] = 0.1f64.to_radians().powi(2);
        let make = |dt_cov: f64| {
            Ekf::new(ErrorModel::Extended, ProcessNoise::default(), &p0)
                .with_covariance_interval(dt_cov)
        };
        let (mut every, mut batched) = (make(0.0), make(0.1));
        let dt = 0.01;
        let mut w_prev = b_true;
        for k in 1..=12_000 {
            let t = k as f64 * dt;
            let w = 0.15 * (0.21 * t).sin() + b_true;
            let v = 12.0 + 6.0 * (0.05 * t).sin();
            let u = RissInput {
                yaw_rate_rps: w,
                yaw_rate_prev_rps: w_prev,
                v_od: v,
                a_od: 0.3 * (0.05 * t).cos(),
                ..RissInput::default()
            };
            w_prev = w;
            truth.step(dt, &u, &c_true);
            est.step(dt, &u, &c_est);
            every.predict(&est.state, dt);
            batched.predict(&est.state, dt);
            let (a, b) = (&est.state, &truth.state);
            if k % 10 == 3 {
                let dz = SVector::<f64, 3>::new(
                    a.lat_rad - b.lat_rad,
                    a.lon_rad - b.lon_rad,
                    a.height_m - b.height_m,
                );
                let mut h = SMatrix::<f64, 3, N>::zeros();
                h[(0, idx::LAT)] = 1.0;
                h[(1, idx::LON)] = 1.0;
                h[(2, idx::H)] = 1.0;
                let r = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::<f64, 3>::new(
                    (1.0 / 6.4e6f64).powi(2),
                    (1.0 / 4.5e6f64).powi(2),
                    4.0,
                ));
                for e in [&mut every, &mut batched] {
                    assert!(matches!(
                        e.update(&dz, &h, &r, 0.0),
                        UpdateOutcome::Accepted { .. }
                    ));
                }
            }
            if k % 100 == 47 {
                let dz = SVector::<f64, 1>::new(wrap_pi(a.azimuth_rad - b.azimuth_rad));
                let mut h = SMatrix::<f64, 1, N>::zeros();
                h[(0, idx::AZ)] = 1.0;
                let r = SMatrix::<f64, 1, 1>::new(1f64.to_radians().powi(2));
                for e in [&mut every, &mut batched] {
                    e.update(&dz, &h, &r, 0.0);
                }
            }
        }
        let (pa, pb) = (*every.p(), *batched.p());
        let (xa, xb) = (*every.estimate(), *batched.estimate());
        let frozen = every.frozen;
        let mut worst_sigma: f64 = 0.0;
        let mut worst_x: f64 = 0.0;
        for i in (0..N).filter(|&i| !frozen[i]) {
            worst_sigma = worst_sigma.max((pb[(i, i)].sqrt() / pa[(i, i)].sqrt() - 1.0).abs());
            worst_x = worst_x.max((xa[i] - xb[i]).abs() / pa[(i, i)].sqrt());
        }
        eprintln!("worst σ ratio − 1: {worst_sigma:e}, worst δx difference / σ: {worst_x:e}");
        // The drive is informative: the bias σ came down well below its prior.
        assert!(pa[(idx::BZ, idx::BZ)] < 0.25 * p0[idx::BZ]);
        // Measured (first run): σ within 9.1e-4 relative, δx within 0.092 σ.
        assert!(worst_sigma < 2e-3, "{worst_sigma}");
        assert!(worst_x < 0.15, "{worst_x}");
    }
}
