//! Per-frame accumulation of the coarse-grained sums on the y grid (model.md §5–6), for every
//! width at once. A particle (or a contact branch) touches only the grid points inside its
//! kernel's support.

use std::ops::Range;

use chute_formats::{ContactFrame, ParticleFrame, Partner};
use glam::{DQuat, DVec3};

use crate::error::CgError;
use crate::field_set::{DirectSums, FieldSums};
use crate::header::SceneInfo;
use crate::kernel::Kernel;
use crate::params::{FixedConvention, Grid};
use crate::tensor::SYMMETRIC_PAIRS;

/// The static part of the accumulation: scene, grid, kernels and mass elements.
#[derive(Debug, Clone)]
pub struct Accumulator {
    /// Scene geometry and particle properties.
    pub scene: SceneInfo,
    /// One kernel per width.
    pub kernels: Vec<Kernel>,
    /// The y grid of each width (same order as `kernels`).
    pub grids: Vec<Grid>,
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
    /// Zeroed sums of every width, one [`FieldSums`] per grid point.
    pub fn zero_sums(&self) -> Vec<Vec<FieldSums>> {
        self.grids
            .iter()
            .map(|g| vec![FieldSums::default(); g.count])
            .collect()
    }

    /// Zeroed sums of the direct kinetic stress (symmetric) of every width.
    pub fn zero_direct_sums(&self) -> DirectSums {
        self.grids.iter().map(|g| vec![[0.0; 6]; g.count]).collect()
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
    fn particles_by_height<'a>(
        &'a self,
        frame: &'a ParticleFrame,
    ) -> impl Iterator<Item = (usize, Particle)> + 'a {
        self.height_order(frame.positions.iter().map(|p| p[1]))
            .into_iter()
            .map(|index| (index as usize, self.particle(frame, index as usize)))
            .filter(|(_, p)| p.centre.is_finite() && p.velocity.is_finite())
    }

    /// Particle `index` of `frame` in f64.
    fn particle(&self, frame: &ParticleFrame, index: usize) -> Particle {
        Particle {
            centre: to_dvec(frame.positions[index]),
            axis: rod_axis(frame.orientations[index]),
            velocity: to_dvec(frame.velocities[index]),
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
    ) {
        for (index, p) in self.particles_by_height(frame) {
            let mass = self.scene.mass[index];
            let volume = self.scene.volume[index];
            let half_core = 0.5 * self.scene.core_length[index];
            let v = p.velocity.to_array();
            let flux = SYMMETRIC_PAIRS.map(|(a, b)| v[a] * v[b]);
            let order = order_dyad(p.axis);
            histogram[orientation_bin(p.axis, histogram.len())] += 1.0;

            for &(node, fraction) in &self.elements {
                let element_y = p.centre.y + p.axis.y * half_core * node;
                let m = mass * fraction;
                let vol = volume * fraction;
                let from_centre_offset = element_y - p.centre.y;
                for ((kernel, grid), sums) in
                    self.kernels.iter().zip(&self.grids).zip(target.iter_mut())
                {
                    kernel.for_each_on_grid(grid, element_y, |k, offset, phi| {
                        let dphi = kernel.gradient_from_value(offset, phi);
                        let point = &mut sums[k];
                        let mphi = m * phi;
                        let mdphi = m * dphi;
                        point.density += mphi;
                        point.volume_fraction += vol * phi;
                        point.density_gradient += mdphi;
                        for (sum, va) in point.momentum.iter_mut().zip(v) {
                            *sum += mphi * va;
                        }
                        for (sum, va) in point.momentum_gradient.iter_mut().zip(v) {
                            *sum += mdphi * va;
                        }
                        for (sum, f) in point.momentum_flux.iter_mut().zip(flux) {
                            *sum += mphi * f;
                        }
                        for (sum, q) in point.order_density.iter_mut().zip(order) {
                            *sum += mphi * q;
                        }
                        // y − y_i = (y − y_q) + (y_q − y_i).
                        let from_centre = offset + from_centre_offset;
                        point.second_moment += mphi * from_centre * from_centre;
                    });
                }
            }
        }
    }

    /// Indices of `heights` ordered by grid cell (counting sort, O(n)): consecutive items then
    /// touch the same grid points, which keeps the sums in cache; simulators store particles
    /// in no height order.
    fn height_order(&self, heights: impl ExactSizeIterator<Item = f32>) -> Vec<u32> {
        // Any width's grid orders well; the first is as good as another.
        let grid = &self.grids[0];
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
        let mut order = vec![0u32; cell_of.len()];
        for (index, &c) in cell_of.iter().enumerate() {
            order[start[c as usize] as usize] = index as u32;
            start[c as usize] += 1;
        }
        order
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
        for k in self.height_order(contacts.point.iter().map(|p| p[1])) {
            let contact = self.checked_contact(contacts, k as usize, source)?;
            let (force, point) = (contact.force, contact.point);
            let centre_i = to_dvec(particles.positions[contact.i]);
            let branch_i = Branch::new(force, self.scene.minimum_image(centre_i - point));
            let branch_j = match contact.partner {
                Partner::Particle(j) => {
                    let centre_j = to_dvec(particles.positions[j as usize]);
                    Some(Branch::new(
                        -force,
                        self.scene.minimum_image(centre_j - point),
                    ))
                }
                fixed => {
                    self.add_fixed_force(target, force, point.y);
                    self.fixed_branch(fixed, force, point)
                }
            };
            match branch_j {
                Some(j) => self.add_branches(target, point.y, &[branch_i, j]),
                None => self.add_branches(target, point.y, &[branch_i]),
            }
        }
        Ok(())
    }

    /// Contact `k` of `contacts` decoded, or the error that makes the frame unusable: a
    /// particle or base sphere past the header's, or a non-finite force or point. A base
    /// partner must exist whatever the convention: an index past the header's base spheres
    /// is a damaged or foreign file, not a contact to integrate.
    fn checked_contact(
        &self,
        contacts: &ContactFrame,
        k: usize,
        source: &str,
    ) -> Result<Contact, CgError> {
        let reject = |what: String| {
            CgError::input(
                source,
                format!("contact {k} at step {} {what}", contacts.step),
            )
        };
        let n = self.scene.particle_count();
        let bases = self.scene.base_centres.len();
        let i = contacts.i[k] as usize;
        if i >= n {
            return Err(reject(format!("names particle {i}, but there are {n}")));
        }
        let force = to_dvec(contacts.force[k]);
        let point = to_dvec(contacts.point[k]);
        if !(force.is_finite() && point.is_finite()) {
            return Err(reject("has a non-finite force or point".to_string()));
        }
        let partner = Partner::decode(contacts.j[k]);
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
                Some(Branch::new(
                    -force,
                    self.scene.minimum_image(centre - point),
                ))
            }
            // The wall's "centre" is the foot of the contact on its plane.
            (FixedConvention::FixedCentre, _) => Some(Branch::new(
                -force,
                DVec3::new(0.0, self.scene.wall_y.unwrap_or(0.0) - point.y, 0.0),
            )),
        }
    }

    /// σ^c_αβ(y) += F_α b_β ∫_0^1 φ(y − c_y − s b_y) ds for each branch starting at the
    /// contact point at height `contact_y`; Φ(y − c_y) is shared by the branches.
    fn add_branches(&self, target: &mut [Vec<FieldSums>], contact_y: f64, branches: &[Branch]) {
        for ((kernel, grid), sums) in self.kernels.iter().zip(&self.grids).zip(target.iter_mut()) {
            let interiors = add_branch_interiors(kernel, grid, sums, contact_y, branches);
            add_near_branch_ends(kernel, grid, sums, contact_y, branches, &interiors);
        }
    }

    /// IFD_α(y) += F_α φ(y − c_y) for a contact with a fixed body.
    fn add_fixed_force(&self, target: &mut [Vec<FieldSums>], force: DVec3, contact_y: f64) {
        for ((kernel, grid), sums) in self.kernels.iter().zip(&self.grids).zip(target.iter_mut()) {
            for k in grid.range(contact_y - kernel.support, contact_y + kernel.support) {
                let phi = kernel.value(grid.y(k) - contact_y);
                for a in 0..3 {
                    sums[k].base_force[a] += force[a] * phi;
                }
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
        for (index, p) in self.particles_by_height(frame) {
            let mass = self.scene.mass[index];
            let half_core = 0.5 * self.scene.core_length[index];
            for (((kernel, grid), sums), field) in self
                .kernels
                .iter()
                .zip(&self.grids)
                .zip(target.iter_mut())
                .zip(velocity)
            {
                let Some(local) = interpolate(grid, field, p.centre.y) else {
                    continue;
                };
                let fluctuation = (p.velocity - local).to_array();
                let mut dyad = [0.0; 6];
                for (n, &(a, b)) in SYMMETRIC_PAIRS.iter().enumerate() {
                    dyad[n] = fluctuation[a] * fluctuation[b];
                }
                for &(node, fraction) in &self.elements {
                    let element_y = p.centre.y + p.axis.y * half_core * node;
                    let m = mass * fraction;
                    kernel.for_each_on_grid(grid, element_y, |k, _, phi| {
                        for (s, d) in sums[k].iter_mut().zip(dyad.iter()) {
                            *s += m * phi * d;
                        }
                    });
                }
            }
        }
    }
}

/// A contact branch b (from the contact point to a centre) with the force F on that
/// centre's body: its dyad F⊗b (row-major) and its rise b_y.
struct Branch {
    dyad: [f64; 9],
    rise: f64,
    inverse_rise: f64,
}

impl Branch {
    /// The branch `branch` of a body that feels `force`.
    fn new(force: DVec3, branch: DVec3) -> Branch {
        let (f, b) = (force.to_array(), branch.to_array());
        Branch {
            dyad: std::array::from_fn(|n| f[n / 3] * b[n % 3]),
            rise: branch.y,
            inverse_rise: 1.0 / branch.y,
        }
    }
}

/// The interior of long branches: farther than the support from both ends, a branch's
/// line integral is the constant (1/A)/|rise|, so it adds a step up where that interior
/// starts and down where it ends (prefix-summed once when averaging) instead of 9 sums per
/// grid point. Returns each branch's interior (empty when it has none).
fn add_branch_interiors(
    kernel: &Kernel,
    grid: &Grid,
    sums: &mut [FieldSums],
    contact_y: f64,
    branches: &[Branch],
) -> [Range<usize>; 2] {
    let support = kernel.support;
    let mut interiors = [0..0, 0..0];
    for (branch, found) in branches.iter().zip(&mut interiors) {
        let end = contact_y + branch.rise;
        let (lo, hi) = (end.min(contact_y), end.max(contact_y));
        if hi - lo <= 2.0 * support {
            continue;
        }
        let interior = grid.range(lo + support, hi - support);
        if interior.is_empty() {
            continue;
        }
        let weight = kernel.integral() / branch.rise.abs();
        let start = &mut sums[interior.start].contact_stress_step;
        for (s, d) in start.iter_mut().zip(&branch.dyad) {
            *s += d * weight;
        }
        if interior.end < grid.count {
            let end = &mut sums[interior.end].contact_stress_step;
            for (s, d) in end.iter_mut().zip(&branch.dyad) {
                *s -= d * weight;
            }
        }
        *found = interior;
    }
    interiors
}

/// Outside the `interiors`, a branch's weight is nonzero only within the support of the
/// contact point or of the branch's end: visits the union of those windows once, adding
/// F⊗b times the path weight of each branch at each grid point.
fn add_near_branch_ends(
    kernel: &Kernel,
    grid: &Grid,
    sums: &mut [FieldSums],
    contact_y: f64,
    branches: &[Branch],
    interiors: &[Range<usize>; 2],
) {
    let support = kernel.support;
    let mut windows = [0..0, 0..0, 0..0];
    windows[0] = grid.range(contact_y - support, contact_y + support);
    for (window, branch) in windows[1..].iter_mut().zip(branches) {
        let end = contact_y + branch.rise;
        *window = grid.range(end - support, end + support);
    }
    let windows = &mut windows[..branches.len() + 1];
    windows.sort_by_key(|r| r.start);
    let mut next = 0;
    for window in windows.iter() {
        let unvisited = sums.iter_mut().enumerate().take(window.end);
        for (k, point) in unvisited.skip(window.start.max(next)) {
            let from_contact = grid.y(k) - contact_y;
            let at_contact = kernel.antiderivative(from_contact);
            for (branch, interior) in branches.iter().zip(interiors) {
                if interior.contains(&k) {
                    continue;
                }
                let weight =
                    kernel.path_weight(from_contact, branch.rise, branch.inverse_rise, at_contact);
                if weight == 0.0 {
                    continue;
                }
                for (s, d) in point.contact_stress.iter_mut().zip(&branch.dyad) {
                    *s += d * weight;
                }
            }
        }
        next = next.max(window.end);
    }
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
