//! Round trips of every message type, through the codec helpers and through files.

mod common;

use chute_formats::*;
use common::*;

const ALL_COMPRESSIONS: [Compression; 3] = [Compression::None, Compression::Lz4, Compression::Zstd];

fn opts(compression: Compression) -> WriterOptions {
    WriterOptions {
        compression,
        // Small chunks so a short run spans many chunks and the index paths are exercised.
        chunk_size: 16 << 10,
    }
}

#[test]
fn codec_round_trips_every_message_type() {
    let h = header(5);
    assert_eq!(decode_header(&encode_header(&h).unwrap()).unwrap(), h);
    for n in [0, 1, 7] {
        let f = particle_frame(n, 3);
        assert_eq!(decode_particles(&encode_particles(&f).unwrap()).unwrap(), f);
        let c = contact_frame(n, 3);
        assert_eq!(decode_contacts(&encode_contacts(&c).unwrap()).unwrap(), c);
        let cp = checkpoint(n, 3);
        assert_eq!(
            decode_checkpoint(&encode_checkpoint(&cp).unwrap()).unwrap(),
            cp
        );
    }
    let e = energy(9);
    assert_eq!(decode_energy(&encode_energy(&e).unwrap()).unwrap(), e);
    for reason in [
        EndReason::Completed,
        EndReason::Interrupted,
        run_end(5).reason,
    ] {
        let r = RunEnd {
            reason,
            ..run_end(5)
        };
        assert_eq!(decode_run_end(&encode_run_end(&r).unwrap()).unwrap(), r);
    }
}

#[test]
fn layout_matches_format_md() {
    // FORMAT.md promises: u64 step, f64 time, then each Vec as a u64 count and flat f32s.
    let f = particle_frame(2, 1);
    let b = encode_particles(&f).unwrap();
    assert_eq!(b.len(), 8 + 8 + 4 * 8 + 2 * 4 * (3 + 4 + 3 + 3));
    assert_eq!(u64::from_le_bytes(b[0..8].try_into().unwrap()), f.step);
    assert_eq!(f64::from_le_bytes(b[8..16].try_into().unwrap()), f.time);
    assert_eq!(u64::from_le_bytes(b[16..24].try_into().unwrap()), 2);
    assert_eq!(
        f32::from_le_bytes(b[24..28].try_into().unwrap()),
        f.positions[0][0]
    );
    // The header starts with the major and minor version as u16, readable before the rest.
    let h = encode_header(&header(0)).unwrap();
    assert_eq!(u16::from_le_bytes([h[0], h[1]]), FORMAT_MAJOR);
    assert_eq!(u16::from_le_bytes([h[2], h[3]]), FORMAT_MINOR);
    // Enum variant tags are u32: BlowUp is variant 2, right after step and time.
    let r = encode_run_end(&run_end(5)).unwrap();
    assert_eq!(u32::from_le_bytes(r[16..20].try_into().unwrap()), 2);
}

#[test]
fn format_1_0_payloads_decode_without_the_appended_fields() {
    // The 1.0 EnergySample: step and four f64 (40 bytes), no traction.
    let e = energy(4);
    let mut old = e.step.to_le_bytes().to_vec();
    for x in [e.time, e.translational, e.rotational, e.mean_velocity_x] {
        old.extend_from_slice(&x.to_le_bytes());
    }
    assert_eq!(old.len(), 40);
    let decoded = decode_energy(&old).unwrap();
    assert_eq!(
        decoded,
        EnergySample {
            base_traction: None,
            ..e
        }
    );
    // The 1.0 RunEnd is the 1.1 one without its trailing Option<RegimeStatistics>: the
    // 1.1 payload with statistics None ends in the tag byte 0, so dropping it leaves 1.0.
    let end = RunEnd {
        statistics: None,
        ..run_end(5)
    };
    let new = encode_run_end(&end).unwrap();
    assert_eq!(new.last(), Some(&0));
    let old = &new[..new.len() - 1];
    assert_eq!(decode_run_end(old).unwrap(), end);
    // A 1.2 payload with statistics is longer by the tag, the 1.1 statistics and the
    // plateau test.
    let with = encode_run_end(&run_end(5)).unwrap();
    assert_eq!(with.len(), new.len() + STATISTICS_BYTES + PLATEAU_BYTES);
}

