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

use crate::error::CgError;
use crate::field_set::{DirectSums, FieldSums};
use crate::grid_kernel::{GridKernel, Window};
use crate::header::SceneInfo;
use crate::params::{FixedConvention, Grid};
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
        self.grids()
            .map(|g| vec![FieldSums::default(); g.count])
            .collect()
    }

    /// Zeroed sums of the direct kinetic stress (symmetric) of every width.
    pub fn zero_direct_sums(&self) -> DirectSums {
        self.grids().map(|g| vec![[0.0; 6]; g.count]).collect()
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
        let fields: [(&str, &dyn Fn(usize) -> bool); 4] = [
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
            if let Some(i) = (0..n).find(|&i| !finite(i)) {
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

    /// The particles of `frame` with a finite centre and velocity, with their indices, in
    /// height order (see `height_order`); the others carry no usable mass or momentum.
    fn particles_by_height(&self, frame: &ParticleFrame) -> Vec<(usize, Particle)> {
        self.height_order(frame.positions.iter().map(|p| p[1]))
            .into_iter()
            .map(|index| (index as usize, self.particle(frame, index as usize)))
            .filter(|(_, p)| p.centre.is_finite() && p.velocity.is_finite())
            .collect()
    }

    /// Particle `index` of `frame` in f64.
    fn particle(&self, frame: &ParticleFrame, index: usize) -> Particle {
        Particle {
            centre: to_dvec(frame.positions[index]),
            axis: rod_axis(frame.orientations[index]),
            velocity: to_dvec(frame.velocities[index]),
        }
    }

    /// The mass elements of particle `index`, with what they carry.
    fn mass_elements<'a>(
        &'a self,
        index: usize,
        p: &'a Particle,
    ) -> impl Iterator<Item = MassElement> + 'a {
        let half_core = 0.5 * self.scene.core_length[index];
        let v = p.velocity.to_array();
        let flux = SYMMETRIC_PAIRS.map(|(a, b)| v[a] * v[b]);
        let order = order_dyad(p.axis);
        self.elements.iter().map(move |&(node, fraction)| {
            let element_y = p.centre.y + p.axis.y * half_core * node;
            MassElement {
                y: element_y,
                from_centre: element_y - p.centre.y,
                mass: self.scene.mass[index] * fraction,
                volume: self.scene.volume[index] * fraction,
                velocity: v,
                flux,
                order,
            }
        })
    }

    /// Adds one particle frame's sums (density, momentum, gradients, flux, second moment,
    /// order tensor) to `target` (one slot vector per width) and its particles' orientation
    /// angles to `histogram`.
    pub fn add_particles(
        &self,
        frame: &ParticleFrame,
        target: &mut [Vec<FieldSums>],
        histogram: &mut [f64],
    ) {
        let particles = self.particles_by_height(frame);
        for (_, p) in &particles {
            histogram[orientation_bin(p.axis, histogram.len())] += 1.0;
        }
        for chunk in particles.chunks(PARTICLE_CHUNK) {
            let elements: Vec<MassElement> = chunk
                .par_iter()
                .flat_map_iter(|(index, p)| self.mass_elements(*index, p))
                .collect();
            self.for_each_width(target, |kernel, sums| {
                add_mass_elements(kernel, sums, &elements)
            });
        }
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
        target: &mut [Vec<FieldSums>],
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
        let mut slots =
            vec![NO_SOURCE; self.scene.particle_count() + self.scene.base_centres.len() + 1];
        for chunk in stored.chunks(CONTACT_CHUNK) {
            let geometry = chunk
                .par_iter()
                .map(|c| {
                    let contact = self.checked_contact(c, contacts.step, source)?;
                    Ok(self.contact_geometry(particles, &contact))
                })
                .collect::<Result<Vec<_>, CgError>>()?;
            let sources = self.stress_sources(&geometry, &mut slots);
            self.for_each_width(target, |kernel, sums| {
                add_contact_sources(kernel, sums, &sources)
            });
        }
        Ok(())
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
        for chunk in particles.chunks(PARTICLE_CHUNK) {
            let elements: Vec<MassElement> = chunk
                .par_iter()
                .flat_map_iter(|(index, p)| self.mass_elements(*index, p))
                .collect();
            let centres: Vec<f64> = chunk.iter().map(|(_, p)| p.centre.y).collect();
            let per_particle = self.elements.len();
            self.kernels
                .par_iter()
                .zip(target.par_iter_mut())
                .zip(velocity.par_iter())
                .with_max_len(1)
                .for_each(|((kernel, sums), field)| {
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

/// The slot of a body without a source yet (see [`Accumulator::stress_sources`]).
const NO_SOURCE: u32 = u32::MAX;

/// The sources of σ^c of a chunk of contacts, the same for every width. A branch's closed
/// form `F⊗b (Φ(y − c_y) − Φ(y − e_y)) / b_y` (c the contact point, e the centre it ends
/// at) is two antiderivative sources, `G = F⊗b / b_y` at c_y and `−G` at e_y. Sources at
/// one place add up before they are spread: a contact point's branches, and all the
/// branches of the chunk that end at one body's centre (a particle touches about eight
/// others, so a chunk's particle-centre sources are about a quarter of its branches). A
/// branch level for some width (|b_y| below `level_rise`) is kept whole, for each width
/// to spread as its rule for level branches says.
#[derive(Default)]
struct StressSources {
    /// Antiderivative sources `(height, G)`; their weights sum to zero.
    antiderivative: Vec<(f64, [f64; 9])>,
    /// The nearly level branches, with the height of their contact point.
    near_level: Vec<(f64, Branch)>,
    /// Forces on flowing particles from fixed bodies, at their contact points: the
    /// interaction force density, `F φ(y − c_y)`.
    fixed_forces: Vec<(f64, [f64; 3])>,
    /// Lowest and highest height of a contact point or branch end.
    extent: (f64, f64),
}

impl Accumulator {
    /// The σ^c sources of the contacts `geometry`; `slots` (one per body, all
    /// [`NO_SOURCE`]) says where a body's centre source is while the chunk is gathered and
    /// is left as it was given.
    fn stress_sources(&self, geometry: &[ContactGeometry], slots: &mut [u32]) -> StressSources {
        let mut sources = StressSources {
            extent: (f64::INFINITY, f64::NEG_INFINITY),
            ..StressSources::default()
        };
        let mut bodies = Vec::new();
        for contact in geometry {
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
                let slot = &mut slots[b.body as usize];
                if *slot == NO_SOURCE {
                    *slot = sources.antiderivative.len() as u32;
                    sources.antiderivative.push((b.end, [0.0; 9]));
                    bodies.push(b.body);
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
        for body in bodies {
            slots[body as usize] = NO_SOURCE;
        }
        sources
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
        kernel: &GridKernel, sums: &mut [FieldSums], elements: &[MassElement]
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
    /// Adds a chunk's contact sources to one width's sums (see [`spread_contact_sources`]).
    fn add_contact_sources = spread_contact_sources, spread_contact_sources_avx2(
        kernel: &GridKernel, sums: &mut [FieldSums], sources: &StressSources
    )
}

/// Adds the mass elements' fields to one width's sums: ρ, the solid fraction, P, M and the
/// order density with φ, ∂ρ and ∂P with the gradient kernel, ρD_y with (y − y_i)² φ (the
/// Gaussian advanced along the grid by its recurrence: cheaper than a window's polynomials
/// for the 22 sums a point gets, which dominate).
#[inline(always)]
fn spread_mass_elements(kernel: &GridKernel, sums: &mut [FieldSums], elements: &[MassElement]) {
    let (grid, kernel) = (&kernel.grid, &kernel.kernel);
    for e in elements {
        for (k, offset, phi) in kernel.on_grid(grid, e.y) {
            let point = &mut sums[k];
            let mphi = e.mass * phi;
            let mdphi = e.mass * kernel.gradient_from_value(offset, phi);
            point.density += mphi;
            point.volume_fraction += e.volume * phi;
            point.density_gradient += mdphi;
            add_scaled(&mut point.momentum, &e.velocity, mphi);
            add_scaled(&mut point.momentum_gradient, &e.velocity, mdphi);
            add_scaled(&mut point.momentum_flux, &e.flux, mphi);
            add_scaled(&mut point.order_density, &e.order, mphi);
            // y − y_i = (y − y_q) + (y_q − y_i).
            let from_centre = offset + e.from_centre;
            point.second_moment += mphi * from_centre * from_centre;
        }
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
    for (&centre, group) in centres.iter().zip(elements.chunks(per_particle)) {
        let Some(local) = interpolate(&kernel.grid, field, centre) else {
            continue;
        };
        let v = group[0].velocity;
        let fluctuation = [v[0] - local.x, v[1] - local.y, v[2] - local.z];
        let dyad = SYMMETRIC_PAIRS.map(|(a, b)| fluctuation[a] * fluctuation[b]);
        for e in group {
            for (k, _, phi) in kernel.kernel.on_grid(&kernel.grid, e.y) {
                add_scaled(&mut sums[k], &dyad, e.mass * phi);
            }
        }
    }
}

/// A chunk's sources of σ^c and of the interaction force density spread over one width's
/// grid: the antiderivative sources through Φ, the nearly level branches as this width's
/// rule says (a level one as `F⊗b φ` at its middle, see [`crate::Kernel::is_level`], any
/// other as its two antiderivative sources), the fixed bodies' forces through φ.
#[inline(always)]
fn spread_contact_sources(kernel: &GridKernel, sums: &mut [FieldSums], sources: &StressSources) {
    let mut window = kernel.window();
    let mut buffer = StressBuffer::covering(kernel, sources.extent, sums.len());
    for (p, weight) in &sources.antiderivative {
        add_antiderivative_source(kernel, &mut window, &mut buffer, *p, weight);
    }
    for (y, b) in &sources.near_level {
        if kernel.kernel.is_level(b.rise) {
            add_value_source(kernel, &mut window, sums, y + 0.5 * b.rise, |p, phi| {
                add_scaled(&mut p.contact_stress, &b.dyad, phi)
            });
        } else {
            let weight = b.weight();
            add_antiderivative_source(kernel, &mut window, &mut buffer, *y, &weight);
            let opposite = weight.map(|g| -g);
            add_antiderivative_source(kernel, &mut window, &mut buffer, b.end, &opposite);
        }
    }
    for (y, force) in &sources.fixed_forces {
        add_value_source(kernel, &mut window, sums, *y, |p, phi| {
            add_scaled(&mut p.base_force, force, phi)
        });
    }
    buffer.add_into(sums);
}

/// Adds `weight · Φ(y_k − p)` of an antiderivative source at `p` to the buffer.
#[inline(always)]
fn add_antiderivative_source(
    kernel: &GridKernel,
    window: &mut Window,
    buffer: &mut StressBuffer,
    p: f64,
    weight: &[f64; 9],
) {
    kernel.antiderivatives(p, window);
    let points = &window.values[..kernel.points()];
    buffer.add(window.first, weight, points, kernel.kernel.integral());
}

/// σ^c of a chunk of contacts at the grid points it reaches (`lo..lo + len`),
/// component-major: a source's window is then nine multiply-adds over contiguous points,
/// which the compiler vectorises (the nine components of one point, 320 bytes from the
/// next point's, it does not). Above its window a source's Φ is the constant 1/A, added
/// as a step where the window ends, which [`StressBuffer::add_into`] sums up; the sources'
/// weights sum to zero, so the steps add up to nothing above the last window.
struct StressBuffer {
    lo: i64,
    len: usize,
    columns: Vec<f64>,
    steps: Vec<f64>,
}

impl StressBuffer {
    /// The buffer of the grid points (of `count`) that windows of sources within
    /// `extent` reach.
    fn covering(kernel: &GridKernel, (low, high): (f64, f64), count: usize) -> StressBuffer {
        let (lo, hi) = if low <= high {
            let lo = kernel.first_index(low).clamp(0, count as i64);
            (
                lo,
                (kernel.first_index(high) + kernel.points() as i64).clamp(lo, count as i64),
            )
        } else {
            (0, 0)
        };
        let len = (hi - lo) as usize;
        StressBuffer {
            lo,
            len,
            columns: vec![0.0; 9 * len],
            steps: vec![0.0; 9 * len],
        }
    }

    /// Adds `weight · values[n]` at grid point `first + n` (those in the buffer), and
    /// `weight · total` as a step at the point after the last.
    #[inline(always)]
    fn add(&mut self, first: i64, weight: &[f64; 9], values: &[f64], total: f64) {
        let end = first + values.len() as i64;
        let hi = self.lo + self.len as i64;
        let (from, to) = (first.max(self.lo), end.min(hi));
        let len = self.len;
        if from < to {
            let values = &values[(from - first) as usize..(to - first) as usize];
            let at = (from - self.lo) as usize;
            for (c, &g) in weight.iter().enumerate() {
                let column = &mut self.columns[c * len + at..][..values.len()];
                for (sum, v) in column.iter_mut().zip(values) {
                    *sum += g * v;
                }
            }
        }
        let step = end.max(self.lo);
        if step < hi {
            let at = (step - self.lo) as usize;
            for (c, &g) in weight.iter().enumerate() {
                self.steps[c * len + at] += g * total;
            }
        }
    }

    /// Adds the buffer, its steps summed up from its first point, into the sums' σ^c.
    #[inline(always)]
    fn add_into(&self, sums: &mut [FieldSums]) {
        let mut stepped = [0.0; 9];
        for (i, point) in sums[self.lo as usize..][..self.len].iter_mut().enumerate() {
            for (c, sum) in point.contact_stress.iter_mut().enumerate() {
                stepped[c] += self.steps[c * self.len + i];
                *sum += self.columns[c * self.len + i] + stepped[c];
            }
        }
    }
}

/// Calls `add(sums[k], φ(y_k − centre))` at every grid point of the support around `centre`.
#[inline(always)]
fn add_value_source(
    kernel: &GridKernel,
    window: &mut Window,
    sums: &mut [FieldSums],
    centre: f64,
    add: impl Fn(&mut FieldSums, f64),
) {
    kernel.values(centre, window);
    for n in window.on_grid(kernel.points(), sums.len()) {
        add(&mut sums[window.index(n)], window.values[n]);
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

/// Linear interpolation of a grid field at height y; a missing neighbour is replaced by
/// the nearest defined value (none when the whole field is missing). Outside the grid the
/// end value is used.
pub fn interpolate(grid: &Grid, field: &[Option<DVec3>], y: f64) -> Option<DVec3> {
    let position = ((y - grid.y_min) / grid.spacing).clamp(0.0, (field.len() - 1) as f64);
    let below = position.floor() as usize;
    let above = (below + 1).min(field.len() - 1);
    let t = position - below as f64;
    match (field[below], field[above]) {
        (Some(a), Some(b)) => Some(a + (b - a) * t),
        (Some(a), None) => Some(a),
        (None, Some(b)) => Some(b),
        (None, None) => {
            let nearest_above = field[above..].iter().flatten().next();
            let nearest_below = field[..below].iter().rev().flatten().next();
            nearest_above.or(nearest_below).copied()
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
