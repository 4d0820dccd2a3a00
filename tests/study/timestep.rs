//! The closed-form cases of the time step Δt = t_c/k: the restitution of binary collisions
//! and the energy drift of an elastic packing (the plateau flows' Δt is a setting of
//! [`crate::study::plateau`]).

use anyhow::Result;
use chute_cpu::CpuEngine;
use chute_model::engine::Engine;
use chute_model::scene::Scene;
use chute_model::testing::{dense_packing, paper_law, two_particles, Placement, PAPER_LENGTH};
use glam::DVec3;

use crate::study::common::{mechanical_energy, timed, Mode};

/// The divisors k of Δt = t_c/k studied.
pub const DIVISORS: [f64; 5] = [10.0, 25.0, 50.0, 100.0, 200.0];

/// e_n of the contact law of the binary collisions: what their measured e is compared with.
pub const NORMAL_RESTITUTION: f64 = 0.88;

/// Restitution of one head-on binary collision at Δt = t_c/k.
#[derive(Debug, Clone)]
pub struct Restitution {
    /// k.
    pub divisor: f64,
    /// Measured e of two spheres (ζ = 1).
    pub spheres: f64,
    /// Measured e of two parallel rods (ζ = 2) hitting broadside.
    pub rods: f64,
}

impl Restitution {
    /// The worse of the two relative errors |e/e_n − 1| (the continuous-time linear
    /// spring-dashpot gives e_n exactly, so all of it is the time step's).
    pub fn error(&self) -> f64 {
        ((self.spheres / NORMAL_RESTITUTION - 1.0).abs())
            .max((self.rods / NORMAL_RESTITUTION - 1.0).abs())
    }
}

/// Energy drift of an elastic frictionless rod packing at Δt = t_c/k.
#[derive(Debug, Clone)]
pub struct Drift {
    /// k.
    pub divisor: f64,
    /// |E(T) − E(0)| / ⟨K⟩, scaled to 1000 t_c.
    pub drift_per_1000_tc: f64,
    /// max_t |E(t) − E(0)| / ⟨K⟩ over the run.
    pub max_excursion: f64,
    /// Wall seconds per simulated time unit.
    pub seconds_per_time: f64,
}

/// The closed-form cases at every divisor.
pub struct TimeStepStudy {
    /// Binary collisions.
    pub restitution: Vec<Restitution>,
    /// Elastic packing.
    pub drift: Vec<Drift>,
    /// Particles of the packing.
    pub packing_particles: usize,
    /// Simulated time of the packing runs, in t_c.
    pub packing_contact_times: f64,
}

/// Coefficient of restitution of the collision of two particles of aspect ratio ζ, axes
/// along z, approaching along x at relative speed 0.2 sqrt(g l) from a gap of 1% of r.
fn restitution(zeta: f64, divisor: f64) -> Result<f64> {
    let speed = 0.1 * PAPER_LENGTH.sqrt();
    let r = chute_model::testing::paper_shape(zeta).radius;
    let centre = DVec3::splat(10.0 * PAPER_LENGTH);
    let gap = 0.01 * r;
    let offset = DVec3::new(r + 0.5 * gap, 0.0, 0.0);
    let mut scene = two_particles(
        zeta,
        zeta,
        NORMAL_RESTITUTION,
        0.0,
        Placement::at(centre - offset, DVec3::Z).moving(DVec3::new(speed, 0.0, 0.0)),
        Placement::at(centre + offset, DVec3::Z).moving(DVec3::new(-speed, 0.0, 0.0)),
    );
    scene.physics.dt = scene.physics.contact_time() / divisor;
    let mut engine = CpuEngine::new(&scene)?;
    // Approach plus three contact times: the pair has separated by then.
    let duration = gap / (2.0 * speed) + 3.0 * scene.physics.contact_time();
    engine.step((duration / scene.physics.dt).ceil() as u64, false)?;
    let v = engine.state().velocities;
    Ok((v[1].x - v[0].x) / (2.0 * speed))
}

