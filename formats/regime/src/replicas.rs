//! The plateau test over replicas: independent runs of one scene that differ only in their
//! seed, judged together (the replication–deletion method of simulation output analysis:
//! delete each replica's warm-up, then treat the replicas' estimates as independent).
//!
//! One run's block errors see the fluctuations inside its window. The mean velocity of a
//! small flowing layer also wanders over tens of time units, longer than a window's blocks
//! can see, and a single window then reads that wander as a drift (or hides a real one):
//! windows of one stationary 500-rod run drift by ±5–10 % per window against errors of
//! 3–5 % (docs/study.md). Independent replicas wander independently, so the scatter of
//! their estimates counts every time scale.
//!
//! Each replica is judged over the common stretch that follows the latest of their
//! transients (each located as for a single run, on that replica up to the common end).
//! Every quantity is the mean of the replicas' values, with the larger of two errors: the
//! scatter of the values over √k, and the replicas' own errors combined, √(Σ σ_i²)/k. The
//! second keeps a chance agreement of two or three replicas from passing for precision
//! (the scatter of k values has k − 1 degrees of freedom). The verdict then follows the
//! rules of one window ([`crate::verdict`]), with the drifts per window length of the
//! mean series.

use chute_formats::{Estimate, PlateauTest, Regime, RegimeStatistics};

use crate::verdict::{
    classify, judge_blocks, show, transient_end, Drive, Evidence, Sample, Settings, Verdict,
};

/// Fewest replicas judged together: the scatter of one value says nothing.
pub const MIN_REPLICAS: usize = 2;
/// Shortest common stretch, in window lengths: the drift of each replica is then measured
/// over at least two windows, as the monitor's confirmation of a steady stretch does.
pub const MIN_STRETCH_WINDOWS: f64 = 2.0;
/// Fewest replicas whose scatter alone gives an error (when a replica has none of its own).
pub const SCATTER_ALONE: usize = 3;
/// The significance, in its own σ, of a drift that makes one replica still changing: the
/// set's mean can hold while one replica declines and another rises, and the scatter of
/// their drifts then widens the pooled error over the decline. A replica's own errors run
/// low under a wander as slow as a tenth of the stretch (few of its correlation times fit),
/// so the level is above the usual 2σ: at 3.5σ, 4 of 50 stationary synthetic sets with such
/// a wander are refused for a member (formats/regime/tests/replicas.rs), and the decline
/// that set this rule (one 500-rod replica losing 11 % over 100 time units) stands at 10σ.
pub const MEMBER_SIGNIFICANCE: f64 = 3.5;

/// The verdict of a set of replicas, with each replica's own over the same stretch.
#[derive(Debug, Clone, PartialEq)]
pub struct Replicas {
    /// The verdict of the mean flow: its statistics are the replicas' pooled estimates over
    /// the common stretch, which is also their averaging window when steady.
    pub verdict: Verdict,
    /// Each replica judged over the common stretch (empty when there was none).
    pub members: Vec<Verdict>,
    /// Each replica's own transient end over its run up to the common end (`None`: not ended
    /// in the first half), for the record: the stretch starts at the mean series' one.
    pub transients: Vec<Option<f64>>,
    /// The common stretch `[start, end]`: after every transient, up to the earliest end.
    pub stretch: Option<[f64; 2]>,
}

