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

    /// The decomposition of R diag(λ) Rᵀ, R a random rotation: the eigenvalues λ and, as
    /// eigenvectors, the rows of R. Backward stability bounds the eigenvalue error by a
    /// few ε‖T‖ (Weyl), that of an eigenvector a gap g from the other eigenvalues by
    /// ε‖T‖/g (Davis–Kahan); a repeated eigenvalue has only its eigenspace defined, so the
    /// projectors on the eigenspaces are compared. (Against the Jacobi solver faer replaced:
    /// eigenvalues within 3.5e-15 ‖T‖, projectors within 1.6e-14.)
    #[test]
    fn faer_recovers_known_decompositions() {
        let mut rng = SplitMix64::new(27);
        let check = |r: &[[f64; 3]; 3], values: [f64; 3]| {
            let t = with_eigenvalues(r, values);
            let mut expected: [(f64, [f64; 3]); 3] = std::array::from_fn(|k| (values[k], r[k]));
            expected.sort_by(|x, y| y.0.total_cmp(&x.0));
            let norm = values
                .iter()
                .map(|x| x.abs())
                .fold(f64::MIN_POSITIVE, f64::max);
            let gap = (expected[0].0 - expected[1].0).min(expected[1].0 - expected[2].0);
            let cluster = 1e-9 * norm;
            let (value_error, projector_error) = disagreement(&eigen(&t), &expected, cluster);
            assert!(
                value_error <= 1e-13 * norm,
                "{values:?}: eigenvalues off by {value_error:e}"
            );
            let allowed = if gap <= cluster {
                1e-12
            } else {
                1e-12 * norm / gap
            };
            assert!(
                projector_error <= allowed,
                "{values:?}: eigenspaces off by {projector_error:e}"
            );
        };
        for _ in 0..2000 {
            let r = rotation(&mut rng);
            check(&r, std::array::from_fn(|_| rng.range(-1.0, 1.0)));
            // Repeated eigenvalues: a uniaxial order tensor, a projector, two equal.
            let s = rng.range(-0.5, 1.0);
            check(&r, [s, -0.5 * s, -0.5 * s]);
            check(&r, [1.0, 0.0, 0.0]);
            check(&r, [0.25, 0.25, -0.5]);
        }
        let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        check(&identity, [1.0; 3]);
        check(&identity, [0.0; 3]);
    }
}
