//! The shared dense packings run on the CPU engine for every effect combination.

mod common;

use chute_model::engine::Engine;
use chute_model::testing::dense_packing;
use common::*;

#[test]
fn dense_packings_run_for_every_effect_combination() {
    for (zeta, friction) in [(1.0, false), (1.0, true), (3.0, false), (3.0, true)] {
        let scene = dense_packing(300, zeta, friction, 3);
        let mut e = engine(&scene);
        e.step(2000, true).expect("no blow-up");
        let s = e.state();
        // Gravity only accelerates the packing at first: all particles are above the base
        // and the overlaps of the first landings are small (below 1% of r).
        assert!(s.positions.iter().all(|x| x.y > 0.0));
        assert!(e.take_max_overlap() < 0.01);
        assert_eq!(s.springs.is_empty(), !friction || e.contacts().is_empty());
    }
}
