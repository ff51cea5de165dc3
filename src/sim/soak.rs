//! Soak drive (issue 11 item 9): a simulated drive of many hours, generated one hour at a time
//! with [`crate::nav::testgen`] (so memory holds one hour, never the whole drive) and fed through
//! the navigation [`Pipeline`] at full speed. Every simulated minute the EKF covariance is
//! checked: finite, symmetric, and positive definite on the states in use (diagonal > 0; a
//! frozen state keeps a zero row). Each hour drops GNSS for 60 s, so dead-reckoning growth and
//! recovery are part of the soak. The caller samples memory at each [`HourReport`] (the bench
//! reads VmRSS; the library stays free of process I/O).

use nalgebra::DMatrix;

use crate::nav::earth::Geodetic;
use crate::nav::testgen::{generate, seg, SensorSpec};
use crate::nav::{Measurement, NavConfig, Pipeline, Solution, SystemKind};

/// What one simulated hour did.
#[derive(Debug, Clone, PartialEq)]
pub struct HourReport {
    pub hour: u32,
    pub events: u64,
    pub solutions: u64,
    /// Largest horizontal σ of the hour's solutions, m (the outage's growth included).
    pub max_h_std_m: f64,
    /// Smallest and largest eigenvalue of the active covariance block over the hour's checks.
    pub min_eig: f64,
    pub max_eig: f64,
    /// Navigator restarts so far (must stay 0: the clock runs on across hours).
    pub time_restarts: u64,
}

/// One 10-minute block: off from a stop, cruise, turns both ways, back to a stop.
fn block() -> Vec<crate::nav::testgen::Segment> {
    vec![
        seg(10.0, 1.5, 0.0),
        seg(120.0, 0.0, 0.0),
        seg(10.0, 0.0, 9.0),
        seg(100.0, 0.0, 0.0),
        seg(10.0, 0.0, -9.0),
        seg(200.0, 0.0, 0.0),
        seg(20.0, 0.0, 4.5),
        seg(90.0, 0.0, 0.0),
        seg(10.0, -1.5, 0.0),
        seg(30.0, 0.0, 0.0),
    ]
}

/// Checks the covariance; returns its (min, max) eigenvalue over the active states.
fn check_covariance(p: &crate::nav::ekf::StateMat, t: f64) -> Result<(f64, f64), String> {
    if p.iter().any(|v| !v.is_finite()) {
        return Err(format!("t = {t:.1}: covariance not finite"));
    }
    let scale = p.diagonal().amax().max(1e-300);
    if (p - p.transpose()).amax() > 1e-9 * scale {
        return Err(format!("t = {t:.1}: covariance not symmetric"));
    }
    let active: Vec<usize> = (0..p.nrows()).filter(|&i| p[(i, i)] > 0.0).collect();
    let sub = DMatrix::from_fn(active.len(), active.len(), |r, c| p[(active[r], active[c])]);
    let eig = sub.symmetric_eigenvalues();
    let (min, max) = (eig.min(), eig.max());
    if min.is_nan() || min <= 0.0 {
        return Err(format!(
            "t = {t:.1}: covariance not positive definite (eigenvalue {min:e})"
        ));
    }
    Ok((min, max))
}

/// Runs `hours` simulated hours; `on_hour` sees each hour's report as it completes. Errors on
/// the first covariance or solution check that fails.
pub fn run(
    hours: u32,
    system: SystemKind,
    mut on_hour: impl FnMut(&HourReport),
) -> Result<Vec<HourReport>, String> {
    let mut nav = Pipeline::new(NavConfig {
        system,
        ..NavConfig::default()
    });
    let sp = SensorSpec::esc_car();
    let mut start = Geodetic {
        lat_rad: 37.4f64.to_radians(),
        lon_rad: (-122.1f64).to_radians(),
        height_m: 30.0,
    };
    let (mut az, mut speed) = (0.3, 0.0);
    let t0 = 1.7e9;
    let segments: Vec<_> = (0..6).flat_map(|_| block()).collect();
    let mut reports = Vec::new();
    let mut sols: Vec<Solution> = Vec::new();
    for hour in 0..hours {
        let t_hour = t0 + f64::from(hour) * 3600.0;
        let drive = generate(
            u64::from(hour) + 1,
            t_hour,
            start,
            az,
            speed,
            &segments,
            &sp,
        );
        let outage = (t_hour + 1800.0, t_hour + 1860.0);
        let mut rep = HourReport {
            hour: hour + 1,
            events: 0,
            solutions: 0,
            max_h_std_m: 0.0,
            min_eig: f64::INFINITY,
            max_eig: 0.0,
            time_restarts: 0,
        };
        let mut next_check = t_hour + 60.0;
        for ev in &drive.events {
            if matches!(ev.m, Measurement::Gnss(_)) && ev.t >= outage.0 && ev.t < outage.1 {
                continue;
            }
            sols.clear();
            nav.push(ev, &mut sols);
            rep.events += 1;
            for s in &sols {
                if !(s.lat_deg.is_finite() && s.lon_deg.is_finite() && s.h_std_m.is_finite()) {
                    return Err(format!("t = {:.1}: non-finite solution {s:?}", s.t));
                }
                rep.max_h_std_m = rep.max_h_std_m.max(s.h_std_m);
            }
            rep.solutions += sols.len() as u64;
            if ev.t >= next_check {
                next_check += 60.0;
                if nav.navigator().corrections().gyro_bias_rps.is_finite() {
                    let (lo, hi) = check_covariance(&nav.navigator().ekf().covariance(), ev.t)?;
                    rep.min_eig = rep.min_eig.min(lo);
                    rep.max_eig = rep.max_eig.max(hi);
                }
            }
        }
        rep.time_restarts = nav.navigator().stats().time_restarts;
        let last = drive
            .truth
            .last()
            .ok_or("the generator produced no truth")?;
        start = last.pos;
        az = last.azimuth_rad;
        speed = last.speed_mps;
        on_hour(&rep);
        reports.push(rep);
    }
    Ok(reports)
}
