//! Study 1: the time step Δt = t_c/k against restitution, energy conservation, the chute
//! flow, and cost.

use anyhow::Result;
use chute_cpu::CpuEngine;
use chute_model::engine::Engine;
use chute_model::scene::Scene;
use chute_model::testing::{dense_packing, paper_law, two_particles, Placement, PAPER_LENGTH};
use glam::DVec3;

use crate::study::common::{
    block_mean, bulk_layer, layer_solid_fraction, mean_velocity_x, mechanical_energy, timed, Mode,
};

/// The divisors k of Δt = t_c/k studied.
pub const DIVISORS: [f64; 5] = [10.0, 20.0, 50.0, 100.0, 200.0];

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
    /// Wall time of both collisions, seconds.
    pub seconds: f64,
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

/// Mean flow of the reduced chute at Δt = t_c/k.
#[derive(Debug, Clone)]
pub struct Flow {
    /// k.
    pub divisor: f64,
    /// Time-averaged mean x velocity of the particles.
    pub velocity: f64,
    /// Its standard error from block averaging over [`FLOW_BLOCKS`] time blocks.
    pub velocity_error: f64,
    /// Time-averaged bulk solid fraction.
    pub solid_fraction: f64,
    /// Its standard error from block averaging.
    pub solid_fraction_error: f64,
    /// Wall seconds per simulated time unit.
    pub seconds_per_time: f64,
}

/// All results of study 1.
pub struct TimeStepStudy {
    /// Binary collisions.
    pub restitution: Vec<Restitution>,
    /// Elastic packing.
    pub drift: Vec<Drift>,
    /// Chute flow, one per divisor.
    pub flow: Vec<Flow>,
    /// The repeat at k = 50 from positions perturbed by 1e-9 l: an independent check of the
    /// block standard errors (chaos alone separates it from the k = 50 run).
    pub flow_repeat: Flow,
    /// Particles and simulated time of the packing and the chute runs.
    pub packing_particles: usize,
    /// Simulated time of the packing runs, in t_c.
    pub packing_contact_times: f64,
    /// Simulated time of the chute runs.
    pub flow_time: f64,
}

