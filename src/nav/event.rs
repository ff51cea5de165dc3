//! Measurements entering the navigator.

use crate::gnss::GnssFix;

/// One timestamped measurement. `t` is seconds on the common time base (CAN timestamps; GNSS
/// fixes use their UTC epoch, which on a synchronized logger is the same base).
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub t: f64,
    pub m: Measurement,
}

/// A radar object (one ACC track) in the host body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadarTarget {
    /// Track slot / id as the radar numbers it.
    pub id: u16,
    /// Longitudinal distance to the object, metres (forward positive).
    pub range_m: f64,
    /// Lateral offset, metres, right positive.
    pub lateral_m: f64,
    /// Relative speed (object minus host) along the range, m/s; positive = gap opening.
    pub rel_speed_mps: Option<f64>,
    /// Radar's validity / confidence flag or score (profile decides what counts as valid).
    pub valid: bool,
    pub score: Option<f64>,
}

/// What was measured. Units are SI, already converted by the vehicle profile.
#[derive(Debug, Clone, PartialEq)]
pub enum Measurement {
    /// Individual wheel speeds in m/s (FL, FR, RL, RR); `None` for wheels the car does not report.
    WheelSpeeds([Option<f64>; 4]),
    /// A single vehicle-speed signal in m/s (odometer speed v_od).
    VehicleSpeed(f64),
    /// Vertical gyro ω_z, rad/s, positive counter-clockwise seen from above (left turn).
    YawRate(f64),
    /// Forward specific force f_y, m/s².
    AccelLon(f64),
    /// Transversal (right) specific force f_x, m/s².
    AccelLat(f64),
    /// Raw magnetometer, body frame (x right, y forward, z up), arbitrary but consistent units.
    Magnetometer { x: f64, y: f64, z: f64 },
    /// Compass heading, radians clockwise from magnetic (or true, per profile) north.
    CompassHeading { heading_rad: f64, is_true: bool },
    /// All radar tracks of one radar cycle.
    Radar(Vec<RadarTarget>),
    /// A GNSS epoch. Boxed: a fix is ≈ 190 bytes, every other variant ≤ 64, and events are
    /// stored in bulk (the navigator's convention re-run record keeps up to two minutes of them).
    Gnss(Box<GnssFix>),
    /// The gear selector: true while reverse is engaged (wheel speeds then count backwards).
    ReverseGear(bool),
}

impl Measurement {
    /// A GNSS epoch (boxes the fix).
    pub fn gnss(fix: GnssFix) -> Self {
        Measurement::Gnss(Box::new(fix))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_stay_compact_for_bulk_storage() {
        // The widest inline variant is the four optional wheel speeds (64 bytes); a fix inline
        // made every event ≈ 200 bytes and doubled the peak memory of a re-run record.
        assert!(
            std::mem::size_of::<Event>() <= 80,
            "{}",
            std::mem::size_of::<Event>()
        );
    }
}
