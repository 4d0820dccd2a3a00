//! The report of `accuracy-cost`: the recommendation table, the plateau flows, one section
//! per group of settings with its table and pictures, the output cadence, coarse-graining,
//! the cost of each effect and the hard cases.

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use chute_formats::Estimate;

use crate::study::cg::{self, CgSetting};
use crate::study::common::{cpu_seconds, load_average, Mode};
use crate::study::measure::{self, branch_files, Difference, SettingResult, FLOOR_SIGMAS};
use crate::study::plateau::{Flow, Job, Setting, CADENCES, FRAME_INTERVAL, SEEDS};
use crate::study::plot::{save, Curve, Figure};
use crate::study::report::{sig, Report};
use crate::study::{effects, precision, skin, timestep};

/// The wall clock and machine load from the start of the study, for the provenance.
pub struct Clock {
    /// When the study started.
    pub started: Instant,
    /// The 1-minute load average then.
    pub load_at_start: f64,
}

/// Everything the report is made of.
pub struct Studies {
    /// The plateau flows.
    pub flows: Vec<Flow>,
    /// Each flow's settings measured, the reference first (`Flow::settings`).
    pub results: Vec<Vec<SettingResult>>,
    /// Each flow's coarse-graining groups.
    pub cg: Vec<CgGroups>,
    /// The closed-form cases of the time step.
    pub closed: timestep::TimeStepStudy,
    /// The skin's missed-contact check on the rods' plateau state.
    pub skin: skin::SkinStudy,
    /// The cost of each effect.
    pub effects: effects::EffectsStudy,
    /// The GPU engine's adapter.
    pub adapter: Option<precision::Adapter>,
    /// Jobs that failed.
    pub failed: Vec<String>,
    /// The work folder the runs are in.
    pub work: std::path::PathBuf,
}

/// One coarse-graining setting measured on the reference branches.
pub struct CgRow {
    /// The setting.
    pub label: String,
    /// The pooled observables of [`cg::NAMES`].
    pub observed: [Estimate; 3],
    /// Wall seconds of its profile runs over the three seeds.
    pub seconds: f64,
    /// Its value of the group's parameter ([`CgSetting::value`]).
    pub value: f64,
}

/// One group of coarse-graining settings, measured.
pub struct CgGroupRows {
    /// The group's name.
    pub name: &'static str,
    /// What its settings trade.
    pub trade: cg::Trade,
    /// Its settings' rows, the reference first.
    pub rows: Vec<CgRow>,
}

/// The coarse-graining groups of one flow, over the reference's common stretch.
pub struct CgGroups {
    /// The stretch (`None`: the reference gave none, and nothing was measured).
    pub stretch: Option<[f64; 2]>,
    /// Each group's settings, its reference first.
    pub groups: Vec<CgGroupRows>,
}

/// Measures the coarse-graining groups on the reference branches of flow `flow`.
pub fn cg_groups(
    work: &Path,
    flows: &[Flow],
    flow: usize,
    reference: &SettingResult,
) -> Result<CgGroups> {
    let stretch = reference.replay.as_ref().ok().and_then(|r| r.stretch);
    let Some(window) = stretch.filter(|_| reference.observed.values[0].is_some()) else {
        return Ok(CgGroups {
            stretch: None,
            groups: Vec::new(),
        });
    };
    let files = branch_files(work, flows, flow, Setting::Reference);
    let d = measure::d_of(&flows[flow]);
    let mut groups = Vec::new();
    for group in cg::groups(d, FRAME_INTERVAL) {
        let rows = group
            .settings
            .into_iter()
            .map(|s| cg_row(&files, s, window))
            .collect::<Result<Vec<_>>>()?;
        groups.push(CgGroupRows {
            name: group.name,
            trade: group.trade,
            rows,
        });
    }
    Ok(CgGroups {
        stretch: Some(window),
        groups,
    })
}

fn cg_row(files: &[std::path::PathBuf], s: CgSetting, window: [f64; 2]) -> Result<CgRow> {
    let mut per_seed = Vec::new();
    let mut seconds = 0.0;
    for file in files {
        let (v, t) = cg::values(file, &s.params, window)?;
        per_seed.push(v);
        seconds += t;
    }
    let observed = cg::seed_means(&per_seed);
    Ok(CgRow {
        label: s.label,
        observed,
        seconds,
        value: s.value,
    })
}

/// A group of settings of the simulation: one table and one picture per flow.
struct Group {
    title: &'static str,
    stem: &'static str,
    /// The reference's value of the group's quantity, for its name.
    reference: &'static str,
    /// Its settings, the reference among them, cheapest first as expected.
    settings: Vec<Setting>,
}

fn groups() -> Vec<Group> {
    vec![
        Group {
            title: "Time step Δt = t_c/k",
            stem: "timestep",
            reference: "Δt = t_c/50",
            settings: vec![
                Setting::TimeStep(25.0),
                Setting::Reference,
                Setting::TimeStep(100.0),
            ],
        },
        Group {
            title: "Contact stiffness k_n (Δt = t_c/50 of each law)",
            stem: "stiffness",
            reference: "k_n × 1 (the paper's)",
            settings: vec![
                Setting::Stiffness(0.01),
                Setting::Stiffness(0.1),
                Setting::Reference,
            ],
        },
        Group {
            title: "Neighbour skin",
            stem: "skin",
            reference: "skin 0.1 l",
            settings: vec![
                Setting::Skin(0.05),
                Setting::Reference,
                Setting::Skin(0.2),
                Setting::Skin(0.4),
            ],
        },
        Group {
            title: "Precision: the f32 GPU engine against the f64 CPU engine",
            stem: "precision",
            reference: "f64 (CPU engine)",
            settings: vec![Setting::Reference, Setting::Float32],
        },
    ]
}

