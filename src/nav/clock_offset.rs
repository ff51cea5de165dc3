//! The GNSS time offset τ: how far the bus clock (CAN timestamps, the navigator's time base) is
//! from the GNSS time tag of a fix, so a fix tagged `t_fix` describes the car at bus time
//! `t_fix + τ`.
//!
//! Loggers and gateways stamp CAN frames with the host clock. When that clock is disciplined by
//! the NMEA stream (as on the comma2k19 logger), it runs behind GNSS time by the receiver's output
//! latency, typically 50–150 ms; a mis-set clock can be any value. At 20 m/s 85 ms is 1.7 m of
//! along-track error on every fix.
//!
//! **Estimator.** A robust, continuously re-solved regression of GNSS displacements against the
//! odometer: for fixes i, j about [`BASELINE_S`] apart, the distance between the two fixes is
//! `d_ij = k·(S(t_j + τ) − S(t_i + τ))`, with S the odometer distance on the bus clock and k its
//! scale. Linearized at the current τ₀, `d_ij = k·ΔS_ij + k·δτ·Δv_ij`, two unknowns (k, k·δτ)
//! solved by least squares over the pairs of the last [`WINDOW_S`] (exponentially weighted, so
//! the estimate follows a drifting clock), re-linearized and iterated, with residuals beyond 4
//! robust σ dropped. τ is observable whenever the speed changes (Δv ≠ 0); on a constant-speed
//! road the estimate keeps its previous value and its σ says so.
//!
//! Why not an EKF state: a τ column on the GNSS position rows (H = v) was tried first; the
//! filter cannot separate `v·δτ` from its own along-track position and odometer-scale errors
//! with the receiver's nominal 2.5 m σ, and on the RAV4 drive it settled at −45 ms (σ 39 ms)
//! against the −85 ms that aligns the fixes with truth. Displacements over 2 s cancel the
//! receiver's slowly varying absolute error, which is what makes τ visible: the regression finds
//! −8x ms on the same drive.
//!
//! The applied offset combines the estimate with its seed by inverse variance: the persisted
//! estimate when present, otherwise the configured `gnss.time_offset_s` with
//! `gnss.time_offset_sigma_s`. It reports `estimated` once the estimate's own σ is below
//! [`APPLY_SIGMA_S`]. With `gnss.estimate_time_offset = false` the configured value is used as
//! is.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::config::GnssConfig;
use super::earth::{r_m, r_n};

/// Time between the two fixes of a pair, s.
pub const BASELINE_S: f64 = 2.0;
/// Weighting time constant of the pairs, s (pairs older than 3× this are dropped).
pub const WINDOW_S: f64 = 60.0;
/// The offset counts as estimated (not seeded) once the estimate's 1-sigma is below this, s.
pub const APPLY_SIGMA_S: f64 = 0.03;
/// Below this speed a pair carries no reliable distance (GNSS wander at a standstill), m/s.
const MIN_SPEED_MPS: f64 = 3.0;
/// The regression is re-solved this often, s.
const SOLVE_EVERY_S: f64 = 1.0;

/// Where the current offset came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OffsetSource {
    /// `gnss.time_offset_s`, held fixed (estimation off).
    Configured,
    /// Estimation on, not yet converged: the configured value is in use.
    ConfiguredPending,
    /// Estimation on, not yet converged: the persisted value is in use.
    PersistedPending,
    /// Estimated from this run's data.
    Estimated,
}

/// What `summary.json`, `nav_state.json` and `/metrics` report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClockOffsetReport {
    /// τ in use: bus time − GNSS time tag of a fix, s.
    pub offset_s: f64,
    /// 1-sigma of τ, s.
    pub sigma_s: f64,
    pub source: OffsetSource,
    /// The latest solution of the estimator even before it is applied, s.
    pub estimate_s: Option<f64>,
    pub estimate_sigma_s: Option<f64>,
    /// Odometer scale the regression found alongside (GNSS distance / odometer distance).
    pub odo_scale: Option<f64>,
    /// Fix pairs in the current solution.
    pub pairs: usize,
}

