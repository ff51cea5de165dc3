//! Doppler ego-motion from stationary objects (Kellner et al., "Instantaneous ego-motion
//! estimation using Doppler radar", ITSC 2013), adapted to an ACC object list.
//!
//! **Model.** Body frame forward/left, yaw rate ω positive left, the host's reference point
//! moving at speed v along its axis. A radar at (x_s forward, y_s left) of that point moves at
//! (v − ω y_s, ω x_s). A stationary object at (L, Y) from the radar (bearing θ = atan2(Y, L))
//! then has, in the rotating body frame,
//!
//! ```text
//! range rate   ṙ = −(v − ω y_s) cos θ − ω x_s sin θ        (RelSpeedKind::RangeRate)
//! longitudinal L̇ = −v + ω (y_s + Y)                          (RelSpeedKind::Longitudinal)
//! ```
//!
//! both linear in (v, ω): m_i = a_i v + b_i ω. On the RAV4 (toyota_adas.dbc) REL_SPEED is a
//! range rate: fitted over the real drive against the reference speed, the range-rate model
//! explains the stationary returns with 0.11 m/s RMS (1344 inliers) and the longitudinal one
//! with 0.15 m/s (1292).
//!
//! **Fit (per cycle).** Deterministic RANSAC with a one-target minimal set: with ω from the
//! corrected gyro, each target proposes v = (m_i − b_i ω)/a_i; the hypothesis with the most
//! targets within `inlier_mps` wins (ties: smallest squared residual), is refined by least
//! squares on its inliers and re-labelled (three rounds). Hypotheses farther than 3 % + 0.3 m/s
//! (`prior_gate_*`) from the filter's speed are not considered: a platoon moving with the host would otherwise
//! propose v ≈ 0 and outvote the roadside. Moving objects and ghosts are the outliers; every
//! track is labelled stationary or moving. The speed variance is the residual variance (never
//! below the configured track noise) over Σa². A fit resting on one object (the RAV4 sees one or
//! two stationary objects in most cycles) is used once that object has been labelled stationary
//! in `single_target_cycles` consecutive cycles. The yaw rate comes from a separate two-parameter
//! least-squares fit of (v, ω) on the inliers, used only where the geometry makes it observable
//! (σ_ω below `max_yaw_sigma_rps`): with a forward-looking radar's ±20° field of view b_i is at
//! most x_s sin 20° ≈ 1.2 m, so that is rare.
//!
//! **Output.** Cycle speeds are averaged (inverse variance) over `update_interval_s` into one
//! [`RadarAid::Speed`]; its variance adds the scale uncertainty. The relative-speed scale starts
//! at the profile's value and is calibrated online while GNSS is valid against the filter's
//! speed (the GNSS-calibrated odometer, on the radar's clock, unlike the delayed fix speed).
//! The labels feed [`super::landmark`].

use super::config::{DopplerConfig, RadarConfig, RelSpeedKind};
use super::landmark::LandmarkTracker;
use super::{RadarAid, RadarAiding, RadarContext, RadarMethod, RadarMethodReport};
use crate::nav::RadarTarget;

/// Where the radar sits and what its relative speed means.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Radar position ahead of the reference point, m.
    pub x_fwd_m: f64,
    /// Radar position left of the reference point, m.
    pub y_left_m: f64,
    /// Boresight yaw misalignment, rad, positive when the radar looks left of the car's axis.
    pub yaw_left_rad: f64,
    pub kind: RelSpeedKind,
}

impl Geometry {
    pub fn from_config(cfg: &RadarConfig) -> Self {
        Geometry {
            x_fwd_m: cfg.mount_forward_m,
            y_left_m: -cfg.mount_right_m,
            yaw_left_rad: cfg.mount_yaw_left_deg.to_radians(),
            kind: cfg.rel_speed_kind,
        }
    }

    /// (a, b) of m = a v + b ω for a stationary object at `range_m` ahead of and `right_m`
    /// right of the radar.
    pub fn coefficients(&self, range_m: f64, right_m: f64) -> (f64, f64) {
        let y = -right_m;
        match self.kind {
            RelSpeedKind::RangeRate => {
                let th = y.atan2(range_m) + self.yaw_left_rad;
                let (s, c) = th.sin_cos();
                (-c, self.y_left_m * c - self.x_fwd_m * s)
            }
            RelSpeedKind::Longitudinal => (-1.0, self.y_left_m + y),
        }
    }