#[test]
fn format_1_1_end_records_decode_without_the_plateau_test() {
    // The 1.1 RunEnd is the 1.2 one without the trailing Option<PlateauTest> of its
    // statistics: dropping those bytes leaves what a 1.1 writer wrote.
    let end = run_end(5);
    let new = encode_run_end(&end).unwrap();
    let old = &new[..new.len() - PLATEAU_BYTES];
    let decoded = decode_run_end(old).unwrap();
    let mut expected = end.clone();
    expected.statistics.as_mut().unwrap().plateau = None;
    assert_eq!(decoded, expected);
    // And a 1.1 reader's view of a 1.2 record (trailing bytes ignored) is the same record
    // less its plateau test: the 1.1 layout is a prefix.
    assert_eq!(
        &encode_run_end(&expected).unwrap()[..old.len() - 1],
        &old[..old.len() - 1]
    );
}

/// Bytes of `Some(statistics())` after the tag up to the plateau test, as FORMAT.md adds
/// them up: window 16, steady_start 1 (None), averaging_window 1 + 16, six estimates of 16,
/// correlation_time 8, blocks 4.
const STATISTICS_BYTES: usize = 16 + 1 + 17 + 6 * 16 + 8 + 4;
/// Bytes of the plateau test of `statistics()` (format 1.2): tag 1, drift_tolerance 8,
/// transient_end 1 + 8, two estimates of 16, approach 1 + estimate 16 + four f64.
const PLATEAU_BYTES: usize = 1 + 8 + 9 + 2 * 16 + 1 + 16 + 4 * 8;

#[test]
fn trailing_bytes_of_a_newer_minor_version_are_ignored() {
    let e = energy(4);
    let mut b = encode_energy(&e).unwrap();
    b.extend_from_slice(&[7; 12]);
    assert_eq!(decode_energy(&b).unwrap(), e);
}

#[test]
fn file_round_trips_every_channel_with_every_compression() {
    let dir = tempfile::tempdir().unwrap();
    for compression in ALL_COMPRESSIONS {
        let n = 50;
        let frames = 40;
        let path = write_run(
            dir.path(),
            &format!("{compression:?}.mcap"),
            n,
            frames,
            opts(compression),
        );
        let r = TrajectoryReader::open(&path).unwrap();
        assert!(r.recovery().is_none(), "a finished file needs no recovery");
        assert_eq!(r.header(), &header(n));
        assert_eq!(r.path(), path);
        assert_eq!(r.file_size(), std::fs::metadata(&path).unwrap().len());
        let frames_read = all_particles(&r);
        let expected: Vec<_> = (0..frames).map(|k| particle_frame(n, k)).collect();
        assert_eq!(frames_read, expected, "{compression:?}");
        let contacts = all_contacts(&r);
        let expected: Vec<_> = (0..frames)
            .step_by(2)
            .map(|k| contact_frame(3 * n, k))
            .collect();
        assert_eq!(contacts, expected);
        assert_eq!(
            r.energy().unwrap(),
            (0..frames).map(energy).collect::<Vec<_>>()
        );
        assert_eq!(
            r.last_checkpoint().unwrap(),
            Some(checkpoint(n, frames / 2))
        );
        assert_eq!(r.run_end().unwrap(), Some(run_end(100 * frames)));

        let info = r.channels();
        let particles = info
            .iter()
            .find(|c| c.topic == channels::PARTICLES)
            .unwrap();
        assert_eq!(particles.message_count, frames);
        assert_eq!(particles.first_time, 0.0);
        assert!(
            (particles.last_time - 0.39).abs() < 1e-9,
            "log time has ns resolution"
        );
        let frame_bytes = encode_particles(&particle_frame(n, 0)).unwrap().len() as u64;
        assert_eq!(particles.bytes, frames * frame_bytes);
        let header_info = info.iter().find(|c| c.topic == channels::HEADER).unwrap();
        assert_eq!(header_info.message_count, 1);
    }
}

