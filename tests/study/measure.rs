//! What each setting's three branches give: the verdict of the plateau test over replicas
//! (`chute-sim judge A B C`), the pooled observables over their common stretch, their
//! differences to the reference in units of the chaos floor, and the cost.

use std::path::{Path, PathBuf};

use anyhow::Result;
use chute_formats::Regime;
use chute_regime::replicas::pooled;
use chute_regime::stats::Estimate;
use chute_sim::judge::{replay_replicas, Overrides, ReplicaReplay};
use chute_sim::regime::regime_name;

use crate::study::cg;
use crate::study::plateau::{branch_length, Flow, Job, Setting, SEEDS};

/// The observables of a plateau flow, in the order of [`Observed::values`].
pub const NAMES: [&str; 4] = ["⟨v_x⟩", "bulk φ", "μ_eff", "T^k_xx"];

/// Standard errors of a difference within which it is within the chaos floor (two-sided
/// 95 %, as the plateau test's own tests).
pub const FLOOR_SIGMAS: f64 = 2.0;

/// The pooled observables of a set of replicas (mean over the seeds; error the larger of
/// their scatter over √3 and their own combined, chute_regime's `pooled`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observed {
    /// ⟨v_x⟩ (the monitor's, over the stretch), bulk φ (the particle frames' middle half,
    /// as the sweep table), μ_eff = −σ_xy/σ_yy (CG, bulk) and T^k_xx (CG at w = d/4,
    /// bulk); `None` where the replicas gave no common stretch.
    pub values: [Option<Estimate>; 4],
}

/// A difference to the reference: relative size and size in its standard errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Difference {
    /// (X − X_ref) / |X_ref|.
    pub relative: f64,
    /// Its standard error relative to |X_ref|: the chaos floor for the reference, and the
    /// larger of the floor and the setting's own error for the setting, combined (the
    /// branches start from the same states, so this slightly overstates it).
    pub relative_error: f64,
}

impl Difference {
    /// The difference of `x` to `reference`, whose error is the chaos floor `floor` (the
    /// error of a mean of three seeds, see [`chaos_floor`]).
    pub fn of(x: Estimate, reference: Estimate, floor: f64) -> Difference {
        Difference::new(x.value, reference.value, x.error.max(floor).hypot(floor))
    }

    /// The difference of `value` to `reference`, of standard error `error`.
    pub fn new(value: f64, reference: f64, error: f64) -> Difference {
        Difference {
            relative: (value - reference) / reference.abs(),
            relative_error: error / reference.abs(),
        }
    }

    /// The difference in units of its standard error.
    pub fn sigmas(&self) -> f64 {
        self.relative / self.relative_error
    }

    /// Whether it is within the chaos floor ([`FLOOR_SIGMAS`] standard errors).
    pub fn within_floor(&self) -> bool {
        self.sigmas().abs() <= FLOOR_SIGMAS
    }
}

/// Wall and CPU seconds of a setting's branches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cost {
    /// Wall seconds per simulated time unit: mean over the seeds, and their scatter.
    pub wall_per_time: Estimate,
    /// CPU seconds of the job processes per simulated time unit, mean over the seeds.
    pub cpu_per_time: f64,
    /// Lowest and highest 1-minute load average seen at the branches' starts and ends.
    pub load: [f64; 2],
    /// Wall seconds of a steady result at this setting: three seeds, each the spin-up and
    /// the branch length at this setting's cost per time unit (what the replica verdict and
    /// its pooled values cost from Bagnold's start).
    pub per_result: f64,
}

/// One setting of one flow, measured.
pub struct SettingResult {
    /// The setting.
    pub setting: Setting,
    /// The replicas judged together (an error's text where they could not be).
    pub replay: std::result::Result<ReplicaReplay, String>,
    /// Pooled observables.
    pub observed: Observed,
    /// Cost (`None` while a branch is missing).
    pub cost: Option<Cost>,
    /// The chaos floor of its flow per observable (see [`chaos_floor`]); set once every
    /// setting of the flow is measured.
    pub floor: ChaosFloor,
    /// Simulated time of its branches: the flow's, or longer once they were lengthened.
    pub length: f64,
}

/// The chaos floor of a flow: per observable, the standard error of a mean of three seeds
/// that chaos alone leaves, pooled over the reference and its twins (see [`chaos_floor`]),
/// with the degrees of freedom it was pooled from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChaosFloor {
    /// The error, per observable of [`NAMES`] (`None` where no twin was measured).
    pub errors: [Option<f64>; 4],
    /// The most sets of three seeds pooled for one observable.
    pub sets: usize,
    /// Degrees of freedom of each pooled variance: two per set of three seeds.
    pub degrees: [usize; 4],
}

impl SettingResult {
    /// The verdict's name.
    pub fn verdict(&self) -> String {
        match &self.replay {
            Ok(r) => regime_name(r.regime).to_string(),
            Err(_) => "not judged".into(),
        }
    }

