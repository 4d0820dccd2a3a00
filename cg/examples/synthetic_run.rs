//! Writes a synthetic trajectory (a sheared bed of rods with contacts, see
//! `chute_cg::synthetic`) to try `chute-cg` without a simulation:
//! `cargo run --release -p chute-cg --example synthetic_run -- out.mcap [frames] [rods] [ζ]`
//! (defaults 10 frames of 5,000 rods of ζ = 3).

use chute_cg::synthetic::SyntheticBed;
use chute_formats::{TrajectoryWriter, WriterOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .ok_or("usage: synthetic_run OUT.mcap [frames] [rods] [aspect ratio]")?;
    let frames: u64 = args.next().map_or(Ok(10), |s| s.parse())?;
    let rods: usize = args.next().map_or(Ok(5000), |s| s.parse())?;
    let aspect_ratio: f64 = args
        .next()
        .map_or(Ok(SyntheticBed::PAPER.aspect_ratio), |s| s.parse())?;
    let bed = SyntheticBed {
        particles: rods,
        contacts: 4 * rods,
        aspect_ratio,
        ..SyntheticBed::PAPER
    };
    let mut writer =
        TrajectoryWriter::create(path.as_ref(), &bed.header(), WriterOptions::default())?;
    for f in 0..frames {
        let pair = bed.frame(f, 1);
        writer.write_particles(&pair.particles)?;
        if let Some(contacts) = &pair.contacts {
            writer.write_contacts(contacts)?;
        }
    }
    writer.finish()?;
    println!("wrote {frames} frames of {rods} rods of ζ = {aspect_ratio} to {path}");
    Ok(())
}
