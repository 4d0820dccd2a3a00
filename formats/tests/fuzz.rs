//! Random bytes and random mutations of valid files never panic the reader: every outcome
//! is a frame or an error.

mod common;

use std::sync::OnceLock;

use chute_formats::*;
use proptest::prelude::*;

/// A small valid file for each compression, written once.
fn valid_files() -> &'static [Vec<u8>; 3] {
    static FILES: OnceLock<[Vec<u8>; 3]> = OnceLock::new();
    FILES.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        [Compression::None, Compression::Lz4, Compression::Zstd].map(|compression| {
            let opts = WriterOptions {
                compression,
                chunk_size: 2 << 10,
            };
            let path = common::write_run(dir.path(), "base.mcap", 6, 8, opts);
            std::fs::read(path).unwrap()
        })
    })
}

/// Opens `bytes` as a file and reads every channel, returning how many items came back
/// (frames or errors); a panic fails the property.
fn read_everything(bytes: &[u8]) -> usize {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fuzz.mcap");
    std::fs::write(&path, bytes).unwrap();
    let Ok(r) = TrajectoryReader::open(&path) else {
        return 0;
    };
    let mut items = r.channels().len();
    if let Ok(frames) = r.particle_frames(TimeWindow::ALL, 1) {
        items += frames.count();
    }
    if let Ok(frames) = r.contact_frames(
        TimeWindow {
            t_min: 0.0,
            t_max: 0.05,
        },
        2,
    ) {
        items += frames.count();
    }
    items += r.energy().map_or(1, |e| e.len());
    items += usize::from(r.last_checkpoint().is_ok()) + usize::from(r.run_end().is_ok());
    // Verification reads every chunk: it reports damage, never panics, and counts no more
    // sound chunks than there are.
    let v = r.verify();
    assert!(v.sound_chunks <= v.chunks && v.sound_bytes <= r.file_size());
    assert_eq!(v.error.is_none(), v.sound_chunks == v.chunks);
    items
}

/// The fast frame decoders and bincode agree: both fail, or both give the same frame
/// (compared through its encoding, so NaN payloads compare bit for bit).
fn decoders_agree(bytes: &[u8]) -> Result<(), TestCaseError> {
    let fast = decode_particles(bytes).map(|f| encode_particles(&f).unwrap());
    let reference = codec::decode_particles_bincode(bytes).map(|f| encode_particles(&f).unwrap());
    prop_assert_eq!(fast.ok(), reference.ok());
    let fast = decode_contacts(bytes).map(|f| encode_contacts(&f).unwrap());
    let reference = codec::decode_contacts_bincode(bytes).map(|f| encode_contacts(&f).unwrap());
    prop_assert_eq!(fast.ok(), reference.ok());
    Ok(())
}

/// A frame payload of `n` particles (or contacts) with arbitrary bits, to be damaged.
fn frame_bytes(n: usize, bits: &[u32], contacts: bool) -> Vec<u8> {
    let f = |k: usize| f32::from_bits(bits[k % bits.len()]);
    if contacts {
        let c = ContactFrame {
            step: 3,
            time: 0.5,
            i: (0..n).map(|k| bits[k % bits.len()]).collect(),
            j: (0..n).map(|k| bits[(k + 1) % bits.len()]).collect(),
            force: (0..n).map(|k| [f(k), f(k + 1), f(k + 2)]).collect(),
            point: (0..n).map(|k| [f(k + 3), f(k), f(k + 1)]).collect(),
        };
        encode_contacts(&c).unwrap()
    } else {
        let p = ParticleFrame {
            step: 3,
            time: 0.5,
            positions: (0..n).map(|k| [f(k), f(k + 1), f(k + 2)]).collect(),
            orientations: (0..n)
                .map(|k| [f(k), f(k + 1), f(k + 2), f(k + 3)])
                .collect(),
            velocities: (0..n).map(|k| [f(k + 2), f(k + 1), f(k)]).collect(),
            angular_velocities: (0..n).map(|k| [f(k + 1), f(k), f(k + 2)]).collect(),
        };
        encode_particles(&p).unwrap()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn fast_frame_decoders_agree_with_bincode(
        n in 0usize..20,
        bits in proptest::collection::vec(any::<u32>(), 1..16),
        contacts in any::<bool>(),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..4),
        cut in proptest::option::of(any::<prop::sample::Index>()),
        trailing in proptest::collection::vec(any::<u8>(), 0..8),
    ) {
        let mut bytes = frame_bytes(n, &bits, contacts);
        decoders_agree(&bytes)?;
        prop_assert!(decode_particles(&bytes).is_ok() || contacts);
        for (at, value) in edits {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        if let Some(cut) = cut {
            bytes.truncate(cut.index(bytes.len()));
        }
        bytes.extend_from_slice(&trailing);
        decoders_agree(&bytes)?;
    }

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..4096), magic in any::<bool>()) {
        let mut bytes = bytes;
        if magic && bytes.len() >= 8 {
            // Past the magic check, so the record parser sees the random bytes.
            bytes[..8].copy_from_slice(b"\x89MCAP0\r\n");
        }
        read_everything(&bytes);
    }

    #[test]
    fn mutated_files_never_panic(
        which in 0usize..3,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in proptest::option::of(any::<prop::sample::Index>()),
    ) {
        let mut bytes = valid_files()[which].clone();
        for (at, value) in edits {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        if let Some(cut) = cut {
            bytes.truncate(cut.index(bytes.len()));
        }
        read_everything(&bytes);
    }
}

#[test]
fn the_unmutated_base_files_read_completely() {
    // Guards the property tests above: the base files must be fully readable, so mutations
    // start from a file that exercises every code path.
    for bytes in valid_files() {
        // 6 channels + 8 particle frames + 3 contact frames in [0, 0.05] at stride 2
        // + 8 energy samples + checkpoint + run end.
        assert_eq!(read_everything(bytes), 6 + 8 + 2 + 8 + 2);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("base.mcap");
        std::fs::write(&path, bytes).unwrap();
        let v = TrajectoryReader::open(&path).unwrap().verify();
        assert!(v.error.is_none() && v.chunks > 1, "{v:?}");
        assert!(
            v.sound_chunks == v.chunks && v.sound_bytes < bytes.len() as u64,
            "{v:?}"
        );
    }
}
