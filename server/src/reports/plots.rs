//! SVG figures of the experiments (plotters), like the paper's Fig. 6.
//!
//! Text is laid out with plotters' pure-Rust `ab_glyph` backend and a TrueType
//! font read at run time (DejaVu Sans or Liberation Sans, the Debian packages
//! `fonts-dejavu-core` / `fonts-liberation`, or the file named by the
//! environment variable `CABLETWIN_FONT`), so nothing links a system font
//! library.

use std::path::Path;
use std::sync::OnceLock;

use cabletwin_core::closed_loop::Tick;
use cabletwin_core::experiments::scenario::AxisRmse;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;

const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Why a figure was not drawn.
#[derive(Debug, Clone, thiserror::Error)]
pub enum PlotError {
    /// No font file was found.
    #[error(
        "no font for the plots: install fonts-dejavu-core or set CABLETWIN_FONT (looked at {0})"
    )]
    NoFont(String),
    /// The font file is not one plotters can use.
    #[error("{0} is not a usable TrueType font")]
    BadFont(String),
    /// Plotters failed to draw or to write the SVG.
    #[error("drawing: {0}")]
    Draw(String),
}

fn ensure_font() -> Result<(), PlotError> {
    static DONE: OnceLock<Result<(), PlotError>> = OnceLock::new();
    DONE.get_or_init(|| {
        let candidates: Vec<String> = std::env::var("CABLETWIN_FONT")
            .into_iter()
            .chain(FONT_PATHS.iter().map(|s| s.to_string()))
            .collect();
        for path in &candidates {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                    .map_err(|_| PlotError::BadFont(path.clone()));
            }
        }
        Err(PlotError::NoFont(candidates.join(", ")))
    })
    .clone()
}

fn err(e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw(e.to_string())
}

const AXES: [(&str, RGBColor); 3] = [
    ("x", RGBColor(31, 119, 180)),
    ("y", RGBColor(44, 160, 44)),
    ("z", RGBColor(214, 39, 40)),
];

fn lighten(c: RGBColor) -> RGBColor {
    let f = |v: u8| ((u16::from(v) + 255) / 2) as u8;
    RGBColor(f(c.0), f(c.1), f(c.2))
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-9);
    (lo - pad, hi + pad)
}

/// The chart type of every panel here.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws the legend of a panel's labelled series.
fn legend<'b>(chart: &mut Chart<'b, 'b>) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(err)
}

