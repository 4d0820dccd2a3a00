//! Half neighbour list of bounding spheres, built from a cell list by counting sort.
//!
//! Candidates come from the cells: a pair (i, j), i < j, whose centres (minimum image) are
//! closer than `R_i + R_j + skin` with the bounding radius `R = L_c/2 + r`, or a
//! particle–base pair closer than `R_i + r_b + skin`; a candidate is listed when the core
//! segments themselves are closer than the two radii plus the skin. Both lists are sorted (by i, then by partner) so that the
//! force accumulation order, and with it every result, is independent of the thread count,
//! and so that springs are carried to a new list by a linear merge.

use glam::DVec3;
use rayon::prelude::*;

use chute_model::geometry::{closest_on_segment, closest_segment_params, minimum_image};
use chute_model::scene::BaseSphere;

use crate::particles::Kinds;

/// Particles per parallel task of the build.
const BUILD_CHUNK: usize = 512;

/// Particle pairs and particle–base pairs found by one build task.
type TaskLists = (Vec<[u32; 2]>, Vec<[u32; 2]>);

/// The cell grid: cells of width at least the largest interaction range.
struct Grid {
    origin: DVec3,
    width: DVec3,
    cells: [usize; 3],
    periodic: [bool; 3],
}

impl Grid {
    /// A grid covering `points` (and the periodic box) with cells of width ≥ `range`,
    /// widened until there are at most about four cells per body.
    fn new(
        points: impl Iterator<Item = DVec3>,
        bodies: usize,
        range: f64,
        box_size: DVec3,
        periodic: [bool; 3],
    ) -> Grid {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for p in points {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        let mut origin = DVec3::ZERO;
        let mut cells = [1usize; 3];
        for k in 0..3 {
            if periodic[k] {
                cells[k] = ((box_size[k] / range).floor() as usize).max(1);
            } else if hi[k] >= lo[k] {
                origin[k] = lo[k];
                cells[k] = (((hi[k] - lo[k]) / range).floor() as usize)
                    .saturating_add(1)
                    .min(1 << 20);
            }
        }
        let limit = 4 * bodies + 64;
        while cells.iter().product::<usize>() > limit {
            let k = (0..3).max_by_key(|&k| cells[k]).unwrap_or(0);
            cells[k] = cells[k].div_ceil(2);
        }
        let mut width = DVec3::ZERO;
        for k in 0..3 {
            width[k] = if periodic[k] {
                box_size[k] / cells[k] as f64
            } else {
                // The last cell also holds everything beyond it: still at least `range` wide.
                (((hi[k] - lo[k]).max(0.0)) / cells[k] as f64).max(range)
            };
        }
        Grid {
            origin,
            width,
            cells,
            periodic,
        }
    }

    fn coords(&self, p: DVec3) -> [usize; 3] {
        let mut c = [0usize; 3];
        for k in 0..3 {
            let f = ((p[k] - self.origin[k]) / self.width[k]).floor();
            c[k] = if f <= 0.0 {
                0
            } else {
                (f as usize).min(self.cells[k] - 1)
            };
        }
        c
    }

    fn index(&self, c: [usize; 3]) -> usize {
        (c[0] * self.cells[1] + c[1]) * self.cells[2] + c[2]
    }

    /// Neighbouring cell coordinates along axis k (each once, even in a box of 1–2 cells).
    fn axis_neighbours(&self, k: usize, c: usize) -> ([usize; 3], usize) {
        let n = self.cells[k];
        if self.periodic[k] {
            match n {
                1 => ([c, 0, 0], 1),
                2 => ([0, 1, 0], 2),
                _ => ([(c + n - 1) % n, c, (c + 1) % n], 3),
            }
        } else {
            let mut out = [0usize; 3];
            let mut m = 0;
            for cc in c.saturating_sub(1)..=(c + 1).min(n - 1) {
                out[m] = cc;
                m += 1;
            }
            (out, m)
        }
    }

    /// Calls `visit(cell)` for the cells around the cell of `p`, each once.
    fn for_neighbour_cells(&self, p: DVec3, mut visit: impl FnMut(usize)) {
        let c = self.coords(p);
        let (xs, nx) = self.axis_neighbours(0, c[0]);
        let (ys, ny) = self.axis_neighbours(1, c[1]);
        let (zs, nz) = self.axis_neighbours(2, c[2]);
        for &x in &xs[..nx] {
            for &y in &ys[..ny] {
                for &z in &zs[..nz] {
                    visit(self.index([x, y, z]));
                }
            }
        }
    }

    /// Counting sort of `points` into cells: (start offsets, sorted body indices).
    fn bin(&self, points: &[DVec3]) -> (Vec<u32>, Vec<u32>) {
        let ncell = self.cells.iter().product::<usize>();
        let cell_of: Vec<usize> = points.iter().map(|&p| self.index(self.coords(p))).collect();
        let mut start = vec![0u32; ncell + 1];
        for &c in &cell_of {
            start[c + 1] += 1;
        }
        for c in 0..ncell {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut sorted = vec![0u32; points.len()];
        for (i, &c) in cell_of.iter().enumerate() {
            sorted[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        (start, sorted)
    }
}

/// The half neighbour list and its compressed-row indices.
#[derive(Debug, Default)]
pub struct NeighbourList {
    /// Pairs (i, j), i < j, sorted.
    pub pairs: Vec<[u32; 2]>,
    /// Pairs of particle i are `pairs[pair_start[i]..pair_start[i + 1]]`.
    pub pair_start: Vec<u32>,
    /// The pairs in which particle j is the second member have the partner slots
    /// `partner_start[j]..partner_start[j + 1]`, in pair order.
    pub partner_start: Vec<u32>,
    /// Partner slot of each pair: a permutation of the pairs that groups them by their
    /// second member (see `partner_start`).
    pub partner_slot: Vec<u32>,
    /// Particle–base pairs (i, b), sorted.
    pub base_pairs: Vec<[u32; 2]>,
    /// Base pairs of particle i are `base_pairs[base_start[i]..base_start[i + 1]]`.
    pub base_start: Vec<u32>,
    /// Number of builds so far.
    pub builds: u64,
}

/// Geometry a build needs.
pub struct BuildInput<'a> {
    /// Particle centres (wrapped).
    pub positions: &'a [DVec3],
    /// Bounding radii R = L_c/2 + r.
    pub bounding: &'a [f64],
    /// Rod axes u.
    pub axes: &'a [DVec3],
    /// Half core lengths L_c/2 and sphero-radii r (not read by [`BuildInput::cell_order`]).
    pub kinds: Kinds<'a>,
    /// Fixed base spheres.
    pub base: &'a [BaseSphere],
    /// Skin.
    pub skin: f64,
    /// Box size.
    pub box_size: DVec3,
    /// Periodic axes.
    pub periodic: [bool; 3],
}

impl BuildInput<'_> {
    /// Whether the cores of i and j (centre separation `d0`) are closer than
    /// `r_i + r_j + skin`. Listing only those pairs, instead of all whose bounding spheres
    /// are within the skin, keeps 2–3 times fewer pairs of rods; no contact is missed,
    /// because while every core tip moves less than skin/2 every core point does too, so
    /// the core distance shrinks by less than the skin before the next build.
    fn cores_within_skin(&self, i: usize, j: usize, d0: DVec3) -> bool {
        let (pi, pj) = (self.kinds.props(i), self.kinds.props(j));
        let (hi, hj) = (pi.half_core, pj.half_core);
        let reach = pi.radius + pj.radius + self.skin;
        if hi == 0.0 && hj == 0.0 {
            return d0.length_squared() < reach * reach;
        }
        let (s, t) = closest_segment_params(d0, self.axes[i], hi, self.axes[j], hj);
        (d0 + s * self.axes[i] - t * self.axes[j]).length_squared() < reach * reach
    }

    /// Whether the core of i is closer than `r_i + r_b + skin` to a base sphere.
    fn core_within_skin_of_sphere(&self, i: usize, sphere: &BaseSphere, d0: DVec3) -> bool {
        let p = self.kinds.props(i);
        let reach = p.radius + sphere.radius + self.skin;
        let s = closest_on_segment(-d0, self.axes[i], p.half_core);
        (d0 + s * self.axes[i]).length_squared() < reach * reach
    }
}

impl BuildInput<'_> {
    /// The cell grid of this configuration (cells at least one interaction range wide).
    fn grid(&self) -> Grid {
        let r_max = self.bounding.iter().copied().fold(0.0, f64::max);
        let rb_max = self.base.iter().map(|b| b.radius).fold(0.0, f64::max);
        let range = (2.0 * r_max).max(r_max + rb_max) + self.skin;
        Grid::new(
            self.positions
                .iter()
                .copied()
                .chain(self.base.iter().map(|b| b.centre)),
            self.positions.len() + self.base.len(),
            range,
            self.box_size,
            self.periodic,
        )
    }

    /// The particle indices sorted by the cell of the build grid they lie in (row-major
    /// cells; within a cell by index): an order in which particles close in space are
    /// mostly close in memory, and which depends on the positions alone.
    pub fn cell_order(&self) -> Vec<u32> {
        self.grid().bin(self.positions).1
    }
}

impl NeighbourList {
    /// Rebuilds the lists for the given configuration.
    pub fn build(&mut self, input: &BuildInput) {
        let n = input.positions.len();
        let grid = input.grid();
        let (cell_start, sorted) = grid.bin(input.positions);
        let base_centres: Vec<DVec3> = input.base.iter().map(|b| b.centre).collect();
        let (base_cell_start, base_sorted) = grid.bin(&base_centres);

        let chunks: Vec<TaskLists> = (0..n.div_ceil(BUILD_CHUNK))
            .into_par_iter()
            .map(|c| {
                let mut pairs = Vec::new();
                let mut base_pairs = Vec::new();
                let mut found: Vec<u32> = Vec::new();
                for i in c * BUILD_CHUNK..((c + 1) * BUILD_CHUNK).min(n) {
                    let xi = input.positions[i];
                    let ri = input.bounding[i] + input.skin;
                    found.clear();
                    grid.for_neighbour_cells(xi, |cell| {
                        for &j in &sorted[cell_start[cell] as usize..cell_start[cell + 1] as usize]
                        {
                            if (j as usize) <= i {
                                continue;
                            }
                            let d = minimum_image(
                                xi - input.positions[j as usize],
                                input.box_size,
                                input.periodic,
                            );
                            let cut = ri + input.bounding[j as usize];
                            if d.length_squared() < cut * cut
                                && input.cores_within_skin(i, j as usize, d)
                            {
                                found.push(j);
                            }
                        }
                    });
                    found.sort_unstable();
                    pairs.extend(found.iter().map(|&j| [i as u32, j]));
                    found.clear();
                    grid.for_neighbour_cells(xi, |cell| {
                        for &b in &base_sorted
                            [base_cell_start[cell] as usize..base_cell_start[cell + 1] as usize]
                        {
                            let sphere = &input.base[b as usize];
                            let d =
                                minimum_image(xi - sphere.centre, input.box_size, input.periodic);
                            let cut = ri + sphere.radius;
                            if d.length_squared() < cut * cut
                                && input.core_within_skin_of_sphere(i, sphere, d)
                            {
                                found.push(b);
                            }
                        }
                    });
                    found.sort_unstable();
                    base_pairs.extend(found.iter().map(|&b| [i as u32, b]));
                }
                (pairs, base_pairs)
            })
            .collect();

        self.pairs.clear();
        self.base_pairs.clear();
        for (p, b) in &chunks {
            self.pairs.extend_from_slice(p);
            self.base_pairs.extend_from_slice(b);
        }
        csr_by_first(&self.pairs, n, &mut self.pair_start);
        csr_by_first(&self.base_pairs, n, &mut self.base_start);

        self.partner_start.clear();
        self.partner_start.resize(n + 1, 0);
        for p in &self.pairs {
            self.partner_start[p[1] as usize + 1] += 1;
        }
        for j in 0..n {
            self.partner_start[j + 1] += self.partner_start[j];
        }
        let mut fill = self.partner_start.clone();
        self.partner_slot.clear();
        self.partner_slot.extend(self.pairs.iter().map(|p| {
            let slot = &mut fill[p[1] as usize];
            *slot += 1;
            *slot - 1
        }));
        self.builds += 1;
    }

