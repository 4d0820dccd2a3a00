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
    /// Labels written at the top of the plot, in a band kept free of data, at these x values
    /// (the settings of the points).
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

/// A tick label at the 1-2-5 points of a log axis spanning `decades` (only the powers of
/// ten beyond three decades, where 2 and 5 would crowd), empty elsewhere: 3 significant
/// figures, scientific outside [0.01, 1000).
fn tick(x: f64, decades: f64) -> String {
    let mantissa = (x / 10f64.powf(x.log10().floor())).round() as i64;
    let shown: &[i64] = if decades > 3.0 { &[1] } else { &[1, 2, 5] };
    if shown.contains(&mantissa) {
        short(x)
    } else {
        String::new()
    }
}

/// A number in 3 significant figures, scientific outside [0.01, 1000).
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

/// The key points of a log axis over `range`: 1 … 9 times each power of ten in it, so that
/// every decade has its grid lines and `tick` finds its 1-2-5 labels (plotters' own key
/// points left a decade-wide axis with two labels, both beside the data).
fn log_key_points(range: &std::ops::Range<f64>) -> Vec<f64> {
    let first = range.start.log10().floor() as i32;
    let last = range.end.log10().ceil() as i32;
    (first..=last)
        .flat_map(|e| (1..10).map(move |m| m as f64 * 10f64.powi(e)))
        .filter(|x| range.contains(x))
        .collect()
}

/// The points a curve is drawn through: its positive ones, and a band of a single point
/// (a group of one setting) as a short level dash around it, which a line through one
/// point would not show.
fn drawn_points(curve: &Curve) -> Vec<(f64, f64)> {
    let points = positive(&curve.points);
    match points[..] {
        [(x, y)] if curve.dashed => vec![(x / 1.15, y), (x * 1.15, y)],
        _ => points,
    }
}

