//! The f64 CPU DEM engine: the reference the GPU engine is compared against, and the CPU
//! backend of `chute-sim`.
//!
//! It follows the time step of `chute_model::engine` exactly. Per step:
//! 1. (first step of a [`Engine::step`] call only) half kick and drift of every particle;
//! 2. neighbour list rebuilt when a core tip moved more than skin/2 since the last build
//!    (particles renumbered into cell order, cell list by counting sort, half list of
//!    pairs whose cores are within the skin, springs carried over);
//! 3. pair forces, one task per chunk of the sorted pair list, each pair once: the force
//!    and torque on i in pair order, those on j at the pair's partner slot (the pairs
//!    grouped by j), the updated spring, and a touch flag (false only where all of these
//!    are zero, so a listed pair that stays apart costs a byte read);
//! 4. per-particle gather in a fixed order (own pairs, partner slots, base, wall), then
//!    the second half kick and — unless this is the last step of the call — the first half
//!    kick and the drift of the next step, fused into the same pass.
//!
//! Every result depends only on the input, not on the number of threads: each value is
//! written by one task and every sum runs in the order of the sorted lists.
//!
//! The force evaluation that starts a run ([`CpuEngine::new`], [`Engine::set_state`]) uses
//! the springs of the state as they are and leaves them unchanged (they are not stretched
//! by v_t Δt a second time). Scenes under 1,000 particles run on the calling thread.
//! `docs/engine.md` describes the engine, its tests and its measured speed.

mod kernels;
mod neighbours;

use glam::DVec3;
use rayon::iter::Either;
use rayon::prelude::*;

use chute_formats::Partner;
use chute_model::engine::{ContactRecord, Engine, EngineError};
use chute_model::geometry::{ContactGeometry, MinimumImage};
use chute_model::plan::{BufferInfo, Effects, Plan};
use chute_model::scene::Scene;
use chute_model::state::{Spring, State};

