//! `[particles]`: the shape of the flowing rods, their density and their number.

use chute_model::scene::Shape;
use serde::Deserialize;
use toml::Spanned;

use super::locate::Source;
use super::read::POSITIVE;
use super::{whole, ConfigError, KeyAt, MAX_BODIES};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ParticlesSection {
    zeta: Option<Spanned<f64>>,
    length: Option<Spanned<f64>>,
    radius: Option<Spanned<f64>>,
    core_length: Option<Spanned<f64>>,
    density: Spanned<f64>,
    count: Option<Spanned<i64>>,
    total_mass: Option<Spanned<f64>>,
}

/// `N_p = 32 · round(M_T / (32 m))` (model.md §2: reproduces the paper's Table 1 counts);
/// `None` when that is not a whole number of at most [`MAX_BODIES`].
pub fn count_from_total_mass(total_mass: f64, particle_mass: f64) -> Option<usize> {
    let n = 32.0 * (total_mass / (32.0 * particle_mass)).round();
    whole(n, MAX_BODIES).map(|n| n as usize)
}

/// The particle shape: (ζ, l) or (r, L_c), and the density.
pub(super) fn particle_shape(src: &Source, p: &ParticlesSection) -> Result<Shape, ConfigError> {
    // Far outside this range the masses, forces and energies overflow (1e300 gave
    // "non-finite force … reduce the time step" mid-run) or underflow; any unit system of
    // real grains lies well inside it.
    let density = src.required_real(
        &p.density,
        "particles.density",
        |x| (1e-12..=1e12).contains(&x),
        "must be in [1e-12, 1e12] (mass per volume in the scene's units; beyond it the forces and energies overflow the engines' floating point)",
    )?;
    match (&p.zeta, &p.radius) {
        (Some(_), Some(r)) => Err(src.at(
            Some(r.span()),
            "particles.radius",
            "give either `zeta` and `length` or `radius` and `core_length`, not both".into(),
        )),
        (Some(_), None) => shape_from_aspect_ratio(src, p, density),
        (None, Some(_)) => shape_from_radius(src, p, density),
        (None, None) => Err(src.at(
            None,
            "particles.zeta",
            "give `zeta` and `length`, or `radius` and `core_length`".into(),
        )),
    }
}

/// The shape from `zeta` and `length` (`core_length` belongs to the other pair).
fn shape_from_aspect_ratio(
    src: &Source,
    p: &ParticlesSection,
    density: f64,
) -> Result<Shape, ConfigError> {
    let not_here = "`core_length` goes with `radius`, not with `zeta`";
    src.refuse_given(&p.core_length, "particles.core_length", not_here)?;
    let zeta = src.real(
        &p.zeta,
        "particles.zeta",
        None,
        |x| x >= 1.0,
        "must be ≥ 1 (ζ = l/(2r); 1 is a sphere)",
    )?;
    let length = src.real(&p.length, "particles.length", None, |x| x > 0.0, POSITIVE)?;
    Ok(Shape::from_aspect_ratio(length, zeta, density))
}

/// The shape from `radius` and `core_length` (`length` belongs to the other pair).
fn shape_from_radius(
    src: &Source,
    p: &ParticlesSection,
    density: f64,
) -> Result<Shape, ConfigError> {
    let not_here = "`length` goes with `zeta`, not with `radius`";
    src.refuse_given(&p.length, "particles.length", not_here)?;
    let radius = src.real(&p.radius, "particles.radius", None, |x| x > 0.0, POSITIVE)?;
    let core_length = src.real(
        &p.core_length,
        "particles.core_length",
        Some(0.0),
        |x| x >= 0.0,
        "must be ≥ 0",
    )?;
    Ok(Shape {
        radius,
        core_length,
        density,
    })
}

/// N_p from `particles.count` or `particles.total_mass` (particle mass `m`), and the key
/// that gave it.
pub(super) fn particle_count(
    src: &Source,
    p: &ParticlesSection,
    m: f64,
) -> Result<(usize, KeyAt), ConfigError> {
    src.exactly_one(
        &p.count,
        &p.total_mass,
        ("particles.count", "particles.total_mass"),
    )?;
    match &p.count {
        Some(c) => Ok((
            count_as_given(src, c)?,
            src.key_at("particles.count", c.span()),
        )),
        None => {
            let span = p.total_mass.as_ref().map_or(0..0, |t| t.span());
            Ok((
                count_from_mass(src, &p.total_mass, m)?,
                src.key_at("particles.total_mass", span),
            ))
        }
    }
}

/// `particles.count`, at most [`MAX_BODIES`].
fn count_as_given(src: &Source, c: &Spanned<i64>) -> Result<usize, ConfigError> {
    let n = src.count(c, "particles.count", 1)?;
    if n > MAX_BODIES {
        return Err(src.at(
            Some(c.span()),
            "particles.count",
            format!("value {n} is beyond the {MAX_BODIES} particles a trajectory file can index"),
        ));
    }
    Ok(n as usize)
}

/// N_p from `particles.total_mass` ([`count_from_total_mass`]): at least one, at most
/// [`MAX_BODIES`].
fn count_from_mass(src: &Source, t: &Option<Spanned<f64>>, m: f64) -> Result<usize, ConfigError> {
    let key = "particles.total_mass";
    let tm = src.real(t, key, None, |x| x > 0.0, POSITIVE)?;
    let span = t.as_ref().map(|t| t.span());
    let n = count_from_total_mass(tm, m).ok_or_else(|| {
        src.at(
            span.clone(),
            key,
            format!(
                "value {tm} gives N_p = 32·round(M_T/(32 m)) = {:.4e} with m = {m:.4e}, beyond the {MAX_BODIES} particles a trajectory file can index",
                tm / m
            ),
        )
    })?;
    if n == 0 {
        return Err(src.at(
            span,
            key,
            format!("value {tm} gives N_p = 32·round(M_T/(32 m)) = 0 with m = {m:.4e}"),
        ));
    }
    Ok(n)
}
