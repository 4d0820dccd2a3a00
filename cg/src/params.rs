//! Parameters of a coarse-graining run.

use serde::{Deserialize, Serialize};

use crate::error::CgError;

/// How a particle's mass is distributed over mass elements (model.md §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MassModel {
    /// One element at the centre of mass (the standard definition).
    Point,
    /// `elements` Gauss–Legendre elements along the core segment.
    Segment {
        /// Number of elements n_q.
        elements: usize,
    },
}

/// Which kinetic-stress definition is written as σ^k.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum KineticDefinition {
    /// `⟨M⟩ − ⟨ρ⟩ V⊗V` with V from the time-averaged fields (model.md §5, the default).
    Steady,
    /// `⟨M − P⊗P/ρ⟩`: fluctuations about each frame's own CG velocity.
    PerFrame,
}

/// Where the contact stress of a contact with a fixed body (base sphere, wall) is integrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum FixedConvention {
    /// Only from the contact point to the flowing particle's centre; the base force enters
    /// the interaction force density (MercuryDPM's default).
    FlowingCentre,
    /// On to the fixed body's centre as well (for the wall: its foot point on the wall plane).
    FixedCentre,
}

/// The y grid: a range and either a spacing or a point count. Unset ends default to the wall
/// (or 0) and the box height.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct GridSpec {
    /// Lowest grid point.
    pub y_min: Option<f64>,
    /// Highest grid point.
    pub y_max: Option<f64>,
    /// Spacing between grid points, for every width (default: half of each width, which
    /// samples a Gaussian-smoothed profile without loss: its spectrum at the Nyquist
    /// wavenumber 2π/w is e^{−2π²} ≈ 3e-9).
    pub spacing: Option<f64>,
    /// Number of grid points (instead of a spacing).
    pub count: Option<usize>,
}

/// Every option of a profile run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Kernel widths w (standard deviations), all computed in one pass.
    pub widths: Vec<f64>,
    /// Cutoff factor c: the kernel is truncated at c·w.
    pub cutoff_factor: f64,
    /// Earliest frame time used (inclusive).
    pub t_min: Option<f64>,
    /// Latest frame time used (inclusive).
    pub t_max: Option<f64>,
    /// Use every frame, ignoring the steady window a run file records (used by default
    /// when neither `t_min` nor `t_max` is given).
    pub all_frames: bool,
    /// Use every `stride`-th particle frame of the window.
    pub stride: usize,
    /// The y grid.
    pub grid: GridSpec,
    /// Mass representation.
    pub mass_model: MassModel,
    /// Kinetic-stress definition.
    pub kinetic: KineticDefinition,
    /// Fixed-particle convention of the contact stress.
    pub fixed: FixedConvention,
    /// Compute T^k_direct in a second pass over the particle frames.
    pub direct_pass: bool,
    /// Number of bins of the orientation-angle histogram over [−90°, 90°).
    pub orientation_bins: usize,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            widths: vec![0.005, 0.01, 0.02, 0.05],
            cutoff_factor: 3.0,
            t_min: None,
            t_max: None,
            all_frames: false,
            stride: 1,
            grid: GridSpec::default(),
            mass_model: MassModel::Point,
            kinetic: KineticDefinition::Steady,
            fixed: FixedConvention::FlowingCentre,
            direct_pass: true,
            orientation_bins: 36,
        }
    }
}

/// Refuses a time window `[t_min, t_max]` (an infinite end: not given) that is negative,
/// not a number or empty. A run's times start at 0: a negative bound used to be rounded
/// to the frame at t = 0 (`--t-min=-5 --t-max=-1` profiled that frame and exited 0).
pub fn check_times(t_min: f64, t_max: f64) -> Result<(), CgError> {
    let given = |t: f64| !t.is_infinite();
    for (name, t) in [("t-min", t_min), ("t-max", t_max)] {
        if given(t) && (t.is_nan() || t < 0.0) {
            return Err(CgError::parameter(
                name,
                t,
                "times start at 0: give a time of the run (t ≥ 0)",
            ));
        }
    }
    if t_max == f64::NEG_INFINITY || t_min == f64::INFINITY {
        return Err(CgError::parameter(
            "t-min",
            t_min,
            "the time window is empty",
        ));
    }
    if t_min > t_max {
        return Err(CgError::parameter(
            "t-max",
            t_max,
            format!("must not be below t-min = {t_min}: the time window is empty"),
        ));
    }
    Ok(())
}

