//! `chute-sim info`: the summary of a run file (the one `chute-cg summary` prints), the
//! check of its chunks, and as asked its energy series and its frames.

use std::io::Write;
use std::path::Path;

use chute_formats::TrajectoryReader;

/// Prints the summary of a run file (the one `chute-cg summary` prints) and, as asked, its energy series and frames; with
/// `verify`, checks every chunk too and returns whether the file is sound.
pub fn print_info(input: &Path, energy: bool, frames: bool, verify: bool) -> anyhow::Result<bool> {
    let mut out = std::io::stdout().lock();
    let r = TrajectoryReader::open(input)?;
    write!(out, "{}", chute_regime::summary::summarize(input, &r)?)?;
    let sound = if verify {
        write_verification(&mut out, &r)?
    } else {
        writeln!(out, "not verified (--fast: index only)")?;
        true
    };
    if energy {
        write_energy(&mut out, &r)?;
    }
    if frames {
        write_frames(&mut out, &r)?;
    }
    Ok(sound)
}

/// Reads every chunk, checks its CRC and says how much of the file is sound; returns
/// whether all of it is.
fn write_verification(out: &mut impl Write, r: &TrajectoryReader) -> anyhow::Result<bool> {
    let v = r.verify();
    let until = v
        .sound_until
        .map_or(String::new(), |t| format!(", messages up to t = {t:.4}"));
    match &v.error {
        None => writeln!(
            out,
            "verified: all {} chunks sound (CRC checked){until}",
            v.chunks
        )?,
        Some(e) => writeln!(
            out,
            "damaged: {} of {} chunks sound, the first {} of {} bytes{until}; then {e}",
            v.sound_chunks,
            v.chunks,
            v.sound_bytes,
            r.file_size()
        )?,
    }
    Ok(v.error.is_none())
}

/// `info --energy`: every kinetic-energy sample, per particle, with the base traction
/// (NaN where the file has none).
fn write_energy(out: &mut impl Write, r: &TrajectoryReader) -> anyhow::Result<()> {
    let n = r.header().particle_species.len().max(1) as f64;
    writeln!(
        out,
        "# time  KE_per_particle  KE_rot_per_particle  mean_vx  traction_x  traction_y  traction_z"
    )?;
    for e in r.energy()? {
        let f = e.base_traction.unwrap_or([f64::NAN; 3]);
        writeln!(
            out,
            "{:.5} {:.6e} {:.6e} {:.6e} {:.6e} {:.6e} {:.6e}",
            e.time,
            (e.translational + e.rotational) / n,
            e.rotational / n,
            e.mean_velocity_x,
            f[0],
            f[1],
            f[2]
        )?;
    }
    Ok(())
}

/// `info --frames`: one line per particle frame (height range, mean v_x) and per contact
/// frame (number of contacts).
fn write_frames(out: &mut impl Write, r: &TrajectoryReader) -> anyhow::Result<()> {
    let all = chute_formats::TimeWindow::ALL;
    writeln!(out, "# particle frames: step time y_min y_max mean_vx")?;
    for f in r.particle_frames(all, 1)? {
        let f = f?;
        let ys = f.positions.iter().map(|p| p[1]);
        let n = f.positions.len().max(1) as f32;
        writeln!(
            out,
            "{} {:.5} {:.5} {:.5} {:.5}",
            f.step,
            f.time,
            ys.clone().fold(f32::INFINITY, f32::min),
            ys.fold(f32::NEG_INFINITY, f32::max),
            f.velocities.iter().map(|v| v[0]).sum::<f32>() / n
        )?;
    }
    writeln!(out, "# contact frames: step time contacts")?;
    for c in r.contact_frames(all, 1)? {
        let c = c?;
        writeln!(out, "{} {:.5} {}", c.step, c.time, c.i.len())?;
    }
    Ok(())
}