    /// Position of a track relative to the reference point, (forward, left), m.
    pub fn position(&self, t: &RadarTarget) -> [f64; 2] {
        self.body_position([t.range_m, -t.lateral_m], self.yaw_left_rad)
    }

    /// A radar-frame position (forward, left) in the body frame for misalignment `yaw`.
    pub fn body_position(&self, m: [f64; 2], yaw: f64) -> [f64; 2] {
        let (s, c) = yaw.sin_cos();
        [
            self.x_fwd_m + c * m[0] - s * m[1],
            self.y_left_m + s * m[0] + c * m[1],
        ]
    }
}

/// One cycle's stationary-world fit.
#[derive(Debug, Clone, PartialEq)]
pub struct EgoFit {
    /// Host speed (ω fixed to the gyro), m/s, and its variance.
    pub v_mps: f64,
    pub v_var: f64,
    /// Yaw rate from the two-parameter fit and its variance, where observable.
    pub yaw: Option<(f64, f64)>,
    /// Per input target: labelled stationary.
    pub stationary: Vec<bool>,
    pub n_inliers: usize,
    /// Targets that entered the fit (valid, with a relative speed, in range).
    pub n_candidates: usize,
    pub residual_rms_mps: f64,
}

/// Fits the stationary-world model to one cycle. `scale` multiplies the reported relative
/// speeds, `w_rps` is the gyro's yaw rate, `v_prior_mps` the filter's speed (hypothesis gate).
pub fn fit_cycle(
    targets: &[RadarTarget],
    geo: &Geometry,
    scale: f64,
    w_rps: f64,
    v_prior_mps: f64,
    cfg: &DopplerConfig,
) -> Option<EgoFit> {
    // (index, a, b, m)
    let mut obs: Vec<(usize, f64, f64, f64)> = Vec::with_capacity(targets.len());
    for (i, t) in targets.iter().enumerate() {
        let Some(rel) = t.rel_speed_mps else { continue };
        let ok = t.valid
            && rel.is_finite()
            && rel.abs() < 150.0
            && t.range_m.is_finite()
            && t.range_m > 0.5
            && t.range_m <= cfg.max_range_m
            && t.lateral_m.is_finite()
            && t.lateral_m.abs() < 100.0;
        if ok {
            let (a, b) = geo.coefficients(t.range_m, t.lateral_m);
            obs.push((i, a, b, scale * rel));
        }
    }
    let n_cand = obs.len();
    if n_cand < cfg.min_inliers || !w_rps.is_finite() || !v_prior_mps.is_finite() {
        return None;
    }
    let gate = cfg.prior_gate_frac * v_prior_mps.abs() + cfg.prior_gate_mps;
    let resid = |v: f64, o: &(usize, f64, f64, f64)| o.3 - o.1 * v - o.2 * w_rps;
    let score = |v: f64| {
        let mut n = 0usize;
        let mut ss = 0.0;
        for o in &obs {
            let r = resid(v, o);
            if r.abs() < cfg.inlier_mps {
                n += 1;
                ss += r * r;
            }
        }
        (n, ss)
    };
    let mut best: Option<(f64, usize, f64)> = None;
    let stride = n_cand.div_ceil(cfg.ransac_iterations).max(1);
    for o in obs.iter().step_by(stride) {
        if o.1.abs() < 0.3 {
            continue;
        }
        let v = (o.3 - o.2 * w_rps) / o.1;
        if (v - v_prior_mps).abs() > gate {
            continue;
        }
        let (n, ss) = score(v);
        let better = match best {
            None => true,
            Some((_, bn, bss)) => n > bn || (n == bn && ss < bss),
        };
        if better {
            best = Some((v, n, ss));
        }
    }
    let (mut v, _, _) = best?;
    let mut inl: Vec<&(usize, f64, f64, f64)> = Vec::new();
    for _ in 0..3 {
        inl = obs
            .iter()
            .filter(|o| resid(v, o).abs() < cfg.inlier_mps)
            .collect();
        let saa: f64 = inl.iter().map(|o| o.1 * o.1).sum();
        if inl.is_empty() || saa <= 0.0 {
            return None;
        }
        v = inl.iter().map(|o| o.1 * (o.3 - o.2 * w_rps)).sum::<f64>() / saa;
    }
    let n = inl.len();
    if n < cfg.min_inliers {
        return None;
    }
    let ss: f64 = inl.iter().map(|o| resid(v, o).powi(2)).sum();
    let s2 = if n > 1 { ss / (n - 1) as f64 } else { 0.0 };
    let sigma2 = s2.max(cfg.rel_speed_sigma_mps.powi(2));
    let saa: f64 = inl.iter().map(|o| o.1 * o.1).sum();
    let v_var = sigma2 / saa;

    // Two-parameter fit for ω where the bearing spread makes it observable, re-labelled twice
    // with the fitted (v, ω) at 3σ of the residual noise (the one-parameter inlier band is
    // wide enough to let a slow object in, which would tilt ω).
    let yaw = if n >= 3 {
        let mut set: Vec<&(usize, f64, f64, f64)> = inl.clone();
        let mut result = None;
        for _ in 0..3 {
            let (mut n00, mut n01, mut n11, mut y0, mut y1) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for o in &set {
                n00 += o.1 * o.1;
                n01 += o.1 * o.2;
                n11 += o.2 * o.2;
                y0 += o.1 * o.3;
                y1 += o.2 * o.3;
            }
            let det = n00 * n11 - n01 * n01;
            if !(det > 1e-9 * n00 * n11.max(1e-12) && det > 0.0) || set.len() < 3 {
                result = None;
                break;
            }
            let v2 = (n11 * y0 - n01 * y1) / det;
            let w2 = (n00 * y1 - n01 * y0) / det;
            let r2 = |o: &(usize, f64, f64, f64)| o.3 - o.1 * v2 - o.2 * w2;
            let ss2: f64 = set.iter().map(|o| r2(o).powi(2)).sum();
            let s2 = (ss2 / (set.len() as f64 - 2.0).max(1.0)).max(cfg.rel_speed_sigma_mps.powi(2));
            result = Some((w2, s2 * n00 / det));
            let band = (3.0 * s2.sqrt()).min(cfg.inlier_mps);
            set = inl.iter().copied().filter(|o| r2(o).abs() < band).collect();
        }
        result.filter(|(w, var)| w.is_finite() && var.sqrt() < cfg.max_yaw_sigma_rps)
    } else {
        None
    };
    let mut stationary = vec![false; targets.len()];
    for o in &inl {
        stationary[o.0] = true;
    }
    Some(EgoFit {
        v_mps: v,
        v_var,
        yaw,
        stationary,
        n_inliers: n,
        n_candidates: n_cand,
        residual_rms_mps: (ss / n as f64).sqrt(),
    })
}

