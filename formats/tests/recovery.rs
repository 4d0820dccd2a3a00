//! Killed writers, cut files and damaged bytes: what is recovered, what is refused, and that
//! every error names the file and the byte offset.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use chute_formats::*;
use common::*;

/// Environment variable that turns the kill test, re-executed, into the writer child.
const CHILD_ENV: &str = "CHUTE_FORMATS_KILL_CHILD";
/// Frames flushed by the child before it reports "ready".
const FLUSHED_FRAMES: u64 = 12;
/// Particles per frame (~50 kB frames).
const CHILD_PARTICLES: usize = 1000;
/// Frames written after the last flush: 3 MB, which overflow the 1 MiB write buffer even
/// compressed, so part of the unfinished chunk reaches the disk, as in a real kill.
const UNFLUSHED_FRAMES: u64 = 60;
/// Line the child prints once it holds unflushed frames.
const READY: &str = "chute-formats-writer-child-ready";

/// The child: writes and flushes frames, then writes more without flushing and waits to be
/// killed.
fn run_child(path: &str) {
    let opts = WriterOptions {
        // LZ4 streams its output block by block, so the unfinished chunk grows on disk.
        compression: Compression::Lz4,
        chunk_size: 64 << 20,
    };
    let mut w = TrajectoryWriter::create(path.as_ref(), &header(CHILD_PARTICLES), opts).unwrap();
    for k in 0..FLUSHED_FRAMES {
        w.write_particles(&particle_frame(CHILD_PARTICLES, k))
            .unwrap();
        w.write_energy(&energy(k)).unwrap();
        w.flush().unwrap();
    }
    for k in FLUSHED_FRAMES..FLUSHED_FRAMES + UNFLUSHED_FRAMES {
        w.write_particles(&particle_frame(CHILD_PARTICLES, k))
            .unwrap();
    }
    // libtest may have printed "test <name> ... " on this line already.
    println!("\n{READY}");
    std::thread::sleep(std::time::Duration::from_secs(120));
    unreachable!("the parent kills this process");
}

#[test]
fn killed_writer_leaves_every_flushed_chunk_recoverable() {
    if let Ok(path) = std::env::var(CHILD_ENV) {
        run_child(&path);
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "killed_writer_leaves_every_flushed_chunk_recoverable",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, &path)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    let ready = stdout
        .lines()
        .map_while(Result::ok)
        .any(|l| l.trim() == READY);
    child.kill().unwrap(); // SIGKILL on unix: no destructor, no summary
    child.wait().unwrap();
    assert!(ready, "the writer child did not get ready");

    let r = TrajectoryReader::open(&path).unwrap();
    let report = r.recovery().expect("a killed run has no summary").clone();
    assert_eq!(r.header(), &header(CHILD_PARTICLES));
    let frames = all_particles(&r);
    assert_eq!(
        frames,
        (0..FLUSHED_FRAMES)
            .map(|k| particle_frame(CHILD_PARTICLES, k))
            .collect::<Vec<_>>()
    );
    assert_eq!(r.energy().unwrap().len() as u64, FLUSHED_FRAMES);
    assert_eq!(
        report.complete_chunks, FLUSHED_FRAMES,
        "one chunk per flush"
    );
    assert_eq!(
        report.messages,
        1 + 2 * FLUSHED_FRAMES,
        "header + particles + energy"
    );
    assert!(
        report.bytes_lost > 100_000,
        "a large part of the unfinished chunk is on disk, and lost: {report:?}"
    );
    assert!(
        report.warning.contains("no summary")
            && report
                .warning
                .contains(&format!("{} bytes", report.bytes_lost)),
        "{}",
        report.warning
    );
    assert_eq!(r.run_end().unwrap(), None);
}

