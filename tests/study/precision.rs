//! Study 2: f32 (GPU engine) against f64 (CPU engine) on the dense chute flow.

use anyhow::Result;
use chute_cpu::CpuEngine;
use chute_gpu::GpuEngine;
use chute_model::engine::Engine;
use chute_model::geometry::minimum_image;
use chute_model::scene::Scene;
use chute_model::state::State;
use chute_model::testing::PAPER_LENGTH;

use crate::study::common::{bulk_layer, layer_solid_fraction, mean_velocity_x, timed, Mode};

/// What the adapter offers for double precision.
pub struct Adapter {
    /// Name and backend of the adapter the GPU engine runs on.
    pub description: String,
    /// Whether the adapter has `SHADER_F64`.
    pub shader_f64: bool,
}

/// The adapter wgpu picks (as the GPU engine does), if any.
pub fn adapter() -> Option<Adapter> {
    let adapter = chute_gpu::preferred_adapter()?;
    let info = adapter.get_info();
    Some(Adapter {
        description: format!("{} ({:?})", info.name, info.backend),
        shader_f64: adapter.features().contains(wgpu::Features::SHADER_F64),
    })
}

/// One engine's run: divergence samples and time averages.
pub struct Trajectory {
    /// What ran.
    pub label: String,
    /// (time, RMS distance to the CPU f64 reference run in units of l).
    pub divergence: Vec<(f64, f64)>,
    /// Time-averaged mean x velocity.
    pub velocity: f64,
    /// Time-averaged bulk solid fraction.
    pub solid_fraction: f64,
    /// Time-averaged solid fraction in layers l/2 thick from y = 0.
    pub profile: Vec<f64>,
    /// Wall seconds per simulated time unit.
    pub seconds_per_time: f64,
}

/// All results of study 2.
pub struct PrecisionStudy {
    /// The adapter, when there is one.
    pub adapter: Option<Adapter>,
    /// The CPU f64 reference, the CPU run from positions perturbed by 1e-7 l, the GPU run.
    pub runs: Vec<Trajectory>,
    /// Simulated time.
    pub time: f64,
    /// Particles.
    pub particles: usize,
}

/// Layer solid fractions of `state`, layers l/2 thick from y = 0 up to the box top.
fn layer_profile(scene: &Scene, state: &State) -> Vec<f64> {
    let thickness = 0.5 * PAPER_LENGTH;
    let layers = (scene.physics.box_size.y / thickness).ceil() as usize;
    (0..layers)
        .map(|k| {
            let low = k as f64 * thickness;
            layer_solid_fraction(scene, state, low, low + thickness)
        })
        .collect()
}

fn rms_distance(scene: &Scene, a: &State, b: &State) -> f64 {
    let sum: f64 = a
        .positions
        .iter()
        .zip(&b.positions)
        .map(|(p, q)| {
            minimum_image(*p - *q, scene.physics.box_size, scene.physics.periodic).length_squared()
        })
        .sum();
    (sum / a.positions.len() as f64).sqrt() / PAPER_LENGTH
}

/// Steps `engine` over `time` in `samples` blocks, recording each block's state.
fn states_of(
    engine: &mut dyn Engine,
    scene: &Scene,
    time: f64,
    samples: u64,
) -> Result<(Vec<State>, f64)> {
    let per_sample = ((time / samples as f64) / scene.physics.dt).round() as u64;
    let mut states = Vec::new();
    let (result, seconds) = timed(|| -> Result<()> {
        for _ in 0..samples {
            engine.step(per_sample, false)?;
            states.push(engine.state());
        }
        Ok(())
    });
    result?;
    Ok((
        states,
        seconds / ((samples * per_sample) as f64 * scene.physics.dt),
    ))
}

fn summarise(
    label: &str,
    scene: &Scene,
    states: &[State],
    reference: &[State],
    seconds_per_time: f64,
) -> Trajectory {
    let count = states.len() as f64;
    let divergence = states
        .iter()
        .zip(reference)
        .map(|(s, r)| (s.time, rms_distance(scene, s, r)))
        .collect();
    let layers = layer_profile(scene, &states[0]).len();
    let mut profile = vec![0.0; layers];
    let (mut velocity, mut solid_fraction) = (0.0, 0.0);
    for s in states {
        let (low, high) = bulk_layer(scene, s);
        velocity += mean_velocity_x(s) / count;
        solid_fraction += layer_solid_fraction(scene, s, low, high) / count;
        for (p, v) in profile.iter_mut().zip(layer_profile(scene, s)) {
            *p += v / count;
        }
    }
    Trajectory {
        label: label.to_string(),
        divergence,
        velocity,
        solid_fraction,
        profile,
        seconds_per_time,
    }
}

/// Runs study 2 from the spun-up chute `chute`.
pub fn run(mode: Mode, chute: &Scene) -> Result<PrecisionStudy> {
    let time = mode.pick(0.3, 2.0);
    let samples = 40;
    let adapter = adapter();
    let mut cpu = CpuEngine::new(chute)?;
    let (reference, cpu_cost) = states_of(&mut cpu, chute, time, samples)?;
    let mut runs = vec![summarise(
        "CPU f64 (reference)",
        chute,
        &reference,
        &reference,
        cpu_cost,
    )];
    let mut perturbed = chute.clone();
    for (i, p) in perturbed.initial.positions.iter_mut().enumerate() {
        p.y += if i % 2 == 0 { 1e-7 } else { -1e-7 } * PAPER_LENGTH;
    }
    let mut cpu2 = CpuEngine::new(&perturbed)?;
    let (states, cost) = states_of(&mut cpu2, chute, time, samples)?;
    runs.push(summarise(
        "CPU f64, start perturbed by 1e-7 l",
        chute,
        &states,
        &reference,
        cost,
    ));
    eprintln!("  CPU runs done ({cpu_cost:.1} s per time unit)");
    if adapter.is_some() {
        let mut gpu = GpuEngine::new(chute)?;
        let (states, cost) = states_of(&mut gpu, chute, time, samples)?;
        runs.push(summarise(
            &format!("GPU f32 ({})", gpu.device_description()),
            chute,
            &states,
            &reference,
            cost,
        ));
        eprintln!("  GPU run done ({cost:.1} s per time unit)");
    }
    Ok(PrecisionStudy {
        adapter,
        runs,
        time,
        particles: chute.len(),
    })
}
