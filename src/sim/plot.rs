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
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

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
///
/// Drawn as separate two-point segments (dashes cut in pixel space, so the pattern follows the
/// line at any data density): plotters joins a wide polyline with miter joins, which shoot
/// spikes across the plot where the line doubles back (an error that drops when GNSS returns).
/// Solid lines get round joins from a dot at each vertex.
fn draw_line(
    chart: &mut Chart<'_>,
    pts: Vec<(f64, f64)>,
    lk: Look,
    label: Option<String>,
) -> Result<(), SimError> {
    let style = lk.color.stroke_width(lk.width);
    let lerp =
        |a: (f64, f64), b: (f64, f64), f: f64| (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1));
    let mut segs: Vec<[(f64, f64); 2]> = Vec::with_capacity(pts.len());
    match lk.dash {
        None => segs.extend(pts.windows(2).map(|w| [w[0], w[1]])),
        Some((dash, gap)) => {
            let (dash, gap) = (f64::from(dash), f64::from(gap));
            let (mut on, mut left) = (true, dash);
            for w in pts.windows(2) {
                let (pa, pb) = (chart.backend_coord(&w[0]), chart.backend_coord(&w[1]));
                let len = f64::from(pb.0 - pa.0).hypot(f64::from(pb.1 - pa.1));
                let mut at = 0.0;
                while at < len {
                    let step = left.min(len - at);
                    if on {
                        segs.push([
                            lerp(w[0], w[1], at / len),
                            lerp(w[0], w[1], (at + step) / len),
                        ]);
                    }
                    at += step;
                    left -= step;
                    if left <= 1e-9 {
                        on = !on;
                        left = if on { dash } else { gap };
                    }
                }
            }
        }
    }
    let anno = chart
        .draw_series(
            segs.into_iter()
                .map(|s| PathElement::new(s.to_vec(), style)),
        )
        .map_err(perr)?;
    if let Some(l) = label {
        anno.label(l).legend(
            move |(x, y)| -> DynElement<'static, BitMapBackend, (i32, i32)> {
                let style = lk.color.stroke_width(lk.width.max(2));
                match lk.dash {
                    None => PathElement::new(vec![(x, y), (x + 30, y)], style).into_dyn(),
                    Some((d, g)) => {
                        DashedPathElement::new(vec![(x, y), (x + 30, y)], d, g, style).into_dyn()
                    }
                }
            },
        );
    }
    if lk.dash.is_none() && lk.width >= 3 {
        let r = lk.width / 2;
        chart
            .draw_series(pts.iter().map(|p| Circle::new(*p, r, lk.color.filled())))
            .map_err(perr)?;
    }
    Ok(())
}