#[test]
fn a_file_cut_mid_record_recovers_every_chunk_before_the_cut() {
    let dir = tempfile::tempdir().unwrap();
    let (_, bytes, chunks) = chunked_run(dir.path(), Compression::Lz4);
    let expected: Vec<_> = (0..40).map(|k| particle_frame(30, k)).collect();
    for cut_chunk in [1, chunks.len() / 2, chunks.len() - 1] {
        let (start, len) = chunks[cut_chunk];
        let cut_path = dir.path().join(format!("cut{cut_chunk}.mcap"));
        std::fs::write(&cut_path, &bytes[..(start + len / 2) as usize]).unwrap();
        let r = TrajectoryReader::open(&cut_path).unwrap();
        let report = r.recovery().unwrap();
        assert_eq!(report.complete_chunks, cut_chunk as u64);
        assert_eq!(report.bytes_lost, len / 2, "exactly the half chunk is lost");
        let frames = all_particles(&r);
        assert!(!frames.is_empty());
        assert_eq!(
            frames[..],
            expected[..frames.len()],
            "recovered frames are an intact prefix"
        );
    }
    // Cut inside the summary: every message survives, only the index is rebuilt.
    let summary_cut = dir.path().join("summary_cut.mcap");
    std::fs::write(&summary_cut, &bytes[..bytes.len() - 40]).unwrap();
    let r = TrajectoryReader::open(&summary_cut).unwrap();
    assert_eq!(r.recovery().unwrap().bytes_lost, 0);
    let warning = &r.recovery().unwrap().warning;
    assert!(warning.contains("no data was lost"), "{warning}");
    assert_eq!(all_particles(&r), expected);
    // Cut before the first chunk ends: nothing to recover, and the error says so.
    let early = dir.path().join("early.mcap");
    std::fs::write(&early, &bytes[..(chunks[0].0 + 20) as usize]).unwrap();
    let err = TrajectoryReader::open(&early).unwrap_err().to_string();
    assert!(
        err.contains("no complete chunk") && err.contains("early.mcap"),
        "{err}"
    );
}

#[test]
fn a_flipped_byte_inside_a_chunk_is_a_crc_error_naming_the_offset() {
    let dir = tempfile::tempdir().unwrap();
    for compression in [Compression::None, Compression::Zstd] {
        let opts = WriterOptions {
            compression,
            chunk_size: 8 << 10,
        };
        let path = write_run(dir.path(), &format!("{compression:?}.mcap"), 30, 40, opts);
        let mut bytes = std::fs::read(&path).unwrap();
        let chunks = chunk_offsets(&bytes);
        let (start, len) = chunks[chunks.len() / 2];
        // Well past the chunk header (about 50 bytes): a byte of the records.
        bytes[(start + len - 100) as usize] ^= 0x01;
        std::fs::write(&path, &bytes).unwrap();
        let r = TrajectoryReader::open(&path).unwrap();
        let results: Vec<_> = r.particle_frames(TimeWindow::ALL, 1).unwrap().collect();
        let err = results
            .iter()
            .find_map(|f| f.as_ref().err())
            .expect("the damage is detected")
            .to_string();
        assert!(err.contains(&format!("byte offset {start}")), "{err}");
        assert!(err.contains(&path.display().to_string()), "{err}");
        if compression == Compression::None {
            assert!(err.contains("CRC mismatch"), "{err}");
        }
        // The same damage in a file without summary is found while scanning.
        let cut = dir.path().join("nosummary.mcap");
        std::fs::write(&cut, &bytes[..(chunks.last().unwrap().0 + 5) as usize]).unwrap();
        let err = TrajectoryReader::open(&cut).unwrap_err().to_string();
        assert!(err.contains(&format!("byte offset {start}")), "{err}");
    }
}

