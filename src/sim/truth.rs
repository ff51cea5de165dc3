//! The truth file (`truth.csv`) and solution files (`solution.csv`): row type, writer, reader,
//! and time interpolation. Columns: `t_unix,lat_deg,lon_deg,height_m,vel_e_mps,vel_n_mps,
//! vel_u_mps,azimuth_deg,pitch_deg,roll_deg` (solutions add `h_std_m,mode,system`).

use std::io::Write;
use std::path::Path;

use super::geo::wrap_180;
use super::SimError;

/// One row of a truth or solution file. Only time and position are required: velocity and
/// attitude columns may be absent (reference poses such as the RAV4 truth have none), and
/// then read as NaN, which the evaluation treats as "not known".
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct NavRow {
    pub t_unix: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    #[serde(default = "nan")]
    pub height_m: f64,
    #[serde(default = "nan")]
    pub vel_e_mps: f64,
    #[serde(default = "nan")]
    pub vel_n_mps: f64,
    #[serde(default = "nan")]
    pub vel_u_mps: f64,
    #[serde(default = "nan")]
    pub azimuth_deg: f64,
    #[serde(default = "nan")]
    pub pitch_deg: f64,
    #[serde(default = "nan")]
    pub roll_deg: f64,
    #[serde(default)]
    pub h_std_m: Option<f64>,
    #[serde(default)]
    pub mode: Option<String>,
    #[serde(default)]
    pub system: Option<String>,
}

fn nan() -> f64 {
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
    Ok(rows)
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
