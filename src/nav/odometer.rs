//! Odometer and accelerometer conditioning: turns the car's wheel-speed / vehicle-speed and
//! acceleration streams (each at its own rate) into the held, smoothed inputs the 3D-RISS reads
//! at every IMU epoch.
//!
//! \[D\] Odometer speed v_od: by default the mean of the two rear wheels. On a turning car the
//! rear-axle centre moves at the kinematic vehicle speed (no steering angle, no sideslip at low
//! lateral acceleration), while the front-axle centre travels a larger radius; rear wheels are
//! also non-driven on most cars, so they slip less under traction. When the rear pair is
//! incomplete, the mean of the available wheels is used; a vehicle-speed signal is used only
//! when no wheel speeds have been seen (or when configured). The value is held (zero-order hold)
//! until the next sample: at 50 Hz this delays speed by ≤ 20 ms, which at constant speed costs
//! nothing and during 3 m/s² braking costs < 1 mm per sample.
//!
//! a_od is the first difference of successive odometer samples, low-passed with time constant
//! τ (spec §8 #11). f_x and f_y are low-passed with the same τ so that f_y − a_od in Eq. 2.5 is
//! formed from equally delayed signals.

use serde::{Deserialize, Serialize};

/// Which speed signal feeds v_od.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OdometerSource {
    /// Rear-wheel mean, else mean of available wheels, else vehicle speed.
    #[default]
    Auto,
    /// Mean of all reported wheels.
    AllWheels,
    /// Front-wheel mean (for cars reporting only the front axle).
    FrontWheels,
    /// The vehicle-speed signal only.
    VehicleSpeed,
}

/// Upper bound of a plausible road speed, m/s; beyond it a sample is garbage.
pub const MAX_SPEED_MPS: f64 = 120.0;

/// Four wheels of one car cannot disagree by more than this (m/s) plus the turn term
/// [`MAX_TURN_SPREAD_M2PS2`] / v: in a turn of radius R the outer wheel runs faster by
/// track·v/R = track·a_lat/v, at most 2 m × 10 m/s² / v. On the real drives the spread stays at
/// 1.3 m/s (RAV4, highway) and 0.7 m/s (Honda, town). A sample beyond it is wheel spin, lock-up
/// or a forged frame (random but in-range values, issue 11 item 4): refused like an
/// out-of-range one.
pub const MAX_WHEEL_SPREAD_MPS: f64 = 3.0;
pub const MAX_TURN_SPREAD_M2PS2: f64 = 20.0;

/// First-order low-pass on an irregularly sampled signal: y += (1 − e^{−Δt/τ})(x − y).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Lowpass {
    pub tau_s: f64,
    pub value: Option<f64>,
    last_t: f64,
}

impl Lowpass {
    pub fn new(tau_s: f64) -> Self {
        Lowpass {
            tau_s,
            value: None,
            last_t: 0.0,
        }
    }

    pub fn push(&mut self, t: f64, x: f64) -> f64 {
        let y = match self.value {
            None => x,
            Some(y) => {
                let dt = (t - self.last_t).max(0.0);
                let alpha = if self.tau_s > 0.0 {
                    1.0 - (-dt / self.tau_s).exp()
                } else {
                    1.0
                };
                y + alpha * (x - y)
            }
        };
        self.value = Some(y);
        self.last_t = t;
        y
    }

    pub fn get(&self) -> f64 {
        self.value.unwrap_or(0.0)
    }
}

/// Held odometer speed and its smoothed derivative.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometer {
    pub source: OdometerSource,
    /// Latest v_od, m/s (raw scale).
    pub v_mps: Option<f64>,
    pub t_last: f64,
    a_od: Lowpass,
    wheels_seen: bool,
    /// −1 while the gear selector reports reverse: wheel speeds are magnitudes on most cars,
    /// so without it a reversing car dead-reckons forwards.
    direction: f64,
    /// Samples refused as non-finite / out of range.
    pub rejected: u64,
}

impl Odometer {
    pub fn new(source: OdometerSource, tau_s: f64) -> Self {
        Odometer {
            source,
            v_mps: None,
            t_last: 0.0,
            a_od: Lowpass::new(tau_s),
            wheels_seen: false,
            direction: 1.0,
            rejected: 0,
        }
    }

    /// The gear selector changed (true = reverse).
    pub fn set_reverse(&mut self, reverse: bool) {
        self.direction = if reverse { -1.0 } else { 1.0 };
    }

    pub fn reversing(&self) -> bool {
        self.direction < 0.0
    }

    /// The speed at `t`, or `None` when the stream has been silent longer than `timeout_s`
    /// (a stopped stream must not be held forever: the car may have stopped or sped up).
    pub fn speed_at(&self, t: f64, timeout_s: f64) -> Option<f64> {
        self.v_mps.filter(|_| t - self.t_last <= timeout_s)
    }

    /// Smoothed odometer acceleration a_od, m/s².
    pub fn a_od(&self) -> f64 {
        self.a_od.get()
    }

    fn valid(v: f64) -> bool {
        v.is_finite() && v.abs() <= MAX_SPEED_MPS
    }

