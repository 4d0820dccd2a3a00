//! The memory a profile run plans for, bounded whatever the number of widths (docs/cg.md,
//! "Memory"): the sums of every width and grid point are kept once per thread, so the
//! frames are summed on as many threads as the budget holds, and a width set that does not
//! fit on one thread is refused before its kernels or sums are allocated.

use std::mem::size_of;

use glam::DVec3;

use super::results::ProfileRow;
use crate::error::CgError;
use crate::field_set::FieldSums;
use crate::kernel::{Kernel, TABLE_BYTES};
use crate::params::Grid;

/// The share of the memory this process may use (`chute_formats::host::process_memory`)
/// that a profile run plans for.
const BUDGET_FRACTION: f64 = 0.5;
/// The budget where that memory cannot be read.
const FALLBACK_BUDGET: u64 = 2_000_000_000;

/// How a profile run fits its memory budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct MemoryPlan {
    /// Threads that sum the frames.
    pub threads: usize,
    /// Bytes the sums and rows take at their peak on those threads ([`estimate`]).
    pub estimate: u64,
    /// The budget, in bytes.
    pub budget: u64,
}

/// Peak bytes of the kernels of `widths` widths and of the sums and rows of their `points`
/// grid points (over all widths), summed on `threads` threads: each width has its kernel's
/// table; pass one holds `threads + 1` sets of field sums (rayon's bridge folds one set
/// more than it has threads; two per set with the per-frame kinetic stress), pass two the
/// rows, the velocities and `threads + 1` sets of direct sums. Measured peaks are within
/// 10 % of it plus the start-up (docs/cg.md).
pub fn estimate(widths: usize, points: u64, threads: usize, per_frame: bool) -> u64 {
    let sets = threads as u64 + 1;
    let sums = size_of::<FieldSums>() as u64 * if per_frame { 2 } else { 1 };
    let rows = (size_of::<ProfileRow>() + size_of::<Option<DVec3>>()) as u64;
    let direct = size_of::<[f64; 6]>() as u64;
    let kernels = (widths * (TABLE_BYTES + size_of::<Kernel>())) as u64;
    kernels.saturating_add(points.saturating_mul((sets * sums).max(rows + sets * direct)))
}

/// The threads the frames of `grids` are summed on within the budget (at most `available`),
/// or the refusal naming the estimate and the budget when one thread is too many.
pub(super) fn plan(
    grids: &[Grid],
    per_frame: bool,
    available: usize,
) -> Result<MemoryPlan, CgError> {
    let points: u64 = grids.iter().map(|g| g.count as u64).sum();
    let widths = grids.len();
    let budget = chute_formats::host::process_memory()
        .map_or(FALLBACK_BUDGET, |m| (m as f64 * BUDGET_FRACTION) as u64);
    let fits = |t: usize| estimate(widths, points, t, per_frame) <= budget;
    match (1..=available.max(1)).rev().find(|&t| fits(t)) {
        Some(threads) => Ok(MemoryPlan {
            threads,
            estimate: estimate(widths, points, threads, per_frame),
            budget,
        }),
        None => Err(CgError::parameter(
            "w",
            format!("{widths} widths"),
            format!(
                "their grids have {points} points in all, whose sums and profiles need about {} MB even on one thread ({} bytes per grid point and {} kB per width), beyond the memory budget of {} MB (half the memory this process may use): give fewer widths, a larger --dy or a narrower --y-min/--y-max",
                mb(estimate(widths, points, 1, per_frame)),
                estimate(0, 1, 1, per_frame),
                estimate(1, 0, 1, per_frame).div_ceil(1000),
                mb(budget)
            ),
        )),
    }
}

/// Bytes in megabytes, for messages.
pub(super) fn mb(bytes: u64) -> u64 {
    bytes.div_ceil(1_000_000)
}
