//! The neighbour-list skin against rebuild frequency and cost on a plateau state, with every
//! contact checked against brute force (the skin's effect on the flow itself is a setting of
//! [`crate::study::plateau`]).

use anyhow::Result;
use chute_cpu::CpuEngine;
use chute_model::engine::Engine;
use chute_model::scene::Scene;
use chute_model::testing::PAPER_LENGTH;

use crate::study::common::{brute_force_contacts, listed_contacts, timed, Mode};

/// The skins studied, in units of l.
pub const SKINS: [f64; 4] = [0.05, 0.1, 0.2, 0.4];

/// One skin's result.
pub struct SkinRow {
    /// Skin in units of l.
    pub skin: f64,
    /// Neighbour-list builds per 1000 steps.
    pub rebuilds_per_1000: f64,
    /// Wall microseconds per step.
    pub micros_per_step: f64,
    /// Contacts found by brute force but missing from the engine's records.
    pub missed: usize,
    /// Contacts in the engine's records that brute force does not find.
    pub spurious: usize,
    /// Contacts checked.
    pub checked: usize,
    /// Mean particle pairs in the list at the end.
    pub listed_pairs: usize,
}

/// All results of the skin check.
pub struct SkinStudy {
    /// One row per skin.
    pub rows: Vec<SkinRow>,
    /// Steps per skin.
    pub steps: u64,
    /// Steps between brute-force checks.
    pub check_every: u64,
    /// Particles.
    pub particles: usize,
}

/// Runs the skin check from the plateau state `chute` on the CPU engine.
pub fn run(mode: Mode, chute: &Scene) -> Result<SkinStudy> {
    let steps = mode.pick(4000, 20000);
    let check_every = 20;
    let mut rows = Vec::new();
    for &skin in &SKINS {
        let mut scene = chute.clone();
        scene.physics.skin = skin * PAPER_LENGTH;
        let mut engine = CpuEngine::new(&scene)?;
        let builds0 = engine.neighbour_builds();
        let (mut missed, mut spurious, mut checked, mut seconds) = (0, 0, 0, 0.0);
        for _ in 0..steps / check_every {
            let (result, dt) = timed(|| engine.step(check_every, true));
            result?;
            seconds += dt;
            let state = engine.state();
            let reference = brute_force_contacts(&scene, &state);
            let listed = listed_contacts(&engine.contacts());
            missed += reference.difference(&listed).count();
            spurious += listed.difference(&reference).count();
            checked += reference.len();
        }
        let row = SkinRow {
            skin,
            rebuilds_per_1000: (engine.neighbour_builds() - builds0) as f64 * 1000.0 / steps as f64,
            micros_per_step: seconds * 1e6 / steps as f64,
            missed,
            spurious,
            checked,
            listed_pairs: engine.neighbour_pairs().0,
        };
        eprintln!(
            "  skin {skin} l: {:.1} rebuilds/1000 steps, {:.1} µs/step, missed {missed}",
            row.rebuilds_per_1000, row.micros_per_step
        );
        rows.push(row);
    }
    Ok(SkinStudy {
        rows,
        steps,
        check_every,
        particles: chute.len(),
    })
}
