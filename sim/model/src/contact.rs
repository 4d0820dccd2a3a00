//! f64 reference contact law: linear spring-dashpot normal force and the tangential spring
//! with the Coulomb limit (model.md §3), shared by the CPU engine and the tests.

use glam::DVec3;

use crate::scene::ContactLaw;

/// Below this fraction of its old length, a spring projected into the new tangent plane
/// counts as vanished (ξ was along the new normal) and is reset to zero instead of being
/// rescaled, so no direction is amplified out of round-off.
pub const SPRING_PROJECTION_FLOOR: f64 = 1e-9;

/// Normal force magnitude F_n = k_n δ − γ_n m_r v_n (no clamping); `damping` false drops
/// the dashpot (e_n = 1).
#[inline(always)]
pub fn normal_force(
    law: &ContactLaw,
    overlap: f64,
    v_n: f64,
    reduced_mass: f64,
    damping: bool,
) -> f64 {
    let spring = law.k_n * overlap;
    if damping {
        spring - law.gamma_n * reduced_mass * v_n
    } else {
        spring
    }
}

/// Rotates the spring ξ into the tangent plane of `normal`, keeping its length; zero when
/// the projection vanishes.
#[inline(always)]
pub fn rotate_spring(xi: DVec3, normal: DVec3) -> DVec3 {
    let len2 = xi.length_squared();
    if len2 == 0.0 {
        return DVec3::ZERO;
    }
    let projected = xi - xi.dot(normal) * normal;
    let proj2 = projected.length_squared();
    if proj2 <= SPRING_PROJECTION_FLOOR * SPRING_PROJECTION_FLOOR * len2 {
        return DVec3::ZERO;
    }
    projected * (len2 / proj2).sqrt()
}

/// Tangential force of model.md §3 steps 1–4, updating the spring `xi` in place.
///
/// `spring_dt` is the time over which the spring stretches (Δt in a step; 0 for the force
/// evaluation that starts a run from a given state, so a resumed run does not stretch its
/// springs twice).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn tangential_force(
    law: &ContactLaw,
    normal: DVec3,
    v_t: DVec3,
    f_n: f64,
    reduced_mass: f64,
    spring_dt: f64,
    damping: bool,
    xi: &mut DVec3,
) -> DVec3 {
    let stretched = rotate_spring(*xi, normal) + v_t * spring_dt;
    let dashpot = if damping {
        law.gamma_t * reduced_mass * v_t
    } else {
        DVec3::ZERO
    };
    let f_t = -law.k_t * stretched - dashpot;
    let limit = law.mu * f_n.abs();
    let f_t_len2 = f_t.length_squared();
    if f_t_len2 > limit * limit {
        let capped = f_t * (limit / f_t_len2.sqrt());
        *xi = -(capped + dashpot) / law.k_t;
        capped
    } else {
        *xi = stretched;
        f_t
    }
}

/// Force on i of one contact with normal `normal`, overlap `overlap` and relative
/// velocity `v_rel` at the contact point; `xi` is the tangential spring when friction is on.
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
    let f_n = normal_force(law, overlap, v_n, reduced_mass, damping);
    match xi {
        Some(xi) => {
            let v_t = v_rel - v_n * normal;
            f_n * normal
                + tangential_force(law, normal, v_t, f_n, reduced_mass, spring_dt, damping, xi)
        }
        None => f_n * normal,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law() -> ContactLaw {
        ContactLaw::from_restitution(1000.0, 0.88, 0.5, 2.0 / 7.0, 0.5)
    }

    #[test]
    fn coulomb_cap_keeps_spring_consistent() {
        let law = law();
        let mut xi = DVec3::new(0.0, 0.0, 0.1);
        let f = tangential_force(
            &law,
            DVec3::Y,
            DVec3::new(0.0, 0.0, 0.2),
            1.0,
            0.5,
            1e-3,
            true,
            &mut xi,
        );
        // Capped at μ|F_n| = 0.5 exactly (relative round-off 1e-15).
        assert!((f.length() - 0.5).abs() < 1e-12, "{f}");
        let dashpot = law.gamma_t * 0.5 * DVec3::new(0.0, 0.0, 0.2);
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
}
