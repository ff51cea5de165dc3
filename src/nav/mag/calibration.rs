//! 2D hard/soft-iron calibration (spec §4.2 stage 2 "Recommended implementation", §4.3, §8 rows
//! 15-17, 21) and its online learning from heading-binned samples.
//!
//! Model: the de-noised horizontal body axes trace an axis-aligned ellipse as the vehicle turns,
//! `h_x = c_x + s_x·u_x`, `h_y = c_y + s_y·u_y`, with `(u_x, u_y)` the levelled field in units of the
//! horizontal intensity. Normalising by the half ranges is the spec's equivalent of the classic
//! Honeywell `max(1, Δy/Δx)` scale factors (\[T-fix\] 1-2 of §4.2).
//!
//! Two estimators are available ([`CalibrationMethod`]):
//! - `MinMax`, the thesis's method: centres and half ranges from the extremes. To make it robust
//!   against outliers we take the extremes of the per-bin means of de-noised samples, never of raw
//!   samples; the bins are 10° wide, so the extremes are under-estimated by at most
//!   `1 − cos 5° = 0.4 %`.
//! - `LeastSquares`: a linear least-squares fit of `x² + B y² + C x + D y + E = 0` to all
//!   samples with equal total weight per heading bin (so that long straight stretches do not
//!   dominate). It uses every sample, is unbiased by the bin width and by which sample happened to
//!   be extreme, and degrades gracefully with noise; min/max of bin means is kept as the
//!   thesis-literal option and as a cross-check.
//! - `Ellipse` (default): the general conic `a x² + b xy + c y² + d x + e y + f = 0` (normalised
//!   by `a + c = 1`, which is rotation invariant), giving a full symmetric 2×2 soft-iron correction
//!   `u = W (h − c)`, `W = √M` for the ellipse `(h − c)ᵀ M (h − c) = 1`. Soft iron couples the
//!   axes in real installations (a 3 % cross term is a ±1.7° heading error the axis-aligned model
//!   cannot remove); the symmetric square root adds no rotation, so the heading reference stays the
//!   sensor's own axes. With no cross coupling it reduces to the axis-aligned fit.
//!
//! Both are refitted after dropping samples whose radial residual exceeds
//! `max(0.05, 4 robust sigmas)` (a truck passing during the loop), as long as 7/8 of the bins keep
//! samples.
//!
//! Learning (spec §4.3 \[D\]): while the navigator supplies a reference azimuth (GNSS good), nearly
//! level samples (|pitch|, |roll| ≤ 5° by default) are binned by reference heading; each bin keeps
//! its most recent 100 samples. A set is complete when the bins holding at least
//! `min_samples_per_bin` samples (10 by default = 0.2 s of 50 Hz data per 10° bin, i.e. turns at
//! up to 50°/s fill their bins) cover `min_coverage_deg` (360° by default, as the spec requires):
//! at least one full 360° of heading, 360 de-noised samples (7.2 s of turning at 50 Hz) at the very
//! least; in practice one loop, a roundabout, or four 90° turns of the same direction — a drive
//! that never heads into some directions never completes a set. Bins older than `max_bin_age_s` are emptied so a set is never mixed from
//! very different magnetic environments. A complete set produces a calibration, which replaces the
//! active one if it passes the quality and axis checks, and learning starts over (re-learning
//! whenever a new full-coverage set exists).
//!
//! Tilt: the vertical field leaks into the horizontal body axes (see [`CalibrationLearner::estimate`]);
//! the leak is predicted from the WMM and removed before the fit, so the ellipse is that of the
//! level field even on cambered roads.
//!
//! `c_z` (needed only for tilt compensation): the hard-iron offset of the vertical axis, from the
//! mean `h_z` of the same (nearly level) samples minus the expected vertical field
//! `s_z·(−Z/H)` from the WMM, with `s_z = (s_x + s_y)/2` (the vertical axis is assumed to share the
//! mean horizontal sensitivity). Without a WMM value `c_z = 0`, which is harmless while pitch and
//! roll stay small (spec §4.2 step 2).
//!
//! Axis check (spec §8 row 21): for each bin we compare the calibrated magnetic heading of the bin
//! mean with the bin's mean reference heading (converted to magnetic with the declination). A
//! correctly mounted sensor gives `A_mag − A_ref ≈ const ≈ 0`; both horizontal axes inverted give a
//! constant ≈ 180°; x/y swapped or rotated by 90° give ±90°; a single inverted axis (a mirror image)
//! makes `A_mag + A_ref` constant instead. A failed check is reported in the stats and the
//! calibration is not activated; the fix is the profile's mounting setting
//! ([`super::MagMounting`]).

use std::f64::consts::PI;

use nalgebra::{Matrix4, SMatrix, SVector, Vector4};
use serde::{Deserialize, Serialize};

use std::collections::VecDeque;

use super::azimuth::{body_from_level, wrap_2pi, wrap_pi};

/// How the ellipse is estimated from a complete learning set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CalibrationMethod {
    /// Least-squares general (rotated) ellipse: full symmetric 2×2 soft iron, equal weight per
    /// heading bin.
    #[default]
    Ellipse,
    /// Least-squares axis-aligned ellipse (the spec's model), equal weight per heading bin.
    LeastSquares,
    /// Thesis-literal min/max (of per-bin means of de-noised data).
    MinMax,
}

/// Result of the sensor-axis sanity check against the reference azimuth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum AxisCheck {
    /// Calibrated heading follows the reference; `offset_deg` = mean (mag − ref) (mounting yaw,
    /// declination and reference errors).
    Consistent { offset_deg: f64 },
    /// Heading ≈ reference + 180°: both horizontal axes inverted.
    Reversed { offset_deg: f64 },
    /// Heading ≈ reference ± 90°: x and y swapped / sensor rotated by a quarter turn.
    Rotated { offset_deg: f64 },
    /// Heading follows the reference backwards (one axis sign inverted).
    Mirrored { sum_deg: f64 },
    /// No consistent relation (disturbed data or a wrong model).
    Inconsistent { resultant: f64 },
}

