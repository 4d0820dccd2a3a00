//! The profile run, in the stages MercuryCG separates: `sources` give the frames
//! (trajectory files or frames in memory, particle and contact frames paired by step),
//! `runs` sorts files into runs and hashes them, `passes` sums the field set over the
//! frames (read one pair ahead, the widths summed in parallel), `derived` turns the time
//! averages into the fields of model.md §5–6, and `progress` shows how far it got.

mod derived;
mod memory;
mod passes;
mod progress;
mod results;
mod runs;
mod sources;

use std::path::Path;

use chute_formats::{RunHeader, TimeWindow};

pub use memory::estimate as memory_estimate;
pub use results::{InputRecord, OrientationHistogram, ProfileRow, Profiles, WidthProfile};
pub use sources::FramePair;

use crate::accumulate::Accumulator;
use crate::error::CgError;
use crate::grid_kernel::GridKernel;
use crate::header::SceneInfo;
use crate::kernel::Kernel;
use crate::mass::mass_elements;
use crate::params::{Grid, KineticDefinition, Params};
use passes::PassOneSums;
use runs::Ensemble;
use sources::{FrameSource, MemorySource};

/// Fewest grid points of a profile before a warning: below this a profile is a few values.
const MIN_GRID_POINTS: usize = 5;

/// Computes coarse-grained profiles from trajectory files or frames.
#[derive(Debug, Clone)]
pub struct Profiler {
    params: Params,
    show_progress: bool,
}

impl Profiler {
    /// A profiler with these parameters; a progress bar is shown on a terminal.
    pub fn new(params: Params) -> Profiler {
        Profiler {
            params,
            show_progress: true,
        }
    }

    /// Hides the progress bar (it is also hidden when stderr is not a terminal).
    pub fn quiet(mut self, quiet: bool) -> Profiler {
        self.show_progress = !quiet;
        self
    }

    /// Profiles of trajectory files: parts of one run (same `run_id`) concatenate in time,
    /// separate runs of the same scene average as an ensemble.
    pub fn run<P: AsRef<Path>>(&self, paths: &[P]) -> Result<Profiles, CgError> {
        self.params.validate()?;
        if paths.is_empty() {
            return Err(CgError::input(
                "(no input)",
                "give at least one trajectory file",
            ));
        }
        let mut notes = Vec::new();
        let ensemble = Ensemble::open(paths, &self.params, &mut notes)?;
        // Hash the inputs on another thread while pass one reads them (the OS caches the
        // bytes for whichever comes second).
        let (hashes, profiles) = std::thread::scope(|scope| {
            let hashing = scope.spawn(|| ensemble.hash_inputs());
            let sources = ensemble.frame_sources();
            let profiles = self.process(&ensemble.header, &ensemble.scene, &sources, &mut notes);
            (hashing.join(), profiles)
        });
        let mut profiles = profiles?;
        let hashes = hashes.map_err(|_| {
            CgError::input(ensemble.first_name.clone(), "the hashing thread panicked")
        })??;
        profiles.runs = ensemble.runs;
        profiles.inputs = ensemble.input_records(hashes);
        Ok(profiles)
    }

    /// Profiles of frames held in memory, described by `header` (one run).
    pub fn run_frames(
        &self,
        header: &RunHeader,
        frames: &[FramePair],
    ) -> Result<Profiles, CgError> {
        self.params.validate()?;
        let scene = SceneInfo::from_header(header, "frames in memory")?;
        let source = MemorySource { frames };
        let mut notes = Vec::new();
        let mut profiles = self.process(header, &scene, &[&source], &mut notes)?;
        profiles.runs = 1;
        Ok(profiles)
    }

    /// Both passes over the frames of all sources, then the averaged fields, once the
    /// sums are known to fit the memory budget (see [`memory`]).
    fn process(
        &self,
        header: &RunHeader,
        scene: &SceneInfo,
        sources: &[&dyn FrameSource],
        notes: &mut Vec<String>,
    ) -> Result<Profiles, CgError> {
        let params = &self.params;
        let grids = resolve_grids(params, scene, notes)?;
        let per_frame = params.kinetic == KineticDefinition::PerFrame;
        memory::check(&grids, per_frame)?;
        let acc = accumulator(params, scene, grids);
        let (total, widths) = self.passes(&acc, sources, per_frame, notes)?;
        Ok(self.profiles(header, scene, &total, widths, notes))
    }

