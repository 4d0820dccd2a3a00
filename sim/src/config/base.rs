//! `[base]`: the rough base, its kind, sphere radius, count or coverage, cut height and
//! seed; and the paper's count of base spheres per area, which the set-up makes.

use std::f64::consts::PI;

use glam::DVec3;
use serde::Deserialize;
use toml::Spanned;

use super::cell::Cell;
use super::locate::Source;
use super::read::POSITIVE;
use super::{whole, ConfigError, KeyAt, MAX_BODIES};

/// How the rough base is made (model.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BaseKind {
    /// The paper's base (default): the lowest spheres of a slab settled under gravity onto
    /// the wall, so that their centres span about one diameter in height.
    Slab,
    /// A disordered monolayer of spheres resting on the wall (every centre at y = R), at a
    /// 2D coverage. Too smooth for a steady flow (model.md §2); kept for comparison.
    Settled,
    /// Sphere centres at random positions on the wall (overlaps allowed), by count.
    Random,
    /// No base spheres: the flat wall only.
    None,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct BaseSection {
    kind: Option<Spanned<BaseKind>>,
    radius: Option<Spanned<f64>>,
    coverage: Option<Spanned<f64>>,
    count: Option<Spanned<i64>>,
    cut_height: Option<Spanned<f64>>,
    seed: Option<Spanned<u64>>,
}

/// The base as the scene asks for it.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseSpec {
    /// Kind of base.
    pub kind: BaseKind,
    /// Sphere radius R.
    pub radius: f64,
    /// Target 2D coverage (settled base): N_b π R² / (L_x L_z).
    pub coverage: f64,
    /// Number of spheres: given (random), from the coverage (settled), the paper's count per
    /// area (slab, N_b = round(385/256 · L_x L_z / (2R)²)), or 0 for a slab cut at
    /// `cut_height`, whose count is known only once it has settled.
    pub count: usize,
    /// Slab: height (absolute, above the wall y = 0) below which settled centres are kept;
    /// `None` keeps the `count` lowest centres instead.
    pub cut_height: Option<f64>,
    /// Seed of the base.
    pub seed: u64,
}

impl BaseSpec {
    /// One line for the derived values: kind, count or cut, radius.
    pub fn describe(&self) -> String {
        match self.cut_height {
            Some(h) => format!("{:?} cut at y < {h:.4} (R = {:.4})", self.kind, self.radius),
            None => format!(
                "{:?} of {} spheres (R = {:.4})",
                self.kind, self.count, self.radius
            ),
        }
    }
}

/// Spheres per (2R)² of the paper's base: 385 of radius l/2 in 16l × 16l (model.md §2).
pub const PAPER_BASE_PER_DIAMETER_SQUARED: f64 = 385.0 / 256.0;

/// N_b of a slab base without a cut height: the paper's count per area, scaled to the box;
/// `None` beyond [`MAX_BODIES`].
pub fn slab_base_count(radius: f64, box_size: DVec3) -> Option<usize> {
    let diameter = 2.0 * radius;
    let n = PAPER_BASE_PER_DIAMETER_SQUARED * box_size.x * box_size.z / (diameter * diameter);
    whole(n, MAX_BODIES).map(|n| n as usize)
}

/// The error for a box whose base would hold more spheres than a file can index.
fn too_many_base(src: &Source, box_key: &KeyAt, radius: f64) -> ConfigError {
    let message = format!(
        "the base of this box with base.radius = {radius} would hold more than the {MAX_BODIES} spheres a trajectory file can index"
    );
    ConfigError::at_key(src.name, box_key, message)
}

