//! `[contact]`: the contact law of the flowing rods, from the stiffness (absolute or in
//! units of m g / l), the restitution, the tangential stiffness ratio and the friction.

use chute_model::contact::{from_restitution, ContactLaw};
use serde::Deserialize;
use toml::Spanned;

use super::locate::Source;
use super::read::POSITIVE;
use super::ConfigError;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ContactSection {
    k_n: Option<Spanned<f64>>,
    k_n_factor: Option<Spanned<f64>>,
    e_n: Spanned<f64>,
    kt_over_kn: Option<Spanned<f64>>,
    mu: Spanned<f64>,
}

/// The contact law, with γ_n from e_n for a flowing pair of mass `m` each; `k_n_factor` is
/// in units of m g / l.
pub(super) fn contact_law(
    src: &Source,
    c: &ContactSection,
    (m, g, l): (f64, f64, f64),
) -> Result<ContactLaw, ConfigError> {
    src.exactly_one(&c.k_n, &c.k_n_factor, ("contact.k_n", "contact.k_n_factor"))?;
    let k_n = if c.k_n.is_some() {
        src.real(&c.k_n, "contact.k_n", None, |x| x > 0.0, POSITIVE)?
    } else {
        // k_n = K m g / l (model.md §3): the overlap under one particle weight is l/K.
        let factor = src.real(
            &c.k_n_factor,
            "contact.k_n_factor",
            None,
            |x| x > 0.0,
            POSITIVE,
        )?;
        factor * m * g / l
    };
    let e_n = src.required_real(
        &c.e_n,
        "contact.e_n",
        |x| x > 0.0 && x <= 1.0,
        "must be in (0, 1]",
    )?;
    let kt = src.real(
        &c.kt_over_kn,
        "contact.kt_over_kn",
        Some(2.0 / 7.0),
        |x| x >= 0.0,
        "must be ≥ 0",
    )?;
    let mu = src.required_real(&c.mu, "contact.mu", |x| x >= 0.0, "must be ≥ 0")?;
    Ok(from_restitution(k_n, e_n, m / 2.0, kt, mu))
}
