//! The coarse-graining function of model.md §5: a Gaussian of standard deviation `w`, truncated
//! at `c·w` and normalised over the box area `A = L_x L_z`, so that it integrates to `1/A`
//! along y (x–z-averaged profiles).

use std::f64::consts::{PI, SQRT_2};

use crate::params::Grid;

/// Grid points between exact evaluations of the Gaussian in [`Kernel::on_grid`].
pub const RESEED_INTERVAL: usize = 64;

/// Truncated Gaussian CG kernel of one width, with its derivative, antiderivative and the
/// constants that follow from the truncation.
#[derive(Debug, Clone, PartialEq)]
pub struct Kernel {
    /// Standard deviation w.
    pub width: f64,
    /// Cutoff factor c: the kernel vanishes for |y| ≥ c·w.
    pub cutoff_factor: f64,
    /// Support half-width c·w.
    pub support: f64,
    /// Prefactor `1 / (A √(2π) w erf(c/√2))`.
    norm: f64,
    /// `1 / (2 w²)`, the exponent's coefficient.
    inv_two_var: f64,
    /// `erf(c/√2)`, the mass inside the truncation.
    erf_c: f64,
    /// `1 / (2 A erf(c/√2))`, the antiderivative's prefactor.
    cdf_norm: f64,
    /// `1 / (1 − 2 c w φ(c w) A)`: the smooth part of φ' underestimates the gradient of a
    /// linear field by the missing jumps at ±c·w; multiplying by this restores it (model.md §5).
    gradient_correction: f64,
}

impl Kernel {
    /// Kernel of standard deviation `width`, truncated at `cutoff_factor · width`, for a box
    /// of x–z area `area`.
    pub fn new(width: f64, cutoff_factor: f64, area: f64) -> Kernel {
        let erf_c = libm::erf(cutoff_factor / SQRT_2);
        let norm = 1.0 / (area * (2.0 * PI).sqrt() * width * erf_c);
        let edge_value_times_area = norm * area * (-0.5 * cutoff_factor * cutoff_factor).exp();
        let missing_jump = 2.0 * cutoff_factor * width * edge_value_times_area;
        let support = cutoff_factor * width;
        let cdf_norm = 1.0 / (2.0 * area * erf_c);
        Kernel {
            width,
            cutoff_factor,
            support,
            norm,
            inv_two_var: 0.5 / (width * width),
            erf_c,
            cdf_norm,
            gradient_correction: 1.0 / (1.0 - missing_jump),
        }
    }

    /// φ(u): zero outside the open support (−c w, c w).
    #[inline]
    pub fn value(&self, u: f64) -> f64 {
        if u.abs() < self.support {
            self.smooth_value(u)
        } else {
            0.0
        }
    }

    /// The untruncated Gaussian `φ(u)` for any u (the kernel inside its support).
    #[inline]
    pub fn smooth_value(&self, u: f64) -> f64 {
        self.norm * (-u * u * self.inv_two_var).exp()
    }

    /// The antiderivative of the untruncated Gaussian, `Φ(u)` inside the support,
    /// continued smoothly beyond it (above `1/A` past `c w`, below 0 before `−c w`).
    #[inline]
    pub fn smooth_antiderivative(&self, u: f64) -> f64 {
        (libm::erf(u / (SQRT_2 * self.width)) + self.erf_c) * self.cdf_norm
    }

    /// The gradient kernel: `φ'(u)` of the smooth part, divided by the truncation factor so
    /// that `Σ m ∂φ` reproduces the gradient of a linear field exactly.
    #[inline]
    pub fn gradient_from_value(&self, u: f64, value: f64) -> f64 {
        -u * 2.0 * self.inv_two_var * value * self.gradient_correction
    }

    /// `Φ(u) = ∫_{−∞}^{u} φ`, from 0 below the support to `1/A` above it (erf: the
    /// profile runs evaluate it on the grid through [`crate::grid_kernel::GridKernel`]).
    pub fn antiderivative(&self, u: f64) -> f64 {
        if u <= -self.support {
            0.0
        } else if u >= self.support {
            self.integral()
        } else {
            self.smooth_antiderivative(u)
        }
    }

