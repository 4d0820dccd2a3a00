//! A kernel of one width evaluated on its grid: the values φ(y_k − p) and antiderivatives
//! Φ(y_k − p) at every grid point k of the support around a source at height p, all at
//! once, as polynomials in the offset of the window's first point.
//!
//! The points of a window are `u_n = u_0 + n h` from the source, with `u_0` (the offset of
//! the first point inside the support) in `[−c w, −c w + h)`. So each of φ(u_0 + n h) and
//! Φ(u_0 + n h) is a smooth function of `u_0` alone on that interval, one per n, which a
//! polynomial of modest degree represents to rounding; evaluating all n is then a Horner
//! scheme over a vector (one multiply-add per point and degree, which the compiler
//! vectorises) instead of an exponential or an erf per point. The truncation (φ jumps to 0
//! at ±c w, Φ is 0 below and 1/A above) is applied afterwards from each point's exact
//! offset `y_k − p`, exactly as [`Kernel::value`] and [`Kernel::antiderivative`] decide it.

use crate::kernel::Kernel;
use crate::params::Grid;

/// Largest polynomial degree tried; pieces of at most w/2 need about 11 (see `fit`).
const MAX_DEGREE: usize = 20;
/// Longest stretch of `u_0` one polynomial covers, in units of w: over w/2 a degree-11
/// Chebyshev interpolant of erf is exact to 1e-15 (grids coarser than w/2 get more pieces).
const PIECE_SPAN_IN_WIDTHS: f64 = 0.5;
/// Slack of the fitted interval beyond `[−c w, −c w + h]`, in units of h: the window's
/// first offset is computed with rounding.
const SLACK: f64 = 1e-3;
/// Tolerated deviation of the polynomials from exp and erf, relative to φ(0) and 1/A: a
/// quarter of what the cubic-Hermite table of Φ they replace allowed (4e-13), at a degree
/// of about 10 on the default grids.
const TOLERANCE: f64 = 1e-13;

/// Bytes of the polynomial tables of a kernel on a grid of spacing w/2 and cutoff c ≤ 3, at
/// the largest degree: 16 window points, two functions (a bound for the memory estimate).
pub const TABLE_BYTES_AT_HALF_WIDTH: usize = 16 * (MAX_DEGREE + 1) * 2 * std::mem::size_of::<f64>();

/// Which function of the kernel a window is filled with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Function {
    /// φ, the Gaussian.
    Value = 0,
    /// Φ, its antiderivative.
    Antiderivative = 1,
}

/// The kernel of one width on its grid, with the polynomials of every window point.
#[derive(Debug, Clone)]
pub struct GridKernel {
    /// The kernel.
    pub kernel: Kernel,
    /// Its grid.
    pub grid: Grid,
    /// Points per window (every grid point within ±c w of a source, and one more).
    points: usize,
    /// `points` rounded up to a multiple of 4, the row length of the coefficient tables.
    stride: usize,
    /// Polynomial degree.
    degree: usize,
    /// Start of the fitted interval of `u_0` and the length of each piece.
    start: f64,
    piece_length: f64,
    /// Coefficients in `x ∈ [−1, 1]` over each piece, laid out
    /// `[piece][function][point / 4][degree][point % 4]` (see `horner`).
    coefficients: Vec<f64>,
}

/// The points of one window: the grid index of its first point (may lie off the grid) and
/// a buffer of values, one per point.
#[derive(Debug, Clone)]
pub struct Window {
    /// Grid index of point 0 (negative or past the grid for sources near its ends).
    pub first: i64,
    /// Point n's value (φ or Φ after truncation), for `n < points`.
    pub values: Vec<f64>,
    /// Point n's offset `y_k − p` from the source.
    pub offsets: Vec<f64>,
}

impl Window {
    /// The point range `n` of the window that lies on a grid of `count` points.
    #[inline(always)]
    pub fn on_grid(&self, points: usize, count: usize) -> std::ops::Range<usize> {
        let lo = (-self.first).clamp(0, points as i64) as usize;
        let hi = (count as i64 - self.first).clamp(lo as i64, points as i64) as usize;
        lo..hi
    }

