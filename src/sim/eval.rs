//! Evaluation of navigation solutions against truth (spec §7.3): per-outage 2D RMSE, 2D max,
//! error at the end of the outage, along-/cross-track split, and whole-run and while-GNSS
//! figures. Truth is interpolated to the solution epochs; errors are solution − truth in a local
//! east/north frame at the truth point.

use serde::Serialize;

use std::path::Path;

use crate::nav::Solution;

use super::geo::{en_offset_m, wrap_180};
use super::truth::{interpolate, NavRow};
use super::SimError;

/// Error of one solution epoch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorSample {
    pub t_unix: f64,
    pub east_m: f64,
    pub north_m: f64,
    pub up_m: f64,
    /// Horizontal error magnitude.
    pub e2d_m: f64,
    /// Component along the truth direction of travel (positive = ahead).
    pub along_m: f64,
    /// Component across it (positive = right of the truth track).
    pub cross_m: f64,
    pub azimuth_err_deg: f64,
    /// Solution reported it was initialized (mode != "init").
    pub initialized: bool,
}

/// Errors of every solution epoch inside the truth's time span.
pub fn errors(solution: &[NavRow], truth: &[NavRow]) -> Vec<ErrorSample> {
    let mut out = Vec::with_capacity(solution.len());
    for s in solution {
        let Some(r) = interpolate(truth, s.t_unix) else {
            continue;
        };
        let h = if r.height_m.is_finite() {
            r.height_m
        } else {
            0.0
        };
        let (de, dn) = en_offset_m(r.lat_deg, r.lon_deg, h, s.lat_deg, s.lon_deg);
        let (ue, un) = track_direction(truth, &r).unwrap_or((0.0, 0.0));
        out.push(ErrorSample {
            t_unix: s.t_unix,
            east_m: de,
            north_m: dn,
            up_m: s.height_m - r.height_m,
            e2d_m: de.hypot(dn),
            along_m: de * ue + dn * un,
            cross_m: de * un - dn * ue,
            azimuth_err_deg: wrap_180(s.azimuth_deg - r.azimuth_deg),
            initialized: s.mode.as_deref() != Some("init"),
        });
    }
    out
}

/// Unit east/north direction of travel of the truth at `r`: its velocity, else (a truth
/// without velocity columns) the track between the truth positions 0.5 s either side, else
/// its azimuth when stopped. None when nothing tells.
fn track_direction(truth: &[NavRow], r: &NavRow) -> Option<(f64, f64)> {
    let speed = r.vel_e_mps.hypot(r.vel_n_mps);
    if speed.is_finite() {
        if speed > 0.3 {
            return Some((r.vel_e_mps / speed, r.vel_n_mps / speed));
        }
    } else if let (Some(a), Some(b)) = (
        interpolate(truth, r.t_unix - 0.5).or_else(|| truth.first().cloned()),
        interpolate(truth, r.t_unix + 0.5).or_else(|| truth.last().cloned()),
    ) {
        let (de, dn) = en_offset_m(a.lat_deg, a.lon_deg, 0.0, b.lat_deg, b.lon_deg);
        let d = de.hypot(dn);
        if d > 0.3 {
            return Some((de / d, dn / d));
        }
    }
    let a = r.azimuth_deg.to_radians();
    a.is_finite().then(|| (a.sin(), a.cos()))
}

/// Summary of a set of error samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    pub n: usize,
    pub rmse_2d_m: f64,
    pub max_2d_m: f64,
    pub mean_2d_m: f64,
    /// 2D error at the last epoch of the set (the end of an outage).
    pub end_2d_m: f64,
    pub along_rms_m: f64,
    pub cross_rms_m: f64,
    pub along_end_m: f64,
    pub cross_end_m: f64,
    pub up_rms_m: f64,
    pub azimuth_rms_deg: f64,
}

