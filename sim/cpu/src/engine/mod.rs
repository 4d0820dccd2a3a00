//! The engine: its per-slot state, the step loop and the [`Engine`] interface. The stages
//! it drives are the neighbour rebuild (`rebuild`), the force evaluation (`evaluate`: pair
//! forces, then the gather with the fixed contacts and the integration), and the records
//! and springs in scene indices (`records`); `plan` lists its buffers and stages.

mod evaluate;
mod plan;
mod rebuild;
mod records;

use glam::DVec3;

use chute_model::engine::{ContactRecord, Engine, EngineError};
use chute_model::geometry::ContactGeometry;
use chute_model::plan::{Effects, Plan};
use chute_model::scene::Scene;
use chute_model::state::State;

use crate::fixed::Touch;
use crate::integrate::{rod_angular_velocity, wrap, After};
use crate::neighbours::NeighbourList;
use crate::particles::{Body, Kinds, Props, Spin};

/// Pairs per parallel task of the force kernel.
const PAIR_CHUNK: usize = 2048;
/// Fewer particles than this run on the calling thread.
const PARALLEL_MIN_BODIES: usize = 1000;
/// Particles per parallel task of the gather.
const BODY_CHUNK: usize = 512;

/// The f64 CPU engine.
///
/// The particles are stored in slots sorted by neighbour cell, renumbered at every
/// automatic neighbour rebuild and at every state load, so that particles close in space
/// are close in memory (the pair kernel and the gather read partners through the lists).
/// Every index the engine takes or returns (states, springs, contact records, errors) is
/// the scene's particle index.
pub struct CpuEngine {
    scene: Scene,
    effects: Effects,
    plan: Plan,
    /// Properties of each species.
    species_props: Vec<Props>,
    /// Per slot, like `bodies`, `spins`, `loads`, `bounding`, `tips_at_build` and
    /// `wall_springs`: the particle's species.
    species: Vec<u16>,
    bounding: Vec<f64>,
    /// Reduced mass of each pair of species (`crate::contact::Context::reduced_masses`).
    reduced_masses: Vec<f64>,
    bodies: Vec<Body>,
    spins: Vec<Spin>,
    /// Force and torque (the latter only with rotation) of the last evaluation whose
    /// forces outlast it (the last step of a call, a load): the next call's first half
    /// kick.
    load_forces: Vec<DVec3>,
    load_torques: Vec<DVec3>,
    /// Scene index of the particle in each slot.
    order: Vec<u32>,
    /// Slot of each scene particle (the inverse of `order`).
    slot: Vec<u32>,
    list: NeighbourList,
    tips_at_build: Vec<[DVec3; 2]>,
    /// Per pair: force and torque on its first particle; by partner slot: force and
    /// torque on its second (`crate::pairs::PartnerSide`).
    pair_forces: Vec<DVec3>,
    pair_torques: Vec<DVec3>,
    partner_forces: Vec<DVec3>,
    partner_torques: Vec<DVec3>,
    /// Per pair: false only where its forces, torques (both sides) and spring are exactly
    /// zero, so that the pair pass skips clearing what a listed pair that stays apart left
    /// there (most listed pairs in a flow).
    pair_touch: Vec<bool>,
    pair_springs: Vec<DVec3>,
    base_springs: Vec<DVec3>,
    wall_springs: Vec<[DVec3; 2]>,
    /// The contacts of a recording evaluation, kept by its force pass and gather for the
    /// records: per listed pair, per base pair, per slot and core end at the wall.
    pair_geometry: Vec<Option<ContactGeometry>>,
    base_record: Vec<Option<Touch>>,
    wall_record: Vec<[Option<Touch>; 2]>,
    /// Per slot: the force of the base spheres and the wall on the particle, written by
    /// the gather of the evaluations whose forces outlast a call (its last step, a load).
    fixed_forces: Vec<DVec3>,
    /// Force of the flow on the base spheres and the wall at the last such evaluation.
    base_traction: DVec3,
    /// Buffers the springs move through at a rebuild (kept to avoid reallocating).
    spring_scratch: Vec<DVec3>,
    pairs_scratch: Vec<[u32; 2]>,
    step: u64,
    time: f64,
    max_overlap: f64,
    records: Vec<ContactRecord>,
    /// Run the kernels on the rayon pool (large scenes); small ones run on the calling
    /// thread, where the fork-join cost would exceed the work.
    parallel: bool,
    /// Why the last `set_state` could not evaluate forces; returned by the next `step`.
    pending: Option<EngineError>,
}