    /// The grid index of window point `n` (on the grid: see [`Window::on_grid`]).
    #[inline(always)]
    pub fn index(&self, n: usize) -> usize {
        (self.first + n as i64) as usize
    }
}

impl GridKernel {
    /// The polynomials of `kernel` on `grid`.
    pub fn new(kernel: Kernel, grid: Grid) -> GridKernel {
        let h = grid.spacing;
        let points = (2.0 * kernel.support / h).floor() as usize + 2;
        let stride = points.div_ceil(4) * 4;
        let span = h * (1.0 + 2.0 * SLACK);
        let pieces = (span / (PIECE_SPAN_IN_WIDTHS * kernel.width))
            .ceil()
            .max(1.0) as usize;
        let mut grid_kernel = GridKernel {
            start: -kernel.support - SLACK * h,
            kernel,
            grid,
            points,
            stride,
            degree: 0,
            piece_length: span / pieces as f64,
            coefficients: Vec::new(),
        };
        grid_kernel.fit(pieces);
        grid_kernel
    }

    /// Points per window.
    #[inline(always)]
    pub fn points(&self) -> usize {
        self.points
    }

    /// An empty window of this kernel's size.
    pub fn window(&self) -> Window {
        Window {
            first: 0,
            values: vec![0.0; self.stride],
            offsets: vec![0.0; self.stride],
        }
    }

    /// Fills `window` with φ(y_k − p) of a source at `centre`: zero outside the open
    /// support, as [`Kernel::value`].
    #[inline(always)]
    pub fn values(&self, centre: f64, window: &mut Window) {
        self.evaluate(centre, Function::Value, window);
        let support = self.kernel.support;
        for (v, u) in window.values.iter_mut().zip(&window.offsets) {
            *v = if u.abs() < support { *v } else { 0.0 };
        }
    }

    /// Fills `window` with Φ(y_k − p) of a source at `centre`: 0 below the support and 1/A
    /// above it, as [`Kernel::antiderivative`].
    #[inline(always)]
    pub fn antiderivatives(&self, centre: f64, window: &mut Window) {
        self.evaluate(centre, Function::Antiderivative, window);
        let (support, total) = (self.kernel.support, self.kernel.integral());
        for (v, &u) in window.values.iter_mut().zip(&window.offsets) {
            *v = if u <= -support {
                0.0
            } else if u >= support {
                total
            } else {
                *v
            };
        }
    }

    /// The grid index (on the grid or not) of the first point of the window around
    /// `centre`: the lowest at or above `centre − c w`.
    #[inline(always)]
    pub fn first_index(&self, centre: f64) -> i64 {
        ((centre - self.kernel.support - self.grid.y_min) / self.grid.spacing).ceil() as i64
    }

    /// The smooth `function` at the window's points and their exact offsets.
    #[inline(always)]
    fn evaluate(&self, centre: f64, function: Function, window: &mut Window) {
        let grid = &self.grid;
        let first = self.first_index(centre) as f64;
        let first_offset = grid.y_min + first * grid.spacing - centre;
        window.first = first as i64;
        for (n, u) in window.offsets.iter_mut().enumerate() {
            *u = grid.y_min + (first + n as f64) * grid.spacing - centre;
        }
        let pieces = self.coefficients.len() / (2 * (self.degree + 1) * self.stride);
        let t = (first_offset - self.start) / self.piece_length;
        let piece = (t.floor().max(0.0) as usize).min(pieces - 1);
        let x = 2.0 * (t - piece as f64) - 1.0;
        let block = (self.degree + 1) * self.stride;
        let table = &self.coefficients[(2 * piece + function as usize) * block..][..block];
        horner(table, self.degree, x, &mut window.values);
    }

