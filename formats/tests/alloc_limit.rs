//! Hostile length prefixes never cause a large allocation: a counting allocator records the
//! peak heap use while decoding damaged payloads and files.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use chute_formats::*;

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
        PEAK.fetch_max(now, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: `ptr` came from `alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Peak heap growth (bytes above the level at the start) while running `f`.
fn peak_during<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = CURRENT.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let out = f();
    (out, PEAK.load(Ordering::Relaxed) - base)
}

/// Allowed peak: a few MiB of buffers (serde preallocates at most 1 MiB per Vec, the
/// decompression buffer starts at most at 8 MiB), far below the sizes the prefixes claim.
const LIMIT: usize = 24 << 20;

// One test function: the counters are process-wide, parallel tests would disturb them.
#[test]
fn hostile_length_prefixes_stay_under_the_allocation_limit() {
    let frame = common::particle_frame(4, 1);
    let good = encode_particles(&frame).unwrap();
    // The positions count sits after step and time (bytes 16..24).
    for claimed in [u64::MAX, 1 << 61, 1 << 28, 100_000_000, 5] {
        let mut bad = good.clone();
        bad[16..24].copy_from_slice(&claimed.to_le_bytes());
        let (result, peak) = peak_during(|| decode_particles(&bad));
        assert!(
            result.is_err(),
            "claimed {claimed} positions in a {} byte payload",
            bad.len()
        );
        assert!(
            peak < LIMIT,
            "claimed {claimed}: peak allocation {peak} bytes"
        );
    }

    // The bincode path (checkpoints): the positions count follows step, time and the
    // backend string "cpu" (u64 length + 3 bytes), at bytes 27..35.
    let checkpoint = encode_checkpoint(&common::checkpoint(2, 0)).unwrap();
    assert_eq!(
        u64::from_le_bytes(checkpoint[27..35].try_into().unwrap()),
        2
    );
    for claimed in [u64::MAX, 1 << 61, 100_000_000] {
        let mut bad = checkpoint.clone();
        bad[27..35].copy_from_slice(&claimed.to_le_bytes());
        let (result, peak) = peak_during(|| decode_checkpoint(&bad));
        assert!(result.is_err(), "claimed {claimed} checkpoint positions");
        assert!(
            peak < LIMIT,
            "checkpoint claiming {claimed}: peak allocation {peak} bytes"
        );
    }

    // A frame prefix inside a file: the chunk CRC is zeroed ("not computed") so the damage
    // reaches the decoder, which must fail cleanly.
    let dir = tempfile::tempdir().unwrap();
    let opts = WriterOptions {
        compression: Compression::None,
        chunk_size: 1 << 20,
    };
    let path = common::write_run(dir.path(), "run.mcap", 4, 3, opts);
    let mut bytes = std::fs::read(&path).unwrap();
    let at = find(&bytes, &good[..16]).expect("frame 1 is stored uncompressed");
    bytes[at + 16..at + 24].copy_from_slice(&(1u64 << 40).to_le_bytes());
    let (start, _) = common::chunk_offsets(&bytes)[0];
    // Chunk header: opcode, length, start, end, uncompressed size, then the CRC.
    let crc_at = start as usize + 1 + 8 + 8 + 8 + 8;
    bytes[crc_at..crc_at + 4].copy_from_slice(&0u32.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let (errors, peak) = peak_during(|| {
        let r = TrajectoryReader::open(&path).unwrap();
        r.particle_frames(TimeWindow::ALL, 1)
            .unwrap()
            .filter(Result::is_err)
            .count()
    });
    assert_eq!(errors, 1);
    assert!(
        peak < LIMIT,
        "damaged frame in a file: peak allocation {peak} bytes"
    );

    // A chunk claiming 2 GiB of uncompressed data it does not hold.
    let size_at = start as usize + 1 + 8 + 8 + 8;
    bytes[size_at..size_at + 8].copy_from_slice(&(2u64 << 30).to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let (result, peak) = peak_during(|| TrajectoryReader::open(&path).map(|_| ()));
    let err = result.unwrap_err().to_string();
    assert!(err.contains("byte offset"), "{err}");
    assert!(
        peak < LIMIT,
        "hostile chunk size: peak allocation {peak} bytes"
    );

    // A record length of 2^62 in a file without summary.
    let cut = &mut bytes[..start as usize + 100];
    cut[start as usize + 1..start as usize + 9].copy_from_slice(&(1u64 << 62).to_le_bytes());
    std::fs::write(&path, &*cut).unwrap();
    let (result, peak) = peak_during(|| TrajectoryReader::open(&path).map(|_| ()));
    assert!(result.is_err());
    assert!(
        peak < LIMIT,
        "hostile record length: peak allocation {peak} bytes"
    );
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}
