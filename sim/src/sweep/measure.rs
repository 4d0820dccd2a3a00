//! What one particle frame says about the flowing layer: the bulk solid fraction φ, the
//! flow height h and the flow rate q (definitions in `docs/sweep.md`).

/// Fraction of the particles, by centre height, left out below and above the bulk: the
/// bulk is the middle half of the particles, away from the base and the free surface.
pub const BULK_MARGIN: f64 = 0.25;

/// The cell and particle size a frame is measured with.
#[derive(Debug, Clone, Copy)]
pub struct Cell {
    /// Volume of one flowing particle, V_p = m / ρ_p.
    pub particle_volume: f64,
    /// Base area A = L_x L_z of the periodic cell.
    pub area: f64,
}

/// The measures of one frame; NaN where the frame cannot give one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameMeasures {
    /// Bulk solid fraction φ.
    pub solid_fraction: f64,
    /// Flow height h = (N V_p / A) / φ.
    pub flow_height: f64,
    /// Solid volume flux per unit width, q = Σ V_p v_x / A.
    pub flow_rate: f64,
}

/// Measures a frame from the centre heights `ys` and down-slope velocities `vx`.
///
/// φ counts centres: the middle half of the particles by height, n of them between the
/// heights y_lo and y_hi, fill the slab of volume A (y_hi − y_lo) with n V_p of solid. In a
/// layer of uniform density this is unbiased (the centres are as dense as the solid,
/// φ / V_p per volume) and needs no particle-shape overlap integral.
pub fn measure_frame(ys: &[f64], vx: &[f64], cell: Cell) -> FrameMeasures {
    let n = ys.len();
    let depth = n as f64 * cell.particle_volume / cell.area;
    let mut sorted = ys.to_vec();
    sorted.sort_by(f64::total_cmp);
    let lo = (BULK_MARGIN * n as f64).floor() as usize;
    let hi = ((1.0 - BULK_MARGIN) * n as f64).floor() as usize;
    let solid_fraction = if hi > lo && hi < n {
        let thickness = sorted[hi] - sorted[lo];
        if thickness > 0.0 {
            (hi - lo) as f64 * cell.particle_volume / (cell.area * thickness)
        } else {
            f64::NAN
        }
    } else {
        f64::NAN
    };
    FrameMeasures {
        solid_fraction,
        flow_height: depth / solid_fraction,
        flow_rate: cell.particle_volume * vx.iter().sum::<f64>() / cell.area,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A simple cubic lattice of spheres of diameter 1 touching in a 4 × 4 cell, `layers`
    /// high: φ = π/6, h = layers, and q = depth × the velocity.
    #[test]
    fn cubic_lattice_gives_its_solid_fraction_and_height() {
        let layers = 12;
        let (mut ys, mut vx) = (Vec::new(), Vec::new());
        for k in 0..layers {
            for _ in 0..16 {
                ys.push(0.5 + k as f64);
                vx.push(0.3);
            }
        }
        let v = std::f64::consts::PI / 6.0;
        let cell = Cell {
            particle_volume: v,
            area: 16.0,
        };
        let m = measure_frame(&ys, &vx, cell);
        // The middle half, layers 3..9 by centre (96 centres, the slab from layer 3's to layer
        // 9's centres is 6 thick): 96 V / (16 · 6) = π/6 exactly.
        assert!((m.solid_fraction - v).abs() < 1e-12, "{m:?}");
        assert!((m.flow_height - layers as f64).abs() < 1e-9, "{m:?}");
        let depth = ys.len() as f64 * v / 16.0;
        assert!((m.flow_rate - 0.3 * depth).abs() < 1e-12, "{m:?}");
    }

    #[test]
    fn too_few_particles_give_no_solid_fraction() {
        let cell = Cell {
            particle_volume: 1.0,
            area: 1.0,
        };
        let m = measure_frame(&[1.0], &[0.0], cell);
        assert!(m.solid_fraction.is_nan() && m.flow_height.is_nan());
        assert_eq!(m.flow_rate, 0.0);
    }
}
