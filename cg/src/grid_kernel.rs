//! A kernel of one width on its grid, summed through the moments of its sources in cells.
//!
//! The window of grid point k is the kernel's open support `(y_k − c w, y_k + c w)`. Over
//! all k its edges lie on the lattice `o + nΔ` and `o + nΔ + 2 c w` (`o = y_min − c w`, Δ
//! the spacing). Cut at those edges (and, on grids coarser than w/2, in between, so that no
//! cell is longer than w/2), the line falls into cells each of which lies whole inside or
//! whole outside every window. A source of weight a at height p adds to its cell the
//! moments `a x^d`, `x = (p − centre)/w`, `d < TERMS`. A grid point's sum over the sources
//! of one cell of its window is then the Taylor series `Σ_d M_d T_d` of the kernel function
//! f about the cell's centre, `T_d = f^(d)(y_k − centre) (−w)^d / d!`, and T is the same
//! for every cell at the same place in a window: one small table per function.
//!
//! With |x| ≤ 1/4 the d-th term is below `4^−d / √d!` of f's scale (Cramér's bound on the
//! Hermite functions), 3e-12 at d = 12, the first term left out: far below the f32
//! rounding of the positions and forces (6e-8), and measured at 2e-14 of the sum of a
//! window's sources (the unit tests below; 16 terms took a third longer to 1e-15). The
//! truncation (φ jumps to 0 at ±c w, Φ is 0 below and 1/A above) is exact by construction:
//! a cell below a window adds its weights times 1/A to Φ, one above adds nothing. A source
//! then costs `TERMS` multiply-adds per weight, whatever the window's size, and the grid
//! `TERMS` per weight and cell of a window, once per frame: the cost no longer grows with
//! the points a source reaches.

use std::ops::Range;

use crate::kernel::Kernel;
use crate::params::Grid;
use crate::scratch::{Pool, Scratch};

/// Terms of the Taylor series of a cell: degrees 0 … 11.
pub const TERMS: usize = 12;

/// A cell's moments of one weight, or a table row, one value per degree.
pub type Terms = [f64; TERMS];

/// Longest cell, in units of w: its sources then lie within w/4 of its centre.
const LONGEST_CELL_IN_WIDTHS: f64 = 0.5;
/// Window edges closer than this (in units of Δ) are one edge: they differ by rounding.
const EDGE_TOLERANCE: f64 = 1e-9;

/// Bytes of a kernel's tables on a grid of spacing w/2 and cutoff c ≤ 3 (at most 14 cells
/// per window), for the memory estimate.
pub const TABLE_BYTES_AT_HALF_WIDTH: usize =
    FUNCTIONS.len() * 14 * TERMS * std::mem::size_of::<f64>();

/// Bytes of the moments of one cell of a frame's contacts (σ^c's nine weights and the
/// fixed bodies' three), for the memory estimate.
pub const CELL_BYTES: usize = (9 + 3) * TERMS * std::mem::size_of::<f64>();

/// Cells per grid point at most on grids of spacing w/2 or finer: one, or two where the
/// windows' upper edges fall between the grid's lines (see [`GridKernel::new`]).
pub const CELLS_PER_POINT: usize = 2;

/// The kernel functions summed through cells, each with its table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Function {
    /// φ(u), the truncated Gaussian (the fixed bodies' force density).
    Value = 0,
    /// Φ(u) inside the window (below it 1/A, added from the cells' weights): σ^c.
    Antiderivative = 1,
}

/// The functions in table order.
const FUNCTIONS: [Function; 2] = [Function::Value, Function::Antiderivative];

/// Where a source falls: below every window, in a cell (with its offset x from the cell's
/// centre in units of w), or above every window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Place {
    /// Below the lowest window: it adds to Φ everywhere, to φ nowhere.
    Below,
    /// In cell `.0`, at `.1 = (p − centre)/w`.
    In(usize, f64),
    /// Above the highest window: it adds nothing.
    Above,
}

