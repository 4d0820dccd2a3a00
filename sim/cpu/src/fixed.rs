//! The fixed contacts: a particle's contacts with the base spheres of its list entries and
//! with the flat wall (one per core end), computed by the gather of that particle, which
//! owns their springs and records.

use glam::DVec3;

use chute_formats::Partner;
use chute_model::geometry::{segment_sphere_contact, wall_contact, ContactGeometry};

use crate::contact::{contact_force_on, Context, MaxOverlap};
use crate::particles::{end_offsets, Body, Props, Spin};

/// A contact with a fixed partner (a base sphere, the wall), kept for the contact records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touch {
    /// Force on the particle.
    pub force: DVec3,
    /// Lever arm of the contact point from the particle's centre.
    pub lever: DVec3,
}

/// The sums of a particle's gather that its fixed contacts add to (`fixed`: the base and
/// wall share, for the base traction, when it is summed).
pub struct Sums<'a> {
    /// The particle's total force.
    pub force: &'a mut DVec3,
    /// Its total torque.
    pub torque: &'a mut DVec3,
    /// Its base and wall share, when the base traction is summed.
    pub fixed: Option<&'a mut DVec3>,
}

impl Sums<'_> {
    /// Adds the force `f` of a fixed partner acting at `lever` from the centre.
    #[inline(always)]
    fn add<const ROTATION: bool>(&mut self, f: DVec3, lever: DVec3) {
        *self.force += f;
        if let Some(fixed) = self.fixed.as_deref_mut() {
            *fixed += f;
        }
        if ROTATION {
            *self.torque += lever.cross(f);
        }
    }
}

/// One contact of particle i (`body`) with a fixed partner (a base sphere, the wall),
/// `contact` its geometry when they touch; `partner` is (the partner, the smaller radius
/// of the two). Adds the force to `sums`, offers the overlap to `worst`, keeps the contact in
/// `record[k]` (when recording) and clears spring `k` when they no longer touch.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fixed_contact<const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
    ctx: &Context,
    i: usize,
    body: &Body,
    contact: Option<ContactGeometry>,
    (partner, smaller_radius): (Partner, f64),
    springs: &mut [DVec3],
    record: &mut [Option<Touch>],
    k: usize,
    sums: &mut Sums,
    worst: &mut MaxOverlap,
) {
    let mass = ctx.kinds.props(i).mass;
    // Most particles touch neither: the partner code is made only for a contact.
    let touch = if let Some(g) = contact {
        let f =
            contact_force_on::<FRICTION, ROTATION, DAMPING>(ctx, body, None, &g, mass, springs, k);
        sums.add::<ROTATION>(f, g.lever_i);
        worst.offer(g.overlap, smaller_radius, i as u32, partner.encode());
        Some(Touch {
            force: f,
            lever: g.lever_i,
        })
    } else {
        None
    };
    match touch {
        None => clear_fixed_contact::<FRICTION>(springs, record, k),
        Some(_) if !record.is_empty() => record[k] = touch,
        Some(_) => {}
    }
}

/// Fixed contact `k` out of touch: its spring (with friction) zero, its record (when
/// recording) empty.
#[inline(always)]
fn clear_fixed_contact<const FRICTION: bool>(
    springs: &mut [DVec3],
    record: &mut [Option<Touch>],
    k: usize,
) {
    if FRICTION && springs[k] != DVec3::ZERO {
        springs[k] = DVec3::ZERO;
    }
    if !record.is_empty() {
        record[k] = None;
    }
}

/// Whether a particle whose centre stands `height` above the wall is out of its reach
/// with both core ends: above twice its reach h + r, so that the rounding of
/// [`wall_contact`]'s height (a few ulps of the coordinates) cannot put an end within r.
/// Most particles of a bed are: they skip the end points and the two wall tests.
#[inline(always)]
fn clear_of_wall(height: f64, p: &Props) -> bool {
    height > 2.0 * (p.half_core + p.radius)
}

/// The contacts of particle i (`body`) with the base spheres of its list entries
/// `base_pairs`, added pair by pair to `sums`; `springs` and `record` (when not empty)
/// are those pairs' springs and records, `worst` receives the largest overlap.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn base_forces<
    const RODS: bool,
    const FRICTION: bool,
    const ROTATION: bool,
    const DAMPING: bool,
