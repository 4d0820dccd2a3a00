//! The names of a run's parts: a run resumed from its checkpoints continues in files beside
//! its first, `run.mcap` → `run.part1.mcap` → `run.part2.mcap` (same run id, the header's
//! part number the one in the name). Writers (`chute-sim resume`) and readers (`chute-cg`,
//! `chute-sim judge`) find a run's parts by these names.

use std::path::{Path, PathBuf};

/// `dir/run.mcap` for `dir/run.partK.mcap` (or `dir/run.mcap` itself).
pub fn first_part_path(path: &Path) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let base = match stem.rsplit_once(".part") {
        Some((b, k)) if !k.is_empty() && k.bytes().all(|c| c.is_ascii_digit()) => b.to_string(),
        _ => stem,
    };
    path.with_file_name(format!("{base}.mcap"))
}

/// Path of part `part` of the run whose first part is `first`.
pub fn part_path(first: &Path, part: u32) -> PathBuf {
    if part == 0 {
        return first.to_path_buf();
    }
    let stem = first
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    first.with_file_name(format!("{stem}.part{part}.mcap"))
}

/// The existing part files of the run whose first part is `first`, in order, up to the
/// first one missing.
pub fn parts_of(first: &Path) -> Vec<PathBuf> {
    (0..)
        .map(|k| part_path(first, k))
        .take_while(|p| p.exists())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_names_round_trip() {
        let first = first_part_path(Path::new("out/run.part3.mcap"));
        assert_eq!(first, PathBuf::from("out/run.mcap"));
        assert_eq!(
            first_part_path(Path::new("a.mcap")),
            PathBuf::from("a.mcap")
        );
        // A name that only looks like a part ("part" without a number) is a first part.
        assert_eq!(
            first_part_path(Path::new("x/b.part.mcap")),
            PathBuf::from("x/b.part.mcap")
        );
        assert_eq!(part_path(&first, 4), PathBuf::from("out/run.part4.mcap"));
        assert_eq!(part_path(&first, 0), first);
        assert_eq!(first_part_path(&part_path(&first, 7)), first);
    }

    #[test]
    fn parts_of_stops_at_the_first_gap() {
        let dir = std::env::temp_dir().join(format!("chute-parts-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let first = dir.join("run.mcap");
        for k in [0, 1, 3] {
            std::fs::write(part_path(&first, k), b"").unwrap();
        }
        assert_eq!(parts_of(&first), vec![first.clone(), part_path(&first, 1)]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
