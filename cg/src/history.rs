//! `chute-cg history`: the time series of a run from its `/energy` channel, as a table and a
//! plot: kinetic energy per particle and mean v_x against time, with the steady window the
//! run recorded (its `RunEnd` statistics) shaded and the regime verdict in the title.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use chute_formats::parts::{first_part_path, part_path};
use chute_formats::{EnergySample, Regime, RunEnd, TrajectoryReader};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::Serialize;

use crate::error::CgError;
use crate::file_commit::{commit_figure, partial_path, write_file};
use crate::plot::PixelMap;
use chute_plot::{error_text, legend, padded_range, tick_label, Padding};

/// Name of the time-series table.
pub const HISTORY_CSV: &str = "history.csv";
/// Name of the verdict and regime statistics file.
pub const REGIME_JSON: &str = "regime.json";
/// Fill of the shaded steady window.
pub const WINDOW_SHADE: RGBColor = RGBColor(205, 225, 250);

const SIZE: (u32, u32) = (1000, 800);
/// Margin of the axes around the series: 5 % of their span each side.
const MARGIN: Padding = Padding::margin(0.05);
const TITLE_STRIP: u32 = 64;

/// The regime of a run: recorded by `chute-sim` or, without an end record, estimated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    /// The regime.
    pub regime: Regime,
    /// One line explaining it.
    pub detail: String,
    /// True when chute-cg estimated it from the energy series (no end record).
    pub estimated: bool,
}

/// The energy channel of one file with its end record.
#[derive(Debug, Clone, PartialEq)]
pub struct History {
    /// The run's first file read (its first part, or the part given where earlier ones
    /// are missing).
    pub path: PathBuf,
    /// Every part read, in order.
    pub parts: Vec<PathBuf>,
    /// Every energy sample, in time order.
    pub samples: Vec<EnergySample>,
    /// Flowing particles N_p (the per-particle energies divide by it).
    pub particles: usize,
    /// The end record of the last part, absent in a killed run.
    pub end: Option<RunEnd>,
    /// The regime verdict.
    pub verdict: Verdict,
}

/// What [`write_history`] wrote and where its panels lie in `history.png`.
#[derive(Debug, Clone, PartialEq)]
pub struct HistoryOutput {
    /// Files written.
    pub files: Vec<PathBuf>,
    /// The shaded window [t_start, t_end], when the file records one.
    pub shaded: Option<[f64; 2]>,
    /// The kinetic-energy panel of the PNG (chart x = t); `None` when plots were skipped.
    pub energy_panel: Option<PixelMap>,
    /// The mean-velocity panel of the PNG.
    pub velocity_panel: Option<PixelMap>,
    /// Why the plots were not drawn (no usable font), if they were not.
    pub skipped: Option<String>,
}

impl History {
    /// Reads the energy samples and the end record of the run `path` is a part of: every
    /// part beside it (see [`run_parts`]), the samples in time order each once, the end
    /// record and the verdict of the last part.
    pub fn read(path: &Path) -> Result<History, CgError> {
        let parts = run_parts(path)?;
        let samples = crate::plateau::run_energy(&parts)?;
        let (first_path, first) = &parts[0];
        let (_, last) = &parts[parts.len() - 1];
        if samples.is_empty() {
            return Err(CgError::input(
                first_path.display().to_string(),
                "the run has no /energy samples, so there is no history to draw",
            ));
        }
        let particles = first.header().particle_species.len();
        if particles == 0 {
            return Err(CgError::input(
                first_path.display().to_string(),
                "the header lists no flowing particles",
            ));
        }
        let end = last.run_end()?;
        let verdict = match &end {
            Some(e) => Verdict {
                regime: e.regime,
                detail: e.regime_detail.clone(),
                estimated: false,
            },
            None => {
                let v = chute_regime::summary::estimated_verdict(first.header(), &samples);
                Verdict {
                    regime: v.regime,
                    detail: v.detail,
                    estimated: true,
                }
            }
        };
        Ok(History {
            path: first_path.clone(),
            parts: parts.into_iter().map(|(p, _)| p).collect(),
            samples,
            particles,
            end,
            verdict,
        })
    }

    /// The steady (averaging) window the run recorded, if any.
    pub fn steady_window(&self) -> Option<[f64; 2]> {
        self.end
            .as_ref()
            .and_then(|e| e.statistics.as_ref())
            .and_then(|s| s.averaging_window)
    }

