//! `[insert]`: where and how the flowing particles are placed at the start.

use serde::Deserialize;
use toml::Spanned;

use super::locate::Source;
use super::ConfigError;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct InsertSection {
    solid_fraction: Option<Spanned<f64>>,
    gap: Option<Spanned<f64>>,
    surface_velocity: Option<Spanned<f64>>,
}

/// Where flowing particles are inserted.
#[derive(Debug, Clone, PartialEq)]
pub struct InsertSpec {
    /// Solid fraction of the inserted layer (sets its height).
    pub solid_fraction: f64,
    /// Clearance between the top of the base and the lowest particle surface.
    pub gap: f64,
    /// Down-slope velocity of the top of the inserted layer, with Bagnold's profile
    /// v_s (1 − (1 − s)^{3/2}) below it (s the height fraction in the layer); 0: at rest.
    pub surface_velocity: f64,
}

/// Insertion of the flowing particles (of length `l`): the solid fraction, the gap above
/// the base and the starting velocity profile.
pub(super) fn insert_spec(
    src: &Source,
    ins: &InsertSection,
    l: f64,
) -> Result<InsertSpec, ConfigError> {
    Ok(InsertSpec {
        // Random sequential addition of rods jams near 0.3–0.38; 0.25 fills quickly.
        solid_fraction: src.real(
            &ins.solid_fraction,
            "insert.solid_fraction",
            Some(0.25),
            |x| x > 0.0 && x <= 0.3,
            "must be in (0, 0.3] (random insertion jams above)",
        )?,
        gap: src.real(
            &ins.gap,
            "insert.gap",
            Some(l / 2.0),
            |x| x >= 0.0,
            "must be ≥ 0",
        )?,
        surface_velocity: src.real(
            &ins.surface_velocity,
            "insert.surface_velocity",
            Some(0.0),
            |x| x.is_finite() && x.abs() <= 1e3,
            "must be a finite velocity of at most 1000 in the scene's units",
        )?,
    })
}