    /// Pass one, the time averages and pass two over the frames of all sources.
    fn passes(
        &self,
        acc: &Accumulator,
        sources: &[&dyn FrameSource],
        per_frame: bool,
        notes: &mut Vec<String>,
    ) -> Result<(PassOneSums, Vec<WidthProfile>), CgError> {
        let params = &self.params;
        let window = time_window(params);
        let passes = if params.direct_pass { 2 } else { 1 };
        let estimate: u64 = sources
            .iter()
            .map(|s| s.estimated_frames(params.stride))
            .sum();
        let bar = progress::frames_bar(self.show_progress, estimate * passes);

        bar.set_message("pass 1");
        let mut total = passes::pass_one(acc, sources, window, params.stride, per_frame, &bar)?;
        if total.frames == 0 {
            return Err(passes::empty_window(sources, window));
        }
        passes::note_missing(&total, sources, passes::grid_span(acc.grids()), notes);
        let mut widths = derived::time_averages(acc, &mut total, per_frame);
        if params.direct_pass {
            bar.set_message("pass 2");
            let direct = passes::pass_two(acc, sources, window, params.stride, &widths, &bar)?;
            derived::set_direct_kinetic_stress(&mut widths, direct);
        }
        bar.finish_and_clear();
        Ok((total, widths))
    }

    /// The run's result from its averaged `widths` and pass one's counts.
    fn profiles(
        &self,
        header: &RunHeader,
        scene: &SceneInfo,
        total: &PassOneSums,
        widths: Vec<WidthProfile>,
        notes: &[String],
    ) -> Profiles {
        Profiles {
            params: self.params.clone(),
            area: scene.area,
            inclination_deg: scene.inclination_deg,
            gravity: scene.gravity.to_array(),
            units: [
                header.units.length.clone(),
                header.units.time.clone(),
                header.units.mass.clone(),
            ],
            frames: total.frames,
            contact_frames: total.contact_frames,
            particles: scene.particle_count(),
            runs: 1,
            inputs: Vec::new(),
            widths,
            orientation: derived::orientation_histogram(
                &total.histogram,
                self.params.orientation_bins,
            ),
            notes: notes.to_vec(),
        }
    }
}

/// The time window of the parameters (all time where they give none).
fn time_window(params: &Params) -> TimeWindow {
    TimeWindow {
        t_min: params.t_min.unwrap_or(f64::NEG_INFINITY),
        t_max: params.t_max.unwrap_or(f64::INFINITY),
    }
}

/// The kernels and mass elements of the parameters on `scene`, with the widths' `grids`.
fn accumulator(params: &Params, scene: &SceneInfo, grids: Vec<Grid>) -> Accumulator {
    Accumulator {
        scene: scene.clone(),
        kernels: params
            .widths
            .iter()
            .zip(grids)
            .map(|(&w, grid)| {
                GridKernel::new(Kernel::new(w, params.cutoff_factor, scene.area), grid)
            })
            .collect(),
        elements: mass_elements(params.mass_model),
        fixed: params.fixed,
        orientation_bins: params.orientation_bins,
    }
}

/// The grid of each width, with notes on grids that cannot resolve their kernel.
fn resolve_grids(
    params: &Params,
    scene: &SceneInfo,
    notes: &mut Vec<String>,
) -> Result<Vec<Grid>, CgError> {
    let floor = scene.wall_y.unwrap_or(0.0);
    let mut grids = Vec::with_capacity(params.widths.len());
    for &w in &params.widths {
        let grid = Grid::resolve(&params.grid, floor, scene.box_size.y, w)?;
        let height = scene.box_size.y - floor;
        if w > height {
            notes.push(format!(
                "width w = {w} exceeds the box height {height}: its kernel spans the whole flow and the profile is nearly flat"
            ));
        }
        if grid.count < MIN_GRID_POINTS {
            notes.push(format!(
                "the grid of width w = {w} has {} points (fewer than {MIN_GRID_POINTS}): not a profile; give a smaller --dy or a larger --ny",
                grid.count
            ));
        }
        if grid.spacing > w {
            notes.push(format!(
                "grid spacing {} exceeds the width w = {w}: its kernel is under-resolved and its profile does not conserve mass",
                grid.spacing
            ));
        }
        grids.push(grid);
    }
    Ok(grids)
}
