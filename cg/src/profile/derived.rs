//! Derived fields (model.md §5–6): the time averages of the field sums, and what follows
//! from them at each grid point: V, ∂_yV, the kinetic and total stresses, the spread D, the
//! Artoni–Richard correction T^γ and the scale-free T^k, the order tensor Q with its S and
//! director.

use super::passes::PassOneSums;
use super::results::{OrientationHistogram, ProfileRow, WidthProfile};
use crate::accumulate::Accumulator;
use crate::field_set::{ContactSums, DirectSums, FieldSums};
use crate::kernel::Kernel;
use crate::params::Grid;
use crate::tensor::{symmetric_eigen, symmetric_index, SYMMETRIC_PAIRS};

/// The profiles of every width from pass one's sums, which are taken out of `total` and
/// freed width by width as their rows are made: the sums and the rows of all widths are
/// never held together (the memory bound of docs/cg.md).
pub(super) fn time_averages(
    acc: &Accumulator,
    total: &mut PassOneSums,
    per_frame: bool,
) -> Vec<WidthProfile> {
    let sums = std::mem::take(&mut total.sums);
    let contacts = std::mem::take(&mut total.contacts);
    let total = &*total;
    acc.kernels
        .iter()
        .zip(sums.into_iter().zip(contacts))
        .map(|(on_grid, sums)| {
            let (kernel, grid) = (&on_grid.kernel, &on_grid.grid);
            WidthProfile {
                width: kernel.width,
                grid: *grid,
                kernel_second_moment: kernel.second_moment(),
                rows: rows(kernel, grid, sums, total, per_frame),
            }
        })
        .collect()
}

/// The rows of one width, one per grid point.
fn rows(
    kernel: &Kernel,
    grid: &Grid,
    (sums, contacts): (Vec<FieldSums>, Vec<ContactSums>),
    total: &PassOneSums,
    per_frame: bool,
) -> Vec<ProfileRow> {
    let frames = total.frames as f64;
    // Contact fields exist only when some contact frame was used.
    let contact_frames = (total.contact_frames > 0).then_some(total.contact_frames as f64);
    sums.iter()
        .zip(&contacts)
        .enumerate()
        .map(|(k, (sum, contact))| {
            let mut row = mass_row(grid.y(k), sum, frames);
            if let Some(contact_frames) = contact_frames {
                row.contact_stress = Some(contact.contact_stress.map(|s| s / contact_frames));
                row.base_force_density = Some(contact.base_force.map(|f| f / contact_frames));
            }
            if row.density > 0.0 {
                derive_velocity_fields(&mut row, sum, frames, kernel, per_frame);
            } else {
                massless(&mut row);
            }
            row
        })
        .collect()
}

/// The row at height `y` with its density and solid fraction, every other field missing.
fn mass_row(y: f64, sum: &FieldSums, frames: f64) -> ProfileRow {
    ProfileRow {
        y,
        density: sum.density / frames,
        solid_fraction: sum.volume_fraction / frames,
        ..ProfileRow::default()
    }
}

/// A grid point without mass: the mass-weighted stresses vanish with it (M = 0 there),
/// while V, ∂V, D and Q stay undefined (missing).
fn massless(row: &mut ProfileRow) {
    row.kinetic_stress = Some([0.0; 6]);
    row.gradient_stress = Some([0.0; 6]);
    row.scale_free_kinetic_stress = Some([0.0; 6]);
    row.total_stress = row.contact_stress;
}