/// Judges the runs `runs` (energy samples of replicas of one scene) together.
pub fn judge_replicas(runs: &[Vec<Sample>], drive: &Drive, s: &Settings) -> Replicas {
    let end = runs
        .iter()
        .map(|r| r.last().map_or(f64::NEG_INFINITY, |x| x.time))
        .fold(f64::INFINITY, f64::min);
    let transients: Vec<Option<f64>> = runs.iter().map(|r| transient_end(r, end)).collect();
    let undecided = |regime, detail: String, members, stretch| Replicas {
        verdict: Verdict {
            regime,
            statistics: None,
            detail,
            at_rest: false,
        },
        members,
        transients: transients.clone(),
        stretch,
    };
    if runs.len() < MIN_REPLICAS {
        let detail = format!("{} replica(s): need {MIN_REPLICAS}", runs.len());
        return undecided(Regime::Undetermined, detail, vec![], None);
    }
    let mean = match mean_series(runs) {
        Ok(mean) => mean,
        Err(detail) => return undecided(Regime::Undetermined, detail, vec![], None),
    };
    let Some(start) = transient_end(&mean, end) else {
        let detail = format!(
            "the replicas' mean: its transient has not ended in the first half of t ≤ {end:.3}"
        );
        return undecided(Regime::Relaxing, detail, vec![], None);
    };
    let stretch = Some([start, end]);
    if end - start < MIN_STRETCH_WINDOWS * s.window {
        let detail = format!(
            "the common stretch after the replicas' transient, t = {start:.3}..{end:.3}, is shorter than {MIN_STRETCH_WINDOWS} windows of {:.3}: run the replicas longer",
            s.window
        );
        return undecided(Regime::Undetermined, detail, vec![], stretch);
    }
    let members: Vec<Verdict> = runs
        .iter()
        .map(|r| judge_blocks(r, (start, end), drive, s, true))
        .collect();
    let Some(stats) = members
        .iter()
        .map(|v| v.statistics.as_ref())
        .collect::<Option<Vec<&RegimeStatistics>>>()
    else {
        let k = members
            .iter()
            .position(|v| v.statistics.is_none())
            .unwrap_or(0);
        let detail = format!("replica {}: {}", k + 1, members[k].detail);
        return undecided(Regime::Undetermined, detail, members, stretch);
    };
    if let Some(detail) = changing_member(&stats) {
        return undecided(Regime::Relaxing, detail, members, stretch);
    }
    let verdict = pooled_verdict(
        &stats,
        members.iter().all(|v| v.at_rest),
        (start, end),
        drive,
        s,
    );
    Replicas {
        verdict,
        members,
        transients,
        stretch,
    }
}

/// The first replica whose ⟨v_x⟩ or KE drifts beyond [`MEMBER_SIGNIFICANCE`] of its own
/// error over the common stretch, described; `None` when every replica holds.
fn changing_member(stats: &[&RegimeStatistics]) -> Option<String> {
    stats.iter().enumerate().find_map(|(k, st)| {
        let p = st.plateau?;
        [("⟨v_x⟩", p.velocity_drift), ("KE", p.kinetic_energy_drift)]
            .into_iter()
            .find(|(_, d)| d.value.abs() > MEMBER_SIGNIFICANCE * d.error)
            .map(|(name, d)| {
                format!(
                    "Relaxing (a replica still changing): over the common stretch t = {:.3}..{:.3} the {name} of replica {} drifts {} per window, beyond {MEMBER_SIGNIFICANCE}σ of its own error (the set's mean may hold while one replica declines)",
                    st.window[0],
                    st.window[1],
                    k + 1,
                    show(d),
                )
            })
    })
}

/// The verdict of the replicas' pooled statistics over the common stretch `(start, end)`.
fn pooled_verdict(
    stats: &[&RegimeStatistics],
    at_rest: bool,
    (start, end): (f64, f64),
    drive: &Drive,
    s: &Settings,
) -> Verdict {
    let pool = |f: fn(&RegimeStatistics) -> Estimate| {
        pooled(&stats.iter().map(|st| f(st)).collect::<Vec<_>>())
    };
    let drift = |f: fn(&PlateauTest) -> Estimate| {
        pooled(
            &stats
                .iter()
                .map(|st| st.plateau.map_or(nan(), |p| f(&p)))
                .collect::<Vec<_>>(),
        )
    };
    let plateau = PlateauTest {
        drift_tolerance: s.drift_tolerance,
        transient_end: Some(start),
        velocity_drift: drift(|p| p.velocity_drift),
        kinetic_energy_drift: drift(|p| p.kinetic_energy_drift),
        approach: None,
    };
    let acceleration = pool(|st| st.acceleration);
    let velocity_x = pool(|st| st.mean_velocity_x);
    let unit = drive.acceleration_unit();
    let (regime, why) = match classify(&Evidence {
        acceleration,
        velocity_slope: pool(|st| st.velocity_slope),
        from_traction: None,
        plateau,
        window_start: start,
        at_rest,
        stops_within: velocity_x.value.abs()
            / (acceleration.value.abs() * unit).max(f64::MIN_POSITIVE),
        window: end - start,
        tol: s.tolerance,
    }) {
        // As for one run: nothing sustains a flow without a downslope drive.
        (Regime::Steady, _) if drive.gravity.x <= 0.0 => {
            (Regime::Arrested, "no downslope drive at θ = 0")
        }
        judged => judged,
    };
    let steady = regime == Regime::Steady;
    let statistics = RegimeStatistics {
        window: [start, end],
        steady_start: steady.then_some(start),
        averaging_window: steady.then_some([start, end]),
        acceleration,
        velocity_slope: pool(|st| st.velocity_slope),
        traction_ratio: pool(|st| st.traction_ratio),
        kinetic_energy_trend: pool(|st| st.kinetic_energy_trend),
        mean_velocity_x: velocity_x,
        kinetic_energy: pool(|st| st.kinetic_energy),
        correlation_time: stats
            .iter()
            .map(|st| st.correlation_time)
            .fold(0.0, f64::max),
        blocks: stats.iter().map(|st| st.blocks).sum(),
        plateau: Some(plateau),
    };
    let detail = format!(
        "{regime:?} ({why}): {} replicas over t = {start:.3}..{end:.3}, a/(g sin θ) = {}, drift per window ⟨v_x⟩ {} KE {} (tolerance {}), ⟨v_x⟩ = {}; errors the larger of the replicas' scatter and their own",
        stats.len(),
        show(acceleration),
        show(plateau.velocity_drift),
        show(plateau.kinetic_energy_drift),
        s.drift_tolerance,
        show(velocity_x),
    );
    Verdict {
        regime,
        statistics: Some(statistics),
        detail,
        at_rest,
    }
}

