//! PNG plots of an evaluation (plotters, bitmap backend).
//!
//! `error.png`: the 2D error of every system against time, over the span where solutions
//! exist, outages shaded and numbered, and below it one zoomed panel per outage. `track.png`:
//! the whole route, and beside it one panel per outage zoomed on where the car was when GNSS
//! came back, at a scale where metre errors show. Systems differ in colour *and* line style,
//! and the first is drawn widest so a later one running on top of it never hides it; truth is
//! drawn last, on top. Text needs a TrueType font: DejaVu Sans is looked up at run time
//! (Debian `fonts-dejavu-core`, or `$CANAV_FONT`); without one the plots are drawn without
//! text instead of failing.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::eval::{ErrorSample, Outage, Report};
use super::geo::en_offset_m;
use super::truth::{interpolate, NavRow};
use super::SimError;

/// How one system is drawn: colour, stroke width and dash pattern (dash, gap in pixels).
#[derive(Clone, Copy)]
struct Look {
    color: RGBColor,
    width: u32,
    dash: Option<(u32, u32)>,
}

/// Blue solid (widest, drawn first), red dashed, then green dotted, purple, orange, cyan.
const LOOKS: [Look; 6] = [
    Look {
        color: RGBColor(31, 119, 180),
        width: 4,
        dash: None,
    },
    Look {
        color: RGBColor(214, 39, 40),
        width: 2,
        dash: Some((10, 6)),
    },
    Look {
        color: RGBColor(44, 160, 44),
        width: 2,
        dash: Some((3, 4)),
    },
    Look {
        color: RGBColor(148, 103, 189),
        width: 2,
        dash: Some((14, 4)),
    },
    Look {
        color: RGBColor(255, 127, 14),
        width: 2,
        dash: Some((6, 3)),
    },
    Look {
        color: RGBColor(23, 190, 207),
        width: 1,
        dash: None,
    },
];

const OUTAGE_FILL: RGBColor = RGBColor(225, 225, 225);
const OUTAGE_TRACK: RGBColor = RGBColor(255, 190, 90);
/// At most this many outages get a zoom panel (the rest are still shaded and numbered).
const MAX_ZOOMS: usize = 12;

fn look(i: usize) -> Look {
    LOOKS[i % LOOKS.len()]
}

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

type Chart<'a> = ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws one polyline in a system's look, labelled in the legend when `label` is given.
fn draw_line(
    chart: &mut Chart<'_>,
    pts: Vec<(f64, f64)>,
    lk: Look,
    label: Option<String>,
) -> Result<(), SimError> {
    let style = lk.color.stroke_width(lk.width);
    let anno = match lk.dash {
        None => chart.draw_series(LineSeries::new(pts, style)),
        Some((d, g)) => chart.draw_series(DashedLineSeries::new(pts, d, g, style)),
    }
    .map_err(perr)?;
    if let Some(l) = label {
        anno.label(l).legend(move |(x, y)| -> DynElement<'static, BitMapBackend, (i32, i32)> {
            let style = lk.color.stroke_width(lk.width.max(2));
            match lk.dash {
                None => PathElement::new(vec![(x, y), (x + 30, y)], style).into_dyn(),
                Some((d, g)) => {
                    DashedPathElement::new(vec![(x, y), (x + 30, y)], d, g, style).into_dyn()
                }
            }
        });
    }
    Ok(())
}

/// Splits `pts` where consecutive samples are more than `gap` apart in x, so a line never
/// bridges a stretch without data.
fn runs(pts: Vec<(f64, f64)>, gap: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    for p in pts {
        match out.last_mut() {
            Some(run) if run.last().is_some_and(|q| p.0 - q.0 <= gap) => run.push(p),
            _ => out.push(vec![p]),
        }
    }
    out
}

/// Draws a system's error samples as lines (split at data gaps), labelled once.
fn draw_error_runs(
    chart: &mut Chart<'_>,
    pts: Vec<(f64, f64)>,
    lk: Look,
    label: Option<String>,
) -> Result<(), SimError> {
    let mut label = label;
    for run in runs(pts, 2.0) {
        draw_line(chart, run, lk, label.take())?;
    }
    Ok(())
}

fn legend(chart: &mut Chart<'_>, pos: SeriesLabelPosition, size: u32) -> Result<(), SimError> {
    chart
        .configure_series_labels()
        .position(pos)
        .label_font(("sans-serif", size))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(perr)
}

