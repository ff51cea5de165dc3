//! The profile patch a replay recommends: the navigator's self-calibration (corrected signs,
//! gravity, learned odometer and gyro scale) written as the TOML lines to put in the vehicle
//! profile, so the next run starts right instead of correcting itself again.

use crate::nav::CalibrationReport;
use crate::vehicle::{VehicleProfile, YawRateMap};

/// An odometer scale is worth writing into the profile when it is this far from 1 and known to
/// a fifth of that.
const MIN_SCALE_CHANGE: f64 = 0.003;
/// Likewise for the yaw-rate scale (ESC gyros are specified to a few percent).
const MIN_GYRO_SCALE_CHANGE: f64 = 0.02;

/// TOML lines (`[section] key = value  # why`) for the profile.
pub fn recommend(profile: &VehicleProfile, cal: &CalibrationReport) -> Vec<String> {
    let mut out = Vec::new();
    let conv = &cal.conventions;
    if let Some(YawRateMap::Signal(y)) = &profile.yaw_rate {
        if conv.yaw_rate_sign.corrected {
            out.push(format!(
                "[yaw_rate] sign = {}  # yaw rate was inverted",
                -y.sign
            ));
        }
        if let (Some(g), Some(sg)) = (cal.gyro_scale, cal.gyro_scale_sigma) {
            if (g - 1.0).abs() >= MIN_GYRO_SCALE_CHANGE && sg < 0.2 * (g - 1.0).abs() {
                out.push(format!(
                    "[yaw_rate] scale = {:.4}  # learned yaw-rate scale {g:.4} ± {sg:.4}",
                    y.scale * g
                ));
            }
        }
    }
    if let Some(a) = &profile.accel_lat {
        if conv.accel_lat_sign.corrected {
            out.push(format!(
                "[accel_lat] sign = {}  # lateral acceleration was inverted",
                -a.sign
            ));
        }
    }
    if profile.accel_lon.is_some() && conv.accel_lon_gravity.corrected {
        out.push(format!(
            "[accel_lon] gravity = {}  # coefficient on g·grade {:.2}",
            cal.accel_lon_gravity,
            conv.accel_lon_gravity.statistic.unwrap_or(f64::NAN)
        ));
    }
    if let (Some(k), Some(sk)) = (cal.odo_scale, cal.odo_scale_sigma) {
        if (k - 1.0).abs() >= MIN_SCALE_CHANGE && sk < 0.2 * (k - 1.0).abs() {
            if let Some(w) = &profile.wheel_speeds {
                out.push(format!(
                    "[wheel_speeds] scale = {:.4}  # learned odometer scale {k:.4} ± {sk:.4}",
                    w.scale * k
                ));
            } else if let Some(v) = &profile.vehicle_speed {
                out.push(format!(
                    "[vehicle_speed] scale = {:.4}  # learned odometer scale {k:.4} ± {sk:.4}",
                    v.scale * k
                ));
            }
        }
    }
    out
}
