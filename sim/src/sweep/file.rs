//! Sweep files: the base scene, the axes and the `[run]` overrides, expanded into points.
//!
//! Each point is the base scene's TOML table with the point's values written in, validated
//! by the one scene parser ([`RunConfig::parse`]). An error about a value the sweep set is
//! reported at that value in the sweep file.

use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::{Spanned, Table, Value};

use crate::config::locate::Source;
use crate::config::{ConfigError, RunConfig, DEFAULT_SCENE};
use crate::input::read_text;

/// Most points a sweep may have (the product of its axes): each is a run of its own, and
/// its scene is built and checked before the first point starts.
pub const MAX_POINTS: usize = 10_000;

/// Name of the built-in default scene in errors and in the table.
pub const DEFAULT_SCENE_NAME: &str = "<built-in default>";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    scene: Option<Spanned<String>>,
    continuation: Option<Spanned<Continuation>>,
    axes: AxesSection,
    run: Option<Spanned<Table>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AxesSection {
    inclination_deg: Option<Spanned<Value>>,
    zeta: Option<Spanned<Vec<Spanned<f64>>>>,
    scenes: Option<Spanned<Vec<Spanned<String>>>>,
    seeds: Option<Spanned<Vec<Spanned<u64>>>>,
}

/// One point of a sweep: a complete scene.
#[derive(Debug, Clone)]
pub struct Point {
    /// Position in the sweep (the Slurm array index).
    pub index: usize,
    /// File-name stem, such as `theta-24.0_zeta-1.5_seed-1`.
    pub name: String,
    /// The scene text of the point (what its run file stores).
    pub text: String,
    /// The validated scene.
    pub config: RunConfig,
    /// The scene file it was made from, as the sweep file names it (or
    /// [`DEFAULT_SCENE_NAME`]).
    pub scene: String,
}

/// Whether the angles of a sweep start from rest (as their scene says) or each from the
/// final state of the angle before it (docs/sweep.md, "Continuation").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Continuation {
    /// Every point starts as its scene says.
    #[default]
    None,
    /// Angles in ascending order, each from its steady predecessor.
    Ascending,
    /// Angles in descending order, each from its steady predecessor.
    Descending,
}

/// A parsed sweep: its points in order (inclination slowest, seed fastest).
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The sweep file.
    pub source: PathBuf,
    /// The points.
    pub points: Vec<Point>,
    /// How the angles start.
    pub continuation: Continuation,
    /// The chains: indices of points run one after the other, each continuing from the one
    /// before when `continuation` asks for it; without continuation one point each.
    pub chains: Vec<Vec<usize>>,
}

/// A value the sweep writes into the scene, with where it came from.
#[derive(Debug, Clone)]
struct Setting {
    /// Dotted scene key (`particles.zeta`), as scene errors name it.
    scene_key: String,
    value: Value,
    /// Dotted sweep key and span, for errors.
    sweep_key: String,
    span: Range<usize>,
}

/// One value along one axis.
#[derive(Debug, Clone)]
struct AxisValue {
    setting: Setting,
    /// Fragment of the point name.
    label: String,
}

/// A base scene: where it is, its text.
struct BaseScene {
    /// Path (for errors).
    name: String,
    /// As the sweep file writes it (relative to the sweep file), or [`DEFAULT_SCENE_NAME`]:
    /// the same wherever the sweep is run from.
    written: String,
    text: String,
    span: Option<Range<usize>>,
}

impl BaseScene {
    /// Fragment of the point name when the sweep has several scenes: the file stem.
    fn label(&self) -> String {
        let stem = Path::new(&self.name)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        format!("scene-{stem}")
    }
}

/// Shortest decimal that reads back as `x`, with at least one digit after the point.
fn label(x: f64) -> String {
    let s = format!("{x}");
    if s.contains('.') || s.contains('e') {
        s
    } else {
        format!("{s}.0")
    }
}

impl Sweep {
    /// Reads and expands the sweep file at `path`.
    pub fn load(path: &Path) -> Result<Sweep, ConfigError> {
        let text = read_text(path, "sweep file")
            .map_err(|e| ConfigError::of_file(&path.display().to_string(), e.to_string()))?;
        Sweep::parse(path, &text)
    }

