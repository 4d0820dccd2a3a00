//! Write and read throughput of a realistic trajectory: 40,000-particle frames, each with a
//! 150,000-contact frame, for every compression. Prints a table.
//!
//! `cargo bench -p chute-formats --bench throughput` (set CHUTE_BENCH_FRAMES to change the
//! number of frames per file, 10 by default).

use std::time::Instant;

use chute_formats::*;

// The header of the format's tests: the frames, not the header, are what is measured.
#[path = "../tests/common/mod.rs"]
mod common;

const PARTICLES: usize = 40_000;
const CONTACTS: usize = 150_000;

/// Small deterministic generator (64-bit LCG); quality is irrelevant, only that the values
/// look like physics (not constant) to the compressors.
struct Lcg(u64);

impl Lcg {
    fn unit(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    fn vec3(&mut self, scale: f32, offset: f32) -> [f32; 3] {
        [0; 3].map(|_| offset + scale * (self.unit() - 0.5))
    }
}

/// Frame `k`: particles spread over the box with noisy velocities, contacts between
/// neighbours (i ascending, as an engine emits them).
fn frames(rng: &mut Lcg, k: u64) -> (ParticleFrame, ContactFrame) {
    let time = k as f64 * 0.01;
    let particles = ParticleFrame {
        step: 100 * k,
        time,
        positions: (0..PARTICLES)
            .map(|_| [rng.unit() * 40.0, rng.unit() * 30.0, rng.unit() * 40.0])
            .collect(),
        orientations: (0..PARTICLES)
            .map(|_| {
                let q = [
                    rng.unit() - 0.5,
                    rng.unit() - 0.5,
                    rng.unit() - 0.5,
                    rng.unit() - 0.5,
                ];
                let norm = q.iter().map(|c| c * c).sum::<f32>().sqrt().max(1e-6);
                q.map(|c| c / norm)
            })
            .collect(),
        velocities: (0..PARTICLES)
            .map(|_| rng.vec3(0.6, 0.0))
            .map(|[x, y, z]| [x + 2.0, y, z])
            .collect(),
        angular_velocities: (0..PARTICLES).map(|_| rng.vec3(2.0, 0.0)).collect(),
    };
    let i: Vec<u32> = (0..CONTACTS)
        .map(|c| (c * PARTICLES / CONTACTS) as u32)
        .collect();
    let contacts = ContactFrame {
        step: 100 * k,
        time,
        j: i.iter()
            .map(|&a| (a + 1 + (rng.unit() * 30.0) as u32).min(PARTICLES as u32 - 1))
            .collect(),
        i,
        force: (0..CONTACTS).map(|_| rng.vec3(4.0, 0.0)).collect(),
        point: (0..CONTACTS)
            .map(|_| [rng.unit() * 40.0, rng.unit() * 30.0, rng.unit() * 40.0])
            .collect(),
    };
    (particles, contacts)
}

fn main() {
    let n_frames: u64 = std::env::var("CHUTE_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    let mut rng = Lcg(7);
    let data: Vec<_> = (0..n_frames).map(|k| frames(&mut rng, k)).collect();
    let payload: u64 = data
        .iter()
        .map(|(p, c)| {
            (encode_particles(p).unwrap().len() + encode_contacts(c).unwrap().len()) as u64
        })
        .sum();
    let mb = payload as f64 / 1e6;
    let dir = tempfile::tempdir().unwrap();
    println!(
        "{n_frames} frames of {PARTICLES} particles + {CONTACTS} contacts, {:.1} MB of payload per file",
        mb
    );
    println!(
        "{:<12} {:>12} {:>12} {:>12} {:>12} {:>12} {:>8}",
        "compression", "write MB/s", "write fr/s", "read MB/s", "read fr/s", "file MB", "ratio"
    );
    for compression in [Compression::None, Compression::Lz4, Compression::Zstd] {
        let path = dir.path().join(format!("{compression:?}.mcap"));
        let start = Instant::now();
        let mut w = TrajectoryWriter::create(
            &path,
            &common::header(PARTICLES),
            WriterOptions {
                compression,
                ..WriterOptions::default()
            },
        )
        .unwrap();
        for (p, c) in &data {
            w.write_particles(p).unwrap();
            w.write_contacts(c).unwrap();
        }
        w.finish().unwrap();
        let write_s = start.elapsed().as_secs_f64();

        let start = Instant::now();
        let r = TrajectoryReader::open(&path).unwrap();
        let mut read = 0usize;
        for f in r.particle_frames(TimeWindow::ALL, 1).unwrap() {
            read += f.unwrap().positions.len();
        }
        for f in r.contact_frames(TimeWindow::ALL, 1).unwrap() {
            read += f.unwrap().i.len();
        }
        let read_s = start.elapsed().as_secs_f64();
        assert_eq!(
            read,
            n_frames as usize * (PARTICLES + CONTACTS),
            "every frame read back"
        );

        let size = std::fs::metadata(&path).unwrap().len() as f64 / 1e6;
        println!(
            "{:<12} {:>12.0} {:>12.1} {:>12.0} {:>12.1} {:>12.1} {:>8.2}",
            format!("{compression:?}"),
            mb / write_s,
            n_frames as f64 / write_s,
            mb / read_s,
            n_frames as f64 / read_s,
            size,
            mb / size
        );
    }
    println!("(a frame = one particle frame and its contact frame; MB = 10^6 bytes of uncompressed payload)");
}
