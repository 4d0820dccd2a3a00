//! Set-up of a chute: the rough base of fixed spheres (model.md §2: by default the lowest spheres
//! of a slab settled on the wall in the CPU engine), cached on disk so the runs of one scene
//! share it, and the flowing particles inserted at random non-overlapping positions and
//! orientations above it.

use std::collections::HashMap;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use chute_model::contact::{damping, from_restitution};
use chute_model::engine::{Engine, EngineError};
use chute_model::geometry::{minimum_image, segment_distance};
use chute_model::scene::{BaseSphere, Physics, Scene, SceneError, Shape};
use chute_model::state::State;
use glam::{DQuat, DVec3};
use sha2::{Digest, Sha256};

use crate::config::{BaseKind, BaseSpec, RunConfig, PAPER_BASE_PER_DIAMETER_SQUARED};
use chute_formats::rng::SplitMix64;
use chute_model::random::RandomGeometry;

/// Overlap (as a fraction of R) below which the relaxed base counts as overlap-free.
const BASE_OVERLAP_TOLERANCE: f64 = 1e-6;
/// Clearance between inserted particles, as a fraction of r, so that none starts in contact.
const INSERT_CLEARANCE: f64 = 0.02;
/// Random placements tried per particle before the insertion layer grows.
const INSERT_TRIES: usize = 200;

/// A set-up that failed.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The base cannot be made at the requested coverage.
    #[error("base: {0}")]
    Base(String),
    /// The assembled scene does not validate.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The flowing particles do not fit below the top of the box.
    #[error("{0}")]
    Room(String),
    /// A signal asked the program to stop while the base settled.
    #[error("interrupted while the base of {spheres} spheres settled (settling time {time:.1} of at most {limit} √(2R/g)): nothing was written or cached; run the command again")]
    Interrupted {
        /// Spheres of the settling slab.
        spheres: usize,
        /// Settling time reached, in its units √(2R/g).
        time: f64,
        /// Longest settling time.
        limit: f64,
    },
}

/// The rough base the scene asks for: from the cache when there, else made and cached.
/// `cache_dir` `None` disables the cache.
pub fn base_spheres(
    cfg: &RunConfig,
    cache_dir: Option<&Path>,
) -> Result<Vec<BaseSphere>, SetupError> {
    let spec = &cfg.base;
    if spec.kind == BaseKind::None {
        return Ok(Vec::new());
    }
    let path = cached_base_path(cfg, cache_dir);
    if let Some(p) = &path {
        // A slab cut at a height has the count it settles to.
        let expected = (spec.cut_height.is_none()).then_some(spec.count);
        if let Some(base) = read_base(p, expected) {
            return Ok(base);
        }
    }
    let base = make_base(spec, &cfg.physics)?;
    if let Some(p) = &path {
        // A cache that cannot be written only costs the next run the settling again: said,
        // not fatal.
        if let Err(e) = write_base(p, &base) {
            eprintln!(
                "warning: base not cached in {} ({e}): the next run settles it again; give a writable --cache-dir or CHUTE_CACHE_DIR",
                p.parent().unwrap_or(p).display()
            );
        }
    }
    Ok(base)
}

/// Where the base of `cfg` is cached in `cache_dir` (whether or not it is there yet).
pub fn cached_base_path(cfg: &RunConfig, cache_dir: Option<&Path>) -> Option<PathBuf> {
    let key = base_cache_key(&cfg.base, cfg.physics.box_size);
    cache_dir.map(|d| d.join(format!("base-{key}.bin")))
}

/// The default cache folder: `$CHUTE_CACHE_DIR`, else `$XDG_CACHE_HOME/chute`, else
/// `~/.cache/chute`; the last two only under a home (or cache home) folder that exists,
/// so that a `HOME` pointing nowhere is not created.
pub fn default_cache_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("CHUTE_CACHE_DIR") {
        return Some(PathBuf::from(d));
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        let d = PathBuf::from(d);
        return d.is_dir().then(|| d.join("chute"));
    }
    let home = PathBuf::from(std::env::var_os("HOME")?);
    home.is_dir().then(|| home.join(".cache").join("chute"))
}

