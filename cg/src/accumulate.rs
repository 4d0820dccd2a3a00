//! Per-frame accumulation of the coarse-grained sums on the y grid (model.md §5–6), for every
//! width at once. What a particle or a contact contributes independently of the width (its
//! mass elements with their weights, a contact's branches with F⊗b) is worked out once per
//! frame, a chunk at a time; the widths then spread those sources over their grids in
//! parallel (each width's sums belong to one task, so they exist once whatever the
//! threads). A source touches only the grid points inside its kernel's support, whose
//! weights [`GridKernel`] gives for the whole window at once.

use chute_formats::{ContactFrame, ParticleFrame, Partner};
use glam::{DQuat, DVec3};
use rayon::prelude::*;

use crate::direct::DirectBands;
use crate::error::CgError;
use crate::field_set::{ContactSums, DirectSums, FieldSums};
use crate::grid_kernel::{
    lanes_sum, multiply_add, Cell, Function, GridKernel, Moments, Pooled, TERMS,
};
use crate::header::SceneInfo;
use crate::params::{FixedConvention, Grid};
use crate::scratch::{self, Scratch};
use crate::tensor::SYMMETRIC_PAIRS;

/// Particles whose mass elements are worked out together before the widths spread them:
/// small enough that a chunk's sources stay in cache while every width reads them.
const PARTICLE_CHUNK: usize = 4096;
/// Contacts whose branches are worked out together (about 1.5 MB of branch geometry).
const CONTACT_CHUNK: usize = 8192;

/// The static part of the accumulation: scene, kernels on their grids and mass elements.
#[derive(Debug, Clone)]
pub struct Accumulator {
    /// Scene geometry and particle properties.
    pub scene: SceneInfo,
    /// One kernel per width, on that width's grid.
    pub kernels: Vec<GridKernel>,
    /// The grid whose cells order the particles and contacts by height (see
    /// `height_order`): that of the first width of the whole width set, also when some
    /// widths are not summed here (read back from a profile folder), so that every width
    /// is summed in the same order as in a run of all widths at once.
    pub order_grid: Grid,
    /// The rise below which a contact branch is level for some width of the whole width
    /// set (the widest's [`crate::Kernel::level_rise`]): such branches are spread width by
    /// width, the others shared (see [`StressSources`]). Of the whole set, as
    /// `order_grid`, so that the sources do not depend on which widths are summed here.
    pub level_rise: f64,
    /// Mass elements along the core.
    pub elements: Vec<(f64, f64)>,
    /// Fixed-body convention of the contact stress.
    pub fixed: FixedConvention,
    /// Orientation histogram bins over [−90°, 90°).
    pub orientation_bins: usize,
}

/// Decoded per-particle data of one frame in f64.
struct Particle {
    centre: DVec3,
    axis: DVec3,
    velocity: DVec3,
    /// Its mass, volume and half core length, from the scene: read here, with the frame's
    /// data at the same index, so that the mass elements read them in height order (read
    /// there, through the particle's index, each missed the cache: a twentieth of a
    /// profile's time).
    mass: f64,
    volume: f64,
    half_core: f64,
    /// v⊗v (symmetric) and (3u⊗u − I)/2, once per particle for all its mass elements.
    flux: [f64; 6],
    order: [f64; 6],
}

/// One contact of a contact frame as stored, with its index in the frame.
#[derive(Clone, Copy, Default)]
struct StoredContact {
    k: u32,
    i: u32,
    j: u32,
    force: [f32; 3],
    point: [f32; 3],
}

/// One contact of a contact frame, decoded and checked against the scene.
struct Contact {
    /// The flowing particle.
    i: usize,
    /// What it touches.
    partner: Partner,
    /// Force on particle i.
    force: DVec3,
    /// Contact point.
    point: DVec3,
}

/// A mass element with what it carries, the same for every width.
struct MassElement {
    /// Its height y_q.
    y: f64,
    /// y_q − y_i, from its particle's centre.
    from_centre: f64,
    /// y_i, its particle's centre.
    centre: f64,
    /// Its mass m and volume.
    mass: f64,
    volume: f64,
    /// Its particle's velocity v, v⊗v (symmetric) and (3u⊗u − I)/2.
    velocity: [f64; 3],
    flux: [f64; 6],
    order: [f64; 6],
}

/// A contact's geometry, the same for every width: its point's height, its branches and
/// (with a fixed body) the force on the flowing particle.
struct ContactGeometry {
    y: f64,
    branches: [Branch; 2],
    /// Branches in use: 1 (a fixed body that only its flowing partner's branch reaches) or 2.
    branch_count: usize,
    fixed_force: Option<DVec3>,
}

/// Rod axis u = q·(1, 0, 0) for a quaternion stored `[x, y, z, w]`.
pub fn rod_axis(q: [f32; 4]) -> DVec3 {
    let q = DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64);
    let length = q.length();
    if length > 0.0 {
        (q / length) * DVec3::X
    } else {
        DVec3::X
    }
}

