//! f64 reference geometry of spherocylinder contacts (model.md §3).
//!
//! A core segment is `x + s u`, `s ∈ [−h, h]` with half-length `h = L_c/2` (`h = 0` for a
//! sphere, a base sphere or a wall contact point). Everything is expressed relative to
//! particle i: `d0 = x_i − x_j` is the minimum-image separation of the two centres, so the
//! same functions serve interior and periodic-seam pairs.

use glam::DVec3;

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
        /// One axis: shifted by one length when beyond half of it.
        #[inline(always)]
        fn axis(d: f64, length: f64, half: f64) -> f64 {
            if d > half {
                d - length
            } else if d < -half {
                d + length
            } else {
                d
            }
        }
        DVec3::new(
            axis(d.x, self.length.x, self.half.x),
            axis(d.y, self.length.y, self.half.y),
            axis(d.z, self.length.z, self.half.z),
        )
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
    let b = u_i.dot(u_j);
    let di = u_i.dot(d0);
    let dj = u_j.dot(d0);
    let sin2 = 1.0 - b * b;
    let s = if sin2 > PARALLEL_SIN2 {
        ((b * dj - di) / sin2).clamp(-h_i, h_i)
    } else {
        // Segment j projected on i's axis occupies [−di − h_j, −di + h_j].
        let lo = (-di - h_j).max(-h_i);
        let hi = (-di + h_j).min(h_i);
        if lo <= hi {
            0.5 * (lo + hi)
        } else {
            (-di).clamp(-h_i, h_i)
        }
    };
    let t = (dj + b * s).clamp(-h_j, h_j);
    let s = if sin2 > PARALLEL_SIN2 {
        (b * t - di).clamp(-h_i, h_i)
    } else {
        s
    };
    (s, t)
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
    let (s, t) = closest_segment_params(d0, u_i, h_i, u_j, h_j);
    let d = d0 + s * u_i - t * u_j;
    contact_of_closest_points(d, t * u_j, d0, r_i, r_j, u_i, u_j)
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
    let radius_sum = r_i + r_j;
    let dist2 = d.length_squared();
    if dist2 >= radius_sum * radius_sum {
        return None;
    }
    let dist = dist2.sqrt();
    let normal = contact_normal(d, dist, radius_sum, d0, u_i, u_j);
    let overlap = radius_sum - dist;
    let lever_j = point_j + (r_j - 0.5 * overlap) * normal;
    Some(ContactGeometry {
        normal,
        overlap,
        lever_i: lever_j - d0,
        lever_j,
    })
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
