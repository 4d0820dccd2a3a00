//! What every contact of a force evaluation shares: the [`Context`] the kernels read, the
//! force of one contact from its geometry ([`contact_force_on`], through the contact law
//! of `chute_model::contact`), its spring slot, and the largest overlap ([`MaxOverlap`]).

use glam::DVec3;

use chute_model::contact::{contact_force, ContactLaw};
use chute_model::geometry::{ContactGeometry, MinimumImage};
use chute_model::scene::{BaseSphere, Scene};

use crate::neighbours::NeighbourList;
use crate::particles::{Body, Kinds, Spin};

/// Largest overlap ratio δ / min(r_i, r_j) of a set of contacts, with its particle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaxOverlap {
    /// δ / min(r_i, r_j).
    pub ratio: f64,
    /// Flowing particle of that contact.
    pub particle: u32,
    /// Partner code of that contact.
    pub partner: u32,
}

impl MaxOverlap {
    /// No contact.
    pub const NONE: MaxOverlap = MaxOverlap {
        ratio: 0.0,
        particle: 0,
        partner: 0,
    };
    /// The larger of two (ties: the smaller particle index, for determinism).
    pub fn max(self, other: MaxOverlap) -> MaxOverlap {
        if other.ratio > self.ratio || (other.ratio == self.ratio && other.particle < self.particle)
        {
            other
        } else {
            self
        }
    }
    /// Offers the overlap `overlap` of a contact whose smaller radius is `radius`: the
    /// ratio δ/r is divided out only when it can exceed the current largest (δ above
    /// ratio·r less a margin of 1e-12 relative, far above the rounding of that product),
    /// so the result is that of dividing for every contact, without a division per pair.
    #[inline]
    pub fn offer(&mut self, overlap: f64, radius: f64, particle: u32, partner: u32) {
        if overlap < self.ratio * radius * (1.0 - 1e-12) {
            return;
        }
        let ratio = overlap / radius;
        if ratio > self.ratio {
            *self = MaxOverlap {
                ratio,
                particle,
                partner,
            };
        }
    }
}

/// What the force kernels read.
pub struct Context<'a> {
    /// Bodies at the new positions, half-step velocities.
    pub bodies: &'a [Body],
    /// Their orientations (read for the rods' axes).
    pub spins: &'a [Spin],
    /// Particle properties.
    pub kinds: Kinds<'a>,
    /// Contact law (held by value, so that its constants can stay in registers across
    /// the pair loop).
    pub law: ContactLaw,
    /// Reduced mass m_a m_b / (m_a + m_b) of each pair of species, row-major.
    pub reduced_masses: &'a [f64],
    /// Base spheres.
    pub base: &'a [BaseSphere],
    /// Neighbour lists.
    pub list: &'a NeighbourList,
    /// Box size.
    pub box_size: DVec3,
    /// Periodic axes.
    pub periodic: [bool; 3],
    /// The minimum-image convention of that box.
    pub image: MinimumImage,
    /// Time over which springs stretch in a step (Δt); `None` for the evaluation that
    /// starts a run, which reads the springs of the state without changing them.
    pub spring_dt: Option<f64>,
}

impl<'a> Context<'a> {
    /// The context of one evaluation of `scene`: its law, base and box, with these bodies,
    /// kinds, reduced masses and lists.
    pub fn new(
        scene: &'a Scene,
        bodies: &'a [Body],
        spins: &'a [Spin],
        kinds: Kinds<'a>,
        reduced_masses: &'a [f64],
        list: &'a NeighbourList,
        spring_dt: Option<f64>,
    ) -> Context<'a> {
        let physics = &scene.physics;
        Context {
            bodies,
            spins,
            kinds,
            law: physics.contact.clone(),
            reduced_masses,
            base: &scene.base,
            list,
            box_size: physics.box_size,
            periodic: physics.periodic,
            image: MinimumImage::new(physics.box_size, physics.periodic),
            spring_dt,
        }
    }
}

/// The spring a contact updates: the stored one during a step; at the start of a run a
/// copy (`start_copy`), so that loading a state leaves its springs exactly as they were.
#[inline]
fn spring_slot<'s, const FRICTION: bool>(
    springs: &'s mut [DVec3],
    k: usize,
    start_copy: &'s mut DVec3,
    stretch: bool,
) -> Option<&'s mut DVec3> {
    if !FRICTION {
        None
    } else if stretch {
        Some(&mut springs[k])
    } else {
        *start_copy = springs[k];
        Some(start_copy)
    }
}

/// The force on `a` of one contact of geometry `g`: the relative velocity of the two
/// surfaces at the contact point (the partner's is zero when it is fixed: a base sphere or
/// the wall), the contact's spring slot `k` of `springs`, and the contact law
/// (model.md §3) for the reduced mass `reduced_mass`. Pairs, base spheres and the wall
/// all come through here.
#[inline(always)]
pub fn contact_force_on<const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
    ctx: &Context,
    a: &Body,
    partner: Option<&Body>,
    g: &ContactGeometry,
    reduced_mass: f64,
    springs: &mut [DVec3],
    k: usize,
) -> DVec3 {
    let mut v_rel = match partner {
        Some(b) => a.v - b.v,
        None => a.v,
    };
    if ROTATION {
        v_rel += match partner {
            Some(b) => a.w.cross(g.lever_i) - b.w.cross(g.lever_j),
            None => a.w.cross(g.lever_i),
        };
    }
    let mut start_copy = DVec3::ZERO;
    let xi = spring_slot::<FRICTION>(springs, k, &mut start_copy, ctx.spring_dt.is_some());
    contact_force(
        &ctx.law,
        g.normal,
        g.overlap,
        v_rel,
        reduced_mass,
        ctx.spring_dt.unwrap_or(0.0),
        DAMPING,
        xi,
    )
}
