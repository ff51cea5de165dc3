//! Self-calibration of the car's sign conventions while GNSS is good: is the yaw rate
//! left-positive, is the lateral accelerometer right-positive, does the longitudinal
//! accelerometer include gravity. Each question is a test between two hypotheses on data that
//! needs no truth; a decision is final, acted on by the navigator (in memory, with a warning),
//! and reported so `canav replay` can print the profile patch.
//!
//! Like openpilot's paramsd (which learns steer ratio, stiffness, angle offset and roll from
//! the same buses), estimates are only formed in valid conditions (GNSS fix, moving faster than
//! [`MIN_SPEED_MPS`], no gaps), decisions need a minimum amount of evidence and a clear margin,
//! and the result is bounded to what it can mean (a sign is ±1, gravity is in or out). Unlike
//! paramsd, a sign is not a slowly learned parameter: a wrong one is an error of the profile,
//! so it is fixed once and reported, not averaged.
//!
//! - **Yaw-rate sign**: over 5-s segments the GNSS course must equal the integrated yaw rate
//!   plus a linear bias drift: course + s·∫ω dt is a straight line in t for the right s ∈ {±1}.
//!   The residual of the straight-line fit is compared for both signs; lane changes on a
//!   highway (±1° of heading) suffice, where the course-rate test of `replay::conventions` sees
//!   no turn at all. Decision when one sign's residual is [`SIGN_RATIO`] times the other's after
//!   [`MIN_YAW_EVIDENCE_S`] of segments.
//! - **Lateral sign**: 1-s means of f_x against the centripetal term −v·ω (ω corrected, once its
//!   sign is settled); the slope's sign with |t| ≥ [`MIN_T_STAT`].
//! - **Gravity in the longitudinal accelerometer**: over 2-s bins between GNSS epochs,
//!   f_y − a_od = γ·g·grade + c with the grade from GNSS height change over odometer distance;
//!   γ ≈ 1 means the sensor measures specific force (gravity included), γ ≈ 0 kinematic
//!   acceleration (Toyota's ACCEL_X: γ = −0.04 on the RAV4 drive). The grade is the noisy
//!   regressor here, and noise in a regressor biases a least-squares slope towards zero
//!   (regression dilution): with 1 Hz fixes whose heights carry 0.6 m of white noise, a 2-s
//!   bin's g·grade has ≈ 0.3 m/s² of noise against an urban road's ≈ 0.2 m/s² of real grade,
//!   and a gravity-including sensor gave γ ≈ 0.05, i.e. a confident, wrong "excluded". The
//!   height noise is therefore measured from the fixes themselves (second differences of
//!   evenly spaced heights, var = 6σ² for white noise, the road's own curvature being small at
//!   that spacing), its share is removed from the regressor's variance (the classic
//!   errors-in-variables correction), and with too little grade left after that the test stays
//!   undecided rather than guessing.

use serde::Serialize;

/// Below this speed GNSS course and height rate are too noisy for the tests, m/s.
pub const MIN_SPEED_MPS: f64 = 5.0;
/// Ratio of straight-line residuals that decides the yaw sign.
pub const SIGN_RATIO: f64 = 2.5;
/// Segment time needed before the yaw sign is decided, s.
pub const MIN_YAW_EVIDENCE_S: f64 = 8.0;
/// |t| of a regression slope that decides a sign.
pub const MIN_T_STAT: f64 = 4.0;
const YAW_SEGMENT_S: f64 = 10.0;
const MAX_GAP_S: f64 = 0.5;
const LAT_BIN_S: f64 = 1.0;
const GRAVITY_BIN_S: f64 = 2.0;
const MIN_BINS: u64 = 10;
/// Spread of the centripetal term needed before the lateral sign is decided, m/s².
const MIN_CENTRIPETAL_SPREAD_MPS2: f64 = 0.03;
/// Spread of g·grade needed before gravity is decided, m/s² (1 % grade).
const MIN_GRADE_SPREAD_MPS2: f64 = 0.1;
/// σ of γ that decides gravity.
const MAX_GAMMA_SIGMA: f64 = 0.2;
/// Second differences of height needed before the height noise is trusted.
const MIN_HEIGHT_SECOND_DIFFS: f64 = 10.0;
/// Longest fix spacing for a height second difference, s.
const MAX_HEIGHT_STEP_S: f64 = 1.5;