/// The kernel of one width on its grid, with its cells and tables.
#[derive(Debug, Clone)]
pub struct GridKernel {
    /// The kernel.
    pub kernel: Kernel,
    /// Its grid.
    pub grid: Grid,
    /// `y_min − c w`, the lower edge of point 0's window, where cell 0 starts.
    origin: f64,
    /// The cells' starts within one period Δ, from 0, ascending.
    starts: Vec<f64>,
    /// The cells' centres within one period.
    centres: Vec<f64>,
    /// Periods of cells held: every window's, and one more.
    periods: usize,
    /// Cells per window.
    window_cells: usize,
    /// 1/Δ and 1/w (a source's place is found with multiplications).
    inverse_spacing: f64,
    inverse_width: f64,
    /// `[function][window cell]`: the Taylor coefficients of the function about the centre
    /// of each cell of a window, for the window's point.
    tables: Vec<Terms>,
}

/// The moments of the sources of one frame in the cells they fall in (a range of cells
/// around them), for `C` weights.
pub struct Moments<const C: usize>
where
    Cell<C>: Pooled,
{
    /// The first cell held.
    first: usize,
    /// Per cell held, per weight, the moments.
    cells: Scratch<Cell<C>>,
    /// The weights of the sources below every window.
    below: [f64; C],
}

/// The moments of one cell, aligned to a cache line: a source's update is then whole
/// vectors that never straddle two lines.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
pub struct Cell<const C: usize>([Terms; C]);

/// The cells of moments of `C` weights, with the pool their buffers are kept in between
/// frames (see [`crate::scratch`]).
pub trait Pooled: Sized + Clone + 'static {
    /// The pool of their buffers.
    fn pool() -> &'static Pool<Self>;
}

/// Implements [`Pooled`] for the cells of each number of weights that is summed.
macro_rules! pooled_cells {
    ($($c:literal),*) => {$(
        impl Pooled for Cell<$c> {
            fn pool() -> &'static Pool<Self> {
                crate::scratch::pool!(POOL: Cell<$c>);
                &POOL
            }
        }
    )*};
}

pooled_cells!(3, 9);
#[cfg(test)]
pooled_cells!(1);

impl GridKernel {
    /// The cells and tables of `kernel` on `grid`.
    pub fn new(kernel: Kernel, grid: Grid) -> GridKernel {
        let spacing = grid.spacing;
        let span = 2.0 * kernel.support;
        let starts = cell_starts(spacing, span, LONGEST_CELL_IN_WIDTHS * kernel.width);
        let centres = (0..starts.len())
            .map(|t| 0.5 * (starts[t] + starts.get(t + 1).copied().unwrap_or(spacing)))
            .collect();
        let per_window = (span / spacing).ceil() as usize + 1;
        let kernel_width = kernel.width;
        let mut grid_kernel = GridKernel {
            origin: grid.y_min - kernel.support,
            periods: grid.count + per_window,
            kernel,
            grid,
            starts,
            centres,
            window_cells: 0,
            inverse_spacing: 1.0 / spacing,
            inverse_width: 1.0 / kernel_width,
            tables: Vec::new(),
        };
        grid_kernel.window_cells = grid_kernel.cells_below(span);
        grid_kernel.tables = FUNCTIONS
            .iter()
            .flat_map(|&f| {
                let g = &grid_kernel;
                (0..g.window_cells).map(move |e| g.taylor(f, g.kernel.support - g.centre(e)))
            })
            .collect();
        grid_kernel
    }

    /// Cells of one period.
    #[inline(always)]
    fn cells_per_period(&self) -> usize {
        self.starts.len()
    }

    /// Height of cell `cell`'s centre above the origin.
    fn centre(&self, cell: usize) -> f64 {
        let m = self.cells_per_period();
        (cell / m) as f64 * self.grid.spacing + self.centres[cell % m]
    }

    /// Height of cell `cell`'s upper edge above the origin.
    fn upper_edge(&self, cell: usize) -> f64 {
        let m = self.cells_per_period();
        let next = cell % m + 1;
        (cell / m) as f64 * self.grid.spacing
            + self.starts.get(next).copied().unwrap_or(self.grid.spacing)
    }

    /// The cells that end below `height` above the origin, give or take an edge's rounding.
    fn cells_below(&self, height: f64) -> usize {
        let tolerance = EDGE_TOLERANCE * self.grid.spacing;
        (0..)
            .find(|&e| self.upper_edge(e) > height - tolerance)
            .expect("cells go on")
            + 1
    }

