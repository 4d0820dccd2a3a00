//! The memory a profile run plans for, bounded whatever the number of widths (docs/cg.md,
//! "Memory"): the sums of every width and grid point exist once (each width is summed by
//! one task at a time), and a width set whose sums and rows do not fit the budget is
//! refused before its kernels or sums are allocated.

use std::mem::size_of;

use glam::DVec3;

use super::results::ProfileRow;
use crate::direct::DirectBands;
use crate::error::CgError;
use crate::field_set::{ContactSums, FieldSums};
use crate::grid_kernel::{GridKernel, CELLS_PER_POINT, CELL_BYTES, TABLE_BYTES_AT_HALF_WIDTH};
use crate::params::Grid;

/// The share of the memory this process may use (`chute_formats::host::process_memory`)
/// that a profile run plans for.
const BUDGET_FRACTION: f64 = 0.5;
/// The memory T^k_direct's first-pass sums may always take (within the budget), however
/// small the rest of the run: a few widths of rods, whose mass elements reach many grid
/// points, take tens of megabytes.
const DIRECT_SUMS_FLOOR: u64 = 128_000_000;
/// The budget where that memory cannot be read.
const FALLBACK_BUDGET: u64 = 2_000_000_000;

/// Peak bytes of the kernels of `widths` widths, of the sums and rows of their `points`
/// grid points (over all widths) and of the moments of the widest grid (`largest` points):
/// each width has its kernel's tables (their size on grids of spacing w/2); pass one holds
/// one set of field sums (two with the per-frame kinetic stress), which become the rows
/// width by width, and pass two holds the rows, the velocities and one set of direct sums;
/// each thread summing a width's contacts holds the moments of its cells. The frames held
/// (three pairs, see `passes`), a frame's sources and the start-up come on top
/// (docs/cg.md).
pub fn estimate(widths: usize, points: u64, largest: u64, per_frame: bool) -> u64 {
    let sums = size_of::<FieldSums>() as u64 * if per_frame { 2 } else { 1 }
        + size_of::<ContactSums>() as u64;
    let rows = (size_of::<ProfileRow>() + size_of::<Option<DVec3>>()) as u64;
    let direct = size_of::<[f64; 6]>() as u64;
    let kernels = (widths * (TABLE_BYTES_AT_HALF_WIDTH + size_of::<GridKernel>())) as u64;
    let threads = rayon::current_num_threads() as u64;
    let moments = threads * largest * (CELLS_PER_POINT * CELL_BYTES) as u64;
    kernels
        .saturating_add(moments)
        .saturating_add(points.saturating_mul(sums.max(rows + direct)))
}

/// Refuses the widths of `grids` when their sums and rows pass the budget, naming the
/// estimate and the budget.
pub(super) fn check(grids: &[Grid], per_frame: bool) -> Result<(), CgError> {
    let points: u64 = grids.iter().map(|g| g.count as u64).sum();
    let largest = grids.iter().map(|g| g.count as u64).max().unwrap_or(0);
    let widths = grids.len();
    let budget = budget();
    let needed = estimate(widths, points, largest, per_frame);
    if needed <= budget {
        return Ok(());
    }
    Err(CgError::parameter(
        "w",
        format!("{widths} widths"),
        format!(
            "their grids have {points} points in all, whose sums and profiles need about {} MB ({} bytes per grid point and {} kB per width), beyond the memory budget of {} MB (half the memory this process may use): give fewer widths, a larger --dy or a narrower --y-min/--y-max",
            mb(needed),
            estimate(0, 1, 0, per_frame),
            estimate(1, 0, 0, per_frame).div_ceil(1000),
            mb(budget)
        ),
    ))
}

/// The bytes a profile run may plan for: a share of what this process may use.
fn budget() -> u64 {
    chute_formats::host::process_memory()
        .map_or(FALLBACK_BUDGET, |m| (m as f64 * BUDGET_FRACTION) as u64)
}

/// Bytes in megabytes, for messages.
fn mb(bytes: u64) -> u64 {
    bytes.div_ceil(1_000_000)
}

/// Whether the sums of T^k_direct in the first pass (see [`crate::direct`]) of the whole
/// width set `grids` (of `widths`; also when some are read back, so that the widths
/// computed are summed as in a run of all at once) are worth their memory: at most as
/// large as the rest of the run's sums and rows ([`estimate`]) or [`DIRECT_SUMS_FLOOR`],
/// and within the budget beside them. Where they are not (hundreds of widths), a second
/// pass over the frames gives T^k_direct.
pub(super) fn direct_sums_fit(
    (grids, widths): (&[Grid], &[f64]),
    cutoff_factor: f64,
    core_reach: f64,
    per_frame: bool,
) -> bool {
    let points: u64 = grids.iter().map(|g| g.count as u64).sum();
    let largest = grids.iter().map(|g| g.count as u64).max().unwrap_or(0);
    let bands: u64 = grids
        .iter()
        .zip(widths)
        .map(|(grid, w)| DirectBands::bytes(grid, cutoff_factor * w, core_reach))
        .sum();
    let rest = estimate(grids.len(), points, largest, per_frame);
    bands <= rest.max(DIRECT_SUMS_FLOOR) && rest.saturating_add(bands) <= budget()
}
