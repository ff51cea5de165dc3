//! Data-driven checks of a profile's sign conventions, reported in `summary.json`.
//!
//! DBCs rarely say which way their axes point (Toyota's even marks YAW_RATE "verify"), so the
//! replay checks the mapped signals against physics that needs no truth:
//! - yaw rate against the GNSS course rate: canav's yaw is positive to the left
//!   (counter-clockwise) while course grows clockwise, so ω_z ≈ −dCOG/dt;
//! - lateral specific force against the centripetal term: in a left turn the acceleration
//!   points left (−x), so f_x ≈ −v·ω_z.
//!
//! A wrong sign shows up as a strongly negative agreement ratio; a profile fix is one `sign`.

use serde::Serialize;

use crate::nav::{Event, Measurement};

/// Minimum course rate (rad/s) for a GNSS interval to count as a turn (~3 °/s).
const MIN_TURN_RPS: f64 = 0.052;
/// Minimum centripetal acceleration (m/s²) for a lateral-accel sample to count.
const MIN_CENTRIPETAL_MPS2: f64 = 0.5;
/// Shortest interval over which the course rate is formed.
const COURSE_WINDOW_S: f64 = 1.0;
/// Below this speed GNSS course is noise.
const MIN_COURSE_SPEED_MPS: f64 = 4.0;

#[derive(Debug, Default)]
pub struct ConventionCheck {
    v_od: Option<f64>,
    yaw: Option<f64>,
    yaw_sum: f64,
    yaw_n: u32,
    last_course: Option<(f64, f64)>,
    yaw_pairs: Vec<(f64, f64)>,
    lat_agree: u64,
    lat_total: u64,
}

/// The verdict on one convention.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SignVerdict {
    /// Samples that took part.
    pub samples: u64,
    /// Fraction of samples whose sign agrees with the expectation (0.5 = no information).
    pub agreement: Option<f64>,
    /// "consistent", "inverted" or "not enough data".
    pub verdict: String,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ConventionReport {
    /// Yaw rate vs GNSS course rate (needs GNSS and turns).
    pub yaw_rate_sign: SignVerdict,
    /// Least-squares slope of ω_z against −dCOG/dt (≈ 1 for a right-scaled gyro).
    pub yaw_rate_scale: Option<f64>,
    /// Lateral specific force vs −v·ω_z.
    pub accel_lat_sign: SignVerdict,
}

fn verdict(agree: u64, total: u64, min: u64) -> SignVerdict {
    if total < min {
        return SignVerdict {
            samples: total,
            agreement: (total > 0).then(|| agree as f64 / total as f64),
            verdict: "not enough data".into(),
        };
    }
    let a = agree as f64 / total as f64;
    let v = if a >= 0.8 {
        "consistent"
    } else if a <= 0.2 {
        "inverted"
    } else {
        "unclear"
    };
    SignVerdict {
        samples: total,
        agreement: Some(a),
        verdict: v.into(),
    }
}

impl ConventionCheck {
    pub fn observe(&mut self, ev: &Event) {
        match &ev.m {
            Measurement::WheelSpeeds(w) => {
                let (s, n) = w
                    .iter()
                    .flatten()
                    .fold((0.0, 0), |(s, n), v| (s + v, n + 1));
                if n > 0 {
                    self.v_od = Some(s / n as f64);
                }
            }
            Measurement::VehicleSpeed(v) => self.v_od = Some(*v),
            Measurement::YawRate(w) => {
                self.yaw = Some(*w);
                self.yaw_sum += w;
                self.yaw_n += 1;
            }
            Measurement::AccelLat(f_x) => {
                if let (Some(v), Some(w)) = (self.v_od, self.yaw) {
                    let expected = -v * w;
                    if expected.abs() > MIN_CENTRIPETAL_MPS2 {
                        self.lat_total += 1;
                        if f_x.signum() == expected.signum() {
                            self.lat_agree += 1;
                        }
                    }
                }
            }
            Measurement::Gnss(fix) => {
                let course = match (fix.course_deg, fix.speed_mps) {
                    (Some(c), Some(s))
                        if s > MIN_COURSE_SPEED_MPS && fix.mode != crate::gnss::FixMode::NoFix =>
                    {
                        c.to_radians()
                    }
                    _ => {
                        self.last_course = None;
                        self.reset_yaw();
                        return;
                    }
                };
                // Course is differenced over at least 1 s: at 10 Hz the per-epoch course
                // noise would otherwise swamp the turn rate.
                if let Some((t0, c0)) = self.last_course {
                    let dt = fix.t_unix - t0;
                    if dt < COURSE_WINDOW_S {
                        return;
                    }
                    if dt <= 3.0 * COURSE_WINDOW_S && self.yaw_n > 0 {
                        let d = (course - c0 + std::f64::consts::PI)
                            .rem_euclid(std::f64::consts::TAU)
                            - std::f64::consts::PI;
                        let course_rate = d / dt;
                        if course_rate.abs() > MIN_TURN_RPS {
                            self.yaw_pairs
                                .push((self.yaw_sum / self.yaw_n as f64, -course_rate));
                        }
                    }
                }
                self.last_course = Some((fix.t_unix, course));
                self.reset_yaw();
            }
            _ => {}
        }
    }

