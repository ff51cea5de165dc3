//! `solution.csv`: fixed column order and fixed decimals, so replays compare byte for byte.

use std::io::Write;

use crate::nav::Solution;

/// Header row of `solution.csv`.
pub const SOLUTION_CSV_HEADER: &str =
    "t_unix,lat_deg,lon_deg,height_m,vel_e_mps,vel_n_mps,vel_u_mps,azimuth_deg,pitch_deg,roll_deg,h_std_m,mode,system,integrity";

/// Writes the header and one row per solution. 1e-9 deg is 0.1 mm: finer than any solution.
pub fn write_solution_csv(w: &mut impl Write, solutions: &[Solution]) -> std::io::Result<()> {
    writeln!(w, "{SOLUTION_CSV_HEADER}")?;
    for s in solutions {
        write_solution_row(w, s)?;
    }
    Ok(())
}

/// One row of `solution.csv` (no header).
pub fn write_solution_row(w: &mut impl Write, s: &Solution) -> std::io::Result<()> {
    writeln!(
        w,
        "{:.3},{:.9},{:.9},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{},{},{}",
        s.t,
        s.lat_deg,
        s.lon_deg,
        s.height_m,
        s.vel_e_mps,
        s.vel_n_mps,
        s.vel_u_mps,
        s.azimuth_deg,
        s.pitch_deg,
        s.roll_deg,
        s.h_std_m,
        s.mode.as_str(),
        s.system.as_str(),
        s.integrity.names()
    )
}