    /// Expands the sweep file `text` (read from `path`; scene paths are relative to it).
    pub fn parse(path: &Path, text: &str) -> Result<Sweep, ConfigError> {
        let source = path.display().to_string();
        let ctx = Source {
            name: &source,
            text,
        };
        let file: SweepFile = toml::from_str(text).map_err(|e| ctx.toml_error(&e))?;
        let folder = path.parent().unwrap_or(Path::new(""));
        let axes = &file.axes;
        let bases = base_scenes(&ctx, folder, &file)?;
        let angles = inclinations(&ctx, axes.inclination_deg.as_ref())?;
        let zetas = zetas(&ctx, axes.zeta.as_ref())?;
        let seeds = seeds(&ctx, axes.seeds.as_ref())?;
        refuse_two_lengths(&ctx, file.run.as_ref())?;
        let run = run_settings(file.run.as_ref());
        let sizes = [angles.len(), bases.len(), zetas.len(), seeds.len()];
        refuse_too_many(&ctx, sizes)?;
        let mut points = Vec::new();
        for angle in &angles {
            for base in &bases {
                for zeta in &zetas {
                    for seed in &seeds {
                        let scene_label = (bases.len() > 1).then(|| base.label());
                        let labels = [angle.as_ref().map(|a| a.label.clone()), scene_label]
                            .into_iter()
                            .chain([zeta, seed].map(|v| v.as_ref().map(|v| v.label.clone())))
                            .flatten()
                            .collect();
                        let values = [angle, zeta, seed].into_iter().flatten();
                        let settings = values.map(|v| &v.setting).chain(&run).collect();
                        let index = points.len();
                        points.push(make_point(&ctx, base, labels, settings, index)?);
                    }
                }
            }
        }
        refuse_duplicates(&ctx, &points)?;
        let continuation = continuation(&ctx, file.continuation.as_ref(), angles.len())?;
        let chains = chains(&points, continuation, angles.len());
        Ok(Sweep {
            source: path.to_path_buf(),
            points,
            continuation,
            chains,
        })
    }

    /// The point with array index `index`.
    pub fn point(&self, index: usize) -> Option<&Point> {
        self.points.get(index)
    }

    /// The chain that holds point `index`.
    pub fn chain_of(&self, index: usize) -> Option<usize> {
        self.chains.iter().position(|c| c.contains(&index))
    }
}

/// The continuation the sweep asks for; it needs an inclination axis of several angles.
fn continuation(
    ctx: &Source,
    v: Option<&Spanned<Continuation>>,
    angles: usize,
) -> Result<Continuation, ConfigError> {
    let Some(v) = v else {
        return Ok(Continuation::None);
    };
    if *v.get_ref() != Continuation::None && angles < 2 {
        return Err(ctx.at(
            Some(v.span()),
            "continuation",
            "needs an axis `axes.inclination_deg` of at least two angles to continue along".into(),
        ));
    }
    Ok(*v.get_ref())
}

/// Groups the points into chains: with continuation, the points that differ only in θ,
/// in the order of θ the continuation asks for (the inclination axis varies slowest, so
/// point `a · group + g` is angle `a` of group `g`).
fn chains(points: &[Point], continuation: Continuation, angles: usize) -> Vec<Vec<usize>> {
    if continuation == Continuation::None {
        return (0..points.len()).map(|k| vec![k]).collect();
    }
    let group = points.len() / angles;
    (0..group)
        .map(|g| {
            let mut chain: Vec<usize> = (0..angles).map(|a| a * group + g).collect();
            chain.sort_by(|&i, &j| {
                let (a, b) = (
                    points[i].config.inclination_deg,
                    points[j].config.inclination_deg,
                );
                match continuation {
                    Continuation::Descending => b.total_cmp(&a),
                    _ => a.total_cmp(&b),
                }
            });
            chain
        })
        .collect()
}

/// Refuses a sweep whose axes (of these lengths) make more than [`MAX_POINTS`] points,
/// before any point is made.
fn refuse_too_many(ctx: &Source, sizes: [usize; 4]) -> Result<(), ConfigError> {
    let total: f64 = sizes.iter().map(|&n| n as f64).product();
    if total <= MAX_POINTS as f64 {
        return Ok(());
    }
    let [angles, scenes, zetas, seeds] = sizes;
    Err(ctx.at(
        None,
        "axes",
        format!(
            "{angles} angles × {scenes} scenes × {zetas} ζ × {seeds} seeds make {total} points, more than the {MAX_POINTS} a sweep may have: split it into several sweeps"
        ),
    ))
}

