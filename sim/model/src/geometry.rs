//! f64 reference geometry of spherocylinder contacts (model.md §3).
//!
//! A core segment is `x + s u`, `s ∈ [−h, h]` with half-length `h = L_c/2` (`h = 0` for a
//! sphere, a base sphere or a wall contact point). Everything is expressed relative to
//! particle i: `d0 = x_i − x_j` is the minimum-image separation of the two centres, so the
//! same functions serve interior and periodic-seam pairs.

use glam::DVec3;

use crate::lanes::{LaneMask, Real, V3};

/// Below this value of `|u_i × u_j|²` two core segments are treated as parallel: the
/// closest-point system is then singular and the overlap-interval midpoint is used instead.
pub const PARALLEL_SIN2: f64 = 1e-12;

/// Distances below this fraction of `r_i + r_j` count as "axes cross" (|d| → 0): the
/// normal then comes from the axes instead of from `d`.
pub const CROSSING_FRACTION: f64 = 1e-10;

/// Minimum-image separation on the periodic axes of a box of size `box_size`, for
/// positions wrapped into the box (so |d| < L per axis: one shift at most, no rounding).
#[inline(always)]
pub fn minimum_image(d: DVec3, box_size: DVec3, periodic: [bool; 3]) -> DVec3 {
    MinimumImage::new(box_size, periodic).of(d)
}

/// The minimum-image convention of a box, set up once for the inner loops: each axis keeps
/// its length and the half length beyond which a separation is shifted, +∞ on an axis that
/// is not periodic, so that no separation on it is ever shifted and no loop tests which
/// axes are periodic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinimumImage {
    length: DVec3,
    half: DVec3,
}

impl MinimumImage {
    /// The convention of a box of size `box_size` periodic on the axes `periodic`.
    #[inline(always)]
    pub fn new(box_size: DVec3, periodic: [bool; 3]) -> MinimumImage {
        let half = |k: usize| {
            if periodic[k] {
                0.5 * box_size[k]
            } else {
                f64::INFINITY
            }
        };
        MinimumImage {
            length: box_size,
            half: DVec3::new(half(0), half(1), half(2)),
        }
    }

    /// The minimum image of the separation `d` (see [`minimum_image`]).
    #[inline(always)]
    pub fn of(&self, d: DVec3) -> DVec3 {
        self.of_lanes(V3::from(d)).into()
    }

    /// The minimum image of separations in lanes (one per pair, see [`crate::lanes`]).
    #[inline(always)]
    pub fn of_lanes<R: Real>(&self, d: V3<R>) -> V3<R> {
        /// One axis: shifted by one length when beyond half of it.
        #[inline(always)]
        fn axis<R: Real>(d: R, length: f64, half: f64) -> R {
            let (length, half) = (R::splat(length), R::splat(half));
            let inside = R::select(d.lt(-half), d + length, d);
            R::select(d.gt(half), d - length, inside)
        }
        V3 {
            x: axis(d.x, self.length.x, self.half.x),
            y: axis(d.y, self.length.y, self.half.y),
            z: axis(d.z, self.length.z, self.half.z),
        }
    }
}

/// Parameter `s ∈ [−h, h]` of the point of segment `x + s u` closest to `x + p`.
#[inline(always)]
pub fn closest_on_segment(p: DVec3, u: DVec3, h: f64) -> f64 {
    p.dot(u).clamp(-h, h)
}

/// Parameters `(s, t)` of the closest points `x_i + s u_i`, `x_j + t u_j` of two core
/// segments, with `d0 = x_i − x_j`.
///
/// Non-parallel segments: the unconstrained minimiser clamped to segment i, then t for that
/// s clamped to segment j, then s again for the clamped t (exact for two segments, since
/// the squared distance is convex). Parallel (or antiparallel) segments: the middle of the
/// interval where the projections overlap, which keeps the contact point on the symmetry
/// plane of the pair; without overlap the nearest ends.
#[inline(always)]
pub fn closest_segment_params(d0: DVec3, u_i: DVec3, h_i: f64, u_j: DVec3, h_j: f64) -> (f64, f64) {
    closest_segment_params_in(d0.into(), u_i.into(), h_i, u_j.into(), h_j)
}

