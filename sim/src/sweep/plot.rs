//! Plots of a sweep, each as PNG and SVG: the regime map (θ against ζ, a marker per
//! verdict) and ⟨v_x⟩/√(g d) and φ against θ with error bars, one series per ζ.

use std::path::{Path, PathBuf};

use chute_plot::{chart, error_text as err, legend, padded_range, Axes, Padding, SIZE};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::table::Row;
use crate::stats::Estimate;

/// Verdicts in legend order, with their colour.
const VERDICTS: &[(&str, RGBColor)] = &[
    ("steady", RGBColor(0, 150, 60)),
    ("relaxing", RGBColor(140, 60, 170)),
    ("accelerating", RGBColor(210, 40, 40)),
    ("arrested", RGBColor(40, 80, 200)),
    ("undetermined", RGBColor(230, 150, 0)),
    ("blow-up", RGBColor(0, 0, 0)),
    ("unfinished", RGBColor(150, 150, 150)),
    ("missing", RGBColor(200, 200, 200)),
];

/// The axes of θ: 8 % of the span each side.
const THETA_AXIS: Padding = Padding::margin(0.08);

/// The axes of values: 8 % of the span each side and 35 % more on top, for the legend
/// in the upper right corner, which would hide the points there.
const VALUE_AXIS: Padding = Padding {
    margin: 0.08,
    headroom: 0.35,
};

fn draw_regime_map<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    rows: &[Row],
) -> Result<(), String> {
    let mut chart = chart(
        &root,
        &Axes {
            title: "Regime map",
            x_label: "inclination θ [deg]",
            y_label: "aspect ratio ζ [1]",
            x: padded_range(rows.iter().map(|r| r.theta_deg), THETA_AXIS),
            y: padded_range(rows.iter().map(|r| r.zeta), VALUE_AXIS),
        },
    )?;
    for &(verdict, colour) in VERDICTS {
        let at: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.verdict == verdict)
            .map(|r| (r.theta_deg, r.zeta))
            .collect();
        if at.is_empty() {
            continue;
        }
        let shape = marker_shape(verdict);
        let legend_shape = shape.clone();
        let fill = colour.filled();
        chart
            .draw_series(
                at.into_iter()
                    .map(|p| EmptyElement::at(p) + Polygon::new(shape.clone(), fill)),
            )
            .map_err(err)?
            .label(verdict)
            .legend(move |p| EmptyElement::at(p) + Polygon::new(legend_shape.clone(), fill));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().map_err(err)
}

/// The outline of a verdict's marker in pixels around its point: a distinct shape per
/// verdict, so that the map reads without colour too.
fn marker_shape(verdict: &str) -> Vec<(i32, i32)> {
    let round = |r: f64, k: usize| -> Vec<(i32, i32)> {
        (0..k)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / k as f64;
                ((r * a.cos()).round() as i32, (r * a.sin()).round() as i32)
            })
            .collect()
    };
    match verdict {
        "steady" => round(7.0, 16),
        "accelerating" => vec![(0, -9), (8, 6), (-8, 6)],
        "arrested" => vec![(-6, -6), (6, -6), (6, 6), (-6, 6)],
        "undetermined" => vec![(0, -8), (8, 0), (0, 8), (-8, 0)],
        // A downward triangle: balanced, still on its way to the plateau.
        "relaxing" => vec![(0, 9), (8, -6), (-8, -6)],
        // An X: a plus sign of arms 4 px wide turned by 45°.
        "blow-up" => [
            (2, 8),
            (2, 2),
            (8, 2),
            (8, -2),
            (2, -2),
            (2, -8),
            (-2, -8),
            (-2, -2),
            (-8, -2),
            (-8, 2),
            (-2, 2),
            (-2, 8),
        ]
        .iter()
        .map(|&(x, y)| {
            let turn = |v: i32| (v as f64 * std::f64::consts::FRAC_1_SQRT_2).round() as i32;
            (turn(x - y), turn(x + y))
        })
        .collect(),
        "unfinished" => vec![(0, 9), (8, -6), (-8, -6)],
        _ => round(5.0, 12),
    }
}

/// A figure of a per-point estimate against θ, one series per ζ.
struct ThetaFigure<'a> {
    title: &'a str,
    y_label: &'a str,
    value: fn(&Row) -> Option<Estimate>,
}