    /// `(k, y_k − centre, φ(y_k − centre))` of every grid point k inside the support
    /// around `centre`, in order (see [`GridPoints`]). An iterator, not a visitor, so that
    /// what is done at each point is compiled into the caller (a closure it was given was
    /// not inlined into code compiled for AVX2).
    #[inline(always)]
    pub fn on_grid<'a>(&'a self, grid: &'a Grid, centre: f64) -> GridPoints<'a> {
        let h = grid.spacing;
        GridPoints {
            kernel: self,
            grid,
            centre,
            indices: grid.range(centre - self.support, centre + self.support),
            visited: 0,
            value: 0.0,
            ratio: 0.0,
            ratio_step: (-2.0 * h * h * self.inv_two_var).exp(),
        }
    }

    /// Line integral `∫_0^1 φ(y − (a + s (b − a))) ds` of the kernel along the straight path
    /// from height `a` to height `b`, evaluated at `y`. Closed form `(Φ(y−a) − Φ(y−b))/(b−a)`;
    /// a path (nearly) parallel to the grid planes gives `φ` at its middle (its y barely
    /// changes), where the difference of antiderivatives would lose all its digits.
    pub fn path_integral(&self, y: f64, a: f64, b: f64) -> f64 {
        let rise = b - a;
        if self.is_level(rise) {
            // Midpoint value: error O((rise/w)²) ≈ 1e-8 relative.
            self.value(y - a - 0.5 * rise)
        } else {
            (self.antiderivative(y - a) - self.antiderivative(y - b)) / rise
        }
    }

    /// Whether a path of this rise is level for the kernel: below [`Kernel::level_rise`],
    /// where the closed form's difference of antiderivatives keeps fewer digits than the
    /// midpoint value.
    #[inline]
    pub fn is_level(&self, rise: f64) -> bool {
        rise.abs() < self.level_rise()
    }

    /// The rise below which a path is level for the kernel: 1e-4 w.
    #[inline]
    pub fn level_rise(&self) -> f64 {
        1e-4 * self.width
    }

    /// `∫ φ = 1/A`, the antiderivative above the support.
    pub fn integral(&self) -> f64 {
        2.0 * self.erf_c * self.cdf_norm
    }

    /// Second moment `∫ u² φ(u) du · A` of the truncated kernel:
    /// `w² (1 − 2c e^{−c²/2} / (√(2π) erf(c/√2)))` (0.9733 w² for c = 3).
    pub fn second_moment(&self) -> f64 {
        let c = self.cutoff_factor;
        self.width
            * self.width
            * (1.0 - 2.0 * c * (-0.5 * c * c).exp() / ((2.0 * PI).sqrt() * self.erf_c))
    }

    /// The factor `1 − 2 c w φ(c w) A` by which the smooth derivative underestimates a
    /// gradient (equal to `second_moment / w²`).
    pub fn truncation_factor(&self) -> f64 {
        1.0 / self.gradient_correction
    }
}

/// The grid points of a kernel's support around a centre with its value there
/// ([`Kernel::on_grid`]). The Gaussian is advanced by the recurrence
/// `φ_{k+1} = φ_k r_k`, `r_{k+1} = r_k e^{−2h²/(2w²)}` and re-seeded exactly every
/// [`RESEED_INTERVAL`] points: rounding grows as n²ε, so it stays below 64²·ε ≈ 1e-12
/// relative, at two exponentials per 64 points instead of one per point.
pub struct GridPoints<'a> {
    kernel: &'a Kernel,
    grid: &'a Grid,
    centre: f64,
    indices: std::ops::Range<usize>,
    /// Points of the range gone through (inside the support or not).
    visited: usize,
    value: f64,
    ratio: f64,
    ratio_step: f64,
}

