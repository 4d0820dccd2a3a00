//! The plateau test of the window a profile averages over: the same test as the run's
//! verdict (`chute-regime`), so that a profile of a flow that still drifts says so. A
//! drifting mean velocity adds ρ var_t(V) to σ^k_xx when the kinetic stress subtracts the
//! time-averaged V (`--kinetic time-averaged`), and its ⟨v_x⟩ and φ are values of a flow
//! still relaxing.

use std::path::PathBuf;

use chute_formats::{EnergySample, Regime, TrajectoryReader};
use chute_regime::{judge, regime_name, Drive, Sample, Settings};

use crate::error::CgError;

/// The energy samples of a run's parts in time order, each part's samples after the last
/// time of the part before (a resumed part repeats its samples from the checkpoint on).
pub(crate) fn run_energy(
    parts: &[(PathBuf, TrajectoryReader)],
) -> Result<Vec<EnergySample>, CgError> {
    let mut out: Vec<EnergySample> = Vec::new();
    for (_, reader) in parts {
        let last = out.last().map_or(f64::NEG_INFINITY, |s| s.time);
        out.extend(reader.energy()?.into_iter().filter(|s| s.time > last));
    }
    Ok(out)
}

/// A warning when the run's energy channel over `[t_min, t_max]` (clipped to the samples)
/// does not pass the plateau test: the verdict and its drifts. The window is judged as one
/// window of its own length with the default tolerances; `None` when it passes or the run
/// has too few samples to judge.
pub fn drift_note(
    parts: &[(PathBuf, TrajectoryReader)],
    (t_min, t_max): (f64, f64),
) -> Result<Option<String>, CgError> {
    let Some((path, first)) = parts.first() else {
        return Ok(None);
    };
    let header = first.header();
    let energy = run_energy(parts)?;
    let (Some(a), Some(b)) = (energy.first(), energy.last()) else {
        return Ok(None);
    };
    let (t0, t1) = (t_min.max(a.time), t_max.min(b.time));
    if t1 <= t0 {
        return Ok(None);
    }
    let drive = Drive::of_run(header);
    let settings = Settings {
        window: t1 - t0,
        ..Settings::default_for(&drive)
    };
    let samples = Sample::all_of(&energy, header.particle_species.len());
    let v = judge(&samples, (t0, t1), &drive, &settings);
    if matches!(v.regime, Regime::Steady | Regime::Arrested) {
        return Ok(None);
    }
    Ok(Some(format!(
        "{}: the averaged window t = {t0:.4}..{t1:.4} does not pass the plateau test ({}): {}",
        path.display(),
        regime_name(v.regime),
        v.detail
    )))
}
