//! Plots of a profile run, each as PNG and SVG: the paper's Figures 2 and 3 (σ^k_xx and
//! σ^k_zz against y for every w, with T^k_xx), density and velocity profiles, the stress
//! ratio against tan θ, and the orientation distribution.

use std::path::{Path, PathBuf};

use chute_plot::{chart, error_text, legend, padded_range, Axes, Padding, SIZE};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::file_commit::{commit_figure, partial_path};
use crate::profile::{ProfileRow, Profiles};
use crate::tensor::SYMMETRIC_NAMES;

/// Margin of the axes around a profile's data: 5 % of its span each side.
const MARGIN: Padding = Padding::margin(0.05);

/// One curve.
struct Series {
    label: String,
    points: Vec<(f64, f64)>,
    dashed: bool,
    colour: usize,
}

/// A figure of curves, optionally with a vertical reference line.
struct LineFigure {
    title: String,
    x_label: String,
    y_label: String,
    series: Vec<Series>,
    reference: Option<(f64, String)>,
}

/// Where a chart's plotting area lies in its picture, to find the pixel of a data point
/// (for tests of the pictures and for readers of the pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelMap {
    /// Pixel columns of the plotting area, left to right (end exclusive).
    pub x_pixels: (i32, i32),
    /// Pixel rows of the plotting area, top to bottom (end exclusive).
    pub y_pixels: (i32, i32),
    /// Chart x at the left and right edges.
    pub x_range: (f64, f64),
    /// Chart y at the bottom and top edges.
    pub y_range: (f64, f64),
}

impl PixelMap {
    /// The pixel (column, row) of the chart point (x, y), to within the one pixel of
    /// rounding by which plotters may differ.
    pub fn pixel(&self, x: f64, y: f64) -> (i32, i32) {
        let span = |(a, b): (i32, i32)| (b - a - 1) as f64;
        let fx = (x - self.x_range.0) / (self.x_range.1 - self.x_range.0);
        let fy = (y - self.y_range.0) / (self.y_range.1 - self.y_range.0);
        (
            self.x_pixels.0 + (fx * span(self.x_pixels)).round() as i32,
            self.y_pixels.1 - 1 - (fy * span(self.y_pixels)).round() as i32,
        )
    }

    /// Pixels per chart unit along x and along y.
    pub fn scale(&self) -> (f64, f64) {
        (
            (self.x_pixels.1 - self.x_pixels.0) as f64 / (self.x_range.1 - self.x_range.0),
            (self.y_pixels.1 - self.y_pixels.0) as f64 / (self.y_range.1 - self.y_range.0),
        )
    }
}

fn draw_lines<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    figure: &LineFigure,
) -> Result<(), String> {
    let xs = figure
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .chain(figure.reference.iter().map(|r| r.0));
    let ys = figure
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1));
    let y_range = padded_range(ys, MARGIN);
    let mut chart = chart(
        &root,
        &Axes {
            title: &figure.title,
            x_label: &figure.x_label,
            y_label: &figure.y_label,
            x: padded_range(xs, MARGIN),
            y: y_range.clone(),
        },
    )?;
    for series in &figure.series {
        let colour = Palette99::pick(series.colour).to_rgba();
        // Thin lines: several widths overlap in one figure.
        let style = colour.stroke_width(1);
        let annotation = if series.dashed {
            chart
                .draw_series(DashedLineSeries::new(
                    series.points.iter().copied(),
                    8,
                    5,
                    style,
                ))
                .map_err(error_text)?
        } else {
            chart
                .draw_series(LineSeries::new(series.points.iter().copied(), style))
                .map_err(error_text)?
        };
        annotation.label(&series.label).legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
        });
    }
    if let Some((x, label)) = &figure.reference {
        let line = vec![(*x, y_range.start), (*x, y_range.end)];
        chart
            .draw_series(LineSeries::new(line, BLACK.stroke_width(1)))
            .map_err(error_text)?
            .label(label)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().map_err(error_text)
}

/// Writes `stem.png` and `stem.svg` of a figure.
fn save(dir: &Path, stem: &str, figure: &LineFigure) -> Result<Vec<PathBuf>, String> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    let (png_partial, svg_partial) = (partial_path(&png), partial_path(&svg));
    let drawn = draw_lines(
        BitMapBackend::new(&png_partial, SIZE).into_drawing_area(),
        figure,
    )
    .map_err(|e| format!("{}: {e}", png.display()))
    .and_then(|()| {
        draw_lines(
            SVGBackend::new(&svg_partial, SIZE).into_drawing_area(),
            figure,
        )
        .map_err(|e| format!("{}: {e}", svg.display()))
    });
    commit_figure(drawn, png, svg)
}

/// A vertical profile (value on x, height on y) of each width.
fn profile_series(
    profiles: &Profiles,
    label: &str,
    dashed: bool,
    value: impl Fn(&ProfileRow) -> Option<f64>,
) -> Vec<Series> {
    profiles
        .widths
        .iter()
        .enumerate()
        .map(|(n, w)| Series {
            label: format!("{label}, w = {}", w.width),
            points: w
                .rows
                .iter()
                .filter(|r| r.density > 0.0)
                .filter_map(|r| value(r).map(|v| (v, r.y)))
                .collect(),
            dashed,
            colour: n,
        })
        .collect()
}