    /// The table: one row per energy sample; energies per flowing particle; an empty cell
    /// where the file has no base traction; `in_steady_window` 1 inside the recorded window.
    pub fn csv(&self) -> String {
        let mut out = String::from(
            "t [T],step,ke_translational_per_particle [M L^2 T^-2],ke_rotational_per_particle [M L^2 T^-2],ke_per_particle [M L^2 T^-2],mean_v_x [L T^-1],base_traction_x [M L T^-2],base_traction_y [M L T^-2],base_traction_z [M L T^-2],in_steady_window\n",
        );
        let n = self.particles as f64;
        let window = self.steady_window();
        for s in &self.samples {
            let _ = write!(
                out,
                "{:e},{},{:e},{:e},{:e},{:e},",
                s.time,
                s.step,
                s.translational / n,
                s.rotational / n,
                (s.translational + s.rotational) / n,
                s.mean_velocity_x
            );
            match s.base_traction {
                Some(f) => {
                    let _ = write!(out, "{:e},{:e},{:e},", f[0], f[1], f[2]);
                }
                None => out.push_str(",,,"),
            }
            let inside = window.is_some_and(|[a, b]| (a..=b).contains(&s.time));
            out.push_str(if inside { "1\n" } else { "0\n" });
        }
        out
    }

    /// The first title line of the plot: file and verdict.
    pub fn title(&self) -> String {
        let name = self.path.file_name().map_or_else(
            || self.path.display().to_string(),
            |n| n.to_string_lossy().into(),
        );
        let source = if self.verdict.estimated {
            "estimated by chute-cg: the run has no end record"
        } else {
            "verdict of chute-sim"
        };
        let parts = match self.parts.len() {
            1 => String::new(),
            n => format!(" and {} later part{}", n - 1, if n > 2 { "s" } else { "" }),
        };
        format!("{name}{parts}: {:?} ({source})", self.verdict.regime)
    }
}

/// The parts of the run `path` belongs to, opened, in order: part 0, 1, 2, … beside it
/// (`chute_formats::parts`) while each exists and holds the next part of the same run;
/// from `path` itself where an earlier part is missing or belongs to another run.
pub fn run_parts(path: &Path) -> Result<Vec<(PathBuf, TrajectoryReader)>, CgError> {
    let given = TrajectoryReader::open(path)?;
    let (run_id, given_part) = (given.header().run_id, given.header().part);
    let first = first_part_path(path);
    let continues = |reader: &TrajectoryReader, k: u32| {
        reader.header().run_id == run_id && reader.header().part == k
    };
    let mut parts = Vec::new();
    for k in 0..given_part {
        let p = part_path(&first, k);
        match p.exists().then(|| TrajectoryReader::open(&p)).transpose()? {
            Some(reader) if continues(&reader, k) => parts.push((p, reader)),
            _ => {
                parts.clear();
                break;
            }
        }
    }
    parts.push((path.to_path_buf(), given));
    for k in given_part + 1.. {
        let p = part_path(&first, k);
        if !p.exists() {
            break;
        }
        let reader = TrajectoryReader::open(&p)?;
        if !continues(&reader, k) {
            break;
        }
        parts.push((p, reader));
    }
    Ok(parts)
}

/// The verdict and the run's end record, as `regime.json` holds them.
#[derive(Serialize)]
struct RegimeFile<'a> {
    file: String,
    parts: Vec<String>,
    verdict: &'a Verdict,
    steady_window: Option<[f64; 2]>,
    end: &'a Option<RunEnd>,
}

