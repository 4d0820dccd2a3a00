//! Synthetic chute-like frames (a sheared bed of rods with contacts) for the benchmark and
//! demonstrations: realistic sizes and geometry, not a solution of the dynamics.

use chute_formats::{
    BaseParticles, ContactFrame, ContactLaw, ParticleFrame, Partner, RunHeader, Species, Units,
    FORMAT_MAJOR, FORMAT_MINOR,
};

use chute_formats::rng::SplitMix64;

use crate::profile::FramePair;

/// Size of a synthetic bed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticBed {
    /// Flowing rods.
    pub particles: usize,
    /// Contacts per frame.
    pub contacts: usize,
    /// Aspect ratio ζ of the rods (tip-to-tip length l = 1/8 as in the paper).
    pub aspect_ratio: f64,
    /// Chute inclination in degrees.
    pub inclination_deg: f64,
}

impl SyntheticBed {
    /// The paper's largest system: 37,632 rods of ζ = 3 with 150,000 contacts per frame.
    pub const PAPER: SyntheticBed = SyntheticBed {
        particles: 37_632,
        contacts: 150_000,
        aspect_ratio: 3.0,
        inclination_deg: 24.0,
    };

    /// The paper's largest count as near-spheres (ζ = 1.01): 37,632 of them, with 150,000
    /// contacts per frame, in a box tall enough for their bed (the paper itself has 5,664 of
    /// this shape, at the same flowing mass).
    pub const PAPER_SPHERES: SyntheticBed = SyntheticBed {
        aspect_ratio: 1.01,
        ..SyntheticBed::PAPER
    };

    fn radius(&self) -> f64 {
        0.125 / (2.0 * self.aspect_ratio)
    }

    fn depth(&self) -> f64 {
        // Solid fraction 0.55 over the 2 × 2 paper box.
        let r = self.radius();
        let core = 0.125 - 2.0 * r;
        let volume =
            std::f64::consts::PI * r * r * core + 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        self.particles as f64 * volume / (4.0 * 0.55)
    }

    /// Box height: the paper's 32 l, or a quarter more than the bed where that is deeper.
    fn box_height(&self) -> f64 {
        4.0f64.max(1.25 * (self.depth() + 0.125))
    }

    /// Header of the bed: the paper's box (16 l × 32 l × 16 l, taller for a deeper bed),
    /// ρ_p = 2500, g = 1.
    pub fn header(&self) -> RunHeader {
        let r = self.radius();
        let core = 0.125 - 2.0 * r;
        let density = 2500.0;
        let mass = density
            * (std::f64::consts::PI * r * r * core + 4.0 / 3.0 * std::f64::consts::PI * r.powi(3));
        let theta = self.inclination_deg.to_radians();
        let mut base = BaseParticles::default();
        let mut rng = SplitMix64::new(99);
        for _ in 0..385 {
            base.centres.push([
                2.0 * rng.uniform() as f32,
                0.0625,
                2.0 * rng.uniform() as f32,
            ]);
            base.radii.push(0.0625);
        }
        RunHeader {
            format_major: FORMAT_MAJOR,
            format_minor: FORMAT_MINOR,
            software_version: format!("chute-cg {} synthetic", env!("CARGO_PKG_VERSION")),
            run_id: 1,
            part: 0,
            scene_text: "synthetic sheared bed (chute_cg::synthetic)".into(),
            units: Units {
                length: "l".into(),
                time: "s".into(),
                mass: "kg".into(),
            },
            box_size: [2.0, self.box_height(), 2.0],
            periodic: [true, false, true],
            gravity: [theta.sin(), -theta.cos(), 0.0],
            inclination_deg: self.inclination_deg,
            dt: 1e-4,
            seed: 1,
            contact_law: ContactLaw {
                k_n: 2e5 * mass / 0.125,
                k_t: 2.0 / 7.0 * 2e5 * mass / 0.125,
                gamma_n: 50.0,
                gamma_t: 50.0,
                mu: 0.5,
                e_n: 0.88,
            },
            contact_time: 4.97e-3 * 0.125f64.sqrt(),
            species: vec![Species {
                radius: r,
                core_length: core,
                density,
                mass,
                inertia_parallel: 0.0,
                inertia_perpendicular: 0.0,
            }],
            particle_species: vec![0; self.particles],
            base,
            wall_y: Some(0.0),
            particle_interval: 100,
            contact_interval: 100,
        }
    }

