//! The summary of a trajectory file, the one `chute-sim info` and `chute-cg summary` both
//! print: the header, the channels, the particle frames, how the run ended and its regime.
//! A file without an end record (a killed run, or one still running) is judged here, by
//! the run's own monitor over its energy samples, so both programs give it one verdict.

use std::fmt::Write as _;
use std::path::Path;

use chute_formats::{channels, EndReason, EnergySample, FormatError, RunHeader, TrajectoryReader};

use crate::verdict::{regime_name, statistics_lines, Drive, Monitor, Sample, Settings, Verdict};

/// The verdict of a file that has no end record: its energy samples replayed through the
/// regime monitor with the default window and tolerances, judged at its last sample.
pub fn estimated_verdict(header: &RunHeader, samples: &[EnergySample]) -> Verdict {
    let drive = Drive::of_run(header);
    let mut monitor = Monitor::new(drive, Settings::default_for(&drive));
    for s in Sample::all_of(samples, header.particle_species.len()) {
        monitor.push(s);
    }
    monitor.finish(samples.last().map_or(0.0, |s| s.time))
}

/// How a run ended, in words (a blow-up with where and why).
pub fn end_reason_text(reason: &EndReason) -> String {
    match reason {
        EndReason::BlowUp {
            step,
            particle,
            message,
        } => format!("blow-up (at step {step}, particle {particle}: {message}); the file ends"),
        other => other.name().to_string(),
    }
}

/// The summary of the file `reader` has open (from `path`), one line per item, each
/// ending in a newline.
pub fn summarize(path: &Path, reader: &TrajectoryReader) -> Result<String, FormatError> {
    let mut out = String::new();
    write_header(&mut out, path, reader);
    write_channels(&mut out, reader);
    write_end(&mut out, reader)?;
    Ok(out)
}

/// The file, the run, the scene, the particles and the time step.
fn write_header(out: &mut String, path: &Path, reader: &TrajectoryReader) {
    let h = reader.header();
    let size = reader.file_size();
    let mib = size as f64 / (1 << 20) as f64;
    let _ = writeln!(
        out,
        "file          {} ({size} bytes, {mib:.1} MiB)",
        path.display()
    );
    let _ = writeln!(
        out,
        "format        {}.{}, written by {}",
        h.format_major, h.format_minor, h.software_version
    );
    let _ = writeln!(
        out,
        "run           id {:016x}, part {}, seed {}",
        h.run_id, h.part, h.seed
    );
    let _ = writeln!(
        out,
        "scene         θ = {}°, box {:?} [{}], periodic {:?}, gravity {:?}",
        h.inclination_deg, h.box_size, h.units.length, h.periodic, h.gravity
    );
    let wall = h.wall_y.map_or("none".to_string(), |y| format!("y = {y}"));
    let _ = writeln!(
        out,
        "particles     {} flowing, {} species, {} base spheres, wall at {wall}",
        h.particle_species.len(),
        h.species.len(),
        h.base.centres.len(),
    );
    for (n, s) in h.species.iter().enumerate() {
        let zeta = (s.core_length + 2.0 * s.radius) / (2.0 * s.radius);
        let _ = writeln!(
            out,
            "  species {n}   r = {}, L_c = {}, ζ = {zeta:.3}, ρ_p = {}, m = {:.6e}",
            s.radius, s.core_length, s.density, s.mass
        );
    }
    let _ = writeln!(
        out,
        "time step     Δt = {:.4e}, particle frames every {} steps, contacts every {} steps",
        h.dt, h.particle_interval, h.contact_interval
    );
    if let Some(r) = reader.recovery() {
        let _ = writeln!(out, "recovered     {}", r.warning);
    }
}

/// One row per channel, then the particle frames' count and time range.
fn write_channels(out: &mut String, reader: &TrajectoryReader) {
    let _ = writeln!(out, "channels:");
    let _ = writeln!(
        out,
        "  {:<12} {:>10} {:>14} {:>14} {:>14} {:>12}",
        "topic", "messages", "first t", "last t", "bytes", "bytes/msg"
    );
    let mut frames = None;
    for c in reader.channels() {
        let per = c.bytes.checked_div(c.message_count).unwrap_or(0);
        let _ = writeln!(
            out,
            "  {:<12} {:>10} {:>14.6} {:>14.6} {:>14} {:>12}",
            c.topic, c.message_count, c.first_time, c.last_time, c.bytes, per
        );
        if c.topic == channels::PARTICLES && c.message_count > 0 {
            frames = Some((c.message_count, c.first_time, c.last_time));
        }
    }
    let _ = match frames {
        Some((n, a, b)) => writeln!(out, "frames        {n} particle frames, t = {a} .. {b}"),
        None => writeln!(out, "frames        no particle frames"),
    };
}

/// How the run ended and its regime with the statistics behind it: the end record's, or
/// the [`estimated_verdict`] of a file without one.
fn write_end(out: &mut String, reader: &TrajectoryReader) -> Result<(), FormatError> {
    let (regime, detail, statistics, how) = match reader.run_end()? {
        Some(end) => {
            let _ = writeln!(
                out,
                "ended         {} at step {} (t = {:.4}) after {:.1} s",
                end_reason_text(&end.reason),
                end.step,
                end.time,
                end.wall_seconds
            );
            (end.regime, end.regime_detail, end.statistics, "")
        }
        None => {
            let _ = writeln!(
                out,
                "ended         no end record (run killed or still running)"
            );
            let v = estimated_verdict(reader.header(), &reader.energy()?);
            let how = " (judged from the energy series, default window and tolerances)";
            (v.regime, v.detail, v.statistics, how)
        }
    };
    let _ = writeln!(out, "regime        {}{how}: {detail}", regime_name(regime));
    for line in statistics.iter().flat_map(statistics_lines) {
        let _ = writeln!(out, "  {line}");
    }
    Ok(())
}