/// [`closest_segment_params`] over lanes: both branches are computed and the parallel
/// test selects, lane by lane, the value its branch gives.
#[inline(always)]
pub fn closest_segment_params_in<R: Real>(
    d0: V3<R>,
    u_i: V3<R>,
    h_i: R,
    u_j: V3<R>,
    h_j: R,
) -> (R, R) {
    let b = u_i.dot(u_j);
    let di = u_i.dot(d0);
    let dj = u_j.dot(d0);
    let sin2 = R::splat(1.0) - b * b;
    let crossing = sin2.gt(R::splat(PARALLEL_SIN2));
    let mut s = ((b * dj - di) / sin2).clamp(-h_i, h_i);
    if (!crossing).any() {
        // Segment j projected on i's axis occupies [−di − h_j, −di + h_j].
        let lo = (-di - h_j).max(-h_i);
        let hi = (-di + h_j).min(h_i);
        let s_parallel = R::select(lo.le(hi), R::splat(0.5) * (lo + hi), (-di).clamp(-h_i, h_i));
        s = R::select(crossing, s, s_parallel);
    }
    let t = (dj + b * s).clamp(-h_j, h_j);
    let s = R::select(crossing, (b * t - di).clamp(-h_i, h_i), s);
    (s, t)
}

/// The closest core points of segments `x_i ± h_i u_i`, `x_j ± h_j u_j` (lanes), with
/// `d0 = x_i − x_j`: `d = p_i − p_j` and `p_j − x_j`.
#[inline(always)]
pub fn closest_core_points<R: Real>(
    d0: V3<R>,
    u_i: V3<R>,
    h_i: R,
    u_j: V3<R>,
    h_j: R,
) -> (V3<R>, V3<R>) {
    let (s, t) = closest_segment_params_in(d0, u_i, h_i, u_j, h_j);
    let point_j = u_j.scaled(t);
    (d0 + u_i.scaled(s) - point_j, point_j)
}

/// Distance between the core segments `x_i ± h_i u_i` and `x_j ± h_j u_j`, with
/// `d0 = x_i − x_j` (a minimum image); `h = 0` is a point. Insertion uses it to keep new
/// rods apart.
pub fn segment_distance(d0: DVec3, u_i: DVec3, h_i: f64, u_j: DVec3, h_j: f64) -> f64 {
    let (s, t) = closest_segment_params(d0, u_i, h_i, u_j, h_j);
    (d0 + s * u_i - t * u_j).length()
}

/// Unit contact normal (from j to i) for the closest-point separation `d` of length `dist`.
///
/// Falls back, when the cores touch (`dist` below [`CROSSING_FRACTION`] of `r_i + r_j`), to
/// `±normalize(u_i × u_j)` oriented along the centre separation `d0`; for parallel cores
/// on one line to `d0` itself; and, with coincident centres too, to an arbitrary fixed
/// direction perpendicular to `u_i`, so that n is always a finite unit vector.
#[inline(always)]
pub fn contact_normal(
    d: DVec3,
    dist: f64,
    radius_sum: f64,
    d0: DVec3,
    u_i: DVec3,
    u_j: DVec3,
) -> DVec3 {
    if dist > CROSSING_FRACTION * radius_sum {
        return d / dist;
    }
    let cross = u_i.cross(u_j);
    let cross_len = cross.length();
    if cross_len > 1e-6 {
        let n = cross / cross_len;
        return if n.dot(d0) < 0.0 { -n } else { n };
    }
    let d0_len = d0.length();
    if d0_len > CROSSING_FRACTION * radius_sum {
        return d0 / d0_len;
    }
    u_i.any_orthonormal_vector()
}

/// Geometry of one contact, relative to the centres of the two bodies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactGeometry {
    /// Unit normal from j to i.
    pub normal: DVec3,
    /// Overlap δ = r_i + r_j − |d| (positive in contact).
    pub overlap: f64,
    /// Lever arm `c − x_i` of the contact point c = p_j + (r_j − δ/2) n.
    pub lever_i: DVec3,
    /// Lever arm `c − x_j` (j at its minimum image).
    pub lever_j: DVec3,
}

/// Contact of two spherocylinders (either may be a sphere, `h = 0`), `d0 = x_i − x_j` at
/// minimum image; `None` when they do not overlap.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn segment_contact(
    d0: DVec3,
    u_i: DVec3,
    h_i: f64,
    r_i: f64,
    u_j: DVec3,
    h_j: f64,
    r_j: f64,
) -> Option<ContactGeometry> {
    let (d, point_j) = closest_core_points(d0.into(), u_i.into(), h_i, u_j.into(), h_j);
    contact_of_closest_points(d.into(), point_j.into(), d0, r_i, r_j, u_i, u_j)
}