/// The results of the group's settings that the flow ran, in the group's order.
fn of_group<'a>(results: &'a [SettingResult], g: &Group) -> Vec<&'a SettingResult> {
    g.settings
        .iter()
        .filter_map(|&x| results.iter().find(|r| r.setting == x))
        .collect()
}

/// The setting's name in a group's table: the reference by the group's quantity.
fn name_in_group(setting: Setting, group: &Group) -> String {
    match setting {
        Setting::Reference => format!("{} (reference)", group.reference),
        s => s.label(),
    }
}

fn estimate(e: Option<Estimate>) -> String {
    e.map_or("—".into(), |e| {
        format!("{} ± {}", sig(e.value), sig(e.error))
    })
}

/// A difference as the tables show it: relative, and in standard errors.
fn difference(d: Option<Difference>) -> String {
    d.map_or("—".into(), |d| {
        format!("{:+.2} % ({:+.1}σ)", 100.0 * d.relative, d.sigmas())
    })
}

/// The worst difference (most standard errors) of a set, with its observable's name.
fn worst(differences: &[Option<Difference>], names: &[&str]) -> String {
    differences
        .iter()
        .zip(names)
        .filter_map(|(d, n)| d.map(|d| (d, n)))
        .max_by(|a, b| a.0.sigmas().abs().total_cmp(&b.0.sigmas().abs()))
        .map_or("not measured".into(), |(d, n)| {
            format!("{n} {}", difference(Some(d)))
        })
}

/// Writes the whole report.
pub fn write(r: &mut Report, plots: &Path, mode: Mode, clock: &Clock, s: &Studies) -> Result<()> {
    r.para("# What accuracy costs in time");
    provenance(r, mode, clock, s);
    recommendations(r, s);
    flows_section(r, s);
    for g in groups() {
        group_section(r, plots, &g, s)?;
    }
    cadence_section(r, s);
    cg_section(r, plots, s)?;
    effects_section(r, &s.effects);
    // Not a study: what the hard-case tests assert and measured, kept beside this program
    // so that regenerating the report keeps it.
    r.para(include_str!("../bin/hard_cases.md").trim_end());
    Ok(())
}

/// The output of `program args`, trimmed, if it ran.
fn output_of(program: &str, args: &[&str]) -> Option<String> {
    let out = std::process::Command::new(program)
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cpu}, {threads} hardware threads")
}

/// When, where, with which commit and at what load the report was made.
fn provenance(r: &mut Report, mode: Mode, clock: &Clock, s: &Studies) {
    let commit = output_of("git", &["rev-parse", "--short", "HEAD"]).unwrap_or("unknown".into());
    // The report's own outputs, written again by every start, do not count as changes.
    let dirty = output_of(
        "git",
        &[
            "status",
            "--porcelain",
            "--untracked-files=no",
            "--",
            ".",
            ":(exclude)docs/accuracy-cost.md",
            ":(exclude)docs/accuracy-cost/",
        ],
    )
    .is_some_and(|t| !t.is_empty());
    let jobs: Vec<Job> = Job::all(&s.flows);
    let costs: Vec<_> = jobs
        .iter()
        .filter_map(|j| j.cost(&s.work, &s.flows))
        .collect();
    r.para(&format!(
        "Made on {} with commit {commit}{} by `scripts/accuracy-cost{}` (mode: **{}**), on {} \
         (GPU engine adapter: {}). Its {} runs (each a child process on one core, side by side; their \
         own wall and CPU seconds and the load at their start and end are in the tables) took \
         {:.0} wall and {:.0} CPU seconds in all; this last start of the study took {:.0} s of \
         wall time and {:.0} CPU seconds of its own (runs found completed in the work folder \
         are not run again), and the 1-minute load average was {} at the start and {} at the end. The machine is \
         shared, so every time below is wall-clock time at the load recorded beside it, good \
         to some 10–20 % at low load and worse when it is busy.{}",
        output_of("date", &["-u", "+%Y-%m-%d %H:%M UTC"]).unwrap_or("an unknown date".into()),
        if dirty { " (with uncommitted changes)" } else { "" },
        if mode.quick { " --quick" } else { "" },
        mode.pick("quick: tiny cells and runs of a few time units, which check the pipeline, not the physics", "full"),
        machine(),
        s.adapter.as_ref().map_or("none found (no f32 runs)".into(), |a| a.description.clone()),
        jobs.len(),
        costs.iter().map(|c| c.wall_seconds).sum::<f64>(),
        costs.iter().map(|c| c.cpu_seconds).sum::<f64>(),
        clock.started.elapsed().as_secs_f64(),
        cpu_seconds(),
        sig(clock.load_at_start),
        sig(load_average()),
        if s.failed.is_empty() {
            String::new()
        } else {
            format!(" Runs that failed (their logs are in the work folder): {}.", s.failed.join(", "))
        }
    ));
}