/// The base scenes: the `scenes` axis, else `scene`, else the built-in default.
fn base_scenes(ctx: &Source, folder: &Path, f: &SweepFile) -> Result<Vec<BaseScene>, ConfigError> {
    if let (Some(list), Some(one)) = (&f.axes.scenes, &f.scene) {
        return Err(ctx.at(
            Some(list.span()),
            "axes.scenes",
            format!(
                "give either `scene` (line {}) or the axis `axes.scenes`, not both",
                ctx.line_of(one.span().start)
            ),
        ));
    }
    if let (Some(list), Some(z)) = (&f.axes.scenes, &f.axes.zeta) {
        return Err(ctx.at(
            Some(z.span()),
            "axes.zeta",
            format!(
                "give either `axes.zeta` or `axes.scenes` (line {}), not both",
                ctx.line_of(list.span().start)
            ),
        ));
    }
    let files: Vec<&Spanned<String>> = match (&f.axes.scenes, &f.scene) {
        (Some(list), _) => {
            non_empty(ctx, list, "axes.scenes")?;
            list.get_ref().iter().collect()
        }
        (None, Some(one)) => vec![one],
        (None, None) => {
            return Ok(vec![BaseScene {
                name: DEFAULT_SCENE_NAME.to_string(),
                written: DEFAULT_SCENE_NAME.to_string(),
                text: DEFAULT_SCENE.to_string(),
                span: None,
            }])
        }
    };
    let key = if f.axes.scenes.is_some() {
        "axes.scenes"
    } else {
        "scene"
    };
    refuse_same_stems(ctx, &files, key)?;
    files
        .into_iter()
        .map(|s| {
            let path = folder.join(s.get_ref());
            let text = read_text(&path, "scene file")
                .map_err(|e| ctx.at(Some(s.span()), key, format!("{}: {e}", path.display())))?;
            Ok(BaseScene {
                name: path.display().to_string(),
                written: s.get_ref().clone(),
                text,
                span: Some(s.span()),
            })
        })
        .collect()
}

/// Refuses two scene files with the same file stem (`a/x.toml`, `b/x.toml`): a point's
/// name holds the stem only, so their points would share names.
fn refuse_same_stems(
    ctx: &Source,
    files: &[&Spanned<String>],
    key: &str,
) -> Result<(), ConfigError> {
    let stem = |s: &Spanned<String>| Path::new(s.get_ref()).file_stem().map(|x| x.to_owned());
    for (i, f) in files.iter().enumerate() {
        let same = |e: &&&Spanned<String>| stem(e) == stem(f) && e.get_ref() != f.get_ref();
        if let Some(earlier) = files[..i].iter().find(same) {
            return Err(ctx.at(
                Some(f.span()),
                key,
                format!(
                    "`{}` and `{}` have the same file stem, which names their points: rename one",
                    earlier.get_ref(),
                    f.get_ref()
                ),
            ));
        }
    }
    Ok(())
}

fn non_empty<T>(ctx: &Source, list: &Spanned<Vec<T>>, key: &str) -> Result<(), ConfigError> {
    if list.get_ref().is_empty() {
        Err(ctx.at(
            Some(list.span()),
            key,
            "is empty: an axis needs at least one value".into(),
        ))
    } else {
        Ok(())
    }
}

