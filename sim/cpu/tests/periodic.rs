//! Contacts across the periodic seams equal the same contacts in the interior.

mod common;

use chute_model::engine::{ContactRecord, Engine};
use chute_model::testing::{free_scene, paper_law, paper_shape, Placement, PAPER_LENGTH};
use common::*;
use glam::DVec3;

const SIDE: f64 = 8.0 * PAPER_LENGTH;

/// Contacts after one step of two touching ζ = 3 rods (friction on) whose first centre is
/// `at`, in a box periodic in x and z.
fn pair_at(at: DVec3) -> Vec<ContactRecord> {
    let shape = paper_shape(3.0);
    let r = shape.radius;
    let (u_a, u_b) = (DVec3::new(1.0, 0.3, 0.2), DVec3::new(0.2, 0.1, 1.0));
    let dir = DVec3::new(0.3, 0.1, 1.0).normalize();
    let offset = (touching_distance(&shape, u_a, &shape, u_b, dir) - 0.01 * r) * dir;
    let a = Placement::at(at, u_a)
        .moving(DVec3::new(0.1, 0.0, -0.05))
        .spinning(DVec3::new(0.0, 1.0, 2.0));
    let mut b = Placement::at(at + offset, u_b);
    b.velocity = DVec3::new(-0.1, 0.02, -0.15);
    for k in [0, 2] {
        b.position[k] = b.position[k].rem_euclid(SIDE);
    }
    let mut scene = free_scene(
        vec![shape.clone()],
        &[(0, a), (0, b)],
        paper_law(shape.mass(), 0.88, 0.5),
        SIDE,
    );
    scene.physics.periodic = [true, false, true];
    let mut e = engine(&scene);
    e.step(20, true).expect("step");
    e.contacts()
}

#[test]
fn seam_contacts_equal_interior_contacts() {
    let interior = pair_at(DVec3::new(0.5 * SIDE, 0.5, 0.5 * SIDE));
    assert_eq!(interior.len(), 1);
    let f = interior[0].force;
    for at in [
        DVec3::new(SIDE - 0.01 * PAPER_LENGTH, 0.5, 0.5 * SIDE), // across x
        DVec3::new(0.5 * SIDE, 0.5, SIDE - 0.02 * PAPER_LENGTH), // across z
        DVec3::new(SIDE - 1e-3 * PAPER_LENGTH, 0.5, SIDE - 0.02 * PAPER_LENGTH), // a corner
        DVec3::new(0.0, 0.5, 0.0),                               // exactly on both seams
        DVec3::new(SIDE, 0.5, SIDE),                             // on the far seams: wraps to 0
    ] {
        let c = pair_at(at);
        assert_eq!(c.len(), 1, "at {at}");
        // Same relative geometry: the same force to round-off of the wrapped coordinates
        // (~1e-16 SIDE over an overlap of ~1e-2 r, amplified over 20 steps): 1e-9.
        assert!(
            (c[0].force - f).length() < 1e-9 * f.length(),
            "at {at}: {} vs {f}",
            c[0].force
        );
        // The contact point is the interior one shifted by the same offset (modulo L).
        let shift = c[0].point - interior[0].point - (at - DVec3::new(0.5 * SIDE, 0.5, 0.5 * SIDE));
        for k in [0, 2] {
            let wrapped = shift[k] - SIDE * (shift[k] / SIDE).round();
            assert!(
                wrapped.abs() < 1e-12,
                "at {at}: point {} vs {}",
                c[0].point,
                interior[0].point
            );
        }
    }
}