impl AxisCheck {
    pub fn is_ok(&self) -> bool {
        matches!(self, AxisCheck::Consistent { .. })
    }
}

/// A learned (or loaded) 2D hard/soft-iron calibration, in sensor units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MagCalibration {
    /// Hard-iron centres c_x, c_y, c_z.
    pub center: [f64; 3],
    /// Soft-iron half ranges s_x, s_y (the horizontal intensity as seen by each axis).
    pub half_range: [f64; 2],
    /// Full horizontal soft-iron correction W (sensor units → normalised, `u = W (h − c)`), from
    /// the `ellipse` method; when present it supersedes `half_range` (which then reports the
    /// ellipse's axis-aligned extents).
    pub soft_iron_xy: Option<[[f64; 2]; 2]>,
    /// Scale of the vertical axis, `(s_x + s_y)/2` unless loaded otherwise.
    pub s_z: f64,
    /// Whether `center[2]` came from the WMM vertical field (false: c_z = 0).
    pub c_z_from_wmm: bool,
    /// Constant heading correction subtracted from the magnetic heading, radians (mounting yaw).
    pub heading_offset_rad: f64,
    /// Heading coverage of the learning set, degrees (360 for a complete set).
    pub heading_coverage_deg: f64,
    /// Number of samples in the learning set.
    pub samples: u64,
    /// Time of the sample that completed the learning set (NaN when loaded without one;
    /// JSON `null`).
    #[serde(with = "crate::nav::saved_state::nan_as_null")]
    pub learned_at_t: f64,
    pub method: CalibrationMethod,
    /// RMS of `|u| − 1` over the bin means (normalised units): the ellipse-model residual
    /// (NaN when not fitted; JSON `null`).
    #[serde(with = "crate::nav::saved_state::nan_as_null")]
    pub fit_rms: f64,
    /// The axis check of the learning set, if one was run.
    pub axis_check: Option<AxisCheck>,
}

impl Default for MagCalibration {
    fn default() -> Self {
        MagCalibration {
            center: [0.0; 3],
            half_range: [1.0, 1.0],
            soft_iron_xy: None,
            s_z: 1.0,
            c_z_from_wmm: false,
            heading_offset_rad: 0.0,
            heading_coverage_deg: 0.0,
            samples: 0,
            learned_at_t: f64::NAN,
            method: CalibrationMethod::Ellipse,
            fit_rms: f64::NAN,
            axis_check: None,
        }
    }
}

impl MagCalibration {
    /// True when the scales are finite and positive (a loaded file may be garbage).
    pub fn is_usable(&self) -> bool {
        self.center.iter().all(|c| c.is_finite())
            && self.half_range.iter().all(|s| s.is_finite() && *s > 0.0)
            && self.s_z.is_finite()
            && self.s_z > 0.0
            && self.heading_offset_rad.is_finite()
            && self.soft_iron_xy.is_none_or(|w| {
                w.iter().flatten().all(|v| v.is_finite())
                    && w[0][0] * w[1][1] - w[0][1] * w[1][0] > 0.0
            })
    }

    /// Normalised body-frame field `u` (units of the horizontal intensity).
    pub fn normalize(&self, h: [f64; 3]) -> [f64; 3] {
        let dx = h[0] - self.center[0];
        let dy = h[1] - self.center[1];
        let uz = (h[2] - self.center[2]) / self.s_z;
        match self.soft_iron_xy {
            Some(w) => [w[0][0] * dx + w[0][1] * dy, w[1][0] * dx + w[1][1] * dy, uz],
            None => [dx / self.half_range[0], dy / self.half_range[1], uz],
        }
    }
}

/// Learning parameters (a subset of [`super::MagConfig`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnSpec {
    pub bins: usize,
    pub min_samples_per_bin: u64,
    /// Heading coverage (filled bins) that completes a set, degrees.
    pub min_coverage_deg: f64,
    /// Samples kept per bin (the most recent ones).
    pub max_samples_per_bin: usize,
    pub max_tilt_rad: f64,
    pub max_bin_age_s: f64,
    pub method: CalibrationMethod,
    pub max_fit_rms: f64,
    pub max_axis_ratio: f64,
    pub learn_heading_offset: bool,
}

/// One learning sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnSample {
    pub t: f64,
    pub h: [f64; 3],
    pub pitch_rad: f64,
    pub roll_rad: f64,
    /// True reference azimuth.
    pub reference_azimuth_rad: f64,
    /// Declination at the sample (to compare magnetic headings).
    pub declination_rad: f64,
    /// −Z/H from the WMM (the level-frame vertical field in units of H, z up), if known.
    pub expected_u_z: Option<f64>,
}

#[derive(Debug, Clone, Default)]
struct Bin {
    /// The most recent samples of this heading bin (bounded: a long straight stretch must not
    /// grow memory or outweigh the other headings).
    samples: VecDeque<LearnSample>,
    /// Samples seen by this bin in the current set (stored or not).
    seen: u64,
    last_t: f64,
}

/// Why a complete learning set did not produce an active calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LearnOutcome {
    /// Set complete, calibration accepted.
    Accepted,
    /// The fit failed or its residual / axis ratio is implausible.
    BadFit,
    /// The axis check failed.
    AxisMismatch(AxisCheck),
}

/// Online learner of [`MagCalibration`] from heading-binned samples.
#[derive(Debug, Clone)]
pub struct CalibrationLearner {
    spec: LearnSpec,
    bins: Vec<Bin>,
}

/// Normalised body-frame field predicted for a sample: the WMM field direction (horizontal part of
/// unit length towards magnetic north, vertical part −Z/H) rotated into the body frame with the
/// reference azimuth, pitch and roll.
fn predicted_body(s: &LearnSample, u_z: f64) -> [f64; 3] {
    let (sd, cd) = s.declination_rad.sin_cos();
    body_from_level(
        [sd, cd, u_z],
        s.reference_azimuth_rad,
        s.pitch_rad,
        s.roll_rad,
    )
}