/// Two fixes about one baseline apart, waiting for the odometer to cover them.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    t_i: f64,
    t_j: f64,
    d_m: f64,
}

/// A pair with its odometer distance and speed change, computed at τ = `tau`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pair {
    t_j: f64,
    d: f64,
    ds: f64,
    dv: f64,
    tau: f64,
    /// Its weight exp(−(t − t_j)/[`WINDOW_S`]) at t = [`ClockOffset::weights_t`]; NaN until the
    /// first solve that sees it.
    w: f64,
}

/// The offset and its estimator.
#[derive(Debug, Clone, PartialEq)]
pub struct ClockOffset {
    offset_s: f64,
    sigma_s: f64,
    /// Prior (τ, σ): configured or persisted.
    seed: (f64, f64),
    max_abs_s: f64,
    source: OffsetSource,
    /// (bus time, odometer distance, speed), raw odometer scale.
    odo: VecDeque<(f64, f64, f64)>,
    /// (GNSS time tag, east, north) in a local frame at the first fix.
    fixes: VecDeque<(f64, f64, f64)>,
    origin: Option<(f64, f64, f64, f64)>,
    pending: VecDeque<Pending>,
    pairs: VecDeque<Pair>,
    /// The time the pairs' weights are for (the last solve's).
    weights_t: f64,
    last_solve_t: f64,
    estimate: Option<(f64, f64, f64)>,
    n_used: usize,
    /// Change of the applied offset not yet taken by the navigator, s.
    applied_change_s: f64,
    scratch: SolveScratch,
}

/// Per-pair work arrays of [`ClockOffset::solve`], kept between solves: the solve runs every
/// second over up to ≈ 1800 pairs, and allocating and zeroing five arrays each time was a
/// fifth of its cost. They hold nothing from one solve to the next, so a clone starts empty
/// (the fos shadow navigators clone the estimator) and any two compare equal.
#[derive(Debug, Default)]
struct SolveScratch {
    keep: Vec<bool>,
    ds: Vec<f64>,
    res: Vec<f64>,
    abs_bits: Vec<u64>,
}

impl Clone for SolveScratch {
    fn clone(&self) -> Self {
        SolveScratch::default()
    }
}

impl PartialEq for SolveScratch {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl ClockOffset {
    pub fn new(cfg: &GnssConfig) -> Self {
        let offset_s = if cfg.time_offset_s.is_finite() {
            cfg.time_offset_s
        } else {
            0.0
        };
        ClockOffset {
            offset_s,
            sigma_s: cfg.time_offset_sigma_s,
            seed: (offset_s, cfg.time_offset_sigma_s.max(1e-3)),
            max_abs_s: cfg.max_time_offset_s,
            source: if cfg.estimate_time_offset {
                OffsetSource::ConfiguredPending
            } else {
                OffsetSource::Configured
            },
            odo: VecDeque::new(),
            fixes: VecDeque::new(),
            origin: None,
            pending: VecDeque::new(),
            pairs: VecDeque::new(),
            weights_t: f64::NEG_INFINITY,
            last_solve_t: f64::NEG_INFINITY,
            estimate: None,
            n_used: 0,
            applied_change_s: 0.0,
            scratch: SolveScratch::default(),
        }
    }

    pub fn estimating(&self) -> bool {
        self.source != OffsetSource::Configured
    }

    /// Seed from a persisted estimate (ignored when the offset is configured, or implausible).
    pub fn seed(&mut self, offset_s: Option<f64>, sigma_s: Option<f64>) {
        if !self.estimating() || self.source == OffsetSource::Estimated {
            return;
        }
        if let Some(o) = offset_s.filter(|o| o.is_finite() && o.abs() <= self.max_abs_s) {
            self.offset_s = o;
            self.source = OffsetSource::PersistedPending;
            if let Some(s) = sigma_s.filter(|s| s.is_finite() && *s > 0.0) {
                // A restart may come with another logger load: never better than 5 ms.
                self.sigma_s = s.max(0.005);
            }
            self.seed = (o, self.sigma_s);
        }
    }

    pub fn offset_s(&self) -> f64 {
        self.offset_s
    }

