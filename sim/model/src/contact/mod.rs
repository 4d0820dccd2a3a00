//! The contact law (model.md §3) as sub-models, composed the way LAMMPS's GRANULAR package
//! composes a granular pair style: a normal force ([`normal`]), a damping ([`damping`]) and
//! a tangential force ([`tangential`]), each a file with the parameters it reads, its f64
//! force and its documentation, with its f32 twin for the GPU in the `.wgsl` file of the
//! same name; [`registry`] names the sub-model of each role, once for both engines.
//!
//! The parameters are one record, [`ContactLaw`]: the scene file builds it, the engines read
//! it (this module's f64 force, the GPU's uniform constants generated from
//! [`registry::parameters`]) and the file header stores it. It is defined by the file format
//! (`chute_formats`), since the header stores it and the format's readers do not depend on
//! the simulator.

pub mod damping;
pub mod normal;
pub mod registry;
pub mod tangential;

use glam::DVec3;

pub use chute_formats::ContactLaw;

use registry::{Damping, Dissipation, Normal, NormalForce, Tangential, TangentialForce};

/// The law of model.md §3 for reduced mass `m_r`: k_n as given, `k_t = kt_over_kn k_n`,
/// γ_n = γ_t from the restitution e_n of a binary collision of that reduced mass
/// ([`damping::rate_for_restitution`]), friction μ.
pub fn from_restitution(
    k_n: f64,
    e_n: f64,
    reduced_mass: f64,
    kt_over_kn: f64,
    mu: f64,
) -> ContactLaw {
    let gamma_n = damping::rate_for_restitution(k_n, e_n, reduced_mass);
    ContactLaw {
        k_n,
        k_t: kt_over_kn * k_n,
        gamma_n,
        gamma_t: gamma_n,
        mu,
        e_n,
    }
}

/// Force on i of one contact with normal `normal`, overlap `overlap` and relative
/// velocity `v_rel` at the contact point (model.md §3): the registered normal force less
/// its dashpot (`damping`), plus, when friction is on (`xi`, the contact's tangential
/// spring, is given), the tangential force less its dashpot. `spring_dt` is the time over
/// which the spring stretches (Δt in a step; 0 for the force evaluation that starts a run
/// from a given state, so a resumed run does not stretch its springs twice).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn contact_force(
    law: &ContactLaw,
    normal: DVec3,
    overlap: f64,
    v_rel: DVec3,
    reduced_mass: f64,
    spring_dt: f64,
    damping: bool,
    xi: Option<&mut DVec3>,
) -> DVec3 {
    let v_n = v_rel.dot(normal);
    let spring = Normal::force(law, overlap);
    let f_n = if damping {
        spring - Dissipation::normal(law, reduced_mass, v_n)
    } else {
        spring
    };
    match xi {
        Some(xi) => {
            let v_t = v_rel - v_n * normal;
            let dashpot = if damping {
                Dissipation::tangential(law, reduced_mass, v_t)
            } else {
                DVec3::ZERO
            };
            f_n * normal + Tangential::force(law, (normal, v_t), f_n, dashpot, spring_dt, xi)
        }
        None => f_n * normal,
    }
}

#[cfg(test)]
mod tests {
    use super::tangential::rotate_spring;
    use super::*;

    fn law() -> ContactLaw {
        from_restitution(1000.0, 0.88, 0.5, 2.0 / 7.0, 0.5)
    }

    #[test]
    fn coulomb_cap_keeps_spring_consistent() {
        let law = law();
        let mut xi = DVec3::new(0.0, 0.0, 0.1);
        let v_t = DVec3::new(0.0, 0.0, 0.2);
        let dashpot = Dissipation::tangential(&law, 0.5, v_t);
        let f = Tangential::force(&law, (DVec3::Y, v_t), 1.0, dashpot, 1e-3, &mut xi);
        // Capped at μ|F_n| = 0.5 exactly (relative round-off 1e-15).
        assert!((f.length() - 0.5).abs() < 1e-12, "{f}");
        let dashpot = law.gamma_t * 0.5 * v_t;
        assert!((-law.k_t * xi - dashpot - f).length() < 1e-12);
    }

    #[test]
    fn spring_rotation_keeps_length_and_resets_along_normal() {
        let xi = rotate_spring(DVec3::new(0.3, 0.4, 0.0), DVec3::Y);
        assert!((xi.length() - 0.5).abs() < 1e-15 && xi.y == 0.0);
        assert_eq!(
            rotate_spring(DVec3::new(0.0, 0.4, 0.0), DVec3::Y),
            DVec3::ZERO
        );
    }

    /// The restitution rate gives t_c and γ_n of model.md §3: γ_n t_c = −2 ln e_n.
    #[test]
    fn restitution_rate_matches_the_contact_time() {
        let law = law();
        let t_c = damping::contact_time(law.k_n, law.e_n, 0.5);
        assert!((law.gamma_n * t_c + 2.0 * 0.88f64.ln()).abs() < 1e-12);
        assert_eq!(law.gamma_t, law.gamma_n);
    }

    /// The plan's description names the registered sub-models of the active effects.
    #[test]
    fn description_names_the_active_sub_models() {
        let mut effects = crate::plan::Effects {
            friction: false,
            rods: false,
            rotation: false,
            damping: false,
            base: false,
            wall: false,
        };
        assert_eq!(registry::description(&effects), "normal spring");
        effects.damping = true;
        effects.friction = true;
        assert_eq!(
            registry::description(&effects),
            "normal spring + dashpot + tangential spring with Coulomb limit"
        );
    }
}