impl TimeStepStudy {
    /// The first-order fit against Δt/t_c = 1/k over the chute runs of the quantity that
    /// `value` gives, with its standard error, of each run.
    pub fn flow_fit(&self, value: impl Fn(&Flow) -> (f64, f64)) -> Option<FirstOrderFit> {
        FirstOrderFit::new(
            &self
                .flow
                .iter()
                .map(|f| {
                    let (y, e) = value(f);
                    (1.0 / f.divisor, y, e)
                })
                .collect::<Vec<_>>(),
        )
    }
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

/// Time between the samples of the chute runs.
pub const FLOW_SAMPLE_INTERVAL: f64 = 0.05;
/// Time blocks of the block averaging of the chute runs.
pub const FLOW_BLOCKS: usize = 5;

/// Runs the spun-up chute for `time` at Δt = t_c/k, sampling the mean velocity and the bulk
/// solid fraction every [`FLOW_SAMPLE_INTERVAL`] (at least 40 samples); the standard errors
/// come from the means of [`FLOW_BLOCKS`] consecutive time blocks.
pub fn flow(start: &Scene, divisor: f64, time: f64) -> Result<Flow> {
    let mut scene = start.clone();
    scene.physics.dt = scene.physics.contact_time() / divisor;
    let samples = ((time / FLOW_SAMPLE_INTERVAL).round() as u64).max(40);
    let per_sample = ((time / samples as f64) / scene.physics.dt)
        .round()
        .max(1.0) as u64;
    let mut engine = CpuEngine::new(&scene)?;
    let (mut velocities, mut solid_fractions) = (Vec::new(), Vec::new());
    let (result, seconds) = timed(|| -> Result<()> {
        for _ in 0..samples {
            engine.step(per_sample, false)?;
            let state = engine.state();
            let (low, high) = bulk_layer(&scene, &state);
            velocities.push(mean_velocity_x(&state));
            solid_fractions.push(layer_solid_fraction(&scene, &state, low, high));
        }
        Ok(())
    });
    result?;
    let (velocity, velocity_error) = block_mean(&velocities, FLOW_BLOCKS);
    let (solid_fraction, solid_fraction_error) = block_mean(&solid_fractions, FLOW_BLOCKS);
    Ok(Flow {
        divisor,
        velocity,
        velocity_error,
        solid_fraction,
        solid_fraction_error,
        seconds_per_time: seconds / ((samples * per_sample) as f64 * scene.physics.dt),
    })
}

/// Runs study 1 from the spun-up chute `chute`.
pub fn run(mode: Mode, chute: &Scene) -> Result<TimeStepStudy> {
    let mut restitution_rows = Vec::new();
    for &k in &DIVISORS {
        let (pair, seconds) =
            timed(|| -> Result<(f64, f64)> { Ok((restitution(1.0, k)?, restitution(2.0, k)?)) });
        let (spheres, rods) = pair?;
        eprintln!("  restitution k = {k}: spheres {spheres:.5}, rods {rods:.5}");
        restitution_rows.push(Restitution {
            divisor: k,
            spheres,
            rods,
            seconds,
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
    let flow_time = mode.pick(2.0, 12.0);
    let mut flows = Vec::new();
    for &k in &DIVISORS {
        let f = flow(chute, k, flow_time)?;
        eprintln!(
            "  chute k = {k}: V = {:.4} ± {:.4}, φ = {:.4} ± {:.4}, {:.1} s per time unit",
            f.velocity,
            f.velocity_error,
            f.solid_fraction,
            f.solid_fraction_error,
            f.seconds_per_time
        );
        flows.push(f);
    }
    let mut perturbed = chute.clone();
    for (i, p) in perturbed.initial.positions.iter_mut().enumerate() {
        p.y += if i % 2 == 0 { 1e-9 } else { -1e-9 } * PAPER_LENGTH;
    }
    let flow_repeat = flow(&perturbed, 50.0, flow_time)?;
    Ok(TimeStepStudy {
        restitution: restitution_rows,
        drift: drifts,
        flow: flows,
        flow_repeat,
        packing_particles: n,
        packing_contact_times: contact_times,
        flow_time,
    })
}

/// A weighted least-squares line y = limit + slope x through points (x, y ± σ): for the
/// chute runs, x = Δt/t_c = 1/k, so `limit` is the Δt → 0 extrapolation and `slope / k` the
/// first-order time-step bias at t_c/k (the order the restitution error shows).
#[derive(Debug, Clone, Copy)]
pub struct FirstOrderFit {
    /// Intercept: the value extrapolated to Δt → 0.
    pub limit: f64,
    /// Slope against Δt/t_c.
    pub slope: f64,
    /// Standard error of the slope, scaled by the Birge ratio when the scatter about the
    /// line exceeds what the error bars allow (χ²/dof > 1), so that error bars too small
    /// for the data do not overstate the resolution.
    pub slope_error: f64,
    /// χ² per degree of freedom of the fit with the error bars given.
    pub chi2_per_dof: f64,
}

impl FirstOrderFit {
    /// Fits `points` (x, y, σ); `None` with fewer than three points or a zero σ.
    pub fn new(points: &[(f64, f64, f64)]) -> Option<FirstOrderFit> {
        if points.len() < 3 || points.iter().any(|p| p.2.is_nan() || p.2 <= 0.0) {
            return None;
        }
        let w: Vec<f64> = points.iter().map(|p| 1.0 / (p.2 * p.2)).collect();
        let sw: f64 = w.iter().sum();
        let mx = points.iter().zip(&w).map(|(p, w)| w * p.0).sum::<f64>() / sw;
        let my = points.iter().zip(&w).map(|(p, w)| w * p.1).sum::<f64>() / sw;
        let sxx: f64 = points
            .iter()
            .zip(&w)
            .map(|(p, w)| w * (p.0 - mx).powi(2))
            .sum();
        let sxy: f64 = points
            .iter()
            .zip(&w)
            .map(|(p, w)| w * (p.0 - mx) * (p.1 - my))
            .sum();
        let slope = sxy / sxx;
        let limit = my - slope * mx;
        let chi2: f64 = points
            .iter()
            .zip(&w)
            .map(|(p, w)| w * (p.1 - limit - slope * p.0).powi(2))
            .sum();
        let chi2_per_dof = chi2 / (points.len() - 2) as f64;
        Some(FirstOrderFit {
            limit,
            slope,
            slope_error: (1.0 / sxx).sqrt() * chi2_per_dof.max(1.0).sqrt(),
            chi2_per_dof,
        })
    }

    /// The first-order bias at Δt = t_c/k relative to the limit, and its standard error.
    pub fn relative_bias(&self, divisor: f64) -> (f64, f64) {
        (
            (self.slope / divisor / self.limit).abs(),
            self.slope_error / divisor / self.limit.abs(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::FirstOrderFit;

    #[test]
    fn first_order_fit_recovers_a_line_and_its_error() {
        // Exact points on y = 2 − 3x: the line itself, χ² = 0, and the slope error of
        // three points with σ = 0.1 at x = 0, 0.5, 1 (Σ w (x − x̄)² = 50: 1/√50).
        let fit =
            FirstOrderFit::new(&[(0.0, 2.0, 0.1), (0.5, 0.5, 0.1), (1.0, -1.0, 0.1)]).expect("fit");
        assert!((fit.limit - 2.0).abs() < 1e-12 && (fit.slope + 3.0).abs() < 1e-12);
        assert!((fit.slope_error - 1.0 / 50f64.sqrt()).abs() < 1e-12);
        assert!(fit.chi2_per_dof < 1e-20);
        let (bias, sigma) = fit.relative_bias(10.0);
        assert!((bias - 0.15).abs() < 1e-12 && (sigma - 0.1 / 50f64.sqrt() / 2.0).abs() < 1e-12);
        // Scatter ten times the error bars: the slope error grows by the Birge ratio.
        let noisy =
            FirstOrderFit::new(&[(0.0, 1.0, 0.01), (0.5, 0.0, 0.01), (1.0, 1.0, 0.01)]).unwrap();
        assert!(noisy.chi2_per_dof > 100.0);
        assert!(noisy.slope_error > 10.0 * (1.0 / (50.0 * 100.0f64)).sqrt());
        assert!(FirstOrderFit::new(&[(0.0, 1.0, 0.1), (1.0, 2.0, 0.1)]).is_none());
    }
}