/// Online relative-speed scale: the profile's value as a prior, exponentially forgotten
/// weighted ratios against the filter's speed while GNSS is valid.
#[derive(Debug, Clone, PartialEq)]
struct ScaleCal {
    prior: f64,
    prior_w: f64,
    sum_w: f64,
    sum_wr: f64,
    last_t: Option<f64>,
    tau_s: f64,
    enabled: bool,
    samples: u64,
}

impl ScaleCal {
    fn new(cfg: &RadarConfig) -> Self {
        ScaleCal {
            prior: cfg.rel_speed_scale,
            prior_w: 1.0 / cfg.scale_sigma.max(1e-6).powi(2),
            sum_w: 0.0,
            sum_wr: 0.0,
            last_t: None,
            tau_s: cfg.scale_tau_s.max(1.0),
            enabled: cfg.calibrate_scale,
            samples: 0,
        }
    }

    fn value(&self) -> f64 {
        (self.prior_w * self.prior + self.sum_wr) / (self.prior_w + self.sum_w)
    }

    fn sigma(&self) -> f64 {
        (1.0 / (self.prior_w + self.sum_w)).sqrt()
    }

    /// One ratio sample (true / reported) with its variance.
    fn push(&mut self, t: f64, ratio: f64, var: f64) {
        if !(self.enabled && ratio.is_finite() && var > 0.0 && (0.5..2.0).contains(&ratio)) {
            return;
        }
        if let Some(t0) = self.last_t {
            let k = (-(t - t0).max(0.0) / self.tau_s).exp();
            self.sum_w *= k;
            self.sum_wr *= k;
        }
        self.last_t = Some(t);
        self.sum_w += 1.0 / var;
        self.sum_wr += ratio / var;
        self.samples += 1;
    }
}