impl CpuEngine {
    /// An engine for `scene` (validated), positioned at its initial state.
    pub fn new(scene: &Scene) -> Result<CpuEngine, EngineError> {
        let effects = Effects::of(scene);
        let species_props: Vec<Props> = (scene.physics.shapes.iter())
            .map(|s| Props {
                radius: s.radius,
                half_core: 0.5 * s.core_length,
                mass: s.mass(),
                inv_mass: 1.0 / s.mass(),
                inv_inertia_par: 1.0 / s.inertia_parallel(),
                inv_inertia_perp: 1.0 / s.inertia_perpendicular(),
            })
            .collect();
        let species = scene.particle_shape.clone();
        let bounding: Vec<f64> = (species.iter())
            .map(|&s| species_props[s as usize].half_core + species_props[s as usize].radius)
            .collect();
        let r_max = bounding.iter().copied().fold(0.0, f64::max);
        let rb_max = scene.base.iter().map(|b| b.radius).fold(0.0, f64::max);
        let range = (2.0 * r_max).max(r_max + rb_max) + scene.physics.skin;
        for k in 0..3 {
            if scene.physics.periodic[k] && scene.physics.box_size[k] < 2.0 * range {
                return Err(EngineError::Capacity(format!(
                    "periodic box length {} along axis {k} is below twice the interaction range {range} \
                     (largest particle plus skin): the minimum image would miss contacts; enlarge the box",
                    scene.physics.box_size[k]
                )));
            }
        }
        // Base centres wrapped into the box too: the minimum image shifts by one box length.
        let mut scene = scene.clone();
        for sphere in &mut scene.base {
            for k in 0..3 {
                if scene.physics.periodic[k] {
                    sphere.centre[k] = wrap(sphere.centre[k], scene.physics.box_size[k]);
                }
            }
        }
        let mut engine = CpuEngine {
            scene: scene.clone(),
            effects,
            plan: Plan {
                backend: "cpu".into(),
                effects,
                buffers: Vec::new(),
                contact_time: scene.physics.contact_time(),
                dt: scene.physics.dt,
                stages: plan::stages(&effects),
            },
            species_props,
            species,
            bounding,
            reduced_masses: reduced_masses(&scene),
            bodies: Vec::new(),
            spins: Vec::new(),
            load_forces: Vec::new(),
            load_torques: Vec::new(),
            order: Vec::new(),
            slot: Vec::new(),
            list: NeighbourList::default(),
            tips_at_build: Vec::new(),
            pair_forces: Vec::new(),
            pair_torques: Vec::new(),
            partner_forces: Vec::new(),
            partner_torques: Vec::new(),
            pair_touch: Vec::new(),
            pair_springs: Vec::new(),
            base_springs: Vec::new(),
            wall_springs: Vec::new(),
            pair_geometry: Vec::new(),
            base_record: Vec::new(),
            wall_record: Vec::new(),
            fixed_forces: Vec::new(),
            base_traction: DVec3::ZERO,
            spring_scratch: Vec::new(),
            pairs_scratch: Vec::new(),
            step: 0,
            time: 0.0,
            max_overlap: 0.0,
            records: Vec::new(),
            pending: None,
            parallel: scene.len() >= PARALLEL_MIN_BODIES && rayon::current_num_threads() > 1,
        };
        engine.load(&scene.initial)?;
        Ok(engine)
    }