/// Metrics of `samples` (None when empty).
pub fn metrics<'a>(samples: impl IntoIterator<Item = &'a ErrorSample>) -> Option<Metrics> {
    let mut n = 0usize;
    let (mut s2, mut smax, mut s1, mut sa, mut sc, mut su, mut saz) =
        (0.0, 0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut nu, mut naz) = (0usize, 0usize);
    let mut last: Option<&ErrorSample> = None;
    for e in samples {
        n += 1;
        s2 += e.e2d_m * e.e2d_m;
        s1 += e.e2d_m;
        smax = smax.max(e.e2d_m);
        sa += e.along_m * e.along_m;
        sc += e.cross_m * e.cross_m;
        if e.up_m.is_finite() {
            su += e.up_m * e.up_m;
            nu += 1;
        }
        if e.azimuth_err_deg.is_finite() {
            saz += e.azimuth_err_deg * e.azimuth_err_deg;
            naz += 1;
        }
        last = Some(e);
    }
    let last = last?;
    let nf = n as f64;
    Some(Metrics {
        n,
        rmse_2d_m: (s2 / nf).sqrt(),
        max_2d_m: smax,
        mean_2d_m: s1 / nf,
        end_2d_m: last.e2d_m,
        along_rms_m: (sa / nf).sqrt(),
        cross_rms_m: (sc / nf).sqrt(),
        along_end_m: last.along_m,
        cross_end_m: last.cross_m,
        // NaN (JSON null) when the truth has no height / azimuth.
        up_rms_m: (su / nu as f64).sqrt(),
        azimuth_rms_deg: (saz / naz as f64).sqrt(),
    })
}

/// An outage window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Outage {
    pub start_unix: f64,
    pub duration_s: f64,
}

impl Outage {
    /// Half-open [start, start + duration), as the replay drops GNSS: the fix at the end
    /// instant is already used, so the last epoch inside is the worst, uncorrected one.
    pub fn contains(&self, t: f64) -> bool {
        t >= self.start_unix && t < self.start_unix + self.duration_s
    }
}

/// Metrics of one outage.
#[derive(Debug, Clone, Serialize)]
pub struct OutageResult {
    pub outage: Outage,
    pub metrics: Option<Metrics>,
}

/// The evaluation of one solution.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub system: String,
    /// First truth epoch (outages are labelled relative to it).
    pub truth_start_unix: f64,
    pub outages: Vec<OutageResult>,
    /// All initialized epochs.
    pub whole: Option<Metrics>,
    /// Initialized epochs outside every outage.
    pub with_gnss: Option<Metrics>,
    /// Error time series (not serialized; for plots).
    #[serde(skip)]
    pub samples: Vec<ErrorSample>,
}

/// Evaluates one solution against truth over the given outages.
pub fn evaluate(
    system: &str,
    solution: &[NavRow],
    truth: &[NavRow],
    outages: &[Outage],
) -> Result<Report, SimError> {
    let samples = errors(solution, truth);
    if samples.is_empty() {
        return Err(SimError::Eval(format!(
            "solution `{system}` has no epoch inside the truth's time span"
        )));
    }
    let init: Vec<&ErrorSample> = samples.iter().filter(|e| e.initialized).collect();
    let outs = outages
        .iter()
        .map(|o| OutageResult {
            outage: *o,
            metrics: metrics(init.iter().copied().filter(|e| o.contains(e.t_unix))),
        })
        .collect();
    Ok(Report {
        system: system.to_string(),
        truth_start_unix: truth.first().map(|r| r.t_unix).unwrap_or(0.0),
        outages: outs,
        whole: metrics(init.iter().copied()),
        with_gnss: metrics(
            init.iter()
                .copied()
                .filter(|e| !outages.iter().any(|o| o.contains(e.t_unix))),
        ),
        samples,
    })
}

/// Navigator solutions as rows (for [`evaluate`]).
pub fn solution_rows(sols: &[Solution]) -> Vec<NavRow> {
    sols.iter()
        .map(|s| NavRow {
            t_unix: s.t,
            lat_deg: s.lat_deg,
            lon_deg: s.lon_deg,
            height_m: s.height_m,
            vel_e_mps: s.vel_e_mps,
            vel_n_mps: s.vel_n_mps,
            vel_u_mps: s.vel_u_mps,
            azimuth_deg: s.azimuth_deg,
            pitch_deg: s.pitch_deg,
            roll_deg: s.roll_deg,
            h_std_m: Some(s.h_std_m),
            mode: Some(s.mode.as_str().to_string()),
            system: Some(s.system.as_str().to_string()),
        })
        .collect()
}