    /// Whether its replicas are judged steady.
    pub fn is_steady(&self) -> bool {
        matches!(&self.replay, Ok(r) if r.regime == Regime::Steady)
    }

    /// Whether its replicas are judged relaxing or undetermined: a longer run may decide.
    pub fn undecided(&self) -> bool {
        self.replay
            .as_ref()
            .is_ok_and(|r| matches!(r.regime, Regime::Relaxing | Regime::Undetermined))
    }

    /// Each observable's difference to `reference`'s, against the flow's chaos floor.
    pub fn differences(&self, reference: &SettingResult) -> [Option<Difference>; 4] {
        std::array::from_fn(|k| {
            Some(Difference::of(
                self.observed.values[k]?,
                reference.observed.values[k]?,
                reference.floor.errors[k]?,
            ))
        })
    }

    /// Whether every observable is measured and within the chaos floor of `reference`'s
    /// and the verdict is the reference's.
    pub fn within_floor(&self, reference: &SettingResult) -> bool {
        self.verdict() == reference.verdict()
            && self
                .differences(reference)
                .iter()
                .all(|d| d.is_some_and(|d| d.within_floor()))
    }
}

/// The branch files of `setting` of flow `flow`, seed by seed.
pub fn branch_files(work: &Path, flows: &[Flow], flow: usize, setting: Setting) -> Vec<PathBuf> {
    Job::branches(flow, setting)
        .map(|j| j.trajectory(work, flows))
        .into()
}

/// Judges and measures `setting` of flow `flow` from its completed branches.
pub fn measure(work: &Path, flows: &[Flow], flow: usize, setting: Setting) -> SettingResult {
    let files = branch_files(work, flows, flow, setting);
    let replay = replay_replicas(&files, &Overrides::default()).map_err(|e| format!("{e:#}"));
    let observed = match &replay {
        Ok(r) => observe(r, &files, d_of(&flows[flow])).unwrap_or(Observed { values: [None; 4] }),
        Err(_) => Observed { values: [None; 4] },
    };
    SettingResult {
        setting,
        replay,
        observed,
        cost: cost(work, flows, flow, setting),
        floor: ChaosFloor::default(),
        length: branch_length(work, flows, flow, setting),
    }
}

/// Whether a setting changes nothing of the physics: the reference and the neighbour
/// skins (a longer or shorter list finds the same contacts, as the skin check counts: no
/// contact missed, none spurious). Their branches differ only in the order their sums
/// run in, a difference chaos amplifies to independence within a few time units, so each
/// is three more seeds of the reference's flow.
pub fn is_twin(setting: Setting) -> bool {
    matches!(setting, Setting::Reference | Setting::Skin(_))
}

