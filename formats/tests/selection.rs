//! Window and stride selection: exactly the expected frames, no other channel decoded, no
//! chunk outside the window read.

mod common;

use chute_formats::*;
use common::*;

fn small_chunks() -> WriterOptions {
    WriterOptions {
        compression: Compression::None,
        chunk_size: 4 << 10,
    }
}

fn steps(r: &TrajectoryReader, w: TimeWindow, stride: usize) -> Vec<u64> {
    r.particle_frames(w, stride)
        .unwrap()
        .map(|f| f.unwrap().step / 100)
        .collect()
}

#[test]
fn window_and_stride_select_exactly_the_expected_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_run(dir.path(), "run.mcap", 20, 60, small_chunks());
    let r = TrajectoryReader::open(&path).unwrap();
    let w = |t_min, t_max| TimeWindow { t_min, t_max };
    // Frame k is at t = 0.01 k; both window ends are inclusive.
    assert_eq!(
        steps(&r, w(0.1, 0.3), 3),
        (10..=30).step_by(3).collect::<Vec<_>>()
    );
    assert_eq!(steps(&r, w(0.1, 0.28), 3), vec![10, 13, 16, 19, 22, 25, 28]);
    assert_eq!(steps(&r, w(0.1, 0.1), 1), vec![10]);
    assert_eq!(steps(&r, w(0.105, 0.109), 1), Vec::<u64>::new());
    assert_eq!(
        steps(&r, TimeWindow::ALL, 7),
        (0..60).step_by(7).collect::<Vec<_>>()
    );
    assert_eq!(steps(&r, w(-5.0, 0.02), 1), vec![0, 1, 2]);
    assert_eq!(steps(&r, w(0.5, f64::INFINITY), 100), vec![50]);
    // Contacts exist on even frames only; the stride counts contact frames.
    let contacts: Vec<u64> = r
        .contact_frames(w(0.1, 0.3), 2)
        .unwrap()
        .map(|f| f.unwrap().step / 100)
        .collect();
    assert_eq!(contacts, vec![10, 14, 18, 22, 26, 30]);
    // A skip starts the pattern later (a part continuing another's); the count is the
    // index's, before any stride.
    let from = |skip| -> Vec<u64> {
        r.particle_frames_from(w(0.1, 0.3), skip, 3)
            .unwrap()
            .map(|f| f.unwrap().step / 100)
            .collect()
    };
    assert_eq!(from(2), (12..=30).step_by(3).collect::<Vec<_>>());
    assert_eq!(from(21), Vec::<u64>::new());
    assert_eq!(r.particle_frame_count(w(0.1, 0.3)).unwrap(), 21);
    assert_eq!(r.particle_frame_count(w(0.105, 0.109)).unwrap(), 0);
    let contacts_from: Vec<u64> = r
        .contact_frames_from(w(0.1, 0.3), 1, 2)
        .unwrap()
        .map(|f| f.unwrap().step / 100)
        .collect();
    assert_eq!(contacts_from, vec![12, 16, 20, 24, 28]);
}

#[test]
fn bad_window_or_stride_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_run(dir.path(), "run.mcap", 2, 3, small_chunks());
    let r = TrajectoryReader::open(&path).unwrap();
    let err = r
        .particle_frames(TimeWindow::ALL, 0)
        .err()
        .expect("stride 0")
        .to_string();
    assert!(err.contains("stride = 0"), "{err}");
    let err = r
        .particle_frames(
            TimeWindow {
                t_min: 2.0,
                t_max: 1.0,
            },
            1,
        )
        .err()
        .expect("empty window")
        .to_string();
    assert!(err.contains("t_min must be <= t_max"), "{err}");
    assert!(r
        .contact_frames(
            TimeWindow {
                t_min: f64::NAN,
                t_max: 1.0
            },
            1
        )
        .is_err());
}

#[test]
fn other_channels_are_never_decoded() {
    // Contact payloads that are not bincode at all: reading particles must not touch them.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("raw.mcap");
    let particles: Vec<_> = (0..30)
        .map(|k| {
            (
                k * 10_000_000,
                encode_particles(&particle_frame(4, k)).unwrap(),
            )
        })
        .collect();
    let garbage: Vec<_> = (0..30).map(|k| (k * 10_000_000, vec![0xFF; 5])).collect();
    write_raw(
        &path,
        &encode_header(&header(4)).unwrap(),
        &particles,
        &garbage,
    );
    let r = TrajectoryReader::open(&path).unwrap();
    let read = all_particles(&r);
    assert_eq!(
        read,
        (0..30).map(|k| particle_frame(4, k)).collect::<Vec<_>>()
    );
    // The contact channel itself is undecodable, which proves the payloads were garbage.
    let err = r
        .contact_frames(TimeWindow::ALL, 1)
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("ContactFrame") && err.contains(&path.display().to_string()),
        "{err}"
    );
}

#[test]
fn chunks_outside_the_window_are_not_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_run(dir.path(), "run.mcap", 20, 60, small_chunks());
    let mut bytes = std::fs::read(&path).unwrap();
    let chunks = chunk_offsets(&bytes);
    assert!(
        chunks.len() > 20,
        "the test needs many chunks, got {}",
        chunks.len()
    );
    // Damage the last chunk, which holds only the final frames and the run end.
    let (start, len) = *chunks.last().unwrap();
    bytes[(start + len / 2) as usize] ^= 0x55;
    std::fs::write(&path, &bytes).unwrap();
    let r = TrajectoryReader::open(&path).unwrap();
    assert_eq!(
        steps(
            &r,
            TimeWindow {
                t_min: 0.0,
                t_max: 0.3
            },
            1
        ),
        (0..=30).collect::<Vec<_>>()
    );
    let all: Vec<_> = r.particle_frames(TimeWindow::ALL, 1).unwrap().collect();
    let err = all.last().unwrap().as_ref().unwrap_err().to_string();
    assert!(err.contains(&format!("byte offset {start}")), "{err}");
    assert!(
        all.iter().filter(|f| f.is_err()).count() == 1,
        "the iterator stops after an error"
    );
}

#[test]
fn official_mcap_reader_reads_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_run(dir.path(), "run.mcap", 5, 10, WriterOptions::default());
    let bytes = std::fs::read(&path).unwrap();
    let mut topics = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.message_encoding, "bincode2-fixint-le");
        let schema = m.channel.schema.as_ref().unwrap();
        assert!(schema.name.starts_with("chute."), "{}", schema.name);
        if m.channel.topic == channels::PARTICLES {
            let f = decode_particles(&m.data).unwrap();
            assert_eq!(m.log_time, (f.time * 1e9).round() as u64);
        }
        *topics.entry(m.channel.topic.clone()).or_default() += 1;
    }
    assert_eq!(topics[channels::HEADER], 1);
    assert_eq!(topics[channels::PARTICLES], 10);
    assert_eq!(topics[channels::CONTACTS], 5);
    assert_eq!(topics[channels::ENERGY], 10);
    assert_eq!(topics[channels::CHECKPOINT], 1);
    assert_eq!(topics[channels::RUN_END], 1);
    let summary = mcap::read::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.stats.unwrap().message_count, 28);
}