#[test]
fn empty_frame_and_single_particle_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    for n in [0, 1] {
        let path = dir.path().join(format!("n{n}.mcap"));
        let mut w = TrajectoryWriter::create(&path, &header(n), WriterOptions::default()).unwrap();
        w.write_particles(&particle_frame(n, 0)).unwrap();
        w.write_contacts(&contact_frame(0, 0)).unwrap();
        w.write_checkpoint(&checkpoint(n, 0)).unwrap();
        w.finish().unwrap();
        let r = TrajectoryReader::open(&path).unwrap();
        let f = all_particles(&r);
        assert_eq!(f, vec![particle_frame(n, 0)]);
        let c = all_contacts(&r);
        assert_eq!(c, vec![contact_frame(0, 0)]);
        assert_eq!(r.last_checkpoint().unwrap(), Some(checkpoint(n, 0)));
        assert_eq!(r.run_end().unwrap(), None, "no run end was written");
        assert!(r.energy().unwrap().is_empty());
    }
}

#[test]
fn million_particle_frame_round_trips() {
    let n = 1_000_000;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.mcap");
    let opts = WriterOptions {
        compression: Compression::Lz4,
        ..WriterOptions::default()
    };
    let frames = [particle_frame(n, 1), particle_frame(n, 2)];
    let mut w = TrajectoryWriter::create(&path, &header(n), opts).unwrap();
    for f in &frames {
        w.write_particles(f).unwrap();
    }
    w.finish().unwrap();
    let r = TrajectoryReader::open(&path).unwrap();
    let read = all_particles(&r);
    assert_eq!(read.len(), 2);
    assert!(
        read[0] == frames[0] && read[1] == frames[1],
        "10^6-particle frames differ after the round trip"
    );
}

#[test]
fn in_memory_writer_output_is_a_readable_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mem.mcap");
    let mut buf = std::io::Cursor::new(Vec::new());
    let mut w = TrajectoryWriter::new(&mut buf, &header(3), opts(Compression::Zstd)).unwrap();
    w.write_particles(&particle_frame(3, 0)).unwrap();
    w.finish().unwrap();
    std::fs::write(&path, buf.into_inner()).unwrap();
    let r = TrajectoryReader::open(&path).unwrap();
    assert_eq!(r.particle_frames(TimeWindow::ALL, 1).unwrap().count(), 1);
}

#[test]
fn writer_refuses_bad_input_with_a_clear_message() {
    let mut buf = std::io::Cursor::new(Vec::new());
    let mut w = TrajectoryWriter::new(&mut buf, &header(3), WriterOptions::default()).unwrap();
    let err = w
        .write_particles(&particle_frame(4, 0))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("ParticleFrame at step 0") && err.contains("expected 3"),
        "{err}"
    );
    let mut f = particle_frame(3, 2);
    f.time = f64::NAN;
    let err = w.write_particles(&f).unwrap_err().to_string();
    assert!(err.contains("step 200") && err.contains("NaN"), "{err}");
    w.write_particles(&particle_frame(3, 2)).unwrap();
    let err = w
        .write_particles(&particle_frame(3, 1))
        .unwrap_err()
        .to_string();
    assert!(err.contains("earlier"), "{err}");
    let mut c = contact_frame(4, 3);
    c.point.pop();
    let err = w.write_contacts(&c).unwrap_err().to_string();
    assert!(err.contains("point has 3 entries, expected 4"), "{err}");

    let mut newer = header(1);
    newer.format_major = FORMAT_MAJOR + 1;
    let err = TrajectoryWriter::new(
        std::io::Cursor::new(Vec::new()),
        &newer,
        WriterOptions::default(),
    )
    .err()
    .expect("a header of another major version is refused")
    .to_string();
    assert!(err.contains("format_major"), "{err}");
}

#[test]
fn reader_and_frame_iterators_can_cross_threads() {
    fn send_sync<T: Send + Sync>(_: &T) {}
    fn send<T: Send>(_: &T) {}
    let dir = tempfile::tempdir().unwrap();
    let path = write_run(dir.path(), "run.mcap", 3, 6, WriterOptions::default());
    let r = TrajectoryReader::open(&path).unwrap();
    send_sync(&r);
    let frames = r.particle_frames(TimeWindow::ALL, 1).unwrap();
    send(&frames);
    // Two threads read disjoint windows of one reader at once.
    let (early, late) = std::thread::scope(|s| {
        let early = s.spawn(|| {
            r.particle_frames(TimeWindow::new(0.0, 0.025), 1)
                .unwrap()
                .count()
        });
        let late = s.spawn(move || frames.filter(|f| f.as_ref().unwrap().time > 0.025).count());
        (early.join().unwrap(), late.join().unwrap())
    });
    assert_eq!((early, late), (3, 3));
}