/// Evaluates several in-memory solutions (label, epochs). A solution with no epoch inside the
/// truth span yields a report without metrics rather than an error, so a table still prints.
pub fn evaluate_many(
    solutions: &[(String, Vec<Solution>)],
    truth: &[NavRow],
    outages: &[Outage],
) -> Vec<Report> {
    solutions
        .iter()
        .map(|(name, sols)| {
            evaluate(name, &solution_rows(sols), truth, outages).unwrap_or_else(|_| Report {
                system: name.clone(),
                truth_start_unix: truth.first().map(|r| r.t_unix).unwrap_or(0.0),
                outages: outages
                    .iter()
                    .map(|o| OutageResult {
                        outage: *o,
                        metrics: None,
                    })
                    .collect(),
                whole: None,
                with_gnss: None,
                samples: Vec::new(),
            })
        })
        .collect()
}

/// Reads the truth CSV of a simulated drive.
pub fn read_truth_csv(path: &Path) -> Result<Vec<NavRow>, SimError> {
    super::truth::read_nav_csv(path)
}

/// Reads the outages of a simulated drive: `path` is an `outages.txt` or a directory holding one.
pub fn read_outages(path: &Path) -> Result<Vec<Outage>, SimError> {
    let file = if path.is_dir() {
        path.join("outages.txt")
    } else {
        path.to_path_buf()
    };
    Ok(super::output::read_outages(&file)?
        .into_iter()
        .map(|(start_unix, duration_s)| Outage {
            start_unix,
            duration_s,
        })
        .collect())
}

/// System label of a solution: its `system` column, else the file stem.
pub fn system_label(rows: &[NavRow], fallback: &str) -> String {
    rows.iter()
        .find_map(|r| r.system.clone())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| fallback.to_string())
}

fn fmt_m(m: Option<f64>) -> String {
    m.filter(|x| x.is_finite())
        .map(|x| format!("{x:.2}"))
        .unwrap_or_else(|| "-".into())
}