    pub fn sigma_s(&self) -> f64 {
        self.sigma_s
    }

    /// Bus time of a fix tagged `t_tag`.
    pub fn bus_time(&self, t_tag: f64) -> f64 {
        t_tag + self.offset_s
    }

    /// An odometer speed sample (raw scale) at bus time `t`.
    pub fn push_speed(&mut self, t: f64, v_mps: f64) {
        if !(self.estimating() && t.is_finite() && v_mps.is_finite()) {
            return;
        }
        let s = match self.odo.back() {
            Some(&(tp, sp, vp)) if t > tp => {
                let dt = t - tp;
                if dt > 0.5 {
                    // A gap: distance across it is unknown; start a new run.
                    self.odo.clear();
                    0.0
                } else {
                    sp + 0.5 * (v_mps + vp) * dt
                }
            }
            Some(&(tp, _, _)) if t < tp - 1.0 => {
                // The bus clock jumped back (a new log, a clock reset): start over.
                self.odo.clear();
                0.0
            }
            Some(_) => return,
            None => 0.0,
        };
        self.odo.push_back((t, s, v_mps));
        self.materialize();
        let keep = BASELINE_S + self.max_abs_s + 3.0;
        while self.odo.front().is_some_and(|&(t0, _, _)| t - t0 > keep) {
            self.odo.pop_front();
        }
    }

    /// A valid fix (GNSS time tag, position).
    pub fn push_fix(&mut self, t_tag: f64, lat_deg: f64, lon_deg: f64) {
        if !(self.estimating() && t_tag.is_finite() && lat_deg.is_finite() && lon_deg.is_finite()) {
            return;
        }
        let (lat0, lon0, kn, ke) = *self.origin.get_or_insert_with(|| {
            let lat = lat_deg.to_radians();
            (lat_deg, lon_deg, r_m(lat), r_n(lat) * lat.cos())
        });
        let n = (lat_deg - lat0).to_radians() * kn;
        let e = (lon_deg - lon0).to_radians() * ke;
        if self
            .fixes
            .back()
            .is_some_and(|&(tp, _, _)| t_tag < tp - 1.0)
        {
            // Time went back: the buffered fixes and pairs belong to another time base.
            self.fixes.clear();
            self.pending.clear();
            self.pairs.clear();
            self.last_solve_t = f64::NEG_INFINITY;
        }
        if self.fixes.back().is_some_and(|&(tp, _, _)| t_tag <= tp) {
            return;
        }
        // Pair with the fix closest to one baseline earlier.
        let target = t_tag - BASELINE_S;
        if let Some(&(ti, ei, ni)) = self
            .fixes
            .iter()
            .min_by(|a, b| (a.0 - target).abs().total_cmp(&(b.0 - target).abs()))
        {
            if (ti - target).abs() < 0.25 * BASELINE_S {
                self.pending.push_back(Pending {
                    t_i: ti,
                    t_j: t_tag,
                    d_m: (e - ei).hypot(n - ni),
                });
                self.materialize();
            }
        }
        self.fixes.push_back((t_tag, e, n));
        while self
            .fixes
            .front()
            .is_some_and(|&(t0, _, _)| t_tag - t0 > 2.0 * BASELINE_S)
        {
            self.fixes.pop_front();
        }
        while self
            .pairs
            .front()
            .is_some_and(|p| t_tag - p.t_j > 3.0 * WINDOW_S)
        {
            self.pairs.pop_front();
        }
        if t_tag - self.last_solve_t >= SOLVE_EVERY_S {
            self.last_solve_t = t_tag;
            self.solve(t_tag);
        }
    }

    /// Odometer distance and speed at bus time `t`, interpolated (None outside the buffer).
    fn odo_at(&self, t: f64) -> Option<(f64, f64)> {
        let i = self.odo.partition_point(|&(ts, _, _)| ts < t);
        if i == 0 || i >= self.odo.len() {
            return None;
        }
        let (ta, sa, va) = self.odo[i - 1];
        let (tb, sb, vb) = self.odo[i];
        let w = (t - ta) / (tb - ta);
        Some((sa + w * (sb - sa), va + w * (vb - va)))
    }

