//! PNG plots of an evaluation (plotters, bitmap backend): the track of each solution over the
//! truth with the outages highlighted, and the 2D error against time with the outages shaded.
//! Text needs a TrueType font: DejaVu Sans is looked up at run time (Debian `fonts-dejavu-core`,
//! or `$CANAV_FONT`); without one the plots are drawn without text instead of failing.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

use super::eval::{Outage, Report};
use super::geo::en_offset_m;
use super::truth::NavRow;
use super::SimError;

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// Registers a font for plot text once; true when text can be drawn.
pub fn font_available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let mut candidates: Vec<std::path::PathBuf> = Vec::new();
        if let Ok(p) = std::env::var("CANAV_FONT") {
            candidates.push(p.into());
        }
        for p in [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
        ] {
            candidates.push(p.into());
        }
        for p in candidates {
            if let Ok(bytes) = std::fs::read(&p) {
                // Leaked once per process: plotters keeps fonts for the program's lifetime.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

fn perr<E: std::fmt::Display>(e: E) -> SimError {
    SimError::Plot(e.to_string())
}

fn bounds(pts: impl Iterator<Item = (f64, f64)>) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        return (-1.0, 1.0, -1.0, 1.0);
    }
    // Equal scale on both axes, 5 % margin.
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let half = 0.55 * (x1 - x0).max(y1 - y0).max(10.0);
    (cx - half, cx + half, cy - half, cy + half)
}

/// Writes `track.png` and `error.png` into `dir`.
pub fn plot_all(
    dir: &Path,
    truth: &[NavRow],
    solutions: &[(String, Vec<NavRow>)],
    reports: &[Report],
    outages: &[Outage],
) -> Result<Vec<std::path::PathBuf>, SimError> {
    std::fs::create_dir_all(dir).map_err(|e| SimError::Io(dir.display().to_string(), e))?;
    let text = font_available();
    let Some(t0) = truth.first() else {
        return Err(SimError::Plot("empty truth".into()));
    };
    let en = |r: &NavRow| en_offset_m(t0.lat_deg, t0.lon_deg, t0.height_m, r.lat_deg, r.lon_deg);
    let truth_en: Vec<(f64, f64)> = truth.iter().map(en).collect();

    // Track plot.
    let track = dir.join("track.png");
    {
        let root = BitMapBackend::new(&track, (1000, 1000)).into_drawing_area();
        root.fill(&WHITE).map_err(perr)?;
        let (x0, x1, y0, y1) = bounds(truth_en.iter().copied());
        let mut b = ChartBuilder::on(&root);
        b.margin(20);
        if text {
            b.caption(
                "Track: truth (black), outages (orange), solutions",
                ("sans-serif", 22),
            )
            .x_label_area_size(40)
            .y_label_area_size(60);
        }
        let mut chart = b.build_cartesian_2d(x0..x1, y0..y1).map_err(perr)?;
        if text {
            chart
                .configure_mesh()
                .x_desc("east (m)")
                .y_desc("north (m)")
                .draw()
                .map_err(perr)?;
        }
        chart
            .draw_series(LineSeries::new(
                truth_en.iter().copied(),
                BLACK.stroke_width(2),
            ))
            .map_err(perr)?;
        for o in outages {
            let seg: Vec<(f64, f64)> = truth
                .iter()
                .zip(&truth_en)
                .filter(|(r, _)| o.contains(r.t_unix))
                .map(|(_, p)| *p)
                .collect();
            chart
                .draw_series(LineSeries::new(seg, RGBColor(255, 165, 0).stroke_width(7)))
                .map_err(perr)?;
        }
        for (i, (name, rows)) in solutions.iter().enumerate() {
            let c = COLORS[i % COLORS.len()];
            let pts: Vec<(f64, f64)> = rows.iter().map(en).collect();
            let s = chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                .map_err(perr)?;
            if text {
                s.label(name.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                });
            }
        }
        if text {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(perr)?;
        }
        root.present().map_err(perr)?;
    }

    // Error plot.
    let errp = dir.join("error.png");
    {
        let root = BitMapBackend::new(&errp, (1200, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(perr)?;
        let tz = t0.t_unix;
        let t_end = truth.last().map(|r| r.t_unix - tz).unwrap_or(1.0).max(1.0);
        let ymax = reports
            .iter()
            .flat_map(|r| r.samples.iter().filter(|e| e.initialized).map(|e| e.e2d_m))
            .fold(1.0f64, f64::max)
            * 1.05;
        let mut b = ChartBuilder::on(&root);
        b.margin(20);
        if text {
            b.caption("2D position error (outages shaded)", ("sans-serif", 22))
                .x_label_area_size(40)
                .y_label_area_size(60);
        }
        let mut chart = b.build_cartesian_2d(0.0..t_end, 0.0..ymax).map_err(perr)?;
        if text {
            chart
                .configure_mesh()
                .x_desc("time since start (s)")
                .y_desc("2D error (m)")
                .draw()
                .map_err(perr)?;
        }
        chart
            .draw_series(outages.iter().map(|o| {
                Rectangle::new(
                    [
                        (o.start_unix - tz, 0.0),
                        (o.start_unix - tz + o.duration_s, ymax),
                    ],
                    RGBColor(220, 220, 220).filled(),
                )
            }))
            .map_err(perr)?;
        for (i, r) in reports.iter().enumerate() {
            let c = COLORS[i % COLORS.len()];
            let pts: Vec<(f64, f64)> = r
                .samples
                .iter()
                .filter(|e| e.initialized)
                .map(|e| (e.t_unix - tz, e.e2d_m))
                .collect();
            let s = chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                .map_err(perr)?;
            if text {
                s.label(r.system.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                });
            }
        }
        if text {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(perr)?;
        }
        root.present().map_err(perr)?;
    }
    Ok(vec![track, errp])
}
