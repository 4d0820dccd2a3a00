//! Tangential force: the history spring ξ with the Coulomb cap (model.md §3, "Tangential
//! spring", steps 1–4), and its f32 twin `tangential_force` in `tangential.wgsl`.

use glam::DVec3;

use super::registry::{Parameter, SubModel, TangentialForce};
use super::ContactLaw;

/// Below this fraction of its old length, a spring projected into the new tangent plane
/// counts as vanished (ξ was along the new normal) and is reset to zero instead of being
/// rescaled, so no direction is amplified out of round-off.
pub const SPRING_PROJECTION_FLOOR: f64 = 1e-9;

/// The linear spring F_t = −k_t ξ − (dashpot), capped at μ |F_n|, reading k_t and μ; on
/// where both are positive.
pub struct CoulombSpring;

impl SubModel for CoulombSpring {
    const NAME: &'static str = "tangential spring with Coulomb limit";
    const WGSL: &'static str = include_str!("tangential.wgsl");
    const PARAMETERS: &'static [Parameter] = &[
        Parameter {
            name: "k_t",
            value: |law| law.k_t,
        },
        Parameter {
            name: "mu",
            value: |law| law.mu,
        },
    ];
}

impl TangentialForce for CoulombSpring {
    fn is_active(law: &ContactLaw) -> bool {
        law.mu > 0.0 && law.k_t > 0.0
    }

    /// Steps 1–4 of model.md §3: ξ turned into the tangent plane of `normal`, stretched by
    /// v_t `spring_dt`, the trial force −k_t ξ − `dashpot`, capped at μ |F_n| (the spring
    /// then set to what gives the capped force).
    #[inline(always)]
    fn force(
        law: &ContactLaw,
        (normal, v_t): (DVec3, DVec3),
        f_n: f64,
        dashpot: DVec3,
        spring_dt: f64,
        xi: &mut DVec3,
    ) -> DVec3 {
        let stretched = rotate_spring(*xi, normal) + v_t * spring_dt;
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