use kernels::{
    gather_chunk, pair_chunk, rod_angular_velocity, After, Body, Context, GatherChunk,
    GatherResult, Integration, Kinds, MaxOverlap, OwnSide, PairResults, PartnerSide, Props, Spin,
    Touch,
};
use neighbours::{carry_over, BuildInput, NeighbourList};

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
    /// Reduced mass of each pair of species (`kernels::Context::reduced_masses`).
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
    /// torque on its second (`kernels::PartnerSide`).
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
                    sphere.centre[k] = kernels::wrap(sphere.centre[k], scene.physics.box_size[k]);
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
                stages: stages(&effects),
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
                    x[k] = kernels::wrap(x[k], self.scene.physics.box_size[k]);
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

    fn import_springs(&mut self, springs: &[Spring]) {
        for s in springs {
            if s.i as usize >= self.bodies.len() {
                continue;
            }
            let i = self.slot[s.i as usize];
            match Partner::decode(s.j) {
                Partner::Particle(j) if (j as usize) < self.bodies.len() && j != s.i => {
                    let j = self.slot[j as usize];
                    let (a, b, xi) = if i < j { (i, j, s.xi) } else { (j, i, -s.xi) };
                    if let Some(k) = self.list.find_pair(a, b) {
                        self.pair_springs[k] = xi;
                    }
                }
                Partner::Base(b) => {
                    if let Some(k) = self.list.find_base_pair(i, b) {
                        self.base_springs[k] = s.xi;
                    }
                }
                Partner::Wall(e) => self.wall_springs[i as usize][e.min(1) as usize] = s.xi,
                Partner::Particle(_) => {}
            }
        }
    }

    /// Sorts the slots by neighbour cell (ties by scene index, so the order depends on the
    /// positions alone), moving every per-slot array, and renumbers the current lists and
    /// their springs so that the rebuild that follows carries the springs over.
    fn reorder(&mut self) {
        let n = self.bodies.len();
        let positions: Vec<DVec3> = self
            .slot
            .iter()
            .map(|&k| self.bodies[k as usize].x)
            .collect();
        let bounding: Vec<f64> = self
            .slot
            .iter()
            .map(|&k| self.bounding[k as usize])
            .collect();
        // The cell order reads only the positions, bounding radii, base and box.
        let order = BuildInput {
            positions: &positions,
            bounding: &bounding,
            axes: &[],
            kinds: Kinds {
                props: &[],
                of: &[],
            },
            base: &self.scene.base,
            skin: self.scene.physics.skin,
            box_size: self.scene.physics.box_size,
            periodic: self.scene.physics.periodic,
        }
        .cell_order();
        if order == self.order {
            return;
        }
        // from[k]: the slot the particle of new slot k comes from; to: its inverse.
        let from: Vec<usize> = order
            .iter()
            .map(|&s| self.slot[s as usize] as usize)
            .collect();
        let mut to = vec![0u32; n];
        for (k, &f) in from.iter().enumerate() {
            to[f] = k as u32;
        }
        fn permute<T: Copy>(v: &mut Vec<T>, from: &[usize]) {
            *v = from.iter().map(|&f| v[f]).collect();
        }
        permute(&mut self.bodies, &from);
        permute(&mut self.spins, &from);
        permute(&mut self.load_forces, &from);
        if self.effects.rotation {
            permute(&mut self.load_torques, &from);
        }
        permute(&mut self.species, &from);
        permute(&mut self.bounding, &from);
        if self.effects.friction {
            permute(&mut self.wall_springs, &from);
            // Pairs stay (first < second) with ξ of the first relative to the second.
            let mut pairs: Vec<([u32; 2], DVec3)> = self
                .list
                .pairs
                .iter()
                .zip(&self.pair_springs)
                .map(|(&[i, j], &xi)| {
                    let (a, b) = (to[i as usize], to[j as usize]);
                    if a < b {
                        ([a, b], xi)
                    } else {
                        ([b, a], -xi)
                    }
                })
                .collect();
            pairs.sort_unstable_by_key(|p| p.0);
            self.list.pairs = pairs.iter().map(|p| p.0).collect();
            self.pair_springs = pairs.iter().map(|p| p.1).collect();
            let mut base: Vec<([u32; 2], DVec3)> = self
                .list
                .base_pairs
                .iter()
                .zip(&self.base_springs)
                .map(|(&[i, b], &xi)| ([to[i as usize], b], xi))
                .collect();
            base.sort_unstable_by_key(|p| p.0);
            self.list.base_pairs = base.iter().map(|p| p.0).collect();
            self.base_springs = base.iter().map(|p| p.1).collect();
        }
        for (k, &s) in order.iter().enumerate() {
            self.slot[s as usize] = k as u32;
        }
        self.order = order;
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

    /// Rebuilds the neighbour lists, after sorting the slots when `reorder`.
    fn rebuild(&mut self, reorder: bool) {
        if reorder {
            self.reorder();
        }
        let positions: Vec<DVec3> = self.bodies.iter().map(|b| b.x).collect();
        std::mem::swap(&mut self.pairs_scratch, &mut self.list.pairs);
        let old_pairs = std::mem::take(&mut self.pairs_scratch);
        let old_base = self.list.base_pairs.clone();
        let axes: Vec<DVec3> = self.spins.iter().map(|s| s.u).collect();
        self.list.build(&BuildInput {
            positions: &positions,
            bounding: &self.bounding,
            axes: &axes,
            kinds: Kinds {
                props: &self.species_props,
                of: &self.species,
            },
            base: &self.scene.base,
            skin: self.scene.physics.skin,
            box_size: self.scene.physics.box_size,
            periodic: self.scene.physics.periodic,
        });
        let np = self.list.pairs.len();
        if self.effects.friction {
            carry_over(
                &old_pairs,
                &self.pair_springs,
                &self.list.pairs,
                &mut self.spring_scratch,
                DVec3::ZERO,
            );
            std::mem::swap(&mut self.pair_springs, &mut self.spring_scratch);
            carry_over(
                &old_base,
                &self.base_springs,
                &self.list.base_pairs,
                &mut self.spring_scratch,
                DVec3::ZERO,
            );
            std::mem::swap(&mut self.base_springs, &mut self.spring_scratch);
        }
        self.pairs_scratch = old_pairs;
        // The pair pass clears a pair that stopped touching where its own force is not
        // zero: the own side keeps "zero force ⇒ zero torque" entry by entry through a
        // rebuild, the partner side (slots of other pairs now) starts at zero.
        self.pair_forces.resize(np, DVec3::ZERO);
        reset(&mut self.partner_forces, np, DVec3::ZERO);
        // Each pair's entries are checked once (they may hold another pair's force).
        reset(&mut self.pair_touch, np, true);
        if self.effects.rotation {
            self.pair_torques.resize(np, DVec3::ZERO);
            reset(&mut self.partner_torques, np, DVec3::ZERO);
        }
        self.tips_at_build.clear();
        let kinds = Kinds {
            props: &self.species_props,
            of: &self.species,
        };
        self.tips_at_build.extend(
            self.bodies
                .iter()
                .zip(&self.spins)
                .enumerate()
                .map(|(i, b)| kernels::tips(b, kinds.props(i))),
        );
        self.update_plan();
    }

    fn update_plan(&mut self) {
        fn bytes<T>(v: &Vec<T>) -> u64 {
            (v.capacity() * std::mem::size_of::<T>()) as u64
        }
        let mut buffers = vec![
            BufferInfo {
                name: "bodies (x, v, ω)".into(),
                bytes: bytes(&self.bodies),
            },
            BufferInfo {
                name: "orientations (q, rods' L, axis)".into(),
                bytes: bytes(&self.spins),
            },
            BufferInfo {
                name: "force at the end of a call".into(),
                bytes: bytes(&self.load_forces),
            },
            BufferInfo {
                name: "particle properties (r, L_c/2, m, 1/I)".into(),
                bytes: bytes(&self.species_props) + bytes(&self.species) + bytes(&self.bounding),
            },
            BufferInfo {
                name: "neighbour lists and CSR indices".into(),
                bytes: self.list.bytes() + bytes(&self.pairs_scratch),
            },
            BufferInfo {
                name: "core tips at last build".into(),
                bytes: bytes(&self.tips_at_build),
            },
            BufferInfo {
                name: "pair forces and touch flags (in pair order and by partner slot)".into(),
                bytes: bytes(&self.pair_forces)
                    + bytes(&self.partner_forces)
                    + bytes(&self.pair_touch),
            },
            BufferInfo {
                name: "base and wall force per particle (base traction)".into(),
                bytes: bytes(&self.fixed_forces),
            },
        ];
        if self.effects.rotation {
            buffers.push(BufferInfo {
                name: "torque at the end of a call".into(),
                bytes: bytes(&self.load_torques),
            });
            buffers.push(BufferInfo {
                name: "pair torques (in pair order and by partner slot)".into(),
                bytes: bytes(&self.pair_torques) + bytes(&self.partner_torques),
            });
        }
        if self.effects.friction {
            buffers.push(BufferInfo {
                name: "tangential springs (pairs, base, wall, scratch)".into(),
                bytes: bytes(&self.pair_springs)
                    + bytes(&self.base_springs)
                    + bytes(&self.wall_springs)
                    + bytes(&self.spring_scratch),
            });
        }
        self.plan.buffers = buffers;
    }

    /// Pair forces and the gather, dispatched on the effects.
    fn evaluate(
        &mut self,
        spring_dt: Option<f64>,
        after: After,
        record: bool,
    ) -> Result<GatherResult, EngineError> {
        let e = self.effects;
        match (e.rods, e.friction, e.damping) {
            (false, false, false) => {
                self.evaluate_with::<false, false, false, false>(spring_dt, after, record)
            }
            (false, false, true) => {
                self.evaluate_with::<false, false, false, true>(spring_dt, after, record)
            }
            (false, true, false) => {
                self.evaluate_with::<false, true, true, false>(spring_dt, after, record)
            }
            (false, true, true) => {
                self.evaluate_with::<false, true, true, true>(spring_dt, after, record)
            }
            (true, false, false) => {
                self.evaluate_with::<true, false, true, false>(spring_dt, after, record)
            }
            (true, false, true) => {
                self.evaluate_with::<true, false, true, true>(spring_dt, after, record)
            }
            (true, true, false) => {
                self.evaluate_with::<true, true, true, false>(spring_dt, after, record)
            }
            (true, true, true) => {
                self.evaluate_with::<true, true, true, true>(spring_dt, after, record)
            }
        }
    }

    fn evaluate_with<
        const RODS: bool,
        const FRICTION: bool,
        const ROTATION: bool,
        const DAMPING: bool,
    >(
        &mut self,
        spring_dt: Option<f64>,
        after: After,
        record: bool,
    ) -> Result<GatherResult, EngineError> {
        let contact_worst =
            self.contact_forces::<RODS, FRICTION, ROTATION, DAMPING>(spring_dt, record);
        // Only the forces of the last step of a call (and of a load) remain readable, so
        // only those evaluations sum the base traction.
        let traction = after != After::KickDrift;
        let gathered =
            self.gather::<RODS, FRICTION, ROTATION, DAMPING>(spring_dt, after, record, traction);
        let worst = contact_worst.max(gathered.fixed_overlap);
        self.max_overlap = self.max_overlap.max(worst.ratio);
        self.check_blow_up(gathered.non_finite, worst)?;
        if record {
            self.collect_records();
        }
        if traction {
            self.sum_base_traction();
        }
        Ok(gathered)
    }

    /// The pair forces (step 3), one task per chunk of the pair list; with `record`, each
    /// contact's geometry is kept for the records. Returns the largest overlap.
    fn contact_forces<
        const RODS: bool,
        const FRICTION: bool,
        const ROTATION: bool,
        const DAMPING: bool,
    >(
        &mut self,
        spring_dt: Option<f64>,
        record: bool,
    ) -> MaxOverlap {
        let ctx = Context {
            bodies: &self.bodies,
            spins: &self.spins,
            kinds: Kinds {
                props: &self.species_props,
                of: &self.species,
            },
            law: self.scene.physics.contact.clone(),
            reduced_masses: &self.reduced_masses,
            base: &self.scene.base,
            list: &self.list,
            box_size: self.scene.physics.box_size,
            periodic: self.scene.physics.periodic,
            image: MinimumImage::new(self.scene.physics.box_size, self.scene.physics.periodic),
            spring_dt,
        };
        if record {
            reset(&mut self.pair_geometry, ctx.list.pairs.len(), None);
        }
        let partner = PartnerSide::new(&mut self.partner_forces, &mut self.partner_torques);
        schedule(
            self.pair_forces
                .par_chunks_mut(PAIR_CHUNK)
                .zip(self.pair_touch.par_chunks_mut(PAIR_CHUNK))
                .zip(chunks_or_empty(
                    &mut self.pair_torques,
                    PAIR_CHUNK,
                    ROTATION,
                ))
                .zip(chunks_or_empty(
                    &mut self.pair_springs,
                    PAIR_CHUNK,
                    FRICTION,
                ))
                .zip(chunks_or_empty(&mut self.pair_geometry, PAIR_CHUNK, record)),
            self.parallel,
        )
        .enumerate()
        .map(|(c, ((((forces, touch), torques), s), g))| {
            let own = OwnSide {
                forces,
                torques,
                touch,
            };
            pair_chunk::<RODS, FRICTION, ROTATION, DAMPING>(
                &ctx,
                c * PAIR_CHUNK,
                own,
                &partner,
                s,
                g,
            )
        })
        .reduce(|| MaxOverlap::NONE, MaxOverlap::max)
    }

    /// The gather of every particle (step 4) and what `after` asks for, one task per chunk
    /// of bodies; with `record` the wall contacts are kept, with `traction` each
    /// particle's base and wall force.
    fn gather<const RODS: bool, const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
        &mut self,
        spring_dt: Option<f64>,
        after: After,
        record: bool,
        traction: bool,
    ) -> GatherResult {
        if record {
            reset(&mut self.wall_record, self.bodies.len(), [None; 2]);
            reset(&mut self.base_record, self.list.base_pairs.len(), None);
        }
        let results = PairResults {
            forces: &self.pair_forces,
            torques: &self.pair_torques,
            partner_forces: &self.partner_forces,
            partner_torques: &self.partner_torques,
        };
        let int = Integration {
            dt: self.scene.physics.dt,
            gravity: self.scene.physics.gravity,
            wall_y: self.scene.physics.wall_y,
            after,
        };
        // The gather reads the bodies of other particles only through the pair results,
        // so it may update its own chunk of bodies in place.
        let ctx = Context {
            bodies: &[],
            spins: &[],
            kinds: Kinds {
                props: &self.species_props,
                of: &self.species,
            },
            law: self.scene.physics.contact.clone(),
            reduced_masses: &self.reduced_masses,
            base: &self.scene.base,
            list: &self.list,
            box_size: self.scene.physics.box_size,
            periodic: self.scene.physics.periodic,
            image: MinimumImage::new(self.scene.physics.box_size, self.scene.physics.periodic),
            spring_dt,
        };
        let tips = &self.tips_at_build;
        let all = GatherChunk {
            offset: 0,
            bodies: &mut self.bodies,
            spins: &mut self.spins,
            load_forces: if after == After::KickDrift {
                &mut []
            } else {
                &mut self.load_forces
            },
            load_torques: if after == After::KickDrift || !ROTATION {
                &mut []
            } else {
                &mut self.load_torques
            },
            wall_springs: if FRICTION {
                &mut self.wall_springs
            } else {
                &mut []
            },
            base_springs: if FRICTION {
                &mut self.base_springs
            } else {
                &mut []
            },
            wall_record: &mut self.wall_record,
            base_record: &mut self.base_record,
            fixed_forces: if traction {
                &mut self.fixed_forces
            } else {
                &mut []
            },
        };
        let chunks = all.split(&self.list.base_start, BODY_CHUNK);
        schedule(chunks.into_par_iter(), self.parallel)
            .map(|chunk| {
                gather_chunk::<RODS, FRICTION, ROTATION, DAMPING>(&ctx, &results, &int, chunk, tips)
            })
            .reduce(|| GatherResult::EMPTY, GatherResult::merge)
    }

    /// The blow-up error, in scene indices, when a particle went non-finite or the largest
    /// overlap `worst` passed the scene's overlap_stop.
    fn check_blow_up(&self, non_finite: Option<u32>, worst: MaxOverlap) -> Result<(), EngineError> {
        if let Some(i) = non_finite {
            return Err(EngineError::BlowUp {
                step: self.step,
                particle: self.order[i as usize],
                message: format!(
                    "non-finite force or position (largest overlap δ/r = {:.3}); reduce the time step dt = {:e}",
                    worst.ratio, self.scene.physics.dt
                ),
            });
        }
        if worst.ratio > self.scene.physics.overlap_stop {
            let partner = match Partner::decode(worst.partner) {
                Partner::Particle(j) => Partner::Particle(self.order[j as usize]),
                other => other,
            };
            return Err(EngineError::BlowUp {
                step: self.step,
                particle: self.order[worst.particle as usize],
                message: format!(
                    "overlap δ/r = {:.3} with partner {:?} exceeds overlap_stop = {}; reduce the time step \
                     dt = {:e} or raise k_n",
                    worst.ratio,
                    partner,
                    self.scene.physics.overlap_stop,
                    self.scene.physics.dt
                ),
            });
        }
        Ok(())
    }

    /// The base traction −Σ F_fixed from the per-particle sums of the gather, added in
    /// scene order: the result depends neither on the thread count nor on the slots.
    fn sum_base_traction(&mut self) {
        let fixed = &self.fixed_forces;
        self.base_traction = -self.slot.iter().map(|&k| fixed[k as usize]).sum::<DVec3>();
    }

    /// Contact records of the evaluation just done, from the geometry its force pass kept,
    /// in scene indices, sorted as the lists of an unpermuted engine would give them:
    /// particle pairs by (i, j), i < j, then base contacts by (i, b), then wall contacts
    /// by particle.
    fn collect_records(&mut self) {
        self.records.clear();
        let order = &self.order;
        let bodies = &self.bodies;
        let touching = self
            .list
            .pairs
            .iter()
            .zip(&self.pair_geometry)
            .zip(&self.pair_forces);
        for ((&[i, j], g), &force) in touching {
            let Some(g) = g else { continue };
            let (si, sj) = (order[i as usize], order[j as usize]);
            // The point lies next to the record's first particle, even across a seam.
            self.records.push(if si < sj {
                ContactRecord {
                    i: si,
                    j: sj,
                    force,
                    point: bodies[i as usize].x + g.lever_i,
                }
            } else {
                ContactRecord {
                    i: sj,
                    j: si,
                    force: -force,
                    point: bodies[j as usize].x + g.lever_j,
                }
            });
        }
        self.records.sort_unstable_by_key(|r| (r.i, r.j));
        let base_from = self.records.len();
        for (&[i, b], touch) in self.list.base_pairs.iter().zip(&self.base_record) {
            let Some(t) = touch else { continue };
            self.records.push(ContactRecord {
                i: order[i as usize],
                j: Partner::Base(b).encode(),
                force: t.force,
                point: bodies[i as usize].x + t.lever,
            });
        }
        // Base codes are the base index with a flag bit: sorting the codes sorts by index.
        self.records[base_from..].sort_unstable_by_key(|r| (r.i, r.j));
        for &i in &self.slot {
            let i = i as usize;
            for (e, touch) in self.wall_record[i].iter().enumerate() {
                let Some(t) = touch else { continue };
                self.records.push(ContactRecord {
                    i: order[i],
                    j: Partner::Wall(e as u8).encode(),
                    force: t.force,
                    point: bodies[i].x + t.lever,
                });
            }
        }
        self.pair_geometry = Vec::new();
        self.base_record = Vec::new();
        self.wall_record = Vec::new();
    }

    /// First half kick and drift of every particle; returns the largest tip shift².
    fn kick_drift(&mut self) -> f64 {
        let s = &self.scene.physics;
        let (dt, g, bs, per) = (s.dt, s.gravity, s.box_size, s.periodic);
        let rotation = self.effects.rotation;
        let (species, tips) = (&self.species, &self.tips_at_build);
        let (forces, torques) = (&self.load_forces, &self.load_torques);
        let props = &self.species_props;
        let chunks = self
            .bodies
            .par_chunks_mut(BODY_CHUNK)
            .zip(self.spins.par_chunks_mut(BODY_CHUNK));
        schedule(chunks, self.parallel)
            .enumerate()
            .map(|(c, chunk)| {
                let r = c * BODY_CHUNK..c * BODY_CHUNK + chunk.0.len();
                let t = &tips[r.clone()];
                let l = (
                    &forces[r.clone()],
                    if rotation {
                        &torques[r.clone()]
                    } else {
                        &[][..]
                    },
                );
                let p = Kinds {
                    props,
                    of: &species[r],
                };
                if rotation {
                    kernels::kick_drift_chunk::<true>(chunk, l, p, t, dt, g, bs, per)
                } else {
                    kernels::kick_drift_chunk::<false>(chunk, l, p, t, dt, g, bs, per)
                }
            })
            .reduce(|| 0.0, f64::max)
    }
}