/// The chaos floor of a flow from its measured settings `results`: per observable, the
/// root mean square of the pooled errors (each a mean of three seeds) of the reference and
/// its twins ([`is_twin`]) that were measured. Three seeds alone give a variance of two
/// degrees of freedom, whose square root is off by more than a factor of two in one set of
/// seven; four sets pooled give eight.
pub fn chaos_floor(results: &[SettingResult]) -> ChaosFloor {
    let twins: Vec<&SettingResult> = results.iter().filter(|r| is_twin(r.setting)).collect();
    let mut floor = ChaosFloor::default();
    for k in 0..NAMES.len() {
        let errors: Vec<f64> = twins
            .iter()
            .filter_map(|r| r.observed.values[k].map(|e| e.error))
            .collect();
        floor.sets = floor.sets.max(errors.len());
        floor.degrees[k] = 2 * errors.len();
        floor.errors[k] = (!errors.is_empty())
            .then(|| (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt());
    }
    floor
}

/// The particle diameter d = 2r of a flow, as chute-sim's one parse of its scene gives it.
pub fn d_of(flow: &Flow) -> f64 {
    let text = toml::to_string(&flow.scene).unwrap_or_default();
    chute_sim::config::RunConfig::parse(flow.source, &text, None)
        .map_or(f64::NAN, |cfg| 2.0 * cfg.shape().radius)
}

/// The pooled observables of the judged replicas `r` (files `files`, particles of
/// diameter `d`): the monitor's and the frames' from the judge, the CG's per seed over the
/// common stretch.
fn observe(r: &ReplicaReplay, files: &[PathBuf], d: f64) -> Result<Observed> {
    let Some(stretch) = r.stretch.filter(|_| r.statistics.is_some()) else {
        return Ok(Observed { values: [None; 4] });
    };
    let params = cg::reference_params(d / 4.0);
    let mut per_seed = Vec::new();
    for file in files {
        per_seed.push(cg::values(file, &params, stretch)?.0);
    }
    let seeds = cg::seed_means(&per_seed);
    Ok(Observed {
        values: [
            r.statistics.as_ref().map(|s| s.mean_velocity_x),
            r.solid_fraction,
            Some(seeds[1]),
            Some(seeds[2]),
        ],
    })
}

/// The cost of `setting`'s branches of flow `flow`, when all have completed.
fn cost(work: &Path, flows: &[Flow], flow: usize, setting: Setting) -> Option<Cost> {
    let costs = Job::branches(flow, setting)
        .iter()
        .map(|j| j.cost(work, flows))
        .collect::<Option<Vec<_>>>()?;
    let wall: Vec<Estimate> = costs
        .iter()
        .map(|c| Estimate {
            value: c.wall_per_time(),
            error: f64::NAN,
        })
        .collect();
    let wall_per_time = pooled(&wall);
    let loads = costs.iter().flat_map(|c| c.load);
    let f = &flows[flow];
    Some(Cost {
        wall_per_time,
        cpu_per_time: costs.iter().map(|c| c.cpu_per_time()).sum::<f64>() / costs.len() as f64,
        load: [
            loads.clone().fold(f64::INFINITY, f64::min),
            loads.fold(0.0, f64::max),
        ],
        per_result: SEEDS.len() as f64
            * (f.spin_up + branch_length(work, flows, flow, setting))
            * wall_per_time.value,
    })
}

/// The cheapest of `results` (ordered as given) whose every observable is within the chaos
/// floor of the reference `reference`, with its cost per time unit.
pub fn cheapest_within<'a>(
    results: &[&'a SettingResult],
    reference: &SettingResult,
) -> Option<&'a SettingResult> {
    results
        .iter()
        .filter(|r| r.within_floor(reference) && r.cost.is_some())
        .min_by(|a, b| {
            let c = |r: &SettingResult| r.cost.map_or(f64::INFINITY, |c| c.wall_per_time.value);
            c(a).total_cmp(&c(b))
        })
        .copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn e(value: f64, error: f64) -> Estimate {
        Estimate { value, error }
    }

    #[test]
    fn the_diameter_of_each_flow_is_its_rods_l_over_zeta() {
        // The default scene's ζ = 1.5 and the near-spheres' ζ = 1.01, both of l = 1/8.
        let flows =
            crate::study::plateau::flows(crate::study::common::Mode { quick: false }).unwrap();
        let d: Vec<f64> = flows.iter().map(d_of).collect();
        assert!(
            (d[0] - 0.125 / 1.5).abs() < 1e-12 && (d[1] - 0.125 / 1.01).abs() < 1e-12,
            "{d:?}"
        );
    }

    #[test]
    fn a_difference_is_measured_in_the_floor_and_the_larger_own_error() {
        // 0.70 ± 0.03 against 0.66 with a floor of 0.04: Δ = 0.04 = 0.8 of √(0.04² + 0.04²)
        // (the setting's own error is below the floor, so the floor stands for it too).
        let d = Difference::of(e(0.70, 0.03), e(0.66, 0.001), 0.04);
        assert!((d.relative - 0.04 / 0.66).abs() < 1e-12);
        assert!((d.sigmas() - 0.04 / 0.04f64.hypot(0.04)).abs() < 1e-12);
        assert!(d.within_floor());
        // A setting with an error of its own larger than the floor is measured in it, and
        // the reference's own error counts for nothing: Δ = 0.03 is 0.6σ of √(0.04² + 0.03²)
        // = 0.05 with its own 0.04 and the floor's 0.03.
        let d = Difference::of(e(0.69, 0.04), e(0.66, 0.5), 0.03);
        assert!((d.sigmas() - 0.6).abs() < 1e-9);
        // 2.5 σ of √(0.04² + 0.03²) = 0.05 below: outside.
        let d = Difference::of(e(0.535, 0.04), e(0.66, 0.0), 0.03);
        assert!((d.sigmas() + 2.5).abs() < 1e-9 && !d.within_floor());
    }

    /// The floor is the root mean square of the twins' errors (the reference and the
    /// skins), and a setting that changes the physics is left out of it.
    #[test]
    fn the_chaos_floor_pools_the_reference_and_its_twins_only() {
        let result = |setting, errors: [f64; 4]| SettingResult {
            setting,
            replay: Err(String::new()),
            observed: Observed {
                values: errors.map(|err| Some(e(1.0, err))),
            },
            cost: None,
            floor: ChaosFloor::default(),
            length: 1.0,
        };
        let results = [
            result(Setting::Reference, [0.01, 0.02, 0.03, 0.04]),
            result(Setting::Skin(0.2), [0.07, 0.02, 0.03, 0.04]),
            result(Setting::Stiffness(0.01), [9.0, 9.0, 9.0, 9.0]),
        ];
        let floor = chaos_floor(&results);
        assert_eq!((floor.sets, floor.degrees), (2, [4; 4]));
        assert!(
            (floor.errors[0].unwrap() - 0.05).abs() < 1e-12,
            "√((0.01² + 0.07²)/2) = 0.05"
        );
        assert!((floor.errors[3].unwrap() - 0.04).abs() < 1e-12);
    }
}