/// One panel: several named series over time.
fn panel(
    area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    title: &str,
    unit: &str,
    t: &[f64],
    series: &[(String, RGBColor, Vec<f64>)],
) -> Result<(), PlotError> {
    let (t0, t1) = (
        t.first().copied().unwrap_or(0.0),
        t.last().copied().unwrap_or(1.0),
    );
    let (lo, hi) = bounds(series.iter().flat_map(|s| s.2.iter().copied()));
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(64)
        .build_cartesian_2d(t0..t1, lo..hi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(unit)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    for (name, color, ys) in series {
        let c = *color;
        chart
            .draw_series(LineSeries::new(
                t.iter().copied().zip(ys.iter().copied()),
                c.stroke_width(2),
            ))
            .map_err(err)?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    legend(&mut chart)
}

/// Reference vs reflector, errors, pendulum angles and cable forces of one move.
pub fn move_figure(path: &Path, name: &str, ticks: &[Tick]) -> Result<(), PlotError> {
    ensure_font()?;
    let root = SVGBackend::new(path, (1100, 1400)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((4, 1));
    let t: Vec<f64> = ticks.iter().map(|k| k.time).collect();
    let mut pos = Vec::new();
    let mut errs = Vec::new();
    for (i, (axis, color)) in AXES.iter().enumerate() {
        pos.push((
            format!("reference {axis}"),
            lighten(*color),
            ticks.iter().map(|k| k.reference[i]).collect(),
        ));
        pos.push((
            format!("reflector {axis}"),
            *color,
            ticks.iter().map(|k| k.reflector[i]).collect(),
        ));
        errs.push((
            format!("e_{axis}"),
            *color,
            ticks
                .iter()
                .map(|k| (k.reference[i] - k.reflector[i]) * 1e3)
                .collect(),
        ));
    }
    panel(
        &panels[0],
        &format!("{name}: reference and reflector (ground truth)"),
        "position (m)",
        &t,
        &pos,
    )?;
    panel(
        &panels[1],
        "tracking error of the reflector",
        "error (mm)",
        &t,
        &errs,
    )?;
    let angles = vec![
        (
            "θ".to_string(),
            AXES[0].1,
            ticks.iter().map(|k| k.angles[0] * 1e3).collect(),
        ),
        (
            "φ".to_string(),
            AXES[1].1,
            ticks.iter().map(|k| k.angles[1] * 1e3).collect(),
        ),
    ];
    panel(&panels[2], "pendulum angles", "angle (mrad)", &t, &angles)?;
    let forces: Vec<_> = (0..3)
        .map(|i| {
            (
                format!("F{}", i + 1),
                AXES[i].1,
                ticks.iter().map(|k| k.forces[i]).collect(),
            )
        })
        .collect();
    panel(
        &panels[3],
        "commanded cable forces",
        "force (N)",
        &t,
        &forces,
    )?;
    root.present().map_err(err)?;
    Ok(())
}

/// Error magnitude over time for several controllers.
pub fn compare_figure(path: &Path, runs: &[(&str, &[Tick])]) -> Result<(), PlotError> {
    ensure_font()?;
    let root = SVGBackend::new(path, (1100, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let palette = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
    ];
    let t: Vec<f64> = runs
        .first()
        .map(|r| r.1.iter().map(|k| k.time).collect())
        .unwrap_or_default();
    let series: Vec<_> = runs
        .iter()
        .enumerate()
        .map(|(i, (name, ticks))| {
            let e = ticks
                .iter()
                .map(|k| {
                    let d: f64 = (0..3)
                        .map(|j| (k.reference[j] - k.reflector[j]).powi(2))
                        .sum();
                    d.sqrt() * 1e3
                })
                .collect();
            (name.to_string(), palette[i % palette.len()], e)
        })
        .collect();
    panel(
        &root,
        "|reference − reflector| per controller",
        "error (mm)",
        &t,
        &series,
    )?;
    root.present().map_err(err)?;
    Ok(())
}

/// The robustness tables as RMSE against the varied factor.
pub fn robustness_figure(path: &Path, tables: [&[AxisRmse]; 4]) -> Result<(), PlotError> {
    ensure_font()?;
    let root = SVGBackend::new(path, (1100, 1000)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((2, 2));
    let titles = [
        "Table 1: m1 in D(x)",
        "Table 2: m1 in the damping design",
        "Table 3: m2 in the damping design",
        "Table 4: excitation at f/f0",
    ];
    for ((area, rows), title) in panels.iter().zip(tables).zip(titles) {
        let f: Vec<f64> = rows.iter().map(|r| r.factor).collect();
        let series: Vec<_> = AXES
            .iter()
            .enumerate()
            .map(|(i, (axis, color))| {
                (
                    format!("RMSE {axis}"),
                    *color,
                    rows.iter()
                        .map(|r| [r.rmse_x_m, r.rmse_y_m, r.rmse_z_m][i] * 1e3)
                        .collect::<Vec<f64>>(),
                )
            })
            .collect();
        let (lo, hi) = bounds(series.iter().flat_map(|s| s.2.iter().copied()));
        let (f0, f1) = (
            f.first().copied().unwrap_or(0.0),
            f.last().copied().unwrap_or(1.0),
        );
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 17))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(56)
            .build_cartesian_2d(f0..f1, lo.min(0.0)..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("factor")
            .y_desc("RMSE (mm)")
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(err)?;
        for (name, color, ys) in series {
            chart
                .draw_series(LineSeries::new(
                    f.iter().copied().zip(ys.iter().copied()),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
            chart
                .draw_series(
                    f.iter()
                        .zip(ys.iter())
                        .map(|(x, y)| Circle::new((*x, *y), 3, color.filled())),
                )
                .map_err(err)?;
        }
        legend(&mut chart)?;
    }
    root.present().map_err(err)?;
    Ok(())
}
