//! Set-up: the settled base is an overlap-free monolayer on the wall at the requested
//! coverage, cached and reproducible; inserted particles never overlap.

mod common;

use chute_sim::config::RunConfig;
use chute_sim::setup::{base_spheres, base_top, insert_particles, minimum_image, segment_distance};
use glam::DVec3;

fn scene_file(rel: &str) -> RunConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenes")
        .join(rel);
    let text = std::fs::read_to_string(&path).unwrap();
    RunConfig::parse(&path.display().to_string(), &text, None).unwrap()
}

/// Smallest surface gap between any two particles, with a sort along y so that only pairs
/// closer than one length in y are compared (exact: farther pairs cannot touch).
fn smallest_gap(cfg: &RunConfig, state: &chute_sim::state::State) -> f64 {
    let (r, half, l) = (
        cfg.shape.radius,
        cfg.shape.core_length / 2.0,
        cfg.shape.length(),
    );
    let mut order: Vec<usize> = (0..state.positions.len()).collect();
    order.sort_by(|&a, &b| state.positions[a].y.total_cmp(&state.positions[b].y));
    let mut gap = f64::INFINITY;
    for (k, &a) in order.iter().enumerate() {
        for &b in &order[k + 1..] {
            if state.positions[b].y - state.positions[a].y > l {
                break;
            }
            let d = minimum_image(
                state.positions[a] - state.positions[b],
                cfg.box_size,
                [true, false, true],
            );
            let ua = state.orientations[a] * DVec3::X;
            let ub = state.orientations[b] * DVec3::X;
            gap = gap.min(segment_distance(d, ua, half, ub, half) - 2.0 * r);
        }
    }
    gap
}

#[test]
fn settled_base_is_an_overlap_free_monolayer() {
    let cfg = scene_file("table1/zeta-1.5.toml");
    let dir = tempfile::tempdir().unwrap();
    let base = base_spheres(&cfg, Some(dir.path())).unwrap();
    assert_eq!(base.len(), cfg.base.count);
    let area = cfg.box_size.x * cfg.box_size.z;
    let coverage = base.len() as f64 * std::f64::consts::PI * cfg.base.radius.powi(2) / area;
    // One sphere more or less moves the coverage by 0.3 %.
    assert!((coverage - 0.8).abs() < 0.005, "{coverage}");
    for (i, a) in base.iter().enumerate() {
        // Resting on the wall y = 0 and inside the periodic cell.
        assert_eq!(a.centre.y, a.radius);
        assert!((0.0..cfg.box_size.x).contains(&a.centre.x));
        assert!((0.0..cfg.box_size.z).contains(&a.centre.z));
        for b in &base[i + 1..] {
            let d = minimum_image(a.centre - b.centre, cfg.box_size, [true, false, true]);
            // The relaxation stops at overlaps below 1e-6 R.
            assert!(d.length() > 2.0 * a.radius * (1.0 - 1e-6), "overlap {d}");
        }
    }
    // The cache gives the same base, bit for bit, and so does a fresh relaxation.
    let cached = base_spheres(&cfg, Some(dir.path())).unwrap();
    assert_eq!(cached, base);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    assert_eq!(base_spheres(&cfg, None).unwrap(), base);
}

#[test]
fn random_base_has_its_count() {
    let text = common::small_scene(1.0, 32, 4.0, 20.0, 10, "")
        + "\n[base]\nkind = \"random\"\ncount = 24\nseed = 11\n";
    let cfg = RunConfig::parse("random.toml", &text, None).unwrap();
    let base = base_spheres(&cfg, None).unwrap();
    assert_eq!(base.len(), 24);
    assert!(base.iter().all(|b| b.centre.y == b.radius));
}

#[test]
fn insertion_leaves_no_overlaps() {
    for rel in [
        "reduced/zeta-1.01.toml",
        "reduced/zeta-3.0.toml",
        "table1/zeta-1.5.toml",
    ] {
        let cfg = scene_file(rel);
        let base = base_spheres(&cfg, None).unwrap();
        let state = insert_particles(&cfg, &base);
        assert_eq!(state.positions.len(), cfg.count);
        let gap = smallest_gap(&cfg, &state);
        // Insertion keeps a clearance of 2 % of the diameter.
        assert!(gap > 0.0, "{rel}: particles overlap by {}", -gap);
        // Every particle is clear of the base: its lowest point is above the base top.
        let top = base_top(&base);
        let half = cfg.shape.core_length / 2.0;
        for (p, q) in state.positions.iter().zip(&state.orientations) {
            let u = *q * DVec3::X;
            assert!(
                p.y - half * u.y.abs() - cfg.shape.radius > top,
                "{rel}: {p}"
            );
            assert!((q.length() - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn insertion_of_100k_particles_is_fast() {
    // 10⁵ spheres of the paper's ζ = 1.01 size in a 40l × 40l cell.
    let text = common::small_scene(1.01, 100_000, 40.0, 20.0, 10, "");
    let cfg = RunConfig::parse("big.toml", &text, None).unwrap();
    let base = base_spheres(&cfg, None).unwrap();
    let started = std::time::Instant::now();
    let state = insert_particles(&cfg, &base);
    let seconds = started.elapsed().as_secs_f64();
    assert_eq!(state.positions.len(), 100_000);
    assert!(smallest_gap(&cfg, &state) > 0.0);
    // A cell grid makes this O(N): about a second in release; a quadratic search would
    // take minutes.
    assert!(seconds < 30.0, "insertion took {seconds} s");
}