/// Cycle fits collected until the next speed update.
#[derive(Debug, Clone, Default, PartialEq)]
struct SpeedAcc {
    t0: Option<f64>,
    sw: f64,
    swv: f64,
    swt: f64,
    /// Σ w·v_filter: the filter's speed over the same cycles (scale calibration).
    swf: f64,
    gnss_all: bool,
}

/// The Doppler method: per-cycle fit, speed/yaw-rate aids, landmark heading changes.
#[derive(Debug, Clone)]
pub struct DopplerAiding {
    cfg: RadarConfig,
    geo: Geometry,
    scale: ScaleCal,
    acc: SpeedAcc,
    landmarks: LandmarkTracker,
    cycles: u64,
    fits: u64,
    no_fit: u64,
    targets: u64,
    stationary: u64,
    moving: u64,
    yaw_observable: u64,
    /// Whether the last cycle's fit labelled each of its targets stationary.
    last_labels: Vec<(u16, bool)>,
    /// Consecutive stationary labels per track id.
    streaks: std::collections::HashMap<u16, u32>,
    /// Fits resting on one object not yet seen stationary long enough.
    unsupported: u64,
}

impl DopplerAiding {
    pub fn new(cfg: &RadarConfig) -> Self {
        DopplerAiding {
            cfg: *cfg,
            geo: Geometry::from_config(cfg),
            scale: ScaleCal::new(cfg),
            acc: SpeedAcc::default(),
            landmarks: LandmarkTracker::new(
                cfg.landmark,
                Geometry::from_config(cfg),
                cfg.mount_yaw_sigma_deg.to_radians(),
            ),
            cycles: 0,
            fits: 0,
            no_fit: 0,
            targets: 0,
            stationary: 0,
            moving: 0,
            yaw_observable: 0,
            last_labels: Vec::new(),
            streaks: std::collections::HashMap::new(),
            unsupported: 0,
        }
    }

    /// The relative-speed scale in use and its 1σ.
    pub fn scale(&self) -> (f64, f64) {
        (self.scale.value(), self.scale.sigma())
    }

    /// Track labels of the last cycle: (id, stationary).
    pub fn last_labels(&self) -> &[(u16, bool)] {
        &self.last_labels
    }

    fn flush_speed(&mut self, out: &mut Vec<RadarAid>) {
        let a = std::mem::take(&mut self.acc);
        if a.sw <= 0.0 {
            return;
        }
        let v = a.swv / a.sw;
        let t = a.swt / a.sw;
        let (k, sk) = (
            self.scale.value(),
            self.scale.sigma().max(self.cfg.scale_sigma_floor),
        );
        // The cycles were fitted with scale 1: v is linear in the scale.
        let v_true = v * k;
        let var =
            (k * k / a.sw).max(self.cfg.doppler.min_speed_sigma_mps.powi(2)) + (v * sk).powi(2);
        if a.gnss_all && v.abs() > 5.0 {
            let v_filter = a.swf / a.sw;
            let rv = (self.cfg.doppler.min_speed_sigma_mps.powi(2)).max(1.0 / a.sw);
            self.scale.push(t, v_filter / v, rv / (v * v));
        }
        if self.cfg.use_speed {
            out.push(RadarAid::Speed {
                t,
                v_mps: v_true,
                var,
            });
        }
    }

