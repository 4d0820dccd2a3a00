//! The height distribution of the slab base (model.md §2): builds it for the default scene's box
//! and for the paper's 16l × 16l box, prints the settling time, the count, the height span
//! and the largest overlaps, and draws the histogram of the kept centres' heights as
//! `docs/sim/base-heights.{png,svg}`.
//!
//! `cargo run --release -p chute-sim --example base_heights [OUT_DIR]`

use std::path::{Path, PathBuf};
use std::time::Instant;

use chute_sim::config::slab_base_count;
use chute_sim::config::{BaseKind, BaseSpec, RunConfig};
use chute_sim::setup::{largest_base_overlap, make_base};
use plotters::coord::Shift;
use plotters::prelude::*;

/// Histogram bin width, in diameters.
const BIN: f64 = 0.05;
const SIZE: (u32, u32) = (1100, 520);

/// One built base: its label and the kept heights in diameters above the wall.
struct Panel {
    label: String,
    heights: Vec<f64>,
}

fn scene_box(rel: &str) -> RunConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenes")
        .join(rel);
    let text = std::fs::read_to_string(&path).expect("scene file");
    RunConfig::parse(&path.display().to_string(), &text, None).expect("scene")
}

/// The default slab base of a scene's box and base radius, built without the cache.
fn slab_of(cfg: &RunConfig, name: &str) -> Panel {
    let spec = BaseSpec {
        kind: BaseKind::Slab,
        radius: cfg.base.radius,
        coverage: 0.0,
        count: slab_base_count(cfg.base.radius, cfg.physics.box_size).expect("a countable base"),
        cut_height: None,
        seed: cfg.base.seed,
    };
    let started = Instant::now();
    let base = make_base(&spec, &cfg.physics).expect("slab base");
    let seconds = started.elapsed().as_secs_f64();
    let d = 2.0 * spec.radius;
    let heights: Vec<f64> = base.iter().map(|b| b.centre.y / d).collect();
    let (lo, hi) = heights
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &h| {
            (a.min(h), b.max(h))
        });
    let mean = heights.iter().sum::<f64>() / heights.len() as f64;
    // Touching the wall: centres within the contact overlaps of y = R.
    let on_wall = heights.iter().filter(|&&h| h < 0.52).count();
    let pair_overlap = largest_base_overlap(&base, spec.radius, &cfg.physics).max(0.0);
    let (lx, lz) = (cfg.physics.box_size.x / d, cfg.physics.box_size.z / d);
    println!(
        "{name}: {lx} d × {lz} d, {} spheres ({:.4} per d²), built in {seconds:.2} s; \
         centres at {lo:.3}–{hi:.3} d (span {:.3} d, mean {mean:.3} d), {on_wall} on the wall; \
         largest pair overlap {:.2e} d, wall overlap {:.2e} d",
        base.len(),
        base.len() as f64 / (lx * lz),
        hi - lo,
        pair_overlap / d,
        0.5 - lo,
    );
    Panel {
        label: format!("{name}: {lx} d × {lz} d, N_b = {}", base.len()),
        heights,
    }
}

/// Bins centred on multiples of `BIN`, so that the wall layer (centres at y ≈ R, a little
/// below it where the wall is compressed) falls in one bin around 0.5.
fn bins(heights: &[f64]) -> Vec<(f64, f64)> {
    let n = (2.0 / BIN).round() as usize;
    let mut counts = vec![0usize; n];
    for &h in heights {
        counts[((h / BIN + 0.5) as usize).min(n - 1)] += 1;
    }
    // Fraction of the spheres per unit height (in diameters), so the panels compare.
    let norm = 1.0 / (heights.len() as f64 * BIN);
    counts
        .iter()
        .enumerate()
        .map(|(k, &c)| ((k as f64 - 0.5) * BIN, c as f64 * norm))
        .collect()
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, panels: &[Panel]) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((1, panels.len()));
    let top = panels
        .iter()
        .flat_map(|p| bins(&p.heights))
        .map(|b| b.1)
        .fold(0.0, f64::max)
        * 1.1;
    for (area, panel) in areas.iter().zip(panels) {
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.label, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..1.5, 0.0..top)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("centre height y / (2R)")
            .y_desc("fraction of the spheres per diameter of height")
            .draw()
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(
                bins(&panel.heights)
                    .into_iter()
                    .map(|(x, f)| Rectangle::new([(x, 0.0), (x + BIN, f)], BLUE.mix(0.6).filled())),
            )
            .map_err(|e| e.to_string())?;
        // The height y = R of a sphere touching the wall.
        chart
            .draw_series(LineSeries::new([(0.5, 0.0), (0.5, top)], BLACK))
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

fn main() {
    let dir = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/sim"));
    std::fs::create_dir_all(&dir).expect("output folder");
    let panels = [
        slab_of(&scene_box("default.toml"), "default scene box"),
        slab_of(&scene_box("table1/zeta-1.5.toml"), "paper box 16l × 16l"),
    ];
    let png = dir.join("base-heights.png");
    let svg = dir.join("base-heights.svg");
    draw(BitMapBackend::new(&png, SIZE).into_drawing_area(), &panels).expect("png");
    draw(SVGBackend::new(&svg, SIZE).into_drawing_area(), &panels).expect("svg");
    println!("wrote {} and {}", png.display(), svg.display());
}
