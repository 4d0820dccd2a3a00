//! `chute-cg summary`: what a trajectory file holds, in a few lines.

use std::fmt::Write as _;
use std::path::Path;

use chute_formats::{channels, EnergySample, Regime, TrajectoryReader};

use crate::error::CgError;

/// Regime from the kinetic-energy series when the file has no end record: compares the
/// mean energy of the last quarter with the quarter before it.
pub fn regime_from_energy(samples: &[EnergySample]) -> (Regime, String) {
    if samples.len() < 8 {
        return (
            Regime::Undetermined,
            format!("{} energy samples: too few to judge", samples.len()),
        );
    }
    let energy = |s: &EnergySample| s.translational + s.rotational;
    let quarter = samples.len() / 4;
    let mean = |slice: &[EnergySample]| slice.iter().map(energy).sum::<f64>() / slice.len() as f64;
    let last = mean(&samples[samples.len() - quarter..]);
    let before = mean(&samples[samples.len() - 2 * quarter..samples.len() - quarter]);
    let peak = samples.iter().map(energy).fold(0.0, f64::max);
    // Thresholds: a 10% rise between consecutive quarters is growth; an energy below 1% of
    // its peak that still falls is decay to rest.
    let detail = format!(
        "mean kinetic energy {last:.4e} in the last quarter, {before:.4e} in the one before (peak {peak:.4e})"
    );
    let regime = if last > 1.1 * before {
        Regime::Accelerating
    } else if last < 0.01 * peak && last <= before {
        Regime::Arrested
    } else {
        Regime::Steady
    };
    (regime, detail)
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
            let (regime, detail) = regime_from_energy(&reader.energy()?);
            let _ = writeln!(
                out,
                "ended         no end record (run killed or still running)"
            );
            let _ = writeln!(
                out,
                "regime        {regime:?} (estimated by chute-cg from the energy series): {detail}"
            );
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(f: impl Fn(usize) -> f64) -> Vec<EnergySample> {
        (0..40)
            .map(|k| EnergySample {
                step: k as u64,
                time: k as f64,
                translational: f(k),
                rotational: 0.0,
                mean_velocity_x: 0.0,
                base_traction: None,
            })
            .collect()
    }

    #[test]
    fn regimes_of_simple_series() {
        assert_eq!(
            regime_from_energy(&series(|k| 1.0 + 0.1 * k as f64)).0,
            Regime::Accelerating
        );
        assert_eq!(
            regime_from_energy(&series(|k| 5.0 + (k % 2) as f64 * 0.01)).0,
            Regime::Steady
        );
        assert_eq!(
            regime_from_energy(&series(|k| (-(k as f64)).exp())).0,
            Regime::Arrested
        );
        assert_eq!(
            regime_from_energy(&series(|_| 1.0)[..3]).0,
            Regime::Undetermined
        );
    }
}