    /// The Taylor coefficients `f^(d)(u) (−w)^d / d!` of `function` at offset u from a
    /// cell's centre, from the Hermite polynomials He_d(u/w): φ^(d)(u) = (−1)^d He_d(z) φ(u) / w^d.
    fn taylor(&self, function: Function, u: f64) -> Terms {
        let k = &self.kernel;
        let w = k.width;
        let z = u / w;
        let phi = k.smooth_value(u);
        // h[n] = He_n(z) / n!, by He_{n+1} = z He_n − n He_{n−1}.
        let mut h = [0.0; TERMS];
        h[0] = 1.0;
        h[1] = z;
        for n in 1..TERMS - 1 {
            h[n + 1] = (z * h[n] - h[n - 1]) / (n + 1) as f64;
        }
        std::array::from_fn(|d| match function {
            Function::Value => phi * h[d],
            // Φ^(d) = φ^(d−1), so the term is −w φ He_{d−1}(z) / d!.
            Function::Antiderivative if d == 0 => k.smooth_antiderivative(u),
            Function::Antiderivative => -w * phi * h[d - 1] / d as f64,
        })
    }

    /// The table of `function`: one row per cell of a window, in order.
    #[inline(always)]
    pub fn table(&self, function: Function) -> &[Terms] {
        &self.tables[function as usize * self.window_cells..][..self.window_cells]
    }

    /// Where a source at height `p` falls.
    #[inline(always)]
    pub fn place(&self, p: f64) -> Place {
        let spacing = self.grid.spacing;
        let t = (p - self.origin) * self.inverse_spacing;
        // Below the origin, or not a number (a position checked finite never is).
        if t.is_nan() || t < 0.0 {
            return Place::Below;
        }
        let period = t.floor();
        if period >= self.periods as f64 {
            return Place::Above;
        }
        let rest = p - (self.origin + period * spacing);
        let mut kind = 0;
        while kind + 1 < self.starts.len() && rest >= self.starts[kind + 1] {
            kind += 1;
        }
        let cell = period as usize * self.starts.len() + kind;
        Place::In(cell, (rest - self.centres[kind]) * self.inverse_width)
    }

    /// Empty moments for sources between heights `low` and `high`.
    pub fn moments<const C: usize>(&self, (low, high): (f64, f64)) -> Moments<C>
    where
        Cell<C>: Pooled,
    {
        let cell = |p| match self.place(p) {
            Place::Below => 0,
            Place::In(c, _) => c,
            Place::Above => self.periods * self.cells_per_period(),
        };
        let (first, end) = if low <= high {
            (
                cell(low),
                (cell(high) + 1).min(self.periods * self.cells_per_period()),
            )
        } else {
            (0, 0)
        };
        Moments {
            first,
            cells: Scratch::filled(
                Cell::<C>::pool(),
                end.saturating_sub(first),
                Cell([[0.0; TERMS]; C]),
            ),
            below: [0.0; C],
        }
    }

    /// Adds a source of `weights` at height `p` (within the heights `moments` was made for).
    #[inline(always)]
    pub fn add<const C: usize>(&self, moments: &mut Moments<C>, p: f64, weights: &[f64; C])
    where
        Cell<C>: Pooled,
    {
        match self.place(p) {
            Place::Below => {
                for (sum, a) in moments.below.iter_mut().zip(weights) {
                    *sum += a;
                }
            }
            Place::In(cell, x) => {
                let powers = powers(x);
                let slot = &mut moments.cells[cell - moments.first].0;
                for (row, &a) in slot.iter_mut().zip(weights) {
                    for (m, p) in row.iter_mut().zip(&powers) {
                        *m += a * p;
                    }
                }
            }
            Place::Above => {}
        }
    }

    /// The points whose windows meet the cells `moments` holds.
    pub fn points_reached<const C: usize>(&self, moments: &Moments<C>) -> Range<usize>
    where
        Cell<C>: Pooled,
    {
        let m = self.cells_per_period();
        let end = moments.first + moments.cells.len();
        if moments.cells.is_empty() {
            return 0..0;
        }
        let lo = (moments.first + 1)
            .saturating_sub(self.window_cells)
            .div_ceil(m);
        let hi = (end - 1) / m + 1;
        lo.min(self.grid.count)..hi.min(self.grid.count)
    }