/// Hex digest naming a base: every input of [`make_base`] and the algorithm version (v2:
/// the settled slab; its settling constants are fixed in this version).
pub fn base_cache_key(spec: &BaseSpec, box_size: DVec3) -> String {
    let text = format!(
        "chute-base v2 {:?} R={:e} coverage={:e} count={} cut={:?} Lx={:e} Lz={:e} seed={}",
        spec.kind,
        spec.radius,
        spec.coverage,
        spec.count,
        spec.cut_height,
        box_size.x,
        box_size.z,
        spec.seed
    );
    let digest = Sha256::digest(text.as_bytes());
    digest[..8].iter().map(|b| format!("{b:02x}")).collect()
}

const BASE_MAGIC: &[u8; 8] = b"CHBASE01";

fn read_base(path: &Path, count: Option<usize>) -> Option<Vec<BaseSphere>> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .ok()?
        .read_to_end(&mut bytes)
        .ok()?;
    if bytes.len() < 16 || &bytes[..8] != BASE_MAGIC {
        return None;
    }
    let n = u64::from_le_bytes(bytes[8..16].try_into().ok()?) as usize;
    if count.is_some_and(|c| c != n) || bytes.len() != 16 + n * 32 {
        return None;
    }
    let f = |k: usize| f64::from_le_bytes(bytes[16 + 8 * k..24 + 8 * k].try_into().unwrap());
    Some(
        (0..n)
            .map(|i| BaseSphere {
                centre: DVec3::new(f(4 * i), f(4 * i + 1), f(4 * i + 2)),
                radius: f(4 * i + 3),
            })
            .collect(),
    )
}

