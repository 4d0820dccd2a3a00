//! Throughput of the coarse-graining on paper-size frames (37,632 rods of ζ = 3, and as many
//! near-spheres of ζ = 1.01, 150,000 contacts each): where the time of one frame pair goes
//! (particles, contacts and the T^k_direct pass, width by width, on one thread), the same
//! for 1, 6 and 20 widths together, and whole profile runs against the time of reading the
//! file (T^k_direct summed in the first pass, and in a second pass). Prints medians; run with `cargo bench -p chute-cg --bench throughput`
//! (CHUTE_CG_BENCH_FRAMES sets the file's frame count, default 6; CHUTE_CG_BENCH_REPEATS
//! the timed repeats, default 5; CHUTE_CG_BENCH_BEDS=rods or spheres one bed only;
//! CHUTE_CG_BENCH_FILE=archive.mcap times reading that file and profiling it at the six
//! widths with T^k_direct, once each, instead).

use std::time::Instant;

use chute_cg::accumulate::Accumulator;
use chute_cg::grid_kernel::GridKernel;
use chute_cg::mass::mass_elements;
use chute_cg::synthetic::SyntheticBed;
use chute_cg::{FixedConvention, FramePair, Grid, GridSpec, Kernel, Params, Profiler, SceneInfo};
use chute_formats::{TimeWindow, TrajectoryReader, TrajectoryWriter, WriterOptions};
use glam::DVec3;