    fn cycle_inner(
        &mut self,
        targets: &[RadarTarget],
        ctx: &RadarContext,
        out: &mut Vec<RadarAid>,
    ) {
        self.cycles += 1;
        self.targets += targets.len() as u64;
        self.last_labels.clear();
        let d = self.cfg.doppler;
        if self
            .acc
            .t0
            .is_some_and(|t0| ctx.t - t0 >= d.update_interval_s || ctx.t < t0)
        {
            self.flush_speed(out);
        }
        let moving_host = ctx.speed_mps.abs() >= d.min_speed_mps;
        let k = self.scale.value();
        let fit = if moving_host && ctx.t.is_finite() {
            // Fitted with scale 1 so calibration and use share one number.
            fit_cycle(
                targets,
                &self.geo,
                1.0,
                ctx.yaw_rate_rps / k,
                ctx.speed_mps / k,
                &d,
            )
        } else {
            None
        };
        let Some(fit) = fit else {
            self.no_fit += 1;
            self.streaks.clear();
            self.landmarks.cycle(targets, &[], ctx, out);
            return;
        };
        self.fits += 1;
        let n_st = fit.stationary.iter().filter(|s| **s).count() as u64;
        self.stationary += n_st;
        self.moving += fit.n_candidates as u64 - n_st;
        self.last_labels = targets
            .iter()
            .zip(&fit.stationary)
            .map(|(t, s)| (t.id, *s))
            .collect();
        if let Some((w, var)) = fit.yaw {
            self.yaw_observable += 1;
            if self.cfg.use_yaw_rate {
                out.push(RadarAid::YawRate {
                    t: ctx.t,
                    w_rps: w * k,
                    var: var * k * k,
                });
            }
        }
        // Labels persist per track: a fit resting on a single object counts once that object
        // has looked stationary for a few cycles (a lone moving object is rarely that steady).
        let mut streaks = std::collections::HashMap::with_capacity(targets.len());
        for (t, st) in targets.iter().zip(&fit.stationary) {
            let prev = self.streaks.get(&t.id).copied().unwrap_or(0);
            streaks.insert(t.id, if *st { prev + 1 } else { 0 });
        }
        self.streaks = streaks;
        let supported = fit.n_inliers >= 2
            || targets.iter().zip(&fit.stationary).any(|(t, st)| {
                *st && self
                    .streaks
                    .get(&t.id)
                    .is_some_and(|n| *n >= d.single_target_cycles)
            });
        self.landmarks.cycle(targets, &fit.stationary, ctx, out);
        self.geo.yaw_left_rad = self.landmarks.misalignment().0;
        if !supported {
            self.unsupported += 1;
            return;
        }
        let w = 1.0 / fit.v_var.max(1e-12);
        let a = &mut self.acc;
        if a.t0.is_none() {
            a.t0 = Some(ctx.t);
            a.gnss_all = true;
        }
        a.sw += w;
        a.swv += w * fit.v_mps;
        a.swt += w * ctx.t;
        a.swf += w * ctx.speed_mps;
        a.gnss_all &= ctx.gnss_valid;
    }
}

impl RadarAiding for DopplerAiding {
    fn method(&self) -> RadarMethod {
        RadarMethod::Doppler
    }

    fn cycle(&mut self, targets: &[RadarTarget], ctx: &RadarContext, out: &mut Vec<RadarAid>) {
        let n0 = out.len();
        self.cycle_inner(targets, ctx, out);
        if !self.cfg.use_heading_change {
            let mut i = n0;
            while i < out.len() {
                if matches!(out[i], RadarAid::HeadingChange { .. }) {
                    out.remove(i);
                } else {
                    i += 1;
                }
            }
        }
    }

    fn report(&self) -> RadarMethodReport {
        let (k, sk) = self.scale();
        let mut counters: std::collections::BTreeMap<&'static str, u64> = [
            ("cycles", self.cycles),
            ("fits", self.fits),
            ("no_fit", self.no_fit),
            ("targets", self.targets),
            ("stationary_labels", self.stationary),
            ("moving_labels", self.moving),
            ("yaw_observable", self.yaw_observable),
            ("single_object_unsupported", self.unsupported),
            ("scale_samples", self.scale.samples),
        ]
        .into_iter()
        .collect();
        counters.extend(self.landmarks.counters());
        RadarMethodReport {
            method: RadarMethod::Doppler.as_str(),
            counters,
            estimates: [
                ("rel_speed_scale", k),
                ("rel_speed_scale_sigma", sk),
                (
                    "mount_yaw_left_deg",
                    self.landmarks.misalignment().0.to_degrees(),
                ),
                (
                    "mount_yaw_left_sigma_deg",
                    self.landmarks.misalignment().1.to_degrees(),
                ),
                // √ of the per-track bearing-bias variance charged over all emitted windows:
                // the heading error those biases may have put into the chained windows.
                (
                    "landmark_track_bias_sigma_deg",
                    self.landmarks.track_bias_var().sqrt().to_degrees(),
                ),
            ]
            .into_iter()
            .collect(),
        }
    }

    fn box_clone(&self) -> Box<dyn RadarAiding> {
        Box::new(self.clone())
    }
}

#[cfg(test)]
mod tests;
