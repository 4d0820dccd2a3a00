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

/// Seconds before the time limit at which Slurm sends the task SIGTERM (`--signal`), so
/// that the run stops at its next output step with a checkpoint and an end record (as on
/// Ctrl-C) before Slurm's own SIGTERM and SIGKILL; a tenth of `--time` when that is
/// shorter, never under Slurm's resolution of a minute.
pub const WARNING_SECONDS: u64 = 300;

/// Characters that need no quoting, in the shell or in an `#SBATCH` line.
fn plain(text: &str) -> bool {
    !text.is_empty()
        && text
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-.:/,%@+=".contains(c))
}

/// `text` as one word for the shell: bare when plain, else in single quotes.
pub fn shell_quoted(text: &str) -> String {
    if plain(text) {
        return text.to_string();
    }
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// `text` as one value of an `#SBATCH` line, which sbatch splits at spaces and cuts at
/// `#`: bare when plain, else in double quotes with `\`, `"` and `#` escaped.
fn sbatch_quoted(text: &str) -> String {
    if plain(text) {
        return text.to_string();
    }
    let mut quoted = String::from('"');
    for c in text.chars() {
        if matches!(c, '\\' | '"' | '#') {
            quoted.push('\\');
        }
        quoted.push(c);
    }
    quoted.push('"');
    quoted
}

/// A path as text (with replacement characters where it is not UTF-8).
fn text_of(path: &Path) -> String {
    path.display().to_string()
}

/// Refuses a value with a line break (or a NUL), which would end the script's line and
/// start a shell command of its own.
fn refuse_line_breaks(what: &str, value: &str) -> Result<(), SweepError> {
    if value.contains(['\n', '\r', '\0']) {
        return Err(SweepError::Usage(format!(
            "{what} {value:?} holds a line break: a job script takes values of one line"
        )));
    }
    Ok(())
}

/// Seconds of a Slurm time limit (`minutes`, `MM:SS`, `HH:MM:SS`, `D-HH`, `D-HH:MM`,
/// `D-HH:MM:SS`), or `None` when it is not one.
pub fn slurm_seconds(limit: &str) -> Option<u64> {
    let (days, rest) = match limit.split_once('-') {
        Some((d, r)) => (d.parse::<u64>().ok()?, r),
        None => (0, limit),
    };
    let parts: Vec<u64> = rest
        .split(':')
        .map(|p| p.parse::<u64>().ok())
        .collect::<Option<_>>()?;
    let (h, m, s) = match (limit.contains('-'), parts.as_slice()) {
        (false, [m]) => (0, *m, 0),
        (false, [m, s]) => (0, *m, *s),
        (_, [h, m, s]) => (*h, *m, *s),
        (true, [h]) => (*h, 0, 0),
        (true, [h, m]) => (*h, *m, 0),
        _ => return None,
    };
    days.checked_mul(86_400)?
        .checked_add(h.checked_mul(3600)?)?
        .checked_add(m.checked_mul(60)?)?
        .checked_add(s)
}

/// The `--signal` warning time for a time limit of `limit` seconds (unknown: `None`).
fn warning_seconds(limit: Option<u64>) -> u64 {
    limit.map_or(WARNING_SECONDS, |l| (l / 10).clamp(60, WARNING_SECONDS))
}

/// The script for `tasks` points (or chains) of the sweep file `sweep` writing into `dir`
/// (both absolute, as the tasks may start elsewhere); every value is quoted, and one with
/// a line break or a time limit Slurm would not read is refused.
pub fn script(
    sweep: &Path,
    dir: &Path,
    tasks: usize,
    o: &SlurmOptions,
) -> Result<String, SweepError> {
    let unit = if o.by_chain { "chain" } else { "point" };
    let values = [
        ("the sweep file", text_of(sweep)),
        ("the output folder", text_of(dir)),
        ("the program", text_of(&o.program)),
        ("--partition", o.partition.clone().unwrap_or_default()),
        ("--time", o.time.clone().unwrap_or_default()),
    ];
    for (what, value) in &values {
        refuse_line_breaks(what, value)?;
    }
    let limit = match &o.time {
        Some(t) => Some(slurm_seconds(t).ok_or_else(|| {
            SweepError::Usage(format!(
                "--time {t:?}: not a Slurm time limit (minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS)"
            ))
        })?),
        None => None,
    };
    let logs = format!("{}/slurm/%A_%a.out", text_of(dir));
    let mut lines = vec![
        "#!/bin/bash".to_string(),
        format!(
            "# chute-sim sweep {}: one array task per {unit}.",
            text_of(sweep)
        ),
        "#SBATCH --job-name=chute-sweep".to_string(),
        format!("#SBATCH --array=0-{}", tasks.saturating_sub(1)),
        format!("#SBATCH --cpus-per-task={}", o.cpus_per_task),
        format!("#SBATCH --output={}", sbatch_quoted(&logs)),
        format!("#SBATCH --signal=B:TERM@{}", warning_seconds(limit)),
    ];
    if let Some(p) = &o.partition {
        lines.push(format!("#SBATCH --partition={}", sbatch_quoted(p)));
    }
    if let Some(t) = &o.time {
        lines.push(format!("#SBATCH --time={}", sbatch_quoted(t)));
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
    Ok(lines.join("\n"))
}

/// A path in single quotes for the shell (always quoted: the script's command line reads
/// the same whatever the path).
fn quoted(path: &Path) -> String {
    format!("'{}'", text_of(path).replace('\'', r"'\''"))
}

/// Writes `dir/sweep.sbatch` (and the folder `dir/slurm` for the task logs); returns its
/// path.
pub fn write_script(
    sweep: &Path,
    dir: &Path,
    tasks: usize,
    o: &SlurmOptions,
) -> Result<PathBuf, SweepError> {
    let text = script(sweep, dir, tasks, o)?;
    let logs = dir.join("slurm");
    std::fs::create_dir_all(&logs).map_err(|source| SweepError::Io {
        path: logs.clone(),
        source,
    })?;
    let path = dir.join("sweep.sbatch");
    std::fs::write(&path, text).map_err(|source| SweepError::Io {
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
        let s = script(Path::new("/s/sw.toml"), Path::new("/o/d"), 6, &o).unwrap();
        assert!(s.contains("#SBATCH --array=0-5\n"), "{s}");
        assert!(s.contains("#SBATCH --partition=short\n"));
        assert!(s.contains("#SBATCH --gres=gpu:1\n"));
        assert!(!s.contains("--time"));
        assert!(s.contains("'/opt/chute-sim' sweep '/s/sw.toml' -o '/o/d' --point"));
        assert!(s.contains("#SBATCH --signal=B:TERM@300\n"), "{s}");
        let chains = SlurmOptions {
            by_chain: true,
            ..o
        };
        let c = script(Path::new("/s/sw.toml"), Path::new("/o/d"), 2, &chains).unwrap();
        assert!(c.contains("#SBATCH --array=0-1\n"), "{c}");
        assert!(
            c.contains("-o '/o/d' --chain \"$SLURM_ARRAY_TASK_ID\""),
            "{c}"
        );
    }

    #[test]
    fn values_are_quoted_for_sbatch_and_the_shell_and_line_breaks_refused() {
        let o = SlurmOptions {
            partition: Some("my queue #1".into()),
            time: Some("0:10:00".into()),
            cpus_per_task: 1,
            gpu: false,
            program: PathBuf::from("/opt/it's/chute-sim"),
            by_chain: false,
        };
        let s = script(Path::new("/s/sw.toml"), Path::new("/slurm out/d"), 2, &o).unwrap();
        assert!(
            s.contains("#SBATCH --output=\"/slurm out/d/slurm/%A_%a.out\"\n"),
            "{s}"
        );
        assert!(s.contains("#SBATCH --partition=\"my queue \\#1\"\n"), "{s}");
        // A tenth of a 10-minute limit.
        assert!(s.contains("#SBATCH --signal=B:TERM@60\n"), "{s}");
        assert!(s.contains("exec '/opt/it'\\''s/chute-sim' sweep"), "{s}");
        let injected = SlurmOptions {
            partition: Some("short\necho INJECTED".into()),
            ..o.clone()
        };
        let e = script(Path::new("/s/sw.toml"), Path::new("/o"), 2, &injected).unwrap_err();
        assert!(
            e.to_string()
                .contains("--partition \"short\\necho INJECTED\" holds a line break"),
            "{e}"
        );
        let folder = script(Path::new("/s/sw.toml"), Path::new("/o\nrm"), 2, &o).unwrap_err();
        assert!(folder.to_string().contains("the output folder"), "{folder}");
        let late = SlurmOptions {
            time: Some("soon".into()),
            ..o
        };
        let e = script(Path::new("/s/sw.toml"), Path::new("/o"), 2, &late).unwrap_err();
        assert!(
            e.to_string()
                .contains("--time \"soon\": not a Slurm time limit"),
            "{e}"
        );
        assert_eq!(slurm_seconds("1-02:03:04"), Some(93_784));
        assert_eq!(slurm_seconds("90"), Some(5400));
        assert_eq!(slurm_seconds("4:00:00"), Some(14_400));
        assert_eq!(shell_quoted("a b'c"), "'a b'\\''c'");
        assert_eq!(shell_quoted("/plain/path.toml"), "/plain/path.toml");
    }
}
