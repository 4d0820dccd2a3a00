//! Set-up: the slab base (the default) has the paper's count per area, rests on the wall
//! with centres spanning about one diameter, is cached and reproducible, and holds dropped
//! rods and spheres above the wall; the settled base is an overlap-free monolayer on the
//! wall at the requested coverage; inserted particles never overlap.

mod common;

use chute_model::engine::Engine;
use chute_model::geometry::{minimum_image, segment_distance};
use chute_model::scene::BaseSphere;
use chute_sim::config::{BaseKind, RunConfig};
use chute_sim::setup::{
    base_spheres, base_top, insert_particles, largest_base_overlap, scene_from,
};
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
        cfg.shape().radius,
        cfg.shape().core_length / 2.0,
        cfg.shape().length(),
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
                cfg.physics.box_size,
                cfg.physics.periodic,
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
    // The paper's box with the monolayer base kept as a named option.
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/table1/zeta-1.5.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("kind = \"slab\"", "kind = \"settled\"\ncoverage = 0.8");
    let cfg = RunConfig::parse("zeta-1.5.toml", &text, None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let base = base_spheres(&cfg, Some(dir.path())).unwrap();
    assert_eq!(base.len(), cfg.base.count);
    let area = cfg.physics.box_size.x * cfg.physics.box_size.z;
    let coverage = base.len() as f64 * std::f64::consts::PI * cfg.base.radius.powi(2) / area;
    // One sphere more or less moves the coverage by 0.3 %.
    assert!((coverage - 0.8).abs() < 0.005, "{coverage}");
    for (i, a) in base.iter().enumerate() {
        // Resting on the wall y = 0 and inside the periodic cell.
        assert_eq!(a.centre.y, a.radius);
        assert!((0.0..cfg.physics.box_size.x).contains(&a.centre.x));
        assert!((0.0..cfg.physics.box_size.z).contains(&a.centre.z));
        for b in &base[i + 1..] {
            let d = minimum_image(
                a.centre - b.centre,
                cfg.physics.box_size,
                cfg.physics.periodic,
            );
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
        let half = cfg.shape().core_length / 2.0;
        for (p, q) in state.positions.iter().zip(&state.orientations) {
            let u = *q * DVec3::X;
            assert!(
                p.y - half * u.y.abs() - cfg.shape().radius > top,
                "{rel}: {p}"
            );
            assert!((q.length() - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn insertion_of_100k_particles_is_fast() {
    // 10⁵ spheres of the paper's ζ = 1.01 size in a 40l × 40l cell, 64l high: their
    // settled layer (about 50l) does not fit the small scene's 32l.
    // The monolayer base: this test times the insertion, not the settling of a slab.
    let text = common::small_scene(1.01, 100_000, 40.0, 20.0, 10, "")
        .replace("32.0, 40]", "64.0, 40]")
        + "\n[base]\nkind = \"settled\"\n";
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

/// Settling compresses the contacts by a few sphere weights over k_n = 10³ m g / (2R): about
/// 0.4 % of a diameter on average, 1 % in the strongest force chains (measured on the
/// 16l × 16l box: 0.9 % between spheres, 1.1 % against the wall). The tolerance is twice that.
const SLAB_OVERLAP_TOLERANCE: f64 = 0.02;

/// Largest overlap between two base spheres and against the wall, in diameters.
fn slab_overlaps(cfg: &RunConfig, base: &[BaseSphere]) -> (f64, f64) {
    let d = 2.0 * cfg.base.radius;
    let pair = largest_base_overlap(base, cfg.base.radius, &cfg.physics).max(0.0);
    let wall = base
        .iter()
        .map(|b| b.radius - b.centre.y)
        .fold(f64::NEG_INFINITY, f64::max);
    (pair / d, wall / d)
}

/// A slab base of `cell`·l × `cell`·l from a scene without a base section, built without
/// the cache; returns it with the seconds it took.
fn slab(cell: f64, base_lines: &str) -> (RunConfig, Vec<BaseSphere>, f64) {
    let text = common::small_scene(1.5, 32, cell, 20.0, 10, "") + base_lines;
    let cfg = RunConfig::parse("slab.toml", &text, None).unwrap();
    assert_eq!(
        cfg.base.kind,
        BaseKind::Slab,
        "the default base is the slab"
    );
    let started = std::time::Instant::now();
    let base = base_spheres(&cfg, None).unwrap();
    (cfg, base, started.elapsed().as_secs_f64())
}

#[test]
fn slab_base_of_the_paper_box_is_rough_and_reproducible() {
    let (cfg, base, seconds) = slab(16.0, "");
    // The paper's N_b = 385 in 16l × 16l (model.md §2).
    assert_eq!(cfg.base.count, 385);
    assert_eq!(base.len(), 385);
    let (pair, wall) = slab_overlaps(&cfg, &base);
    assert!(pair < SLAB_OVERLAP_TOLERANCE, "spheres overlap by {pair} d");
    assert!(
        wall < SLAB_OVERLAP_TOLERANCE,
        "a sphere is {wall} d into the wall"
    );
    let d = 2.0 * cfg.base.radius;
    let (lo, hi) = base.iter().fold((f64::INFINITY, 0.0f64), |(a, b), s| {
        (a.min(s.centre.y), b.max(s.centre.y))
    });
    // model.md §2: the kept centres span about one diameter (measured 0.90 d).
    let span = (hi - lo) / d;
    assert!((0.5..1.5).contains(&span), "height span {span} d");
    for s in &base {
        assert!((0.0..cfg.physics.box_size.x).contains(&s.centre.x));
        assert!((0.0..cfg.physics.box_size.z).contains(&s.centre.z));
    }
    // Measured 8 s on two shared cores; a minute means the settling has stalled.
    assert!(seconds < 60.0, "the 16l × 16l slab took {seconds} s");
    // The cache gives the same base, bit for bit, and so does a fresh settling.
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(base_spheres(&cfg, Some(dir.path())).unwrap(), base);
    assert_eq!(base_spheres(&cfg, Some(dir.path())).unwrap(), base);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn slab_base_of_the_default_box_settles_in_seconds() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/default.toml");
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.contains("kind = \"slab\""));
    let cfg = RunConfig::parse("default.toml", &text, None).unwrap();
    let started = std::time::Instant::now();
    let base = base_spheres(&cfg, None).unwrap();
    let seconds = started.elapsed().as_secs_f64();
    // 1.504 spheres per (2R)² on 6l × 6l = 36 (2R)².
    assert_eq!(base.len(), 54);
    let (pair, wall) = slab_overlaps(&cfg, &base);
    assert!(pair < SLAB_OVERLAP_TOLERANCE && wall < SLAB_OVERLAP_TOLERANCE);
    // Measured 0.1–0.2 s for the 3l × 3l box (14 spheres), 1.5 s for 150 spheres.
    assert!(seconds < 5.0, "the default box's slab took {seconds} s");
}

#[test]
fn slab_cut_height_keeps_the_centres_below_it() {
    // l = 0.125, so a cut at 0.125 is one diameter above the wall.
    let (cfg, base, _) = slab(4.0, "\n[base]\ncut_height = 0.125\n");
    assert_eq!(cfg.base.cut_height, Some(0.125));
    assert!(base.iter().all(|b| b.centre.y < 0.125));
    // Below one diameter lie the wall layer and some of the next: more than a sparse
    // monolayer, fewer than the default 1.504 per (2R)² (which reach 1.3–1.4 d).
    let per_area = base.len() as f64 / 16.0;
    assert!(
        (0.6..1.504).contains(&per_area),
        "{per_area} spheres per (2R)²"
    );
    // The cache, which cannot check a count fixed in advance, gives the same base.
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(base_spheres(&cfg, Some(dir.path())).unwrap(), base);
    assert_eq!(base_spheres(&cfg, Some(dir.path())).unwrap(), base);
}

#[test]
fn slab_keys_are_checked_by_name() {
    let cases = [
        ("kind = \"slab\"\ncount = 10", "base.count"),
        ("kind = \"slab\"\ncoverage = 0.5", "base.coverage"),
        ("cut_height = 0.01", "base.cut_height"),
        ("cut_height = 1.0", "base.cut_height"),
        ("kind = \"settled\"\ncut_height = 0.1", "base.cut_height"),
    ];
    for (lines, key) in cases {
        let text = common::small_scene(1.5, 32, 4.0, 20.0, 10, "") + "\n[base]\n" + lines;
        let err = RunConfig::parse("bad.toml", &text, None).unwrap_err();
        assert!(err.to_string().contains(key), "{lines}: {err}");
    }
}

/// Drops `count` particles of aspect ratio ζ onto the slab base of a 4l × 4l cell under
/// vertical gravity and returns the lowest core end seen, in units of r above the wall.
fn lowest_end_after_drop(zeta: f64, count: usize) -> f64 {
    let text = common::small_scene(zeta, count, 4.0, 0.0, 10, "");
    let cfg = RunConfig::parse("drop.toml", &text, None).unwrap();
    let base = base_spheres(&cfg, None).unwrap();
    let initial = insert_particles(&cfg, &base);
    let scene = scene_from(&cfg, base, initial).unwrap();
    let mut engine = chute_cpu::CpuEngine::new(&scene).unwrap();
    let (r, half) = (cfg.shape().radius, cfg.shape().core_length / 2.0);
    // The layer falls its own height (a few l) in well under two time units.
    let chunk = 200;
    let chunks = (2.0 / cfg.physics.dt / chunk as f64) as u64;
    let mut lowest = f64::INFINITY;
    for _ in 0..chunks {
        engine.step(chunk, false).unwrap();
        let state = engine.state();
        for (p, q) in state.positions.iter().zip(&state.orientations) {
            assert!(p.y > 0.0, "ζ = {zeta}: a centre leaked below the wall: {p}");
            let u = *q * DVec3::X;
            lowest = lowest.min((p.y - half * u.y.abs()) / r);
        }
    }
    lowest
}

#[test]
fn rods_and_spheres_dropped_on_the_slab_stay_above_the_wall() {
    // ζ = 3 rods (r = l/6) slip through gaps far smaller than spheres do (model.md §2): whatever
    // reaches the wall must rest on it, its core end about r above it (overlap below r/2),
    // and no centre may pass below it.
    for zeta in [3.0, 1.0] {
        let lowest = lowest_end_after_drop(zeta, 64);
        assert!(
            lowest > 0.5,
            "ζ = {zeta}: a core end came {lowest} r from the wall"
        );
        eprintln!("ζ = {zeta}: lowest core end {lowest:.3} r above the wall");
    }
}