/// A line series of the plot.
struct Curve {
    label: String,
    points: Vec<(f64, f64)>,
    colour: RGBColor,
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    curves: &[Curve],
    y_label: &str,
    window: Option<[f64; 2]>,
    t_range: std::ops::Range<f64>,
) -> Result<PixelMap, String> {
    let y_range = padded_range(
        curves.iter().flat_map(|c| c.points.iter().map(|p| p.1)),
        MARGIN,
    );
    let mut chart = ChartBuilder::on(area)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(t_range.clone(), y_range.clone())
        .map_err(error_text)?;
    chart
        .configure_mesh()
        .x_desc("t [T]")
        .y_desc(y_label)
        .x_label_formatter(&|v| tick_label(*v))
        .y_label_formatter(&|v| tick_label(*v))
        .draw()
        .map_err(error_text)?;
    if let Some([a, b]) = window {
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(a, y_range.start), (b, y_range.end)],
                WINDOW_SHADE.filled(),
            )))
            .map_err(error_text)?
            .label(format!("steady window t = {a:.2} .. {b:.2}"))
            .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], WINDOW_SHADE.filled()));
    }
    for c in curves {
        let colour = c.colour;
        chart
            .draw_series(LineSeries::new(
                c.points.iter().copied(),
                colour.stroke_width(2),
            ))
            .map_err(error_text)?
            .label(c.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    let (px, py) = chart.plotting_area().get_pixel_range();
    Ok(PixelMap {
        x_pixels: (px.start, px.end),
        y_pixels: (py.start, py.end),
        x_range: (t_range.start, t_range.end),
        y_range: (y_range.start, y_range.end),
    })
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    history: &History,
) -> Result<(PixelMap, PixelMap), String> {
    root.fill(&WHITE).map_err(error_text)?;
    let (title, panels) = root.split_vertically(TITLE_STRIP);
    title
        .draw_text(
            &history.title(),
            &("sans-serif", 22).into_font().color(&BLACK),
            (20, 8),
        )
        .map_err(error_text)?;
    let mut detail = history.verdict.detail.clone();
    if detail.chars().count() > 130 {
        detail = detail.chars().take(127).collect::<String>() + "...";
    }
    title
        .draw_text(
            &detail,
            &("sans-serif", 15).into_font().color(&BLACK),
            (20, 38),
        )
        .map_err(error_text)?;
    let (top, bottom) = panels.split_vertically(panels.dim_in_pixel().1 / 2);
    let n = history.particles as f64;
    let series = |f: &dyn Fn(&EnergySample) -> f64| -> Vec<(f64, f64)> {
        history.samples.iter().map(|s| (s.time, f(s))).collect()
    };
    let t_range = padded_range(history.samples.iter().map(|s| s.time), MARGIN);
    let window = history.steady_window();
    let energy = [
        Curve {
            label: "translational".into(),
            points: series(&|s| s.translational / n),
            colour: RGBColor(31, 119, 180),
        },
        Curve {
            label: "rotational".into(),
            points: series(&|s| s.rotational / n),
            colour: RGBColor(255, 127, 14),
        },
        Curve {
            label: "total".into(),
            points: series(&|s| (s.translational + s.rotational) / n),
            colour: BLACK,
        },
    ];
    let energy_panel = draw_panel(
        &top,
        &energy,
        "kinetic energy per particle [M L^2 T^-2]",
        window,
        t_range.clone(),
    )?;
    let mut velocity = vec![Curve {
        label: "mean v_x".into(),
        points: series(&|s| s.mean_velocity_x),
        colour: RGBColor(44, 160, 44),
    }];
    velocity.extend(approach_curve(history));
    let velocity_panel = draw_panel(&bottom, &velocity, "mean v_x [L T^-1]", window, t_range)?;
    root.present().map_err(error_text)?;
    Ok((energy_panel, velocity_panel))
}

/// The fitted approach v∞ − A e^(−(t − t₀)/T) of a run judged relaxing, over the span it
/// was fitted to, and its plateau v∞ on to the end.
fn approach_curve(history: &History) -> Option<Curve> {
    let fit = history
        .end
        .as_ref()?
        .statistics
        .as_ref()?
        .plateau?
        .approach?;
    let t_end = history.samples.last()?.time;
    let points = (0..=200)
        .map(|k| {
            let t = fit.origin + (t_end - fit.origin) * k as f64 / 200.0;
            let v =
                fit.plateau.value - fit.amplitude * (-(t - fit.origin) / fit.relaxation_time).exp();
            (t, v)
        })
        .collect();
    Some(Curve {
        label: format!(
            "fit v∞ − A e^(−t/T): v∞ = {:.3} ± {:.3}, T = {:.1}",
            fit.plateau.value, fit.plateau.error, fit.relaxation_time
        ),
        points,
        colour: RGBColor(214, 39, 40),
    })
}

/// Writes `history.csv`, `regime.json` and `history.png`/`.svg` of `path` into `dir`
/// (created if needed). Plots that cannot be drawn (no usable font) are reported in
/// [`HistoryOutput::skipped`]; the tables are still written.
pub fn write_history(path: &Path, dir: &Path) -> Result<HistoryOutput, CgError> {
    let history = History::read(path)?;
    std::fs::create_dir_all(dir).map_err(|e| CgError::output(dir, e))?;
    let csv = dir.join(HISTORY_CSV);
    write_file(&csv, &history.csv())?;
    let json = dir.join(REGIME_JSON);
    let regime = RegimeFile {
        file: path.display().to_string(),
        parts: history
            .parts
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
        verdict: &history.verdict,
        steady_window: history.steady_window(),
        end: &history.end,
    };
    let text = serde_json::to_string_pretty(&regime).map_err(|e| CgError::output(&json, e))?;
    write_file(&json, &text)?;
    let mut files = vec![csv, json];
    let png = dir.join("history.png");
    let svg = dir.join("history.svg");
    let (png_partial, svg_partial) = (partial_path(&png), partial_path(&svg));
    let drawn = draw(
        BitMapBackend::new(&png_partial, SIZE).into_drawing_area(),
        &history,
    )
    .and_then(|panels| {
        draw(
            SVGBackend::new(&svg_partial, SIZE).into_drawing_area(),
            &history,
        )
        .map(|_| panels)
    });
    let kept = commit_figure(drawn.as_ref().map(|_| ()).map_err(Clone::clone), png, svg);
    let skipped = match kept {
        Ok(plots) => {
            files.extend(plots);
            None
        }
        Err(message) => Some(format!("history plot skipped: {message}")),
    };
    let panels = drawn.ok();
    Ok(HistoryOutput {
        files,
        shaded: history.steady_window(),
        energy_panel: panels.map(|p| p.0),
        velocity_panel: panels.map(|p| p.1),
        skipped,
    })
}