impl Iterator for GridPoints<'_> {
    type Item = (usize, f64, f64);

    #[inline(always)]
    fn next(&mut self) -> Option<(usize, f64, f64)> {
        let (kernel, h) = (self.kernel, self.grid.spacing);
        loop {
            let k = self.indices.next()?;
            let offset = self.grid.y(k) - self.centre;
            if self.visited.is_multiple_of(RESEED_INTERVAL) {
                self.value = kernel.norm * (-offset * offset * kernel.inv_two_var).exp();
                self.ratio = (-(2.0 * offset * h + h * h) * kernel.inv_two_var).exp();
            }
            self.visited += 1;
            let value = self.value;
            self.value *= self.ratio;
            self.ratio *= self.ratio_step;
            if offset.abs() < kernel.support {
                return Some((k, offset, value));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Midpoint-rule integral of `f` over the support with `n` intervals (the midpoints
    /// never touch the ends, where the truncated kernel jumps to 0).
    fn integrate(k: &Kernel, n: usize, f: impl Fn(f64) -> f64) -> f64 {
        let h = 2.0 * k.support / n as f64;
        (0..n)
            .map(|i| f(-k.support + (i as f64 + 0.5) * h))
            .sum::<f64>()
            * h
    }

    #[test]
    fn kernel_is_normalised_and_has_the_stated_second_moment() {
        let area = 2.5;
        let k = Kernel::new(0.01, 3.0, area);
        // The integrand is smooth inside the support, so the midpoint rule with 20000
        // intervals is accurate to ~1e-9.
        let mass = integrate(&k, 20000, |u| k.value(u)) * area;
        assert!((mass - 1.0).abs() < 1e-7, "mass {mass}");
        let moment = integrate(&k, 20000, |u| u * u * k.value(u)) * area;
        assert!((moment / k.second_moment() - 1.0).abs() < 1e-6);
        // model.md §5 quotes 0.9733 w² for c = 3.
        assert!((k.second_moment() / (0.01 * 0.01) - 0.9733).abs() < 1e-4);
        assert!((k.truncation_factor() - k.second_moment() / 1e-4).abs() < 1e-12);
    }

    #[test]
    fn antiderivative_matches_numerical_integral() {
        let k = Kernel::new(0.2, 2.5, 1.0);
        for &u in &[-0.4, -0.1, 0.0, 0.05, 0.3, 0.49] {
            let n = 20000;
            let h = (u + k.support) / n as f64;
            let numeric: f64 = (0..n)
                .map(|i| k.value(-k.support + (i as f64 + 0.5) * h))
                .sum::<f64>()
                * h;
            // Midpoint rule error is O(h²) ≈ 1e-10 here.
            assert!((k.antiderivative(u) - numeric).abs() < 1e-8, "u = {u}");
        }
        assert_eq!(k.antiderivative(-1.0), 0.0);
        assert!((k.antiderivative(1.0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn grid_recurrence_matches_direct_evaluation() {
        let grid = Grid {
            y_min: -1.0,
            spacing: 1e-4,
            count: 20_001,
        };
        let k = Kernel::new(0.1, 3.0, 1.0);
        let mut visited = 0;
        for (index, offset, value) in k.on_grid(&grid, 0.123_456) {
            assert!((offset - (grid.y(index) - 0.123_456)).abs() < 1e-15);
            assert!(
                (value - k.value(offset)).abs() <= 1e-12 * k.value(0.0),
                "k {index}"
            );
            visited += 1;
        }
        // 2 c w / h points, give or take the ends.
        assert!((visited as i64 - 6000).abs() <= 1, "{visited}");
    }

    #[test]
    fn path_integral_is_continuous_at_a_level_path() {
        let k = Kernel::new(0.05, 3.0, 1.0);
        for &y in &[0.0, 0.03, 0.1, 0.149] {
            let level = k.path_integral(y, 0.0, 0.0);
            assert_eq!(level, k.value(y));
            // Slightly inclined paths must approach the level value (erf branch); the
            // difference is O(rise) at most.
            for &rise in &[1e-3, 1e-5, 1e-7] {
                let inclined = k.path_integral(y, -0.5 * rise, 0.5 * rise);
                // Second-order error of the midpoint value: ~(rise/w)² φ(0)/24.
                let tolerance = k.value(0.0) * ((rise / k.width).powi(2) + 1e-12);
                assert!(
                    (inclined - level).abs() <= tolerance,
                    "y {y} rise {rise}: {inclined} vs {level}"
                );
            }
        }
    }
}