/// A correction the navigator applies when a test decides against the profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// The yaw rate is inverted; `bias_rps` is the bias of the corrected signal that the
    /// winning straight-line fit found (course slope, Earth rate included).
    FlipYawRate {
        bias_rps: f64,
    },
    FlipAccelLat,
    /// The longitudinal accelerometer does (true) / does not (false) include gravity.
    SetAccelLonGravity(bool),
}

/// The verdict on one convention, as reported in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    /// "consistent", "inverted" / "gravity included" / "gravity excluded", or "undecided".
    pub verdict: &'static str,
    /// Whether the navigator corrected the profile's value in memory.
    pub corrected: bool,
    /// Evidence: segments or bins used.
    pub samples: u64,
    /// Test statistic: residual ratio (yaw), slope t (lateral), γ (gravity).
    pub statistic: Option<f64>,
    /// When it was decided (bus time), s.
    pub decided_at: Option<f64>,
}

impl Verdict {
    fn undecided() -> Self {
        Verdict {
            verdict: "undecided",
            corrected: false,
            samples: 0,
            statistic: None,
            decided_at: None,
        }
    }
}

/// The self-calibration report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SelfCalReport {
    pub yaw_rate_sign: Verdict,
    pub accel_lat_sign: Verdict,
    pub accel_lon_gravity: Verdict,
    /// Human-readable warnings, one per correction made.
    pub warnings: Vec<String>,
}

/// Straight-line least squares in t, incremental.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct LineFit {
    n: f64,
    st: f64,
    sy: f64,
    stt: f64,
    sty: f64,
    syy: f64,
}

impl LineFit {
    fn push(&mut self, t: f64, y: f64) {
        self.n += 1.0;
        self.st += t;
        self.sy += y;
        self.stt += t * t;
        self.sty += t * y;
        self.syy += y * y;
    }
    /// Residual sum of squares of y = a + b t.
    fn ssr(&self) -> f64 {
        if self.n < 3.0 {
            return 0.0;
        }
        let vtt = self.stt - self.st * self.st / self.n;
        let vty = self.sty - self.st * self.sy / self.n;
        let vyy = self.syy - self.sy * self.sy / self.n;
        if vtt <= 0.0 {
            return vyy.max(0.0);
        }
        (vyy - vty * vty / vtt).max(0.0)
    }
    /// Spread (standard deviation) of the regressor t.
    fn t_spread(&self) -> f64 {
        if self.n < 2.0 {
            return 0.0;
        }
        ((self.stt - self.st * self.st / self.n) / self.n)
            .max(0.0)
            .sqrt()
    }

    /// Slope of y on t and its t statistic.
    fn slope_t(&self) -> Option<(f64, f64)> {
        if self.n < 3.0 {
            return None;
        }
        let vtt = self.stt - self.st * self.st / self.n;
        if vtt <= 0.0 {
            return None;
        }
        let b = (self.sty - self.st * self.sy / self.n) / vtt;
        let sigma2 = self.ssr() / (self.n - 2.0);
        let se = (sigma2 / vtt).sqrt();
        Some((b, if se > 0.0 { b / se } else { f64::INFINITY }))
    }
}

/// White noise of the GNSS heights, from second differences of evenly spaced fixes.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct HeightNoise {
    /// The two previous (t, h).
    last: [Option<(f64, f64)>; 2],
    sum_d2_sq: f64,
    n: f64,
}

impl HeightNoise {
    fn push(&mut self, t: f64, h: f64) {
        if let [Some((t1, h1)), Some((t2, h2))] = self.last {
            let (dt_a, dt_b) = (t - t1, t1 - t2);
            if dt_a > 0.0
                && dt_b > 0.0
                && dt_a <= MAX_HEIGHT_STEP_S
                && (dt_a - dt_b).abs() <= 0.1 * dt_b
            {
                let d2 = h - 2.0 * h1 + h2;
                self.sum_d2_sq += d2 * d2;
                self.n += 1.0;
            }
        }
        self.last = [Some((t, h)), self.last[0]];
    }