/// The contact of closest core points p_i, p_j with `d = p_i − p_j`, `p_j` at `point_j`
/// from x_j, `d0 = x_i − x_j` (the axes pick the normal when |d| vanishes).
#[inline(always)]
fn contact_of_closest_points(
    d: DVec3,
    point_j: DVec3,
    d0: DVec3,
    r_i: f64,
    r_j: f64,
    u_i: DVec3,
    u_j: DVec3,
) -> Option<ContactGeometry> {
    let dist2 = d.length_squared();
    if !surfaces_overlap(dist2, r_i, r_j) {
        return None;
    }
    Some(contact_at_closest_points(
        d,
        dist2,
        point_j,
        d0,
        (r_i, r_j),
        (u_i, u_j),
    ))
}

/// Whether two bodies of radii `r_i`, `r_j` whose closest core points are `√dist2` apart
/// overlap: not `dist2 ≥ (r_i + r_j)²`, so that a NaN separation counts as touching and
/// its NaN force reaches the blow-up check.
#[inline(always)]
pub fn surfaces_overlap<R: Real>(dist2: R, r_i: R, r_j: R) -> R::Mask {
    let radius_sum = r_i + r_j;
    !dist2.ge(radius_sum * radius_sum)
}

/// The contact of closest core points as [`contact_of_closest_points`], for a pair known
/// to overlap (`dist2 = |d|²` below (r_i + r_j)², as a lane screening found it).
#[inline(always)]
pub fn contact_at_closest_points(
    d: DVec3,
    dist2: f64,
    point_j: DVec3,
    d0: DVec3,
    (r_i, r_j): (f64, f64),
    (u_i, u_j): (DVec3, DVec3),
) -> ContactGeometry {
    let radius_sum = r_i + r_j;
    let dist = dist2.sqrt();
    let normal = contact_normal(d, dist, radius_sum, d0, u_i, u_j);
    let overlap = radius_sum - dist;
    let lever_j = point_j + (r_j - 0.5 * overlap) * normal;
    ContactGeometry {
        normal,
        overlap,
        lever_i: lever_j - d0,
        lever_j,
    }
}

/// Contact of two spheres (the fast path of sphere-only scenes), `d0 = x_i − x_j`.
#[inline(always)]
pub fn sphere_contact(d0: DVec3, r_i: f64, r_j: f64) -> Option<ContactGeometry> {
    contact_of_closest_points(d0, DVec3::ZERO, d0, r_i, r_j, DVec3::X, DVec3::X)
}

/// Contact of a spherocylinder i with a fixed sphere of radius `r_j` (a base sphere),
/// `d0 = x_i − x_j`.
#[inline(always)]
pub fn segment_sphere_contact(
    d0: DVec3,
    u_i: DVec3,
    h_i: f64,
    r_i: f64,
    r_j: f64,
) -> Option<ContactGeometry> {
    let s = closest_on_segment(-d0, u_i, h_i);
    let d = d0 + s * u_i;
    contact_of_closest_points(d, DVec3::ZERO, d0, r_i, r_j, u_i, u_i)
}