    /// Calls `visit(cell moments, place in the window)` for the cells of point k's window
    /// that `moments` holds, in order.
    #[inline(always)]
    pub fn window<'a, const C: usize>(
        &self,
        moments: &'a Moments<C>,
        k: usize,
        mut visit: impl FnMut(&'a [Terms; C], usize),
    ) where
        Cell<C>: Pooled,
    {
        let first = k * self.cells_per_period();
        let lo = first.max(moments.first);
        let hi = (first + self.window_cells).min(moments.first + moments.cells.len());
        for cell in lo..hi {
            visit(&moments.cells[cell - moments.first].0, cell - first);
        }
    }

    /// The weights of the sources below point k's window (of those `moments` holds and
    /// those below every window), for Φ's constant 1/A there: `running` carries the sum
    /// from the point before (start it at `(0, moments.below)` for the first point asked).
    #[inline(always)]
    pub fn weights_below<const C: usize>(
        &self,
        moments: &Moments<C>,
        k: usize,
        running: &mut (usize, [f64; C]),
    ) -> [f64; C]
    where
        Cell<C>: Pooled,
    {
        let first = k * self.cells_per_period();
        let end = first.clamp(moments.first, moments.first + moments.cells.len());
        let (done, sums) = running;
        for cell in (*done).max(moments.first)..end {
            for (sum, row) in sums.iter_mut().zip(&moments.cells[cell - moments.first].0) {
                *sum += row[0];
            }
        }
        *done = (*done).max(end);
        *sums
    }
}

impl<const C: usize> Moments<C>
where
    Cell<C>: Pooled,
{
    /// The weights of the sources below every window (where
    /// [`GridKernel::weights_below`]'s running sum starts: `(0, moments.below())`).
    pub fn below(&self) -> [f64; C] {
        self.below
    }
}

/// The starts of the cells in one period of length `spacing`: 0 (the windows' lower
/// edges), `span mod spacing` (their upper edges), and cuts between them wherever a cell
/// would be longer than `longest`.
fn cell_starts(spacing: f64, span: f64, longest: f64) -> Vec<f64> {
    let tolerance = EDGE_TOLERANCE * spacing;
    let upper = span.rem_euclid(spacing);
    let mut edges = vec![0.0];
    if upper > tolerance && upper < spacing - tolerance {
        edges.push(upper);
    }
    edges.push(spacing);
    let mut starts = Vec::new();
    for pair in edges.windows(2) {
        let cuts = ((pair[1] - pair[0]) / longest).ceil().max(1.0) as usize;
        let step = (pair[1] - pair[0]) / cuts as f64;
        starts.extend((0..cuts).map(|n| pair[0] + n as f64 * step));
    }
    starts
}

/// `x^d` for d < TERMS, in few dependent steps (x², x⁴ and x⁸ first).
#[inline(always)]
fn powers(x: f64) -> Terms {
    let x2 = x * x;
    let x4 = x2 * x2;
    let low = [1.0, x, x2, x2 * x];
    let mut p = [0.0; TERMS];
    let mut scale = 1.0;
    for quarter in p.chunks_exact_mut(4) {
        for (q, v) in quarter.iter_mut().zip(&low) {
            *q = v * scale;
        }
        scale *= x4;
    }
    p
}

/// `Σ_d a_d b_d` added lane by lane into `sums` (summed up by [`lanes_sum`]). All three
/// are read whole into locals and `sums` written whole: after inlining the compiler cannot
/// prove them apart, and element by element it makes scalar loads and stores (a third of
/// σ^c's time on fine grids).
#[inline(always)]
pub fn multiply_add(sums: &mut Terms, a: &Terms, b: &Terms) {
    let (before, a, b) = (*sums, *a, *b);
    *sums = std::array::from_fn(|d| before[d] + a[d] * b[d]);
}

