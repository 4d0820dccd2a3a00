//! The force evaluation of a step as the engine drives it: the pair stage, then the
//! gather (fixed contacts, sums, integration), each a parallel pass of tasks run through
//! the one dispatch (`crate::dispatch`); and the kick–drift that starts a call.

use glam::DVec3;
use rayon::iter::Either;
use rayon::prelude::*;

use chute_formats::Partner;
use chute_model::engine::EngineError;

use crate::contact::{Context, MaxOverlap};
use crate::dispatch;
use crate::gather::{GatherChunk, GatherResult, GatherTask, PairResults};
use crate::integrate::{After, Integration, KickDriftTask};
use crate::pairs::{OwnSide, PairTask, PartnerSide};
use crate::particles::Kinds;

use super::{reset, CpuEngine, BODY_CHUNK, PAIR_CHUNK};

impl CpuEngine {
    /// The force evaluation: pair forces, then the gather and what `after` asks for; with
    /// `record`, the contact records; at the evaluations whose forces outlast the call, the
    /// base traction.
    pub(super) fn evaluate(
        &mut self,
        spring_dt: Option<f64>,
        after: After,
        record: bool,
    ) -> Result<GatherResult, EngineError> {
        let contact_worst = self.contact_forces(spring_dt, record);
        // Only the forces of the last step of a call (and of a load) remain readable, so
        // only those evaluations sum the base traction.
        let traction = after != After::KickDrift;
        let gathered = self.gather(spring_dt, after, record, traction);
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
    fn contact_forces(&mut self, spring_dt: Option<f64>, record: bool) -> MaxOverlap {
        let effects = self.effects;
        let ctx = Context::new(
            &self.scene,
            &self.bodies,
            &self.spins,
            Kinds {
                props: &self.species_props,
                of: &self.species,
            },
            &self.reduced_masses,
            &self.list,
            spring_dt,
        );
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
                    effects.rotation,
                ))
                .zip(chunks_or_empty(
                    &mut self.pair_springs,
                    PAIR_CHUNK,
                    effects.friction,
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
            let task = PairTask {
                ctx: &ctx,
                offset: c * PAIR_CHUNK,
                own,
                partner: &partner,
                springs: s,
                geometry: g,
            };
            dispatch::run(&effects, task)
        })
        .reduce(|| MaxOverlap::NONE, MaxOverlap::max)
    }

    /// The gather of every particle (step 4) and what `after` asks for, one task per chunk
    /// of bodies; with `record` the wall contacts are kept, with `traction` each
    /// particle's base and wall force.
    fn gather(
        &mut self,
        spring_dt: Option<f64>,
        after: After,
        record: bool,
        traction: bool,
    ) -> GatherResult {
        let effects = self.effects;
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
        let ctx = Context::new(
            &self.scene,
            &[],
            &[],
            Kinds {
                props: &self.species_props,
                of: &self.species,
            },
            &self.reduced_masses,
            &self.list,
            spring_dt,
        );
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
            load_torques: if after == After::KickDrift || !effects.rotation {
                &mut []
            } else {
                &mut self.load_torques
            },
            wall_springs: if effects.friction {
                &mut self.wall_springs
            } else {
                &mut []
            },
            base_springs: if effects.friction {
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
                let task = GatherTask {
                    ctx: &ctx,
                    results: &results,
                    int: &int,
                    chunk,
                    tips,
                };
                dispatch::run(&effects, task)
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

    /// First half kick and drift of every particle; returns the largest tip shift².
    pub(super) fn kick_drift(&mut self) -> f64 {
        let s = &self.scene.physics;
        let (dt, g, bs, per) = (s.dt, s.gravity, s.box_size, s.periodic);
        let effects = self.effects;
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
                let task = KickDriftTask {
                    particles: chunk,
                    loads: (
                        &forces[r.clone()],
                        if effects.rotation {
                            &torques[r.clone()]
                        } else {
                            &[][..]
                        },
                    ),
                    tips: &tips[r.clone()],
                    kinds: Kinds {
                        props,
                        of: &species[r],
                    },
                    dt,
                    gravity: g,
                    box_size: bs,
                    periodic: per,
                };
                dispatch::run(&effects, task)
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