impl CalibrationLearner {
    pub fn new(spec: LearnSpec) -> Self {
        let bins = spec.bins.clamp(4, 360);
        let min_samples_per_bin = spec.min_samples_per_bin.max(1);
        let max_samples_per_bin = spec.max_samples_per_bin.max(min_samples_per_bin as usize);
        CalibrationLearner {
            spec: LearnSpec {
                bins,
                min_samples_per_bin,
                max_samples_per_bin,
                ..spec
            },
            bins: vec![Bin::default(); bins],
        }
    }

    pub fn reset(&mut self) {
        for b in self.bins.iter_mut() {
            *b = Bin::default();
        }
    }

    /// Heading coverage of the current set, degrees.
    pub fn coverage_deg(&self) -> f64 {
        let filled = self
            .bins
            .iter()
            .filter(|b| b.samples.len() as u64 >= self.spec.min_samples_per_bin)
            .count();
        360.0 * filled as f64 / self.bins.len() as f64
    }

    pub fn is_complete(&self) -> bool {
        self.coverage_deg() >= self.spec.min_coverage_deg.min(360.0) - 1e-9
    }

    /// Add a sample; returns false if it was not usable for learning (tilt, NaN).
    pub fn add(&mut self, s: &LearnSample) -> bool {
        // Written so that NaN attitudes fail the test.
        let level = s.pitch_rad.abs() <= self.spec.max_tilt_rad
            && s.roll_rad.abs() <= self.spec.max_tilt_rad;
        let finite = s.reference_azimuth_rad.is_finite()
            && s.declination_rad.is_finite()
            && s.t.is_finite()
            && s.h.iter().all(|v| v.is_finite());
        if !(level && finite) {
            return false;
        }
        for b in self.bins.iter_mut() {
            if b.seen > 0 && s.t - b.last_t > self.spec.max_bin_age_s {
                *b = Bin::default();
            }
        }
        let ref_mag = wrap_2pi(s.reference_azimuth_rad - s.declination_rad);
        let nb = self.bins.len();
        let idx = ((ref_mag / (2.0 * PI) * nb as f64).floor() as usize).min(nb - 1);
        let cap = self.spec.max_samples_per_bin;
        let b = &mut self.bins[idx];
        b.seen += 1;
        b.last_t = s.t;
        if b.samples.len() >= cap {
            b.samples.pop_front();
        }
        b.samples.push_back(*s);
        true
    }

    /// Estimate a calibration from the current bins (every bin must hold ≥ 1 sample). Does not
    /// check quality; see [`Self::finish`].
    ///
    /// The vertical field leaks into the horizontal body axes when the vehicle is tilted (1° of
    /// roll moves h_x by tan(dip)·1.7 % of H: 6 % at Kingston's 73° dip), and road crossfall has the
    /// same sign relative to the car on every heading, so it would be absorbed into the hard iron
    /// and then counted twice by the tilt compensation. When the WMM vertical field is known, each
    /// sample's leak is therefore predicted from its pitch, roll and reference azimuth and removed
    /// before fitting, `h − s·(b(p, r) − b(0, 0))`; since the leak scales with the unknown s, the fit
    /// is iterated (it converges geometrically, with the leak fraction as the ratio).
    pub fn estimate(&self, t: f64) -> Option<MagCalibration> {
        // Bins with any sample take part; together they must span the required coverage.
        let nonempty = self.bins.iter().filter(|b| !b.samples.is_empty()).count();
        let span_deg = 360.0 * nonempty as f64 / self.bins.len() as f64;
        if span_deg < self.spec.min_coverage_deg.min(360.0) - 1e-9 {
            return None;
        }
        let all_uz = self.bins.iter().all(|b| {
            b.samples
                .iter()
                .all(|s| s.expected_u_z.is_some_and(f64::is_finite))
        });
        let scale = self
            .bins
            .iter()
            .flat_map(|b| b.samples.iter())
            .map(|s| s.h[0].abs().max(s.h[1].abs()))
            .fold(0.0, f64::max);
        if !positive(scale) {
            return None;
        }
        let mut ellipse: Option<Ellipse> = None;
        let mut kept: Vec<Vec<[f64; 2]>> = Vec::new();
        // Pass 1 fits everything; later passes drop outliers (radial residual beyond
        // max(0.05, 4 robust sigmas) of the previous fit: a truck passing during the loop) and
        // refine the tilt-leak correction with the previous pass's scales.
        for _ in 0..4 {
            let corrected: Vec<Vec<[f64; 2]>> = self
                .bins
                .iter()
                .map(|b| {
                    b.samples
                        .iter()
                        .map(
                            |s| match (ellipse.and_then(|e| e.inverse()), s.expected_u_z) {
                                (Some(wi), Some(uz)) if all_uz => {
                                    let tilted = predicted_body(s, uz);
                                    let level = predicted_body(
                                        &LearnSample {
                                            pitch_rad: 0.0,
                                            roll_rad: 0.0,
                                            ..*s
                                        },
                                        uz,
                                    );
                                    let (dx, dy) = (tilted[0] - level[0], tilted[1] - level[1]);
                                    [
                                        s.h[0] - (wi[0][0] * dx + wi[0][1] * dy),
                                        s.h[1] - (wi[1][0] * dx + wi[1][1] * dy),
                                    ]
                                }
                                _ => [s.h[0], s.h[1]],
                            },
                        )
                        .collect()
                })
                .collect();
            kept = match ellipse {
                Some(e) => reject_outliers(&corrected, &e)?,
                None => corrected,
            };
            ellipse = Some(fit_ellipse(&kept, scale, self.spec.method)?);
        }
        let corrected = kept;
        let e = ellipse?;
        let [cx, cy] = e.c;
        let [sx, sy] = e.half_ranges()?;
        let s_z = (sx + sy) / 2.0;
        // c_z = mean over bins of mean(h_z − s_z·b_z), b_z the predicted vertical body component.
        let (cz, cz_wmm) = if all_uz {
            let per_bin: Vec<f64> = self
                .bins
                .iter()
                .filter(|b| !b.samples.is_empty())
                .map(|b| {
                    b.samples
                        .iter()
                        .map(|s| s.h[2] - s_z * predicted_body(s, s.expected_u_z.unwrap_or(0.0))[2])
                        .sum::<f64>()
                        / b.samples.len() as f64
                })
                .collect();
            (per_bin.iter().sum::<f64>() / per_bin.len() as f64, true)
        } else {
            (0.0, false)
        };
        let mut cal = MagCalibration {
            center: [cx, cy, cz],
            half_range: [sx, sy],
            soft_iron_xy: (self.spec.method == CalibrationMethod::Ellipse).then_some(e.w),
            s_z,
            c_z_from_wmm: cz_wmm,
            heading_offset_rad: 0.0,
            heading_coverage_deg: self.coverage_deg(),
            samples: self.bins.iter().map(|b| b.seen).sum(),
            learned_at_t: t,
            method: self.spec.method,
            fit_rms: 0.0,
            axis_check: None,
        };
        // Bins emptied by the outlier rejection take no part in the residual and the axis check.
        let means: Vec<Option<[f64; 2]>> = corrected
            .iter()
            .map(|c| (!c.is_empty()).then(|| mean2(c)))
            .collect();
        let radial: Vec<f64> = means
            .iter()
            .flatten()
            .map(|m| {
                let u = cal.normalize([m[0], m[1], 0.0]);
                u[0].hypot(u[1]) - 1.0
            })
            .collect();
        cal.fit_rms = (radial.iter().map(|r| r * r).sum::<f64>() / radial.len() as f64).sqrt();
        cal.axis_check = Some(self.axis_check(&cal, &means));
        Some(cal)
    }