/// Initialized error samples of a report, as (seconds since `tz`, 2D error).
fn error_points(samples: &[ErrorSample], tz: f64, keep: impl Fn(f64) -> bool) -> Vec<(f64, f64)> {
    samples
        .iter()
        .filter(|e| e.initialized && keep(e.t_unix))
        .map(|e| (e.t_unix - tz, e.e2d_m))
        .collect()
}

/// Rows and columns of the zoom panels for `n` outages.
fn zoom_grid(n: usize, max_cols: usize) -> (usize, usize) {
    if n == 0 {
        return (0, 0);
    }
    let cols = n.min(max_cols);
    (n.div_ceil(cols), cols)
}

/// The zoomed outages: the first [`MAX_ZOOMS`].
fn zoomed(outages: &[Outage]) -> &[Outage] {
    &outages[..outages.len().min(MAX_ZOOMS)]
}

/// Writes `track.png` and `error.png` into `dir`.
pub fn plot_all(
    dir: &Path,
    truth: &[NavRow],
    solutions: &[(String, Vec<NavRow>)],
    reports: &[Report],
    outages: &[Outage],
) -> Result<Vec<PathBuf>, SimError> {
    std::fs::create_dir_all(dir).map_err(|e| SimError::Io(dir.display().to_string(), e))?;
    if truth.is_empty() {
        return Err(SimError::Plot("empty truth".into()));
    }
    let track = dir.join("track.png");
    plot_track(&track, truth, solutions, reports, outages)?;
    let errp = dir.join("error.png");
    plot_error(&errp, truth, reports, outages)?;
    Ok(vec![track, errp])
}

/// Square, equal-scale bounds around `pts` with a 5 % margin (at least `min_half` m half-size).
fn square_bounds(pts: impl Iterator<Item = (f64, f64)>, min_half: f64) -> (f64, f64, f64, f64) {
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
        return (-min_half, min_half, -min_half, min_half);
    }
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let half = (0.55 * (x1 - x0).max(y1 - y0)).max(min_half);
    (cx - half, cx + half, cy - half, cy + half)
}