impl Params {
    /// Checks every option's range, naming the first bad one.
    pub fn validate(&self) -> Result<(), CgError> {
        if self.widths.is_empty() {
            return Err(CgError::parameter("w", "[]", "give at least one width"));
        }
        for (k, &w) in self.widths.iter().enumerate() {
            if !(w > 0.0 && w.is_finite()) {
                return Err(CgError::parameter("w", w, "widths must be positive"));
            }
            // A repeated width was profiled (and written) twice.
            if self.widths[..k].contains(&w) {
                return Err(CgError::parameter(
                    "w",
                    w,
                    "is given twice: give each width once",
                ));
            }
        }
        if !(self.cutoff_factor > 0.0 && self.cutoff_factor.is_finite()) {
            return Err(CgError::parameter(
                "cutoff",
                self.cutoff_factor,
                "the cutoff factor c must be positive",
            ));
        }
        if self.stride == 0 {
            return Err(CgError::parameter(
                "stride",
                0,
                "the stride must be at least 1",
            ));
        }
        check_times(
            self.t_min.unwrap_or(f64::NEG_INFINITY),
            self.t_max.unwrap_or(f64::INFINITY),
        )?;
        if let MassModel::Segment { elements } = self.mass_model {
            if !(1..=64).contains(&elements) {
                return Err(CgError::parameter(
                    "segments",
                    elements,
                    "n_q must be between 1 and 64",
                ));
            }
        }
        if let Some(h) = self.grid.spacing {
            if !(h > 0.0 && h.is_finite()) {
                return Err(CgError::parameter(
                    "dy",
                    h,
                    "the grid spacing must be positive",
                ));
            }
        }
        if let Some(n) = self.grid.count {
            if n < 2 {
                return Err(CgError::parameter(
                    "ny",
                    n,
                    "the grid needs at least 2 points",
                ));
            }
        }
        if let (Some(a), Some(b)) = (self.grid.y_min, self.grid.y_max) {
            if b.partial_cmp(&a) != Some(std::cmp::Ordering::Greater) {
                return Err(CgError::parameter(
                    "y-max",
                    b,
                    format!("must be above y-min = {a}"),
                ));
            }
        }
        if self.orientation_bins == 0 {
            return Err(CgError::parameter(
                "orientation-bins",
                0,
                "need at least one bin",
            ));
        }
        Ok(())
    }
}

/// The y grid points `y_k = y_min + k·spacing`, `k = 0..count`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// First grid point.
    pub y_min: f64,
    /// Spacing.
    pub spacing: f64,
    /// Number of points.
    pub count: usize,
}

/// Most grid points allowed, to refuse a typo such as `--dy 1e-9` before allocating.
const MAX_GRID_POINTS: usize = 2_000_000;

/// The error of a grid spacing `h` that leaves one point in `[y_min, y_max]`: `--dy` too
/// large, or (the default spacing w/2) a width too large for the layer. It used to pass,
/// and every centre then lay "outside the grid y = 0..0".
fn one_point_grid(spec: &GridSpec, width: f64, h: f64, (y_min, y_max): (f64, f64)) -> CgError {
    let range = format!(
        "the grid range y = {y_min}..{y_max} ({} high)",
        y_max - y_min
    );
    match spec.spacing {
        Some(dy) => CgError::parameter(
            "dy",
            dy,
            format!("exceeds {range}: the grid would be one point; give a smaller --dy or --ny"),
        ),
        None => CgError::parameter(
            "w",
            width,
            format!(
                "is too large for the layer: its grid (spacing w/2 = {h}) has one point in {range}, so its profile would be one value; give w at most {} or set --ny",
                2.0 * (y_max - y_min)
            ),
        ),
    }
}

impl Grid {
    /// Resolves a [`GridSpec`] for the kernel `width` with the defaults of a scene (`floor`:
    /// wall or 0, `height`: box height).
    pub fn resolve(spec: &GridSpec, floor: f64, height: f64, width: f64) -> Result<Grid, CgError> {
        let y_min = spec.y_min.unwrap_or(floor);
        let y_max = spec.y_max.unwrap_or(height);
        if y_max.partial_cmp(&y_min) != Some(std::cmp::Ordering::Greater) {
            return Err(CgError::parameter(
                "y-max",
                y_max,
                format!("must be above y-min = {y_min}"),
            ));
        }
        let (spacing, count) = match (spec.count, spec.spacing) {
            (Some(n), _) => ((y_max - y_min) / (n - 1) as f64, n),
            (None, h) => {
                let h = h.unwrap_or(0.5 * width);
                let n = ((y_max - y_min) / h).floor() + 1.0;
                if n > MAX_GRID_POINTS as f64 {
                    return Err(CgError::parameter(
                        "dy",
                        h,
                        format!(
                            "gives {n} grid points over [{y_min}, {y_max}]; at most {MAX_GRID_POINTS}"
                        ),
                    ));
                }
                if n < 2.0 {
                    return Err(one_point_grid(spec, width, h, (y_min, y_max)));
                }
                (h, n as usize)
            }
        };
        if count > MAX_GRID_POINTS {
            return Err(CgError::parameter(
                "ny",
                count,
                format!("at most {MAX_GRID_POINTS} grid points"),
            ));
        }
        Ok(Grid {
            y_min,
            spacing,
            count,
        })
    }

    /// Grid point k.
    #[inline]
    pub fn y(&self, k: usize) -> f64 {
        self.y_min + k as f64 * self.spacing
    }

    /// Index range of the grid points in the closed interval [lo, hi] (empty if none).
    #[inline]
    pub fn range(&self, lo: f64, hi: f64) -> std::ops::Range<usize> {
        let first = ((lo - self.y_min) / self.spacing).ceil().max(0.0);
        let last = ((hi - self.y_min) / self.spacing).floor() + 1.0;
        let last = last.min(self.count as f64);
        if last <= first {
            0..0
        } else {
            first as usize..last as usize
        }
    }
}