fn to_dvec(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

impl Accumulator {
    /// The grid of each width.
    pub fn grids(&self) -> impl Iterator<Item = &Grid> {
        self.kernels.iter().map(|k| &k.grid)
    }

    /// Zeroed sums of every width, one [`FieldSums`] per grid point.
    pub fn zero_sums(&self) -> Vec<Vec<FieldSums>> {
        self.zeroed_per_point()
    }

    /// Zeroed contact sums of every width, one [`ContactSums`] per grid point.
    pub fn zero_contact_sums(&self) -> Vec<Vec<ContactSums>> {
        self.zeroed_per_point()
    }

    /// One zero `T` per grid point of every width.
    fn zeroed_per_point<T: Default + Clone>(&self) -> Vec<Vec<T>> {
        self.grids().map(|g| vec![T::default(); g.count]).collect()
    }

    /// Zeroed sums of the direct kinetic stress (symmetric) of every width.
    pub fn zero_direct_sums(&self) -> DirectSums {
        self.zeroed_per_point()
    }

    /// Checks that a particle frame matches the scene and has finite data.
    pub fn check_frame(&self, frame: &ParticleFrame, source: &str) -> Result<(), CgError> {
        let n = self.scene.particle_count();
        let lengths = [
            ("positions", frame.positions.len()),
            ("orientations", frame.orientations.len()),
            ("velocities", frame.velocities.len()),
        ];
        for (name, len) in lengths {
            if len != n {
                return Err(CgError::input(
                    source,
                    format!(
                        "particle frame at step {} has {len} {name}, the header lists {n} particles",
                        frame.step
                    ),
                ));
            }
        }
        let fields: [(&str, &(dyn Fn(usize) -> bool + Sync)); 4] = [
            ("position", &|i| {
                frame.positions[i].iter().all(|x| x.is_finite())
            }),
            ("velocity", &|i| {
                frame.velocities[i].iter().all(|x| x.is_finite())
            }),
            ("orientation", &|i| {
                frame.orientations[i].iter().all(|x| x.is_finite())
            }),
            ("angular velocity", &|i| {
                frame
                    .angular_velocities
                    .get(i)
                    .is_none_or(|w| w.iter().all(|x| x.is_finite()))
            }),
        ];
        for (name, finite) in fields {
            if let Some(i) = (0..n).into_par_iter().find_first(|&i| !finite(i)) {
                return Err(CgError::input(
                    source,
                    format!(
                        "particle frame at step {} (t = {}): particle {i} has a non-finite {name}; the file is damaged or the run blew up",
                        frame.step, frame.time
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The particles of `frame` with a finite centre and velocity, in height order (see
    /// `height_order`); the others carry no usable mass or momentum.
    fn particles_by_height(&self, frame: &ParticleFrame) -> Vec<Particle> {
        let mut particles = Vec::new();
        // Collected by index, straight into place (a filtered parallel collect gathers
        // pieces and copies them); the rare unusable particle is dropped after.
        self.height_order(frame.positions.iter().map(|p| p[1]))
            .into_par_iter()
            .map(|index| self.particle(frame, index as usize))
            .collect_into_vec(&mut particles);
        particles.retain(|p| p.centre.is_finite() && p.velocity.is_finite());
        particles
    }

    /// Particle `index` of `frame` in f64.
    fn particle(&self, frame: &ParticleFrame, index: usize) -> Particle {
        let axis = rod_axis(frame.orientations[index]);
        let velocity = to_dvec(frame.velocities[index]);
        let v = velocity.to_array();
        Particle {
            centre: to_dvec(frame.positions[index]),
            axis,
            velocity,
            mass: self.scene.mass[index],
            volume: self.scene.volume[index],
            half_core: 0.5 * self.scene.core_length[index],
            flux: SYMMETRIC_PAIRS.map(|(a, b)| v[a] * v[b]),
            order: order_dyad(axis),
        }
    }

    /// The mass element at `node` (in half core lengths from the centre) carrying
    /// `fraction` of particle `p`, with what it carries.
    fn mass_element(p: &Particle, (node, fraction): (f64, f64)) -> MassElement {
        let element_y = p.centre.y + p.axis.y * p.half_core * node;
        MassElement {
            y: element_y,
            from_centre: element_y - p.centre.y,
            centre: p.centre.y,
            mass: p.mass * fraction,
            volume: p.volume * fraction,
            velocity: p.velocity.to_array(),
            flux: p.flux,
            order: p.order,
        }
    }

    /// Adds one particle frame's sums (density, momentum, gradients, flux, second moment,
    /// order tensor) to `target` (one slot vector per width) and its particles' orientation
    /// angles to `histogram`.
    pub fn add_particles(
        &self,
        frame: &ParticleFrame,
        target: &mut [Vec<FieldSums>],
        histogram: &mut [f64],
        bands: &mut [DirectBands],
    ) {
        let particles = self.particles_by_height(frame);
        let bins = histogram.len();
        let counts = particles
            .par_iter()
            .fold(
                || vec![0u64; bins],
                |mut counts, p| {
                    counts[orientation_bin(p.axis, bins)] += 1;
                    counts
                },
            )
            .reduce(
                || vec![0u64; bins],
                |a, b| a.iter().zip(&b).map(|(x, y)| x + y).collect(),
            );
        for (h, c) in histogram.iter_mut().zip(counts) {
            *h += c as f64;
        }
        for chunk in particles.chunks(PARTICLE_CHUNK) {
            let elements = self.elements_of(chunk);
            if bands.is_empty() {
                self.for_each_width(target, |kernel, sums| {
                    add_mass_elements(kernel, sums, None, &elements)
                });
            } else {
                self.for_each_width_with(target, bands.par_iter_mut(), |kernel, sums, bands| {
                    add_mass_elements(kernel, sums, Some(bands), &elements)
                });
            }
        }
    }

    /// Empty sums of T^k_direct in the first pass for every width (see [`crate::direct`]).
    pub fn zero_direct_bands(&self) -> Vec<DirectBands> {
        let reach = self.core_reach();
        self.kernels
            .iter()
            .map(|k| DirectBands::new(&k.grid, k.kernel.support, reach))
            .collect()
    }

    /// The farthest a mass element lies from its particle's centre.
    pub fn core_reach(&self) -> f64 {
        let node = self.elements.iter().map(|e| e.0.abs()).fold(0.0, f64::max);
        let core = self.scene.core_length.iter().copied().fold(0.0, f64::max);
        0.5 * core * node
    }

    /// The mass elements of `particles`, in their order.
    fn elements_of(&self, particles: &[Particle]) -> Vec<MassElement> {
        let per_particle = self.elements.len();
        let mut elements = Vec::new();
        // By index, so that each lands in its place (a flattened parallel collect gathers
        // pieces and copies them: a twentieth of a profile's time).
        (0..particles.len() * per_particle)
            .into_par_iter()
            .map(|n| {
                Self::mass_element(
                    &particles[n / per_particle],
                    self.elements[n % per_particle],
                )
            })
            .collect_into_vec(&mut elements);
        elements
    }

    /// Runs `add(kernel, sums, item)` for every width with its item of `items` (one per
    /// width), the widths in parallel.
    fn for_each_width_with<T: Send, I: IndexedParallelIterator>(
        &self,
        target: &mut [Vec<T>],
        items: I,
        add: impl Fn(&GridKernel, &mut [T], I::Item) + Sync,
    ) {
        self.kernels
            .par_iter()
            .zip(target.par_iter_mut())
            .zip(items)
            .with_max_len(1)
            .for_each(|((kernel, sums), item)| add(kernel, sums, item));
    }

    /// Runs `add(kernel, sums)` for every width, the widths in parallel.
    fn for_each_width<T: Send>(
        &self,
        target: &mut [Vec<T>],
        add: impl Fn(&GridKernel, &mut [T]) + Sync,
    ) {
        self.kernels
            .par_iter()
            .zip(target.par_iter_mut())
            .with_max_len(1)
            .for_each(|(kernel, sums)| add(kernel, sums));
    }

    /// Indices of `heights` ordered by grid cell (see [`Accumulator::height_ranks`]):
    /// consecutive items then touch the same grid points, which keeps the sums in cache;
    /// simulators store particles in no height order.
    fn height_order(&self, heights: impl ExactSizeIterator<Item = f32>) -> Vec<u32> {
        let ranks = self.height_ranks(heights);
        let mut order = vec![0u32; ranks.len()];
        for (index, &rank) in ranks.iter().enumerate() {
            order[rank as usize] = index as u32;
        }
        order
    }

    /// The place of each of `heights` in their order by cell of `order_grid` (a stable
    /// counting sort, O(n)).
    fn height_ranks(&self, heights: impl ExactSizeIterator<Item = f32>) -> Vec<u32> {
        let grid = &self.order_grid;
        let cells = grid.count + 1;
        let cell_of: Vec<u32> = heights
            .map(|y| {
                let t = (y as f64 - grid.y_min) / grid.spacing;
                // NaN and heights off the grid go to the end cells.
                (if t.is_nan() {
                    0.0
                } else {
                    t.clamp(0.0, (cells - 1) as f64)
                }) as u32
            })
            .collect();
        let mut start = vec![0u32; cells + 1];
        for &c in &cell_of {
            start[c as usize + 1] += 1;
        }
        for c in 0..cells {
            start[c + 1] += start[c];
        }
        cell_of
            .iter()
            .map(|&c| {
                let rank = start[c as usize];
                start[c as usize] += 1;
                rank
            })
            .collect()
    }

    /// Adds the per-frame kinetic stress `M − P⊗P/ρ` of one frame's sums `frame_sums` to
    /// `target` (grid points with ρ = 0 contribute nothing: there M and P vanish too).
    pub fn add_frame_kinetic_stress(
        &self,
        frame_sums: &[Vec<FieldSums>],
        target: &mut [Vec<FieldSums>],
    ) {
        for (frame, sums) in frame_sums.iter().zip(target.iter_mut()) {
            for (point, sum) in frame.iter().zip(sums.iter_mut()) {
                let rho = point.density;
                if rho <= 0.0 {
                    continue;
                }
                for (n, &(a, b)) in SYMMETRIC_PAIRS.iter().enumerate() {
                    let fluctuation =
                        point.momentum_flux[n] - point.momentum[a] * point.momentum[b] / rho;
                    sum.frame_kinetic_stress[n] += fluctuation;
                }
            }
        }
    }

    /// Adds one contact frame's contact stress and fixed-body force density to `target`,
    /// using the particle centres of the particle frame at the same step.
    pub fn add_contacts(
        &self,
        particles: &ParticleFrame,
        contacts: &ContactFrame,
        target: &mut [Vec<ContactSums>],
        source: &str,
    ) -> Result<(), CgError> {
        let count = contacts.i.len();
        if contacts.j.len() != count
            || contacts.force.len() != count
            || contacts.point.len() != count
        {
            return Err(CgError::input(
                source,
                format!(
                    "contact frame at step {} has {} i, {} j, {} forces and {} points; they must agree",
                    contacts.step,
                    count,
                    contacts.j.len(),
                    contacts.force.len(),
                    contacts.point.len()
                ),
            ));
        }
        let stored = self.contacts_by_height(contacts);
        let chunks = stored
            .par_chunks(CONTACT_CHUNK)
            .map(|chunk| self.chunk_sources(particles, chunk, contacts.step, source))
            .collect::<Result<Vec<_>, CgError>>()?;
        self.for_each_width(target, |kernel, sums| {
            add_contact_sources(kernel, sums, &chunks)
        });
        Ok(())
    }

    /// The σ^c sources of a chunk of contacts (see [`StressSources`]), or the error of the
    /// first contact that makes the frame unusable.
    fn chunk_sources(
        &self,
        particles: &ParticleFrame,
        chunk: &[StoredContact],
        step: u64,
        source: &str,
    ) -> Result<StressSources, CgError> {
        scratch::pool!(SOURCES: (f64, [f64; 9]));
        scratch::pool!(SLOTS: u32);
        let mut sources = StressSources {
            antiderivative: Scratch::empty(&SOURCES),
            near_level: Vec::new(),
            fixed_forces: Vec::new(),
            extent: (f64::INFINITY, f64::NEG_INFINITY),
        };
        let bodies = self.scene.particle_count() + self.scene.base_centres.len() + 1;
        let mut slots = SourceSlots(Scratch::filled(&SLOTS, bodies, u32::MAX));
        for c in chunk {
            let contact = self.checked_contact(c, step, source)?;
            let geometry = self.contact_geometry(particles, &contact);
            self.add_stress_sources(&geometry, &mut slots, &mut sources);
        }
        Ok(sources)
    }

    /// The branches of a contact (contact point to each centre, minimum image) with the
    /// forces on their bodies, and its force on the flowing particle when the partner is
    /// fixed.
    fn contact_geometry(&self, particles: &ParticleFrame, contact: &Contact) -> ContactGeometry {
        let (force, point) = (contact.force, contact.point);
        let centre_i = to_dvec(particles.positions[contact.i]);
        let branch_i = Branch::new(
            force,
            self.scene.minimum_image(centre_i - point),
            (contact.i as u32, centre_i.y),
        );
        let (branch_j, fixed_force) = match contact.partner {
            Partner::Particle(j) => {
                let centre_j = to_dvec(particles.positions[j as usize]);
                let b = Branch::new(
                    -force,
                    self.scene.minimum_image(centre_j - point),
                    (j, centre_j.y),
                );
                (Some(b), None)
            }
            fixed => (self.fixed_branch(fixed, force, point), Some(force)),
        };
        let branch_count = 1 + branch_j.is_some() as usize;
        ContactGeometry {
            y: point.y,
            branches: [branch_i, branch_j.unwrap_or(Branch::NONE)],
            branch_count,
            fixed_force,
        }
    }

    /// The contacts of a frame in the height order of their points (see `height_ranks`),
    /// copied in that order: read in the frame's order and written to their places, so that
    /// the sums read them in order. Read through the order instead, each contact's data
    /// missed the cache (the simulator stores contacts in no height order): a third of the
    /// time of a one-width profile.
    fn contacts_by_height(&self, contacts: &ContactFrame) -> Vec<StoredContact> {
        let ranks = self.height_ranks(contacts.point.iter().map(|p| p[1]));
        let mut stored = vec![StoredContact::default(); ranks.len()];
        for (k, &rank) in ranks.iter().enumerate() {
            stored[rank as usize] = StoredContact {
                k: k as u32,
                i: contacts.i[k],
                j: contacts.j[k],
                force: contacts.force[k],
                point: contacts.point[k],
            };
        }
        stored
    }

    /// A stored contact decoded, or the error that makes the frame unusable: a
    /// particle or base sphere past the header's, or a non-finite force or point. A base
    /// partner must exist whatever the convention: an index past the header's base spheres
    /// is a damaged or foreign file, not a contact to integrate.
    fn checked_contact(
        &self,
        contact: &StoredContact,
        step: u64,
        source: &str,
    ) -> Result<Contact, CgError> {
        let reject = |what: String| {
            CgError::input(
                source,
                format!("contact {} at step {step} {what}", contact.k),
            )
        };
        let n = self.scene.particle_count();
        let bases = self.scene.base_centres.len();
        let i = contact.i as usize;
        if i >= n {
            return Err(reject(format!("names particle {i}, but there are {n}")));
        }
        let force = to_dvec(contact.force);
        let point = to_dvec(contact.point);
        if !(force.is_finite() && point.is_finite()) {
            return Err(reject("has a non-finite force or point".to_string()));
        }
        let partner = Partner::decode(contact.j);
        match partner {
            Partner::Base(b) if b as usize >= bases => Err(reject(format!(
                "names base sphere {b}, but the header lists {bases}"
            ))),
            Partner::Particle(j) if j as usize >= n => Err(reject(format!(
                "names partner particle {j}, but there are {n}"
            ))),
            _ => Ok(Contact {
                i,
                partner,
                force,
                point,
            }),
        }
    }

    /// The fixed body's branch (its force −F and the vector from the contact point to its
    /// "centre") when the convention integrates the contact stress on to it; `None` when
    /// only the flowing particle's branch counts.
    fn fixed_branch(&self, fixed: Partner, force: DVec3, point: DVec3) -> Option<Branch> {
        match (self.fixed, fixed) {
            (FixedConvention::FlowingCentre, _) => None,
            (FixedConvention::FixedCentre, Partner::Base(b)) => {
                // In range: see `checked_contact`.
                let centre = self.scene.base_centres[b as usize];
                let body = (self.scene.particle_count() + b as usize) as u32;
                Some(Branch::new(
                    -force,
                    self.scene.minimum_image(centre - point),
                    (body, centre.y),
                ))
            }
            // The wall's "centre" is the foot of the contact on its plane.
            (FixedConvention::FixedCentre, _) => {
                let wall = self.scene.wall_y.unwrap_or(0.0);
                let body = (self.scene.particle_count() + self.scene.base_centres.len()) as u32;
                Some(Branch::new(
                    -force,
                    DVec3::new(0.0, wall - point.y, 0.0),
                    (body, wall),
                ))
            }
        }
    }

    /// Second pass: adds `Σ m (v − V(y_i))⊗(v − V(y_i)) φ` (symmetric) to `target`,
    /// with `velocity[w][k]` the first pass's CG velocity of width w at grid point k.
    pub fn add_direct_kinetic_stress(
        &self,
        frame: &ParticleFrame,
        velocity: &[Vec<Option<DVec3>>],
        target: &mut [Vec<[f64; 6]>],
    ) {
        let particles = self.particles_by_height(frame);
        let per_particle = self.elements.len();
        for chunk in particles.chunks(PARTICLE_CHUNK) {
            let elements = self.elements_of(chunk);
            let centres: Vec<f64> = chunk.iter().map(|p| p.centre.y).collect();
            self.for_each_width_with(target, velocity.par_iter(), |kernel, sums, field| {
                add_direct_elements(kernel, sums, field, &centres, &elements, per_particle)
            });
        }
    }
}

/// A contact branch b (from the contact point to a centre) with the force F on that
/// centre's body: its dyad F⊗b (row-major), its rise b_y, and the body (a particle, base
/// sphere or the wall, numbered in that order) with the height of the centre it ends at.
#[derive(Clone, Copy)]
struct Branch {
    dyad: [f64; 9],
    rise: f64,
    inverse_rise: f64,
    body: u32,
    end: f64,
}

impl Branch {
    /// The place of a missing second branch.
    const NONE: Branch = Branch {
        dyad: [0.0; 9],
        rise: 0.0,
        inverse_rise: 0.0,
        body: 0,
        end: 0.0,
    };

    /// The branch `branch` to the centre at height `end` of body `body`, which feels
    /// `force`.
    fn new(force: DVec3, branch: DVec3, (body, end): (u32, f64)) -> Branch {
        let (f, b) = (force.to_array(), branch.to_array());
        Branch {
            dyad: std::array::from_fn(|n| f[n / 3] * b[n % 3]),
            rise: branch.y,
            inverse_rise: 1.0 / branch.y,
            body,
            end,
        }
    }

    /// The weight `G = F⊗b / b_y` of its antiderivative sources.
    fn weight(&self) -> [f64; 9] {
        self.dyad.map(|d| d * self.inverse_rise)
    }
}

/// Where each body's centre source is among a chunk's sources (a particle touches about
/// eight others, so its centre is one source, not eight): its index, or `u32::MAX`.
struct SourceSlots(Scratch<u32>);

/// The sources of σ^c of a chunk of contacts, the same for every width. A branch's closed
/// form `F⊗b (Φ(y − c_y) − Φ(y − e_y)) / b_y` (c the contact point, e the centre it ends
/// at) is two antiderivative sources, `G = F⊗b / b_y` at c_y and `−G` at e_y. Sources at
/// one place add up before they are spread: a contact point's branches, and all the
/// branches of the chunk that end at one body's centre (a particle touches about eight
/// others, so a chunk's particle-centre sources are about a quarter of its branches). A
/// branch level for some width (|b_y| below `level_rise`) is kept whole, for each width
/// to spread as its rule for level branches says.
struct StressSources {
    /// Antiderivative sources `(height, G)`; their weights sum to zero.
    antiderivative: Scratch<(f64, [f64; 9])>,
    /// The nearly level branches, with the height of their contact point.
    near_level: Vec<(f64, Branch)>,
    /// Forces on flowing particles from fixed bodies, at their contact points: the
    /// interaction force density, `F φ(y − c_y)`.
    fixed_forces: Vec<(f64, [f64; 3])>,
    /// Lowest and highest height of a contact point or branch end.
    extent: (f64, f64),
}

impl Accumulator {
    /// Adds the σ^c sources of a contact to `sources`; `slots` says where each body's
    /// centre source is in them.
    fn add_stress_sources(
        &self,
        contact: &ContactGeometry,
        slots: &mut SourceSlots,
        sources: &mut StressSources,
    ) {
        let mut at_contact = None;
        for b in &contact.branches[..contact.branch_count] {
            let (low, high) = sources.extent;
            sources.extent = (
                low.min(contact.y).min(b.end),
                high.max(contact.y).max(b.end),
            );
            if b.rise.abs() < self.level_rise {
                sources.near_level.push((contact.y, *b));
                continue;
            }
            let weight = b.weight();
            let sum = at_contact.get_or_insert([0.0; 9]);
            add_scaled(sum, &weight, 1.0);
            let slot = &mut slots.0[b.body as usize];
            if *slot == u32::MAX {
                *slot = sources.antiderivative.len() as u32;
                sources.antiderivative.push((b.end, [0.0; 9]));
            }
            add_scaled(&mut sources.antiderivative[*slot as usize].1, &weight, -1.0);
        }
        if let Some(weight) = at_contact {
            sources.antiderivative.push((contact.y, weight));
        }
        if let Some(force) = contact.fixed_force {
            sources.fixed_forces.push((contact.y, force.to_array()));
        }
    }
}

/// Defines `$name` (documented by `$doc`), which runs `$body` compiled for AVX2 where the
/// processor has it (`$avx2`) and as built otherwise. The build targets baseline x86-64,
/// whose vectors are half as wide and which rounds to integers (a window's first index)
/// through library calls. Both give the same numbers, bit for bit: the vector instructions
/// round as the scalar ones and nothing is reordered or fused.
macro_rules! with_avx2_if_present {
    ($(#[$doc:meta])* fn $name:ident = $body:ident, $avx2:ident ($($arg:ident: $ty:ty),*)) => {
        $(#[$doc])*
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the processor has AVX2.
                return unsafe { $avx2($($arg),*) };
            }
            $body($($arg),*)
        }

        #[doc = concat!("`", stringify!($body), "` compiled for AVX2 (what it calls is inlined into it).")]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx2($($arg: $ty),*) {
            $body($($arg),*)
        }
    };
}

with_avx2_if_present! {
    /// Adds the mass elements' fields to one width's sums (see [`spread_mass_elements`]).
    fn add_mass_elements = spread_mass_elements, spread_mass_elements_avx2(
        kernel: &GridKernel,
        sums: &mut [FieldSums],
        bands: Option<&mut DirectBands>,
        elements: &[MassElement]
    )
}

with_avx2_if_present! {
    /// Adds the direct kinetic stress of the elements to one width's sums (see
    /// [`spread_direct_elements`]).
    fn add_direct_elements = spread_direct_elements, spread_direct_elements_avx2(
        kernel: &GridKernel,
        sums: &mut [[f64; 6]],
        field: &[Option<DVec3>],
        centres: &[f64],
        elements: &[MassElement],
        per_particle: usize
    )
}

with_avx2_if_present! {
    /// Adds a frame's contact sources to one width's sums (see [`spread_contact_sources`]).
    fn add_contact_sources = spread_contact_sources, spread_contact_sources_avx2(
        kernel: &GridKernel, sums: &mut [ContactSums], chunks: &[StressSources]
    )
}

/// A grid point's row in a [`RowBuffer`] of mass elements: 16 weights taken with φ (m, the
/// volume, m v, m v⊗v and five of m (3u⊗u − I)/2), then the sixth with ρD_y and two lanes
/// of padding, then m and m v taken with the gradient kernel: whole aligned vectors of
/// four, so that an element's row written at one point is read whole at the next element
/// (a load across two narrower stores waits for both to retire).
const MASS_LANES: usize = 24;

/// The lanes of a row of `N` values, aligned to a 32-byte vector.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
struct Lanes<const N: usize>([f64; N]);

/// Sums of a chunk of sources at the grid points their supports reach (`lo..lo + rows`),
/// one contiguous row of `N` lanes per point: a source adds a few whole vectors to each
/// row, where the fields of [`FieldSums`] are scattered over 320 bytes.
struct RowBuffer<const N: usize> {
    lo: usize,
    rows: Vec<Lanes<N>>,
}

impl<const N: usize> RowBuffer<N> {
    /// Rows for the grid points within the support of sources at heights `heights`.
    fn covering(kernel: &GridKernel, heights: impl Iterator<Item = f64>) -> RowBuffer<N> {
        let (low, high) = extent(heights);
        let support = kernel.kernel.support;
        let range = if low <= high {
            kernel.grid.range(low - support, high + support)
        } else {
            0..0
        };
        RowBuffer {
            lo: range.start,
            rows: vec![Lanes([0.0; N]); range.len()],
        }
    }

    /// The row of grid point k.
    #[inline(always)]
    fn row(&mut self, k: usize) -> &mut [f64; N] {
        &mut self.rows[k - self.lo].0
    }

    /// `(k, row)` of every point held.
    fn points(&self) -> impl Iterator<Item = (usize, &[f64; N])> {
        self.rows
            .iter()
            .enumerate()
            .map(|(n, r)| (self.lo + n, &r.0))
    }
}

/// Adds the mass elements' fields to one width's sums: ρ, the solid fraction, P, M and the
/// order density with φ, ∂ρ and ∂P with the gradient kernel, ρD_y with (y − y_i)² φ (the
/// Gaussian advanced along the grid by its recurrence: cheaper than an exponential per
/// point); and, given `bands`, the sums of T^k_direct (see [`crate::direct`]).
#[inline(always)]
fn spread_mass_elements(
    kernel: &GridKernel,
    sums: &mut [FieldSums],
    mut bands: Option<&mut DirectBands>,
    elements: &[MassElement],
) {
    let (grid, k) = (&kernel.grid, &kernel.kernel);
    let mut buffer = RowBuffer::<MASS_LANES>::covering(kernel, elements.iter().map(|e| e.y));
    for e in elements {
        let m = e.mass;
        let mut value = [0.0; 16];
        value[0] = m;
        value[1] = e.volume;
        for a in 0..3 {
            value[2 + a] = m * e.velocity[a];
        }
        for n in 0..6 {
            value[5 + n] = m * e.flux[n];
        }
        for n in 0..5 {
            value[11 + n] = m * e.order[n];
        }
        let last_order = m * e.order[5];
        let gradient = [m, value[2], value[3], value[4]];
        let (between, t) = interpolation_place(grid, grid.count, e.centre);
        let direct = DirectBands::weights(m, e.velocity, t);
        for (point, offset, phi) in k.on_grid(grid, e.y) {
            if let Some(bands) = bands.as_deref_mut() {
                for (s, w) in bands.slot(point, between).iter_mut().zip(&direct) {
                    *s += w * phi;
                }
            }
            let row = buffer.row(point);
            for (r, w) in row.iter_mut().zip(&value) {
                *r += w * phi;
            }
            // y − y_i = (y − y_q) + (y_q − y_i).
            let from_centre = offset + e.from_centre;
            let middle = [
                last_order * phi,
                m * phi * from_centre * from_centre,
                0.0,
                0.0,
            ];
            for (r, v) in row[16..20].iter_mut().zip(&middle) {
                *r += v;
            }
            let dphi = k.gradient_from_value(offset, phi);
            for (r, w) in row[20..].iter_mut().zip(&gradient) {
                *r += w * dphi;
            }
        }
    }
    for (point, row) in buffer.points() {
        let sum = &mut sums[point];
        sum.density += row[0];
        sum.volume_fraction += row[1];
        for a in 0..3 {
            sum.momentum[a] += row[2 + a];
            sum.momentum_gradient[a] += row[21 + a];
        }
        for n in 0..6 {
            sum.momentum_flux[n] += row[5 + n];
        }
        for n in 0..5 {
            sum.order_density[n] += row[11 + n];
        }
        sum.order_density[5] += row[16];
        sum.second_moment += row[17];
        sum.density_gradient += row[20];
    }
}

/// Adds the fluctuations about the first pass's velocity `field` at each particle centre
/// (`centres`, the particles of `elements` in groups of `per_particle`) to one width's
/// direct sums.
#[inline(always)]
fn spread_direct_elements(
    kernel: &GridKernel,
    sums: &mut [[f64; 6]],
    field: &[Option<DVec3>],
    centres: &[f64],
    elements: &[MassElement],
    per_particle: usize,
) {
    // Six lanes used, eight held: two whole vectors.
    let mut buffer = RowBuffer::<8>::covering(kernel, elements.iter().map(|e| e.y));
    for (&centre, group) in centres.iter().zip(elements.chunks(per_particle)) {
        let Some(local) = interpolate(&kernel.grid, field, centre) else {
            continue;
        };
        let v = group[0].velocity;
        let fluctuation = [v[0] - local.x, v[1] - local.y, v[2] - local.z];
        let dyad = SYMMETRIC_PAIRS.map(|(a, b)| fluctuation[a] * fluctuation[b]);
        for e in group {
            let mut weight = [0.0; 8];
            for (w, d) in weight.iter_mut().zip(&dyad) {
                *w = d * e.mass;
            }
            for (point, _, phi) in kernel.kernel.on_grid(&kernel.grid, e.y) {
                for (r, w) in buffer.row(point).iter_mut().zip(&weight) {
                    *r += w * phi;
                }
            }
        }
    }
    for (point, row) in buffer.points() {
        for (sum, r) in sums[point].iter_mut().zip(row) {
            *sum += r;
        }
    }
}

/// Lowest and highest of `heights`.
fn extent(heights: impl Iterator<Item = f64>) -> (f64, f64) {
    heights.fold((f64::INFINITY, f64::NEG_INFINITY), |(low, high), y| {
        (low.min(y), high.max(y))
    })
}

/// Calls `add(k, Σ weights φ)` at every point k the moments reach.
#[inline(always)]
fn add_values<const C: usize>(
    kernel: &GridKernel,
    moments: &Moments<C>,
    mut add: impl FnMut(usize, [f64; C]),
) where
    Cell<C>: Pooled,
{
    let table = kernel.table(Function::Value);
    for k in kernel.points_reached(moments) {
        let mut by_value = [[0.0; TERMS]; C];
        kernel.window(moments, k, |cell, e| {
            for (s, m) in by_value.iter_mut().zip(cell) {
                multiply_add(s, m, &table[e]);
            }
        });
        add(k, by_value.map(|s| lanes_sum(&s)));
    }
}

/// A frame's sources of σ^c and of the interaction force density spread over one width's
/// grid: the antiderivative sources through Φ, the nearly level branches as this width's
/// rule says (a level one as `F⊗b φ` at its middle, see [`crate::Kernel::is_level`], any
/// other as its two antiderivative sources), the fixed bodies' forces through φ.
#[inline(always)]
fn spread_contact_sources(kernel: &GridKernel, sums: &mut [ContactSums], chunks: &[StressSources]) {
    let (low, high) = chunks
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), c| {
            (l.min(c.extent.0), h.max(c.extent.1))
        });
    let mut stress = kernel.moments::<9>((low, high));
    let mut force = kernel.moments::<3>(extent(
        chunks
            .iter()
            .flat_map(|c| c.fixed_forces.iter().map(|f| f.0)),
    ));
    for sources in chunks {
        add_chunk_sources(kernel, sums, sources, (&mut stress, &mut force));
    }
    add_antiderivatives(kernel, &stress, sums);
    add_values(kernel, &force, |k, f| {
        for (sum, f) in sums[k].base_force.iter_mut().zip(f) {
            *sum += f;
        }
    });
}

/// Adds a chunk's sources to the moments of σ^c and of the fixed bodies' forces, its level
/// branches straight to the sums.
#[inline(always)]
fn add_chunk_sources(
    kernel: &GridKernel,
    sums: &mut [ContactSums],
    sources: &StressSources,
    (stress, force): (&mut Moments<9>, &mut Moments<3>),
) {
    for (p, weight) in &sources.antiderivative {
        kernel.add(stress, *p, weight);
    }
    for (y, force_at) in &sources.fixed_forces {
        kernel.add(force, *y, force_at);
    }
    for (y, b) in &sources.near_level {
        if kernel.kernel.is_level(b.rise) {
            for (k, _, phi) in kernel.kernel.on_grid(&kernel.grid, y + 0.5 * b.rise) {
                add_scaled(&mut sums[k].contact_stress, &b.dyad, phi);
            }
        } else {
            let weight = b.weight();
            kernel.add(stress, *y, &weight);
            kernel.add(stress, b.end, &weight.map(|g| -g));
        }
    }
}

/// Adds `Σ G Φ(y_k − p)` of a frame's antiderivative sources in `stress` to the σ^c of
/// the points up to the last its cells reach: the window's cells through the table of Φ,
/// the sources below it as `G/A`. Above, they add nothing: their weights sum to zero
/// (each branch is `G` at its contact point and `−G` at its end).
#[inline(always)]
fn add_antiderivatives(kernel: &GridKernel, stress: &Moments<9>, sums: &mut [ContactSums]) {
    let table = kernel.table(Function::Antiderivative);
    let integral = kernel.kernel.integral();
    let mut running = (0, stress.below());
    let reached = kernel.points_reached(stress);
    // Below the cells, only the sources below every window add (Φ = 1/A there).
    let from = if stress.below() == [0.0; 9] {
        reached.start
    } else {
        0
    };
    for (k, point) in sums.iter_mut().enumerate().take(reached.end).skip(from) {
        let mut inside = [[0.0; TERMS]; 9];
        kernel.window(stress, k, |cell, e| {
            for (s, m) in inside.iter_mut().zip(cell) {
                multiply_add(s, m, &table[e]);
            }
        });
        let below = kernel.weights_below(stress, k, &mut running);
        for ((sum, s), b) in point.contact_stress.iter_mut().zip(&inside).zip(below) {
            *sum += lanes_sum(s) + b * integral;
        }
    }
}

/// `target += weight · factor`, component by component: both read whole into locals and
/// `target` written whole, which the compiler turns into vector loads, adds and stores (it
/// cannot prove the two apart after inlining).
#[inline(always)]
fn add_scaled<const N: usize>(target: &mut [f64; N], weight: &[f64; N], factor: f64) {
    let (before, weight) = (*target, *weight);
    *target = std::array::from_fn(|i| before[i] + weight[i] * factor);
}

/// (3u⊗u − I)/2 of a rod axis u (symmetric), whose mass-weighted mean is the order tensor.
fn order_dyad(axis: DVec3) -> [f64; 6] {
    let u = axis.to_array();
    SYMMETRIC_PAIRS.map(|(a, b)| {
        let identity = if a == b { 1.0 } else { 0.0 };
        0.5 * (3.0 * u[a] * u[b] - identity)
    })
}

/// Bin of the orientation histogram (`bins` over [−90°, 90°)) of the nematic angle of a rod
/// axis projected on the x–y plane: u and −u are one orientation, so the angle is folded.
fn orientation_bin(axis: DVec3, bins: usize) -> usize {
    use std::f64::consts::{FRAC_PI_2, PI};
    let folded = (axis.y.atan2(axis.x) + FRAC_PI_2).rem_euclid(PI);
    ((folded / PI * bins as f64) as usize).min(bins - 1)
}

/// Where height y lies for a linear interpolation on `count` points of `grid`: the point
/// below it (the end points outside the grid) and the fraction of the way to the next.
#[inline(always)]
pub fn interpolation_place(grid: &Grid, count: usize, y: f64) -> (usize, f64) {
    let position = ((y - grid.y_min) / grid.spacing).clamp(0.0, (count - 1) as f64);
    let below = position.floor() as usize;
    (below, position - below as f64)
}

/// Linear interpolation of a grid field at height y; a missing neighbour is replaced by
/// the nearest defined value (none when the whole field is missing). Outside the grid the
/// end value is used.
pub fn interpolate(grid: &Grid, field: &[Option<DVec3>], y: f64) -> Option<DVec3> {
    let (below, t) = interpolation_place(grid, field.len(), y);
    interpolation_ends(field, below).map(|(a, b)| a + (b - a) * t)
}

/// The values a field is interpolated between from point `below` up: those of `below` and
/// the point after it (the last point at the grid's top) where both are defined, else the
/// one defined twice, else the nearest defined above or below twice; none where the whole
/// field is missing.
pub fn interpolation_ends(field: &[Option<DVec3>], below: usize) -> Option<(DVec3, DVec3)> {
    let above = (below + 1).min(field.len() - 1);
    match (field[below], field[above]) {
        (Some(a), Some(b)) => Some((a, b)),
        (Some(a), None) => Some((a, a)),
        (None, Some(b)) => Some((b, b)),
        (None, None) => {
            let nearest_above = field[above..].iter().flatten().next();
            let nearest_below = field[..below].iter().rev().flatten().next();
            nearest_above.or(nearest_below).map(|&v| (v, v))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rod_axis_rotates_x() {
        // 90° about z takes x to y.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let u = rod_axis([0.0, 0.0, h, h]);
        assert!((u - DVec3::Y).length() < 1e-6);
    }
}