/// The rough base: its kind, sphere radius and count (from the cut height, the coverage or
/// the count the kind takes), and its seed (default: the scene's).
pub(super) fn base_spec(
    src: &Source,
    bs: &BaseSection,
    cell: &Cell,
    l: f64,
    seed: u64,
) -> Result<BaseSpec, ConfigError> {
    let kind = bs.kind.as_ref().map_or(BaseKind::Slab, |k| *k.get_ref());
    let radius = src.real(
        &bs.radius,
        "base.radius",
        Some(l / 2.0),
        |x| x > 0.0,
        POSITIVE,
    )?;
    let cut_height = cut_height(src, bs, radius)?;
    let box_size = cell.size;
    if kind != BaseKind::None && (box_size.x < 4.0 * radius || box_size.z < 4.0 * radius) {
        return Err(src.at(
            Some(cell.span.clone()),
            cell.key,
            format!(
                "box {:.4} × {:.4} (x × z) is smaller than two base spheres of radius base.radius = {radius} (needs ≥ 4R = {} on both)",
                box_size.x,
                box_size.z,
                4.0 * radius
            ),
        ));
    }
    if kind != BaseKind::Slab {
        let takes = "only a slab base (kind = \"slab\") takes `cut_height`";
        src.refuse_given(&bs.cut_height, "base.cut_height", takes)?;
    }
    let (coverage, count) = coverage_and_count(src, bs, kind, radius, cut_height, cell)?;
    Ok(BaseSpec {
        kind,
        radius,
        coverage,
        count,
        cut_height,
        seed: bs.seed.as_ref().map_or(seed, |s| *s.get_ref()),
    })
}

/// `base.cut_height`, checked against the sphere radius: a cut inside the bottom layer
/// keeps no sphere; one above the lowest three diameters would reach the loose top of the
/// settled slab.
fn cut_height(src: &Source, bs: &BaseSection, radius: f64) -> Result<Option<f64>, ConfigError> {
    if bs.cut_height.is_none() {
        return Ok(None);
    }
    let range = format!("must be in (R, 6R] = ({radius}, {}]", 6.0 * radius);
    let cut = src.real(
        &bs.cut_height,
        "base.cut_height",
        None,
        |h| h > radius && h <= 6.0 * radius,
        &range,
    )?;
    Ok(Some(cut))
}

/// The base's coverage (area fraction of the spheres' disks) and sphere count: a slab's from
/// the paper's count per area (or 0, counted once cut, with `cut_height`), a settled base's
/// from `coverage`, a random base's from `count`; the keys another kind takes are errors.
fn coverage_and_count(
    src: &Source,
    bs: &BaseSection,
    kind: BaseKind,
    radius: f64,
    cut_height: Option<f64>,
    cell: &Cell,
) -> Result<(f64, usize), ConfigError> {
    let area = cell.size.x * cell.size.z;
    let disks = |n: usize| (n as f64 * PI * radius * radius / area, n);
    let too_many = || too_many_base(src, &cell.at, radius);
    match kind {
        BaseKind::Slab => {
            let takes = "a slab base takes `cut_height` (or nothing), not";
            src.refuse_given(
                &bs.coverage,
                "base.coverage",
                &format!("{takes} `coverage`"),
            )?;
            src.refuse_given(&bs.count, "base.count", &format!("{takes} `count`"))?;
            match cut_height {
                Some(_) => Ok(disks(0)),
                None => slab_base_count(radius, cell.size)
                    .map(disks)
                    .ok_or_else(too_many),
            }
        }
        BaseKind::Settled => {
            let takes = "a settled base takes `coverage`, not `count`";
            src.refuse_given(&bs.count, "base.count", takes)?;
            // Random close packing of monodisperse disks is ≈ 0.84: above it a disordered
            // monolayer cannot be made.
            let coverage = src.real(
                &bs.coverage,
                "base.coverage",
                Some(0.8),
                |x| x > 0.0 && x <= 0.84,
                "must be in (0, 0.84] (disordered disk packing)",
            )?;
            let n = whole(coverage * area / (PI * radius * radius), MAX_BODIES);
            Ok((coverage, n.ok_or_else(too_many)? as usize))
        }
        BaseKind::Random => {
            let takes = "a random base takes `count`, not `coverage`";
            src.refuse_given(&bs.coverage, "base.coverage", takes)?;
            random_count(src, bs).map(disks)
        }
        BaseKind::None => Ok((0.0, 0)),
    }
}

/// `base.count` of a random base: required, at least one, at most [`MAX_BODIES`].
fn random_count(src: &Source, bs: &BaseSection) -> Result<usize, ConfigError> {
    let Some(cn) = &bs.count else {
        return Err(src.at(
            bs.kind.as_ref().map(|k| k.span()),
            "base.count",
            "a random base needs `count`".into(),
        ));
    };
    let n = src.count(cn, "base.count", 1)?;
    if n > MAX_BODIES {
        return Err(src.at(
            Some(cn.span()),
            "base.count",
            format!(
                "value {n} is beyond the {MAX_BODIES} base spheres a trajectory file can index"
            ),
        ));
    }
    Ok(n as usize)
}