    /// The particle properties by slot.
    fn kinds(&self) -> Kinds<'_> {
        Kinds {
            props: &self.species_props,
            of: &self.species,
        }
    }

    /// Forces a neighbour-list rebuild now (springs of listed pairs carry over). The slots
    /// are kept, so the run goes on exactly as without it.
    pub fn rebuild_neighbours(&mut self) {
        self.rebuild(false);
    }

    /// Number of neighbour-list builds so far.
    pub fn neighbour_builds(&self) -> u64 {
        self.list.builds
    }

    /// Number of particle pairs and particle–base pairs in the neighbour list.
    pub fn neighbour_pairs(&self) -> (usize, usize) {
        (self.list.pairs.len(), self.list.base_pairs.len())
    }

    /// Replaces the state and evaluates the forces of it (springs not stretched).
    fn load(&mut self, state: &State) -> Result<(), EngineError> {
        let n = self.species.len();
        // Back to the scene's order; the rebuild below sorts the slots for this state, so
        // they depend on the state alone (a resumed run matches the uninterrupted one).
        if !self.order.is_empty() {
            let (species, bounding) = (self.species.clone(), self.bounding.clone());
            for (k, &s) in self.order.iter().enumerate() {
                self.species[s as usize] = species[k];
                self.bounding[s as usize] = bounding[k];
            }
        }
        self.order = (0..n as u32).collect();
        self.slot = self.order.clone();
        let mut bodies = Vec::with_capacity(n);
        let mut spins = Vec::with_capacity(n);
        for i in 0..n {
            let p = &self.species_props[self.species[i] as usize];
            let mut x = state.positions[i];
            for k in 0..3 {
                if self.scene.physics.periodic[k] {
                    x[k] = wrap(x[k], self.scene.physics.box_size[k]);
                }
            }
            // Unit to round-off (as the engine leaves them) is kept exactly, so that a state
            // loads back bit for bit; anything else is normalised.
            let q = state.orientations[i];
            let q = if (q.length_squared() - 1.0).abs() <= 4.0 * f64::EPSILON {
                q
            } else {
                q.normalize()
            };
            let w = state.angular_velocities[i];
            let l = if p.is_rod() {
                self.scene.shape_of(i).angular_momentum(q, w)
            } else {
                DVec3::ZERO
            };
            let body = Body {
                x,
                v: state.velocities[i],
                w,
            };
            let spin = Spin {
                q,
                l,
                u: q * DVec3::X,
            };
            if !(body.x.is_finite()
                && body.v.is_finite()
                && body.w.is_finite()
                && spin.q.is_finite()
                && spin.l.is_finite())
            {
                return Err(EngineError::BlowUp {
                    step: state.step,
                    particle: i as u32,
                    message: "non-finite position, orientation or velocity in the state to load"
                        .into(),
                });
            }
            bodies.push(body);
            spins.push(spin);
        }
        self.bodies = bodies;
        self.spins = spins;
        reset(&mut self.load_forces, n, DVec3::ZERO);
        if self.effects.rotation {
            reset(&mut self.load_torques, n, DVec3::ZERO);
        }
        self.fixed_forces.resize(n, DVec3::ZERO);
        self.step = state.step;
        self.time = state.time;
        self.list = NeighbourList::default();
        self.pair_springs.clear();
        self.base_springs.clear();
        self.wall_springs.clear();
        if self.effects.friction {
            self.wall_springs.resize(n, [DVec3::ZERO; 2]);
        }
        self.rebuild(true);
        if self.effects.friction {
            self.import_springs(&state.springs);
        }
        self.evaluate(None, After::Store, false)?;
        Ok(())
    }

    /// The time steps of [`Engine::step`].
    fn run_steps(&mut self, n: u64, record_last: bool) -> Result<(), EngineError> {
        if n == 0 {
            return Ok(());
        }
        let skin_half2 = (0.5 * self.scene.physics.skin).powi(2);
        if let Some(e) = self.pending.take() {
            return Err(e);
        }
        let mut tip_shift2 = self.kick_drift();
        for s in 0..n {
            let last = s + 1 == n;
            self.step += 1;
            self.time += self.scene.physics.dt;
            if tip_shift2 > skin_half2 {
                self.rebuild(true);
            }
            let after = if last { After::Kick } else { After::KickDrift };
            let result = self.evaluate(Some(self.scene.physics.dt), after, last && record_last);
            tip_shift2 = result?.max_tip_shift2;
        }
        // Without recording the records of the last recording call stay readable, as the
        // trait documents.
        Ok(())
    }
}

/// m_a m_b / (m_a + m_b) of each pair of the scene's species, row-major.
fn reduced_masses(scene: &Scene) -> Vec<f64> {
    let masses: Vec<f64> = scene.physics.shapes.iter().map(|s| s.mass()).collect();
    let pairs = masses
        .iter()
        .flat_map(|&a| masses.iter().map(move |&b| (a, b)));
    pairs.map(|(a, b)| a * b / (a + b)).collect()
}

/// `v` cleared and refilled with `len` copies of `value` (its allocation kept).
fn reset<T: Clone>(v: &mut Vec<T>, len: usize, value: T) {
    v.clear();
    v.resize(len, value);
}

