//! Sample messages shared by the integration tests: deterministic, distinct values in every
//! field so a swapped or shifted field cannot round-trip by accident.
#![allow(dead_code)] // each test binary uses a different subset

use chute_formats::*;

/// A header for `n` flowing particles.
pub fn header(n: usize) -> RunHeader {
    RunHeader {
        format_major: FORMAT_MAJOR,
        format_minor: FORMAT_MINOR,
        software_version: "chute-formats tests".into(),
        run_id: 0xDEAD_BEEF_0123,
        part: 2,
        scene_text: "[scene]\ninclination_deg = 24.5\n".into(),
        units: Units {
            length: "l".into(),
            time: "sqrt(l/g)".into(),
            mass: "rho l^3".into(),
        },
        box_size: [20.0, 40.0, 10.0],
        periodic: [true, false, true],
        gravity: [0.4147, -0.9100, 0.0],
        inclination_deg: 24.5,
        dt: 1e-4,
        seed: 42,
        contact_law: ContactLaw {
            k_n: 2e5,
            k_t: 2e5 * 2.0 / 7.0,
            gamma_n: 50.0,
            gamma_t: 0.0,
            mu: 0.5,
            e_n: 0.88,
        },
        contact_time: 5e-3,
        species: vec![Species {
            radius: 0.25,
            core_length: 1.5,
            density: 1.9,
            mass: 0.7,
            inertia_parallel: 0.01,
            inertia_perpendicular: 0.2,
        }],
        particle_species: (0..n).map(|i| (i % 3) as u16).collect(),
        base: BaseParticles {
            centres: vec![[0.5, 0.0, 0.5], [1.5, 0.0, 0.5]],
            radii: vec![0.5, 0.45],
        },
        wall_y: Some(0.0),
        particle_interval: 100,
        contact_interval: 200,
    }
}

/// Particle frame `k` of `n` particles at step 100·k, time k·0.01.
pub fn particle_frame(n: usize, k: u64) -> ParticleFrame {
    let x = |i: usize, c: usize| (i * 3 + c) as f32 * 0.001 + k as f32;
    ParticleFrame {
        step: 100 * k,
        time: k as f64 * 0.01,
        positions: (0..n).map(|i| [x(i, 0), x(i, 1), x(i, 2)]).collect(),
        orientations: (0..n)
            .map(|i| [x(i, 0), -x(i, 1), 0.5, 0.25 + i as f32])
            .collect(),
        velocities: (0..n).map(|i| [-x(i, 2), x(i, 0), 1.0]).collect(),
        angular_velocities: (0..n).map(|i| [x(i, 1), 2.0, -x(i, 0)]).collect(),
    }
}

/// Contact frame `k` with `m` contacts at step 100·k.
pub fn contact_frame(m: usize, k: u64) -> ContactFrame {
    ContactFrame {
        step: 100 * k,
        time: k as f64 * 0.01,
        i: (0..m as u32).collect(),
        j: (0..m as u32)
            .map(|c| if c % 5 == 0 { WALL_END1 } else { c + 1 })
            .collect(),
        force: (0..m).map(|c| [c as f32, -(c as f32), k as f32]).collect(),
        point: (0..m)
            .map(|c| [0.5 * c as f32, 1.0, k as f32 * 0.5])
            .collect(),
    }
}

/// Energy sample `k`.
pub fn energy(k: u64) -> EnergySample {
    EnergySample {
        step: 100 * k,
        time: k as f64 * 0.01,
        translational: 1.5 * k as f64,
        rotational: 0.25 * k as f64,
        mean_velocity_x: 0.1 * k as f64,
        base_traction: Some([2.0 * k as f64, -3.0, 0.125]),
    }
}

/// Checkpoint of `n` particles at frame `k`.
pub fn checkpoint(n: usize, k: u64) -> Checkpoint {
    let f = particle_frame(n, k);
    let wide3 = |v: &[[f32; 3]]| v.iter().map(|a| a.map(f64::from)).collect::<Vec<_>>();
    Checkpoint {
        step: f.step,
        time: f.time,
        backend: "cpu".into(),
        positions: wide3(&f.positions),
        orientations: f.orientations.iter().map(|a| a.map(f64::from)).collect(),
        velocities: wide3(&f.velocities),
        angular_velocities: wide3(&f.angular_velocities),
        tangential_springs: vec![TangentialSpring {
            i: 0,
            j: BASE_FLAG | 3,
            xi: [1e-3, -2e-3, 3e-3],
        }],
        engine_state: vec![1, 2, 3, 255],
    }
}

/// The end record of a run blown up at step `step`.
pub fn run_end(step: u64) -> RunEnd {
    RunEnd {
        step,
        time: step as f64 * 1e-4,
        reason: EndReason::BlowUp {
            step,
            particle: 7,
            message: "particle 7 moved 3 radii in one step; reduce dt".into(),
        },
        regime: Regime::Accelerating,
        regime_detail: "slope 0.3 per unit time".into(),
        wall_seconds: 12.5,
        statistics: Some(statistics()),
    }
}