    /// Turn pending pairs into rows once the odometer covers their bus times.
    fn materialize(&mut self) {
        let tau0 = self.estimate.map(|e| e.0).unwrap_or(self.offset_s);
        let Some(&(t_last, _, _)) = self.odo.back() else {
            return;
        };
        while let Some(p) = self.pending.front().copied() {
            if p.t_j + tau0 > t_last {
                break;
            }
            self.pending.pop_front();
            let (Some((si, vi)), Some((sj, vj))) =
                (self.odo_at(p.t_i + tau0), self.odo_at(p.t_j + tau0))
            else {
                continue;
            };
            if vi.min(vj) > MIN_SPEED_MPS {
                self.pairs.push_back(Pair {
                    t_j: p.t_j,
                    d: p.d_m,
                    ds: sj - si,
                    dv: vj - vi,
                    tau: tau0,
                    w: f64::NAN,
                });
            }
        }
    }

    fn solve(&mut self, t_now: f64) {
        solve_wide(self, t_now)
    }

    /// [`ClockOffset::solve`]'s body, inlined into an AVX2 and a baseline copy
    /// (`super::wide`): its loops over the pairs are most of the estimator's cost.
    #[inline(always)]
    fn solve_rows(&mut self, t_now: f64) {
        let mut tau0 = self.estimate.map(|e| e.0).unwrap_or(self.offset_s);
        if self.pairs.len() < 20 {
            return;
        }
        // The weights all decay by the same factor between solves, so each pair's is carried
        // from one solve to the next with one multiply: one exp per solve and one per new pair,
        // where recomputing exp(−(t − t_j)/W) for every pair was ≈ 1800 exps a second (5 % of
        // a replay). 180 multiplies over a pair's life move its weight by < 1e-13 relative.
        let decay = (-(t_now - self.weights_t) / WINDOW_S).exp();
        self.weights_t = t_now;
        for p in self.pairs.iter_mut() {
            p.w = if p.w.is_nan() {
                (-(t_now - p.t_j) / WINDOW_S).exp()
            } else {
                p.w * decay
            };
        }
        let rows: &[Pair] = self.pairs.make_contiguous();
        let n = rows.len();
        let SolveScratch {
            keep,
            ds,
            res,
            abs_bits,
        } = &mut self.scratch;
        keep.clear();
        keep.resize(n, true);
        ds.resize(n, 0.0);
        res.resize(n, 0.0);
        abs_bits.resize(n, 0);
        let mut result = None;
        // Fit, gate at 4 robust σ, fit again: three rounds, fewer when the gate keeps the same
        // pairs as in the round before (then the rounds left would fit the same pairs again).
        const ROUNDS: usize = 3;
        for round in 0..ROUNDS {
            let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for ((r, k), d) in rows.iter().zip(keep.iter()).zip(ds.iter_mut()) {
                // Re-linearize the stored pairs at τ₀: ΔS(τ₀) = ΔS(τ_r) + Δv·(τ₀ − τ_r).
                let ds = r.ds + r.dv * (tau0 - r.tau);
                *d = ds;
                if !*k {
                    continue;
                }
                let w = r.w;
                a11 += w * ds * ds;
                a12 += w * ds * r.dv;
                a22 += w * r.dv * r.dv;
                b1 += w * ds * r.d;
                b2 += w * r.dv * r.d;
            }
            let det = a11 * a22 - a12 * a12;
            if !(det.is_finite() && det > 0.0 && a11 > 0.0) {
                return;
            }
            let k = (a22 * b1 - a12 * b2) / det;
            let c = (a11 * b2 - a12 * b1) / det;
            if !(k.is_finite() && c.is_finite() && k > 0.5 && k < 1.5) {
                return;
            }
            // Residuals, robust σ, outliers out.
            // The median by selection, not a full sort (this was 11 % of a replay). It selects
            // on the bit patterns of |r|: for doubles with the sign bit clear (NaN included)
            // the unsigned order of the bits is `f64::total_cmp`'s order, so the element at
            // rank n/2 is the same one, found with plain integer compares.
            for (((e, b), r), &ds) in res
                .iter_mut()
                .zip(abs_bits.iter_mut())
                .zip(rows.iter())
                .zip(ds.iter())
            {
                *e = r.d - k * ds - c * r.dv;
                *b = e.abs().to_bits();
            }
            let mid = abs_bits.len() / 2;
            let median = f64::from_bits(*abs_bits.select_nth_unstable(mid).1);
            let sigma = (1.4826 * median).max(0.01);
            let (mut changed, mut n_used) = (false, 0);
            for (kp, r) in keep.iter_mut().zip(res.iter()) {
                let kept = r.abs() <= 4.0 * sigma;
                changed |= kept != *kp;
                n_used += usize::from(kept);
                *kp = kept;
            }
            // Successive 10 Hz pairs overlap by most of their baseline, so their errors are
            // correlated: the formal σ is inflated as if only one pair per 0.4 s were
            // independent (measured: that makes σ match the scatter of the running estimate on
            // the RAV4 drive, ≈ 10 ms).
            let n_eff_factor = (BASELINE_S / 0.4).sqrt();
            let tau1 = (tau0 + c / k).clamp(-self.max_abs_s, self.max_abs_s);
            // With the same pairs kept, the rounds left would find the same k and τ₁ again, and
            // the last of them c's variance from its sums re-linearized at τ₁, which shifts
            // every ΔS by δ = τ₁ − τ₀: a11 + 2δ·a12 + δ²·a22, with a22 and det unchanged. (At
            // start-up τ moves by tens of ms from its seed, and σ with it.)
            let rounds_left = !changed && round + 1 < ROUNDS;
            let a11 = if rounds_left {
                let delta = tau1 - tau0;
                a11 + delta * (2.0 * a12 + delta * a22)
            } else {
                a11
            };
            let var_c = sigma * sigma * a11 / det * n_eff_factor * n_eff_factor;
            tau0 = tau1;
            result = Some((tau0, var_c.max(0.0).sqrt() / k, k, n_used));
            if !changed {
                break;
            }
        }
        if let Some((tau, sig, k, n)) = result {
            self.estimate = Some((tau, sig, k));
            self.n_used = n;
            // The seed (configured or persisted) is a prior: combine by inverse variance, so a
            // weak early estimate moves the offset only part of the way.
            let (t0, s0) = self.seed;
            let (w0, w1) = (1.0 / (s0 * s0), 1.0 / (sig * sig).max(1e-12));
            let fused = (t0 * w0 + tau * w1) / (w0 + w1);
            let fused_sigma = (1.0 / (w0 + w1)).sqrt();
            self.applied_change_s += fused.clamp(-self.max_abs_s, self.max_abs_s) - self.offset_s;
            self.offset_s = fused.clamp(-self.max_abs_s, self.max_abs_s);
            self.sigma_s = fused_sigma;
            if sig < APPLY_SIGMA_S {
                self.source = OffsetSource::Estimated;
            }
        }
    }