    /// Fits the polynomials of every piece, point and function at the lowest degree that
    /// meets [`TOLERANCE`] everywhere (checked at points between the interpolation nodes).
    fn fit(&mut self, pieces: usize) {
        for degree in 4..=MAX_DEGREE {
            self.degree = degree;
            self.coefficients = vec![0.0; pieces * 2 * (degree + 1) * self.stride];
            let mut worst: f64 = 0.0;
            for piece in 0..pieces {
                for function in [Function::Value, Function::Antiderivative] {
                    worst = worst.max(self.fit_piece(piece, function));
                }
            }
            if worst <= TOLERANCE {
                return;
            }
        }
    }

    /// Fits one piece of one function at `self.degree`; returns the largest deviation
    /// found, relative to the function's scale.
    fn fit_piece(&mut self, piece: usize, function: Function) -> f64 {
        let (degree, stride, h) = (self.degree, self.stride, self.grid.spacing);
        let low = self.start + piece as f64 * self.piece_length;
        let kernel = &self.kernel;
        let (f, scale): (Box<dyn Fn(f64) -> f64>, f64) = match function {
            Function::Value => (
                Box::new(|u| kernel.smooth_value(u)),
                kernel.smooth_value(0.0),
            ),
            Function::Antiderivative => (
                Box::new(|u| kernel.smooth_antiderivative(u)),
                kernel.integral(),
            ),
        };
        let offset = |x: f64, n: usize| low + 0.5 * (x + 1.0) * self.piece_length + n as f64 * h;
        let mut block = vec![0.0; (degree + 1) * stride];
        for n in 0..self.points {
            let monomial = chebyshev_interpolant(degree, |x| f(offset(x, n)));
            for (d, c) in monomial.iter().enumerate() {
                block[(n / 4 * (degree + 1) + d) * 4 + n % 4] = *c;
            }
        }
        let mut worst: f64 = 0.0;
        let mut values = vec![0.0; stride];
        for j in 0..=4 * degree {
            let x = -1.0 + 2.0 * j as f64 / (4 * degree) as f64;
            horner(&block, degree, x, &mut values);
            for (n, v) in values.iter().take(self.points).enumerate() {
                worst = worst.max((v - f(offset(x, n))).abs() / scale);
            }
        }
        let at = (2 * piece + function as usize) * block.len();
        self.coefficients[at..at + block.len()].copy_from_slice(&block);
        worst
    }
}

/// `Σ_d c_d[n] x^d` for every point n, by Horner's scheme, four points at a time from a
/// `table` laid out `[point / 4][degree][point % 4]`: each group's coefficients are
/// contiguous and its sum stays in one vector register.
#[inline(always)]
fn horner(table: &[f64], degree: usize, x: f64, out: &mut [f64]) {
    for (group, out) in table
        .chunks_exact(4 * (degree + 1))
        .zip(out.chunks_exact_mut(4))
    {
        let mut columns = group
            .chunks_exact(4)
            .rev()
            .map(|c| -> [f64; 4] { [c[0], c[1], c[2], c[3]] });
        let mut sum = columns.next().unwrap_or([0.0; 4]);
        for c in columns {
            sum = std::array::from_fn(|i| sum[i] * x + c[i]);
        }
        out.copy_from_slice(&sum);
    }
}

