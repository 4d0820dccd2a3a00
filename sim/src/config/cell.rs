//! `[box]`: the periodic cell, and the checks of what must fit in it: the interaction
//! range of the minimum image, and the settled layer under the top of the box.

use std::ops::Range;

use glam::DVec3;
use serde::Deserialize;
use toml::Spanned;

use super::base::{BaseKind, BaseSpec};
use super::locate::Source;
use super::{ConfigError, KeyAt, RunConfig};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct BoxSection {
    size: Option<Spanned<[f64; 3]>>,
    size_in_lengths: Option<Spanned<[f64; 3]>>,
}

/// The periodic cell as given: its size, the key that gave it and where, for the errors
/// that later checks make about it.
pub(super) struct Cell {
    /// L_x, L_y, L_z.
    pub size: DVec3,
    /// `box.size` or `box.size_in_lengths`.
    pub key: &'static str,
    /// Where the key's value is.
    pub span: Range<usize>,
    /// The key and its line.
    pub at: KeyAt,
}

/// The cell from `box.size` or `box.size_in_lengths` (in particle lengths `l`).
pub(super) fn cell(src: &Source, b: &BoxSection, l: f64) -> Result<Cell, ConfigError> {
    src.exactly_one(
        &b.size,
        &b.size_in_lengths,
        ("box.size", "box.size_in_lengths"),
    )?;
    let (size, key, scale) = match (&b.size, &b.size_in_lengths) {
        (Some(s), _) => (s, "box.size", 1.0),
        (None, Some(s)) => (s, "box.size_in_lengths", l),
        (None, None) => return Err(src.at(None, "box.size", "is required".into())),
    };
    let dims = *size.get_ref();
    if dims.iter().any(|&x| !(x.is_finite() && x > 0.0)) {
        return Err(src.at(
            Some(size.span()),
            key,
            format!("value {dims:?} must have three positive lengths"),
        ));
    }
    Ok(Cell {
        size: DVec3::from_array(dims) * scale,
        key,
        span: size.span(),
        at: src.key_at(key, size.span()),
    })
}

/// The engines' minimum image needs periodic lengths of at least twice the interaction
/// range (the largest pair reach plus the skin); checked here so that the error names the
/// file.
pub(super) fn check_interaction_range(
    src: &Source,
    cell: &Cell,
    l: f64,
    base: &BaseSpec,
    skin: f64,
) -> Result<(), ConfigError> {
    let base_radius = if base.kind == BaseKind::None {
        0.0
    } else {
        base.radius
    };
    let range = l.max(l / 2.0 + base_radius) + skin;
    if cell.size.x < 2.0 * range || cell.size.z < 2.0 * range {
        return Err(src.at(
            Some(cell.span.clone()),
            cell.key,
            format!(
                "box {:.4} × {:.4} (x × z) is below twice the interaction range {range:.4} (particle length {l}, base radius {base_radius}, run.skin {skin}): the minimum image would miss contacts",
                cell.size.x, cell.size.z
            ),
        ));
    }
    Ok(())
}

/// Densest solid fraction of a random packing (spheres; rods pack less densely): the
/// settled layer is never thinner than its particles' volume at this fraction.
pub const RANDOM_CLOSE_PACKING: f64 = 0.64;

/// What the settled layer of flowing particles needs in height, from the scene alone.
pub struct Room {
    /// Flowing particles.
    pub count: usize,
    /// Volume of one particle.
    pub volume: f64,
    /// Length of one particle (its reach in any orientation).
    pub reach: f64,
    /// Height of the base top (a lower bound before the base is made).
    pub base: f64,
}

impl Room {
    /// The least height, from the wall, that the settled layer needs in a cell of
    /// `lx · lz`: the base, the particles' volume at [`RANDOM_CLOSE_PACKING`] and one
    /// particle length above it. (The inserted layer starts dilute and may reach above the
    /// box: it falls into it.)
    pub fn needed(&self, lx: f64, lz: f64) -> f64 {
        let layer = self.count as f64 * self.volume / (lx * lz * RANDOM_CLOSE_PACKING);
        self.base + layer + self.reach
    }

    /// Why a layer that needs `needed` does not fit under a box top at `height`, or `None`.
    pub fn shortfall(&self, needed: f64, height: f64) -> Option<String> {
        (needed > height).then(|| {
            format!(
                "{} particles fill {:.4} of height even packed at the random close packing fraction {RANDOM_CLOSE_PACKING}, above a base top of at least {:.4}, and need a particle length ({:.4}) above that: {needed:.4} in all, but the box is {height:.4} high: give a taller box (at least {needed:.4}) or fewer particles",
                self.count,
                needed - self.base - self.reach,
                self.base,
                self.reach
            )
        })
    }
}

/// The lowest the base top can be before the base is made: a cut slab reaches its cut
/// height, any other base at least one sphere diameter.
fn thinnest_base(base: &BaseSpec) -> f64 {
    match (base.kind, base.cut_height) {
        (BaseKind::None, _) => 0.0,
        (BaseKind::Slab, Some(cut)) => cut.max(2.0 * base.radius),
        _ => 2.0 * base.radius,
    }
}

impl RunConfig {
    /// Refuses a scene whose particles cannot settle below the top of the box (they would
    /// flow above it, outside the cell chute-cg and the plots see), at the box's key.
    pub fn check_room(&self) -> Result<(), ConfigError> {
        let shape = self.shape();
        let layer = Room {
            count: self.count,
            volume: shape.mass() / shape.density,
            reach: shape.length(),
            base: thinnest_base(&self.base),
        };
        let size = self.physics.box_size;
        let needed = layer.needed(size.x, size.z);
        let Some(message) = layer.shortfall(needed, size.y) else {
            return Ok(());
        };
        let count = &self.origins.count;
        let message = format!("{message} (the count is set at `{}`)", count.key);
        Err(ConfigError::at_key(
            &self.source,
            &self.origins.box_size,
            message,
        ))
    }
}