/// A parallel iterator over chunks as the engine runs it: across rayon's threads when
/// `parallel`, otherwise in order on the calling thread (never split, so rayon's pool is
/// not entered). Each chunk's result is the same either way.
fn schedule<I: IndexedParallelIterator>(chunks: I, parallel: bool) -> rayon::iter::MinLen<I> {
    chunks.with_min_len(if parallel { 1 } else { usize::MAX })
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

/// The chunks of `v` (when `active`), or as many empty slices as needed to zip with
/// another chunked array (the buffer of an effect that is off is never allocated).
fn chunks_or_empty<T: Send>(
    v: &mut [T],
    chunk: usize,
    active: bool,
) -> impl IndexedParallelIterator<Item = &mut [T]> {
    if active {
        Either::Left(v.par_chunks_mut(chunk))
    } else {
        Either::Right(rayon::iter::repeat_n((), usize::MAX).map(|_| -> &mut [T] { &mut [] }))
    }
}

/// Stage names of a step for the plan.
fn stages(e: &Effects) -> Vec<String> {
    let geometry = if e.rods {
        "segment–segment"
    } else {
        "sphere–sphere"
    };
    let mut law = String::from("normal spring");
    if e.damping {
        law.push_str(" + dashpot");
    }
    if e.friction {
        law.push_str(" + tangential spring with Coulomb limit");
    }
    let rotate = if e.rods {
        ", exact free-top rotation of q about L and the rod axis"
    } else {
        ""
    };
    vec![
        format!("half kick + drift{rotate} (first step of a call)"),
        "neighbour check: core tips moved > skin/2 → rebuild (cell list, half list, springs carried)".into(),
        format!("pair forces ({geometry}, {law})"),
        format!("base-sphere forces ({law})"),
        format!("gather per particle + wall contacts, half kick, half kick + drift{rotate}"),
    ]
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
        let order = &self.order;
        let mut springs = Vec::new();
        if self.effects.friction {
            // In scene indices and in the order of an unpermuted engine's lists: pairs by
            // (i, j), i < j, with ξ of i relative to j; base pairs by (i, b); wall by i.
            for (k, &[i, j]) in self.list.pairs.iter().enumerate() {
                let xi = self.pair_springs[k];
                if xi != DVec3::ZERO {
                    let (si, sj) = (order[i as usize], order[j as usize]);
                    springs.push(if si < sj {
                        Spring { i: si, j: sj, xi }
                    } else {
                        Spring {
                            i: sj,
                            j: si,
                            xi: -xi,
                        }
                    });
                }
            }
            springs.sort_unstable_by_key(|s| (s.i, s.j));
            let base_from = springs.len();
            for (k, &[i, b]) in self.list.base_pairs.iter().enumerate() {
                if self.base_springs[k] != DVec3::ZERO {
                    springs.push(Spring {
                        i: order[i as usize],
                        j: Partner::Base(b).encode(),
                        xi: self.base_springs[k],
                    });
                }
            }
            // Base codes are the base index with a flag bit: sorting the codes sorts by index.
            springs[base_from..].sort_unstable_by_key(|s| (s.i, s.j));
            for (i, &k) in self.slot.iter().enumerate() {
                for (e, &xi) in self.wall_springs[k as usize].iter().enumerate() {
                    if xi != DVec3::ZERO {
                        springs.push(Spring {
                            i: i as u32,
                            j: Partner::Wall(e as u8).encode(),
                            xi,
                        });
                    }
                }
            }
        }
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