/// The elastic (e_n = 1) frictionless packing of ζ = 1.5 rods under vertical gravity (so
/// that the potential energy is single-valued across the periodic seams).
fn elastic_packing(n: usize, divisor: f64) -> Scene {
    let mut scene = dense_packing(n, 1.5, false, 11);
    scene.physics.contact = paper_law(scene.physics.shapes[0].mass(), 1.0, 0.0);
    scene.physics.gravity = DVec3::new(0.0, -1.0, 0.0);
    scene.physics.dt = scene.physics.contact_time() / divisor;
    scene
}

fn drift(n: usize, contact_times: f64, divisor: f64) -> Result<Drift> {
    let scene = elastic_packing(n, divisor);
    let t_c = scene.physics.contact_time();
    let samples = 50u64;
    let per_sample = ((contact_times * t_c / samples as f64) / scene.physics.dt).round() as u64;
    let mut engine = CpuEngine::new(&scene)?;
    engine.step(1, true)?;
    let e0 = mechanical_energy(&mut engine, &scene);
    let mut energies = Vec::new();
    let mut kinetic = 0.0;
    let (result, seconds) = timed(|| -> Result<()> {
        for _ in 0..samples {
            engine.step(per_sample, true)?;
            energies.push(mechanical_energy(&mut engine, &scene));
            let (tr, rot) = engine.kinetic_energy();
            kinetic += (tr + rot) / samples as f64;
        }
        Ok(())
    });
    result?;
    let simulated = (samples * per_sample) as f64 * scene.physics.dt;
    let end = *energies.last().expect("samples");
    let max_excursion = energies.iter().map(|e| (e - e0).abs()).fold(0.0, f64::max);
    Ok(Drift {
        divisor,
        drift_per_1000_tc: (end - e0).abs() / kinetic * (1000.0 * t_c / simulated),
        max_excursion: max_excursion / kinetic,
        seconds_per_time: seconds / simulated,
    })
}

/// Runs the closed-form cases at every divisor.
pub fn run(mode: Mode) -> Result<TimeStepStudy> {
    let mut restitution_rows = Vec::new();
    for &k in &DIVISORS {
        let (spheres, rods) = (restitution(1.0, k)?, restitution(2.0, k)?);
        eprintln!("  restitution k = {k}: spheres {spheres:.5}, rods {rods:.5}");
        restitution_rows.push(Restitution {
            divisor: k,
            spheres,
            rods,
        });
    }
    let n = mode.pick(100, 400);
    let contact_times = mode.pick(400.0, 2000.0);
    let mut drifts = Vec::new();
    for &k in &DIVISORS {
        let d = drift(n, contact_times, k)?;
        eprintln!(
            "  energy drift k = {k}: {:.3e} per 1000 t_c",
            d.drift_per_1000_tc
        );
        drifts.push(d);
    }
    Ok(TimeStepStudy {
        restitution: restitution_rows,
        drift: drifts,
        packing_particles: n,
        packing_contact_times: contact_times,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The restitution error of the velocity-Verlet spring-dashpot is first order in Δt
    /// (today's report: 5.4e-4 at t_c/50, 2.6e-4 at t_c/100): halving Δt halves it, within
    /// the 25 % that the contact's start and end falling between steps add.
    #[test]
    fn restitution_error_is_first_order_in_the_time_step() {
        let error = |k: f64| {
            let r = Restitution {
                divisor: k,
                spheres: restitution(1.0, k).unwrap(),
                rods: restitution(2.0, k).unwrap(),
            };
            r.error()
        };
        let (coarse, fine) = (error(50.0), error(100.0));
        assert!(coarse < 1e-3, "t_c/50: {coarse}");
        let ratio = coarse / fine;
        assert!((1.5..2.5).contains(&ratio), "error ratio {ratio} for Δt/2");
    }
}
