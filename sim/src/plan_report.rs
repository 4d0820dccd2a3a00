//! `chute-sim plan`: what a scene would run, costs and produces, without running it.

use chute_model::plan::{Effects, Plan};
use chute_model::scene::Scene;
use serde::Serialize;

use crate::config::{Backend, BaseKind, RunConfig};
use crate::estimate::{estimate_output, OutputEstimate, CONTACTS_PER_PARTICLE};
use crate::limits::{Footprint, Limits};

/// The report `plan` prints (and writes as `--json`).
#[derive(Debug, Clone, Serialize)]
pub struct PlanReport {
    /// Derived quantities, one line each.
    pub scene: Vec<String>,
    /// Active effects.
    pub effects: Vec<String>,
    /// Backend: the engine's, or the one asked for when no engine was built.
    pub backend: Backend,
    /// Buffers with sizes in bytes (empty when the engine could not be built).
    pub buffers: Vec<(String, u64)>,
    /// Sum of the buffers.
    pub engine_bytes: u64,
    /// Stages run per step.
    pub stages: Vec<String>,
    /// Time step.
    pub dt: f64,
    /// Contact time.
    pub contact_time: f64,
    /// Steps.
    pub steps: u64,
    /// Expected output.
    pub output: OutputEstimate,
    /// Memory and output against the limits, from the scene alone.
    pub footprint: Footprint,
    /// The limits checked.
    pub limits: Limits,
}

/// The report for `cfg`; `scene` is the built scene and `plan` the engine's, when they
/// were made (without them the effects and counts come from the configuration).
pub fn report(
    cfg: &RunConfig,
    scene: Option<&Scene>,
    plan: Option<&Plan>,
    backend: Backend,
    limits: Limits,
) -> PlanReport {
    let effects = match (plan, scene) {
        (Some(p), _) => p.effects,
        (None, Some(scene)) => Effects::of(scene),
        (None, None) => Effects::of_physics(&cfg.physics, cfg.base.kind != BaseKind::None),
    };
    let particles = scene.map_or(cfg.count, Scene::len) as u64;
    PlanReport {
        scene: cfg.describe(),
        effects: effects.names().iter().map(|s| s.to_string()).collect(),
        backend,
        buffers: plan
            .map(|p| {
                p.buffers
                    .iter()
                    .map(|b| (b.name.clone(), b.bytes))
                    .collect()
            })
            .unwrap_or_default(),
        engine_bytes: plan.map(Plan::total_bytes).unwrap_or(0),
        stages: plan.map(|p| p.stages.clone()).unwrap_or_default(),
        dt: cfg.physics.dt,
        contact_time: cfg.physics.contact_time(),
        steps: cfg.steps,
        output: estimate_output(cfg, particles),
        footprint: Footprint::of(cfg, true),
        limits,
    }
}

impl PlanReport {
    /// Human-readable lines.
    pub fn lines(&self) -> Vec<String> {
        let mb = |b: u64| b as f64 / 1e6;
        let mut v = self.scene.clone();
        v.push(format!("backend: {}", self.backend));
        v.push(format!("effects: {}", self.effects.join(", ")));
        if !self.stages.is_empty() {
            v.push(format!("stages per step: {}", self.stages.join(" → ")));
        }
        for (name, bytes) in &self.buffers {
            v.push(format!("  buffer {name}: {:.3} MB", mb(*bytes)));
        }
        if self.buffers.is_empty() {
            // No engine was built (a large or uncached scene): the estimate, not 0 MB.
            v.push(self.estimated_engine_memory(self.backend));
        } else {
            v.push(format!("engine memory: {:.3} MB", mb(self.engine_bytes)));
        }
        let o = &self.output;
        v.push(format!(
            "output (uncompressed): {} particle frames × {:.3} MB, {} contact frames × {:.3} MB (at {CONTACTS_PER_PARTICLE} contacts per particle), {} checkpoints × {:.3} MB, {} energy samples: {:.1} MB in all",
            o.particle_frames,
            mb(o.particle_frame_bytes),
            o.contact_frames,
            mb(o.contact_frame_bytes),
            o.checkpoints,
            mb(o.checkpoint_bytes),
            o.energy_samples,
            mb(o.total_bytes)
        ));
        v.push(self.footprint.describe(self.backend, &self.limits));
        v
    }

    /// The engine-memory line of a scene whose engine was not built: the footprint's
    /// estimate, and that of the engine settling the base first where there is one.
    fn estimated_engine_memory(&self, backend: Backend) -> String {
        let f = &self.footprint;
        let settling = if f.settling_bytes > 0.0 {
            format!(
                "; the base settles first in the CPU engine, about {:.1} MB for its slab of about {:.0} spheres",
                f.settling_bytes / 1e6,
                f.settling
            )
        } else {
            String::new()
        };
        format!(
            "engine memory: about {:.1} MB at its peak, estimated from the scene (the engine was not built){settling}",
            f.memory(backend) / 1e6
        )
    }
}