    fn axis_check(&self, cal: &MagCalibration, means: &[Option<[f64; 2]>]) -> AxisCheck {
        let (mut ds, mut dc, mut ss, mut sc) = (0.0, 0.0, 0.0, 0.0);
        let mut k = 0usize;
        for (b, m) in self
            .bins
            .iter()
            .zip(means)
            .filter_map(|(b, m)| m.map(|m| (b, m)))
        {
            k += 1;
            let u = cal.normalize([m[0], m[1], 0.0]);
            // Samples are nearly level (and leak-corrected): the heading of the bin mean without tilt compensation.
            let a_mag = (-u[0]).atan2(u[1]);
            let (rs, rc) = b.samples.iter().fold((0.0, 0.0), |(rs, rc), s| {
                let a = s.reference_azimuth_rad - s.declination_rad;
                (rs + a.sin(), rc + a.cos())
            });
            let a_ref = rs.atan2(rc);
            ds += (a_mag - a_ref).sin();
            dc += (a_mag - a_ref).cos();
            ss += (a_mag + a_ref).sin();
            sc += (a_mag + a_ref).cos();
        }
        let k = k.max(1) as f64;
        let r_same = ds.hypot(dc) / k;
        let r_mirror = ss.hypot(sc) / k;
        const MIN_R: f64 = 0.9;
        if r_mirror > r_same && r_mirror > MIN_R {
            return AxisCheck::Mirrored {
                sum_deg: wrap_2pi(ss.atan2(sc)).to_degrees(),
            };
        }
        if r_same <= MIN_R {
            return AxisCheck::Inconsistent {
                resultant: r_same.max(r_mirror),
            };
        }
        let offset = wrap_pi(ds.atan2(dc));
        let offset_deg = offset.to_degrees();
        if offset_deg.abs() < 45.0 {
            AxisCheck::Consistent { offset_deg }
        } else if offset_deg.abs() > 135.0 {
            AxisCheck::Reversed { offset_deg }
        } else {
            AxisCheck::Rotated { offset_deg }
        }
    }

    /// Called after [`Self::add`] when the set is complete: estimate, check, and start a new set.
    pub fn finish(&mut self, t: f64) -> (LearnOutcome, Option<MagCalibration>) {
        let est = self.estimate(t);
        self.reset();
        let Some(mut cal) = est else {
            return (LearnOutcome::BadFit, None);
        };
        let ratio = cal.half_range[0] / cal.half_range[1];
        let plausible = cal.fit_rms <= self.spec.max_fit_rms
            && ratio <= self.spec.max_axis_ratio
            && ratio >= 1.0 / self.spec.max_axis_ratio;
        if !plausible {
            return (LearnOutcome::BadFit, Some(cal));
        }
        match cal.axis_check {
            Some(AxisCheck::Consistent { offset_deg }) => {
                if self.spec.learn_heading_offset {
                    cal.heading_offset_rad = offset_deg.to_radians();
                }
                (LearnOutcome::Accepted, Some(cal))
            }
            Some(other) => (LearnOutcome::AxisMismatch(other), Some(cal)),
            None => (LearnOutcome::BadFit, Some(cal)),
        }
    }
}

/// A fitted ellipse: `u = W (h − c)` lies on the unit circle.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ellipse {
    c: [f64; 2],
    w: [[f64; 2]; 2],
}

impl Ellipse {
    fn axis_aligned(cx: f64, cy: f64, sx: f64, sy: f64) -> Option<Ellipse> {
        (positive(sx) && positive(sy) && cx.is_finite() && cy.is_finite()).then_some(Ellipse {
            c: [cx, cy],
            w: [[1.0 / sx, 0.0], [0.0, 1.0 / sy]],
        })
    }

    fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (dx, dy) = (p[0] - self.c[0], p[1] - self.c[1]);
        [
            self.w[0][0] * dx + self.w[0][1] * dy,
            self.w[1][0] * dx + self.w[1][1] * dy,
        ]
    }

    /// W⁻¹ (normalised → sensor units).
    fn inverse(&self) -> Option<[[f64; 2]; 2]> {
        let w = &self.w;
        let det = w[0][0] * w[1][1] - w[0][1] * w[1][0];
        positive(det.abs()).then(|| {
            [
                [w[1][1] / det, -w[0][1] / det],
                [-w[1][0] / det, w[0][0] / det],
            ]
        })
    }

    /// Axis-aligned half extents of the ellipse: √diag(W⁻¹W⁻ᵀ).
    fn half_ranges(&self) -> Option<[f64; 2]> {
        let wi = self.inverse()?;
        let r = [wi[0][0].hypot(wi[0][1]), wi[1][0].hypot(wi[1][1])];
        (positive(r[0]) && positive(r[1])).then_some(r)
    }
}

/// Radial residual of a point against an ellipse.
fn radial_residual(p: [f64; 2], e: &Ellipse) -> f64 {
    let u = e.apply(p);
    u[0].hypot(u[1]) - 1.0
}

/// Keep the points within `max(0.05, 4·1.4826·MAD)` of the ellipse; `None` if fewer than 7/8 of
/// the occupied bins keep a sample (the coverage would no longer support the fit).
fn reject_outliers(bins: &[Vec<[f64; 2]>], e: &Ellipse) -> Option<Vec<Vec<[f64; 2]>>> {
    let mut abs_res: Vec<f64> = bins
        .iter()
        .flatten()
        .map(|p| radial_residual(*p, e).abs())
        .collect();
    if abs_res.is_empty() {
        return None;
    }
    let mid = abs_res.len() / 2;
    let (_, median, _) = abs_res.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let tau = (4.0 * 1.4826 * *median).max(0.05);
    let kept: Vec<Vec<[f64; 2]>> = bins
        .iter()
        .map(|b| {
            b.iter()
                .copied()
                .filter(|p| radial_residual(*p, e).abs() <= tau)
                .collect()
        })
        .collect();
    let before = bins.iter().filter(|b| !b.is_empty()).count();
    let filled = kept.iter().filter(|b| !b.is_empty()).count();
    (8 * filled >= 7 * before).then_some(kept)
}

/// `x > 0`, false for NaN.
fn positive(x: f64) -> bool {
    x > 0.0
}

fn mean2(v: &[[f64; 2]]) -> [f64; 2] {
    let n = v.len().max(1) as f64;
    let (x, y) = v.iter().fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
    [x / n, y / n]
}