/// Contact of core end `end_offset` (`± h u`, relative to the centre at height `y_i`) of a
/// particle of radius `r` with the flat wall at `wall_y` (normal +y). The wall point is the
/// projection of the end on the wall, with zero radius, so c = wall point − (δ/2) ŷ and
/// `lever_j` is measured from that wall point.
#[inline(always)]
pub fn wall_contact(y_i: f64, end_offset: DVec3, r: f64, wall_y: f64) -> Option<ContactGeometry> {
    let height = y_i + end_offset.y - wall_y;
    if height >= r {
        return None;
    }
    let overlap = r - height;
    let lever_i = end_offset - DVec3::new(0.0, height + 0.5 * overlap, 0.0);
    Some(ContactGeometry {
        normal: DVec3::Y,
        overlap,
        lever_i,
        lever_j: DVec3::new(0.0, -0.5 * overlap, 0.0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lanes::{F64x4, LaneMask, LANES};
    use crate::random::RandomGeometry;
    use chute_formats::rng::SplitMix64;

    /// One pair: separation, axes u_i and u_j, half cores h_i and h_j, radii r_i and r_j.
    type Case = (DVec3, DVec3, DVec3, f64, f64, f64, f64);

    /// The four-lane closest core points, minimum image and overlap test give the bits of
    /// the scalar ones lane by lane, for blocks that mix crossing, parallel (exactly, and
    /// within [`PARALLEL_SIN2`]), antiparallel and coincident rods and spheres (h = 0):
    /// the pair pass's screening is these functions over lanes.
    #[test]
    fn lanes_give_the_bits_of_one_pair_at_a_time() {
        let mut rng = SplitMix64::new(11);
        let image = MinimumImage::new(DVec3::new(6.0, 1e300, 5.0), [true, false, true]);
        for block in 0..2000 {
            let pairs: [Case; LANES] = std::array::from_fn(|l| {
                let u_i = rng.orientation() * DVec3::X;
                let u_j = match (block + l) % 5 {
                    0 => u_i,
                    1 => -u_i,
                    2 => (u_i + 1e-7 * rng.vector(1.0)).normalize(),
                    _ => rng.orientation() * DVec3::X,
                };
                let h = |r: &mut SplitMix64| {
                    if r.uniform() < 0.2 {
                        0.0
                    } else {
                        r.range(0.0, 2.0)
                    }
                };
                let d = if (block + l) % 7 == 0 {
                    DVec3::ZERO
                } else {
                    rng.vector(4.0)
                };
                (
                    d,
                    u_i,
                    u_j,
                    h(&mut rng),
                    h(&mut rng),
                    rng.range(0.1, 1.0),
                    rng.range(0.1, 1.0),
                )
            });
            let lane = |f: fn(&Case) -> f64| F64x4::from_fn(|l| f(&pairs[l]));
            let vectors = |f: fn(&Case) -> DVec3| V3::<F64x4>::from_fn(|l| f(&pairs[l]));
            let d0 = image.of_lanes(vectors(|p| p.0));
            let (h_i, h_j) = (lane(|p| p.3), lane(|p| p.4));
            let (d, point_j) =
                closest_core_points(d0, vectors(|p| p.1), h_i, vectors(|p| p.2), h_j);
            let dist2 = d.length_squared();
            let overlap = surfaces_overlap(dist2, lane(|p| p.5), lane(|p| p.6));
            for (l, &(d_l, u_i, u_j, h_i, h_j, r_i, r_j)) in pairs.iter().enumerate() {
                let d0_l = image.of(d_l);
                assert_eq!(d0.lane(l), d0_l);
                let (s, t) = closest_segment_params(d0_l, u_i, h_i, u_j, h_j);
                let d_scalar = d0_l + s * u_i - t * u_j;
                assert_eq!(
                    d.lane(l).to_array().map(f64::to_bits),
                    d_scalar.to_array().map(f64::to_bits)
                );
                assert_eq!(point_j.lane(l), t * u_j);
                let scalar = segment_contact(d0_l, u_i, h_i, r_i, u_j, h_j, r_j);
                assert_eq!(overlap.lane(l), scalar.is_some());
                if let Some(g) = scalar {
                    let lanes = contact_at_closest_points(
                        d.lane(l),
                        dist2.lane(l),
                        point_j.lane(l),
                        d0_l,
                        (r_i, r_j),
                        (u_i, u_j),
                    );
                    assert_eq!(lanes, g);
                }
            }
        }
    }

    /// Shifts by one box length exactly where a separation passes half of it, on periodic
    /// axes only (a non-periodic axis keeps any separation, even one longer than the box),
    /// and leaves exactly half a length as it is.
    #[test]
    fn minimum_image_shifts_periodic_axes_past_half_the_box() {
        let image = MinimumImage::new(DVec3::new(4.0, 2.0, 8.0), [true, false, true]);
        let d = image.of(DVec3::new(2.5, 7.0, -4.5));
        assert_eq!(d, DVec3::new(2.5 - 4.0, 7.0, -4.5 + 8.0));
        assert_eq!(
            image.of(DVec3::new(2.0, -7.0, -4.0)),
            DVec3::new(2.0, -7.0, -4.0)
        );
        let nan = image.of(DVec3::new(f64::NAN, 0.0, 0.0));
        assert!(nan.x.is_nan(), "a NaN stays NaN for the blow-up check");
    }

    #[test]
    fn segment_distance_cases() {
        let x = DVec3::X;
        let y = DVec3::Y;
        // Parallel, side by side at distance 0.3, overlapping in s: distance 0.3.
        let d = segment_distance(DVec3::new(0.2, 0.3, 0.0), x, 1.0, x, 1.0);
        assert!((d - 0.3).abs() < 1e-12);
        // Collinear, tips 0.5 apart.
        let d = segment_distance(DVec3::new(2.5, 0.0, 0.0), x, 1.0, x, 1.0);
        assert!((d - 0.5).abs() < 1e-12);
        // Crossing axes at distance 0.1 along z.
        let d = segment_distance(DVec3::new(0.0, 0.0, 0.1), x, 1.0, y, 1.0);
        assert!((d - 0.1).abs() < 1e-12);
        // T-configuration: tip of the second at 0.2 from the middle of the first.
        let d = segment_distance(DVec3::new(0.0, -1.2, 0.0), x, 1.0, y, 1.0);
        assert!((d - 0.2).abs() < 1e-12);
        // Points (spheres).
        let d = segment_distance(DVec3::new(0.3, 0.4, 0.0), x, 0.0, y, 0.0);
        assert!((d - 0.5).abs() < 1e-12);
    }

    /// Brute-force minimum over a fine grid of (s, t), to check the analytic closest points.
    fn brute_distance(d0: DVec3, u_i: DVec3, h_i: f64, u_j: DVec3, h_j: f64) -> f64 {
        let n = 400;
        let mut best = f64::INFINITY;
        for a in 0..=n {
            let s = -h_i + 2.0 * h_i * a as f64 / n as f64;
            for b in 0..=n {
                let t = -h_j + 2.0 * h_j * b as f64 / n as f64;
                best = best.min((d0 + s * u_i - t * u_j).length());
            }
        }
        best
    }

    #[test]
    fn closest_points_match_brute_force() {
        let cases = [
            (
                DVec3::new(0.1, 0.3, 0.0),
                DVec3::X,
                DVec3::new(0.6, 0.8, 0.0),
            ),
            (DVec3::new(0.0, 0.2, 0.1), DVec3::X, DVec3::X),
            (DVec3::new(0.5, 0.2, 0.1), DVec3::X, -DVec3::X),
            (DVec3::new(1.5, 0.0, 0.0), DVec3::X, DVec3::X),
            (DVec3::new(0.0, 0.0, 0.3), DVec3::X, DVec3::Y),
            (
                DVec3::new(0.3, -0.7, 0.2),
                DVec3::new(0.0, 0.6, 0.8),
                DVec3::new(0.8, 0.0, 0.6),
            ),
        ];
        for (d0, u_i, u_j) in cases {
            let (s, t) = closest_segment_params(d0, u_i, 0.5, u_j, 0.4);
            let d = (d0 + s * u_i - t * u_j).length();
            // The grid step is 1/400 of the segment length: the grid minimum lies above the
            // true one by at most that step squared order, well below 1e-3.
            let brute = brute_distance(d0, u_i, 0.5, u_j, 0.4);
            assert!(d <= brute + 1e-12, "{d} > {brute} for {d0} {u_i} {u_j}");
            assert!(brute - d < 1e-3, "{d} vs {brute}");
        }
    }

    #[test]
    fn parallel_overlap_uses_midpoint() {
        let (s, t) =
            closest_segment_params(DVec3::new(-0.3, 0.2, 0.0), DVec3::X, 0.5, DVec3::X, 0.5);
        // i spans [-0.8, 0.2] in j's frame: overlap [-0.5, 0.2], midpoint -0.15 (s = 0.15).
        assert!(
            (t + 0.15).abs() < 1e-15 && (s - 0.15).abs() < 1e-15,
            "{s} {t}"
        );
    }

    #[test]
    fn crossing_axes_normal_is_finite_and_oriented() {
        let n = contact_normal(
            DVec3::ZERO,
            0.0,
            0.1,
            DVec3::new(0.0, 0.0, 1e-30),
            DVec3::X,
            DVec3::Y,
        );
        assert_eq!(n, DVec3::Z);
        let n = contact_normal(
            DVec3::ZERO,
            0.0,
            0.1,
            DVec3::new(0.0, 0.0, -1e-30),
            DVec3::X,
            DVec3::Y,
        );
        assert_eq!(n, -DVec3::Z);
        let n = contact_normal(DVec3::ZERO, 0.0, 0.1, DVec3::ZERO, DVec3::X, DVec3::X);
        assert!((n.length() - 1.0).abs() < 1e-15 && n.dot(DVec3::X).abs() < 1e-15);
    }
}
