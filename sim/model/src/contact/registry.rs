//! The register of the contact law: which sub-model plays each role, named in one line per
//! role (the way LAMMPS's GRANULAR package registers its `normal`, `damping` and
//! `tangential` sub-models in one file). Both engines read the law through these names: the
//! CPU engine's f64 force ([`super::contact_force`]) calls [`Normal`], [`Dissipation`] and
//! [`Tangential`]; the GPU engine compiles their WGSL ([`wgsl`]) and uploads their
//! parameters ([`parameters`]) as the uniform constants `params.law`; the plan names them
//! ([`description`]), and [`crate::plan::Effects`] asks them whether damping and friction
//! are on.
//!
//! A new sub-model is a file beside these (its `SubModel` and role trait, its `.wgsl` with
//! the role's WGSL function: `normal_force`, `normal_dashpot` and `tangential_dashpot`, or
//! `tangential_force`) and a change of its role's line here; docs/model.md §3 lists what
//! else a law with new parameters touches.

use glam::DVec3;

use super::{damping, normal, tangential, ContactLaw};
use crate::plan::Effects;

/// The normal force.
pub type Normal = normal::LinearSpring;
/// The damping of the normal and tangential motion.
pub type Dissipation = damping::Viscous;
/// The tangential force.
pub type Tangential = tangential::CoulombSpring;

/// One parameter of the law that a sub-model's force reads.
#[derive(Debug, Clone, Copy)]
pub struct Parameter {
    /// Its name, the same in WGSL (`params.law.<name>`) and in [`ContactLaw`].
    pub name: &'static str,
    /// Its value in a law.
    pub value: fn(&ContactLaw) -> f64,
}

/// What every sub-model declares besides its force.
pub trait SubModel {
    /// What it adds to the force, as the plan prints it.
    const NAME: &'static str;
    /// Its force in WGSL, the f32 twin of the Rust force (the file beside it).
    const WGSL: &'static str;
    /// The parameters its force reads (the GPU gets these, and only these).
    const PARAMETERS: &'static [Parameter];
}

/// The role of the normal force F_n (without damping).
pub trait NormalForce: SubModel {
    /// F_n of a contact of overlap δ.
    fn force(law: &ContactLaw, overlap: f64) -> f64;
}

/// The role of the damping: the dashpot terms subtracted from both forces.
pub trait Damping: SubModel {
    /// Whether a scene with this law damps at all (off: no dashpot code runs).
    fn is_active(law: &ContactLaw) -> bool;
    /// The normal dashpot, subtracted from F_n.
    fn normal(law: &ContactLaw, reduced_mass: f64, v_n: f64) -> f64;
    /// The tangential dashpot, subtracted from the trial F_t.
    fn tangential(law: &ContactLaw, reduced_mass: f64, v_t: DVec3) -> DVec3;
}

/// The role of the tangential force and its spring.
pub trait TangentialForce: SubModel {
    /// Whether a scene with this law has friction (off: no springs, no tangential code).
    fn is_active(law: &ContactLaw) -> bool;
    /// F_t of a contact of normal n and tangential velocity v_t (`(n, v_t)`), normal force
    /// F_n and tangential dashpot `dashpot`, updating the spring `xi`, which stretches over
    /// `spring_dt`.
    fn force(
        law: &ContactLaw,
        normal_and_velocity: (DVec3, DVec3),
        f_n: f64,
        dashpot: DVec3,
        spring_dt: f64,
        xi: &mut DVec3,
    ) -> DVec3;
}

/// Whether a scene with this law has friction (tangential springs).
pub fn has_friction(law: &ContactLaw) -> bool {
    Tangential::is_active(law)
}

/// Whether a scene with this law damps (the dashpot terms).
pub fn has_damping(law: &ContactLaw) -> bool {
    Dissipation::is_active(law)
}

/// The law a scene with these effects evaluates, for the plan: "normal spring + dashpot +
/// tangential spring with Coulomb limit" for the paper's law.
pub fn description(effects: &Effects) -> String {
    let mut law = String::from(Normal::NAME);
    if effects.damping {
        law = format!("{law} + {}", Dissipation::NAME);
    }
    if effects.friction {
        law = format!("{law} + {}", Tangential::NAME);
    }
    law
}

/// The parameters the registered sub-models read, in the order of the roles (normal,
/// damping, tangential): the GPU's `params.law`, member for member.
pub fn parameters() -> impl Iterator<Item = &'static Parameter> {
    (Normal::PARAMETERS.iter())
        .chain(Dissipation::PARAMETERS)
        .chain(Tangential::PARAMETERS)
}

/// The WGSL of the law: the registered sub-models' functions, then their composition
/// `contact_law` (`law.wgsl`, the twin of [`super::contact_force`]). It reads
/// `params.law` and the `DAMPING` and `FRICTION` switches of the stage it is compiled in.
pub fn wgsl() -> String {
    [
        Normal::WGSL,
        Dissipation::WGSL,
        Tangential::WGSL,
        include_str!("law.wgsl"),
    ]
    .join("\n")
}
