//! The GNSS fix value type.

use serde::Serialize;

/// Fix dimension, as gpsd reports it in TPV `mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub enum FixMode {
    NoFix = 1,
    Fix2d = 2,
    Fix3d = 3,
}

/// One navigation epoch from the receiver, merged from all sentences sharing its UTC time.
///
/// `t_unix` is the fix's own UTC epoch (seconds since 1970, UTC), not the receive time; the
/// navigator aligns it with CAN time. Optional fields are `None` when the receiver did not send
/// them (or sent empty fields).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GnssFix {
    pub t_unix: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Altitude above mean sea level (GGA field 9).
    pub alt_msl_m: Option<f64>,
    /// Ellipsoidal height = MSL altitude + geoid separation, only when the separation is given.
    pub alt_hae_m: Option<f64>,
    pub geoid_sep_m: Option<f64>,
    pub mode: FixMode,
    /// GGA fix quality (0 invalid, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, 6 dead reckoning...).
    pub quality: u8,
    pub sats: Option<u8>,
    pub hdop: Option<f64>,
    pub speed_mps: Option<f64>,
    /// Course over ground, degrees clockwise from true north.
    pub course_deg: Option<f64>,
    /// True heading from HDT (dual-antenna receivers), degrees.
    pub heading_deg: Option<f64>,
    /// 1-sigma errors from GST (metres).
    pub sigma_lat_m: Option<f64>,
    pub sigma_lon_m: Option<f64>,
    pub sigma_alt_m: Option<f64>,
}
