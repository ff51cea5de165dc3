//! `solution.csv`: fixed column order and fixed decimals, so replays compare byte for byte.

use std::io::Write;

use crate::nav::{IntegrityFlags, Solution};
use crate::text::fixed::push_fixed;

/// Header row of `solution.csv`.
pub const SOLUTION_CSV_HEADER: &str =
    "t_unix,lat_deg,lon_deg,height_m,vel_e_mps,vel_n_mps,vel_u_mps,azimuth_deg,pitch_deg,roll_deg,h_std_m,mode,system,integrity";

/// Writes the header and one row per solution. 1e-9 deg is 0.1 mm: finer than any solution.
pub fn write_solution_csv(w: &mut impl Write, solutions: &[Solution]) -> std::io::Result<()> {
    writeln!(w, "{SOLUTION_CSV_HEADER}")?;
    let mut buf = Vec::with_capacity(64 * 1024);
    for s in solutions {
        push_solution_row(&mut buf, s);
        if buf.len() > 60 * 1024 {
            w.write_all(&buf)?;
            buf.clear();
        }
    }
    w.write_all(&buf)
}

/// One row of `solution.csv` (no header).
pub fn write_solution_row(w: &mut impl Write, s: &Solution) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(192);
    push_solution_row(&mut buf, s);
    w.write_all(&buf)
}

/// Appends one row: the text of
/// `"{:.3},{:.9},{:.9},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{},{},{}\n"` over t, lat,
/// lon, height, the velocities, azimuth, pitch, roll, h_std, mode, system and the integrity
/// names (`tests::rows_match_the_format_reference` checks that).
fn push_solution_row(buf: &mut Vec<u8>, s: &Solution) {
    push_fixed::<3>(buf, s.t);
    for v in [s.lat_deg, s.lon_deg] {
        buf.push(b',');
        push_fixed::<9>(buf, v);
    }
    for v in [
        s.height_m,
        s.vel_e_mps,
        s.vel_n_mps,
        s.vel_u_mps,
        s.azimuth_deg,
        s.pitch_deg,
        s.roll_deg,
        s.h_std_m,
    ] {
        buf.push(b',');
        push_fixed::<3>(buf, v);
    }
    for text in [s.mode.as_str(), s.system.as_str()] {
        buf.push(b',');
        buf.extend_from_slice(text.as_bytes());
    }
    buf.push(b',');
    let mut first = true;
    for (flag, name) in IntegrityFlags::ALL {
        if s.integrity.contains(flag) {
            if !first {
                buf.push(b'|');
            }
            buf.extend_from_slice(name.as_bytes());
            first = false;
        }
    }
    buf.push(b'\n');
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::{NavMode, SystemKind};

    /// The row as the `writeln!` expression it replaced printed it.
    fn reference(s: &Solution) -> String {
        format!(
            "{:.3},{:.9},{:.9},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{},{},{}\n",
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

    #[test]
    fn rows_match_the_format_reference() {
        // xorshift64*: a fixed stream of doubles over the columns' ranges, plus signs and
        // rounding ties.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            (state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        };
        let modes = [
            NavMode::Init,
            NavMode::Gnss,
            NavMode::DeadReckoning,
            NavMode::Radar,
        ];
        let systems = [
            SystemKind::RissGnss,
            SystemKind::RadRissGnss,
            SystemKind::FosRadRissGnss,
        ];
        let mut all = Vec::new();
        let mut want = String::new();
        for k in 0..3000 {
            let mut integrity = IntegrityFlags::default();
            for (bit, (flag, _)) in IntegrityFlags::ALL.iter().enumerate() {
                if (k >> bit) & 1 == 1 {
                    integrity |= *flag;
                }
            }
            let s = Solution {
                t: 1.5e9 + 1e8 * next(),
                lat_deg: 180.0 * next() - 90.0,
                lon_deg: 360.0 * next() - 180.0,
                height_m: if k % 7 == 0 {
                    -0.0
                } else {
                    2000.0 * next() - 100.0
                },
                vel_e_mps: 80.0 * next() - 40.0,
                vel_n_mps: if k % 5 == 0 {
                    0.0625
                } else {
                    80.0 * next() - 40.0
                },
                vel_u_mps: if k % 3 == 0 { -0.0004 } else { next() - 0.5 },
                azimuth_deg: 360.0 * next(),
                pitch_deg: 10.0 * next() - 5.0,
                roll_deg: 0.0,
                h_std_m: if k % 11 == 0 { f64::NAN } else { 10.0 * next() },
                std_n_m: 1.0,
                std_e_m: 1.0,
                std_u_m: 1.0,
                mode: modes[k % modes.len()],
                system: systems[k % systems.len()],
                integrity,
            };
            want.push_str(&reference(&s));
            all.push(s);
        }
        let mut got = Vec::new();
        write_solution_csv(&mut got, &all).expect("writes to a Vec");
        let got = String::from_utf8(got).expect("ascii");
        assert_eq!(got, format!("{SOLUTION_CSV_HEADER}\n{want}"));
        let mut row = Vec::new();
        write_solution_row(&mut row, &all[1]).expect("writes to a Vec");
        assert_eq!(String::from_utf8(row).expect("ascii"), reference(&all[1]));
    }
}