    fn reset_yaw(&mut self) {
        self.yaw_sum = 0.0;
        self.yaw_n = 0;
    }

    pub fn report(&self) -> ConventionReport {
        let agree = self
            .yaw_pairs
            .iter()
            .filter(|(w, e)| w.signum() == e.signum())
            .count() as u64;
        let (sxy, sxx) = self
            .yaw_pairs
            .iter()
            .fold((0.0, 0.0), |(sxy, sxx), (w, e)| (sxy + w * e, sxx + e * e));
        ConventionReport {
            yaw_rate_sign: verdict(agree, self.yaw_pairs.len() as u64, 5),
            yaw_rate_scale: (self.yaw_pairs.len() >= 5 && sxx > 0.0).then(|| sxy / sxx),
            accel_lat_sign: verdict(self.lat_agree, self.lat_total, 20),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::{FixMode, GnssFix};

    fn fix(t: f64, course_deg: f64) -> Event {
        Event {
            t,
            m: Measurement::gnss(GnssFix {
                t_unix: t,
                lat_deg: 0.0,
                lon_deg: 0.0,
                alt_msl_m: None,
                alt_hae_m: None,
                geoid_sep_m: None,
                mode: FixMode::Fix3d,
                quality: 1,
                sats: Some(8),
                hdop: Some(1.0),
                speed_mps: Some(10.0),
                course_deg: Some(course_deg),
                heading_deg: None,
                sigma_lat_m: None,
                sigma_lon_m: None,
                sigma_alt_m: None,
            }),
        }
    }

    /// A left turn at 10 °/s: course decreases, yaw (left-positive) is +10 °/s, and the
    /// lateral specific force is −v·ω.
    fn left_turn(yaw_sign: f64, lat_sign: f64) -> ConventionReport {
        let mut c = ConventionCheck::default();
        let w = 10f64.to_radians();
        for k in 0..30 {
            let t = k as f64;
            c.observe(&fix(t, (350.0 - 10.0 * t).rem_euclid(360.0)));
            for j in 0..10 {
                let tj = t + 0.1 * j as f64;
                c.observe(&Event {
                    t: tj,
                    m: Measurement::WheelSpeeds([Some(10.0); 4]),
                });
                c.observe(&Event {
                    t: tj,
                    m: Measurement::YawRate(yaw_sign * w),
                });
                c.observe(&Event {
                    t: tj,
                    m: Measurement::AccelLat(lat_sign * -10.0 * w),
                });
            }
        }
        c.report()
    }

    #[test]
    fn right_signs_are_consistent_and_scale_is_one() {
        let r = left_turn(1.0, 1.0);
        assert_eq!(r.yaw_rate_sign.verdict, "consistent");
        assert!((r.yaw_rate_scale.unwrap() - 1.0).abs() < 1e-9);
        assert_eq!(r.accel_lat_sign.verdict, "consistent");
    }

    #[test]
    fn flipped_signs_are_reported_inverted() {
        let r = left_turn(-1.0, 1.0);
        assert_eq!(r.yaw_rate_sign.verdict, "inverted");
        // With the gyro flipped, f_x = −v·ω(flipped) disagrees with the data's real turn.
        assert_eq!(r.accel_lat_sign.verdict, "inverted");
        let r = left_turn(1.0, -1.0);
        assert_eq!(r.yaw_rate_sign.verdict, "consistent");
        assert_eq!(r.accel_lat_sign.verdict, "inverted");
    }
}