/// The settings' labels, those within 3 % of each other in cost joined into one (printed
/// apart they would overlap), in order of cost.
fn joined_marks(marks: &[(f64, String)]) -> Vec<(f64, String)> {
    let mut sorted: Vec<(f64, String)> = marks
        .iter()
        .filter(|m| m.0 > 0.0 && m.0.is_finite())
        .cloned()
        .collect();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut joined: Vec<(f64, String)> = Vec::new();
    for (x, text) in sorted {
        match joined.last_mut() {
            Some((at, last)) if x <= *at * 1.03 => *last = format!("{last}, {text}"),
            _ => joined.push((x, text)),
        }
    }
    joined
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, figure: &Figure) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let curves: Vec<(&Curve, Vec<(f64, f64)>)> =
        figure.curves.iter().map(|c| (c, drawn_points(c))).collect();
    root.fill(&WHITE)?;
    let x_range = log_range(curves.iter().flat_map(|c| c.1.iter().map(|p| p.0)));
    let y_range = log_range(curves.iter().flat_map(|c| c.1.iter().map(|p| p.1)));
    // The top quarter of the plot is kept free of data for the settings' labels.
    let y_range = if figure.marks.is_empty() {
        y_range
    } else {
        y_range.start..y_range.end * (y_range.end / y_range.start).powf(1.0 / 3.0)
    };
    let decades = |r: &std::ops::Range<f64>| (r.end / r.start).log10();
    let (x_decades, y_decades) = (decades(&x_range), decades(&y_range));
    let mut chart = ChartBuilder::on(&root)
        .caption(&figure.title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(
            x_range
                .clone()
                .log_scale()
                .with_key_points(log_key_points(&x_range)),
            y_range
                .clone()
                .log_scale()
                .with_key_points(log_key_points(&y_range)),
        )?;
    chart
        .configure_mesh()
        .x_desc(&figure.x_label)
        .y_desc(&figure.y_label)
        // The key points hold 1…9 of every decade; `tick` labels 1-2-5.
        .x_label_formatter(&|x| tick(*x, x_decades))
        .y_label_formatter(&|y| tick(*y, y_decades))
        .label_style(("sans-serif", 15))
        // The key points already hold 1…9 of each decade: one grid line each, no finer.
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(TRANSPARENT)
        .draw()?;
    for (curve, points) in &curves {
        let colour = COLOURS[curve.colour % COLOURS.len()];
        let style = colour.stroke_width(2);
        if curve.dashed {
            chart
                .draw_series(DashedLineSeries::new(points.clone(), 8, 6, style))?
                .label(&curve.label)
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (7, 0)], style)
                        + PathElement::new(vec![(13, 0), (20, 0)], style)
                });
        } else {
            chart
                .draw_series(LineSeries::new(points.clone(), style))?
                .label(&curve.label)
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (20, 0)], style)
                        + Circle::new((10, 0), 4, colour.filled())
                });
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, colour.filled())))?;
        }
    }
    let top = y_range.end / 10f64.powf(0.1);
    chart.draw_series(joined_marks(&figure.marks).into_iter().map(|(x, text)| {
        Text::new(
            text,
            (x, top),
            ("sans-serif", 14)
                .into_font()
                .transform(FontTransform::Rotate90),
        )
    }))?;
    chart
        .configure_series_labels()
        // Errors fall as the cost rises: the lower left is where data is rarest.
        .position(SeriesLabelPosition::LowerLeft)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_of_nearly_one_cost_share_one_label_and_every_decade_has_its_key_points() {
        let marks = vec![
            (0.0074, "w = 0.25 d".to_string()),
            (0.0062, "w = 0.5 d".to_string()),
            (0.0073, "w = 0.125 d".to_string()),
            (0.0, "free".to_string()),
        ];
        let joined = joined_marks(&marks);
        assert_eq!(
            joined,
            vec![
                (0.0062, "w = 0.5 d".to_string()),
                (0.0073, "w = 0.125 d, w = 0.25 d".to_string())
            ]
        );
        let keys = log_key_points(&(0.0022..0.022));
        assert!(keys.contains(&0.005) && keys.contains(&0.003) && keys.contains(&0.02));
        assert!(keys.iter().all(|k| (0.0022..0.022).contains(k)));
    }

    #[test]
    fn log_ticks_are_labelled_at_one_two_five_and_only_at_powers_beyond_three_decades() {
        let labels: Vec<String> = [1.0, 2.0, 3.0, 5.0, 7.0, 20.0, 0.05]
            .iter()
            .map(|&x| tick(x, 1.5))
            .collect();
        assert_eq!(labels, ["1", "2", "", "5", "", "20", "0.05"]);
        assert_eq!(tick(2.0, 4.0), "");
        assert_eq!(tick(100.0, 4.0), "100");
    }

    /// A band of one point becomes a level dash about it; a measurement of one point
    /// stays a point, and longer bands are drawn through their points.
    #[test]
    fn a_band_of_one_point_is_drawn_as_a_level_dash_around_it() {
        let curve = |points: Vec<(f64, f64)>, dashed| Curve {
            label: String::new(),
            points,
            colour: 0,
            dashed,
        };
        let dash = drawn_points(&curve(vec![(10.0, 0.02)], true));
        assert_eq!(dash.len(), 2);
        assert!(dash[0].0 < 10.0 && dash[1].0 > 10.0);
        assert!(dash.iter().all(|p| p.1 == 0.02));
        assert_eq!(
            drawn_points(&curve(vec![(10.0, 0.02)], false)),
            [(10.0, 0.02)]
        );
        let band = vec![(1.0, 0.1), (2.0, 0.2)];
        assert_eq!(drawn_points(&curve(band.clone(), true)), band);
    }

    #[test]
    fn a_figure_with_settings_and_a_band_is_written_as_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("chute-plot-{}", std::process::id()));
        let figure = Figure {
            stem: "check".into(),
            title: "timestep: a check".into(),
            x_label: "wall s per time unit (one core)".into(),
            y_label: "relative difference to the reference".into(),
            curves: vec![
                Curve {
                    label: "⟨v_x⟩: |Δ|/ref".into(),
                    points: vec![(0.8, 0.02), (1.6, 0.004), (3.2, 0.001)],
                    colour: 0,
                    dashed: false,
                },
                Curve {
                    label: "⟨v_x⟩: 2σ chaos band".into(),
                    points: vec![(0.8, 0.01), (1.6, 0.01), (3.2, 0.01)],
                    colour: 0,
                    dashed: true,
                },
            ],
            marks: vec![(0.8, "Δt = t_c/25".into()), (3.2, "Δt = t_c/100".into())],
        };
        let png = save(&dir, &figure).unwrap();
        for name in [png, "check.svg".to_string()] {
            let bytes = std::fs::metadata(dir.join(&name)).unwrap().len();
            assert!(bytes > 1_000, "{name}: {bytes} bytes");
        }
        let svg = std::fs::read_to_string(dir.join("check.svg")).unwrap();
        assert!(svg.contains("t_c/100") && svg.contains("chaos band"));
    }
}