fn write_base(path: &Path, base: &[BaseSphere]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut bytes = Vec::with_capacity(16 + 32 * base.len());
    bytes.extend_from_slice(BASE_MAGIC);
    bytes.extend_from_slice(&(base.len() as u64).to_le_bytes());
    for b in base {
        for v in [b.centre.x, b.centre.y, b.centre.z, b.radius] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    // Write then rename, so that concurrent runs never read a half-written base.
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::File::create(&tmp)?.write_all(&bytes)?;
    std::fs::rename(&tmp, path)
}

/// Makes the base the spec asks for in the cell of `chute` (a box at least two base
/// spheres wide, as the scene file's check ensures): a slab settled and cut
/// ([`slab_base`]), a settled monolayer or random positions on the wall
/// ([`monolayer_base`]), or none.
pub fn make_base(spec: &BaseSpec, chute: &Physics) -> Result<Vec<BaseSphere>, SetupError> {
    match spec.kind {
        BaseKind::None => Ok(Vec::new()),
        BaseKind::Slab => slab_base(spec, chute),
        _ => monolayer_base(spec, chute.box_size),
    }
}

/// Spheres of the slab that is settled to make a slab base (more than the base keeps), as a
/// real number so that a huge box is measured before anything is counted or allocated.
pub fn settling_count(spec: &BaseSpec, box_size: DVec3) -> f64 {
    let diameter = 2.0 * spec.radius;
    let area = box_size.x * box_size.z / (diameter * diameter);
    (slab_layers(spec) * SLAB_SPHERES_PER_DIAMETER_CUBED * area).ceil()
}

/// Spheres per (2R)³ in a loose random packing of frictional spheres, φ ≈ 0.6: the count
/// per layer of one diameter that the settled slab holds.
const SLAB_SPHERES_PER_DIAMETER_CUBED: f64 = 0.6 * 6.0 / std::f64::consts::PI;
/// Fewest layers (diameters) of the settled slab, so that the kept lowest ones never reach
/// its loose top.
const SLAB_MIN_LAYERS: f64 = 3.0;
/// Settling stiffness k_n = K m g / (2R): the slab's own weight (a few spheres per contact)
/// compresses the contacts by about 0.4 % of a diameter, 1 % in the strongest force chains,
/// at a time step 14 times the paper's (K = 2·10⁵), so that a 16l × 16l slab settles in
/// seconds (K = 10⁴ took 15 times longer to come to rest).
const SETTLE_STIFFNESS_FACTOR: f64 = 1e3;
/// Settling restitution: low, so that impacts die out within a few contact times.
const SETTLE_RESTITUTION: f64 = 0.3;
/// Settling friction: the paper's μ, so that the slab packs as loosely as frictional grains.
const SETTLE_FRICTION: f64 = 0.5;
/// Settling time step, as a fraction of the contact time (the paper's t_c/50).
const SETTLE_DT_OVER_TC: f64 = 0.02;
/// Landed: no sphere's translational kinetic energy exceeds this fraction of m g (2R); from
/// then on the settling quenches (sets every velocity to zero) at each check.
const LANDED_ENERGY: f64 = 1e-3;
/// At rest: within one check interval after a quench, no sphere gained more translational
/// kinetic energy than this fraction of m g (2R). Starting from rest, a sphere under a net
/// force f gains (f t)²/(2m) in a time t, so over t = 0.5 √(2R/g) this bounds every net
/// force by 0.3 % of a sphere's weight: the slab is in static equilibrium. (Without the
/// quenches the last spheres to stop are rattlers rolling on the flat wall, where rolling
/// costs no energy; they held a 16l × 16l slab in motion for 200 √(2R/g).)
const AT_REST_ENERGY: f64 = 1e-6;
/// Time between the checks, in units of √(2R/g).
const SETTLE_CHECK_INTERVAL: f64 = 0.5;
/// Settling time after which the slab counts as failed, in units of √(2R/g); a slab of a
/// few layers lands in about 15 and comes to rest within a few quenches.
const SETTLE_MAX_TIME: f64 = 200.0;
/// Wall time between two progress lines of a settling slab (a large one settles for
/// minutes, which used to pass without a word).
const SETTLE_REPORT_INTERVAL: std::time::Duration = std::time::Duration::from_secs(2);

/// Whether a settling slab reports its progress on stderr: set by `chute-sim` where it
/// announces the settling (not in quiet runs, nor in sweeps, whose points run side by side).
static SETTLING_PROGRESS: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Turns the progress lines of the settling on or off (see [`SETTLING_PROGRESS`]).
pub fn report_settling_progress(on: bool) {
    SETTLING_PROGRESS.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// The progress lines of one settling: one every [`SETTLE_REPORT_INTERVAL`] of wall time.
struct SettlingReport {
    last: std::time::Instant,
    on: bool,
}

impl SettlingReport {
    fn new() -> SettlingReport {
        SettlingReport {
            last: std::time::Instant::now(),
            on: SETTLING_PROGRESS.load(std::sync::atomic::Ordering::Relaxed),
        }
    }

    /// Reports the settling time reached (in √(2R/g)) and the largest kinetic energy (in
    /// m g 2R) against the threshold the slab is heading for, when a line is due.
    fn tick(&mut self, time: f64, energy: f64, landed: bool) {
        if !self.on || self.last.elapsed() < SETTLE_REPORT_INTERVAL {
            return;
        }
        self.last = std::time::Instant::now();
        let phase = if landed {
            format!("landed and quenched, at rest below {AT_REST_ENERGY:e}")
        } else {
            format!("falling, landed below {LANDED_ENERGY:e}")
        };
        eprintln!(
            "settling the base: t = {time:.1} of at most {SETTLE_MAX_TIME} √(2R/g), largest kinetic energy {energy:.2e} m g 2R ({phase})"
        );
    }
}

/// The paper's rough base (model.md §2): a slab of at least three layers of spheres of radius R
/// settled under vertical gravity onto the wall (periodic in x and z), of which the lowest
/// centres are kept — the `count` lowest, or those below `cut_height`. The slab settles in
/// the cell of `chute`, on its wall.
pub fn slab_base(spec: &BaseSpec, chute: &Physics) -> Result<Vec<BaseSphere>, SetupError> {
    let centres = settled_slab(spec, chute)?;
    let kept = lowest_centres(&centres, spec)?;
    Ok(kept
        .into_iter()
        .map(|centre| BaseSphere {
            centre,
            radius: spec.radius,
        })
        .collect())
}

/// Layers (in diameters) the slab needs so that it reaches two diameters above the cut.
fn slab_layers(spec: &BaseSpec) -> f64 {
    let kept_height = match spec.cut_height {
        Some(h) => h / (2.0 * spec.radius),
        None => PAPER_BASE_PER_DIAMETER_SQUARED / SLAB_SPHERES_PER_DIAMETER_CUBED,
    };
    (kept_height + 2.0).max(SLAB_MIN_LAYERS)
}

/// Centres of the slab settled at rest on the wall y = 0, wrapped into the periodic cell.
///
/// The spheres start at rest in a dilute random layer above the wall and fall onto it in the
/// CPU engine (bit-deterministic for any thread count, so the same seed gives the same
/// slab); once landed, they are quenched at every check until they stay at rest (see
/// [`AT_REST_ENERGY`]). The settling is in units where g = 1 and ρ = 1 with k_n ∝ m g / (2R),
/// so the geometry depends on R, the box and the seed only, not on the scene's gravity or
/// density.
fn settled_slab(spec: &BaseSpec, chute: &Physics) -> Result<Vec<DVec3>, SetupError> {
    let scene = settling_scene(spec, chute)?;
    let mut engine = chute_cpu::CpuEngine::new(&scene).map_err(settle_error)?;
    let tau = (2.0 * spec.radius).sqrt();
    let steps_per_check = (SETTLE_CHECK_INTERVAL * tau / scene.physics.dt).ceil() as u64;
    let checks = (SETTLE_MAX_TIME / SETTLE_CHECK_INTERVAL).ceil() as u64;
    let sphere = scene.physics.shapes[0].clone();
    let unit = sphere.mass() * 2.0 * sphere.radius;
    let mut landed = false;
    let mut report = SettlingReport::new();
    for k in 0..checks {
        if crate::interrupt::requested() {
            return Err(SetupError::Interrupted {
                spheres: scene.len(),
                time: k as f64 * SETTLE_CHECK_INTERVAL,
                limit: SETTLE_MAX_TIME,
            });
        }
        engine.step(steps_per_check, false).map_err(settle_error)?;
        let mut state = engine.state();
        let energy = largest_kinetic_energy(&sphere, &state) / unit;
        report.tick((k + 1) as f64 * SETTLE_CHECK_INTERVAL, energy, landed);
        if landed && energy < AT_REST_ENERGY {
            return Ok(state.positions);
        }
        landed |= energy < LANDED_ENERGY;
        if landed {
            quench(&mut state);
            engine.set_state(&state);
        }
    }
    Err(SetupError::Base(format!(
        "the slab of {} spheres did not come to rest in {SETTLE_MAX_TIME} √(2R/g); check base.radius against the box",
        scene.len()
    )))
}

/// The settling scene: slab spheres in a dilute layer above the wall, vertical unit gravity,
/// in the cell of `chute` (its box, periodic axes, wall and overlap limits).
fn settling_scene(spec: &BaseSpec, chute: &Physics) -> Result<Scene, SetupError> {
    let (r, box_size) = (spec.radius, chute.box_size);
    let diameter = 2.0 * r;
    let sphere = Shape {
        radius: r,
        core_length: 0.0,
        density: 1.0,
    };
    let count = crate::config::whole(settling_count(spec, box_size), crate::config::MAX_BODIES)
        .ok_or_else(|| {
            SetupError::Base(format!(
                "a slab for a {} × {} box of spheres of radius {r} is beyond {} spheres",
                box_size.x,
                box_size.z,
                crate::config::MAX_BODIES
            ))
        })? as usize;
    // Just above the wall and as dense as insertion allows, so the fall is short; the
    // seed is the base's, set apart from the insertion of the flowing particles.
    let layer = Layer {
        box_size,
        periodic: chute.periodic,
        floor: 0.1 * r,
        solid_fraction: 0.3,
        seed: spec.seed ^ 0x51AB,
    };
    let initial = random_layer(&sphere, count, &layer);
    let m = sphere.mass();
    let contact = from_restitution(
        SETTLE_STIFFNESS_FACTOR * m / diameter,
        SETTLE_RESTITUTION,
        m / 2.0,
        2.0 / 7.0,
        SETTLE_FRICTION,
    );
    let t_c = damping::contact_time(contact.k_n, contact.e_n, m / 2.0);
    let physics = Physics {
        shapes: vec![sphere],
        contact,
        gravity: DVec3::new(0.0, -1.0, 0.0),
        dt: SETTLE_DT_OVER_TC * t_c,
        skin: 0.1 * diameter,
        ..chute.clone()
    };
    Ok(Scene {
        physics,
        particle_shape: vec![0; count],
        base: Vec::new(),
        initial,
    }
    .validate()?)
}

/// Sets every velocity to zero, keeping positions, orientations and tangential springs, so
/// that only spheres out of equilibrium move again.
fn quench(state: &mut State) {
    state.velocities.fill(DVec3::ZERO);
    state.angular_velocities.fill(DVec3::ZERO);
}

fn settle_error(e: EngineError) -> SetupError {
    SetupError::Base(format!("settling the slab: {e}"))
}

/// The largest translational kinetic energy of one sphere. Spin is left out: it does not
/// move a centre, and a rattler spinning in its cage without contact keeps its spin for
/// ever (the contact law has no rolling resistance).
fn largest_kinetic_energy(sphere: &Shape, state: &State) -> f64 {
    let m = sphere.mass();
    state
        .velocities
        .iter()
        .map(|v| 0.5 * m * v.length_squared())
        .fold(0.0, f64::max)
}

/// The kept centres: the `count` lowest (ties by index, so the choice is deterministic) or
/// those below `cut_height`. Fails when they reach within two diameters of the slab's top,
/// where the packing is loose.
fn lowest_centres(centres: &[DVec3], spec: &BaseSpec) -> Result<Vec<DVec3>, SetupError> {
    let mut sorted = centres.to_vec();
    // A stable sort: equal heights keep the scene order.
    sorted.sort_by(|a, b| a.y.total_cmp(&b.y));
    let kept = match spec.cut_height {
        Some(h) => sorted.iter().take_while(|c| c.y < h).count(),
        None => spec.count,
    };
    let top = sorted.last().map_or(0.0, |c| c.y);
    let highest_kept = sorted[..kept.min(sorted.len())].last().map_or(0.0, |c| c.y);
    if kept > sorted.len() || highest_kept > top - 4.0 * spec.radius {
        return Err(SetupError::Base(format!(
            "the settled slab ({} spheres, top centre at {top}) is too thin for {kept} kept spheres",
            sorted.len()
        )));
    }
    sorted.truncate(kept);
    Ok(sorted)
}

/// A settled disordered monolayer, or random positions on the wall.
///
/// Settled: N_b = coverage · L_x L_z / (π R²) spheres resting on the wall (centres at
/// y = R). Random positions are relaxed in 2D by repeatedly pushing overlapping pairs apart
/// (periodic in x and z) until no overlap exceeds 1e-6 R; below the random close packing of
/// disks (≈ 0.84) this converges to a disordered, overlap-free layer. Every centre lies at
/// one height, which model.md §2 found too smooth for a steady flow.
fn monolayer_base(spec: &BaseSpec, box_size: DVec3) -> Result<Vec<BaseSphere>, SetupError> {
    let r = spec.radius;
    let mut rng = SplitMix64::new(spec.seed ^ 0xBA5E);
    let mut pts: Vec<[f64; 2]> = (0..spec.count)
        .map(|_| [rng.range(0.0, box_size.x), rng.range(0.0, box_size.z)])
        .collect();
    if spec.kind == BaseKind::Settled {
        relax_disks(&mut pts, r, [box_size.x, box_size.z])?;
    }
    Ok(pts
        .into_iter()
        .map(|[x, z]| BaseSphere {
            centre: DVec3::new(x, r, z),
            radius: r,
        })
        .collect())
}

fn relax_disks(pts: &mut [[f64; 2]], r: f64, size: [f64; 2]) -> Result<(), SetupError> {
    let diameter = 2.0 * r;
    let cells = [
        ((size[0] / diameter).floor() as usize).max(1),
        ((size[1] / diameter).floor() as usize).max(1),
    ];
    let wrap = |d: f64, l: f64| d - l * (d / l).round();
    let max_iterations = 20_000;
    for _ in 0..max_iterations {
        let mut grid: Vec<Vec<usize>> = vec![Vec::new(); cells[0] * cells[1]];
        let cell_of = |p: [f64; 2]| {
            let cx = ((p[0] / size[0] * cells[0] as f64) as usize).min(cells[0] - 1);
            let cz = ((p[1] / size[1] * cells[1] as f64) as usize).min(cells[1] - 1);
            (cx, cz)
        };
        for (i, &p) in pts.iter().enumerate() {
            let (cx, cz) = cell_of(p);
            grid[cx * cells[1] + cz].push(i);
        }
        let mut shift = vec![[0.0f64; 2]; pts.len()];
        let mut worst: f64 = 0.0;
        for (i, &p) in pts.iter().enumerate() {
            let (cx, cz) = cell_of(p);
            // With fewer than three cells on an axis the stencil would repeat cells.
            let mut stencil: Vec<usize> = Vec::with_capacity(9);
            for dx in [cells[0] - 1, 0, 1] {
                for dz in [cells[1] - 1, 0, 1] {
                    stencil.push(((cx + dx) % cells[0]) * cells[1] + (cz + dz) % cells[1]);
                }
            }
            stencil.sort_unstable();
            stencil.dedup();
            for cell in stencil {
                for &j in &grid[cell] {
                    if j <= i {
                        continue;
                    }
                    let d = [
                        wrap(p[0] - pts[j][0], size[0]),
                        wrap(p[1] - pts[j][1], size[1]),
                    ];
                    let dist = (d[0] * d[0] + d[1] * d[1]).sqrt();
                    let overlap = diameter - dist;
                    if overlap > 0.0 {
                        worst = worst.max(overlap);
                        // Half the overlap each, a little more so the pair ends apart.
                        let push = 0.55 * overlap / dist.max(1e-12 * r);
                        shift[i][0] += push * d[0];
                        shift[i][1] += push * d[1];
                        shift[j][0] -= push * d[0];
                        shift[j][1] -= push * d[1];
                    }
                }
            }
        }
        if worst < BASE_OVERLAP_TOLERANCE * r {
            return Ok(());
        }
        for (p, s) in pts.iter_mut().zip(&shift) {
            p[0] = (p[0] + s[0]).rem_euclid(size[0]);
            p[1] = (p[1] + s[1]).rem_euclid(size[1]);
        }
    }
    Err(SetupError::Base(format!(
        "{} spheres of radius {r} did not relax to an overlap-free layer in {max_iterations} sweeps; lower base.coverage",
        pts.len()
    )))
}

/// The largest overlap `2R − |c_a − c_b|` between two spheres of `base` (all of radius
/// `radius`) in the box `physics` (minimum image): what settling a slab compresses its
/// contacts by; negative where no two touch.
pub fn largest_base_overlap(base: &[BaseSphere], radius: f64, physics: &Physics) -> f64 {
    let d = 2.0 * radius;
    let mut largest = f64::NEG_INFINITY;
    for (i, a) in base.iter().enumerate() {
        for b in &base[i + 1..] {
            let gap = minimum_image(a.centre - b.centre, physics.box_size, physics.periodic);
            largest = largest.max(d - gap.length());
        }
    }
    largest
}

/// Top of the rough base (or the wall when there is none).
pub fn base_top(base: &[BaseSphere]) -> f64 {
    base.iter()
        .map(|b| b.centre.y + b.radius)
        .fold(0.0, f64::max)
}

/// Inserts the flowing particles at random non-overlapping positions and uniformly random
/// orientations in a layer above the base, at rest or with Bagnold's velocity profile.
///
/// The layer starts `insert.gap` above the base top and is tall enough for the requested
/// solid fraction (see [`random_layer`]).
pub fn insert_particles(cfg: &RunConfig, base: &[BaseSphere]) -> State {
    let mut state = insert_at_rest(cfg, base);
    bagnold_profile(&mut state, base_top(base), cfg.insert.surface_velocity);
    state
}

/// Sets the down-slope velocity of each particle to Bagnold's profile of a dense flow on a
/// rough base, v(y) = v_s (1 − (1 − s)^{3/2}) with s = (y − y_base)/(y_top − y_base) the
/// height fraction in the layer: a flow started near the profile it will reach skips most
/// of the slow acceleration from rest (the layer compacts as it falls, but uniformly, so s
/// is kept). `surface_velocity` 0 leaves the layer at rest.
fn bagnold_profile(state: &mut State, y_base: f64, surface_velocity: f64) {
    if surface_velocity == 0.0 || state.positions.is_empty() {
        return;
    }
    let top = state
        .positions
        .iter()
        .map(|p| p.y)
        .fold(f64::NEG_INFINITY, f64::max);
    let height = (top - y_base).max(f64::MIN_POSITIVE);
    for (p, v) in state.positions.iter().zip(state.velocities.iter_mut()) {
        let s = ((p.y - y_base) / height).clamp(0.0, 1.0);
        v.x = surface_velocity * (1.0 - (1.0 - s).powf(1.5));
    }
}

/// The inserted layer at rest.
fn insert_at_rest(cfg: &RunConfig, base: &[BaseSphere]) -> State {
    let floor = base_top(base) + cfg.insert.gap;
    let layer = Layer {
        box_size: cfg.physics.box_size,
        periodic: cfg.physics.periodic,
        floor,
        solid_fraction: cfg.insert.solid_fraction,
        seed: cfg.seed ^ 0x01A5_E127,
    };
    random_layer(cfg.shape(), cfg.count, &layer)
}

/// Where [`random_layer`] puts its particles.
struct Layer {
    /// The cell, spanning the layer in x and z.
    box_size: DVec3,
    /// Periodicity of x, y, z (x and z wrap).
    periodic: [bool; 3],
    /// Lowest particle surface (for particles whose half length lies below it).
    floor: f64,
    /// Solid fraction that sets the starting height of the layer.
    solid_fraction: f64,
    /// Seed of the positions and orientations.
    seed: u64,
}

/// `n` particles of `shape` at rest, at random non-overlapping positions and uniformly
/// random orientations in a layer above `layer.floor`.
///
/// Each particle tries random placements against its neighbours in a hash grid of cells one
/// particle length wide (so only 27 cells are searched), and the layer grows by 10 %
/// whenever a particle finds no room, so insertion never fails.
fn random_layer(shape: &Shape, n: usize, layer: &Layer) -> State {
    let (r, half) = (shape.radius, shape.core_length / 2.0);
    let reach = shape.length();
    let volume = shape.mass() / shape.density;
    let size = layer.box_size;
    let (lx, lz) = (size.x, size.z);
    let y0 = layer.floor + reach / 2.0;
    let mut height = (n as f64 * volume / (lx * lz * layer.solid_fraction)).max(reach);
    let cell = reach * (1.0 + INSERT_CLEARANCE);
    let cells = [
        ((lx / cell).floor() as i64).max(1),
        ((lz / cell).floor() as i64).max(1),
    ];
    let key = |p: DVec3| {
        let cx = ((p.x / lx * cells[0] as f64) as i64).min(cells[0] - 1);
        let cz = ((p.z / lz * cells[1] as f64) as i64).min(cells[1] - 1);
        (cx, ((p.y - y0) / cell).floor() as i64, cz)
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
    let mut rng = SplitMix64::new(layer.seed);
    let mut state = State::at_rest(0);
    let min_gap = 2.0 * r * (1.0 + INSERT_CLEARANCE);
    for _ in 0..n {
        let (pos, q) = loop {
            let found = (0..INSERT_TRIES).find_map(|_| {
                let p = DVec3::new(
                    rng.range(0.0, lx),
                    rng.range(y0, y0 + height),
                    rng.range(0.0, lz),
                );
                let q: DQuat = rng.orientation();
                let u = q * DVec3::X;
                let (cx, cy, cz) = key(p);
                for dx in -1..=1 {
                    for dy in -1..=1 {
                        for dz in -1..=1 {
                            let k = (
                                (cx + dx).rem_euclid(cells[0]),
                                cy + dy,
                                (cz + dz).rem_euclid(cells[1]),
                            );
                            for &j in grid.get(&k).map(|v| v.as_slice()).unwrap_or(&[]) {
                                let j = j as usize;
                                let d = minimum_image(p - state.positions[j], size, layer.periodic);
                                if d.length() >= reach + min_gap - 2.0 * r {
                                    continue;
                                }
                                let uj = state.orientations[j] * DVec3::X;
                                if segment_distance(d, u, half, uj, half) < min_gap {
                                    return None;
                                }
                            }
                        }
                    }
                }
                Some((p, q))
            });
            match found {
                Some(f) => break f,
                None => height *= 1.1,
            }
        };
        grid.entry(key(pos))
            .or_default()
            .push(state.positions.len() as u32);
        state.positions.push(pos);
        state.orientations.push(q);
        state.velocities.push(DVec3::ZERO);
        state.angular_velocities.push(DVec3::ZERO);
    }
    state
}

/// The scene engines run: the configuration's physics, its base and `initial`, the state
/// of its `cfg.count` flowing particles (inserted, or from a checkpoint).
pub fn scene_from(
    cfg: &RunConfig,
    base: Vec<BaseSphere>,
    initial: State,
) -> Result<Scene, SetupError> {
    Ok(Scene {
        physics: cfg.physics.clone(),
        particle_shape: vec![0; initial.positions.len()],
        base,
        initial,
    }
    .validate()?)
}

/// The scene of `cfg` with its base (from the cache in `cache_dir` when there, see
/// [`base_spheres`]) and its particles inserted above it.
pub fn build_scene(cfg: &RunConfig, cache_dir: Option<&Path>) -> Result<Scene, SetupError> {
    let base = base_spheres(cfg, cache_dir)?;
    check_room(cfg, &base)?;
    let initial = insert_particles(cfg, &base);
    scene_from(cfg, base, initial)
}

/// Refuses to insert the particles when, above the base as made, their settled layer needs
/// more height than the box has (the scene parser checked the same against a lower bound
/// of the base).
pub fn check_room(cfg: &RunConfig, base: &[BaseSphere]) -> Result<(), SetupError> {
    let shape = cfg.shape();
    let room = crate::config::Room {
        count: cfg.count,
        volume: shape.mass() / shape.density,
        reach: shape.length(),
        base: base_top(base),
    };
    let size = cfg.physics.box_size;
    let needed = room.needed(size.x, size.z);
    match room.shortfall(needed, size.y) {
        Some(message) => Err(SetupError::Room(message)),
        None => Ok(()),
    }
}
