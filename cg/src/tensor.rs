//! Small tensor helpers: symmetric 3×3 storage and its eigen-decomposition.

/// Index pairs (α, β) of the six stored components of a symmetric tensor, in the order
/// xx, xy, xz, yy, yz, zz.
pub const SYMMETRIC_PAIRS: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

/// Component names of a symmetric tensor, in [`SYMMETRIC_PAIRS`] order.
pub const SYMMETRIC_NAMES: [&str; 6] = ["xx", "xy", "xz", "yy", "yz", "zz"];

/// Component names of a full tensor, row-major (αβ).
pub const FULL_NAMES: [&str; 9] = ["xx", "xy", "xz", "yx", "yy", "yz", "zx", "zy", "zz"];

/// Position of (α, β) in the symmetric storage.
pub fn symmetric_index(alpha: usize, beta: usize) -> usize {
    let (a, b) = if alpha <= beta {
        (alpha, beta)
    } else {
        (beta, alpha)
    };
    SYMMETRIC_PAIRS
        .iter()
        .position(|&p| p == (a, b))
        .expect("indices below 3")
}

/// Eigenvalues and unit eigenvectors of a symmetric 3×3 tensor, sorted by decreasing
/// eigenvalue; `None` when faer's iteration does not converge. faer's self-adjoint
/// decomposition (Householder tridiagonalisation, then a tridiagonal eigensolver) is
/// backward stable: the eigenvalues are those of a tensor within a few ε‖T‖ of `tensor`.
pub fn symmetric_eigen(tensor: &[f64; 6]) -> Option<[(f64, [f64; 3]); 3]> {
    let matrix = faer::Mat::from_fn(3, 3, |i, j| tensor[symmetric_index(i, j)]);
    let eigen = matrix.self_adjoint_eigen(faer::Side::Lower).ok()?;
    let (values, vectors) = (eigen.S().column_vector(), eigen.U());
    // faer sorts the eigenvalues in nondecreasing order: take them from the largest.
    Some(std::array::from_fn(|n| {
        let k = 2 - n;
        (values[k], std::array::from_fn(|i| vectors[(i, k)]))
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use chute_formats::rng::SplitMix64;

    fn eigen(t: &[f64; 6]) -> [(f64, [f64; 3]); 3] {
        symmetric_eigen(t).expect("a finite tensor converges")
    }

    #[test]
    fn eigen_decomposition_reconstructs_the_tensor() {
        let t = [2.0, 0.3, -0.1, 1.0, 0.5, -0.7];
        let eig = eigen(&t);
        assert!(eig[0].0 >= eig[1].0 && eig[1].0 >= eig[2].0);
        for (n, &(i, j)) in SYMMETRIC_PAIRS.iter().enumerate() {
            let rebuilt: f64 = eig.iter().map(|(l, v)| l * v[i] * v[j]).sum();
            assert!((rebuilt - t[n]).abs() < 1e-12, "component {n}");
        }
        // Trace is invariant.
        let trace: f64 = eig.iter().map(|e| e.0).sum();
        assert!((trace - 2.3).abs() < 1e-12);
    }

    #[test]
    fn diagonal_tensor_keeps_its_axes() {
        let eig = eigen(&[-0.5, 0.0, 0.0, 1.0, 0.0, -0.5]);
        assert_eq!(eig[0].0, 1.0);
        assert_eq!(eig[0].1[1].abs(), 1.0);
        assert_eq!(symmetric_index(2, 1), 4);
    }

    /// The hand-written cyclic Jacobi solver faer replaced, kept to compare the two.
    fn jacobi_eigen(tensor: &[f64; 6]) -> [(f64, [f64; 3]); 3] {
        let mut a = [[0.0; 3]; 3];
        for (n, &(i, j)) in SYMMETRIC_PAIRS.iter().enumerate() {
            a[i][j] = tensor[n];
            a[j][i] = tensor[n];
        }
        let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        // Jacobi converges quadratically; 50 sweeps is far beyond what a 3×3 needs.
        for _ in 0..50 {
            let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
            let scale = a[0][0].abs() + a[1][1].abs() + a[2][2].abs();
            if off <= 1e-15 * scale || off == 0.0 {
                break;
            }
            for (p, q) in [(0, 1), (0, 2), (1, 2)] {
                if a[p][q] == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                // A ← Jᵀ A J: columns p, q, then rows p, q.
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                let (row_p, row_q) = (a[p], a[q]);
                a[p] = std::array::from_fn(|k| c * row_p[k] - s * row_q[k]);
                a[q] = std::array::from_fn(|k| s * row_p[k] + c * row_q[k]);
                for row in v.iter_mut() {
                    let vp = row[p];
                    let vq = row[q];
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
        let mut pairs: Vec<(f64, [f64; 3])> = (0..3)
            .map(|k| (a[k][k], [v[0][k], v[1][k], v[2][k]]))
            .collect();
        pairs.sort_by(|x, y| y.0.total_cmp(&x.0));
        [pairs[0], pairs[1], pairs[2]]
    }

    /// A random rotation (columns orthonormal), from Gram–Schmidt on normal vectors.
    fn rotation(rng: &mut SplitMix64) -> [[f64; 3]; 3] {
        let mut q = [[0.0; 3]; 3];
        for c in 0..3 {
            let mut v: [f64; 3] = std::array::from_fn(|_| rng.normal());
            for prev in q.iter().take(c) {
                let dot: f64 = (0..3).map(|i| v[i] * prev[i]).sum();
                for i in 0..3 {
                    v[i] -= dot * prev[i];
                }
            }
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            q[c] = v.map(|x| x / norm);
        }
        q
    }

    /// R diag(λ) Rᵀ in symmetric storage.
    fn with_eigenvalues(r: &[[f64; 3]; 3], values: [f64; 3]) -> [f64; 6] {
        SYMMETRIC_PAIRS.map(|(i, j)| (0..3).map(|k| values[k] * r[k][i] * r[k][j]).sum())
    }

    /// Largest distance between the projectors on the eigenspaces of `a` and `b` (clusters
    /// of eigenvalues within `cluster` of each other), and between their eigenvalues.
    fn disagreement(
        a: &[(f64, [f64; 3]); 3],
        b: &[(f64, [f64; 3]); 3],
        cluster: f64,
    ) -> (f64, f64) {
        let values = (0..3).map(|k| (a[k].0 - b[k].0).abs()).fold(0.0, f64::max);
        let mut projectors = 0.0f64;
        for k in 0..3 {
            let members: Vec<usize> = (0..3)
                .filter(|&m| (a[m].0 - a[k].0).abs() <= cluster)
                .collect();
            for i in 0..3 {
                for j in 0..3 {
                    let p = |e: &[(f64, [f64; 3]); 3]| {
                        members.iter().map(|&m| e[m].1[i] * e[m].1[j]).sum::<f64>()
                    };
                    projectors = projectors.max((p(a) - p(b)).abs());
                }
            }
        }
        (values, projectors)
    }

    /// faer against the Jacobi solver it replaced, on random tensors and on degenerate
    /// ones. Both are backward stable, so their eigenvalues agree to a few ε‖T‖ (Weyl);
    /// eigenvectors of an eigenvalue a gap g from the others to ε‖T‖/g (Davis–Kahan), and
    /// for a repeated eigenvalue only its eigenspace is defined, so projectors are compared.
    #[test]
    fn faer_agrees_with_the_jacobi_solver() {
        let mut rng = SplitMix64::new(27);
        let mut worst = (0.0f64, 0.0f64);
        let mut check = |t: [f64; 6], gap: f64| {
            let norm = t
                .iter()
                .map(|x| x.abs())
                .fold(0.0, f64::max)
                .max(f64::MIN_POSITIVE);
            let (values, vectors) = disagreement(&eigen(&t), &jacobi_eigen(&t), 1e-9 * norm);
            assert!(
                values <= 1e-13 * norm,
                "{t:?}: eigenvalues differ by {values:e}"
            );
            assert!(
                vectors <= 1e-12 * norm / gap,
                "{t:?}: eigenvectors differ by {vectors:e}"
            );
            worst = (worst.0.max(values / norm), worst.1.max(vectors));
        };
        for _ in 0..2000 {
            let t: [f64; 6] = std::array::from_fn(|_| rng.range(-1.0, 1.0));
            let e = jacobi_eigen(&t);
            check(t, (e[0].0 - e[1].0).min(e[1].0 - e[2].0));
        }
        // Repeated eigenvalues, in random axes: uniaxial order tensors, a projector, the
        // identity, and the zero tensor.
        for _ in 0..200 {
            let r = rotation(&mut rng);
            let s = rng.range(-0.5, 1.0);
            check(with_eigenvalues(&r, [s, -0.5 * s, -0.5 * s]), 1.5 * s.abs());
            check(with_eigenvalues(&r, [1.0, 0.0, 0.0]), 1.0);
            check(with_eigenvalues(&r, [0.25, 0.25, -0.5]), 0.75);
        }
        check([1.0, 0.0, 0.0, 1.0, 0.0, 1.0], 1.0);
        check([0.0; 6], 1.0);
        println!(
            "worst relative eigenvalue difference {:e}, projector difference {:e}",
            worst.0, worst.1
        );
    }
}
