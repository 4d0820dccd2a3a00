//! Coarse-grained observables of the plateau flows (bulk φ, μ_eff = −σ_xy/σ_yy and T^k_xx
//! at w = d/4), and the coarse-graining settings a user trades for speed (frames used,
//! kernel width, mass elements per rod) measured on the reference branches against the
//! seeds' scatter.

use std::path::Path;

use anyhow::Result;
use chute_cg::{MassModel, Params, ProfileRow, Profiler, Profiles};
use chute_formats::Estimate;
use chute_sim::sweep::measure::BULK_MARGIN;

use crate::study::common::timed;

/// The coarse-grained observables, in the order [`values`] gives them.
pub const NAMES: [&str; 3] = ["bulk φ (CG)", "μ_eff (CG)", "T^k_xx"];

/// The reference parameters at kernel width `w`: point masses, the default cutoff (3w),
/// T^k = σ^k − T^γ from one pass (model.md §5).
pub fn reference_params(w: f64) -> Params {
    Params {
        widths: vec![w],
        direct_pass: false,
        ..Params::default()
    }
}

/// The grid rows of the bulk: the heights holding the middle half of the layer's mass
/// (the fraction [`BULK_MARGIN`] left out below and above, as the sweep table's φ and the
/// study's bulk means do), away from the base and the free surface.
pub fn bulk_rows(rows: &[ProfileRow]) -> Vec<&ProfileRow> {
    let total: f64 = rows.iter().map(|r| r.density).sum();
    let mut below = 0.0;
    rows.iter()
        .filter(|r| {
            below += r.density;
            below >= BULK_MARGIN * total && below <= (1.0 - BULK_MARGIN) * total
        })
        .collect()
}

/// Bulk φ, μ_eff = −σ_xy/σ_yy (ratio of the bulk means of the total stress) and T^k_xx
/// (the bulk mean of the scale-free kinetic stress) of a profile run.
fn bulk_values(p: &Profiles) -> [f64; 3] {
    let bulk = bulk_rows(&p.widths[0].rows);
    let mean = |f: &dyn Fn(&ProfileRow) -> Option<f64>| {
        let v: Vec<f64> = bulk.iter().filter_map(|r| f(r)).collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let shear = mean(&|r| r.total_stress.map(|s| s[1]));
    let normal = mean(&|r| r.total_stress.map(|s| s[4]));
    [
        mean(&|r| Some(r.solid_fraction)),
        -shear / normal,
        mean(&|r| r.scale_free_kinetic_stress.map(|s| s[0])),
    ]
}

/// The observables of the run whose first part is `path` (with the parts that lengthened
/// it) over the time window `stretch`, coarse-grained with `params`, and the wall seconds
/// of the profile run.
pub fn values(path: &Path, params: &Params, stretch: [f64; 2]) -> Result<([f64; 3], f64)> {
    let params = Params {
        t_min: Some(stretch[0]),
        t_max: Some(stretch[1]),
        ..params.clone()
    };
    let parts = chute_sim::resume::parts_of(path);
    let (p, seconds) = timed(|| Profiler::new(params).quiet(true).run(&parts));
    Ok((bulk_values(&p?), seconds))
}

/// The seeds' mean of each bulk value of [`values`], with the scatter of the seeds over √k
/// as its error (the chaos floor: the seeds have no error of their own here).
pub fn seed_means(per_seed: &[[f64; 3]]) -> [Estimate; 3] {
    std::array::from_fn(|k| {
        chute_regime::replicas::pooled(
            &per_seed
                .iter()
                .map(|v| Estimate {
                    value: v[k],
                    error: f64::NAN,
                })
                .collect::<Vec<_>>(),
        )
    })
}

/// A coarse-graining setting of one group.
pub struct CgSetting {
    /// What the report calls it.
    pub label: String,
    /// Its value of the group's parameter (the interval between frames used, w/d, n_q with
    /// the point mass as 0), the picture's abscissa where the group trades resolution.
    pub value: f64,
    /// The parameters.
    pub params: Params,
}

/// What a group's settings trade against accuracy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trade {
    /// Seconds: the cheapest setting within the chaos floor is the recommendation, and the
    /// picture plots the error against the wall seconds.
    Speed,
    /// Resolution at no difference in cost (the kernel width: every w costs the same within
    /// the timing noise, as the group's table shows): the widest setting within the floor is
    /// the recommendation, and the picture plots the error against the parameter, named by
    /// `axis`.
    Resolution {
        /// The abscissa's label.
        axis: &'static str,
    },
}

/// A group of coarse-graining settings, its reference first.
pub struct CgGroup {
    /// What the report calls the group.
    pub name: &'static str,
    /// What it trades.
    pub trade: Trade,
    /// The settings.
    pub settings: Vec<CgSetting>,
}

/// The groups of coarse-graining settings, each with its reference first: frames used
/// (every `stride`-th of the branches' frames every `interval`), kernel widths around d/4,
/// and mass elements per rod (the reference n_q = 16 Gauss–Legendre elements, against the
/// standard point mass and fewer elements).
pub fn groups(d: f64, interval: f64) -> Vec<CgGroup> {
    let w = d / 4.0;
    let frames = [1usize, 2, 4, 8].map(|stride| CgSetting {
        label: format!("frames every {}", stride as f64 * interval),
        value: stride as f64 * interval,
        params: Params {
            stride,
            ..reference_params(w)
        },
    });
    let widths = [0.25, 0.125, 0.5, 1.0].map(|f| CgSetting {
        label: format!("w = {f} d"),
        value: f,
        params: reference_params(f * d),
    });
    let segment = |n_q: usize| CgSetting {
        label: format!("segment, n_q = {n_q}"),
        value: n_q as f64,
        params: Params {
            mass_model: MassModel::Segment { elements: n_q },
            ..reference_params(w)
        },
    };
    let mut elements = vec![segment(16)];
    elements.push(CgSetting {
        label: "point mass".into(),
        value: 0.0,
        params: reference_params(w),
    });
    elements.extend([1, 2, 4, 8].map(segment));
    vec![
        CgGroup {
            name: "frames used",
            trade: Trade::Speed,
            settings: frames.into(),
        },
        CgGroup {
            name: "kernel width",
            trade: Trade::Resolution {
                axis: "kernel width w / d",
            },
            settings: widths.into(),
        },
        CgGroup {
            name: "mass elements",
            trade: Trade::Speed,
            settings: elements,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(y: f64, density: f64) -> ProfileRow {
        ProfileRow {
            y,
            density,
            solid_fraction: density,
            ..ProfileRow::default()
        }
    }

    /// A uniform layer on heights 0..100 above empty space: the bulk is the middle half of
    /// the layer's grid points, whatever lies above the surface.
    #[test]
    fn the_bulk_is_the_middle_half_of_the_mass() {
        let rows: Vec<ProfileRow> = (0..200)
            .map(|k| row(k as f64, if k < 100 { 1.0 } else { 0.0 }))
            .collect();
        let bulk = bulk_rows(&rows);
        let (lo, hi) = (bulk[0].y, bulk[bulk.len() - 1].y);
        assert!(
            (24.0..=25.0).contains(&lo) && (74.0..=75.0).contains(&hi),
            "{lo}..{hi}"
        );
    }
}