fn draw_against_theta<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    rows: &[Row],
    fig: &ThetaFigure,
) -> Result<(), String> {
    let points: Vec<(f64, f64, Estimate)> = rows
        .iter()
        .filter_map(|r| Some((r.theta_deg, r.zeta, (fig.value)(r)?)))
        .filter(|p| p.2.value.is_finite())
        .collect();
    let bar = |e: &Estimate| if e.error.is_finite() { e.error } else { 0.0 };
    let ys = points
        .iter()
        .flat_map(|p| [p.2.value - bar(&p.2), p.2.value + bar(&p.2)]);
    let title = if points.is_empty() {
        format!("{} (no point has a value yet)", fig.title)
    } else {
        fig.title.to_string()
    };
    let mut chart = chart(
        &root,
        &Axes {
            title: &title,
            x_label: "inclination θ [deg]",
            y_label: fig.y_label,
            x: padded_range(rows.iter().map(|r| r.theta_deg), THETA_AXIS),
            y: padded_range(ys, VALUE_AXIS),
        },
    )?;
    let mut zetas: Vec<f64> = points.iter().map(|p| p.1).collect();
    zetas.sort_by(f64::total_cmp);
    zetas.dedup();
    for (n, zeta) in zetas.iter().enumerate() {
        let colour = Palette99::pick(n).to_rgba();
        let mut series: Vec<(f64, Estimate)> = points
            .iter()
            .filter(|p| p.1 == *zeta)
            .map(|p| (p.0, p.2))
            .collect();
        series.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart
            .draw_series(LineSeries::new(
                series.iter().map(|p| (p.0, p.1.value)),
                colour.stroke_width(1),
            ))
            .map_err(err)?;
        chart
            .draw_series(series.iter().map(|(x, e)| {
                let half = bar(e);
                ErrorBar::new_vertical(
                    *x,
                    e.value - half,
                    e.value,
                    e.value + half,
                    colour.filled().stroke_width(2),
                    10,
                )
            }))
            .map_err(err)?
            .label(format!("ζ = {zeta}"))
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, colour.filled()));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().map_err(err)
}

/// Writes `stem.png` and `stem.svg` with `draw`; removes both if either fails, so that a
/// half-drawn file never passes for a plot.
fn save_pair(
    dir: &Path,
    stem: &str,
    draw_png: impl Fn(DrawingArea<BitMapBackend, Shift>) -> Result<(), String>,
    draw_svg: impl Fn(DrawingArea<SVGBackend, Shift>) -> Result<(), String>,
) -> Result<Vec<PathBuf>, String> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    let drawn = draw_png(BitMapBackend::new(&png, SIZE).into_drawing_area())
        .map_err(|e| format!("{}: {e}", png.display()))
        .and_then(|()| {
            draw_svg(SVGBackend::new(&svg, SIZE).into_drawing_area())
                .map_err(|e| format!("{}: {e}", svg.display()))
        });
    match drawn {
        Ok(()) => Ok(vec![png, svg]),
        Err(e) => {
            // The files may not exist; only the drawing error matters.
            let _ = std::fs::remove_file(&png);
            let _ = std::fs::remove_file(&svg);
            Err(e)
        }
    }
}

/// Draws every sweep plot into `dir`; returns the files written.
pub fn write_plots(rows: &[Row], dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut written = save_pair(
        dir,
        "regime_map",
        |a| draw_regime_map(a, rows),
        |a| draw_regime_map(a, rows),
    )?;
    let figures = [
        (
            "velocity",
            ThetaFigure {
                title: "Mean velocity ⟨v_x⟩/√(g d) against θ",
                y_label: "⟨v_x⟩ / √(g d) [1], d = 2r",
                value: |r| r.scaled_velocity,
            },
        ),
        (
            "solid_fraction",
            ThetaFigure {
                title: "Bulk solid fraction φ against θ",
                y_label: "φ [1]",
                value: |r| r.solid_fraction,
            },
        ),
    ];
    for (stem, fig) in &figures {
        written.extend(save_pair(
            dir,
            stem,
            |a| draw_against_theta(a, rows, fig),
            |a| draw_against_theta(a, rows, fig),
        )?);
    }
    Ok(written)
}