    /// A gap: the next second difference must not span it.
    fn break_chain(&mut self) {
        self.last = [None, None];
    }

    /// Variance of the white part of a height, m² (h_k = h_true + e_k: var(Δ²h) = 6σ²).
    fn white_var_m2(&self) -> Option<f64> {
        (self.n >= MIN_HEIGHT_SECOND_DIFFS).then(|| self.sum_d2_sq / (6.0 * self.n))
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Segment {
    t_start: f64,
    t_last: f64,
    /// Course unwrapping reference.
    last_course: f64,
    course_unwrapped: f64,
    plus: LineFit,
    minus: LineFit,
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Bin {
    t_start: f64,
    sum: f64,
    sum2: f64,
    n: f64,
}

/// The convention tests.
#[derive(Debug, Clone, PartialEq)]
pub struct SelfCal {
    /// Profile's declaration of gravity in the longitudinal accelerometer.
    declared_gravity: bool,
    // Yaw: ∫ω_raw dt and the segments.
    yaw_int: f64,
    last_yaw: Option<(f64, f64)>,
    seg: Option<Segment>,
    ssr_plus: f64,
    ssr_minus: f64,
    /// Duration-weighted sums of the fitted slopes (bias of the signal under each sign).
    slope_plus: f64,
    slope_minus: f64,
    yaw_evidence_s: f64,
    yaw_segments: u64,
    yaw: Verdict,
    // Lateral: 1-s bins of (centripetal, f_x).
    lat_bin: Option<(Bin, Bin)>,
    lat_fit: LineFit,
    lat: Verdict,
    // Gravity: bins between GNSS epochs.
    speed: Option<(f64, f64)>,
    odo_dist_m: f64,
    fy_sum: f64,
    fy_n: f64,
    grav_anchor: Option<(f64, f64, f64, f64)>,
    grav_fit: LineFit,
    /// Σ (g/ds)² over the bins: a bin's g·grade noise is (g/ds)²·2σ_h².
    grav_noise_gain: f64,
    height_noise: HeightNoise,
    /// End time and g·grade of the last bin, and Σ/count of squared differences between
    /// consecutive bins' g·grade.
    prev_bin: Option<(f64, f64)>,
    bin_dx_sq: f64,
    bin_dx_n: f64,
    grav: Verdict,
    actions: Vec<Action>,
    warnings: Vec<String>,
}

impl SelfCal {
    pub fn new(declared_gravity: bool) -> Self {
        SelfCal {
            declared_gravity,
            yaw_int: 0.0,
            last_yaw: None,
            seg: None,
            ssr_plus: 0.0,
            ssr_minus: 0.0,
            slope_plus: 0.0,
            slope_minus: 0.0,
            yaw_evidence_s: 0.0,
            yaw_segments: 0,
            yaw: Verdict::undecided(),
            lat_bin: None,
            lat_fit: LineFit::default(),
            lat: Verdict::undecided(),
            speed: None,
            odo_dist_m: 0.0,
            fy_sum: 0.0,
            fy_n: 0.0,
            grav_anchor: None,
            grav_fit: LineFit::default(),
            grav_noise_gain: 0.0,
            height_noise: HeightNoise::default(),
            prev_bin: None,
            bin_dx_sq: 0.0,
            bin_dx_n: 0.0,
            grav: Verdict::undecided(),
            actions: Vec::new(),
            warnings: Vec::new(),
        }
    }

    /// Whether the yaw sign is settled (either way).
    pub fn yaw_decided(&self) -> bool {
        self.yaw.decided_at.is_some()
    }

    /// Decoded yaw rate (profile sign, before any in-memory correction), rad/s.
    pub fn observe_yaw(&mut self, t: f64, raw_rps: f64) {
        if let Some((tp, wp)) = self.last_yaw {
            let dt = t - tp;
            if dt > 0.0 && dt < MAX_GAP_S {
                self.yaw_int += 0.5 * (raw_rps + wp) * dt;
            }
        }
        self.last_yaw = Some((t, raw_rps));
    }

    /// Odometer speed (raw scale), m/s.
    pub fn observe_speed(&mut self, t: f64, v: f64) {
        if let Some((tp, vp)) = self.speed {
            let dt = t - tp;
            if dt > 0.0 && dt < MAX_GAP_S {
                self.odo_dist_m += 0.5 * (v + vp) * dt;
            }
        }
        self.speed = Some((t, v));
    }

    /// Odometer distance integrated so far (raw scale), m.
    pub fn odo_distance_m(&self) -> f64 {
        self.odo_dist_m
    }

    /// Decoded longitudinal accelerometer, m/s².
    pub fn observe_accel_lon(&mut self, f_y: f64) {
        self.fy_sum += f_y;
        self.fy_n += 1.0;
    }

    /// Decoded lateral accelerometer (profile sign) with the corrected yaw rate and speed.
    pub fn observe_accel_lat(&mut self, t: f64, f_x: f64, omega_corr_rps: f64) {
        if !self.yaw_decided() || self.lat.decided_at.is_some() {
            return;
        }
        let Some((_, v)) = self
            .speed
            .filter(|(ts, v)| t - ts < MAX_GAP_S && *v > MIN_SPEED_MPS)
        else {
            self.lat_bin = None;
            return;
        };
        let c = -v * omega_corr_rps;
        let (bc, bf) = self.lat_bin.get_or_insert((
            Bin {
                t_start: t,
                ..Bin::default()
            },
            Bin::default(),
        ));
        bc.sum += c;
        bc.n += 1.0;
        bf.sum += f_x;
        bf.sum2 += f_x * f_x;
        bf.n += 1.0;
        if t - bc.t_start >= LAT_BIN_S {
            let (c_mean, f_mean) = (bc.sum / bc.n, bf.sum / bf.n);
            self.lat_bin = None;
            // Regress f_x (y) on the centripetal term (as "t" of the line fit).
            self.lat_fit.push(c_mean, f_mean);
            self.lat.samples += 1;
            if let Some((k, tstat)) = self.lat_fit.slope_t() {
                self.lat.statistic = Some(tstat);
                if self.lat.samples >= MIN_BINS
                    && tstat.abs() >= MIN_T_STAT
                    && self.lat_fit.t_spread() >= MIN_CENTRIPETAL_SPREAD_MPS2
                {
                    let inverted = k < 0.0;
                    self.lat.decided_at = Some(t);
                    self.lat.verdict = if inverted { "inverted" } else { "consistent" };
                    if inverted {
                        self.lat.corrected = true;
                        self.actions.push(Action::FlipAccelLat);
                        self.warnings.push(format!(
                            "accel_lat: the lateral accelerometer is inverted (slope {k:.2} against the centripetal term, t = {tstat:.1}); flipped in memory, fix `sign` in the profile"
                        ));
                    }
                }
            }
        }
    }

    /// A valid GNSS epoch at bus time `t`: course (rad, clockwise from north), speed, height.
    pub fn observe_gnss(
        &mut self,
        t: f64,
        course_rad: Option<f64>,
        speed_mps: f64,
        h_m: Option<f64>,
    ) {
        self.yaw_segment(t, course_rad.filter(|_| speed_mps > MIN_SPEED_MPS));
        self.gravity_bin(t, h_m.filter(|_| speed_mps > MIN_SPEED_MPS));
    }

    /// GNSS is unavailable (an outage): open segments and bins end.
    pub fn gnss_lost(&mut self) {
        self.close_segment();
        self.grav_anchor = None;
        self.height_noise.break_chain();
    }

    fn yaw_segment(&mut self, t: f64, course: Option<f64>) {
        if self.yaw_decided() {
            return;
        }
        let Some(c) = course.filter(|c| c.is_finite()) else {
            self.close_segment();
            return;
        };
        let fresh_yaw = self.last_yaw.is_some_and(|(ty, _)| t - ty < MAX_GAP_S);
        let seg_ok = self
            .seg
            .is_some_and(|s| t > s.t_last && t - s.t_last < MAX_GAP_S);
        if !fresh_yaw {
            self.close_segment();
            return;
        }
        if !seg_ok {
            self.close_segment();
            self.seg = Some(Segment {
                t_start: t,
                t_last: t,
                last_course: c,
                course_unwrapped: c,
                ..Segment::default()
            });
        }
        let Some(s) = self.seg.as_mut() else {
            return;
        };
        let d = (c - s.last_course + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        s.course_unwrapped += d;
        s.last_course = c;
        s.t_last = t;
        let tr = t - s.t_start;
        // course = c0 − ∫ω_true; ω_raw = s·ω_true + b  ⇒  course + s·∫ω_raw is linear in t.
        s.plus.push(tr, s.course_unwrapped + self.yaw_int);
        s.minus.push(tr, s.course_unwrapped - self.yaw_int);
        let open = *s;
        if tr >= YAW_SEGMENT_S {
            self.close_segment();
        } else {
            self.decide_yaw(t, Some(open));
        }
    }

    fn close_segment(&mut self) {
        if let Some(s) = self.seg.take() {
            if s.t_last - s.t_start >= 0.5 * YAW_SEGMENT_S {
                self.ssr_plus += s.plus.ssr();
                self.ssr_minus += s.minus.ssr();
                let dur = s.t_last - s.t_start;
                self.slope_plus += dur * s.plus.slope_t().map_or(0.0, |x| x.0);
                self.slope_minus += dur * s.minus.slope_t().map_or(0.0, |x| x.0);
                self.yaw_evidence_s += dur;
                self.yaw_segments += 1;
                self.decide_yaw(s.t_last, None);
            }
        }
    }

    fn decide_yaw(&mut self, t: f64, open: Option<Segment>) {
        if self.yaw_decided() {
            return;
        }
        let (mut p, mut m, mut ev) = (self.ssr_plus, self.ssr_minus, self.yaw_evidence_s);
        let mut sm = self.slope_minus;
        if let Some(s) = open.filter(|s| s.t_last - s.t_start >= 2.0) {
            p += s.plus.ssr();
            m += s.minus.ssr();
            let dur = s.t_last - s.t_start;
            ev += dur;
            sm += dur * s.minus.slope_t().map_or(0.0, |x| x.0);
        }
        if p + m <= 0.0 {
            return;
        }
        let ratio = m / p.max(1e-30);
        self.yaw.statistic = Some(ratio);
        self.yaw.samples = self.yaw_segments;
        if ev < MIN_YAW_EVIDENCE_S {
            return;
        }
        if ratio >= SIGN_RATIO {
            self.yaw.verdict = "consistent";
            self.yaw.decided_at = Some(t);
        } else if ratio <= 1.0 / SIGN_RATIO {
            self.yaw.verdict = "inverted";
            self.yaw.decided_at = Some(t);
            self.yaw.corrected = true;
            self.actions.push(Action::FlipYawRate {
                bias_rps: sm / ev.max(1e-9),
            });
            self.warnings.push(format!(
                "yaw_rate: the yaw rate is inverted (GNSS course fits the opposite sign {:.1}x better over {ev:.0} s); flipped in memory, fix `sign` in the profile",
                1.0 / ratio.max(1e-30)
            ));
        }
    }

    fn gravity_bin(&mut self, t: f64, h: Option<f64>) {
        if self.grav.decided_at.is_some() {
            return;
        }
        let (Some(h), Some((ts, v))) = (h.filter(|h| h.is_finite()), self.speed) else {
            self.grav_anchor = None;
            self.height_noise.break_chain();
            return;
        };
        self.height_noise.push(t, h);
        if t - ts > MAX_GAP_S {
            self.grav_anchor = None;
            return;
        }
        let Some((t0, h0, s0, v0)) = self.grav_anchor else {
            self.grav_anchor = Some((t, h, self.odo_dist_m, v));
            self.fy_sum = 0.0;
            self.fy_n = 0.0;
            return;
        };
        let dt = t - t0;
        if dt < 0.0 {
            self.grav_anchor = None;
            return;
        }
        if dt < GRAVITY_BIN_S {
            return;
        }
        let ds = self.odo_dist_m - s0;
        if dt < 2.0 * GRAVITY_BIN_S && ds > 10.0 && self.fy_n >= 5.0 {
            let grade = (h - h0) / ds;
            let a_od = (v - v0) / dt;
            let fy = self.fy_sum / self.fy_n;
            let x = 9.80665 * grade;
            self.grav_fit.push(x, fy - a_od);
            self.grav_noise_gain += (9.80665 / ds).powi(2);
            if let Some((_, x_prev)) = self.prev_bin.filter(|(tp, _)| (tp - t0).abs() < 1e-6) {
                self.bin_dx_sq += (x - x_prev).powi(2);
                self.bin_dx_n += 1.0;
            }
            self.prev_bin = Some((t, x));
            self.grav.samples += 1;
            self.decide_gravity(t);
        }
        self.grav_anchor = Some((t, h, self.odo_dist_m, v));
        self.fy_sum = 0.0;
        self.fy_n = 0.0;
    }

    fn decide_gravity(&mut self, t: f64) {
        let Some((gamma, tstat)) = self.grav_fit.slope_t() else {
            return;
        };
        let sigma = if tstat.is_finite() && tstat != 0.0 {
            (gamma / tstat).abs()
        } else {
            0.0
        };
        // Regression dilution: var(measured g·grade) = var(true) + var(noise), and the slope
        // is cov / var(measured); rescale it to cov / var(true). Until the height noise is
        // measured, nothing is decided.
        let Some(white_var) = self.height_noise.white_var_m2() else {
            return;
        };
        let n = self.grav_fit.n.max(1.0);
        let var_measured = self.grav_fit.t_spread().powi(2);
        // Slow height errors (a receiver's Gauss-Markov drift) are smooth at the fix spacing and
        // invisible to second differences, but not over a bin. Consecutive bins' g·grade then
        // differ mostly by noise (the road's grade changes slowly): white height noise, whose
        // bins share an end point, gives var(Δx) = 3·N_white; a slow drift, nearly independent
        // increments, 2·N_slow. What var(Δx) holds beyond the white part is the slow part
        // (real grade changes only add to it, and overstating the noise can only leave the
        // test undecided).
        let white_noise = 2.0 * white_var * self.grav_noise_gain / n;
        let slow_noise = if self.bin_dx_n >= MIN_HEIGHT_SECOND_DIFFS {
            (self.bin_dx_sq / self.bin_dx_n - 3.0 * white_noise).max(0.0) / 2.0
        } else {
            0.0
        };
        let var_noise = white_noise + slow_noise;
        let var_true = var_measured - var_noise;
        let dilution = if var_true > 0.0 {
            var_measured / var_true
        } else {
            f64::INFINITY
        };
        // var_true is known only as well as the noise's share of it: the bins' sample noise
        // variance scatters by N·√(2/n) around N, the signal-noise cross term by 2√(S·N/n),
        // and N itself is estimated from n_d2 second differences (±N·√(2/n_d2)). That error
        // carries into the rescaled slope: σ² = dil²·(σ_b² + γ_b²·(se/var_true)²). Without
        // height noise it vanishes and the plain slope stands.
        let n_d2 = if slow_noise > white_noise {
            self.bin_dx_n
        } else {
            self.height_noise.n
        }
        .max(1.0);
        let var_se = ((2.0 * var_noise.powi(2) + 4.0 * var_true.max(0.0) * var_noise) / n
            + 2.0 * var_noise.powi(2) / n_d2)
            .sqrt();
        let sigma = dilution * (sigma.powi(2) + (gamma * var_se / var_true).powi(2)).sqrt();
        let gamma = gamma * dilution;
        self.grav.statistic = Some(gamma).filter(|g| g.is_finite());
        // Without real grade changes of at least ~1 % (after the noise is taken out) there is
        // nothing to tell the two apart.
        if self.grav.samples < MIN_BINS
            || sigma.is_nan()
            || sigma > MAX_GAMMA_SIGMA
            || var_true < MIN_GRADE_SPREAD_MPS2.powi(2)
            || var_true < 2.0 * var_se
        {
            return;
        }
        let included = gamma > 0.5;
        self.grav.decided_at = Some(t);
        self.grav.verdict = if included {
            "gravity included"
        } else {
            "gravity excluded"
        };
        if included != self.declared_gravity {
            self.grav.corrected = true;
            self.actions.push(Action::SetAccelLonGravity(included));
            self.warnings.push(format!(
                "accel_lon: the profile says gravity = {}, but the accelerometer's coefficient on g·grade is {gamma:.2} ± {sigma:.2}; using gravity = {included} in memory, fix the profile",
                self.declared_gravity
            ));
        }
    }

    /// Every convention has its verdict (nothing left to correct).
    pub fn all_decided(&self) -> bool {
        [&self.yaw, &self.lat, &self.grav]
            .iter()
            .all(|c| c.verdict != "undecided")
    }

    /// Corrections decided since the last call.
    pub fn take_actions(&mut self) -> Vec<Action> {
        std::mem::take(&mut self.actions)
    }

    pub fn report(&self) -> SelfCalReport {
        SelfCalReport {
            yaw_rate_sign: self.yaw.clone(),
            accel_lat_sign: self.lat.clone(),
            accel_lon_gravity: self.grav.clone(),
            warnings: self.warnings.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A weaving highway drive: heading oscillates ±1° (lane keeping), speed 20 m/s, the road
    /// climbs and falls ±4 %; the sensors follow the given conventions.
    fn drive(yaw_sign: f64, lat_sign: f64, gravity: bool, declared_gravity: bool) -> SelfCal {
        let mut c = SelfCal::new(declared_gravity);
        let v = 20.0;
        let bias = -0.4f64.to_radians();
        let dt = 0.01;
        let mut course = 0.3;
        let mut h = 30.0;
        for k in 0..6000 {
            let t = k as f64 * dt;
            // Left-positive yaw rate of a ±1° weave with a 6 s period.
            let w = 1f64.to_radians() * std::f64::consts::TAU / 6.0
                * (std::f64::consts::TAU * t / 6.0).cos();
            course -= w * dt;
            let grade = 0.04 * (std::f64::consts::TAU * t / 17.0).sin();
            h += v * grade * dt;
            let raw = yaw_sign * w + bias;
            c.observe_yaw(t, raw);
            c.observe_speed(t, v);
            let a = 0.0;
            c.observe_accel_lon(a + if gravity { 9.80665 * grade } else { 0.0 });
            let omega_corr = if c.yaw_decided() {
                let s = if c.yaw.verdict == "inverted" {
                    -1.0
                } else {
                    1.0
                };
                s * (raw - bias)
            } else {
                raw - bias
            };
            c.observe_accel_lat(t, lat_sign * (-v * w), omega_corr);
            if k % 10 == 0 {
                c.observe_gnss(t, Some(course), v, Some(h));
            }
        }
        c
    }

    /// Only the gravity test: an urban drive at 12 m/s over ±3 % hills (40-s period), 1 Hz GNSS
    /// whose heights carry `height_noise_m` of white noise, an accelerometer with 0.05 m/s² of
    /// noise and a 0.1 m/s² bias.
    fn gravity_drive(height_noise_m: f64, gravity: bool, declared: bool, secs: f64) -> SelfCal {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 1.0).expect("unit normal");
        let mut c = SelfCal::new(declared);
        let (v, dt) = (12.0, 0.01);
        let mut h = 100.0;
        for k in 0..(secs / dt) as usize {
            let t = k as f64 * dt;
            let grade = 0.03 * (std::f64::consts::TAU * t / 40.0).sin();
            h += v * grade * dt;
            c.observe_speed(t, v);
            let f = 0.1 + 0.05 * noise.sample(&mut rng);
            c.observe_accel_lon(f + if gravity { 9.80665 * grade } else { 0.0 });
            if k % 100 == 0 {
                let h_fix = h + height_noise_m * noise.sample(&mut rng);
                c.observe_gnss(t, None, v, Some(h_fix));
            }
        }
        c
    }

    #[test]
    fn noisy_gnss_heights_do_not_make_gravity_look_excluded() {
        // 1.5 m of height noise over 24-m bins is ≈ 0.88 m/s² of noise in g·grade against
        // 0.21 m/s² of real grade spread: the plain slope is diluted to 0.05 (t = 7), which
        // before the correction was a confident "gravity excluded" that flipped a right profile.
        // After it, that little grade is not enough to decide anything.
        let r = gravity_drive(1.5, true, true, 1800.0).report();
        assert_eq!(r.accel_lon_gravity.verdict, "undecided", "{r:?}");
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
        // 0.6 m (the simulator's white height noise): the diluted slope is 0.27, the corrected
        // one near 1, and a wrong "gravity = false" is found within the hour (the slow-noise
        // estimate costs evidence: it decided after 18 min with white noise alone).
        let r = gravity_drive(0.6, true, false, 3600.0).report();
        assert_eq!(r.accel_lon_gravity.verdict, "gravity included", "{r:?}");
        let g = r.accel_lon_gravity.statistic.expect("slope");
        assert!((g - 1.0).abs() < 0.2, "{g}");
        // And a gravity-free sensor under the same noise is still found out.
        let r = gravity_drive(0.6, false, true, 600.0).report();
        assert_eq!(r.accel_lon_gravity.verdict, "gravity excluded", "{r:?}");
        assert!(r.accel_lon_gravity.corrected);
        assert!(r.accel_lon_gravity.statistic.expect("slope").abs() < 0.1);
    }

    #[test]
    fn right_conventions_are_confirmed_without_actions() {
        let mut c = drive(1.0, 1.0, false, false);
        let r = c.report();
        assert_eq!(r.yaw_rate_sign.verdict, "consistent");
        assert!(r.yaw_rate_sign.decided_at.unwrap() < 15.0);
        assert_eq!(r.accel_lat_sign.verdict, "consistent");
        assert_eq!(r.accel_lon_gravity.verdict, "gravity excluded");
        assert!(c.take_actions().is_empty());
        assert!(r.warnings.is_empty());
    }

    #[test]
    fn wrong_conventions_are_detected_and_corrected() {
        let mut c = drive(-1.0, -1.0, true, false);
        let r = c.report();
        assert_eq!(r.yaw_rate_sign.verdict, "inverted");
        assert_eq!(r.accel_lat_sign.verdict, "inverted");
        assert_eq!(r.accel_lon_gravity.verdict, "gravity included");
        let a = c.take_actions();
        assert_eq!(a.len(), 3, "{a:?}");
        // The corrected signal −raw has bias +0.4 °/s: the fit's slope finds it.
        let bias = a.iter().find_map(|x| match x {
            Action::FlipYawRate { bias_rps } => Some(*bias_rps),
            _ => None,
        });
        let b = bias.expect("yaw flip").to_degrees();
        assert!((b - 0.4).abs() < 0.01, "{b}");
        assert!(a.contains(&Action::FlipAccelLat));
        assert!(a.contains(&Action::SetAccelLonGravity(true)));
        assert_eq!(r.warnings.len(), 3);
    }

    #[test]
    fn a_straight_level_road_decides_nothing() {
        let mut c = SelfCal::new(true);
        for k in 0..6000 {
            let t = k as f64 * 0.01;
            c.observe_yaw(t, -0.007);
            c.observe_speed(t, 20.0);
            c.observe_accel_lon(0.0);
            c.observe_accel_lat(t, 0.0, 0.0);
            if k % 10 == 0 {
                // GNSS course noise only.
                let noise = 1e-3 * ((k as f64) * 1.7).sin();
                c.observe_gnss(t, Some(1.0 + noise), 20.0, Some(10.0 + noise));
            }
        }
        let r = c.report();
        assert_eq!(r.yaw_rate_sign.verdict, "undecided");
        assert_eq!(r.accel_lat_sign.verdict, "undecided");
        assert!(c.take_actions().is_empty());
    }
}
