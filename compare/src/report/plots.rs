//! The report's PNG plots (plotters, bitmap backend). Text uses the bundled DejaVu Sans, so a
//! machine without fonts renders the same image.

use crate::align::Paired;
use crate::compare::Comparison;
use crate::run_data::RunData;
use crate::CompareError;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

static FONT: &[u8] = include_bytes!("../../fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

fn register_font() {
    static DONE: OnceLock<()> = OnceLock::new();
    DONE.get_or_init(|| {
        // The font is compiled in and parsed in a test: it cannot be invalid at run time.
        if plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_err() {
            unreachable!("the bundled DejaVu Sans does not parse");
        }
    });
}

fn err(path: &Path, e: impl std::fmt::Display) -> CompareError {
    CompareError::Io {
        path: path.display().to_string(),
        message: format!("plot: {e}"),
    }
}

const MEASURED: RGBColor = RGBColor(200, 30, 30);
const MODEL: RGBColor = RGBColor(20, 60, 180);

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        a = a.min(v);
        b = b.max(v);
    }
    if !a.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((b - a) * 0.05).max(1e-3);
    (a - pad, b + pad)
}

type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A titled chart with labelled axes and a light grid: the house style of every plot here.
fn axes<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    x_desc: &str,
    y_desc: &str,
) -> Result<Chart<'a, DB>, String> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FAMILY, 15))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(x, y)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FAMILY, 11))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

/// A curve with its legend entry (a short stroke of its colour, `key_px` long).
fn labelled_line<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    points: impl IntoIterator<Item = (f64, f64)>,
    colour: RGBAColor,
    width: u32,
    label: &str,
    key_px: i32,
) -> Result<(), String> {
    chart
        .draw_series(LineSeries::new(points, colour.stroke_width(width)))
        .map_err(|e| e.to_string())?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + key_px, y)], colour));
    Ok(())
}

/// The legend box of the house style.
fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    font_px: u32,
    at: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .label_font((FAMILY, font_px))
        .position(at)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

/// One panel: measured and model against time.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    p: &Paired,
    shift: f64,
) -> Result<(), String> {
    let (x0, x1) = range(p.t_s.iter().copied());
    let (y0, y1) = range(p.measured.iter().chain(&p.simulated).map(|v| v - shift));
    let mut chart = axes(area, title, x0..x1, y0..y1, "t (s)", y_label)?;
    let shifted = |v: &[f64]| -> Vec<(f64, f64)> {
        p.t_s.iter().zip(v).map(|(t, v)| (*t, v - shift)).collect()
    };
    labelled_line(
        &mut chart,
        shifted(&p.measured),
        MEASURED.to_rgba(),
        1,
        "measured",
        16,
    )?;
    labelled_line(
        &mut chart,
        shifted(&p.simulated),
        MODEL.to_rgba(),
        2,
        "model",
        16,
    )?;
    legend(&mut chart, 11, SeriesLabelPosition::MiddleRight)
}

/// The measured speed (fig. 20).
pub fn speed(path: &Path, run: &RunData) -> Result<(), CompareError> {
    register_font();
    let root = BitMapBackend::new(path, (900, 260)).into_drawing_area();
    let draw = || -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let kmh: Vec<(f64, f64)> = run
            .speed_mps
            .t_s
            .iter()
            .zip(&run.speed_mps.value)
            .map(|(t, v)| (*t, v * 3.6))
            .collect();
        let (x0, x1) = range(kmh.iter().map(|p| p.0));
        let (_, y1) = range(kmh.iter().map(|p| p.1));
        let mut chart = axes(
            &root,
            "Measured speed",
            x0..x1,
            0.0..y1.max(1.0),
            "t (s)",
            "speed (km/h)",
        )?;
        chart
            .draw_series(LineSeries::new(kmh, MODEL.stroke_width(2)))
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())
    };
    draw().map_err(|e| err(path, e))
}

/// One magnet position (e.g. `t1`): gap and current of its four units, measured over model,
/// in the layout of the paper's fig. 21-24 (gaps offset-corrected).
pub fn position(
    path: &Path,
    c: &Comparison,
    position: &str,
    units: &[String],
) -> Result<(), CompareError> {
    register_font();
    let rows = units.len().max(1);
    let root = BitMapBackend::new(path, (1100, 210 * rows as u32)).into_drawing_area();
    let draw = || -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let cells = root.split_evenly((rows, 2));
        for (k, u) in units.iter().enumerate() {
            let Some(s) = c.series.get(u) else { continue };
            let shift = c
                .units
                .iter()
                .find(|r| &r.unit == u)
                .and_then(|r| r.offset.as_ref())
                .map_or(0.0, |o| o.offset_mm);
            panel(
                &cells[2 * k],
                &format!("{u} gap (offset {shift:+.2} mm removed)"),
                "gap (mm)",
                &s.gap,
                shift,
            )?;
            panel(
                &cells[2 * k + 1],
                &format!("{u} current"),
                "current (A)",
                &s.current,
                0.0,
            )?;
        }
        root.present().map_err(|e| e.to_string())
    };
    draw().map_err(|e| err(&path.with_file_name(format!("{position}.png")), e))
}

