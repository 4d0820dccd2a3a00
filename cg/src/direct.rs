//! T^k_direct in the first pass over the frames (model.md §5): its sums
//! `Σ m (v − V(y_i))⊗(v − V(y_i)) φ(y − y_q)` need the time-averaged velocity V, known only
//! after the pass, at each centre y_i. But V(y_i) is linear in V at the two grid points b,
//! b + 1 that y_i lies between, `V(y_i) = (1 − t) V_b + t V_{b+1}`, so the sums are
//!
//! `Σ m v⊗v φ − Σ_b (P⁰_b ⊗ V_b + P¹_b ⊗ V_{b+1} + transposes) + Σ_b (Q⁰⁰_b V_b⊗V_b +
//! Q⁰¹_b (V_b⊗V_{b+1} + V_{b+1}⊗V_b) + Q¹¹_b V_{b+1}⊗V_{b+1})`
//!
//! with, per grid point and neighbour b, `P⁰ = Σ m (1 − t) v φ`, `P¹ = Σ m t v φ`,
//! `Q⁰⁰ = Σ m (1 − t)² φ`, `Q⁰¹ = Σ m t (1 − t) φ`, `Q¹¹ = Σ m t² φ` over the mass elements
//! whose centre lies between b and b + 1: nine sums, added in the first pass beside the
//! others and combined with V at its end. This saves reading and decoding every particle
//! frame a second time (a third of a six-width profile run). The neighbours of a point are
//! those within the kernel's support and a particle's reach from it, so the sums take
//! `(2 reach + 1) · 96` bytes per grid point (1,440 on the default grids with point mass).
//! Where that is more than both the rest of the run's sums and rows and 128 MB (hundreds
//! of widths), or beyond the memory budget, the second pass is made instead
//! (`profile::passes`, said in the run's notes), with the same result to rounding.

use glam::DVec3;

use crate::accumulate::interpolation_ends;
use crate::params::Grid;
use crate::tensor::SYMMETRIC_PAIRS;

/// Lanes of a slot: `(1 − t) m v`, `t m v`, `(1 − t)² m`, `t (1 − t) m`, `t² m`, and three
/// of padding (whole aligned vectors).
pub const SLOT_LANES: usize = 12;

/// The sums of one grid point and one neighbour.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(32))]
pub struct Slot(pub [f64; SLOT_LANES]);

/// The sums of one width from which its direct kinetic stress follows once V is known.
#[derive(Debug, Clone)]
pub struct DirectBands {
    /// Neighbours on each side of a point whose centres can reach it.
    reach: usize,
    /// Slots per point, `2 reach + 1`: slot `b + reach − k` of point k is neighbour b.
    span: usize,
    slots: Vec<Slot>,
}

impl DirectBands {
    /// Zero sums on `grid` for a kernel of half-width `support` and mass elements within
    /// `core_reach` of their particle's centre.
    pub fn new(grid: &Grid, support: f64, core_reach: f64) -> DirectBands {
        let reach = Self::reach(grid, support, core_reach);
        let span = 2 * reach + 1;
        DirectBands {
            reach,
            span,
            slots: vec![Slot([0.0; SLOT_LANES]); grid.count * span],
        }
    }

    /// Bytes of [`DirectBands::new`]'s sums.
    pub fn bytes(grid: &Grid, support: f64, core_reach: f64) -> u64 {
        let span = 2 * Self::reach(grid, support, core_reach) + 1;
        (grid.count * span * std::mem::size_of::<Slot>()) as u64
    }

    /// Grid points between a point and the farthest neighbour b whose interval [b, b + 1]
    /// can hold the centre of an element the point's kernel reaches.
    fn reach(grid: &Grid, support: f64, core_reach: f64) -> usize {
        ((support + core_reach) / grid.spacing).ceil() as usize + 1
    }

    /// The weights of a mass element of mass `m` and velocity `v` whose centre lies at
    /// `t` between its neighbours.
    #[inline(always)]
    pub fn weights(m: f64, v: [f64; 3], t: f64) -> [f64; SLOT_LANES] {
        let (low, high) = (m * (1.0 - t), m * t);
        let mut w = [0.0; SLOT_LANES];
        for a in 0..3 {
            w[a] = low * v[a];
            w[3 + a] = high * v[a];
        }
        w[6] = low * (1.0 - t);
        w[7] = low * t;
        w[8] = high * t;
        w
    }

    /// The slot of point k and neighbour b (within its reach).
    #[inline(always)]
    pub fn slot(&mut self, k: usize, b: usize) -> &mut [f64; SLOT_LANES] {
        let j = b + self.reach - k;
        debug_assert!(j < self.span, "neighbour {b} beyond the reach of point {k}");
        &mut self.slots[k * self.span + j].0
    }

    /// `Σ m (v − V(y_i))⊗(v − V(y_i)) φ` (symmetric) at every point, from these sums, the
    /// first pass's `Σ m v⊗v φ` (`flux`) and V (`velocity`, missing where ρ = 0, filled in
    /// as [`crate::accumulate::interpolate`] does). All zero where V is missing everywhere
    /// (the second pass skips every centre then).
    pub fn direct_sums(&self, flux: &[[f64; 6]], velocity: &[Option<DVec3>]) -> Vec<[f64; 6]> {
        if velocity.iter().all(Option::is_none) {
            return vec![[0.0; 6]; flux.len()];
        }
        let n = velocity.len();
        let ends: Vec<(DVec3, DVec3)> = (0..n)
            .map(|b| interpolation_ends(velocity, b).expect("some V is defined"))
            .collect();
        flux.iter()
            .enumerate()
            .map(|(k, &m_vv)| {
                let mut sum = m_vv;
                let first = k.saturating_sub(self.reach);
                let last = (k + self.reach).min(n - 1);
                for (b, (a, c)) in ends.iter().enumerate().take(last + 1).skip(first) {
                    let s = &self.slots[k * self.span + b + self.reach - k].0;
                    let (a, c) = (a.to_array(), c.to_array());
                    for (n, &(x, y)) in SYMMETRIC_PAIRS.iter().enumerate() {
                        let cross = s[x] * a[y] + a[x] * s[y] + s[3 + x] * c[y] + c[x] * s[3 + y];
                        let square = s[6] * a[x] * a[y]
                            + s[7] * (a[x] * c[y] + c[x] * a[y])
                            + s[8] * c[x] * c[y];
                        sum[n] += square - cross;
                    }
                }
                sum
            })
            .collect()
    }
}
