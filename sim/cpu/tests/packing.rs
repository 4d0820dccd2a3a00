//! Dense chute packings: runs without blow-up, bed stays above the wall.

mod common;

use chute_model::engine::Engine;
use chute_model::testing::dense_packing;
use common::*;

#[test]
fn dense_packing_runs() {
    for (zeta, friction) in [(1.0, false), (1.0, true), (3.0, true)] {
        let scene = dense_packing(400, zeta, friction, 3);
        let mut e = engine(&scene);
        let t = std::time::Instant::now();
        e.step(2000, true).expect("no blow-up");
        let s = e.state();
        println!(
            "zeta {zeta} friction {friction}: {:?}, contacts {}, builds {}, overlap {}",
            t.elapsed(),
            e.contacts().len(),
            e.neighbour_builds(),
            e.take_max_overlap()
        );
        assert!(s.positions.iter().all(|x| x.y > 0.0));
    }
}