/// The replicas' samples averaged sample by sample, up to the shortest replica: they must
/// be taken at the same times (one energy interval and time step).
fn mean_series(runs: &[Vec<Sample>]) -> Result<Vec<Sample>, String> {
    let n = runs.iter().map(Vec::len).min().unwrap_or(0);
    let k = runs.len() as f64;
    (0..n)
        .map(|i| {
            let first = runs[0][i];
            let margin = 1e-9 * first.time.abs().max(1.0);
            if let Some(r) = runs.iter().position(|r| (r[i].time - first.time).abs() > margin) {
                return Err(format!(
                    "replica {}: its energy sample {i} is at t = {}, the first replica's at t = {}: replicas need one energy interval",
                    r + 1,
                    runs[r][i].time,
                    first.time
                ));
            }
            let traction: Option<Vec<glam::DVec3>> = runs.iter().map(|r| r[i].traction).collect();
            Ok(Sample {
                time: first.time,
                kinetic: runs.iter().map(|r| r[i].kinetic).sum::<f64>() / k,
                velocity_x: runs.iter().map(|r| r[i].velocity_x).sum::<f64>() / k,
                traction: traction.map(|f| f.iter().sum::<glam::DVec3>() / k),
            })
        })
        .collect()
}

/// The mean of the replicas' estimates, with the larger of the scatter of their values over
/// √k and their own errors combined. A replica without an error of its own (too few blocks
/// of its correlation time over the stretch) leaves the scatter alone, with three or more
/// replicas (two degrees of freedom at least); NaN with two.
pub fn pooled(x: &[Estimate]) -> Estimate {
    let k = x.len() as f64;
    let value = x.iter().map(|e| e.value).sum::<f64>() / k;
    let own = x.iter().map(|e| e.error.powi(2)).sum::<f64>().sqrt() / k;
    let scatter = if x.len() > 1 {
        (x.iter().map(|e| (e.value - value).powi(2)).sum::<f64>() / (k - 1.0) / k).sqrt()
    } else {
        f64::NAN
    };
    let error = match (own.is_nan(), x.len() >= SCATTER_ALONE) {
        (false, _) => own.max(scatter),
        (true, true) => scatter,
        (true, false) => f64::NAN,
    };
    Estimate { value, error }
}

fn nan() -> Estimate {
    Estimate {
        value: f64::NAN,
        error: f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn e(value: f64, error: f64) -> Estimate {
        Estimate { value, error }
    }

    #[test]
    fn pooled_error_is_the_scatter_when_the_replicas_disagree_beyond_their_errors() {
        let p = pooled(&[e(1.0, 0.01), e(2.0, 0.01), e(3.0, 0.01)]);
        assert!((p.value - 2.0).abs() < 1e-12);
        // sd 1 over √3.
        assert!((p.error - 1.0 / 3f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn pooled_error_is_the_replicas_own_when_they_agree_by_chance() {
        let p = pooled(&[e(1.0, 0.3), e(1.0, 0.4)]);
        assert!((p.error - 0.25).abs() < 1e-12);
        assert!(pooled(&[e(1.0, f64::NAN), e(1.0, 0.1)]).error.is_nan());
    }
}