/// Monomial coefficients (in x) of the degree-`degree` interpolant of `f` at the Chebyshev
/// nodes of [−1, 1]: near-minimax, and for the smooth kernel its coefficients fall off
/// geometrically, so the monomial form loses nothing to cancellation.
fn chebyshev_interpolant(degree: usize, f: impl Fn(f64) -> f64) -> Vec<f64> {
    use std::f64::consts::PI;
    let nodes = degree + 1;
    let samples: Vec<f64> = (0..nodes)
        .map(|j| f((PI * (j as f64 + 0.5) / nodes as f64).cos()))
        .collect();
    let mut monomial = vec![0.0; nodes];
    // T_{k−1} and T_k as monomial coefficients.
    let mut previous = vec![0.0; nodes];
    let mut current = vec![0.0; nodes];
    current[0] = 1.0;
    for k in 0..nodes {
        let sum: f64 = (0..nodes)
            .map(|j| samples[j] * (PI * k as f64 * (j as f64 + 0.5) / nodes as f64).cos())
            .sum();
        let a = if k == 0 { 1.0 } else { 2.0 } * sum / nodes as f64;
        for (m, t) in monomial.iter_mut().zip(&current) {
            *m += a * t;
        }
        // T_1 = x; T_{k+1} = 2x T_k − T_{k−1}.
        let factor = if k == 0 { 1.0 } else { 2.0 };
        let next: Vec<f64> = (0..nodes)
            .map(|d| {
                let raised = if d > 0 { factor * current[d - 1] } else { 0.0 };
                raised - if k == 0 { 0.0 } else { previous[d] }
            })
            .collect();
        previous = std::mem::replace(&mut current, next);
    }
    monomial
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The window of a source at `centre` against exp and erf at each point's offset.
    fn worst_deviation(grid_kernel: &GridKernel, centre: f64) -> (f64, f64) {
        let k = &grid_kernel.kernel;
        let mut window = grid_kernel.window();
        let (mut value, mut antiderivative): (f64, f64) = (0.0, 0.0);
        grid_kernel.values(centre, &mut window);
        for n in 0..grid_kernel.points() {
            let u = window.offsets[n];
            assert_eq!(u, grid_kernel.grid.y(window.index(n)) - centre);
            value = value.max((window.values[n] - k.value(u)).abs() / k.value(0.0));
        }
        grid_kernel.antiderivatives(centre, &mut window);
        for n in 0..grid_kernel.points() {
            let u = window.offsets[n];
            antiderivative =
                antiderivative.max((window.values[n] - k.antiderivative(u)).abs() / k.integral());
        }
        (value, antiderivative)
    }

    #[test]
    fn windows_match_exp_and_erf_on_default_coarse_and_fine_grids() {
        let area = 4.0;
        let w = 0.01;
        // Spacings w/2 (the default), w/7 (a fine common grid), 1.3 w (under-resolved:
        // three pieces) and a cutoff that puts the support off the grid lines.
        for (h, c) in [
            (0.5 * w, 3.0),
            (w / 7.0, 3.0),
            (1.3 * w, 3.0),
            (0.5 * w, 2.7),
        ] {
            let grid = Grid {
                y_min: -0.05,
                spacing: h,
                count: 400,
            };
            let gk = GridKernel::new(Kernel::new(w, c, area), grid);
            let mut worst: (f64, f64) = (0.0, 0.0);
            for j in 0..997 {
                let centre = 0.1 + j as f64 * 1.37e-4;
                let (v, a) = worst_deviation(&gk, centre);
                worst = (worst.0.max(v), worst.1.max(a));
            }
            // The fitting tolerance, plus rounding of the offsets (ε y / w ≈ 1e-14).
            assert!(worst.0 < 2e-13 && worst.1 < 2e-13, "h {h} c {c}: {worst:?}");
        }
    }

    #[test]
    fn window_covers_every_point_of_the_support_and_grid_ends() {
        let grid = Grid {
            y_min: 0.0,
            spacing: 0.005,
            count: 100,
        };
        let gk = GridKernel::new(Kernel::new(0.01, 3.0, 1.0), grid);
        let mut window = gk.window();
        for centre in [0.0, 0.0123, 0.25, 0.495, 0.52] {
            gk.values(centre, &mut window);
            let inside: Vec<usize> = window
                .on_grid(gk.points(), grid.count)
                .filter(|&n| window.values[n] != 0.0)
                .map(|n| window.index(n))
                .collect();
            let expected: Vec<usize> = (0..grid.count)
                .filter(|&k| (grid.y(k) - centre).abs() < 0.03)
                .collect();
            assert_eq!(inside, expected, "centre {centre}");
        }
    }
}