    /// How much the applied offset has moved since the last call (new − old), s: the
    /// navigator's position was fitted to fixes placed at the old times.
    pub fn take_applied_change_s(&mut self) -> f64 {
        std::mem::take(&mut self.applied_change_s)
    }

    pub fn report(&self) -> ClockOffsetReport {
        ClockOffsetReport {
            offset_s: self.offset_s,
            sigma_s: self.sigma_s,
            source: self.source,
            estimate_s: self.estimate.map(|e| e.0),
            estimate_sigma_s: self.estimate.map(|e| e.1),
            odo_scale: self.estimate.map(|e| e.2),
            pairs: self.n_used,
        }
    }
}

super::wide::dispatch! {
    fn solve_wide(c: &mut ClockOffset, t_now: f64) => ClockOffset::solve_rows
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A car accelerating and braking on a straight road heading north-east; the odometer
    /// reads 1 % low; fixes are tagged `t_bus − τ` with ±5 cm noise.
    fn run(tau_true: f64, cfg: &GnssConfig) -> ClockOffset {
        let mut c = ClockOffset::new(cfg);
        let speed = |t: f64| 15.0 + 5.0 * (t * std::f64::consts::TAU / 20.0).sin();
        let (mut s, dt) = (0.0, 0.002);
        let mut path = Vec::new();
        for k in 0..(60.0 / dt) as usize {
            let t = k as f64 * dt;
            s += speed(t) * dt;
            path.push((t, s));
        }
        let lat0 = 45f64.to_radians();
        let (kn, ke) = (r_m(lat0), r_n(lat0) * lat0.cos());
        let mut next_fix = 0.0;
        for (i, &(t, s)) in path.iter().enumerate() {
            if i % 10 == 0 {
                c.push_speed(t, speed(t) / 1.01);
            }
            // A fix describing bus time t is tagged t − τ and delivered at t.
            if t >= next_fix {
                next_fix += 0.1;
                let noise = 0.05 * ((i as f64) * 0.77).sin();
                let d = (s + noise) / std::f64::consts::SQRT_2;
                c.push_fix(
                    t - tau_true,
                    45.0 + (d / kn).to_degrees(),
                    7.0 + (d / ke).to_degrees(),
                );
            }
        }
        c
    }

    #[test]
    fn recovers_the_offset_and_the_odometer_scale() {
        for tau in [-0.085, 0.04] {
            let c = run(tau, &GnssConfig::default());
            let r = c.report();
            assert_eq!(r.source, OffsetSource::Estimated, "{r:?}");
            assert!((r.offset_s - tau).abs() < 0.005, "{tau}: {r:?}");
            assert!((r.odo_scale.unwrap() - 1.01).abs() < 1e-3, "{r:?}");
            assert!(r.sigma_s < 0.01, "{r:?}");
        }
    }

    #[test]
    fn wide_solve_is_the_baseline_solve_bit_for_bit() {
        // The solve as dispatched (its AVX2 copy where the CPU has one) against the kernel
        // as built for the baseline target, from the same pairs.
        let c = run(-0.085, &GnssConfig::default());
        let t_now = c.last_solve_t + 0.5;
        let (mut wide, mut baseline) = (c.clone(), c);
        wide.solve(t_now);
        baseline.solve_rows(t_now);
        let bits = |c: &ClockOffset| {
            let (tau, sig, k) = c.estimate.expect("an estimate");
            [tau, sig, k, c.offset_s, c.sigma_s].map(f64::to_bits)
        };
        assert_eq!(bits(&wide), bits(&baseline));
        assert_eq!(wide.n_used, baseline.n_used);
    }

    /// The solve as first written, over `pairs` from the estimator `c` as it was before the
    /// solve: three full rounds of re-linearize, fit, gate, whatever the gate does; (τ, σ, k,
    /// pairs kept) of the last.
    fn three_rounds(c: &ClockOffset, pairs: &VecDeque<Pair>, t_now: f64) -> (f64, f64, f64, usize) {
        let rows: Vec<Pair> = pairs.iter().copied().collect();
        let w: Vec<f64> = rows
            .iter()
            .map(|r| (-(t_now - r.t_j) / WINDOW_S).exp())
            .collect();
        let mut tau0 = c.estimate.map(|e| e.0).unwrap_or(c.offset_s);
        let mut keep = vec![true; rows.len()];
        let mut out = None;
        for _ in 0..3 {
            let ds: Vec<f64> = rows.iter().map(|r| r.ds + r.dv * (tau0 - r.tau)).collect();
            let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for i in (0..rows.len()).filter(|&i| keep[i]) {
                let (r, s) = (&rows[i], ds[i]);
                a11 += w[i] * s * s;
                a12 += w[i] * s * r.dv;
                a22 += w[i] * r.dv * r.dv;
                b1 += w[i] * s * r.d;
                b2 += w[i] * r.dv * r.d;
            }
            let det = a11 * a22 - a12 * a12;
            let k = (a22 * b1 - a12 * b2) / det;
            let cc = (a11 * b2 - a12 * b1) / det;
            let res: Vec<f64> = (0..rows.len())
                .map(|i| rows[i].d - k * ds[i] - cc * rows[i].dv)
                .collect();
            let mut abs: Vec<f64> = res.iter().map(|e| e.abs()).collect();
            abs.sort_by(f64::total_cmp);
            let sigma = (1.4826 * abs[abs.len() / 2]).max(0.01);
            keep = res.iter().map(|e| e.abs() <= 4.0 * sigma).collect();
            let var_c = sigma * sigma * a11 / det * (BASELINE_S / 0.4);
            tau0 = (tau0 + cc / k).clamp(-c.max_abs_s, c.max_abs_s);
            out = Some((
                tau0,
                var_c.sqrt() / k,
                k,
                keep.iter().filter(|k| **k).count(),
            ));
        }
        out.expect("three rounds")
    }

    #[test]
    fn early_exit_is_three_full_rounds() {
        // Outliers (a 3 m GNSS jump on one fix in ten, in two pairs each) make the gate change
        // in the first rounds; the solves run from start-up (τ moving from its seed) to steady
        // state.
        let mut c = ClockOffset::new(&GnssConfig::default());
        let speed = |t: f64| 15.0 + 5.0 * (t * std::f64::consts::TAU / 20.0).sin();
        let (lat0, tau) = (45f64.to_radians(), -0.085);
        let (kn, ke) = (r_m(lat0), r_n(lat0) * lat0.cos());
        let (mut s, dt, mut next_fix, mut checked) = (0.0, 0.002, 0.0, 0);
        for i in 0..(60.0 / dt) as usize {
            let t = i as f64 * dt;
            s += speed(t) * dt;
            if i % 10 == 0 {
                c.push_speed(t, speed(t) / 1.01);
            }
            if t >= next_fix {
                next_fix += 0.1;
                let jump = if (i / 50) % 10 == 0 { 3.0 } else { 0.0 };
                let d = (s + jump + 0.05 * (i as f64 * 0.77).sin()) / std::f64::consts::SQRT_2;
                let before = c.clone();
                c.push_fix(
                    t - tau,
                    45.0 + (d / kn).to_degrees(),
                    7.0 + (d / ke).to_degrees(),
                );
                if c.last_solve_t == t - tau && c.estimate != before.estimate {
                    let (tau_ref, sig_ref, k_ref, n_ref) = three_rounds(&before, &c.pairs, t - tau);
                    let (tau_got, sig_got, k_got) = c.estimate.expect("solved");
                    assert!(
                        (tau_got - tau_ref).abs() < 1e-12,
                        "{t}: {tau_got} vs {tau_ref}"
                    );
                    assert!(
                        (sig_got - sig_ref).abs() < 1e-9 * sig_ref,
                        "{t}: {sig_got} vs {sig_ref}"
                    );
                    assert!((k_got - k_ref).abs() < 1e-12, "{t}: {k_got} vs {k_ref}");
                    assert_eq!(c.n_used, n_ref, "{t}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 40, "{checked} solves checked");
        assert_eq!(c.report().source, OffsetSource::Estimated);
    }

    #[test]
    fn configured_offset_is_held_and_a_seed_is_a_prior() {
        let fixed = GnssConfig {
            time_offset_s: -0.02,
            estimate_time_offset: false,
            ..GnssConfig::default()
        };
        let mut c = run(-0.085, &fixed);
        c.seed(Some(0.2), Some(0.01));
        assert_eq!(c.offset_s(), -0.02);
        assert_eq!(c.report().source, OffsetSource::Configured);
        assert_eq!(c.bus_time(100.0), 100.0 - 0.02);
        // A persisted seed is used until data arrive, and implausible seeds are ignored.
        let mut s = ClockOffset::new(&GnssConfig::default());
        s.seed(Some(7.0), None);
        assert_eq!(s.report().source, OffsetSource::ConfiguredPending);
        s.seed(Some(-0.09), Some(0.002));
        assert_eq!(s.report().source, OffsetSource::PersistedPending);
        assert_eq!(s.offset_s(), -0.09);
        assert!((s.sigma_s() - 0.005).abs() < 1e-12);
    }
}