/// Median seconds per call of `f` over `repeats` calls after one warm-up call.
fn median_seconds(repeats: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut times: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

fn env_or(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The width sets: 1, the 6 (0.002 … 0.1) and 20 spaced geometrically over the same
/// range.
fn width_sets() -> Vec<(&'static str, Vec<f64>)> {
    let twenty = (0..20)
        .map(|k| {
            let w = 0.002 * 50f64.powf(k as f64 / 19.0);
            (w * 1e6).round() / 1e6
        })
        .collect();
    vec![
        ("1 width  ", vec![0.01]),
        ("6 widths ", vec![0.002, 0.005, 0.01, 0.02, 0.05, 0.1]),
        ("20 widths", twenty),
    ]
}

/// The accumulator of `widths` on the scene's default grids (spacing w/2).
fn accumulator(scene: &SceneInfo, widths: &[f64]) -> Accumulator {
    let kernels: Vec<GridKernel> = widths
        .iter()
        .map(|&w| {
            let grid = Grid::resolve(&GridSpec::default(), 0.0, scene.box_size.y, w).expect("grid");
            GridKernel::new(Kernel::new(w, 3.0, scene.area), grid)
        })
        .collect();
    Accumulator {
        scene: scene.clone(),
        order_grid: kernels[0].grid,
        level_rise: kernels
            .iter()
            .map(|k| k.kernel.level_rise())
            .fold(0.0, f64::max),
        kernels,
        elements: mass_elements(chute_cg::MassModel::Point),
        fixed: FixedConvention::FlowingCentre,
        orientation_bins: 36,
    }
}

/// Median milliseconds of the particles, the contacts and the T^k_direct pass of one frame
/// pair for the widths of `acc`.
fn parts_ms(acc: &Accumulator, pair: &FramePair, repeats: usize) -> [f64; 3] {
    let contacts = pair.contacts.as_ref().expect("contacts");
    let mut sums = acc.zero_sums();
    let mut histogram = vec![0.0; 36];
    let particles = median_seconds(repeats, || {
        acc.add_particles(&pair.particles, &mut sums, &mut histogram, &mut [])
    });
    let mut contact_sums = acc.zero_contact_sums();
    let contact = median_seconds(repeats, || {
        acc.add_contacts(&pair.particles, contacts, &mut contact_sums, "bench")
            .expect("contacts")
    });
    // A uniform velocity field: the cost does not depend on its values.
    let velocity: Vec<Vec<Option<DVec3>>> =
        acc.grids().map(|g| vec![Some(DVec3::X); g.count]).collect();
    let mut direct = acc.zero_direct_sums();
    let direct_pass = median_seconds(repeats, || {
        acc.add_direct_kinetic_stress(&pair.particles, &velocity, &mut direct)
    });
    [particles, contact, direct_pass].map(|t| t * 1e3)
}

/// Where one frame pair's time goes on one thread: each width alone, then each set.
fn breakdown(scene: &SceneInfo, pair: &FramePair, repeats: usize) {
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    println!("  one thread, ms per frame pair: particles | contacts | T^k_direct pass");
    one_thread.install(|| {
        for w in [0.002, 0.005, 0.01, 0.02, 0.05, 0.1] {
            let [p, c, d] = parts_ms(&accumulator(scene, &[w]), pair, repeats);
            println!("    w = {w:<5}  {p:8.1} | {c:8.1} | {d:8.1}");
        }
    });
    for (label, widths) in width_sets().iter().skip(1) {
        let acc = accumulator(scene, widths);
        let [p, c, d] = one_thread.install(|| parts_ms(&acc, pair, repeats));
        let [pt, ct, dt] = parts_ms(&acc, pair, repeats);
        println!(
            "    {label} {p:8.1} | {c:8.1} | {d:8.1}   ({} threads: {pt:.1} | {ct:.1} | {dt:.1})",
            rayon::current_num_threads()
        );
    }
}

/// A zstd trajectory of `frames` frame pairs of `bed`.
fn write_file(bed: &SyntheticBed, frames: u64, path: &std::path::Path) {
    let mut writer =
        TrajectoryWriter::create(path, &bed.header(), WriterOptions::default()).expect("create");
    for f in 0..frames {
        let pair = bed.frame(f, 1);
        writer.write_particles(&pair.particles).expect("write");
        writer
            .write_contacts(pair.contacts.as_ref().expect("contacts"))
            .expect("write");
    }
    writer.finish().expect("finish");
}

/// Whole profile runs of the file against the time of reading it.
fn profile_runs(path: &std::path::Path, frames: u64, repeats: usize) {
    let read = median_seconds(repeats, || {
        let reader = TrajectoryReader::open(path).expect("open");
        for f in reader.particle_frames(TimeWindow::ALL, 1).expect("frames") {
            std::hint::black_box(f.expect("frame"));
        }
        for c in reader.contact_frames(TimeWindow::ALL, 1).expect("frames") {
            std::hint::black_box(c.expect("frame"));
        }
    });
    let size = std::fs::metadata(path).expect("file").len();
    println!(
        "  file: {frames} frame pairs, {:.1} MB (zstd); read + decompress + decode: {:.1} ms per pair",
        size as f64 / 1e6,
        read / frames as f64 * 1e3
    );
    for (label, widths) in width_sets() {
        for (direct_pass, second_pass, what) in [
            (false, false, "                        "),
            (true, false, " + T^k_direct            "),
            (true, true, " + T^k_direct, 2nd pass  "),
        ] {
            let params = Params {
                widths: widths.clone(),
                direct_pass,
                ..Params::default()
            };
            let run = median_seconds(repeats.div_ceil(2), || {
                std::hint::black_box(
                    Profiler::new(params.clone())
                        .quiet(true)
                        .direct_in_second_pass(second_pass)
                        .run(&[path])
                        .expect("profile"),
                );
            });
            println!(
                "  profile {label}{what}: {:6.0} ms per pair, {:5.1} × the reading",
                run / frames as f64 * 1e3,
                run / read
            );
        }
    }
}

/// Reading a trajectory file, and profiling it at the six widths with T^k_direct: once
/// each, seconds.
fn archive(path: &str) {
    let start = Instant::now();
    let reader = TrajectoryReader::open(std::path::Path::new(path)).expect("open");
    let mut frames = 0;
    for f in reader.particle_frames(TimeWindow::ALL, 1).expect("frames") {
        std::hint::black_box(f.expect("frame"));
        frames += 1;
    }
    for c in reader.contact_frames(TimeWindow::ALL, 1).expect("frames") {
        std::hint::black_box(c.expect("frame"));
    }
    let read = start.elapsed().as_secs_f64();
    let params = Params {
        widths: width_sets()[1].1.clone(),
        ..Params::default()
    };
    let start = Instant::now();
    std::hint::black_box(
        Profiler::new(params)
            .quiet(true)
            .run(&[path])
            .expect("profile"),
    );
    let run = start.elapsed().as_secs_f64();
    println!(
        "{path}: {frames} particle frames; read + decompress + decode {read:.2} s; profile of 6 widths + T^k_direct {run:.2} s, {:.1} × the reading; {} threads",
        run / read,
        rayon::current_num_threads()
    );
}

fn main() {
    if let Ok(path) = std::env::var("CHUTE_CG_BENCH_FILE") {
        return archive(&path);
    }
    let frames = env_or("CHUTE_CG_BENCH_FRAMES", 6) as u64;
    let repeats = env_or("CHUTE_CG_BENCH_REPEATS", 5);
    let beds = std::env::var("CHUTE_CG_BENCH_BEDS").unwrap_or_default();
    for (name, bed) in [
        ("rods", SyntheticBed::PAPER),
        ("spheres", SyntheticBed::PAPER_SPHERES),
    ] {
        if !beds.is_empty() && beds != name {
            continue;
        }
        let header = bed.header();
        let scene = SceneInfo::from_header(&header, "synthetic").expect("scene");
        let pair = bed.frame(0, 1);
        println!(
            "{} particles of ζ = {} in a box {} high, {} contacts; {} threads, medians of {repeats}",
            bed.particles,
            bed.aspect_ratio,
            scene.box_size.y,
            bed.contacts,
            rayon::current_num_threads()
        );
        breakdown(&scene, &pair, repeats);
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("bench.mcap");
        write_file(&bed, frames, &path);
        profile_runs(&path, frames, repeats);
    }
}