/// The corner of `bounds` holding the fewest of `pts` (in a box half as wide and 30 % as high), where
/// the legend hides the least; only the upper two when `upper`.
fn quiet_corner(
    pts: impl Iterator<Item = (f64, f64)>,
    (x0, x1, y0, y1): (f64, f64, f64, f64),
    upper: bool,
) -> SeriesLabelPosition {
    let (wx, wy) = (0.5 * (x1 - x0), 0.3 * (y1 - y0));
    let mut n = [0usize; 4]; // UL, UR, LL, LR
    for (x, y) in pts.filter(|&(x, y)| x >= x0 && x <= x1 && y >= y0 && y <= y1) {
        let (left, right) = (x <= x0 + wx, x >= x1 - wx);
        let (top, bottom) = (y >= y1 - wy, y <= y0 + wy);
        for (k, hit) in [top && left, top && right, bottom && left, bottom && right]
            .into_iter()
            .enumerate()
        {
            n[k] += usize::from(hit);
        }
    }
    let cands: &[usize] = if upper { &[0, 1] } else { &[0, 1, 2, 3] };
    let best = cands.iter().copied().min_by_key(|&k| n[k]).unwrap_or(0);
    [
        SeriesLabelPosition::UpperLeft,
        SeriesLabelPosition::UpperRight,
        SeriesLabelPosition::LowerLeft,
        SeriesLabelPosition::LowerRight,
    ][best]
        .clone()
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

/// The parts of a polyline inside the box `(x0, x1, y0, y1)`, cut exactly at its edges
/// (Liang-Barsky per segment): plotters does not clip lines to the plotting area, and a
/// zoomed panel must not draw over its neighbours.
fn clip(pts: &[(f64, f64)], (x0, x1, y0, y1): (f64, f64, f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut open = false;
    for w in pts.windows(2) {
        let ((ax, ay), (bx, by)) = (w[0], w[1]);
        let (dx, dy) = (bx - ax, by - ay);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let mut visible = true;
        for (p, q) in [(-dx, ax - x0), (dx, x1 - ax), (-dy, ay - y0), (dy, y1 - ay)] {
            if p == 0.0 {
                if q < 0.0 {
                    visible = false;
                    break;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
        if !visible || t0 > t1 {
            open = false;
            continue;
        }
        // Unclipped ends are kept exactly (a + 1·(b − a) need not round to b).
        let a = if t0 == 0.0 {
            w[0]
        } else {
            (ax + t0 * dx, ay + t0 * dy)
        };
        let b = if t1 == 1.0 {
            w[1]
        } else {
            (ax + t1 * dx, ay + t1 * dy)
        };
        match out.last_mut() {
            Some(run) if open && t0 == 0.0 => run.push(b),
            _ => out.push(vec![a, b]),
        }
        // The next segment continues this run only if this one reached its own end.
        open = t1 == 1.0;
    }
    out
}

/// Draws a polyline clipped to `bounds`, labelled (once) when `label` is given.
fn draw_clipped(
    chart: &mut Chart<'_>,
    pts: &[(f64, f64)],
    bounds: (f64, f64, f64, f64),
    lk: Look,
    label: Option<String>,
) -> Result<(), SimError> {
    let mut label = label;
    for run in clip(pts, bounds) {
        draw_line(chart, run, lk, label.take())?;
    }
    if let Some(l) = label {
        // Nothing inside the panel: still list the system in the legend.
        draw_line(chart, Vec::new(), lk, Some(l))?;
    }
    Ok(())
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
        .legend_area_size(40)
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
    let truth_look = Look {
        color: BLACK,
        width: 1,
        dash: None,
    };
    let outage_look = Look {
        color: OUTAGE_TRACK,
        width: 10,
        dash: None,
    };
    let outage_truth = |o: &Outage| -> Vec<(f64, f64)> {
        truth
            .iter()
            .zip(&truth_en)
            .filter(|(r, _)| o.contains(r.t_unix))
            .map(|(_, p)| *p)
            .collect()
    };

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
        let bounds = square_bounds(truth_en.iter().copied(), 10.0);
        let (x0, x1, y0, y1) = bounds;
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
            let label = (k == 0 && text).then(|| "GNSS outage".to_string());
            draw_clipped(&mut chart, &outage_truth(o), bounds, outage_look, label)?;
        }
        for (i, ((name, _), pts)) in solutions.iter().zip(&sols_en).enumerate() {
            draw_clipped(&mut chart, pts, bounds, look(i), text.then(|| name.clone()))?;
        }
        draw_clipped(
            &mut chart,
            &truth_en,
            bounds,
            truth_look,
            text.then(|| "truth".to_string()),
        )?;
        if text {
            // Outage numbers where each outage ends (where its zoom panel is centred).
            for (k, o) in outages.iter().enumerate() {
                if let Some(r) = interpolate(truth, o.start_unix + o.duration_s) {
                    let p = en(r.lat_deg, r.lon_deg);
                    chart
                        .draw_series(std::iter::once(
                            EmptyElement::at(p)
                                + Circle::new((0, 0), 12, WHITE.filled())
                                + Circle::new((0, 0), 12, BLACK.stroke_width(2))
                                + Text::new(
                                    format!("{}", k + 1),
                                    (0, 0),
                                    TextStyle::from(("sans-serif", 16).into_font())
                                        .pos(Pos::new(HPos::Center, VPos::Center)),
                                ),
                        ))
                        .map_err(perr)?;
                }
            }
            let ink = truth_en.iter().chain(sols_en.iter().flatten()).copied();
            legend(&mut chart, quiet_corner(ink, bounds, false), 16)?;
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
        let rel = |p: &(f64, f64)| (p.0 - centre.0, p.1 - centre.1);
        // Each system's last solution inside the outage, and its error there.
        let ends: Vec<Option<((f64, f64), f64)>> = solutions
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
                Some((rel(&en(s.lat_deg, s.lon_deg)), e))
            })
            .collect();
        let worst = ends.iter().flatten().map(|e| e.1).fold(0.0f64, f64::max);
        let half = (1.6 * worst).max(5.0);
        let bounds = (-half, half, -half, half);
        let mut b = ChartBuilder::on(area);
        b.margin(10);
        if text {
            b.caption(
                format!(
                    "Outage {}: where GNSS returns (t0+{:.0} s)",
                    k + 1,
                    t_end - t0.t_unix
                ),
                ("sans-serif", 16),
            )
            .x_label_area_size(35)
            .y_label_area_size(50);
        }
        let mut chart = b
            .build_cartesian_2d(-half..half, -half..half)
            .map_err(perr)?;
        if text {
            chart
                .configure_mesh()
                .x_desc("east of the truth at the outage end (m)")
                .y_desc("north (m)")
                .x_labels(7)
                .y_labels(7)
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(perr)?;
        }
        let near = |t: f64| (t - t_end).abs() <= o.duration_s.max(10.0);
        let seg: Vec<(f64, f64)> = outage_truth(o).iter().map(rel).collect();
        draw_clipped(&mut chart, &seg, bounds, outage_look, None)?;
        let near_sols: Vec<Vec<(f64, f64)>> = solutions
            .iter()
            .zip(&sols_en)
            .map(|((_, rows), pts)| {
                rows.iter()
                    .zip(pts)
                    .filter(|(r, _)| near(r.t_unix))
                    .map(|(_, p)| rel(p))
                    .collect()
            })
            .collect();
        for (i, ((name, _), pts)) in solutions.iter().zip(&near_sols).enumerate() {
            let label = text.then(|| match ends[i] {
                Some((_, e)) => format!("{name}: {e:.1} m"),
                None => format!("{name}: no solution"),
            });
            draw_clipped(&mut chart, pts, bounds, look(i), label)?;
        }
        let near_truth: Vec<(f64, f64)> = truth
            .iter()
            .zip(&truth_en)
            .filter(|(r, _)| near(r.t_unix))
            .map(|(_, p)| rel(p))
            .collect();
        let thick_truth = Look {
            width: 2,
            ..truth_look
        };
        draw_clipped(
            &mut chart,
            &near_truth,
            bounds,
            thick_truth,
            text.then(|| "truth (x: at the outage end)".to_string()),
        )?;
        // Error at the outage end: truth (black cross) to each system's position (its dot).
        for (i, e) in ends.iter().enumerate() {
            let Some((p, _)) = *e else { continue };
            let lk = look(i);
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
            let ink = near_truth.iter().chain(near_sols.iter().flatten()).copied();
            legend(&mut chart, quiet_corner(ink, bounds, false), 13)?;
        }
    }
    root.present().map_err(perr)
}

/// The error at the end of outage `o` (last initialized sample inside it).
fn end_error(r: &Report, o: &Outage) -> Option<f64> {
    r.samples
        .iter()
        .rev()
        .find(|e| e.initialized && o.contains(e.t_unix))
        .map(|e| e.e2d_m)
}

fn plot_error(
    path: &Path,
    truth: &[NavRow],
    reports: &[Report],
    outages: &[Outage],
) -> Result<(), SimError> {
    let text = font_available();
    let tz = truth[0].t_unix;
    // A single outage is already readable in the top panel; zooms pay off from two on.
    let zooms = if outages.len() >= 2 {
        zoomed(outages)
    } else {
        &[]
    };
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
    for e in reports
        .iter()
        .flat_map(|r| &r.samples)
        .filter(|e| e.initialized)
    {
        ta = ta.min(e.t_unix - tz);
        tb = tb.max(e.t_unix - tz);
    }
    if !ta.is_finite() {
        ta = 0.0;
        tb = truth.last().map(|r| r.t_unix - tz).unwrap_or(1.0);
    }
    let pad = 0.01 * (tb - ta).max(1.0);
    let (ta, tb) = (ta - pad, tb + pad);
    let all: Vec<Vec<(f64, f64)>> = reports
        .iter()
        .map(|r| error_points(&r.samples, tz, |_| true))
        .collect();
    // Headroom above the peak for the outage numbers and the legend.
    let ymax = all.iter().flatten().map(|p| p.1).fold(0.5f64, f64::max) * 1.25;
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
        for (i, (r, pts)) in reports.iter().zip(&all).enumerate() {
            let label = text.then(|| match outages {
                [o] => match end_error(r, o) {
                    Some(e) => format!("{} ({e:.1} m at the outage end)", r.system),
                    None => r.system.clone(),
                },
                _ => r.system.clone(),
            });
            draw_error_runs(&mut chart, pts.clone(), look(i), label)?;
        }
        if text {
            // The outage numbers weigh like many points: the legend must not cover them.
            let labels = outages
                .iter()
                .map(|o| (o.start_unix - tz + 0.5 * o.duration_s, 0.97 * ymax))
                .flat_map(|p| std::iter::repeat_n(p, 1000));
            let pts = all.iter().flatten().copied().chain(labels);
            let corner = quiet_corner(pts, (ta, tb, 0.0, ymax), true);
            legend(&mut chart, corner, 16)?;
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
        let pts: Vec<Vec<(f64, f64)>> = reports
            .iter()
            .map(|r| error_points(&r.samples, tz, keep))
            .collect();
        let ymax = pts.iter().flatten().map(|p| p.1).fold(0.5f64, f64::max) * 1.4;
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
        let (xa, xb) = (a - tz, b_ - tz);
        let mut chart = b.build_cartesian_2d(xa..xb, 0.0..ymax).map_err(perr)?;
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
        for (i, (r, p)) in reports.iter().zip(&pts).enumerate() {
            let label = text.then(|| match end_error(r, o) {
                Some(e) => format!("{}: {e:.1} m at end", r.system),
                None => format!("{}: no solution", r.system),
            });
            draw_error_runs(&mut chart, p.clone(), look(i), label)?;
        }
        if text {
            let corner = quiet_corner(pts.iter().flatten().copied(), (xa, xb, 0.0, ymax), true);
            legend(&mut chart, corner, 12)?;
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
                    format!("outage {}", k + 1),
                    (o.start_unix - tz + 0.5 * o.duration_s, 0.99 * ymax),
                    TextStyle::from(("sans-serif", 16).into_font())
                        .pos(Pos::new(HPos::Center, VPos::Top)),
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
    fn clip_cuts_at_the_box_edges() {
        let b = (-1.0, 1.0, -1.0, 1.0);
        // Crosses the box left to right: one run from edge to edge.
        let r = clip(&[(-3.0, 0.0), (0.0, 0.0), (3.0, 0.0)], b);
        assert_eq!(r, vec![vec![(-1.0, 0.0), (0.0, 0.0), (1.0, 0.0)]]);
        // Leaves and comes back: two runs.
        let r = clip(&[(0.0, 0.0), (0.0, 5.0), (0.5, 0.5)], b);
        assert_eq!(r.len(), 2);
        assert_eq!(r[0], vec![(0.0, 0.0), (0.0, 1.0)]);
        assert!((r[1][0].1 - 1.0).abs() < 1e-12 && r[1][1] == (0.5, 0.5));
        // Entirely outside, and a vertical segment beside the box.
        assert!(clip(&[(2.0, 2.0), (3.0, 3.0)], b).is_empty());
        assert!(clip(&[(2.0, -3.0), (2.0, 3.0)], b).is_empty());
        // Inside: unchanged.
        let pts = vec![(0.1, 0.2), (0.3, -0.4), (-0.5, 0.6)];
        assert_eq!(clip(&pts, b), vec![pts.clone()]);
    }

    #[test]
    fn zoom_grid_holds_every_outage() {
        for n in 1..=MAX_ZOOMS {
            let (rows, cols) = zoom_grid(n, 4);
            assert!(
                rows * cols >= n && (rows - 1) * cols < n,
                "{n}: {rows}x{cols}"
            );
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