/// The sum of the lanes of `sums`, in a fixed order.
#[inline(always)]
pub fn lanes_sum(sums: &Terms) -> f64 {
    let mut quarter = [0.0; 4];
    for chunk in sums.chunks_exact(4) {
        for (q, v) in quarter.iter_mut().zip(chunk) {
            *q += v;
        }
    }
    (quarter[0] + quarter[1]) + (quarter[2] + quarter[3])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Σ_s a_s f(y_k − p_s) through the cells, for one weight per source.
    fn through_cells(gk: &GridKernel, sources: &[(f64, f64)], function: Function) -> Vec<f64> {
        let (lo, hi) = sources
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), s| {
                (l.min(s.0), h.max(s.0))
            });
        let mut moments = gk.moments::<1>((lo, hi));
        for &(p, a) in sources {
            gk.add(&mut moments, p, &[a]);
        }
        let table = gk.table(function);
        let mut running = (0, moments.below());
        (0..gk.grid.count)
            .map(|k| {
                let mut sums = [0.0; TERMS];
                gk.window(&moments, k, |cell, e| {
                    multiply_add(&mut sums, &cell[0], &table[e])
                });
                let inside = lanes_sum(&sums);
                if function != Function::Antiderivative {
                    return inside;
                }
                let below = gk.weights_below(&moments, k, &mut running);
                inside + below[0] * gk.kernel.integral()
            })
            .collect()
    }

    /// The same, source by source with the kernel's own functions.
    fn directly(gk: &GridKernel, sources: &[(f64, f64)], function: Function) -> Vec<f64> {
        let k = &gk.kernel;
        let f = |u: f64| match function {
            Function::Value => k.value(u),
            Function::Antiderivative => k.antiderivative(u),
        };
        (0..gk.grid.count)
            .map(|n| sources.iter().map(|&(p, a)| a * f(gk.grid.y(n) - p)).sum())
            .collect()
    }

    #[test]
    fn cell_sums_match_the_kernel_functions_on_default_fine_and_coarse_grids() {
        let w = 0.01;
        // Spacings w/2 (the default), w/7 (a fine common grid), 1.3 w (under-resolved),
        // and a cutoff that puts the window edges off the grid lines.
        for (h, c) in [
            (0.5 * w, 3.0),
            (w / 7.0, 3.0),
            (1.3 * w, 3.0),
            (0.5 * w, 2.7),
        ] {
            let grid = Grid {
                y_min: -0.05,
                spacing: h,
                count: 120,
            };
            let gk = GridKernel::new(Kernel::new(w, c, 4.0), grid);
            // Sources below, across and above the grid, weights of both signs, at steps
            // that put none on a window's edge (where φ jumps: there either side is right).
            let sources: Vec<(f64, f64)> = (0..701)
                .map(|j| {
                    (
                        -0.12 + j as f64 * 1.370_123_7e-3,
                        if j % 3 == 0 { -1.0 } else { 0.7 },
                    )
                })
                .collect();
            for f in FUNCTIONS {
                // Each function's scale: φ(0), and 1/A for Φ.
                let peak = gk.kernel.value(0.0);
                let scale = match f {
                    Function::Antiderivative => gk.kernel.integral(),
                    Function::Value => peak,
                } * sources.len() as f64;
                let (a, b) = (through_cells(&gk, &sources, f), directly(&gk, &sources, f));
                let worst = a
                    .iter()
                    .zip(&b)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst < 1e-13 * scale,
                    "h {h} c {c} {f:?}: {worst:e} of {scale:e}"
                );
            }
        }
    }

    #[test]
    fn cells_are_whole_inside_or_outside_every_window_and_at_most_half_a_width_long() {
        for (h, c) in [(0.005, 3.0), (0.013, 3.0), (0.005, 2.7), (0.0013, 3.0)] {
            let grid = Grid {
                y_min: 0.0,
                spacing: h,
                count: 50,
            };
            let gk = GridKernel::new(Kernel::new(0.01, c, 1.0), grid);
            let m = gk.cells_per_period();
            for cell in 0..gk.periods * m {
                let lower = if cell == 0 {
                    0.0
                } else {
                    gk.upper_edge(cell - 1)
                };
                assert!(
                    gk.upper_edge(cell) - lower <= 0.005 + 1e-15,
                    "h {h}: cell {cell}"
                );
            }
            for k in 0..grid.count {
                // The cells of the window span exactly (y_k − c w, y_k + c w).
                let first = k * m;
                let start = if first == 0 {
                    0.0
                } else {
                    gk.upper_edge(first - 1)
                };
                let end = gk.upper_edge(first + gk.window_cells - 1);
                let y = grid.y(k) - gk.origin;
                let support = gk.kernel.support;
                assert!((start - (y - support)).abs() < 1e-12, "h {h} c {c} k {k}");
                assert!((end - (y + support)).abs() < 1e-12, "h {h} c {c} k {k}");
            }
        }
    }
}