>(
    ctx: &Context,
    i: usize,
    (body, spin): (&Body, &Spin),
    base_pairs: &[[u32; 2]],
    springs: &mut [DVec3],
    record: &mut [Option<Touch>],
    mut sums: Sums,
    worst: &mut MaxOverlap,
) {
    let p = ctx.kinds.props(i);
    for (k, &[_, bi]) in base_pairs.iter().enumerate() {
        let sphere = &ctx.base[bi as usize];
        let d0 = ctx.image.of(body.x - sphere.centre);
        let h = if RODS { p.half_core } else { 0.0 };
        let contact = segment_sphere_contact(d0, spin.u, h, p.radius, sphere.radius);
        let partner = Partner::Base(bi);
        let smaller = p.radius.min(sphere.radius);
        fixed_contact::<FRICTION, ROTATION, DAMPING>(
            ctx,
            i,
            body,
            contact,
            (partner, smaller),
            springs,
            record,
            k,
            &mut sums,
            worst,
        );
    }
}

/// The flat wall's contacts with particle i (`body`), one per core end, added end by end
/// to `sums`; `springs` are its two wall springs (empty without friction), `record` (when
/// not empty) receives each end's contact, `worst` the largest overlap.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn wall_forces<
    const RODS: bool,
    const FRICTION: bool,
    const ROTATION: bool,
    const DAMPING: bool,
>(
    ctx: &Context,
    i: usize,
    (body, spin): (&Body, &Spin),
    wall_y: f64,
    springs: &mut [DVec3],
    record: &mut [Option<Touch>],
    mut sums: Sums,
    worst: &mut MaxOverlap,
) {
    let p = &ctx.kinds.props_in::<RODS>(i);
    let (ends, count) = end_offsets(spin, p);
    if clear_of_wall(body.x.y - wall_y, p) {
        for e in 0..count {
            clear_fixed_contact::<FRICTION>(springs, record, e);
        }
        return;
    }
    for (e, &end) in ends[..count].iter().enumerate() {
        let contact = wall_contact(body.x.y, end, p.radius, wall_y);
        let partner = Partner::Wall(e as u8);
        fixed_contact::<FRICTION, ROTATION, DAMPING>(
            ctx,
            i,
            body,
            contact,
            (partner, p.radius),
            springs,
            record,
            e,
            &mut sums,
            worst,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particles::testing::rod_and_sphere;
    use chute_formats::rng::SplitMix64;
    use chute_model::random::RandomGeometry;

    /// Wherever `clear_of_wall` lets a particle skip the wall, neither core end touches it,
    /// also far from the origin (a wall at y = ±1e6, where an ulp of the height is 1e-10)
    /// and just past the skip height; just below the reach the lowest end does touch.
    #[test]
    fn particles_clear_of_the_wall_touch_it_with_neither_end() {
        let mut rng = SplitMix64::new(11);
        for p in rod_and_sphere() {
            let reach = p.half_core + p.radius;
            for wall_y in [0.0, 1e6, -1e6, 0.3] {
                for _ in 0..2_000 {
                    let u = rng.orientation() * DVec3::X;
                    let spin = Spin {
                        u,
                        ..Spin::default()
                    };
                    let (ends, count) = end_offsets(&spin, &p);
                    let skip = wall_y + 2.0 * reach;
                    for y in [skip.next_up(), skip + rng.range(0.0, 1.0)] {
                        if !clear_of_wall(y - wall_y, &p) {
                            continue;
                        }
                        for &end in &ends[..count] {
                            assert!(wall_contact(y, end, p.radius, wall_y).is_none());
                        }
                    }
                    let lowest = ends[..count]
                        .iter()
                        .map(|e| e.y)
                        .fold(f64::INFINITY, f64::min);
                    let y = wall_y + 0.99 * p.radius - lowest;
                    assert!(!clear_of_wall(y - wall_y, &p));
                    assert!(ends[..count]
                        .iter()
                        .any(|&e| wall_contact(y, e, p.radius, wall_y).is_some()));
                }
            }
        }
    }
}