/// The settings a group offers, cheapest (by measured cost) first.
fn by_cost<'a>(results: &'a [SettingResult], g: &Group) -> Vec<&'a SettingResult> {
    let mut rows = of_group(results, g);
    let cost = |r: &SettingResult| r.cost.map_or(f64::INFINITY, |c| c.wall_per_time.value);
    rows.sort_by(|a, b| cost(a).total_cmp(&cost(b)));
    rows
}

/// The recommendation table: per group and flow the cheapest setting within the chaos
/// floor, and what the next cheaper step costs in error.
fn recommendations(r: &mut Report, s: &Studies) {
    r.heading(2, "Recommendations");
    r.para(&format!(
        "For each setting a user would trade for speed, on each plateau flow: the cheapest \
         value studied whose every observable (⟨v_x⟩, bulk φ, μ_eff, T^k_xx, and the regime \
         verdict) stays within the chaos floor of the reference (within {FLOOR_SIGMAS} \
         standard errors of the difference, the errors being the spread of three seeds pooled \
         over the reference and its skin twins, see the plateau flows), its \
         cost, and what the next cheaper value costs in error (its largest difference, in per \
         cent and in standard errors). Differences within the floor are not shown to be zero: \
         they are smaller than chaos lets three seeds of this length resolve (the floor of \
         each observable is in the flows' table below). The CG kernel width is no trade of \
         speed (every w costs the same within the timing noise): its row gives the widest w \
         that agrees with w = d/4 within the floor, and the next wider one."
    ));
    let mut rows = Vec::new();
    for g in groups() {
        for (f, results) in s.flows.iter().zip(&s.results) {
            let reference = &results[0];
            let sorted = by_cost(results, &g);
            if sorted.len() < 2 {
                continue;
            }
            let chosen = measure::cheapest_within(&sorted, reference).unwrap_or(reference);
            let k = sorted
                .iter()
                .position(|x| std::ptr::eq(*x, chosen))
                .unwrap_or(0);
            let beyond = k.checked_sub(1).map(|j| sorted[j]);
            let per_time = |x: &SettingResult| x.cost.map_or(f64::NAN, |c| c.wall_per_time.value);
            rows.push(vec![
                g.title.split(':').next().unwrap_or(g.title).into(),
                f.name.into(),
                name_in_group(chosen.setting, &g),
                format!(
                    "{} ({}× the reference)",
                    sig(per_time(chosen)),
                    sig(per_time(chosen) / per_time(reference))
                ),
                beyond.map_or("none cheaper studied".into(), |b| {
                    format!(
                        "{}: {}; verdict {}; {} s per time unit",
                        name_in_group(b.setting, &g),
                        worst(&b.differences(reference), &measure::NAMES),
                        b.verdict(),
                        sig(per_time(b))
                    )
                }),
            ]);
        }
    }
    for (f, groups) in s.flows.iter().zip(&s.cg) {
        for group in &groups.groups {
            rows.push(cg_recommendation(f, group));
        }
    }
    r.table(
        &[
            "setting",
            "flow",
            "cheapest within the chaos floor",
            "wall s per time unit",
            "one step cheaper",
        ],
        &rows,
    );
    closed_form_recommendation(r, &s.closed);
}

/// Whether every observable of `row` is within the chaos floor of `reference`.
fn cg_within(row: &CgRow, reference: &CgRow) -> bool {
    cg_differences(row, reference)
        .iter()
        .all(|d| d.within_floor())
}

/// Of a group trading resolution (`rows`, the reference first), the setting of the largest
/// parameter reached from the reference through settings all within its chaos floor, and
/// the next larger setting (the first outside the floor), if any.
fn widest_within_floor(rows: &[CgRow]) -> (&CgRow, Option<&CgRow>) {
    let reference = &rows[0];
    let mut wider: Vec<&CgRow> = rows.iter().filter(|x| x.value > reference.value).collect();
    wider.sort_by(|a, b| a.value.total_cmp(&b.value));
    let reached = wider.iter().take_while(|x| cg_within(x, reference)).count();
    let widest = reached.checked_sub(1).map_or(reference, |k| wider[k]);
    (widest, wider.get(reached).copied())
}

/// The recommendation row of a coarse-graining group: for a trade of speed the cheapest
/// setting within the chaos floor and the next cheaper one; for a trade of resolution the
/// widest within the floor (counted from the reference) and the next wider one.
fn cg_recommendation(f: &Flow, group: &CgGroupRows) -> Vec<String> {
    let reference = &group.rows[0];
    let described = |row: &CgRow| {
        let d = cg_differences(row, reference).map(Some);
        format!(
            "{}: {}; {} CG s",
            row.label,
            worst(&d, &cg::NAMES),
            sig(row.seconds)
        )
    };
    let name = format!("CG {}", group.name);
    match group.trade {
        cg::Trade::Speed => {
            let mut sorted: Vec<&CgRow> = group.rows.iter().collect();
            sorted.sort_by(|a, b| a.seconds.total_cmp(&b.seconds));
            let k = sorted
                .iter()
                .position(|x| cg_within(x, reference))
                .unwrap_or(0);
            vec![
                name,
                f.name.into(),
                sorted[k].label.clone(),
                format!("{} CG s (3 seeds)", sig(sorted[k].seconds)),
                k.checked_sub(1)
                    .map_or("none cheaper studied".into(), |j| described(sorted[j])),
            ]
        }
        cg::Trade::Resolution { .. } => {
            let (widest, wider) = widest_within_floor(&group.rows);
            let (lo, hi) = group
                .rows
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(lo, hi), x| {
                    (lo.min(x.seconds), hi.max(x.seconds))
                });
            vec![
                name,
                f.name.into(),
                format!("{} (the widest within the floor)", widest.label),
                format!("{}–{} CG s at every w (3 seeds)", sig(lo), sig(hi)),
                wider.map_or("none wider studied".into(), |x| {
                    format!("one step wider, {}", described(x))
                }),
            ]
        }
    }
}