fn plot_track(
    path: &Path,
    truth: &[NavRow],
    solutions: &[(String, Vec<NavRow>)],
    reports: &[Report],
    outages: &[Outage],
) -> Result<(), SimError> {
    let text = font_available();
    let t0 = &truth[0];
    let en = |lat: f64, lon: f64| en_offset_m(t0.lat_deg, t0.lon_deg, t0.height_m, lat, lon);
    let truth_en: Vec<(f64, f64)> = truth.iter().map(|r| en(r.lat_deg, r.lon_deg)).collect();
    let sols_en: Vec<Vec<(f64, f64)>> = solutions
        .iter()
        .map(|(_, rows)| rows.iter().map(|r| en(r.lat_deg, r.lon_deg)).collect())
        .collect();

    const MAP: u32 = 1000;
    let zooms = zoomed(outages);
    let (rows, cols) = zoom_grid(zooms.len(), 4);
    let cell = if rows == 0 { 0 } else { MAP / rows as u32 };
    let width = MAP + cell * cols as u32;
    let root = BitMapBackend::new(path, (width, MAP)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let (map_area, zoom_area) = root.split_horizontally(MAP);

    // Overview: outage stretches under everything, solutions, truth on top.
    {
        let (x0, x1, y0, y1) = square_bounds(truth_en.iter().copied(), 10.0);
        let mut b = ChartBuilder::on(&map_area);
        b.margin(15);
        if text {
            b.caption(
                "Track: truth (black, on top), GNSS outages (orange, numbered)",
                ("sans-serif", 22),
            )
            .x_label_area_size(40)
            .y_label_area_size(70);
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
        for (k, o) in outages.iter().enumerate() {
            let seg: Vec<(f64, f64)> = truth
                .iter()
                .zip(&truth_en)
                .filter(|(r, _)| o.contains(r.t_unix))
                .map(|(_, p)| *p)
                .collect();
            let anno = chart
                .draw_series(LineSeries::new(seg, OUTAGE_TRACK.stroke_width(10)))
                .map_err(perr)?;
            if k == 0 && text {
                anno.label("GNSS outage").legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 30, y)], OUTAGE_TRACK.stroke_width(8))
                });
            }
        }
        for (i, ((name, _), pts)) in solutions.iter().zip(&sols_en).enumerate() {
            draw_line(&mut chart, pts.clone(), look(i), text.then(|| name.clone()))?;
        }
        let anno = chart
            .draw_series(LineSeries::new(truth_en.iter().copied(), BLACK.stroke_width(1)))
            .map_err(perr)?;
        if text {
            anno.label("truth")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 30, y)], BLACK.stroke_width(2)));
            // Outage numbers where each outage ends (where its zoom panel is centred).
            for (k, o) in outages.iter().enumerate() {
                if let Some(r) = interpolate(truth, o.start_unix + o.duration_s) {
                    let p = en(r.lat_deg, r.lon_deg);
                    chart
                        .draw_series(std::iter::once(
                            EmptyElement::at(p)
                                + Circle::new((0, 0), 11, WHITE.filled())
                                + Circle::new((0, 0), 11, BLACK.stroke_width(1))
                                + Text::new(
                                    format!("{}", k + 1),
                                    (-5, -8),
                                    ("sans-serif", 16).into_font(),
                                ),
                        ))
                        .map_err(perr)?;
                }
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight, 16)?;
        }
    }

    // One zoom per outage, centred on the truth position at the outage end, where the
    // accumulated error is largest; its size follows the errors so they fill the panel.
    let cells = if zooms.is_empty() {
        Vec::new()
    } else {
        zoom_area.split_evenly((rows, cols))
    };
    for (k, (o, area)) in zooms.iter().zip(&cells).enumerate() {
        let t_end = o.start_unix + o.duration_s;
        let Some(c) = interpolate(truth, t_end) else {
            continue;
        };
        let centre = en(c.lat_deg, c.lon_deg);
        // Each system's last solution inside the outage, and its error there.
        let ends: Vec<Option<(f64, f64, f64)>> = solutions
            .iter()
            .zip(reports)
            .map(|((_, rows), rep)| {
                let s = rows.iter().rev().find(|r| o.contains(r.t_unix))?;
                let e = rep
                    .samples
                    .iter()
                    .rev()
                    .find(|e| o.contains(e.t_unix))
                    .map(|e| e.e2d_m)?;
                let p = en(s.lat_deg, s.lon_deg);
                Some((p.0, p.1, e))
            })
            .collect();
        let worst = ends.iter().flatten().map(|e| e.2).fold(0.0f64, f64::max);
        let half = (2.0 * worst).max(5.0);
        let (x0, x1, y0, y1) = (
            centre.0 - half,
            centre.0 + half,
            centre.1 - half,
            centre.1 + half,
        );
        let inside = |p: &(f64, f64)| {
            p.0 > x0 - half && p.0 < x1 + half && p.1 > y0 - half && p.1 < y1 + half
        };
        let mut b = ChartBuilder::on(area);
        b.margin(10);
        if text {
            b.caption(
                format!(
                    "Outage {}: where GNSS returns (t0+{:.0} s)",
                    k + 1,
                    t_end - t0.t_unix
                ),
                ("sans-serif", 15),
            )
            .x_label_area_size(30)
            .y_label_area_size(45);
        }
        let mut chart = b
            .build_cartesian_2d(-half..half, -half..half)
            .map_err(perr)?;
        let rel = |p: (f64, f64)| (p.0 - centre.0, p.1 - centre.1);
        if text {
            chart
                .configure_mesh()
                .x_desc("east (m)")
                .y_desc("north (m)")
                .x_labels(5)
                .y_labels(5)
                .label_style(("sans-serif", 11))
                .draw()
                .map_err(perr)?;
        }
        // Truth before/after the outage end is drawn only close to the panel, so lines leave
        // the panel cleanly; the outage part of the truth is orange underneath.
        let seg: Vec<(f64, f64)> = truth
            .iter()
            .zip(&truth_en)
            .filter(|(r, p)| o.contains(r.t_unix) && inside(p))
            .map(|(_, p)| rel(*p))
            .collect();
        chart
            .draw_series(LineSeries::new(seg, OUTAGE_TRACK.stroke_width(10)))
            .map_err(perr)?;
        for (i, ((name, rows), pts)) in solutions.iter().zip(&sols_en).enumerate() {
            let near: Vec<(f64, f64)> = rows
                .iter()
                .zip(pts)
                .filter(|(r, p)| {
                    (r.t_unix - t_end).abs() < o.duration_s.max(10.0) && inside(p)
                })
                .map(|(_, p)| rel(*p))
                .collect();
            let label = text.then(|| match ends[i] {
                Some((_, _, e)) => format!("{name}: {e:.1} m"),
                None => format!("{name}: no solution"),
            });
            draw_line(&mut chart, near, look(i), label)?;
        }
        let near_truth: Vec<(f64, f64)> = truth_en
            .iter()
            .filter(|p| inside(p))
            .map(|p| rel(*p))
            .collect();
        chart
            .draw_series(LineSeries::new(near_truth, BLACK.stroke_width(2)))
            .map_err(perr)?;
        // Error at the outage end: truth (black cross) to each system's position (its dot).
        for (i, e) in ends.iter().enumerate() {
            let Some((x, y, _)) = *e else { continue };
            let lk = look(i);
            let p = rel((x, y));
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(0.0, 0.0), p],
                    lk.color.stroke_width(1),
                )))
                .map_err(perr)?;
            chart
                .draw_series(std::iter::once(Circle::new(p, 6, lk.color.filled())))
                .map_err(perr)?;
        }
        chart
            .draw_series(std::iter::once(Cross::new(
                (0.0, 0.0),
                8,
                BLACK.stroke_width(3),
            )))
            .map_err(perr)?;
        if text {
            legend(&mut chart, SeriesLabelPosition::LowerRight, 12)?;
        }
    }
    root.present().map_err(perr)
}

