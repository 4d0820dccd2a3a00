//! `chute-cg summary`: what a trajectory file holds, in a few lines.

use std::fmt::Write as _;
use std::path::Path;

use chute_formats::{channels, EnergySample, RunHeader, TrajectoryReader};
use chute_regime::{Drive, Monitor, Sample, Settings, Verdict};

use crate::error::CgError;

/// The regime of a file that has no end record (a killed run, or one still running): its
/// energy samples replayed through the regime monitor of `chute-regime` (the one chute-sim
/// judges its runs with) with the default window and tolerances, judged at its last sample.
pub fn regime_from_energy(header: &RunHeader, samples: &[EnergySample]) -> Verdict {
    let drive = Drive::of_run(header);
    let mut monitor = Monitor::new(drive, Settings::default_for(&drive));
    for s in Sample::all_of(samples, header.particle_species.len()) {
        monitor.push(s);
    }
    monitor.finish(samples.last().map_or(0.0, |s| s.time))
}

/// Human-readable summary of one trajectory file.
pub fn summarize(path: &Path) -> Result<String, CgError> {
    let reader = TrajectoryReader::open(path)?;
    let h = reader.header();
    let mut out = String::new();
    let _ = writeln!(out, "file          {}", path.display());
    let _ = writeln!(
        out,
        "size          {} bytes ({:.1} MiB)",
        reader.file_size(),
        reader.file_size() as f64 / (1 << 20) as f64
    );
    let _ = writeln!(
        out,
        "format        {}.{}, written by {}",
        h.format_major, h.format_minor, h.software_version
    );
    let _ = writeln!(
        out,
        "run           id {}, part {}, seed {}",
        h.run_id, h.part, h.seed
    );
    let _ = writeln!(
        out,
        "scene         θ = {}°, box {:?} [{}], periodic {:?}, gravity {:?}",
        h.inclination_deg, h.box_size, h.units.length, h.periodic, h.gravity
    );
    let _ = writeln!(
        out,
        "particles     {} flowing, {} species, {} base spheres, wall at {}",
        h.particle_species.len(),
        h.species.len(),
        h.base.centres.len(),
        h.wall_y.map_or("none".to_string(), |y| format!("y = {y}"))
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
        "time step     dt = {}, particle frames every {} steps, contacts every {} steps",
        h.dt, h.particle_interval, h.contact_interval
    );
    if let Some(r) = reader.recovery() {
        let _ = writeln!(out, "RECOVERED     {}", r.warning);
    }
    let _ = writeln!(out, "channels:");
    let _ = writeln!(
        out,
        "  {:<12} {:>10} {:>14} {:>14} {:>14} {:>12}",
        "topic", "messages", "first t", "last t", "bytes", "bytes/msg"
    );
    let mut frames = 0;
    let mut range = None;
    for c in reader.channels() {
        let per = c.bytes.checked_div(c.message_count).unwrap_or(0);
        let _ = writeln!(
            out,
            "  {:<12} {:>10} {:>14.6} {:>14.6} {:>14} {:>12}",
            c.topic, c.message_count, c.first_time, c.last_time, c.bytes, per
        );
        if c.topic == channels::PARTICLES {
            frames = c.message_count;
            range = Some((c.first_time, c.last_time));
        }
    }
    match range {
        Some((a, b)) if frames > 0 => {
            let _ = writeln!(
                out,
                "frames        {frames} particle frames, t = {a} .. {b}"
            );
        }
        _ => {
            let _ = writeln!(out, "frames        no particle frames");
        }
    }
    match reader.run_end()? {
        Some(end) => {
            let _ = writeln!(
                out,
                "ended         step {}, t = {}: {:?}, {:.1} s wall clock",
                end.step, end.time, end.reason, end.wall_seconds
            );
            let _ = writeln!(out, "regime        {:?}: {}", end.regime, end.regime_detail);
        }
        None => {
            let v = regime_from_energy(h, &reader.energy()?);
            let _ = writeln!(
                out,
                "ended         no end record (run killed or still running)"
            );
            let _ = writeln!(
                out,
                "regime        {:?} (judged by chute-cg from the energy series, default window and tolerances): {}",
                v.regime,
                v.detail
            );
        }
    }
    Ok(out)
}
