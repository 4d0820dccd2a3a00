//! Log–log figures of the studies, each written as PNG and SVG.

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

/// A named curve of (x, y) points.
#[derive(Clone)]
pub struct Curve {
    /// Legend text.
    pub label: String,
    /// Points; those with a non-positive or non-finite coordinate are left out (log axes).
    pub points: Vec<(f64, f64)>,
    /// Index into the palette (curves of one quantity share it).
    pub colour: usize,
    /// Dashed without markers (a band, such as the chaos floor), rather than solid with
    /// markers (a measurement).
    pub dashed: bool,
}

/// A log–log figure.
pub struct Figure {
    /// File stem under the plot folder.
    pub stem: String,
    /// Title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Curves.
    pub curves: Vec<Curve>,
    /// Labels written at the top of the plot at these x values (the settings of the points).
    pub marks: Vec<(f64, String)>,
}

const SIZE: (u32, u32) = (900, 620);
const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// A tick label: 3 significant figures, scientific outside [0.01, 1000).
fn short(x: f64) -> String {
    if (0.01..1000.0).contains(&x.abs()) {
        format!("{}", (x * 1000.0).round() / 1000.0)
    } else {
        format!("{x:.0e}")
    }
}

fn positive(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    points
        .iter()
        .copied()
        .filter(|&(x, y)| x > 0.0 && y > 0.0 && x.is_finite() && y.is_finite())
        .collect()
}

/// A log range holding every value with a margin of a quarter decade, at least a decade
/// wide about the values' geometric centre (a narrower log axis gets no tick labels).
fn log_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return 0.1..10.0;
    }
    let margin = 10f64.powf(0.25);
    let (lo, hi) = (lo / margin, hi * margin);
    let widen = (10.0 / (hi / lo)).max(1.0).sqrt();
    (lo / widen)..(hi * widen)
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, figure: &Figure) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let curves: Vec<(&Curve, Vec<(f64, f64)>)> = figure
        .curves
        .iter()
        .map(|c| (c, positive(&c.points)))
        .collect();
    root.fill(&WHITE)?;
    let x_range = log_range(curves.iter().flat_map(|c| c.1.iter().map(|p| p.0)));
    let y_range = log_range(curves.iter().flat_map(|c| c.1.iter().map(|p| p.1)));
    let mut chart = ChartBuilder::on(&root)
        .caption(&figure.title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(x_range.clone().log_scale(), y_range.clone().log_scale())?;
    chart
        .configure_mesh()
        .x_desc(&figure.x_label)
        .y_desc(&figure.y_label)
        .x_labels(6)
        .y_labels(6)
        .x_label_formatter(&|x| short(*x))
        .y_label_formatter(&|y| short(*y))
        .label_style(("sans-serif", 15))
        .draw()?;
    for (curve, points) in &curves {
        let colour = COLOURS[curve.colour % COLOURS.len()];
        let legend = move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour);
        if curve.dashed {
            chart
                .draw_series(DashedLineSeries::new(
                    points.clone(),
                    8,
                    6,
                    colour.stroke_width(2),
                ))?
                .label(&curve.label)
                .legend(legend);
        } else {
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?
                .label(&curve.label)
                .legend(legend);
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, colour.filled())))?;
        }
    }
    let top = y_range.end / 10f64.powf(0.1);
    chart.draw_series(
        figure
            .marks
            .iter()
            .filter(|m| m.0 > 0.0 && m.0.is_finite())
            .map(|(x, text)| {
                Text::new(
                    text.clone(),
                    (*x, top),
                    ("sans-serif", 14)
                        .into_font()
                        .transform(FontTransform::Rotate90),
                )
            }),
    )?;
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()?;
    root.present()?;
    Ok(())
}

/// Writes `figure` as `<dir>/<stem>.png` and `.svg`; returns the PNG file name.
pub fn save(dir: &Path, figure: &Figure) -> Result<String> {
    std::fs::create_dir_all(dir)?;
    let png = dir.join(format!("{}.png", figure.stem));
    let svg = dir.join(format!("{}.svg", figure.stem));
    draw(BitMapBackend::new(&png, SIZE).into_drawing_area(), figure)
        .map_err(|e| anyhow!("plot {}: {e}", png.display()))?;
    draw(SVGBackend::new(&svg, SIZE).into_drawing_area(), figure)
        .map_err(|e| anyhow!("plot {}: {e}", svg.display()))?;
    Ok(format!("{}.png", figure.stem))
}