fn draw_histogram<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    profiles: &Profiles,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(error_text)?;
    let h = &profiles.orientation;
    let top = h
        .density_per_deg
        .iter()
        .cloned()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    let top = if top > 0.0 { 1.1 * top } else { 1.0 };
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("Orientation distribution ({} samples)", h.samples),
            ("sans-serif", 24),
        )
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(-90.0..90.0, 0.0..top)
        .map_err(error_text)?;
    chart
        .configure_mesh()
        .x_desc("angle of the rod axis (x–y projection) to the flow direction [deg]")
        .y_desc("probability density [1/deg]")
        .y_label_formatter(&|v| format!("{v:.4}"))
        .draw()
        .map_err(error_text)?;
    let colour = Palette99::pick(0).to_rgba();
    chart
        .draw_series(
            h.bin_start_deg
                .iter()
                .zip(&h.density_per_deg)
                .map(|(&x, &d)| {
                    Rectangle::new(
                        [
                            (x, 0.0),
                            (x + h.bin_width_deg, if d.is_finite() { d } else { 0.0 }),
                        ],
                        colour.filled(),
                    )
                }),
        )
        .map_err(error_text)?;
    root.present().map_err(error_text)
}

/// The paper's Figures 2 and 3: the kinetic stress component `k` (of
/// [`SYMMETRIC_NAMES`]) against y for every width (solid), with the scale-free T^k_xx
/// (dashed), which does not depend on the width.
fn kinetic_figure(profiles: &Profiles, k: usize, title: &str) -> LineFigure {
    let ab = SYMMETRIC_NAMES[k];
    let mut series = profile_series(profiles, &format!("σ^k_{ab}"), false, |r| {
        r.kinetic_stress.map(|s| s[k])
    });
    series.extend(profile_series(profiles, "T^k_xx", true, |r| {
        r.scale_free_kinetic_stress.map(|s| s[0])
    }));
    LineFigure {
        title: title.into(),
        x_label: format!("σ^k_{ab}, T^k_xx [M L^-1 T^-2]"),
        y_label: "y [L]".into(),
        series,
        reference: None,
    }
}

/// Draws every plot into `dir`; returns the files written or why drawing failed.
pub fn write_plots(profiles: &Profiles, dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut written = Vec::new();
    let fig2 = kinetic_figure(
        profiles,
        0,
        "Kinetic stress σ^k_xx (solid) and scale-free T^k_xx (dashed)",
    );
    written.extend(save(dir, "fig2_sigma_k_xx", &fig2)?);
    let fig3 = kinetic_figure(
        profiles,
        5,
        "Kinetic stress σ^k_zz (solid), with T^k_xx (dashed)",
    );
    written.extend(save(dir, "fig3_sigma_k_zz", &fig3)?);
    written.extend(save(
        dir,
        "density",
        &LineFigure {
            title: "Density profile".into(),
            x_label: "ρ [M L^-3]".into(),
            y_label: "y [L]".into(),
            series: profile_series(profiles, "ρ", false, |r| Some(r.density)),
            reference: None,
        },
    )?);
    written.extend(save(
        dir,
        "velocity",
        &LineFigure {
            title: "Velocity profile".into(),
            x_label: "V_x [L T^-1]".into(),
            y_label: "y [L]".into(),
            series: profile_series(profiles, "V_x", false, |r| r.velocity.map(|v| v[0])),
            reference: None,
        },
    )?);
    if profiles.contact_frames > 0 {
        let tan = profiles.inclination_deg.to_radians().tan();
        // Where σ_yy is below 1% of its largest value the ratio is noise (top of the flow).
        let largest = profiles
            .widths
            .iter()
            .flat_map(|w| w.rows.iter())
            .filter_map(|r| r.total_stress.map(|s| s[4].abs()))
            .fold(0.0, f64::max);
        written.extend(save(
            dir,
            "stress_ratio",
            &LineFigure {
                title: "Stress ratio |σ_xy/σ_yy| against tan θ".into(),
                x_label: "|σ_xy / σ_yy| [1]".into(),
                y_label: "y [L]".into(),
                series: profile_series(profiles, "|σ_xy/σ_yy|", false, |r| {
                    r.total_stress
                        .filter(|s| s[4].abs() > 0.01 * largest)
                        .map(|s| (s[1] / s[4]).abs())
                }),
                reference: Some((tan, format!("tan θ = {tan:.4}"))),
            },
        )?);
    }
    let png = dir.join("orientation.png");
    let svg = dir.join("orientation.svg");
    let drawn = draw_histogram(
        BitMapBackend::new(&partial_path(&png), SIZE).into_drawing_area(),
        profiles,
    )
    .map_err(|e| format!("{}: {e}", png.display()))
    .and_then(|()| {
        draw_histogram(
            SVGBackend::new(&partial_path(&svg), SIZE).into_drawing_area(),
            profiles,
        )
        .map_err(|e| format!("{}: {e}", svg.display()))
    });
    written.extend(commit_figure(drawn, png, svg)?);
    Ok(written)
}
