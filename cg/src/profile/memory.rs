//! The memory a profile run plans for, bounded whatever the number of widths (docs/cg.md,
//! "Memory"): the sums of every width and grid point exist once (each width is summed by
//! one task at a time), and a width set whose sums and rows do not fit the budget is
//! refused before its kernels or sums are allocated.

use std::mem::size_of;

use glam::DVec3;

use super::results::ProfileRow;
use crate::error::CgError;
use crate::field_set::FieldSums;
use crate::grid_kernel::{GridKernel, TABLE_BYTES_AT_HALF_WIDTH};
use crate::params::Grid;

/// The share of the memory this process may use (`chute_formats::host::process_memory`)
/// that a profile run plans for.
const BUDGET_FRACTION: f64 = 0.5;
/// The budget where that memory cannot be read.
const FALLBACK_BUDGET: u64 = 2_000_000_000;

/// Peak bytes of the kernels of `widths` widths and of the sums and rows of their `points`
/// grid points (over all widths): each width has its kernel's polynomial tables (their size
/// on grids of spacing w/2; finer grids have more points per window); pass one holds one
/// set of field sums (two with the per-frame kinetic stress), which become the rows width
/// by width, and pass two holds the rows, the velocities and one set of direct sums. The
/// frames held (three pairs, see `passes`) and the start-up come on top (docs/cg.md).
pub fn estimate(widths: usize, points: u64, per_frame: bool) -> u64 {
    let sums = size_of::<FieldSums>() as u64 * if per_frame { 2 } else { 1 };
    let rows = (size_of::<ProfileRow>() + size_of::<Option<DVec3>>()) as u64;
    let direct = size_of::<[f64; 6]>() as u64;
    let kernels = (widths * (TABLE_BYTES_AT_HALF_WIDTH + size_of::<GridKernel>())) as u64;
    kernels.saturating_add(points.saturating_mul(sums.max(rows + direct)))
}

/// Refuses the widths of `grids` when their sums and rows pass the budget, naming the
/// estimate and the budget.
pub(super) fn check(grids: &[Grid], per_frame: bool) -> Result<(), CgError> {
    let points: u64 = grids.iter().map(|g| g.count as u64).sum();
    let widths = grids.len();
    let budget = chute_formats::host::process_memory()
        .map_or(FALLBACK_BUDGET, |m| (m as f64 * BUDGET_FRACTION) as u64);
    let needed = estimate(widths, points, per_frame);
    if needed <= budget {
        return Ok(());
    }
    Err(CgError::parameter(
        "w",
        format!("{widths} widths"),
        format!(
            "their grids have {points} points in all, whose sums and profiles need about {} MB ({} bytes per grid point and {} kB per width), beyond the memory budget of {} MB (half the memory this process may use): give fewer widths, a larger --dy or a narrower --y-min/--y-max",
            mb(needed),
            estimate(0, 1, per_frame),
            estimate(1, 0, per_frame).div_ceil(1000),
            mb(budget)
        ),
    ))
}

/// Bytes in megabytes, for messages.
fn mb(bytes: u64) -> u64 {
    bytes.div_ceil(1_000_000)
}