fn plot_error(
    path: &Path,
    truth: &[NavRow],
    reports: &[Report],
    outages: &[Outage],
) -> Result<(), SimError> {
    let text = font_available();
    let tz = truth[0].t_unix;
    let zooms = zoomed(outages);
    let (rows, cols) = zoom_grid(zooms.len(), 4);
    const W: u32 = 1400;
    const TOP: u32 = 520;
    const ROW: u32 = 320;
    let root = BitMapBackend::new(path, (W, TOP + ROW * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let (top, bottom) = root.split_vertically(TOP);

    // The x axis spans the solutions, not the truth: the navigator initializes some seconds
    // into the drive, and nothing is plotted before it.
    let (mut ta, mut tb) = (f64::INFINITY, f64::NEG_INFINITY);
    for e in reports.iter().flat_map(|r| &r.samples).filter(|e| e.initialized) {
        ta = ta.min(e.t_unix - tz);
        tb = tb.max(e.t_unix - tz);
    }
    if !ta.is_finite() {
        ta = 0.0;
        tb = truth.last().map(|r| r.t_unix - tz).unwrap_or(1.0);
    }
    let pad = 0.01 * (tb - ta).max(1.0);
    let (ta, tb) = (ta - pad, tb + pad);
    let ymax = reports
        .iter()
        .flat_map(|r| r.samples.iter().filter(|e| e.initialized).map(|e| e.e2d_m))
        .fold(0.5f64, f64::max)
        * 1.08;
    {
        let mut b = ChartBuilder::on(&top);
        b.margin(15);
        if text {
            b.caption(
                "2D position error against truth (grey: GNSS outages, numbered)",
                ("sans-serif", 22),
            )
            .x_label_area_size(40)
            .y_label_area_size(60);
        }
        let mut chart = b.build_cartesian_2d(ta..tb, 0.0..ymax).map_err(perr)?;
        if text {
            chart
                .configure_mesh()
                .x_desc("time since the start of the drive, t0 (s)")
                .y_desc("2D error (m)")
                .draw()
                .map_err(perr)?;
        }
        shade_outages(&mut chart, outages, tz, ymax, text)?;
        for (i, r) in reports.iter().enumerate() {
            let pts = error_points(&r.samples, tz, |_| true);
            draw_error_runs(&mut chart, pts, look(i), text.then(|| r.system.clone()))?;
        }
        if text {
            legend(&mut chart, SeriesLabelPosition::UpperLeft, 16)?;
        }
    }
    let cells = if zooms.is_empty() {
        Vec::new()
    } else {
        bottom.split_evenly((rows, cols))
    };
    for (k, (o, area)) in zooms.iter().zip(&cells).enumerate() {
        // The outage and a little either side: how the error grows, and how GNSS pulls it back.
        let margin = (0.15 * o.duration_s).clamp(3.0, 30.0);
        let (a, b_) = (o.start_unix - margin, o.start_unix + o.duration_s + margin);
        let keep = |t: f64| t >= a && t <= b_;
        let ymax = reports
            .iter()
            .flat_map(|r| error_points(&r.samples, tz, keep))
            .map(|p| p.1)
            .fold(0.5f64, f64::max)
            * 1.1;
        let mut b = ChartBuilder::on(area);
        b.margin(10);
        if text {
            b.caption(
                format!(
                    "Outage {} (t0+{:.0} s, {:.0} s)",
                    k + 1,
                    o.start_unix - tz,
                    o.duration_s
                ),
                ("sans-serif", 15),
            )
            .x_label_area_size(30)
            .y_label_area_size(45);
        }
        let mut chart = b
            .build_cartesian_2d((a - tz)..(b_ - tz), 0.0..ymax)
            .map_err(perr)?;
        if text {
            chart
                .configure_mesh()
                .x_desc("t - t0 (s)")
                .y_desc("2D error (m)")
                .x_labels(6)
                .y_labels(5)
                .label_style(("sans-serif", 11))
                .draw()
                .map_err(perr)?;
        }
        shade_outages(&mut chart, std::slice::from_ref(o), tz, ymax, false)?;
        for (i, r) in reports.iter().enumerate() {
            let end = r
                .samples
                .iter()
                .rev()
                .find(|e| e.initialized && o.contains(e.t_unix))
                .map(|e| e.e2d_m);
            let label = text.then(|| match end {
                Some(e) => format!("{}: {e:.1} m at end", r.system),
                None => format!("{}: no solution", r.system),
            });
            draw_error_runs(&mut chart, error_points(&r.samples, tz, keep), look(i), label)?;
        }
        if text {
            legend(&mut chart, SeriesLabelPosition::UpperLeft, 12)?;
        }
    }
    root.present().map_err(perr)
}

/// Grey bands for the outages, numbered at the top when `numbers`.
fn shade_outages(
    chart: &mut Chart<'_>,
    outages: &[Outage],
    tz: f64,
    ymax: f64,
    numbers: bool,
) -> Result<(), SimError> {
    chart
        .draw_series(outages.iter().map(|o| {
            Rectangle::new(
                [
                    (o.start_unix - tz, 0.0),
                    (o.start_unix - tz + o.duration_s, ymax),
                ],
                OUTAGE_FILL.filled(),
            )
        }))
        .map_err(perr)?;
    if numbers {
        chart
            .draw_series(outages.iter().enumerate().map(|(k, o)| {
                Text::new(
                    format!("{}", k + 1),
                    (o.start_unix - tz + 0.5 * o.duration_s, ymax),
                    ("sans-serif", 16).into_font().pos(Pos::new(HPos::Center, VPos::Top)),
                )
            }))
            .map_err(perr)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_split_at_gaps_only() {
        let pts = vec![(0.0, 1.0), (0.1, 1.0), (0.2, 1.0), (5.0, 1.0), (5.1, 1.0)];
        let r = runs(pts, 2.0);
        assert_eq!(r.len(), 2);
        assert_eq!((r[0].len(), r[1].len()), (3, 2));
        assert!(runs(Vec::new(), 2.0).is_empty());
    }

    #[test]
    fn zoom_grid_holds_every_outage() {
        for n in 1..=MAX_ZOOMS {
            let (rows, cols) = zoom_grid(n, 4);
            assert!(rows * cols >= n && (rows - 1) * cols < n, "{n}: {rows}x{cols}");
        }
        assert_eq!(zoom_grid(0, 4), (0, 0));
        assert_eq!(zoom_grid(1, 4), (1, 1));
        assert_eq!(zoom_grid(6, 4), (2, 4));
    }

    #[test]
    fn square_bounds_keep_equal_scale() {
        let (x0, x1, y0, y1) = square_bounds([(0.0, 0.0), (100.0, 10.0)].into_iter(), 1.0);
        assert!(((x1 - x0) - (y1 - y0)).abs() < 1e-9);
        assert!(x0 < 0.0 && x1 > 100.0 && y0 < 0.0 && y1 > 10.0);
    }
}