/// Plain-text table of the reports: one block per outage, one row per system.
pub fn format_table(reports: &[Report]) -> String {
    let t0_unix = reports.first().map(|r| r.truth_start_unix).unwrap_or(0.0);
    let mut s = String::new();
    let head = format!(
        "{:<20} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}\n",
        "system", "n", "RMSE2D m", "max2D m", "end2D m", "along m", "cross m", "az° rms"
    );
    let row = |s: &mut String, name: &str, m: &Option<Metrics>| {
        s.push_str(&format!(
            "{:<20} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}\n",
            name,
            m.map(|m| m.n).unwrap_or(0),
            fmt_m(m.map(|m| m.rmse_2d_m)),
            fmt_m(m.map(|m| m.max_2d_m)),
            fmt_m(m.map(|m| m.end_2d_m)),
            fmt_m(m.map(|m| m.along_rms_m)),
            fmt_m(m.map(|m| m.cross_rms_m)),
            fmt_m(m.map(|m| m.azimuth_rms_deg)),
        ));
    };
    let n_out = reports.iter().map(|r| r.outages.len()).max().unwrap_or(0);
    for i in 0..n_out {
        let Some(o) = reports
            .iter()
            .find_map(|r| r.outages.get(i))
            .map(|o| o.outage)
        else {
            continue;
        };
        s.push_str(&format!(
            "Outage {} (t0+{:.0} s, {:.0} s)\n",
            i + 1,
            o.start_unix - t0_unix,
            o.duration_s
        ));
        s.push_str(&head);
        for r in reports {
            row(&mut s, &r.system, &r.outages.get(i).and_then(|o| o.metrics));
        }
        s.push('\n');
    }
    if n_out > 0 {
        s.push_str("Mean over outages\n");
        s.push_str(&format!(
            "{:<20} {:>9} {:>9} {:>9}\n",
            "system", "RMSE2D m", "max2D m", "end2D m"
        ));
        for r in reports {
            let ms: Vec<Metrics> = r.outages.iter().filter_map(|o| o.metrics).collect();
            let mean = |f: fn(&Metrics) -> f64| {
                if ms.is_empty() {
                    None
                } else {
                    Some(ms.iter().map(f).sum::<f64>() / ms.len() as f64)
                }
            };
            s.push_str(&format!(
                "{:<20} {:>9} {:>9} {:>9}\n",
                r.system,
                fmt_m(mean(|m| m.rmse_2d_m)),
                fmt_m(mean(|m| m.max_2d_m)),
                fmt_m(mean(|m| m.end_2d_m))
            ));
        }
        s.push('\n');
    }
    s.push_str("Whole run\n");
    s.push_str(&head);
    for r in reports {
        row(&mut s, &r.system, &r.whole);
    }
    s.push_str("\nWhile GNSS available (outside outages)\n");
    s.push_str(&head);
    for r in reports {
        row(&mut s, &r.system, &r.with_gnss);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: f64, lat: f64, lon: f64, ve: f64, vn: f64, az: f64) -> NavRow {
        NavRow {
            t_unix: t,
            lat_deg: lat,
            lon_deg: lon,
            height_m: 0.0,
            vel_e_mps: ve,
            vel_n_mps: vn,
            vel_u_mps: 0.0,
            azimuth_deg: az,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            h_std_m: None,
            mode: None,
            system: None,
        }
    }

    #[test]
    fn constant_offset_gives_equal_rmse_max_end() {
        // Truth driving north at 10 m/s along a meridian at the equator; solution 3 m east.
        let m_per_deg_lat = super::super::geo::r_m(0.0).to_radians();
        let m_per_deg_lon = super::super::geo::r_n(0.0).to_radians();
        let truth: Vec<NavRow> = (0..=100)
            .map(|i| {
                row(
                    i as f64,
                    10.0 * i as f64 / m_per_deg_lat,
                    0.0,
                    0.0,
                    10.0,
                    0.0,
                )
            })
            .collect();
        let sol: Vec<NavRow> = (0..200)
            .map(|i| {
                let t = i as f64 * 0.5;
                row(
                    t,
                    10.0 * t / m_per_deg_lat,
                    3.0 / m_per_deg_lon,
                    0.0,
                    10.0,
                    0.0,
                )
            })
            .collect();
        let o = Outage {
            start_unix: 20.0,
            duration_s: 30.0,
        };
        let r = evaluate("x", &sol, &truth, &[o]).unwrap();
        let m = r.outages[0].metrics.unwrap();
        assert_eq!(m.n, 60);
        for v in [m.rmse_2d_m, m.max_2d_m, m.end_2d_m, m.mean_2d_m] {
            assert!((v - 3.0).abs() < 1e-6, "{v}");
        }
        // Heading north, 3 m east = 3 m to the right, zero along-track.
        assert!((m.cross_rms_m - 3.0).abs() < 1e-6 && m.along_rms_m < 1e-6);
        assert!((m.cross_end_m - 3.0).abs() < 1e-6);
        let w = r.with_gnss.unwrap();
        assert_eq!(w.n + m.n, r.whole.unwrap().n);
    }

    #[test]
    fn truth_without_velocity_or_attitude_columns_is_evaluated_from_its_track() {
        // The RAV4 reference has only t, lat, lon, height, speed: heading east, solution 4 m
        // ahead and 3 m left, as in the test below, but the direction comes from the track.
        let m_per_deg_lat = super::super::geo::r_m(0.0).to_radians();
        let m_per_deg_lon = super::super::geo::r_n(0.0).to_radians();
        let dir = std::env::temp_dir().join(format!("canav-eval-novel-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("truth.csv");
        let mut text = String::from("t_unix,lat_deg,lon_deg,height_m,speed_mps\n");
        for i in 0..=10 {
            text.push_str(&format!(
                "{},0,{},1.0,5.0\n",
                i,
                5.0 * i as f64 / m_per_deg_lon
            ));
        }
        std::fs::write(&path, text).unwrap();
        let truth = super::super::truth::read_nav_csv(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        // Missing velocity and course are derived from the positions (5 m/s east).
        assert!(
            (truth[0].vel_e_mps - 5.0).abs() < 0.01,
            "{}",
            truth[0].vel_e_mps
        );
        assert!(
            (truth[0].azimuth_deg - 90.0).abs() < 0.01,
            "{}",
            truth[0].azimuth_deg
        );
        let sol = vec![row(
            5.0,
            3.0 / m_per_deg_lat,
            (25.0 + 4.0) / m_per_deg_lon,
            5.0,
            0.0,
            92.0,
        )];
        let e = errors(&sol, &truth);
        assert!((e[0].along_m - 4.0).abs() < 1e-3, "{}", e[0].along_m);
        assert!((e[0].cross_m + 3.0).abs() < 1e-3, "{}", e[0].cross_m);
        let m = metrics(&e).unwrap();
        assert!((m.rmse_2d_m - 5.0).abs() < 1e-3);
        // The course derived from the track (90°) scores the solution's 92°.
        assert!(
            (m.azimuth_rms_deg - 2.0).abs() < 0.01,
            "{}",
            m.azimuth_rms_deg
        );
        assert!((m.up_rms_m - 1.0).abs() < 1e-9);
    }

    #[test]
    fn along_cross_split_on_known_geometry() {
        // Truth heading east (az 90°); solution 4 m east and 3 m north of it:
        // 4 m ahead, 3 m to the left (cross = −3).
        let m_per_deg_lat = super::super::geo::r_m(0.0).to_radians();
        let m_per_deg_lon = super::super::geo::r_n(0.0).to_radians();
        let truth = vec![
            row(0.0, 0.0, 0.0, 5.0, 0.0, 90.0),
            row(10.0, 0.0, 50.0 / m_per_deg_lon, 5.0, 0.0, 90.0),
        ];
        let sol = vec![row(
            5.0,
            3.0 / m_per_deg_lat,
            (25.0 + 4.0) / m_per_deg_lon,
            5.0,
            0.0,
            92.0,
        )];
        let e = errors(&sol, &truth);
        assert_eq!(e.len(), 1);
        assert!((e[0].along_m - 4.0).abs() < 1e-6, "{}", e[0].along_m);
        assert!((e[0].cross_m + 3.0).abs() < 1e-6, "{}", e[0].cross_m);
        assert!((e[0].e2d_m - 5.0).abs() < 1e-6);
        assert!((e[0].azimuth_err_deg - 2.0).abs() < 1e-9);
    }

    #[test]
    fn linearly_growing_error_rmse() {
        // Error e(t) = t m over t = 0..=N samples: RMSE = sqrt(Σt²/(N+1)), max = N, end = N.
        let m_per_deg_lat = super::super::geo::r_m(0.0).to_radians();
        let truth = vec![
            row(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            row(100.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        ];
        let sol: Vec<NavRow> = (0..=10)
            .map(|i| row(i as f64, i as f64 / m_per_deg_lat, 0.0, 0.0, 0.0, 0.0))
            .collect();
        let r = evaluate(
            "x",
            &sol,
            &truth,
            &[Outage {
                start_unix: 0.0,
                duration_s: 10.5,
            }],
        )
        .unwrap();
        let m = r.outages[0].metrics.unwrap();
        let expect = ((0..=10).map(|i| (i * i) as f64).sum::<f64>() / 11.0).sqrt();
        assert!((m.rmse_2d_m - expect).abs() < 1e-6);
        assert!((m.max_2d_m - 10.0).abs() < 1e-6 && (m.end_2d_m - 10.0).abs() < 1e-6);
        // Stationary truth with azimuth 0: the north error is all along-track.
        assert!((m.along_end_m - 10.0).abs() < 1e-6);
    }

    #[test]
    fn solution_outside_truth_is_an_error() {
        let truth = vec![
            row(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            row(1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        ];
        let sol = vec![row(5.0, 0.0, 0.0, 0.0, 0.0, 0.0)];
        assert!(evaluate("x", &sol, &truth, &[]).is_err());
    }
}