/// Fit an ellipse to per-bin horizontal samples (equal total weight per bin).
fn fit_ellipse(bins: &[Vec<[f64; 2]>], scale: f64, method: CalibrationMethod) -> Option<Ellipse> {
    match method {
        CalibrationMethod::MinMax => {
            let means: Vec<[f64; 2]> = bins
                .iter()
                .filter(|b| !b.is_empty())
                .map(|b| mean2(b))
                .collect();
            let ext = |i: usize| {
                means.iter().fold((f64::MAX, f64::MIN), |(lo, hi), m| {
                    (lo.min(m[i]), hi.max(m[i]))
                })
            };
            let (xmin, xmax) = ext(0);
            let (ymin, ymax) = ext(1);
            Ellipse::axis_aligned(
                (xmax + xmin) / 2.0,
                (ymax + ymin) / 2.0,
                (xmax - xmin) / 2.0,
                (ymax - ymin) / 2.0,
            )
        }
        CalibrationMethod::LeastSquares => {
            // x² + B y² + C x + D y + E = 0 in coordinates divided by `scale` (conditioning).
            let mut m = Matrix4::<f64>::zeros();
            let mut v = Vector4::<f64>::zeros();
            for b in bins {
                let w = 1.0 / b.len().max(1) as f64;
                for p in b {
                    let (x, y) = (p[0] / scale, p[1] / scale);
                    let phi = Vector4::new(y * y, x, y, 1.0);
                    m += w * phi * phi.transpose();
                    v += w * (-x * x) * phi;
                }
            }
            let p = m.lu().solve(&v)?;
            let (bb, c, d, e) = (p[0], p[1], p[2], p[3]);
            if !positive(bb) {
                return None;
            }
            let g = c * c / 4.0 + d * d / (4.0 * bb) - e;
            if !positive(g) {
                return None;
            }
            Ellipse::axis_aligned(
                -c / 2.0 * scale,
                -d / (2.0 * bb) * scale,
                g.sqrt() * scale,
                (g / bb).sqrt() * scale,
            )
        }
        CalibrationMethod::Ellipse => {
            // General conic a x² + b xy + c y² + d x + e y + f = 0 with the rotation-invariant
            // normalisation a + c = 1: a(x² − y²) + b xy + d x + e y + f = −y², linear in
            // (a, b, d, e, f).
            let mut m = SMatrix::<f64, 5, 5>::zeros();
            let mut v = SVector::<f64, 5>::zeros();
            for bin in bins {
                let w = 1.0 / bin.len().max(1) as f64;
                for p in bin {
                    let (x, y) = (p[0] / scale, p[1] / scale);
                    let phi = SVector::<f64, 5>::new(x * x - y * y, x * y, x, y, 1.0);
                    m += w * phi * phi.transpose();
                    v += w * (-y * y) * phi;
                }
            }
            let p = m.lu().solve(&v)?;
            let (a, b, d, e, f) = (p[0], p[1], p[2], p[3], p[4]);
            let c = 1.0 - a;
            // Q = [[a, b/2], [b/2, c]] must be positive definite (trace 1 > 0, so det > 0).
            let det_q = a * c - b * b / 4.0;
            if !positive(det_q) {
                return None;
            }
            // Centre: −½ Q⁻¹ [d, e].
            let cx = -0.5 * (c * d - 0.5 * b * e) / det_q;
            let cy = -0.5 * (a * e - 0.5 * b * d) / det_q;
            let g = a * cx * cx + b * cx * cy + c * cy * cy - f;
            if !positive(g) {
                return None;
            }
            // M = Q/g; W = √M (symmetric square root of a 2×2 SPD matrix:
            // √M = (M + √det M · I) / √(tr M + 2√det M)).
            let (m00, m01, m11) = (a / g, 0.5 * b / g, c / g);
            let sd = (m00 * m11 - m01 * m01).sqrt();
            let k = (m00 + m11 + 2.0 * sd).sqrt();
            if !positive(k) {
                return None;
            }
            let w = [[(m00 + sd) / k, m01 / k], [m01 / k, (m11 + sd) / k]];
            let e = Ellipse {
                c: [cx * scale, cy * scale],
                w: [
                    [w[0][0] / scale, w[0][1] / scale],
                    [w[1][0] / scale, w[1][1] / scale],
                ],
            };
            let finite =
                e.c.iter()
                    .chain(e.w.iter().flatten())
                    .all(|v| v.is_finite());
            finite.then_some(e)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::mag::azimuth::tests::{body_field, enu_from_xyz};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn spec(method: CalibrationMethod) -> LearnSpec {
        LearnSpec {
            bins: 36,
            min_samples_per_bin: 25,
            min_coverage_deg: 360.0,
            max_samples_per_bin: 100,
            max_tilt_rad: 4f64.to_radians(),
            max_bin_age_s: 1800.0,
            method,
            max_fit_rms: 0.05,
            max_axis_ratio: 2.0,
            learn_heading_offset: false,
        }
    }

    /// Kingston-like field (nT): H = 15 000 north, D = −12.5°, Z = 50 000 down.
    const H_NT: f64 = 15_000.0;
    const Z_NT: f64 = 50_000.0;
    const D_DEG: f64 = -12.5;
    // Known distortion: hard iron (nT), soft-iron gains per axis.
    const HARD: [f64; 3] = [4_000.0, -2_500.0, 1_500.0];
    const GAIN: [f64; 3] = [1.25, 0.85, 1.05];

    fn enu() -> [f64; 3] {
        let d = D_DEG.to_radians();
        enu_from_xyz(H_NT * d.cos(), H_NT * d.sin(), Z_NT)
    }

    fn sensor(true_az: f64, pitch: f64, roll: f64) -> [f64; 3] {
        let b = body_field(enu(), true_az, pitch, roll);
        [
            HARD[0] + GAIN[0] * b[0],
            HARD[1] + GAIN[1] * b[1],
            HARD[2] + GAIN[2] * b[2],
        ]
    }

    /// One full turn at `rate_dps` sampled at 50 Hz with white noise of `noise_nt` per axis
    /// (the residual noise after DCT de-noising) and ±1° of road tilt.
    fn turn(learner: &mut CalibrationLearner, rate_dps: f64, noise_nt: f64, seed: u64) -> f64 {
        turn_tilted(learner, rate_dps, noise_nt, seed, 0.0, true, |_| 0.0)
    }

    /// As [`turn`], with a constant crossfall roll added and the WMM vertical field optional.
    fn turn_tilted(
        learner: &mut CalibrationLearner,
        rate_dps: f64,
        noise_nt: f64,
        seed: u64,
        crossfall_deg: f64,
        with_wmm: bool,
        bump_x_nt: fn(f64) -> f64,
    ) -> f64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let nd = Normal::new(0.0, noise_nt).unwrap();
        let n = (360.0 / rate_dps * 50.0) as usize + 10;
        let mut t = 0.0;
        for i in 0..n {
            t = i as f64 / 50.0;
            let az = wrap_2pi((30.0 + rate_dps * t).to_radians());
            let pitch = (1.0f64).to_radians() * (0.3 * t).sin();
            let roll = (crossfall_deg + (0.5 * t).cos()).to_radians();
            let mut h = sensor(az, pitch, roll);
            for v in h.iter_mut() {
                *v += nd.sample(&mut rng);
            }
            h[0] += bump_x_nt(t);
            learner.add(&LearnSample {
                t,
                h,
                pitch_rad: pitch,
                roll_rad: roll,
                reference_azimuth_rad: az,
                declination_rad: D_DEG.to_radians(),
                expected_u_z: with_wmm.then_some(-Z_NT / H_NT),
            });
        }
        t
    }

    fn assert_recovered(cal: &MagCalibration, tol: f64) {
        // Relative to the horizontal field seen by the axis (the scale of the ellipse).
        for i in 0..2 {
            let s_true = GAIN[i] * H_NT;
            let e_c = (cal.center[i] - HARD[i]).abs() / s_true;
            let e_s = (cal.half_range[i] / s_true - 1.0).abs();
            eprintln!(
                "{:?} axis {i}: centre {:.3} %, half range {:.3} %",
                cal.method,
                100.0 * e_c,
                100.0 * e_s
            );
            assert!(e_c < tol, "axis {i}: centre error {:.3} %", 100.0 * e_c);
            assert!(e_s < tol, "axis {i}: half-range error {:.3} %", 100.0 * e_s);
        }
    }

    #[test]
    fn least_squares_recovers_hard_and_soft_iron_from_a_full_turn() {
        for method in [CalibrationMethod::LeastSquares, CalibrationMethod::Ellipse] {
            recover_with(method);
        }
    }

    fn recover_with(method: CalibrationMethod) {
        let mut l = CalibrationLearner::new(spec(method));
        let t = turn(&mut l, 15.0, 150.0, 11);
        assert!(l.is_complete(), "coverage {}", l.coverage_deg());
        let (outcome, cal) = l.finish(t);
        let cal = cal.unwrap();
        assert_eq!(outcome, LearnOutcome::Accepted, "{cal:?}");
        assert_recovered(&cal, 0.01);
        assert!(cal.fit_rms < 0.01);
        assert_eq!(cal.heading_coverage_deg, 360.0);
        // c_z: vertical hard iron from the WMM vertical field; the vertical gain is (by
        // assumption) the mean horizontal gain, so compare with that model's expectation.
        let s_z = (GAIN[0] + GAIN[1]) / 2.0 * H_NT;
        let cz_model = HARD[2] + (GAIN[2] - (GAIN[0] + GAIN[1]) / 2.0) * (-Z_NT);
        assert!((cal.s_z / s_z - 1.0).abs() < 0.01);
        assert!(
            (cal.center[2] - cz_model).abs() / s_z < 0.05,
            "c_z {}",
            cal.center[2]
        );
        match cal.axis_check {
            Some(AxisCheck::Consistent { offset_deg }) => assert!(offset_deg.abs() < 1.0),
            other => panic!("{other:?}"),
        }
        // Learning restarts after a finished set.
        assert_eq!(l.coverage_deg(), 0.0);
    }

    #[test]
    fn general_ellipse_removes_cross_coupled_soft_iron() {
        // Symmetric soft iron with 3 % cross coupling (the simulator's default).
        let s_xy = [[1.06, 0.03], [0.03, 0.95]];
        let hard = [8_000.0, -5_000.0];
        let d = D_DEG.to_radians();
        let distorted = |az: f64| {
            let b = body_field(enu(), az, 0.0, 0.0);
            [
                hard[0] + s_xy[0][0] * b[0] + s_xy[0][1] * b[1],
                hard[1] + s_xy[1][0] * b[0] + s_xy[1][1] * b[1],
                b[2],
            ]
        };
        let mut worst = [0.0f64; 2];
        for (k, method) in [CalibrationMethod::LeastSquares, CalibrationMethod::Ellipse]
            .into_iter()
            .enumerate()
        {
            let mut l = CalibrationLearner::new(spec(method));
            let mut rng = ChaCha8Rng::seed_from_u64(41);
            let nd = Normal::new(0.0, 100.0).unwrap();
            for i in 0..1300 {
                let az = (360.0 * i as f64 / 1200.0).to_radians();
                let mut h = distorted(az);
                h[0] += nd.sample(&mut rng);
                h[1] += nd.sample(&mut rng);
                l.add(&LearnSample {
                    t: i as f64 / 50.0,
                    h,
                    pitch_rad: 0.0,
                    roll_rad: 0.0,
                    reference_azimuth_rad: az,
                    declination_rad: d,
                    expected_u_z: None,
                });
            }
            let (outcome, cal) = l.finish(26.0);
            assert_eq!(outcome, LearnOutcome::Accepted);
            let cal = cal.unwrap();
            for a_deg in 0..360 {
                let az = (a_deg as f64).to_radians();
                let u = cal.normalize(distorted(az));
                let heading = (-u[0]).atan2(u[1]);
                worst[k] = worst[k].max(wrap_pi(heading - (az - d)).abs().to_degrees());
            }
            if method == CalibrationMethod::Ellipse {
                // W = S⁻¹/H for a symmetric S.
                let w = cal.soft_iron_xy.unwrap();
                let det = s_xy[0][0] * s_xy[1][1] - s_xy[0][1] * s_xy[1][0];
                let s_inv = [
                    [s_xy[1][1] / det, -s_xy[0][1] / det],
                    [-s_xy[1][0] / det, s_xy[0][0] / det],
                ];
                for i in 0..2 {
                    for j in 0..2 {
                        assert!((w[i][j] * H_NT - s_inv[i][j]).abs() < 0.01, "{w:?}");
                    }
                    assert!((cal.center[i] - hard[i]).abs() < 0.01 * H_NT);
                }
            }
        }
        eprintln!(
            "max heading error: axis-aligned {:.2}°, general ellipse {:.2}°",
            worst[0], worst[1]
        );
        assert!(worst[0] > 1.0, "axis-aligned {}", worst[0]);
        assert!(worst[1] < 0.3, "ellipse {}", worst[1]);
    }

    #[test]
    fn tilt_leak_correction_handles_road_crossfall() {
        // 2.5° of constant crossfall leaks sin(2.5°)·Z = 15 % of H into h_x on every heading.
        let mut l = CalibrationLearner::new(spec(CalibrationMethod::LeastSquares));
        let t = turn_tilted(&mut l, 15.0, 150.0, 21, 2.5, true, |_| 0.0);
        let (outcome, cal) = l.finish(t);
        assert_eq!(outcome, LearnOutcome::Accepted);
        assert_recovered(&cal.unwrap(), 0.01);
        // Without the WMM vertical field the leak lands in the hard iron.
        let mut l = CalibrationLearner::new(spec(CalibrationMethod::LeastSquares));
        let t = turn_tilted(&mut l, 15.0, 150.0, 21, 2.5, false, |_| 0.0);
        let cal = l.finish(t).1.unwrap();
        let e_cx = (cal.center[0] - HARD[0]).abs() / (GAIN[0] * H_NT);
        assert!(e_cx > 0.05, "uncorrected centre error only {e_cx}");
    }

    #[test]
    fn a_truck_during_the_loop_is_rejected_as_outlier() {
        // 0.5 H on x for 1.2 s (≈ 18° of the turn, two bins) at t = 10 s.
        let bump = |t: f64| {
            if (10.0..11.2).contains(&t) {
                0.5 * H_NT
            } else {
                0.0
            }
        };
        let mut l = CalibrationLearner::new(spec(CalibrationMethod::LeastSquares));
        let t = turn_tilted(&mut l, 15.0, 150.0, 31, 0.0, true, bump);
        let (outcome, cal) = l.finish(t);
        assert_eq!(outcome, LearnOutcome::Accepted);
        assert_recovered(&cal.unwrap(), 0.01);
    }

    #[test]
    fn min_max_recovers_within_one_percent() {
        let mut l = CalibrationLearner::new(spec(CalibrationMethod::MinMax));
        let t = turn(&mut l, 15.0, 150.0, 12);
        let (outcome, cal) = l.finish(t);
        assert_eq!(outcome, LearnOutcome::Accepted);
        assert_recovered(&cal.unwrap(), 0.01);
    }

    #[test]
    fn incomplete_coverage_is_not_a_calibration() {
        let mut l = CalibrationLearner::new(spec(CalibrationMethod::LeastSquares));
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let nd = Normal::new(0.0, 50.0).unwrap();
        // 300° of a turn only.
        for i in 0..1000 {
            let t = i as f64 / 50.0;
            let az = (300.0 * i as f64 / 1000.0).to_radians();
            let mut h = sensor(az, 0.0, 0.0);
            h[0] += nd.sample(&mut rng);
            l.add(&LearnSample {
                t,
                h,
                pitch_rad: 0.0,
                roll_rad: 0.0,
                reference_azimuth_rad: az,
                declination_rad: D_DEG.to_radians(),
                expected_u_z: None,
            });
        }
        assert!(!l.is_complete());
        assert!(l.coverage_deg() < 310.0 && l.coverage_deg() > 280.0);
        assert!(l.estimate(20.0).is_none());
    }

    #[test]
    fn partial_coverage_calibrates_only_when_allowed() {
        let arc = |min_cov: f64| {
            let mut l = CalibrationLearner::new(LearnSpec {
                min_coverage_deg: min_cov,
                ..spec(CalibrationMethod::Ellipse)
            });
            let mut rng = ChaCha8Rng::seed_from_u64(8);
            let nd = Normal::new(0.0, 100.0).unwrap();
            // 285° of heading, never pointing between 285° and 360° (magnetic ≈ true + 12.5°).
            for i in 0..2000 {
                let az = (285.0 * i as f64 / 2000.0).to_radians();
                let mut h = sensor(az, 0.0, 0.0);
                h[0] += nd.sample(&mut rng);
                h[1] += nd.sample(&mut rng);
                l.add(&LearnSample {
                    t: i as f64 / 50.0,
                    h,
                    pitch_rad: 0.0,
                    roll_rad: 0.0,
                    reference_azimuth_rad: az,
                    declination_rad: D_DEG.to_radians(),
                    expected_u_z: None,
                });
            }
            l
        };
        assert!(!arc(360.0).is_complete());
        let mut l = arc(270.0);
        assert!(l.is_complete(), "{}", l.coverage_deg());
        let (outcome, cal) = l.finish(40.0);
        assert_eq!(outcome, LearnOutcome::Accepted);
        assert_recovered(&cal.unwrap(), 0.02);
    }

    #[test]
    fn tilted_samples_are_not_learned() {
        let mut l = CalibrationLearner::new(spec(CalibrationMethod::LeastSquares));
        let s = LearnSample {
            t: 0.0,
            h: sensor(0.0, 0.2, 0.0),
            pitch_rad: 0.2,
            roll_rad: 0.0,
            reference_azimuth_rad: 0.0,
            declination_rad: 0.0,
            expected_u_z: None,
        };
        assert!(!l.add(&s));
        assert!(!l.add(&LearnSample {
            h: [f64::NAN, 0.0, 0.0],
            pitch_rad: 0.0,
            ..s
        }));
        assert!(l.add(&LearnSample {
            pitch_rad: 0.0,
            ..s
        }));
    }

    /// Learn from a turn whose sensor axes were mapped by `map`, return the axis check.
    fn check_with(map: fn([f64; 3]) -> [f64; 3]) -> (LearnOutcome, Option<AxisCheck>) {
        let mut l = CalibrationLearner::new(spec(CalibrationMethod::LeastSquares));
        for i in 0..1300 {
            let t = i as f64 / 50.0;
            let az = (360.0 * i as f64 / 1200.0).to_radians();
            l.add(&LearnSample {
                t,
                h: map(sensor(az, 0.0, 0.0)),
                pitch_rad: 0.0,
                roll_rad: 0.0,
                reference_azimuth_rad: az,
                declination_rad: D_DEG.to_radians(),
                expected_u_z: None,
            });
        }
        assert!(l.is_complete());
        let (o, c) = l.finish(26.0);
        (o, c.and_then(|c| c.axis_check))
    }

    #[test]
    fn axis_check_detects_wrong_mounting() {
        let (o, c) = check_with(|h| h);
        assert_eq!(o, LearnOutcome::Accepted);
        assert!(matches!(c, Some(AxisCheck::Consistent { .. })));
        let (o, c) = check_with(|h| [-h[0], -h[1], h[2]]);
        assert!(matches!(o, LearnOutcome::AxisMismatch(_)));
        assert!(matches!(c, Some(AxisCheck::Reversed { .. })), "{c:?}");
        let (_, c) = check_with(|h| [-h[0], h[1], h[2]]);
        assert!(matches!(c, Some(AxisCheck::Mirrored { .. })), "{c:?}");
        let (_, c) = check_with(|h| [h[0], -h[1], h[2]]);
        assert!(matches!(c, Some(AxisCheck::Mirrored { .. })), "{c:?}");
        // Sensor rotated a quarter turn (x ← y, y ← −x).
        let (_, c) = check_with(|h| [h[1], -h[0], h[2]]);
        assert!(matches!(c, Some(AxisCheck::Rotated { .. })), "{c:?}");
    }

    #[test]
    fn calibration_round_trips_through_json() {
        let mut l = CalibrationLearner::new(spec(CalibrationMethod::LeastSquares));
        let t = turn(&mut l, 20.0, 100.0, 9);
        let (_, cal) = l.finish(t);
        let cal = cal.unwrap();
        let json = serde_json::to_string(&cal).unwrap();
        let back: MagCalibration = serde_json::from_str(&json).unwrap();
        for i in 0..3 {
            assert!((back.center[i] - cal.center[i]).abs() < 1e-9 * cal.s_z);
        }
        for i in 0..2 {
            assert!((back.half_range[i] / cal.half_range[i] - 1.0).abs() < 1e-12);
        }
        assert_eq!(back.axis_check, cal.axis_check);
        assert!(back.is_usable());
        let garbage: MagCalibration = serde_json::from_str(r#"{"half_range":[0.0,1.0]}"#).unwrap();
        assert!(!garbage.is_usable());
    }
}
