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

/// Eigenvalues and unit eigenvectors of a symmetric 3×3 tensor (cyclic Jacobi rotations),
/// sorted by decreasing eigenvalue.
pub fn symmetric_eigen(tensor: &[f64; 6]) -> [(f64, [f64; 3]); 3] {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_decomposition_reconstructs_the_tensor() {
        let t = [2.0, 0.3, -0.1, 1.0, 0.5, -0.7];
        let eig = symmetric_eigen(&t);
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
        let eig = symmetric_eigen(&[-0.5, 0.0, 0.0, 1.0, 0.0, -0.5]);
        assert_eq!(eig[0].0, 1.0);
        assert_eq!(eig[0].1[1].abs(), 1.0);
        assert_eq!(symmetric_index(2, 1), 4);
    }
}
