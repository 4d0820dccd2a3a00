//! What the kernels know of a flowing particle: the state that changes every step
//! ([`Body`], [`Spin`]), the load a kick applies ([`Load`]) and the fixed properties of its
//! species ([`Props`], looked up by slot through [`Kinds`]).

use glam::{DQuat, DVec3};

/// What of a flowing particle changes every step and what the pair pass reads of it: its
/// centre, velocity and angular velocity, 72 bytes, so that loading a partner touches one
/// or two cache lines. The rest of its state is in [`Spin`] and in the engine's end-of-call
/// forces, read only where an effect needs it.
#[derive(Debug, Clone, Copy, Default)]
pub struct Body {
    /// Centre of mass.
    pub x: DVec3,
    /// Velocity.
    pub v: DVec3,
    /// World angular velocity ω.
    pub w: DVec3,
}

/// Orientation of a flowing particle. Only a rod's changes during a step (its L is kicked
/// by the torque, q and u turn in the drift); a sphere's q stays as loaded (it has no
/// effect on a sphere's motion) and its ω is integrated in [`Body`] instead of L.
#[derive(Debug, Clone, Copy, Default)]
pub struct Spin {
    /// Orientation.
    pub q: DQuat,
    /// Rods: world angular momentum L (spheres: unused, zero).
    pub l: DVec3,
    /// Axis u = q x̂.
    pub u: DVec3,
}

/// Force (without gravity) and torque on a particle that a half kick applies.
#[derive(Debug, Clone, Copy, Default)]
pub struct Load {
    /// Force.
    pub f: DVec3,
    /// Torque.
    pub tau: DVec3,
}

/// Fixed properties of one flowing particle.
#[derive(Debug, Clone, Copy)]
pub struct Props {
    /// Sphero-radius r.
    pub radius: f64,
    /// Half core length L_c/2.
    pub half_core: f64,
    /// Mass.
    pub mass: f64,
    /// 1/m (the kicks multiply instead of dividing).
    pub inv_mass: f64,
    /// Inverse inertia about the axis (body x), 1/I_∥.
    pub inv_inertia_par: f64,
    /// Inverse inertia about a body axis perpendicular to the rod, 1/I_⊥.
    pub inv_inertia_perp: f64,
}

/// The properties of the particles: one [`Props`] per species and the species of each
/// slot, so that a partner's properties cost a 2-byte load instead of a cache line.
#[derive(Clone, Copy)]
pub struct Kinds<'a> {
    /// Properties of each species.
    pub props: &'a [Props],
    /// Species of each slot (of a chunk, for the kick–drift pass).
    pub of: &'a [u16],
}

impl<'a> Kinds<'a> {
    /// The properties of slot `i` (without reading its species where there is only one:
    /// the lookup was a tenth of the rods' pair pass).
    #[inline(always)]
    pub fn props(&self, i: usize) -> &'a Props {
        if let [only] = self.props {
            only
        } else {
            &self.props[self.of[i] as usize]
        }
    }
}

impl Props {
    /// Rods integrate angular momentum with the full tensor; spheres integrate ω.
    #[inline]
    pub fn is_rod(&self) -> bool {
        self.half_core > 0.0
    }
}

impl Kinds<'_> {
    /// A copy of the properties of slot `i` in a scene with rods (`RODS`) or without one:
    /// there every half core is zero, and saying so as a constant lets the compiler drop
    /// the rod branches of the wall contacts, kicks and drift from the sphere kernels.
    #[inline(always)]
    pub fn props_in<const RODS: bool>(&self, i: usize) -> Props {
        let p = *self.props(i);
        if RODS {
            p
        } else {
            Props {
                half_core: 0.0,
                ..p
            }
        }
    }
}

/// The core ends of a particle relative to its centre: one for a sphere, two for a rod
/// (only a rod's axis is read).
#[inline(always)]
pub fn end_offsets(spin: &Spin, props: &Props) -> ([DVec3; 2], usize) {
    if props.is_rod() {
        let h = props.half_core * spin.u;
        ([-h, h], 2)
    } else {
        ([DVec3::ZERO; 2], 1)
    }
}

#[cfg(test)]
pub mod testing {
    use super::Props;

    /// A rod (ζ = 3 paper proportions) and a sphere, as two species.
    pub fn rod_and_sphere() -> [Props; 2] {
        let rod = Props {
            radius: 0.0625,
            half_core: 0.125,
            mass: 1.0,
            inv_mass: 1.0,
            inv_inertia_par: 1.0,
            inv_inertia_perp: 1.0,
        };
        let sphere = Props {
            half_core: 0.0,
            ..rod
        };
        [rod, sphere]
    }
}