/// The fields defined only where ⟨ρ⟩ > 0: V, ∂V, σ^k, σ, D, T^γ, T^k, Q.
fn derive_velocity_fields(
    row: &mut ProfileRow,
    sum: &FieldSums,
    frames: f64,
    kernel: &Kernel,
    per_frame: bool,
) {
    let mean = |s: f64| s / frames;
    let rho = mean(sum.density);
    let velocity = sum.momentum.map(|p| mean(p) / rho);
    // ∂_y V = (∂_y P − V ∂_y ρ)/ρ.
    let density_gradient = mean(sum.density_gradient);
    let gradient =
        [0, 1, 2].map(|a| (mean(sum.momentum_gradient[a]) - velocity[a] * density_gradient) / rho);
    let kinetic = kinetic_stress(sum, frames, rho, velocity, per_frame);
    let spread_y = mean(sum.second_moment) / rho;
    let w2 = kernel.width * kernel.width;
    let gradient_stress = SYMMETRIC_PAIRS.map(|(a, b)| rho * spread_y * gradient[a] * gradient[b]);
    let scale_free: [f64; 6] = std::array::from_fn(|n| kinetic[n] - gradient_stress[n]);
    row.velocity = finite_array(velocity);
    row.velocity_gradient = finite_array(gradient);
    row.kinetic_stress = finite_array(kinetic);
    row.spread = finite_array([w2, spread_y, w2]);
    row.gradient_stress = finite_array(gradient_stress);
    row.scale_free_kinetic_stress = finite_array(scale_free);
    if let (Some(contact), Some(kinetic)) = (row.contact_stress, row.kinetic_stress) {
        row.total_stress = finite_array(total_stress(contact, &kinetic));
    }
    order_fields(row, sum.order_density.map(|q| mean(q) / rho));
}

/// σ^k: the average of each frame's M − P⊗P/ρ (per frame), or ⟨M⟩ − ρV⊗V about the
/// time-averaged velocity (steady).
fn kinetic_stress(
    sum: &FieldSums,
    frames: f64,
    rho: f64,
    velocity: [f64; 3],
    per_frame: bool,
) -> [f64; 6] {
    std::array::from_fn(|n| {
        if per_frame {
            sum.frame_kinetic_stress[n] / frames
        } else {
            let (a, b) = SYMMETRIC_PAIRS[n];
            sum.momentum_flux[n] / frames - rho * velocity[a] * velocity[b]
        }
    })
}

/// σ = σ^c + σ^k, row-major.
fn total_stress(contact: [f64; 9], kinetic: &[f64; 6]) -> [f64; 9] {
    let mut total = contact;
    for a in 0..3 {
        for b in 0..3 {
            total[3 * a + b] += kinetic[symmetric_index(a, b)];
        }
    }
    total
}

/// Q where it is finite, with its largest eigenvalue S and the director's angle.
fn order_fields(row: &mut ProfileRow, order: [f64; 6]) {
    let Some(q) = finite_array(order) else {
        return;
    };
    row.order_tensor = Some(q);
    // A finite Q always has its decomposition.
    let Some([(largest, director), ..]) = symmetric_eigen(&q) else {
        return;
    };
    row.nematic_order = finite(largest);
    row.director_angle_deg = finite(director_angle_deg(director));
}

/// The angle of the director's x–y projection to the flow direction x, in degrees. The
/// director is a line (±d): its angle is folded into (−90°, 90°].
fn director_angle_deg(director: [f64; 3]) -> f64 {
    let angle = director[1].atan2(director[0]).to_degrees();
    if angle <= -90.0 {
        angle + 180.0
    } else if angle > 90.0 {
        angle - 180.0
    } else {
        angle
    }
}

/// T^k_direct of every row from the pass-two sums (0 where no mass is).
pub(super) fn set_direct_kinetic_stress(
    widths: &mut [WidthProfile],
    (sums, frames): (DirectSums, u64),
) {
    for (profile, sums) in widths.iter_mut().zip(&sums) {
        for (row, sum) in profile.rows.iter_mut().zip(sums) {
            row.direct_kinetic_stress = Some(if row.density <= 0.0 {
                [0.0; 6]
            } else {
                sum.map(|s| s / frames as f64)
            });
        }
    }
}

/// The orientation counts as a probability density per degree over [−90°, 90°).
pub(super) fn orientation_histogram(counts: &[f64], bins: usize) -> OrientationHistogram {
    let samples: f64 = counts.iter().sum();
    let bin_width = 180.0 / bins as f64;
    OrientationHistogram {
        bin_start_deg: (0..bins).map(|b| -90.0 + b as f64 * bin_width).collect(),
        bin_width_deg: bin_width,
        density_per_deg: counts.iter().map(|&c| c / (samples * bin_width)).collect(),
        samples: samples as u64,
    }
}

/// A finite value, or missing.
fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// All components finite, or missing.
fn finite_array<const N: usize>(a: [f64; N]) -> Option<[f64; N]> {
    a.iter().all(|x| x.is_finite()).then_some(a)
}