/// `[a, b, …]` or `{ from, to, step }` (both ends included).
fn inclinations(
    ctx: &Source,
    v: Option<&Spanned<Value>>,
) -> Result<Vec<Option<AxisValue>>, ConfigError> {
    let Some(v) = v else { return Ok(vec![None]) };
    let key = "axes.inclination_deg";
    let span = v.span();
    let bad = |message: String| ctx.at(Some(span.clone()), key, message);
    let number = |x: &Value| x.as_float().or_else(|| x.as_integer().map(|i| i as f64));
    let angles: Vec<f64> = match v.get_ref() {
        Value::Array(list) => list
            .iter()
            .map(|x| number(x).ok_or_else(|| bad(format!("value {x} is not a number"))))
            .collect::<Result<_, _>>()?,
        Value::Table(t) => {
            if let Some(k) = t
                .keys()
                .find(|k| !["from", "to", "step"].contains(&k.as_str()))
            {
                return Err(bad(format!(
                    "unknown key `{k}` in the range, expected `from`, `to` and `step`"
                )));
            }
            let get = |k: &str| {
                t.get(k)
                    .and_then(number)
                    .ok_or_else(|| bad(format!("the range needs a number `{k}`")))
            };
            range(get("from")?, get("to")?, get("step")?).map_err(bad)?
        }
        other => {
            return Err(bad(format!(
                "value {other} must be a list of angles or a range {{ from, to, step }}"
            )))
        }
    };
    if angles.is_empty() {
        return Err(bad("is empty: an axis needs at least one value".into()));
    }
    Ok(angles
        .into_iter()
        .map(|a| {
            Some(AxisValue {
                setting: Setting {
                    scene_key: "inclination_deg".into(),
                    value: Value::Float(a),
                    sweep_key: key.into(),
                    span: span.clone(),
                },
                label: format!("theta-{}", label(a)),
            })
        })
        .collect())
}

/// from, from + step, …, up to `to` (included when within 10⁻⁹ step of it).
fn range(from: f64, to: f64, step: f64) -> Result<Vec<f64>, String> {
    if !(step > 0.0 && step.is_finite() && from.is_finite() && to.is_finite()) {
        return Err(format!(
            "step {step} must be positive (and the ends finite)"
        ));
    }
    if to < from {
        return Err(format!("`to` = {to} is below `from` = {from}"));
    }
    // Counted in reals before anything is allocated: a tiny step asks for billions.
    let count = ((to - from) / step + 1e-9).floor() + 1.0;
    if count > MAX_POINTS as f64 {
        return Err(format!(
            "from {from} to {to} in steps of {step} makes {count:.4e} angles, more than the {MAX_POINTS} points a sweep may have: give a larger step"
        ));
    }
    let count = count as usize;
    // Each value from its index, not by repeated addition, and rounded to 12 significant
    // digits so that 24.0 + 3 · 0.1 is written 24.3 in the point's name and scene.
    Ok((0..count)
        .map(|k| {
            let x = from + k as f64 * step;
            format!("{x:.12e}").parse().unwrap_or(x)
        })
        .collect())
}

fn zetas(
    ctx: &Source,
    v: Option<&Spanned<Vec<Spanned<f64>>>>,
) -> Result<Vec<Option<AxisValue>>, ConfigError> {
    let Some(list) = v else { return Ok(vec![None]) };
    non_empty(ctx, list, "axes.zeta")?;
    Ok(list
        .get_ref()
        .iter()
        .map(|z| {
            Some(AxisValue {
                setting: Setting {
                    scene_key: "particles.zeta".into(),
                    value: Value::Float(*z.get_ref()),
                    sweep_key: "axes.zeta".into(),
                    span: z.span(),
                },
                label: format!("zeta-{}", label(*z.get_ref())),
            })
        })
        .collect())
}

fn seeds(
    ctx: &Source,
    v: Option<&Spanned<Vec<Spanned<u64>>>>,
) -> Result<Vec<Option<AxisValue>>, ConfigError> {
    let Some(list) = v else { return Ok(vec![None]) };
    non_empty(ctx, list, "axes.seeds")?;
    list.get_ref()
        .iter()
        .map(|s| {
            let seed = *s.get_ref();
            let value = i64::try_from(seed).map_err(|_| {
                ctx.at(
                    Some(s.span()),
                    "axes.seeds",
                    format!("value {seed} is above the largest TOML integer"),
                )
            })?;
            Ok(Some(AxisValue {
                setting: Setting {
                    scene_key: "seed".into(),
                    value: Value::Integer(value),
                    sweep_key: "axes.seeds".into(),
                    span: s.span(),
                },
                label: format!("seed-{seed}"),
            }))
        })
        .collect()
}

/// The `[run]` keys, each a setting of the scene's `[run]` table.
/// Refuses a `[run]` that gives both `steps` and `duration`: a point takes one run length
/// (the sweep's replaces the scene's), and one of the two would be dropped without a word.
fn refuse_two_lengths(ctx: &Source, run: Option<&Spanned<Table>>) -> Result<(), ConfigError> {
    match run {
        Some(r) if r.get_ref().contains_key("steps") && r.get_ref().contains_key("duration") => {
            Err(ctx.at(
                Some(r.span()),
                "run.steps",
                "give either `run.steps` or `run.duration` in the sweep's [run], not both".into(),
            ))
        }
        _ => Ok(()),
    }
}