    /// Individual wheel speeds (FL, FR, RL, RR). Returns whether v_od was updated.
    pub fn push_wheels(&mut self, t: f64, w: &[Option<f64>; 4]) -> bool {
        if w.iter().flatten().any(|v| !Self::valid(*v)) {
            self.rejected += 1;
            return false;
        }
        let (lo, hi, n) = w.iter().flatten().fold(
            (f64::INFINITY, f64::NEG_INFINITY, 0usize),
            |(lo, hi, n), &v| (lo.min(v), hi.max(v), n + 1),
        );
        let v_mid = (0.5 * (hi + lo)).max(1.0);
        if n >= 2 && hi - lo > MAX_WHEEL_SPREAD_MPS + MAX_TURN_SPREAD_M2PS2 / v_mid {
            self.rejected += 1;
            return false;
        }
        let mean = |sel: &[usize]| {
            let vals: (f64, usize) = sel
                .iter()
                .filter_map(|&i| w[i])
                .fold((0.0, 0), |(s, n), v| (s + v, n + 1));
            (vals.1 == sel.len()).then(|| vals.0 / vals.1 as f64)
        };
        let any = {
            let (s, n) = w
                .iter()
                .flatten()
                .fold((0.0, 0), |(s, n), v| (s + v, n + 1));
            (n > 0).then(|| s / n as f64)
        };
        let v = match self.source {
            OdometerSource::Auto => mean(&[2, 3]).or(any),
            OdometerSource::AllWheels => any,
            OdometerSource::FrontWheels => mean(&[0, 1]).or(any),
            OdometerSource::VehicleSpeed => return false,
        };
        match v {
            Some(v) => {
                self.wheels_seen = true;
                self.set(t, v);
                true
            }
            None => false,
        }
    }

    /// A vehicle-speed signal; ignored once wheel speeds are flowing (unless configured).
    pub fn push_vehicle_speed(&mut self, t: f64, v: f64) -> bool {
        if !Self::valid(v) {
            self.rejected += 1;
            return false;
        }
        let use_it = match self.source {
            OdometerSource::VehicleSpeed => true,
            _ => !self.wheels_seen,
        };
        if use_it {
            self.set(t, v);
        }
        use_it
    }

    fn set(&mut self, t: f64, v: f64) {
        let v = v * self.direction;
        if let Some(prev) = self.v_mps {
            let dt = t - self.t_last;
            if dt > 1e-4 && dt < 1.0 {
                self.a_od.push(t, (v - prev) / dt);
            } else if dt >= 1.0 {
                self.a_od = Lowpass::new(self.a_od.tau_s);
            }
        }
        self.v_mps = Some(v);
        self.t_last = t;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wheels_that_disagree_beyond_any_turn_are_refused() {
        let mut o = Odometer::new(OdometerSource::Auto, 0.5);
        // A 5 m-radius turn at 4 m/s on a 1.6 m track: 3.36 vs 4.64 m/s, accepted.
        assert!(o.push_wheels(0.0, &[Some(3.36), Some(4.64), Some(3.36), Some(4.64)]));
        // Random in-range values: 12 km/h against 190 km/h.
        assert!(!o.push_wheels(0.02, &[Some(3.3), Some(52.8), Some(20.0), Some(40.0)]));
        assert_eq!(o.rejected, 1);
        assert_eq!(o.v_mps, Some(4.0));
        // At 30 m/s, 8 % apart (2.4 m/s) is still a car; 15 % (4.5 m/s) is not.
        assert!(o.push_wheels(0.04, &[Some(30.0), Some(32.4), Some(30.0), Some(32.4)]));
        assert!(!o.push_wheels(0.06, &[Some(30.0), Some(34.5), Some(30.0), Some(34.5)]));
    }

    #[test]
    fn rear_mean_preferred_and_fallbacks() {
        let mut o = Odometer::new(OdometerSource::Auto, 0.5);
        assert!(o.push_wheels(0.0, &[Some(11.0), Some(11.2), Some(10.0), Some(10.4)]));
        assert!((o.v_mps.unwrap() - 10.2).abs() < 1e-12);
        assert!(o.push_wheels(0.02, &[Some(11.0), Some(11.2), None, Some(10.4)]));
        assert!((o.v_mps.unwrap() - (11.0 + 11.2 + 10.4) / 3.0).abs() < 1e-12);
        // Vehicle speed is ignored once wheels flow.
        assert!(!o.push_vehicle_speed(0.03, 30.0));
        assert!(!o.push_wheels(0.04, &[Some(f64::NAN), None, None, None]));
        assert_eq!(o.rejected, 1);
    }

    #[test]
    fn a_od_tracks_constant_acceleration() {
        let mut o = Odometer::new(OdometerSource::Auto, 0.3);
        for k in 0..500 {
            let t = k as f64 * 0.02;
            o.push_vehicle_speed(t, 5.0 + 1.5 * t);
        }
        assert!((o.a_od() - 1.5).abs() < 1e-9);
    }

    #[test]
    fn reverse_gear_gives_negative_speed_and_silence_times_out() {
        let mut o = Odometer::new(OdometerSource::Auto, 0.3);
        o.push_wheels(0.0, &[Some(2.0); 4]);
        assert_eq!(o.v_mps, Some(2.0));
        o.set_reverse(true);
        o.push_wheels(0.02, &[Some(2.0); 4]);
        assert_eq!(o.v_mps, Some(-2.0));
        assert!(o.reversing());
        assert_eq!(o.speed_at(0.3, 0.5), Some(-2.0));
        assert_eq!(o.speed_at(0.6, 0.5), None);
    }
}
