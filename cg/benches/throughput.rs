//! Throughput of the coarse-graining on a paper-size frame (38,000 rods, 150,000 contacts):
//! particle-frames/s and contact-frames/s for 1 and 6 widths, and the share of a profile
//! run spent reading and decoding the file. Prints figures; run with
//! `cargo bench -p chute-cg --bench throughput` (CHUTE_CG_BENCH_FRAMES sets the file's
//! frame count, default 6).

use std::time::Instant;

use chute_cg::accumulate::Accumulator;
use chute_cg::mass::mass_elements;
use chute_cg::synthetic::SyntheticBed;
use chute_cg::{FixedConvention, Grid, GridSpec, Kernel, Params, Profiler, SceneInfo};
use chute_formats::{TimeWindow, TrajectoryReader, TrajectoryWriter, WriterOptions};

/// Seconds per call of `f`, best of `repeats` after one warm-up call.
fn best_seconds(repeats: usize, mut f: impl FnMut()) -> f64 {
    f();
    (0..repeats)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let bed = SyntheticBed::PAPER;
    let header = bed.header();
    let scene = SceneInfo::from_header(&header, "synthetic").expect("scene");
    let pair = bed.frame(0, 1);
    let contacts = pair.contacts.clone().expect("contacts");
    println!(
        "paper-size frame: {} rods (ζ = {}), {} contacts; {} threads",
        bed.particles,
        bed.aspect_ratio,
        bed.contacts,
        rayon::current_num_threads()
    );

    let particle_bytes = chute_formats::encode_particles(&pair.particles).expect("encode");
    let contact_bytes = chute_formats::encode_contacts(&contacts).expect("encode");
    let decode_particles = best_seconds(5, || {
        std::hint::black_box(chute_formats::decode_particles(&particle_bytes).expect("decode"));
    });
    let decode_contacts = best_seconds(5, || {
        std::hint::black_box(chute_formats::decode_contacts(&contact_bytes).expect("decode"));
    });
    println!(
        "decode (bincode, one thread): particle frame {:.2} ms ({:.1} MB), contact frame {:.2} ms ({:.1} MB)",
        decode_particles * 1e3,
        particle_bytes.len() as f64 / 1e6,
        decode_contacts * 1e3,
        contact_bytes.len() as f64 / 1e6
    );

    let width_sets: [(&str, Vec<f64>); 2] = [
        ("1 width ", vec![0.01]),
        ("6 widths", vec![0.002, 0.005, 0.01, 0.02, 0.05, 0.1]),
    ];
    for (label, widths) in &width_sets {
        // Default grids (spacing w/2 per width) and one common grid of spacing w_min/2.
        let smallest = widths.iter().cloned().fold(f64::INFINITY, f64::min);
        let common = GridSpec {
            spacing: Some(0.5 * smallest),
            ..GridSpec::default()
        };
        for (grid_label, spec) in [
            ("grid w/2 per width", GridSpec::default()),
            ("common grid w_min/2", common),
        ] {
            let acc = Accumulator {
                scene: scene.clone(),
                kernels: widths
                    .iter()
                    .map(|&w| Kernel::new(w, 3.0, scene.area))
                    .collect(),
                grids: widths
                    .iter()
                    .map(|&w| Grid::resolve(&spec, 0.0, 4.0, w).expect("grid"))
                    .collect(),
                elements: mass_elements(chute_cg::MassModel::Point),
                fixed: FixedConvention::FlowingCentre,
                orientation_bins: 36,
            };
            let mut sums = acc.zero_sums();
            let mut histogram = vec![0.0; 36];
            let particles = best_seconds(3, || {
                acc.add_particles(&pair.particles, &mut sums, &mut histogram)
            });
            let contact = best_seconds(3, || {
                acc.add_contacts(&pair.particles, &contacts, &mut sums, "bench")
                    .expect("contacts")
            });
            println!(
                "{label}, {grid_label} (one thread): {:.2} particle-frames/s ({:.1} ms), {:.2} contact-frames/s ({:.1} ms)",
                1.0 / particles,
                particles * 1e3,
                1.0 / contact,
                contact * 1e3
            );
        }
    }

    let frames: u64 = std::env::var("CHUTE_CG_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(6);
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("bench.mcap");
    let mut writer =
        TrajectoryWriter::create(&path, &header, WriterOptions::default()).expect("create");
    for f in 0..frames {
        let pair = bed.frame(f, 1);
        writer.write_particles(&pair.particles).expect("write");
        writer
            .write_contacts(pair.contacts.as_ref().expect("contacts"))
            .expect("write");
    }
    writer.finish().expect("finish");
    let size = std::fs::metadata(&path).expect("file").len();
    let read = best_seconds(1, || {
        let reader = TrajectoryReader::open(&path).expect("open");
        for f in reader.particle_frames(TimeWindow::ALL, 1).expect("frames") {
            std::hint::black_box(f.expect("frame"));
        }
        for c in reader.contact_frames(TimeWindow::ALL, 1).expect("frames") {
            std::hint::black_box(c.expect("frame"));
        }
    });
    println!(
        "file: {frames} frame pairs, {:.1} MB (zstd); read + decompress + decode: {:.1} ms per pair",
        size as f64 / 1e6,
        read / frames as f64 * 1e3
    );
    for (label, widths) in &width_sets {
        for direct_pass in [false, true] {
            let params = Params {
                widths: widths.clone(),
                direct_pass,
                ..Params::default()
            };
            let run = best_seconds(1, || {
                std::hint::black_box(
                    Profiler::new(params.clone())
                        .quiet(true)
                        .run(&[&path])
                        .expect("profile"),
                );
            });
            // Pass two re-reads the particle frames only.
            println!(
                "profile {label}{}: {:.2} frame pairs/s ({:.0} ms per pair); reading the file is {:.0}% of it",
                if direct_pass { " + T^k_direct pass" } else { "" },
                frames as f64 / run,
                run / frames as f64 * 1e3,
                100.0 * read / run
            );
        }
    }
}