    /// Index of pair (i, j), i < j, if listed.
    pub fn find_pair(&self, i: u32, j: u32) -> Option<usize> {
        find_in_rows(&self.pair_start, &self.pairs, [i, j])
    }

    /// Index of base pair (i, b), if listed.
    pub fn find_base_pair(&self, i: u32, b: u32) -> Option<usize> {
        find_in_rows(&self.base_start, &self.base_pairs, [i, b])
    }

    /// Bytes held by the lists.
    pub fn bytes(&self) -> u64 {
        (8 * (self.pairs.capacity() + self.base_pairs.capacity())
            + 4 * (self.pair_start.capacity()
                + self.partner_start.capacity()
                + self.partner_slot.capacity()
                + self.base_start.capacity())) as u64
    }
}

/// Compressed-row offsets of `pairs` sorted by their first member.
fn csr_by_first(pairs: &[[u32; 2]], n: usize, start: &mut Vec<u32>) {
    start.clear();
    start.resize(n + 1, 0);
    for p in pairs {
        start[p[0] as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
}

/// Carries per-pair values (tangential springs) from an old sorted pair list to a new one:
/// pairs present in both keep their value, new pairs start at `zero`.
pub fn carry_over<T: Copy>(
    old_pairs: &[[u32; 2]],
    old: &[T],
    new_pairs: &[[u32; 2]],
    new: &mut Vec<T>,
    zero: T,
) {
    new.clear();
    new.reserve(new_pairs.len());
    let mut k = 0;
    for p in new_pairs {
        while k < old_pairs.len() && old_pairs[k] < *p {
            k += 1;
        }
        new.push(if k < old_pairs.len() && old_pairs[k] == *p {
            old[k]
        } else {
            zero
        });
    }
}

/// Index of `key` = [i, _] in `pairs`, whose row i (sorted) is `pairs[start[i]..start[i + 1]]`.
fn find_in_rows(start: &[u32], pairs: &[[u32; 2]], key: [u32; 2]) -> Option<usize> {
    let i = key[0] as usize;
    let (lo, hi) = (start[i] as usize, start[i + 1] as usize);
    pairs[lo..hi].binary_search(&key).ok().map(|k| lo + k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particles::Props;
    use chute_formats::rng::SplitMix64;

    /// The partner slots are a permutation of the pairs that groups them by their second
    /// member in pair order: the pair kernel's unsynchronised partner-side writes rely on
    /// it (one writer per slot).
    #[test]
    fn partner_slots_are_a_permutation_grouped_by_partner() {
        let mut rng = SplitMix64::new(3);
        let n = 400;
        let box_size = DVec3::new(6.0, 6.0, 6.0);
        let positions: Vec<DVec3> = (0..n)
            .map(|_| DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * box_size)
            .collect();
        let input = BuildInput {
            positions: &positions,
            bounding: &vec![0.5; n],
            axes: &vec![DVec3::X; n],
            kinds: Kinds {
                props: &[Props {
                    radius: 0.5,
                    half_core: 0.0,
                    mass: 1.0,
                    inv_mass: 1.0,
                    inv_inertia_par: 1.0,
                    inv_inertia_perp: 1.0,
                }],
                of: &vec![0; n],
            },
            base: &[],
            skin: 0.1,
            box_size,
            periodic: [true, false, true],
        };
        let mut list = NeighbourList::default();
        list.build(&input);
        assert!(list.pairs.len() > n, "{} pairs", list.pairs.len());
        let mut seen = vec![false; list.pairs.len()];
        let mut last_in_group = vec![None; n];
        for (k, (&[_, j], &slot)) in list.pairs.iter().zip(&list.partner_slot).enumerate() {
            let slot = slot as usize;
            let group = list.partner_start[j as usize] as usize
                ..list.partner_start[j as usize + 1] as usize;
            assert!(
                group.contains(&slot),
                "pair {k}: slot {slot} outside {group:?}"
            );
            assert!(
                !std::mem::replace(&mut seen[slot], true),
                "slot {slot} twice"
            );
            assert!(
                last_in_group[j as usize] < Some(slot),
                "pair {k}: slots of {j} not in pair order"
            );
            last_in_group[j as usize] = Some(slot);
        }
    }
}