impl Engine for CpuEngine {
    fn backend(&self) -> &'static str {
        "cpu"
    }

    fn step(&mut self, n: u64, record_last: bool) -> Result<(), EngineError> {
        if self.parallel {
            // On a worker of the pool, so that the passes of each step fork from there: the
            // calling thread would instead hand each pass to the pool and sleep until it is
            // done, two wake-ups a step.
            rayon::scope(|_| self.run_steps(n, record_last))
        } else {
            self.run_steps(n, record_last)
        }
    }

    fn state(&mut self) -> State {
        let springs = self.springs();
        let bodies = || self.slot.iter().map(|&k| &self.bodies[k as usize]);
        State {
            step: self.step,
            time: self.time,
            positions: bodies().map(|b| b.x).collect(),
            orientations: self
                .slot
                .iter()
                .map(|&k| self.spins[k as usize].q)
                .collect(),
            velocities: bodies().map(|b| b.v).collect(),
            angular_velocities: self
                .slot
                .iter()
                .map(|&k| {
                    let (k, p) = (k as usize, self.kinds().props(k as usize));
                    if self.effects.rotation && p.is_rod() {
                        rod_angular_velocity(&self.spins[k], p)
                    } else {
                        self.bodies[k].w
                    }
                })
                .collect(),
            springs,
        }
    }

    fn set_state(&mut self, state: &State) {
        // A state that does not fit the scene is a caller bug; one that cannot run (not
        // finite, overlapping beyond the guard) is reported by the next step.
        assert_eq!(
            state.positions.len(),
            self.species.len(),
            "set_state: state has {} particles, the scene {}",
            state.positions.len(),
            self.species.len()
        );
        self.records.clear();
        self.pending = self.load(state).err();
    }

    fn contacts(&mut self) -> Vec<ContactRecord> {
        self.records.clone()
    }

    fn take_max_overlap(&mut self) -> f64 {
        std::mem::take(&mut self.max_overlap)
    }

    fn base_traction(&mut self) -> DVec3 {
        self.base_traction
    }

    fn kinetic_energy(&mut self) -> (f64, f64) {
        let mut translational = 0.0;
        let mut rotational = 0.0;
        // Summed in scene order, like the state.
        for &k in &self.slot {
            let (b, s) = (&self.bodies[k as usize], &self.spins[k as usize]);
            let p = self.kinds().props(k as usize);
            translational += 0.5 * p.mass * b.v.length_squared();
            if self.effects.rotation {
                rotational += if p.is_rod() {
                    0.5 * rod_angular_velocity(s, p).dot(s.l)
                } else {
                    0.5 * b.w.length_squared() / p.inv_inertia_perp
                };
            }
        }
        (translational, rotational)
    }

    fn plan(&self) -> &Plan {
        &self.plan
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use chute_model::geometry::{minimum_image, segment_contact};
    use chute_model::testing::{dense_packing, SplitMix64};

    use super::*;

    /// Listed pairs of the last evaluation whose cores do not touch, by list index.
    fn apart(e: &CpuEngine) -> Vec<usize> {
        let kinds = e.kinds();
        let physics = &e.scene.physics;
        (0..e.list.pairs.len())
            .filter(|&k| {
                let [i, j] = e.list.pairs[k].map(|s| s as usize);
                let d0 = minimum_image(
                    e.bodies[i].x - e.bodies[j].x,
                    physics.box_size,
                    physics.periodic,
                );
                let (pi, pj) = (kinds.props(i), kinds.props(j));
                let (ui, uj) = (e.spins[i].u, e.spins[j].u);
                segment_contact(d0, ui, pi.half_core, pi.radius, uj, pj.half_core, pj.radius)
                    .is_none()
            })
            .collect()
    }

    /// The touch flag lets the pair pass skip a listed pair that was cleared: this holds
    /// only if every pair apart holds exactly zero force and torques on both sides and a
    /// zero spring after every step, through contacts that open and close and through
    /// rebuilds that renumber the pairs. ζ = 3 rods with friction on a loose lattice, shaken
    /// at ±1 sqrt(g d), so that many contacts open during the run.
    #[test]
    fn listed_pairs_apart_hold_zero_force_torque_and_spring() {
        let mut scene = dense_packing(400, 3.0, true, 5);
        let d = 2.0 * scene.physics.shapes[0].radius;
        let mut rng = SplitMix64::new(3);
        for v in &mut scene.initial.velocities {
            *v = (d * 9.81).sqrt() * DVec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.0);
        }
        let mut e = CpuEngine::new(&scene.validate().expect("valid")).expect("engine");
        let (mut before, mut opened) = (BTreeSet::new(), 0);
        for _ in 0..5000 {
            e.step(1, true).expect("step");
            for k in apart(&e) {
                let slot = e.list.partner_slot[k] as usize;
                let entries = [
                    e.pair_forces[k],
                    e.pair_torques[k],
                    e.partner_forces[slot],
                    e.partner_torques[slot],
                    e.pair_springs[k],
                ];
                assert!(
                    entries.iter().all(|x| *x == DVec3::ZERO),
                    "pair {k}: {entries:?}"
                );
            }
            let pairs = e.records.iter().filter(|c| (c.j as usize) < e.bodies.len());
            let now: BTreeSet<(u32, u32)> = pairs.map(|c| (c.i, c.j)).collect();
            opened += before.difference(&now).count();
            before = now;
        }
        // Measured: 211 pair contacts opened, 30 builds.
        assert!(
            opened > 100 && e.neighbour_builds() > 10,
            "{opened} opened, {} builds",
            e.neighbour_builds()
        );
    }
}
