//! The Slurm job-array script of a sweep: one array task per point, each running
//! `chute-sim sweep SWEEP.toml -o DIR --point $SLURM_ARRAY_TASK_ID` (per chain with
//! `--chain` for a sweep with continuation, whose angles run one after the other).

use std::path::{Path, PathBuf};

use super::SweepError;

/// What the script asks Slurm for.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    /// `--partition`, when given.
    pub partition: Option<String>,
    /// `--time` limit per task (Slurm's format, such as `2:00:00`), when given.
    pub time: Option<String>,
    /// `--cpus-per-task`; each task's rayon pool gets as many threads.
    pub cpus_per_task: usize,
    /// Ask for one GPU per task (`--gres=gpu:1`).
    pub gpu: bool,
    /// The `chute-sim` program the tasks run.
    pub program: PathBuf,
    /// One task per chain (`--chain`) instead of one per point (`--point`).
    pub by_chain: bool,
}

/// A path in single quotes for the shell.
fn quoted(path: &Path) -> String {
    format!("'{}'", path.display().to_string().replace('\'', r"'\''"))
}

/// The script for `tasks` points (or chains) of the sweep file `sweep` writing into `dir`
/// (both absolute, as the tasks may start elsewhere).
pub fn script(sweep: &Path, dir: &Path, tasks: usize, o: &SlurmOptions) -> String {
    let unit = if o.by_chain { "chain" } else { "point" };
    let mut lines = vec![
        "#!/bin/bash".to_string(),
        format!(
            "# chute-sim sweep {}: one array task per {unit}.",
            sweep.display()
        ),
        "#SBATCH --job-name=chute-sweep".to_string(),
        format!("#SBATCH --array=0-{}", tasks.saturating_sub(1)),
        format!("#SBATCH --cpus-per-task={}", o.cpus_per_task),
        format!("#SBATCH --output={}/slurm/%A_%a.out", dir.display()),
    ];
    if let Some(p) = &o.partition {
        lines.push(format!("#SBATCH --partition={p}"));
    }
    if let Some(t) = &o.time {
        lines.push(format!("#SBATCH --time={t}"));
    }
    if o.gpu {
        lines.push("#SBATCH --gres=gpu:1".to_string());
    }
    lines.extend([
        "set -euo pipefail".to_string(),
        format!(
            "exec {} sweep {} -o {} --{unit} \"$SLURM_ARRAY_TASK_ID\" --threads \"${{SLURM_CPUS_PER_TASK:-{}}}\"",
            quoted(&o.program),
            quoted(sweep),
            quoted(dir),
            o.cpus_per_task
        ),
        String::new(),
    ]);
    lines.join("\n")
}

/// Writes `dir/sweep.sbatch` (and the folder `dir/slurm` for the task logs); returns its
/// path.
pub fn write_script(
    sweep: &Path,
    dir: &Path,
    tasks: usize,
    o: &SlurmOptions,
) -> Result<PathBuf, SweepError> {
    let logs = dir.join("slurm");
    std::fs::create_dir_all(&logs).map_err(|source| SweepError::Io {
        path: logs.clone(),
        source,
    })?;
    let path = dir.join("sweep.sbatch");
    std::fs::write(&path, script(sweep, dir, tasks, o)).map_err(|source| SweepError::Io {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn script_asks_for_what_was_given() {
        let o = SlurmOptions {
            partition: Some("short".into()),
            time: None,
            cpus_per_task: 4,
            gpu: true,
            program: PathBuf::from("/opt/chute-sim"),
            by_chain: false,
        };
        let s = script(Path::new("/s/sw.toml"), Path::new("/o/d"), 6, &o);
        assert!(s.contains("#SBATCH --array=0-5\n"), "{s}");
        assert!(s.contains("#SBATCH --partition=short\n"));
        assert!(s.contains("#SBATCH --gres=gpu:1\n"));
        assert!(!s.contains("--time"));
        assert!(s.contains("'/opt/chute-sim' sweep '/s/sw.toml' -o '/o/d' --point"));
        let chains = script(
            Path::new("/s/sw.toml"),
            Path::new("/o/d"),
            2,
            &SlurmOptions {
                by_chain: true,
                ..o
            },
        );
        assert!(chains.contains("#SBATCH --array=0-1\n"), "{chains}");
        assert!(chains.contains("-o '/o/d' --chain \"$SLURM_ARRAY_TASK_ID\""));
    }
}