/// Tolerance of the restitution error |e/e_n − 1|: an order below the per cent to which
/// e_n of real particles is known, so that Δt never competes with the material parameter.
const RESTITUTION_TOLERANCE: f64 = 1e-3;
/// Tolerance of the energy drift of the elastic packing per 1000 t_c.
const DRIFT_TOLERANCE: f64 = 1e-3;

/// The largest divisor k studied that is needed for `error` to stay within `tolerance` at
/// it and every larger k (`rows` by increasing k); `None` when not even the largest does.
fn smallest_k_within<T>(
    rows: &[T],
    k: impl Fn(&T) -> f64,
    error: impl Fn(&T) -> f64,
    tolerance: f64,
) -> Option<f64> {
    let first = rows
        .iter()
        .rposition(|x| error(x) > tolerance)
        .map_or(0, |j| j + 1);
    rows.get(first).map(k)
}

fn closed_form_recommendation(r: &mut Report, c: &timestep::TimeStepStudy) {
    let name = |k: Option<f64>| k.map_or("none studied".into(), |k| format!("t_c/{k}"));
    r.para(&format!(
        "The closed-form cases, where chaos plays no part: the restitution of binary \
         collisions stays within {} of e_n from {} on, the energy drift of the elastic packing \
         below {} per 1000 t_c from {} on (section \"Time step\").",
        sig(RESTITUTION_TOLERANCE),
        name(smallest_k_within(
            &c.restitution,
            |x| x.divisor,
            timestep::Restitution::error,
            RESTITUTION_TOLERANCE
        )),
        sig(DRIFT_TOLERANCE),
        name(smallest_k_within(
            &c.drift,
            |d| d.divisor,
            |d| d.drift_per_1000_tc,
            DRIFT_TOLERANCE
        )),
    ));
}

/// The CG differences of `row` to `reference`: the same trajectories, so the error is the
/// reference's chaos floor alone.
fn cg_differences(row: &CgRow, reference: &CgRow) -> [Difference; 3] {
    std::array::from_fn(|k| {
        let r = reference.observed[k];
        Difference::new(row.observed[k].value, r.value, r.error)
    })
}

