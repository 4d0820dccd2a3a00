//! The plot helpers that chute-sim (the sweep's plots) and chute-cg (profiles, history)
//! share, so that their figures read alike: the figure size, the tick labels, the padded
//! axis ranges, the chart with its caption and labelled axes, and the legend box.

use std::fmt::Display;
use std::ops::Range;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

/// Pixel size of a figure (PNG; the SVG has the same view box).
pub const SIZE: (u32, u32) = (900, 650);

/// A drawing error as text (plotters' errors are generic over the backend).
pub fn error_text<E: Display>(e: E) -> String {
    e.to_string()
}

/// Axis tick text: up to three decimals without trailing zeros for magnitudes in
/// [0.01, 10⁴), scientific outside.
pub fn tick_label(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if (1e-2..1e4).contains(&v.abs()) {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.2e}")
    }
}

/// How far an axis reaches beyond its data, in fractions of the data's span.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Padding {
    /// Margin on each side.
    pub margin: f64,
    /// More room on top, for a legend in an upper corner that would hide the points there.
    pub headroom: f64,
}

impl Padding {
    /// A margin on each side and no headroom.
    pub const fn margin(margin: f64) -> Padding {
        Padding {
            margin,
            headroom: 0.0,
        }
    }
}

/// The range of the finite `values`, padded as `padding` says; a single value is given a
/// span of its own magnitude (1 for zero), and no finite value gives 0..1.
pub fn padded_range(values: impl Iterator<Item = f64>, padding: Padding) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let span = if hi > lo {
        hi - lo
    } else if lo != 0.0 {
        lo.abs()
    } else {
        1.0
    };
    (lo - padding.margin * span)..(hi + (padding.margin + padding.headroom) * span)
}

/// A chart's caption, axis labels and ranges.
pub struct Axes<'s> {
    /// Caption above the chart.
    pub title: &'s str,
    /// Label of the x axis.
    pub x_label: &'s str,
    /// Label of the y axis.
    pub y_label: &'s str,
    /// Range of x.
    pub x: Range<f64>,
    /// Range of y.
    pub y: Range<f64>,
}

/// A chart filling `root` (cleared to white): caption, mesh and labelled axes with
/// [`tick_label`] ticks, ready for series.
pub fn chart<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    axes: &Axes,
) -> Result<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>, String> {
    root.fill(&WHITE).map_err(error_text)?;
    let mut chart = ChartBuilder::on(root)
        .caption(axes.title, ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(axes.x.clone(), axes.y.clone())
        .map_err(error_text)?;
    chart
        .configure_mesh()
        .x_desc(axes.x_label)
        .y_desc(axes.y_label)
        .x_label_formatter(&|v| tick_label(*v))
        .y_label_formatter(&|v| tick_label(*v))
        .draw()
        .map_err(error_text)?;
    Ok(chart)
}

/// Draws the legend of the labelled series at `position`, on a white box with a border.
pub fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(error_text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_short_decimals_or_scientific() {
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(0.5), "0.5");
        assert_eq!(tick_label(-24.125), "-24.125");
        assert_eq!(tick_label(30.0), "30");
        assert_eq!(tick_label(1.5e4), "1.50e4");
        assert_eq!(tick_label(2e-3), "2.00e-3");
    }

    #[test]
    fn ranges_hold_the_data_with_their_margins() {
        let r = padded_range([1.0, 3.0, f64::NAN].into_iter(), Padding::margin(0.05));
        assert!(
            (r.start - 0.9).abs() < 1e-12 && (r.end - 3.1).abs() < 1e-12,
            "{r:?}"
        );
        let up = Padding {
            margin: 0.1,
            headroom: 0.5,
        };
        let r = padded_range([0.0, 2.0].into_iter(), up);
        assert!(
            (r.start + 0.2).abs() < 1e-12 && (r.end - 3.2).abs() < 1e-12,
            "{r:?}"
        );
    }

    #[test]
    fn degenerate_data_still_spans_a_range() {
        let r = padded_range([4.0, 4.0].into_iter(), Padding::margin(0.05));
        assert!(r.start < 4.0 && r.end > 4.0 && (r.end - r.start - 0.4).abs() < 1e-12);
        let r = padded_range([0.0].into_iter(), Padding::margin(0.05));
        assert!(r.start < 0.0 && r.end > 0.0);
        assert_eq!(
            padded_range(std::iter::empty(), Padding::margin(0.05)),
            0.0..1.0
        );
    }
}
