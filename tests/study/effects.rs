//! The cost per step of each physical effect, switched on one at a time.

use anyhow::Result;
use chute_cpu::CpuEngine;
use chute_gpu::GpuEngine;
use chute_model::engine::Engine;
use chute_model::plan::Effects;
use chute_model::scene::Scene;
use chute_model::testing::paper_law;

use crate::study::common::{timed, Mode};

/// One configuration's cost on one engine.
pub struct EffectRow {
    /// What is switched on.
    pub label: String,
    /// The engine's active effects.
    pub effects: String,
    /// Backend.
    pub backend: String,
    /// Flowing particles.
    pub particles: usize,
    /// Wall microseconds per step.
    pub micros_per_step: f64,
}

/// All results of the effects' costs.
pub struct EffectsStudy {
    /// Rows, CPU first.
    pub rows: Vec<EffectRow>,
    /// Steps timed per row.
    pub steps: u64,
}

fn with_law(scene: &Scene, e_n: f64, mu: f64) -> Scene {
    let mut s = scene.clone();
    s.physics.contact = paper_law(s.physics.shapes[0].mass(), e_n, mu);
    s.physics.dt = s.physics.contact_time() / 50.0;
    s
}

fn time_engine(engine: &mut dyn Engine, steps: u64, record_every_step: bool) -> Result<f64> {
    // A short warm-up so that first-call costs (pipeline creation, list growth) are excluded.
    engine.step(20, false)?;
    let (result, seconds) = timed(|| -> Result<()> {
        if record_every_step {
            for _ in 0..steps {
                engine.step(1, true)?;
                engine.contacts();
            }
        } else {
            engine.step(steps, false)?;
        }
        Ok(())
    });
    result?;
    Ok(seconds * 1e6 / steps as f64)
}

/// Runs the effects on the plateau states of the near-sphere chute `spheres` (ζ = 1.01) and
/// the rod chute `rods` (ζ = 1.5), on the CPU engine and, when `gpu`, on the GPU engine.
pub fn run(mode: Mode, spheres: &Scene, rods: &Scene, gpu: bool) -> Result<EffectsStudy> {
    let steps = mode.pick(1000, 4000);
    let configurations: Vec<(&str, Scene, bool)> = vec![
        (
            "near-spheres ζ = 1.01, elastic, frictionless",
            with_law(spheres, 1.0, 0.0),
            false,
        ),
        (
            "+ damping (e_n = 0.88)",
            with_law(spheres, 0.88, 0.0),
            false,
        ),
        (
            "+ friction μ = 0.5 (and rotation)",
            with_law(spheres, 0.88, 0.5),
            false,
        ),
        (
            "rods ζ = 1.5, damped, frictionless",
            with_law(rods, 0.88, 0.0),
            false,
        ),
        (
            "rods ζ = 1.5, damped, friction",
            with_law(rods, 0.88, 0.5),
            false,
        ),
        (
            "+ contact recording every step",
            with_law(rods, 0.88, 0.5),
            true,
        ),
    ];
    let mut rows = Vec::new();
    for backend in ["cpu", "gpu"] {
        if backend == "gpu" && !gpu {
            continue;
        }
        for (label, scene, record) in &configurations {
            let mut engine: Box<dyn Engine> = if backend == "cpu" {
                Box::new(CpuEngine::new(scene)?)
            } else {
                Box::new(GpuEngine::new(scene)?)
            };
            let micros = time_engine(engine.as_mut(), steps, *record)?;
            eprintln!("  {backend} {label}: {micros:.1} µs/step");
            rows.push(EffectRow {
                label: label.to_string(),
                effects: Effects::of(scene).names().join(", "),
                backend: backend.to_string(),
                particles: scene.len(),
                micros_per_step: micros,
            });
        }
    }
    Ok(EffectsStudy { rows, steps })
}
