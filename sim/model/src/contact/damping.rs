//! Damping: the viscous dashpot `γ_n m_r v_n` along the normal and `γ_t m_r v_t` across it,
//! with γ_n from the normal restitution e_n (model.md §3), and their f32 twins in
//! `damping.wgsl`.

use glam::DVec3;

use super::registry::{Damping, Parameter, SubModel};
use super::ContactLaw;

/// The dashpot proportional to the reduced mass, reading γ_n and γ_t; on where e_n < 1.
pub struct Viscous;

impl SubModel for Viscous {
    const NAME: &'static str = "dashpot";
    const WGSL: &'static str = include_str!("damping.wgsl");
    const PARAMETERS: &'static [Parameter] = &[
        Parameter {
            name: "gamma_n",
            value: |law| law.gamma_n,
        },
        Parameter {
            name: "gamma_t",
            value: |law| law.gamma_t,
        },
    ];
}

impl Damping for Viscous {
    /// e_n < 1 with a positive rate: a restitution of 1 runs no dashpot code at all.
    fn is_active(law: &ContactLaw) -> bool {
        law.e_n < 1.0 && (law.gamma_n > 0.0 || law.gamma_t > 0.0)
    }

    /// γ_n m_r v_n, subtracted from the normal force.
    #[inline(always)]
    fn normal(law: &ContactLaw, reduced_mass: f64, v_n: f64) -> f64 {
        law.gamma_n * reduced_mass * v_n
    }

    /// γ_t m_r v_t, subtracted from the tangential force.
    #[inline(always)]
    fn tangential(law: &ContactLaw, reduced_mass: f64, v_t: DVec3) -> DVec3 {
        law.gamma_t * reduced_mass * v_t
    }
}

/// γ_n = −2 ln e_n / t_c of the spring `k_n` and reduced mass `m_r` (model.md §3): the rate
/// that gives a binary collision of that pair the restitution e_n.
pub fn rate_for_restitution(k_n: f64, e_n: f64, reduced_mass: f64) -> f64 {
    -2.0 * e_n.ln() / contact_time(k_n, e_n, reduced_mass)
}

/// Binary contact duration t_c = sqrt((π² + ln² e_n) m_r / k_n) of the linear spring with
/// this dashpot.
pub fn contact_time(k_n: f64, e_n: f64, reduced_mass: f64) -> f64 {
    let ln_e = e_n.ln();
    ((std::f64::consts::PI.powi(2) + ln_e * ln_e) * reduced_mass / k_n).sqrt()
}
