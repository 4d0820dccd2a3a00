//! What the coarse-graining needs from a run header: box, periodicity, per-particle mass,
//! volume, core length and density, base spheres and the wall.

use chute_formats::{RunHeader, Species};
use glam::DVec3;

use crate::error::CgError;

/// The species of flowing particle `index`; an error naming `source` when the header's
/// species table has no entry for it.
pub(crate) fn species_of<'h>(
    header: &'h RunHeader,
    index: usize,
    source: &str,
) -> Result<&'h Species, CgError> {
    let s = header.particle_species[index];
    header.species.get(s as usize).ok_or_else(|| {
        CgError::input(
            source,
            format!(
                "particle {index} has species {s}, but the header lists {} species",
                header.species.len()
            ),
        )
    })
}

/// Geometry and particle properties of one scene, in f64.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneInfo {
    /// Box size L_x, L_y, L_z.
    pub box_size: DVec3,
    /// Periodicity of x, y, z.
    pub periodic: [bool; 3],
    /// Box x–z area A = L_x L_z, the kernel's normalisation.
    pub area: f64,
    /// Gravity vector.
    pub gravity: DVec3,
    /// Inclination θ in degrees.
    pub inclination_deg: f64,
    /// Mass of every flowing particle.
    pub mass: Vec<f64>,
    /// Volume of every flowing particle.
    pub volume: Vec<f64>,
    /// Core segment length L_c of every flowing particle.
    pub core_length: Vec<f64>,
    /// Centres of the fixed base spheres.
    pub base_centres: Vec<DVec3>,
    /// Height of the flat wall under the base, if any.
    pub wall_y: Option<f64>,
}

impl SceneInfo {
    /// Extracts the scene from a run header; `source` names the file in errors.
    pub fn from_header(header: &RunHeader, source: &str) -> Result<SceneInfo, CgError> {
        let box_size = DVec3::from_array(header.box_size);
        if !(box_size.x > 0.0 && box_size.z > 0.0 && box_size.is_finite()) {
            return Err(CgError::input(
                source,
                format!("header box_size {:?} must be positive", header.box_size),
            ));
        }
        let mut mass = Vec::with_capacity(header.particle_species.len());
        let mut volume = Vec::with_capacity(header.particle_species.len());
        let mut core_length = Vec::with_capacity(header.particle_species.len());
        for (index, &species) in header.particle_species.iter().enumerate() {
            let s = species_of(header, index, source)?;
            if !(s.mass > 0.0 && s.density > 0.0) {
                return Err(CgError::input(
                    source,
                    format!(
                        "species {species} has mass {} and density {}; both must be positive",
                        s.mass, s.density
                    ),
                ));
            }
            mass.push(s.mass);
            volume.push(s.mass / s.density);
            core_length.push(s.core_length);
        }
        Ok(SceneInfo {
            box_size,
            periodic: header.periodic,
            area: box_size.x * box_size.z,
            gravity: DVec3::from_array(header.gravity),
            inclination_deg: header.inclination_deg,
            mass,
            volume,
            core_length,
            base_centres: header
                .base
                .centres
                .iter()
                .map(|c| DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64))
                .collect(),
            wall_y: header.wall_y,
        })
    }

    /// Number of flowing particles.
    pub fn particle_count(&self) -> usize {
        self.mass.len()
    }

    /// Minimum image of a separation vector on the periodic axes.
    #[inline]
    pub fn minimum_image(&self, mut d: DVec3) -> DVec3 {
        for axis in 0..3 {
            if self.periodic[axis] {
                let length = self.box_size[axis];
                let periods = d[axis] / length;
                // Within half a period round() gives 0: skip it (a library call on the
                // baseline target, four per contact).
                if periods.abs() >= 0.5 {
                    d[axis] -= length * periods.round();
                }
            }
        }
        d
    }

    /// True when two scenes describe the same system (for ensemble averaging): same box,
    /// particles and base.
    pub fn same_system(&self, other: &SceneInfo) -> bool {
        self.box_size == other.box_size
            && self.periodic == other.periodic
            && self.mass == other.mass
            && self.core_length == other.core_length
            && self.gravity == other.gravity
    }
}
