//! The truth file (`truth.csv`) and solution files (`solution.csv`): row type, writer, reader,
//! and time interpolation. Columns: `t_unix,lat_deg,lon_deg,height_m,vel_e_mps,vel_n_mps,
//! vel_u_mps,azimuth_deg,pitch_deg,roll_deg` (solutions add `h_std_m,mode,system`). A truth
//! with positions only (e.g. `t_unix,lat_deg,lon_deg,height_m[,speed_mps]`, as real reference
//! trajectories come) gets its velocity and attitude from the positions.

use std::io::Write;
use std::path::Path;

use super::geo::wrap_180;
use super::SimError;

/// One row of a truth or solution file.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct NavRow {
    pub t_unix: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub height_m: f64,
    #[serde(default = "missing")]
    pub vel_e_mps: f64,
    #[serde(default = "missing")]
    pub vel_n_mps: f64,
    #[serde(default = "missing")]
    pub vel_u_mps: f64,
    #[serde(default = "missing")]
    pub azimuth_deg: f64,
    #[serde(default = "missing")]
    pub pitch_deg: f64,
    #[serde(default = "missing")]
    pub roll_deg: f64,
    #[serde(default)]
    pub h_std_m: Option<f64>,
    #[serde(default)]
    pub mode: Option<String>,
    #[serde(default)]
    pub system: Option<String>,
}

fn missing() -> f64 {
    f64::NAN
}

pub const TRUTH_HEADER: &str =
    "t_unix,lat_deg,lon_deg,height_m,vel_e_mps,vel_n_mps,vel_u_mps,azimuth_deg,pitch_deg,roll_deg";

/// Writes the truth rows (10 decimals of a degree ≈ 0.01 mm).
pub fn write_truth(w: &mut impl Write, rows: &[NavRow]) -> std::io::Result<()> {
    writeln!(w, "{TRUTH_HEADER}")?;
    for r in rows {
        writeln!(
            w,
            "{:.3},{:.10},{:.10},{:.4},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5}",
            r.t_unix,
            r.lat_deg,
            r.lon_deg,
            r.height_m,
            r.vel_e_mps,
            r.vel_n_mps,
            r.vel_u_mps,
            r.azimuth_deg,
            r.pitch_deg,
            r.roll_deg
        )?;
    }
    Ok(())
}

/// Reads a truth or solution CSV (extra columns are ignored; rows must be time-ordered).
pub fn read_nav_csv(path: &Path) -> Result<Vec<NavRow>, SimError> {
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_path(path)
        .map_err(|e| SimError::Csv(path.display().to_string(), e.to_string()))?;
    let mut rows = Vec::new();
    for (i, rec) in rdr.deserialize::<NavRow>().enumerate() {
        let r = rec.map_err(|e| {
            SimError::Csv(path.display().to_string(), format!("row {}: {e}", i + 2))
        })?;
        if !(r.t_unix.is_finite() && r.lat_deg.is_finite() && r.lon_deg.is_finite()) {
            return Err(SimError::Csv(
                path.display().to_string(),
                format!("row {}: non-finite value", i + 2),
            ));
        }
        if let Some(prev) = rows.last() {
            let prev: &NavRow = prev;
            if r.t_unix < prev.t_unix {
                return Err(SimError::Csv(
                    path.display().to_string(),
                    format!("row {}: time goes backwards", i + 2),
                ));
            }
        }
        rows.push(r);
    }
    derive_missing(&mut rows);
    Ok(rows)
}