/// Every unit's simulated gap (fig. 18), from the calibrated model.
pub fn all_units(
    path: &Path,
    model: &RunData,
    offsets_mm: &dyn Fn(&str) -> f64,
) -> Result<(), CompareError> {
    register_font();
    let root = BitMapBackend::new(path, (1100, 420)).into_drawing_area();
    let draw = || -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (x0, x1) = range(model.speed_mps.t_s.iter().copied());
        let (y0, y1) = range(model.units.iter().flat_map(|(n, u)| {
            let o = offsets_mm(n);
            u.gap_mm.value.iter().map(move |v| v - o)
        }));
        let mut chart = axes(
            &root,
            "Model: true gap at every unit's sensor (calibrated)",
            x0..x1,
            y0..y1,
            "t (s)",
            "gap (mm)",
        )?;
        let n = model.units.len().max(1);
        for (k, (name, u)) in model.units.iter().enumerate() {
            let colour = HSLColor(k as f64 / n as f64 * 0.85, 0.7, 0.45);
            let o = offsets_mm(name);
            // Every 5th sample keeps the file small; the curves are smooth.
            let points = u.gap_mm.t_s.iter().zip(&u.gap_mm.value).step_by(5);
            labelled_line(
                &mut chart,
                points.map(|(t, v)| (*t, v - o)),
                colour.to_rgba(),
                1,
                name,
                12,
            )?;
        }
        legend(&mut chart, 9, SeriesLabelPosition::LowerRight)?;
        root.present().map_err(|e| e.to_string())
    };
    draw().map_err(|e| err(path, e))
}

/// Fig. 19: the gap at the two closest magnet ends along the line, one curve per speed.
pub fn closest_ends(
    path: &Path,
    r: &crate::risk::Risk,
    which: &[usize],
) -> Result<(), CompareError> {
    register_font();
    let rows = which.len().max(1);
    let root = BitMapBackend::new(path, (1000, 300 * rows as u32)).into_drawing_area();
    let draw = || -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let cells = root.split_evenly((rows, 1));
        for (cell, &e) in cells.iter().zip(which) {
            let end = &r.ends[e];
            let pts = r.curves.iter().flat_map(|c| c.points[e].iter().copied());
            let (x0, x1) = range(pts.clone().map(|p| p.0));
            let (y0, y1) = range(pts.map(|p| p.1).chain([r.options.clearance_mm]));
            let mut chart = axes(
                cell,
                &format!("{} {} end: gap along the line", end.magnet, end.end),
                x0..x1,
                y0..y1,
                "arc position of the end (m)",
                "end gap (mm)",
            )?;
            let n = r.curves.len().max(1);
            for (k, c) in r.curves.iter().enumerate() {
                let colour = if k == 0 {
                    BLACK.to_rgba()
                } else {
                    HSLColor(0.62 - 0.62 * k as f64 / n as f64, 0.8, 0.45).to_rgba()
                };
                let width = if k == 0 { 2 } else { 1 };
                let points = c.points[e].iter().copied();
                labelled_line(&mut chart, points, colour, width, &c.label, 16)?;
            }
            let clearance = [(x0, r.options.clearance_mm), (x1, r.options.clearance_mm)];
            labelled_line(&mut chart, clearance, RED.to_rgba(), 2, "clearance", 16)?;
            legend(&mut chart, 11, SeriesLabelPosition::LowerLeft)?;
        }
        root.present().map_err(|e| e.to_string())
    };
    draw().map_err(|e| err(path, e))
}

/// The vehicle from above, each magnet end coloured by its margin (red: risk, amber: watch).
pub fn vehicle_map(path: &Path, r: &crate::risk::Risk) -> Result<(), CompareError> {
    register_font();
    let root = BitMapBackend::new(path, (1100, 300)).into_drawing_area();
    let draw = || -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let xs: Vec<f64> = r.layout.iter().map(|l| l.1).collect();
        let (x0, x1) = range(xs.iter().copied());
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Magnet ends by margin to the clearance (front of the vehicle on the right)",
                (FAMILY, 15),
            )
            .margin(10)
            .x_label_area_size(30)
            .build_cartesian_2d((x0 - 2.0)..(x1 + 2.0), -1.6..1.6)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .disable_y_axis()
            .x_desc("position behind the front frame (m)")
            .label_style((FAMILY, 11))
            .draw()
            .map_err(|e| e.to_string())?;
        for (m, (name, x, side)) in r.layout.iter().enumerate() {
            for (k, (a, b)) in [(0.0, 1.2), (-1.2, 0.0)].into_iter().enumerate() {
                let e = &r.ends[2 * m + k];
                let colour = match e.status {
                    crate::risk::Status::Risk => RGBColor(210, 40, 40),
                    crate::risk::Status::Watch => RGBColor(240, 170, 30),
                    crate::risk::Status::Ok => RGBColor(60, 160, 70),
                };
                let y = *side;
                chart
                    .draw_series([Rectangle::new(
                        [(x + a, y * 0.5), (x + b, y * 1.3)],
                        colour.filled(),
                    )])
                    .map_err(|e| e.to_string())?;
                chart
                    .draw_series([Text::new(
                        format!("{:+.1}", e.margin_mm),
                        (x + a + 0.15, y * 0.9 + 0.1),
                        (FAMILY, 11).into_font().color(&WHITE),
                    )])
                    .map_err(|e| e.to_string())?;
            }
            chart
                .draw_series([Text::new(
                    name.clone(),
                    (x - 0.5, y_label(*side)),
                    (FAMILY, 12),
                )])
                .map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())
    };
    draw().map_err(|e| err(path, e))
}

fn y_label(side: f64) -> f64 {
    if side > 0.0 {
        0.35
    } else {
        -0.2
    }
}