/// Regime statistics with a distinct value in every field.
pub fn statistics() -> RegimeStatistics {
    let estimate = |k: f64| Estimate {
        value: k,
        error: 0.01 * k,
    };
    RegimeStatistics {
        window: [1.0, 2.5],
        steady_start: None,
        averaging_window: Some([1.5, 2.5]),
        acceleration: estimate(0.02),
        velocity_slope: estimate(0.03),
        traction_ratio: estimate(0.45),
        kinetic_energy_trend: estimate(-0.05),
        mean_velocity_x: estimate(1.25),
        kinetic_energy: estimate(0.75),
        correlation_time: 0.125,
        blocks: 16,
        plateau: Some(PlateauTest {
            drift_tolerance: 0.02,
            transient_end: Some(0.875),
            velocity_drift: estimate(0.004),
            kinetic_energy_drift: estimate(-0.006),
            approach: Some(PlateauApproach {
                plateau: estimate(1.3),
                amplitude: 0.2,
                relaxation_time: 4.5,
                origin: 0.25,
                steady_by: 9.75,
            }),
        }),
    }
}

/// Writes a run of `frames` particle frames of `n` particles (contacts every other frame,
/// energy every frame, one checkpoint in the middle, a run end) and returns the path.
pub fn write_run(
    dir: &std::path::Path,
    name: &str,
    n: usize,
    frames: u64,
    opts: WriterOptions,
) -> std::path::PathBuf {
    let path = dir.join(name);
    let mut w = TrajectoryWriter::create(&path, &header(n), opts).expect("create");
    for k in 0..frames {
        w.write_particles(&particle_frame(n, k)).expect("particles");
        if k % 2 == 0 {
            w.write_contacts(&contact_frame(3 * n, k))
                .expect("contacts");
        }
        w.write_energy(&energy(k)).expect("energy");
        if k == frames / 2 {
            w.write_checkpoint(&checkpoint(n, k)).expect("checkpoint");
        }
    }
    w.write_run_end(&run_end(100 * frames)).expect("run end");
    w.finish().expect("finish");
    path
}

/// Chunk record offsets of a finished file, from the official `mcap` crate's summary reader.
pub fn chunk_offsets(bytes: &[u8]) -> Vec<(u64, u64)> {
    let summary = mcap::read::Summary::read(bytes)
        .unwrap()
        .expect("a summary");
    summary
        .chunk_indexes
        .iter()
        .map(|c| (c.chunk_start_offset, c.chunk_length))
        .collect()
}

/// Writes an MCAP file laid out like chute's, straight through the `mcap` crate, with the
/// given raw header payload and raw payloads on the particle and contact channels: this is
/// how a future writer, or a buggy one, could fill a file.
pub fn write_raw(
    path: &std::path::Path,
    header_payload: &[u8],
    particles: &[(u64, Vec<u8>)],
    contacts: &[(u64, Vec<u8>)],
) {
    use std::collections::BTreeMap;
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .chunk_size(Some(1 << 10))
        .create(file)
        .unwrap();
    let mut channel = |topic: &str| {
        let s = w.add_schema(topic, "bincode2-fixint-le", b"raw").unwrap();
        w.add_channel(s, topic, "bincode2-fixint-le", &BTreeMap::new())
            .unwrap()
    };
    let ids = [channels::HEADER, channels::PARTICLES, channels::CONTACTS].map(&mut channel);
    let mut put = |id: u16, seq: u32, t: u64, data: &[u8]| {
        let h = mcap::records::MessageHeader {
            channel_id: id,
            sequence: seq,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&h, data).unwrap();
    };
    put(ids[0], 0, 0, header_payload);
    for (k, ((tp, p), c)) in particles
        .iter()
        .zip(contacts.iter().map(Some).chain(std::iter::repeat(None)))
        .enumerate()
    {
        put(ids[1], k as u32, *tp, p);
        if let Some((tc, c)) = c {
            put(ids[2], k as u32, *tc, c);
        }
    }
    w.finish().unwrap();
}

/// Every particle frame of `r`, each read without error.
pub fn all_particles(r: &TrajectoryReader) -> Vec<ParticleFrame> {
    r.particle_frames(TimeWindow::ALL, 1)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap()
}

/// Every contact frame of `r`, each read without error.
pub fn all_contacts(r: &TrajectoryReader) -> Vec<ContactFrame> {
    r.contact_frames(TimeWindow::ALL, 1)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap()
}

/// A finished run of 40 frames of 30 particles in chunks of 8 KiB under `compression`,
/// written as `full.mcap` in `dir`: its path, its bytes and its chunks' (offset, length).
pub fn chunked_run(
    dir: &std::path::Path,
    compression: Compression,
) -> (std::path::PathBuf, Vec<u8>, Vec<(u64, u64)>) {
    let opts = WriterOptions {
        compression,
        chunk_size: 8 << 10,
    };
    let path = write_run(dir, "full.mcap", 30, 40, opts);
    let bytes = std::fs::read(&path).unwrap();
    let chunks = chunk_offsets(&bytes);
    (path, bytes, chunks)
}