fn run_settings(run: Option<&Spanned<Table>>) -> Vec<Setting> {
    let Some(run) = run else { return Vec::new() };
    run.get_ref()
        .iter()
        .map(|(k, v)| Setting {
            scene_key: format!("run.{k}"),
            value: v.clone(),
            sweep_key: format!("run.{k}"),
            span: run.span(),
        })
        .collect()
}

/// Writes `setting` into `table`. A run length replaces the scene's (duration or steps).
fn apply(table: &mut Table, setting: &Setting) {
    let (section, key) = match setting.scene_key.split_once('.') {
        Some((s, k)) => (Some(s), k),
        None => (None, setting.scene_key.as_str()),
    };
    let target = match section {
        None => table,
        Some(s) => {
            let entry = table
                .entry(s.to_string())
                .or_insert_with(|| Value::Table(Table::new()));
            if !entry.is_table() {
                *entry = Value::Table(Table::new());
            }
            match entry.as_table_mut() {
                Some(t) => t,
                None => return,
            }
        }
    };
    if section == Some("run") && (key == "duration" || key == "steps") {
        target.remove("duration");
        target.remove("steps");
    }
    target.insert(key.to_string(), setting.value.clone());
}

fn make_point(
    ctx: &Source,
    base: &BaseScene,
    labels: Vec<String>,
    settings: Vec<&Setting>,
    index: usize,
) -> Result<Point, ConfigError> {
    let mut table: Table = toml::from_str(&base.text).map_err(|e| {
        let scene = Source {
            name: &base.name,
            text: &base.text,
        };
        let mut err = scene.toml_error(&e);
        if let Some(span) = &base.span {
            err.message = format!(
                "{} (scene of {}:{})",
                err.message,
                ctx.name,
                ctx.line_of(span.start)
            );
        }
        err
    })?;
    for s in &settings {
        apply(&mut table, s);
    }
    let name = if labels.is_empty() {
        "point".to_string()
    } else {
        labels.join("_")
    };
    let body = toml::to_string(&table).map_err(|e| {
        ctx.at(
            None,
            "",
            format!("point {name}: the scene cannot be written: {e}"),
        )
    })?;
    let text = format!(
        "# Point {index} of a chute-sim sweep ({name}), made from {}.\n{body}",
        base.written
    );
    let config =
        RunConfig::parse(&base.name, &text, None).map_err(|e| locate(ctx, base, &settings, e))?;
    Ok(Point {
        index,
        name,
        text,
        config,
        scene: base.written.clone(),
    })
}

/// Moves a scene error to where its cause is: the sweep's value for a key the sweep set,
/// else the base scene file's own line (parsing the base alone finds it).
fn locate(ctx: &Source, base: &BaseScene, settings: &[&Setting], e: ConfigError) -> ConfigError {
    if let Some(s) = settings.iter().find(|s| s.scene_key == e.key) {
        return ctx.at(Some(s.span.clone()), &s.sweep_key, e.message);
    }
    match RunConfig::parse(&base.name, &base.text, None) {
        Err(own) if own.key == e.key => own,
        _ => ConfigError {
            message: format!("{} (in the scene the sweep {} makes)", e.message, ctx.name),
            line: None,
            ..e
        },
    }
}

fn refuse_duplicates(ctx: &Source, points: &[Point]) -> Result<(), ConfigError> {
    for (i, p) in points.iter().enumerate() {
        if points[..i].iter().any(|q| q.name == p.name) {
            return Err(ctx.at(
                None,
                "axes",
                format!(
                    "two points are both named `{}`: an axis repeats a value",
                    p.name
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_include_both_ends_without_drift() {
        assert_eq!(
            range(24.0, 24.3, 0.1).unwrap(),
            vec![24.0, 24.1, 24.2, 24.3]
        );
        assert_eq!(range(20.0, 30.0, 5.0).unwrap(), vec![20.0, 25.0, 30.0]);
        assert!(range(1.0, 0.0, 1.0).is_err());
        assert!(range(0.0, 1.0, 0.0).is_err());
    }

    #[test]
    fn labels_read_back_as_their_value() {
        assert_eq!(label(24.0), "24.0");
        assert_eq!(label(1.25), "1.25");
    }
}
