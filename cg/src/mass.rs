//! The mass elements of a rod: its mass at its centre (point particles) or spread along its
//! core on Gauss–Legendre nodes (model.md §5), each element coarse-grained on its own.

use crate::params::MassModel;

/// Mass elements of a particle along its core: (position along the half core in [−1, 1],
/// fraction of the particle's mass).
pub fn mass_elements(model: MassModel) -> Vec<(f64, f64)> {
    match model {
        MassModel::Point => vec![(0.0, 1.0)],
        MassModel::Segment { elements } => gauss_legendre(elements)
            .into_iter()
            .map(|(node, weight)| (node, 0.5 * weight))
            .collect(),
    }
}

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton iteration on P_n from the
/// Chebyshev-like first guess; converges to machine precision in a few steps).
pub fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut derivative = 1.0;
        for _ in 0..100 {
            // Recurrence (k+1) P_{k+1} = (2k+1) x P_k − k P_{k−1}.
            let (mut p_prev, mut p) = (1.0, x);
            for k in 1..n {
                let next = ((2 * k + 1) as f64 * x * p - k as f64 * p_prev) / (k + 1) as f64;
                p_prev = p;
                p = next;
            }
            derivative = n as f64 * (x * p - p_prev) / (x * x - 1.0);
            let step = p / derivative;
            x -= step;
            if step.abs() < 1e-15 {
                break;
            }
        }
        let weight = 2.0 / ((1.0 - x * x) * derivative * derivative);
        out.push((x, weight));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        for n in 1..=8 {
            let rule = gauss_legendre(n);
            let total: f64 = rule.iter().map(|r| r.1).sum();
            assert!((total - 2.0).abs() < 1e-13, "n = {n}");
            // An n-point rule is exact up to degree 2n − 1: test x² for n ≥ 2.
            if n >= 2 {
                let second: f64 = rule.iter().map(|r| r.1 * r.0 * r.0).sum();
                assert!((second - 2.0 / 3.0).abs() < 1e-13, "n = {n}");
            }
        }
    }
}