#[test]
fn a_damaged_chunk_length_in_a_finished_file_is_an_error_naming_the_offset() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_run(
        dir.path(),
        "run.mcap",
        30,
        40,
        WriterOptions {
            compression: Compression::None,
            chunk_size: 8 << 10,
        },
    );
    let mut bytes = std::fs::read(&path).unwrap();
    let chunks = chunk_offsets(&bytes);
    let (start, _) = chunks[3];
    bytes[start as usize + 1..start as usize + 9].copy_from_slice(&(1u64 << 62).to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let r = TrajectoryReader::open(&path).unwrap();
    let err = r
        .particle_frames(TimeWindow::ALL, 1)
        .unwrap()
        .find_map(Result::err)
        .unwrap()
        .to_string();
    assert!(
        err.contains(&format!("byte offset {start}")) && err.contains("chunk"),
        "{err}"
    );
}

#[test]
fn a_newer_major_version_is_refused_before_the_header_is_decoded() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("future.mcap");
    // Version fields, then bytes no current layout can decode.
    let mut payload = Vec::new();
    payload.extend_from_slice(&(FORMAT_MAJOR + 1).to_le_bytes());
    payload.extend_from_slice(&3u16.to_le_bytes());
    payload.extend_from_slice(&[0xFF; 3]);
    write_raw(&path, &payload, &[], &[]);
    let err = TrajectoryReader::open(&path).unwrap_err();
    assert!(
        matches!(err, FormatError::NewerMajorVersion { found_major, found_minor: 3, .. } if found_major == FORMAT_MAJOR + 1)
    );
    let text = err.to_string();
    assert!(
        text.contains(&format!("{}.3 is newer", FORMAT_MAJOR + 1)) && text.contains("future.mcap"),
        "{text}"
    );
    // An older or equal major with a newer minor is read.
    let mut h = header(2);
    h.format_minor = FORMAT_MINOR + 1;
    let mut payload = encode_header(&h).unwrap();
    payload.extend_from_slice(b"fields appended by minor version 1");
    write_raw(&path, &payload, &[], &[]);
    assert_eq!(TrajectoryReader::open(&path).unwrap().header(), &h);
}

#[test]
fn not_an_mcap_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.txt");
    std::fs::write(&path, "just text, not a trajectory").unwrap();
    let err = TrajectoryReader::open(&path).unwrap_err().to_string();
    assert!(
        err.contains("not an MCAP file") && err.contains("byte offset 0"),
        "{err}"
    );
    let err = TrajectoryReader::open(&dir.path().join("missing.mcap"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("missing.mcap"), "{err}");
}

#[test]
fn a_file_being_written_reads_up_to_its_last_flush() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("live.mcap");
    let opts = WriterOptions {
        // LZ4 streams its output block by block, so the open chunk grows on disk.
        compression: Compression::Lz4,
        chunk_size: 64 << 20,
    };
    let n = 12_000; // frames of ~620 kB: four unflushed ones overflow the 1 MiB write buffer
    let mut w = TrajectoryWriter::create(&path, &header(n), opts).unwrap();
    w.flush().unwrap();
    for round in 0..3u64 {
        // Flushed frames are readable while the writer holds more, unflushed, in an open chunk.
        for k in 0..4 {
            w.write_particles(&particle_frame(n, 8 * round + k))
                .unwrap();
        }
        w.flush().unwrap();
        for k in 4..8 {
            w.write_particles(&particle_frame(n, 8 * round + k))
                .unwrap();
        }
        let r = TrajectoryReader::open(&path).unwrap();
        assert!(
            r.recovery().unwrap().bytes_lost > 100_000,
            "part of the open chunk is on disk"
        );
        let steps: Vec<u64> = all_particles(&r).iter().map(|f| f.step / 100).collect();
        // Every earlier round (flushed at its end) and this round's first four frames.
        assert_eq!(
            steps,
            (0..8 * round + 4).collect::<Vec<_>>(),
            "round {round}"
        );
        w.flush().unwrap();
    }
    w.finish().unwrap();
    let r = TrajectoryReader::open(&path).unwrap();
    assert!(r.recovery().is_none());
    assert_eq!(all_particles(&r).len(), 24);
}
