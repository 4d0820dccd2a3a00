//! Small scenes shared by the integration tests.

#![allow(dead_code)]

/// A small chute scene: `count` particles of aspect ratio `zeta` (length 1/8, the paper's
/// contact law) in a `cell`·l × 32 l × `cell`·l box at `theta` degrees, running `steps`
/// steps, with the output cadence `[output]` given as TOML lines.
pub fn small_scene(
    zeta: f64,
    count: usize,
    cell: f64,
    theta: f64,
    steps: u64,
    output: &str,
) -> String {
    format!(
        r#"seed = 3
inclination_deg = {theta}

[particles]
zeta = {zeta}
length = 0.125
density = 2500.0
count = {count}

[contact]
k_n_factor = 2e5
e_n = 0.88
mu = 0.5

[box]
size_in_lengths = [{cell}, 32.0, {cell}]

[run]
steps = {steps}
backend = "cpu"

[output]
{output}
"#
    )
}

use std::path::Path;

use chute_sim::config::{RunConfig, RunLength};
use chute_sim::run::{make_engine, run, RunOptions, RunSummary};
use chute_sim::setup;

/// Runs scene `text` (with an optional run-length override) on the scene's backend into
/// `out`, without a base cache, as `chute-sim run` would.
pub fn run_text(text: &str, length: Option<RunLength>, out: &Path) -> RunSummary {
    let cfg = RunConfig::parse("test.toml", text, length).expect("scene");
    let base = setup::base_spheres(&cfg, None).expect("base");
    let initial = setup::insert_particles(&cfg, &base);
    let scene = setup::scene_from(&cfg, base, initial).expect("scene");
    let mut engine = make_engine(cfg.backend, &scene).expect("engine");
    let mut opts = RunOptions::new(out, RunConfig::stored_text(text, length));
    opts.warnings = false;
    run(&cfg, &scene, engine.as_mut(), &opts).expect("run")
}