    /// Frame `index`: rods uniform in a bed of the paper's depth with a Bagnold-like
    /// velocity profile plus noise, axes near the flow direction, contacts between
    /// neighbours in height order and with the base.
    pub fn frame(&self, index: u64, seed: u64) -> FramePair {
        let mut rng = SplitMix64::new(seed ^ index.wrapping_mul(0x5851_F42D_4C95_7F2D));
        let depth = self.depth();
        let r = self.radius();
        let n = self.particles;
        let mut positions: Vec<[f32; 3]> = (0..n)
            .map(|_| {
                [
                    (2.0 * rng.uniform()) as f32,
                    (0.125 + r + (depth - r) * rng.uniform()) as f32,
                    (2.0 * rng.uniform()) as f32,
                ]
            })
            .collect();
        positions.sort_by(|a, b| a[1].total_cmp(&b[1]));
        let velocities = positions
            .iter()
            .map(|p| {
                let h = (p[1] as f64 / depth).clamp(0.0, 1.0);
                let bagnold = 1.0 - (1.0 - h).powf(1.5);
                [
                    (3.0 * bagnold + 0.1 * rng.normal()) as f32,
                    (0.05 * rng.normal()) as f32,
                    (0.05 * rng.normal()) as f32,
                ]
            })
            .collect();
        let orientations: Vec<[f32; 4]> = (0..n)
            .map(|_| {
                // Rotation by a small random angle about z (axis tilted in the x–y plane)
                // and a little about y.
                let tilt = 0.25 * rng.normal();
                let yaw = 0.25 * rng.normal();
                let (sz, cz) = (0.5 * tilt).sin_cos();
                let (sy, cy) = (0.5 * yaw).sin_cos();
                // q = q_y(yaw) q_z(tilt), as [x, y, z, w].
                [
                    (sy * sz) as f32,
                    (sy * cz) as f32,
                    (cy * sz) as f32,
                    (cy * cz) as f32,
                ]
            })
            .collect();
        let mut contacts = ContactFrame {
            step: 100 * index,
            time: index as f64 * 1e-2,
            ..ContactFrame::default()
        };
        // A contact needs two particles.
        let contact_count = if n >= 2 { self.contacts } else { 0 };
        for k in 0..contact_count {
            let i = (rng.uniform() * n as f64) as usize % n;
            let (partner, point) = if positions[i][1] < (0.125 + 2.0 * r) as f32 && k % 8 == 0 {
                let b = (rng.uniform() * 385.0) as u32 % 385;
                let p = positions[i];
                (Partner::Base(b), [p[0], p[1] - r as f32, p[2]])
            } else {
                // Partners up to one diameter's worth of places away in height order:
                // centres up to about one diameter apart in y, as in a dense bed (600
                // places for the rods of ζ = 3; at most n/2, so that one of i ± offset is
                // a valid index).
                let reach = (n as f64 * 2.0 * r / depth).min((n / 2) as f64 - 1.0);
                let offset = 1 + (rng.uniform() * reach) as usize;
                let j = if i + offset < n {
                    i + offset
                } else {
                    i - offset
                };
                let (a, b) = (positions[i], positions[j]);
                // Midpoint by minimum image in x and z.
                let mut point = [0.0f32; 3];
                for axis in 0..3 {
                    let mut d = b[axis] - a[axis];
                    if axis != 1 {
                        d -= 2.0 * (d / 2.0).round();
                    }
                    point[axis] = a[axis] + 0.5 * d;
                }
                (Partner::Particle(j as u32), point)
            };
            contacts.i.push(i as u32);
            contacts.j.push(partner.encode());
            contacts.force.push([
                (0.2 * rng.normal()) as f32,
                (1.0 + rng.uniform()) as f32,
                (0.2 * rng.normal()) as f32,
            ]);
            contacts.point.push(point);
        }
        // Simulators store particles in no particular height order: shuffle the indices
        // (the contacts were drawn between neighbours in height order).
        let mut new_index: Vec<usize> = (0..n).collect();
        for k in (1..n).rev() {
            let other = (rng.uniform() * (k + 1) as f64) as usize % (k + 1);
            new_index.swap(k, other);
        }
        let permute = |values: Vec<[f32; 3]>| {
            let mut out = vec![[0.0f32; 3]; n];
            for (old, v) in values.into_iter().enumerate() {
                out[new_index[old]] = v;
            }
            out
        };
        let mut shuffled_orientations = vec![[0.0f32; 4]; n];
        for (old, q) in orientations.into_iter().enumerate() {
            shuffled_orientations[new_index[old]] = q;
        }
        for (i, j) in contacts.i.iter_mut().zip(contacts.j.iter_mut()) {
            *i = new_index[*i as usize] as u32;
            if let Partner::Particle(p) = Partner::decode(*j) {
                *j = Partner::Particle(new_index[p as usize] as u32).encode();
            }
        }
        FramePair {
            particles: ParticleFrame {
                step: 100 * index,
                time: index as f64 * 1e-2,
                positions: permute(positions),
                orientations: shuffled_orientations,
                velocities: permute(velocities),
                angular_velocities: vec![[0.0; 3]; n],
            },
            contacts: Some(contacts),
        }
    }
}