/// Fills absent velocity (central differences of the positions), azimuth (velocity direction,
/// held below 0.3 m/s) and pitch/roll (pitch from the velocity, roll 0).
fn derive_missing(rows: &mut [NavRow]) {
    let n = rows.len();
    let need_vel = rows
        .iter()
        .any(|r| r.vel_e_mps.is_nan() || r.vel_n_mps.is_nan());
    if need_vel && n >= 2 {
        let vel: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let (a, b) = (&rows[i.saturating_sub(1)], &rows[(i + 1).min(n - 1)]);
                let dt = b.t_unix - a.t_unix;
                if dt <= 0.0 {
                    return [0.0; 3];
                }
                let (de, dn) =
                    super::geo::en_offset_m(a.lat_deg, a.lon_deg, a.height_m, b.lat_deg, b.lon_deg);
                [de / dt, dn / dt, (b.height_m - a.height_m) / dt]
            })
            .collect();
        for (r, v) in rows.iter_mut().zip(vel) {
            if r.vel_e_mps.is_nan() || r.vel_n_mps.is_nan() {
                (r.vel_e_mps, r.vel_n_mps) = (v[0], v[1]);
            }
            if r.vel_u_mps.is_nan() {
                r.vel_u_mps = v[2];
            }
        }
    }
    let mut last_az = 0.0;
    for r in rows.iter_mut() {
        let (ve, vn, vu) = (r.vel_e_mps, r.vel_n_mps, r.vel_u_mps);
        let sp = ve.hypot(vn);
        if r.azimuth_deg.is_nan() {
            r.azimuth_deg = if sp > 0.3 {
                super::geo::wrap_360(ve.atan2(vn).to_degrees())
            } else {
                last_az
            };
        }
        last_az = r.azimuth_deg;
        if r.pitch_deg.is_nan() {
            r.pitch_deg = if sp > 0.3 && vu.is_finite() {
                vu.atan2(sp).to_degrees()
            } else {
                0.0
            };
        }
        if r.roll_deg.is_nan() {
            r.roll_deg = 0.0;
        }
        for v in [&mut r.vel_e_mps, &mut r.vel_n_mps, &mut r.vel_u_mps] {
            if v.is_nan() {
                *v = 0.0;
            }
        }
    }
}

/// Truth interpolated at `t` (linear; azimuth along the shorter arc). `None` outside the span.
pub fn interpolate(rows: &[NavRow], t: f64) -> Option<NavRow> {
    let first = rows.first()?;
    let last = rows.last()?;
    if t < first.t_unix - 1e-6 || t > last.t_unix + 1e-6 {
        return None;
    }
    let i = rows.partition_point(|r| r.t_unix < t);
    if i == 0 {
        return Some(first.clone());
    }
    if i >= rows.len() {
        return Some(last.clone());
    }
    let (a, b) = (&rows[i - 1], &rows[i]);
    let span = b.t_unix - a.t_unix;
    let f = if span > 0.0 {
        (t - a.t_unix) / span
    } else {
        1.0
    };
    let l = |x: f64, y: f64| x + f * (y - x);
    Some(NavRow {
        t_unix: t,
        lat_deg: l(a.lat_deg, b.lat_deg),
        lon_deg: a.lon_deg + f * wrap_180(b.lon_deg - a.lon_deg),
        height_m: l(a.height_m, b.height_m),
        vel_e_mps: l(a.vel_e_mps, b.vel_e_mps),
        vel_n_mps: l(a.vel_n_mps, b.vel_n_mps),
        vel_u_mps: l(a.vel_u_mps, b.vel_u_mps),
        azimuth_deg: super::geo::wrap_360(
            a.azimuth_deg + f * wrap_180(b.azimuth_deg - a.azimuth_deg),
        ),
        pitch_deg: l(a.pitch_deg, b.pitch_deg),
        roll_deg: l(a.roll_deg, b.roll_deg),
        h_std_m: None,
        mode: None,
        system: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_positions_only_truth_gets_velocity_and_azimuth_from_its_positions() {
        // Due east at 20 m/s on the equator: 20 m per 1e-3 s·… = 20 / 111_319.49 deg/s.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("truth.csv");
        let mut text = String::from("t_unix,lat_deg,lon_deg,height_m,speed_mps\n");
        let deg_per_m = 1.0 / (6_378_137.0 * std::f64::consts::PI / 180.0);
        for i in 0..21 {
            let t = 100.0 + 0.05 * f64::from(i);
            let x = 20.0 * 0.05 * f64::from(i);
            text.push_str(&format!("{t},0.0,{},10.0,20.0\n", x * deg_per_m));
        }
        std::fs::write(&p, text).unwrap();
        let rows = read_nav_csv(&p).unwrap();
        assert_eq!(rows.len(), 21);
        for r in &rows {
            assert!((r.vel_e_mps - 20.0).abs() < 1e-3, "{r:?}");
            assert!(r.vel_n_mps.abs() < 1e-6 && r.vel_u_mps.abs() < 1e-9);
            assert!((r.azimuth_deg - 90.0).abs() < 1e-6, "{r:?}");
            assert_eq!((r.pitch_deg, r.roll_deg), (0.0, 0.0));
        }
    }
}