/// The plateau flows: design, and each reference with its seeds.
fn flows_section(r: &mut Report, s: &Studies) {
    r.heading(2, "The plateau flows");
    let f0 = &s.flows[0];
    r.para(&format!(
        "Two scenes: {}. Each of the seeds {:?} is spun up once, at the reference setting \
         (Δt = t_c/50, the paper's k_n = 2×10⁵ m g/l, skin 0.1 l, the f64 CPU engine), for {} \
         time units from Bagnold's start; every setting then branches from the same {} \
         plateau states for {} time units (the reference too, so its branches are measured as \
         every other's). A setting whose three branches are then judged relaxing or \
         undetermined has them lengthened by {} time units at a time, up to {}, until they \
         are decided (its row then says so); a lengthened branch continues from its \
         checkpoint, which makes it bit for bit the longer branch, checkpoints at every such \
         step being part of both (a run whose process was stopped continues from its last \
         checkpoint in the same way, its cost per time unit counting the seconds measured). \
         A setting's three branches are judged together by the plateau test \
         over replicas (`chute_regime::replicas::judge_replicas`, as `chute-sim judge A B C`; \
         docs/model.md §7), with windows of {} time units and a drift tolerance of {} per \
         window: the transient of their mean series is cut, each branch is judged over the \
         common stretch after it, and each observable is the mean of the three with the \
         larger of their scatter over √3 and their own errors combined. ⟨v_x⟩ is the \
         monitor's over the stretch; bulk φ the particle frames' (the middle half of the \
         particles by height, as the sweep table); μ_eff = −σ_xy/σ_yy and T^k_xx = σ^k_xx − \
         ρ D_y (∂_y V_x)² (model.md §5) from chute-cg over the stretch at w = d/4, point \
         masses, as ratios and means over the bulk (the heights holding the middle half of \
         the mass), seed by seed (their error: the seeds' scatter over √3). In steady flow the \
         momentum balance makes μ_eff = tan θ at every height, so it checks the flow and the \
         CG rather than measuring the rheology. Frames every {} time units, energy samples \
         every {}. Cost: wall and CPU seconds of each branch's process per simulated time \
         unit (mean of the three seeds ± their scatter over √3), with the 1-minute load \
         average at the branches' starts and ends; a steady result costs three seeds of \
         spin-up and branch at that rate. The near-sphere angle and start were checked \
         beforehand (24 December, one run, seed 1, 40 time units from Bagnold's start at \
         v_s = 0.65, windows of 14.1): ⟨v_x⟩ = 0.401 ± 0.003 over t = 25.9–40, and the \
         fitted approach v∞ − A e^(−t/T) has v∞ = 0.404 ± 0.005 and T = 5.5, so 20 time \
         units of spin-up are 3.7 T: what is left of the approach is e^(−3.7) = 2.5 % of its \
         amplitude.",
        s.flows
            .iter()
            .map(|f| format!("{} (`{}`)", f.label, f.source))
            .collect::<Vec<_>>()
            .join(" and "),
        SEEDS,
        f0.spin_up,
        SEEDS.len(),
        f0.branch,
        f0.branch_checkpoint,
        f0.max_branch,
        sig(f0
            .scene
            .get("run")
            .and_then(|t| t.get("window"))
            .and_then(toml::Value::as_float)
            .unwrap_or(f64::NAN)),
        sig(f0
            .scene
            .get("run")
            .and_then(|t| t.get("drift_tolerance"))
            .and_then(toml::Value::as_float)
            .unwrap_or(f64::NAN)),
        FRAME_INTERVAL,
        crate::study::plateau::ENERGY_INTERVAL,
    ));
    let mut rows = Vec::new();
    for (f, results) in s.flows.iter().zip(&s.results) {
        let reference = &results[0];
        let (stretch, detail, seeds) = match &reference.replay {
            Ok(rp) => (
                rp.stretch
                    .map_or("none".into(), |w| format!("{}–{}", sig(w[0]), sig(w[1]))),
                rp.detail.clone(),
                rp.members
                    .iter()
                    .map(|m| {
                        format!(
                            "{}: {} (transient {})",
                            m.seed,
                            m.statistics
                                .as_ref()
                                .map_or("—".into(), |st| estimate(Some(st.mean_velocity_x))),
                            m.transient_end.map_or("not ended".into(), sig)
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("; "),
            ),
            Err(e) => ("none".into(), e.clone(), "—".into()),
        };
        let mut row = vec![f.name.to_string(), reference.verdict(), stretch];
        row.extend(reference.observed.values.iter().map(|&v| estimate(v)));
        row.push(seeds);
        rows.push(row);
        r.para(&format!("{}: {detail}", f.name));
    }
    r.table(
        &[
            "flow",
            "verdict (3 seeds together)",
            "common stretch",
            "⟨v_x⟩",
            "bulk φ",
            "μ_eff (CG)",
            "T^k_xx (CG, w = d/4)",
            "⟨v_x⟩ of each seed",
        ],
        &rows,
    );
    floor_table(r, s);
}

/// The chaos floor of each flow and observable, with what it was pooled from.
fn floor_table(r: &mut Report, s: &Studies) {
    r.para(
        "The chaos floor: the error of a mean of three seeds that chaos alone leaves, what \
         three seeds of this length cannot resolve. The ± of the reference above is its own \
         three seeds' scatter over √3 (or their own errors, when larger), a variance of two \
         degrees of freedom, off by more than a factor of two in one set of seven. The \
         neighbour skins change no contact (section \"Neighbour skin\": none missed, none \
         spurious), so their branches are the reference's flow again with its sums in \
         another order, which chaos makes independent within a few time units: the floor is \
         the root mean square of the errors of the reference and of every skin judged steady, \
         two degrees of freedom each. Every setting's difference below is given relative to \
         the reference's value and in standard errors of the difference: the floor for the \
         reference and the larger of the floor and the setting's own error for the setting, \
         combined (the branches start from the same states, so this slightly overstates it).",
    );
    let mut rows = Vec::new();
    for (f, results) in s.flows.iter().zip(&s.results) {
        let reference = &results[0];
        let floor = &reference.floor;
        let mut row = vec![f.name.to_string(), floor.sets.to_string()];
        for k in 0..measure::NAMES.len() {
            let value = reference.observed.values[k].map(|v| v.value.abs());
            row.push(match (floor.errors[k], value) {
                (Some(e), Some(v)) => format!(
                    "{} ({} %, {} dof)",
                    sig(e),
                    sig(100.0 * e / v),
                    floor.degrees[k]
                ),
                (Some(e), None) => format!("{} ({} dof)", sig(e), floor.degrees[k]),
                _ => "—".into(),
            });
        }
        rows.push(row);
    }
    let mut header = vec!["flow", "sets pooled"];
    header.extend(measure::NAMES);
    r.table(&header, &rows);
}

/// One group of simulation settings: its table per flow and its picture per flow.
fn group_section(r: &mut Report, plots: &Path, g: &Group, s: &Studies) -> Result<()> {
    r.heading(2, g.title);
    match g.stem {
        "timestep" => closed_form(r, &s.closed),
        "skin" => skin_check(r, &s.skin),
        "precision" => r.para(&format!(
            "Adapter: {}. The GPU engine has f32 WGSL stages only; f64 runs on the CPU engine. \
             Both jobs ran with one thread (RAYON_NUM_THREADS and LP_NUM_THREADS = 1), so the \
             f32 cost is llvmpipe's on one core, not a GPU's.",
            s.adapter.as_ref().map_or("none found".into(), |a| format!(
                "{}, SHADER_F64 {}",
                a.description,
                if a.shader_f64 {
                    "offered"
                } else {
                    "not offered"
                }
            ))
        )),
        _ => {}
    }
    for (f, results) in s.flows.iter().zip(&s.results) {
        let reference = &results[0];
        if of_group(results, g).len() < 2 {
            r.para(&format!("{}: not run (see the plateau flows).", f.label));
            continue;
        }
        r.para(&format!("{}:", f.label));
        let rows: Vec<Vec<String>> = of_group(results, g)
            .into_iter()
            .map(|x| setting_row(x, reference, g, f.branch))
            .collect();
        let mut header = vec!["setting", "verdict"];
        header.extend(measure::NAMES);
        header.extend([
            "wall s per time unit",
            "CPU s per time unit",
            "load",
            "wall s per steady result",
        ]);
        r.table(&header, &rows);
        group_plot(r, plots, g, f, results)?;
    }
    Ok(())
}

fn setting_row(
    x: &SettingResult,
    reference: &SettingResult,
    g: &Group,
    branch: f64,
) -> Vec<String> {
    let mut row = vec![name_in_group(x.setting, g), verdict_with_length(x, branch)];
    let differences = x.differences(reference);
    for (v, d) in x.observed.values.iter().zip(differences) {
        row.push(match (x.setting, d) {
            (Setting::Reference, _) | (_, None) => estimate(*v),
            (_, d) => format!("{}, {}", estimate(*v), difference(d)),
        });
    }
    match x.cost {
        Some(c) => row.extend([
            format!(
                "{} ± {}",
                sig(c.wall_per_time.value),
                sig(c.wall_per_time.error)
            ),
            sig(c.cpu_per_time),
            format!("{}–{}", sig(c.load[0]), sig(c.load[1])),
            // A run that did not settle has no steady result to price.
            if x.is_steady() {
                sig(c.per_result)
            } else {
                "none (not steady)".into()
            },
        ]),
        None => row.extend([
            "not run".into(),
            String::new(),
            String::new(),
            String::new(),
        ]),
    }
    row
}

/// The verdict of `x`, with the length of its branches where they were lengthened beyond
/// the flow's `branch`.
fn verdict_with_length(x: &SettingResult, branch: f64) -> String {
    if x.length > branch * (1.0 + 1e-9) {
        format!("{} (branches lengthened to {})", x.verdict(), sig(x.length))
    } else {
        x.verdict()
    }
}

/// The group's picture for one flow: each observable's |difference| against the wall
/// seconds per time unit, with its 2σ chaos band dashed.
fn group_plot(
    r: &mut Report,
    plots: &Path,
    g: &Group,
    f: &Flow,
    results: &[SettingResult],
) -> Result<()> {
    let reference = &results[0];
    // Joined in the order of the setting's values, so a curve follows the parameter.
    let others: Vec<&SettingResult> = of_group(results, g)
        .into_iter()
        .filter(|x| x.setting != Setting::Reference)
        .collect();
    let cost = |x: &SettingResult| x.cost.map_or(f64::NAN, |c| c.wall_per_time.value);
    let mut curves = Vec::new();
    for (k, name) in measure::NAMES.iter().enumerate() {
        let points = |band: bool| -> Vec<(f64, f64)> {
            others
                .iter()
                .filter_map(|x| {
                    let d = x.differences(reference)[k]?;
                    Some((
                        cost(x),
                        if band {
                            FLOOR_SIGMAS * d.relative_error
                        } else {
                            d.relative.abs()
                        },
                    ))
                })
                .collect()
        };
        curves.push(Curve {
            label: format!("{name}: |Δ|/ref"),
            points: points(false),
            colour: k,
            dashed: false,
        });
        curves.push(Curve {
            label: format!("{name}: {FLOOR_SIGMAS}σ chaos band"),
            points: points(true),
            colour: k,
            dashed: true,
        });
    }
    // A figure without a point would show nothing but axes and a legend.
    if curves.iter().all(|c| c.points.is_empty()) {
        r.para(&format!(
            "No figure for {}: no setting of this group has a difference to show (its \
             branches or the reference's were not judged steady; the verdicts are in the \
             table above).",
            f.name
        ));
        return Ok(());
    }
    // Labelled where drawn: a setting without a verdict to compare has no point.
    let marks = others
        .iter()
        .filter(|x| x.differences(reference).iter().any(Option::is_some))
        .map(|x| (cost(x), name_in_group(x.setting, g)))
        .collect();
    let figure = Figure {
        marks,
        stem: format!("{}-{}", g.stem, f.name),
        title: format!("{}: {}", g.stem, f.label),
        x_label: "wall s per time unit (one core)".into(),
        y_label: "relative difference to the reference".into(),
        curves,
    };
    let png = save(plots, &figure)?;
    r.image(&format!("{} against cost, {}", g.stem, f.name), &png);
    Ok(())
}

/// The closed-form cases of the time step: restitution and energy drift.
fn closed_form(r: &mut Report, c: &timestep::TimeStepStudy) {
    r.para(
        "Closed-form cases (no chaos): one head-on collision at relative speed 0.2 √(g l) of \
         two spheres (ζ = 1) and of two parallel ζ = 2 rods hitting broadside, e_n = 0.88, \
         μ = 0; error = |e/e_n − 1| (the continuous-time linear spring-dashpot gives e_n \
         exactly, so all of it is the time step's; the same at every k_n, as e depends on \
         Δt/t_c alone).",
    );
    r.table(
        &["k", "e spheres", "e rods", "error (worst)"],
        &c.restitution
            .iter()
            .map(|x| {
                vec![
                    sig(x.divisor),
                    format!("{:.5}", x.spheres),
                    format!("{:.5}", x.rods),
                    sig(x.error()),
                ]
            })
            .collect::<Vec<_>>(),
    );
    r.para(&format!(
        "Energy drift: {} frictionless elastic (e_n = 1) ζ = 1.5 rods falling from a lattice \
         onto the rough base under vertical gravity, {} t_c. E = kinetic (translation and \
         rotation) + gravitational + elastic (k_n δ²/2). Drift = |E(T) − E(0)| / ⟨K⟩ scaled \
         linearly to 1000 t_c; excursion = max_t |E(t) − E(0)| / ⟨K⟩.",
        c.packing_particles, c.packing_contact_times
    ));
    r.table(
        &[
            "k",
            "drift per 1000 t_c",
            "max excursion",
            "wall s per time unit",
        ],
        &c.drift
            .iter()
            .map(|d| {
                vec![
                    sig(d.divisor),
                    sig(d.drift_per_1000_tc),
                    sig(d.max_excursion),
                    sig(d.seconds_per_time),
                ]
            })
            .collect::<Vec<_>>(),
    );
    r.para("The plateau flows:");
}

/// The skin's missed-contact check.
fn skin_check(r: &mut Report, sk: &skin::SkinStudy) {
    r.para(&format!(
        "Missed contacts: the rods' reference plateau state (seed 1, {} particles) run {} steps \
         per skin on the CPU engine; every {} steps the contacts of the engine's records are \
         compared with a brute-force test of all particle and base pairs.",
        sk.particles, sk.steps, sk.check_every
    ));
    r.table(
        &[
            "skin / l",
            "rebuilds per 1000 steps",
            "µs per step",
            "listed pairs",
            "contacts checked",
            "missed",
            "spurious",
        ],
        &sk.rows
            .iter()
            .map(|x| {
                vec![
                    sig(x.skin),
                    sig(x.rebuilds_per_1000),
                    sig(x.micros_per_step),
                    x.listed_pairs.to_string(),
                    x.checked.to_string(),
                    x.missed.to_string(),
                    x.spurious.to_string(),
                ]
            })
            .collect::<Vec<_>>(),
    );
    r.para("The plateau flows:");
}

/// Output cadence against file size and run time.
fn cadence_section(r: &mut Report, s: &Studies) {
    r.heading(2, "Output cadence");
    r.para(&format!(
        "Runs of {} time units from seed 1's plateau state at the reference, particle and \
         contact frames at the same interval (energy samples every {}; the header and base are \
         a larger share of a short file than of a long one). What fewer frames cost in the \
         coarse-grained observables is the group \"frames used\" of the coarse-graining below.",
        s.flows[0].cadence_run,
        crate::study::plateau::ENERGY_INTERVAL
    ));
    let mut rows = Vec::new();
    for (flow, f) in s.flows.iter().enumerate() {
        for interval in CADENCES {
            let c = Job::Cadence { flow, interval }.cost(&s.work, &s.flows);
            rows.push(match c {
                Some(c) => vec![
                    f.name.into(),
                    sig(interval),
                    sig(c.file_bytes as f64 / 1e6 / c.time),
                    sig(c.wall_per_time()),
                    sig(c.cpu_seconds / c.time),
                    format!("{}–{}", sig(c.load[0]), sig(c.load[1])),
                ],
                None => vec![
                    f.name.into(),
                    sig(interval),
                    "not run".into(),
                    String::new(),
                    String::new(),
                    String::new(),
                ],
            });
        }
    }
    r.table(
        &[
            "flow",
            "frame interval",
            "MB per time unit",
            "wall s per time unit",
            "CPU s per time unit",
            "load",
        ],
        &rows,
    );
}

/// The coarse-graining groups: a table and a picture per group and flow.
fn cg_section(r: &mut Report, plots: &Path, s: &Studies) -> Result<()> {
    r.heading(2, "Coarse-graining");
    r.para(&format!(
        "On the reference branches (three seeds, the common stretch of their replica verdict), \
         each setting against its group's reference (first row): frames used (every n-th of \
         the frames every {FRAME_INTERVAL}), kernel width w around d/4, and mass elements per \
         rod (n_q Gauss–Legendre points along the core against the standard point mass). The \
         trajectories are the same, so a difference is the setting's alone; it is given in \
         units of the reference's chaos floor (the seeds' scatter over √3), against which \
         it is judged. CG s: wall seconds of the profile runs over the three seeds."
    ));
    for (f, groups) in s.flows.iter().zip(&s.cg) {
        if groups.stretch.is_none() {
            r.para(&format!(
                "{}: the reference gave no common stretch; nothing measured.",
                f.label
            ));
            continue;
        }
        for group in &groups.groups {
            let (name, rows) = (group.name, &group.rows);
            r.para(&format!("{}, {name}:", f.label));
            let reference = &rows[0];
            let mut header = vec!["setting"];
            header.extend(cg::NAMES);
            header.push("CG s");
            let table: Vec<Vec<String>> = rows
                .iter()
                .map(|row| {
                    let mut cells = vec![row.label.clone()];
                    for (k, d) in cg_differences(row, reference).iter().enumerate() {
                        cells.push(if std::ptr::eq(row, reference) {
                            estimate(Some(row.observed[k]))
                        } else {
                            format!("{}, {}", sig(row.observed[k].value), difference(Some(*d)))
                        });
                    }
                    cells.push(sig(row.seconds));
                    cells
                })
                .collect();
            r.table(&header, &table);
            cg_plot(r, plots, group, f)?;
        }
    }
    Ok(())
}

/// A group's picture: each observable's difference and chaos band against the wall seconds
/// (a trade of speed) or against the group's parameter (a trade of resolution, whose
/// settings all cost the same: against seconds they would stand on one vertical line).
fn cg_plot(r: &mut Report, plots: &Path, group: &CgGroupRows, f: &Flow) -> Result<()> {
    let (name, rows) = (group.name, &group.rows);
    let reference = &rows[0];
    let (abscissa, x_label): (fn(&CgRow) -> f64, String) = match group.trade {
        cg::Trade::Speed => (|x| x.seconds, "CG wall seconds (three seeds)".into()),
        cg::Trade::Resolution { axis } => (|x| x.value, axis.into()),
    };
    // In order of the abscissa, so a curve follows it.
    let mut others: Vec<&CgRow> = rows[1..].iter().collect();
    others.sort_by(|a, b| abscissa(a).total_cmp(&abscissa(b)));
    let mut curves = Vec::new();
    for (k, observable) in cg::NAMES.iter().enumerate() {
        let points = others
            .iter()
            .map(|x| (abscissa(x), cg_differences(x, reference)[k].relative.abs()))
            .collect();
        curves.push(Curve {
            label: format!("{observable}: |Δ|/ref"),
            points,
            colour: k,
            dashed: false,
        });
        let band = others
            .iter()
            .map(|x| {
                (
                    abscissa(x),
                    FLOOR_SIGMAS * reference.observed[k].error / reference.observed[k].value.abs(),
                )
            })
            .collect();
        curves.push(Curve {
            label: format!("{observable}: {FLOOR_SIGMAS}σ chaos band"),
            points: band,
            colour: k,
            dashed: true,
        });
    }
    let marks = others
        .iter()
        .map(|x| (abscissa(x), x.label.clone()))
        .collect();
    let against = match group.trade {
        cg::Trade::Speed => "cost",
        cg::Trade::Resolution { .. } => "its parameter",
    };
    let figure = Figure {
        marks,
        stem: format!("cg-{}-{}", name.replace(' ', "-"), f.name),
        title: format!("CG {name}: {}", f.label),
        x_label,
        y_label: "relative difference to the group's reference".into(),
        curves,
    };
    let png = save(plots, &figure)?;
    r.image(&format!("CG {name} against {against}, {}", f.name), &png);
    Ok(())
}

/// The cost of each effect of the contact law, per engine.
fn effects_section(r: &mut Report, eff: &effects::EffectsStudy) {
    r.heading(2, "Cost of each effect");
    r.para(&format!(
        "The near-sphere and rod plateau states (seed 1), the contact law switched one effect \
         at a time (Δt = t_c/50 of that law), {} steps after 20 warm-up steps. Rotation cannot \
         be switched on alone: the engines integrate it exactly when friction or rods call for \
         it.",
        eff.steps
    ));
    r.table(
        &[
            "configuration",
            "engine effects",
            "backend",
            "µs per step",
            "µs per particle-step",
        ],
        &eff.rows
            .iter()
            .map(|e| {
                vec![
                    e.label.clone(),
                    e.effects.clone(),
                    e.backend.clone(),
                    sig(e.micros_per_step),
                    sig(e.micros_per_step / e.particles as f64),
                ]
            })
            .collect::<Vec<_>>(),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(value: f64, phi: f64) -> CgRow {
        let e = |value| Estimate { value, error: 0.01 };
        CgRow {
            label: format!("w = {value} d"),
            observed: [e(phi), e(1.0), e(1.0)],
            seconds: 1.0,
            value,
        }
    }

    /// Widths 0.5 and 1 agree with the reference 0.25 within 2σ of its floor, 2 does not,
    /// 4 would again (by chance): the widest is 1, reached without crossing 2, and 2 is the
    /// step beyond; the narrower width outside the floor does not matter.
    #[test]
    fn the_widest_kernel_within_the_floor_is_reached_from_the_reference_without_a_gap() {
        let rows = [
            row(0.25, 1.0),
            row(0.125, 1.5),
            row(4.0, 1.0),
            row(0.5, 1.01),
            row(2.0, 1.05),
            row(1.0, 0.99),
        ];
        let (widest, wider) = widest_within_floor(&rows);
        assert_eq!(widest.value, 1.0);
        assert_eq!(wider.map(|x| x.value), Some(2.0));
        let (widest, wider) = widest_within_floor(&rows[..2]);
        assert_eq!((widest.value, wider.is_none()), (0.25, true));
    }
}
