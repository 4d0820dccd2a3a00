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
pub use results::{
    EarlierCommand, InputRecord, OrientationHistogram, ProfileRow, Profiles, WidthProfile,
};
pub(crate) use runs::sha256_file;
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
    second_pass: bool,
}

impl Profiler {
    /// A profiler with these parameters; a progress bar is shown on a terminal.
    pub fn new(params: Params) -> Profiler {
        Profiler {
            params,
            show_progress: true,
            second_pass: false,
        }
    }

    /// Hides the progress bar (it is also hidden when stderr is not a terminal).
    pub fn quiet(mut self, quiet: bool) -> Profiler {
        self.show_progress = !quiet;
        self
    }

    /// Sums T^k_direct in a second pass over the frames even where its sums fit the
    /// memory budget beside the first pass's (see [`crate::direct`]): the same result to
    /// rounding, for comparing the two.
    pub fn direct_in_second_pass(mut self, second_pass: bool) -> Profiler {
        self.second_pass = second_pass;
        self
    }

    /// Profiles of trajectory files: parts of one run (same `run_id`) concatenate in time,
    /// separate runs of the same scene average as an ensemble.
    pub fn run<P: AsRef<Path>>(&self, paths: &[P]) -> Result<Profiles, CgError> {
        self.run_adding(paths, Vec::new())
    }

    /// [`Profiler::run`] for a width set of which `earlier` already holds some widths'
    /// profiles (read back from a profile folder of the same files and parameters, see
    /// [`crate::incremental`]): those are taken as they are, the others computed, and the
    /// result is that of [`Profiler::run`] over every width, in the order of the
    /// parameters' widths. Everything that depends on the whole width set (the grid notes,
    /// the grid span the centres outside it are counted against, the height order the
    /// sources are summed in) is that of the whole set, so the computed widths' values are
    /// those of a run of all widths at once, bit for bit. An earlier width that the
    /// parameters do not ask for, or whose grid is not the one they give it, is refused.
    pub fn run_adding<P: AsRef<Path>>(
        &self,
        paths: &[P],
        earlier: Vec<WidthProfile>,
    ) -> Result<Profiles, CgError> {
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
            let profiles = self.process(
                (&ensemble.header, &ensemble.scene),
                &sources,
                earlier,
                &mut notes,
            );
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
        let mut profiles = self.process((header, &scene), &[&source], Vec::new(), &mut notes)?;
        profiles.runs = 1;
        Ok(profiles)
    }

    /// Both passes over the frames of all sources for the widths `earlier` does not hold,
    /// then the averaged fields of every width, once the sums are known to fit the memory
    /// budget (see [`memory`]).
    fn process(
        &self,
        (header, scene): (&RunHeader, &SceneInfo),
        sources: &[&dyn FrameSource],
        earlier: Vec<WidthProfile>,
        notes: &mut Vec<String>,
    ) -> Result<Profiles, CgError> {
        let params = &self.params;
        let grids = resolve_grids(params, scene, notes)?;
        check_earlier(params, &grids, &earlier)?;
        let per_frame = params.kinetic == KineticDefinition::PerFrame;
        // The earlier rows are held beside the new sums: the whole set's estimate bounds both.
        memory::check(&grids, per_frame)?;
        let span = passes::grid_span(grids.iter());
        let acc = accumulator(params, scene, &grids, &earlier);
        // T^k_direct's sums in the first pass where they are worth their memory, else a
        // second pass over the frames (see `crate::direct`), decided for the whole set.
        let widths = (grids.as_slice(), params.widths.as_slice());
        let reach = acc.core_reach();
        let direct_in_pass_one = params.direct_pass
            && !self.second_pass
            && memory::direct_sums_fit(widths, params.cutoff_factor, reach, per_frame);
        if params.direct_pass && !direct_in_pass_one && !self.second_pass {
            notes.push(
                "T^k_direct summed in a second pass over the frames: its first-pass sums would take more memory than both the rest of the run and 128 MB"
                    .to_string(),
            );
        }
        let flags = (per_frame, direct_in_pass_one);
        let (total, computed) = self.passes(&acc, sources, span, flags, notes)?;
        let widths = in_width_order(&params.widths, computed, earlier);
        Ok(self.profiles(header, scene, &total, widths, notes))
    }

    /// Pass one, the time averages and, unless T^k_direct is summed in pass one
    /// (`direct_in_pass_one`), pass two over the frames of all sources.
    fn passes(
        &self,
        acc: &Accumulator,
        sources: &[&dyn FrameSource],
        span: (f64, f64),
        (per_frame, direct_in_pass_one): (bool, bool),
        notes: &mut Vec<String>,
    ) -> Result<(PassOneSums, Vec<WidthProfile>), CgError> {
        let params = &self.params;
        let window = time_window(params);
        let passes = if params.direct_pass && !direct_in_pass_one {
            2
        } else {
            1
        };
        let estimate: u64 = sources
            .iter()
            .map(|s| s.estimated_frames(params.stride))
            .sum();
        let bar = progress::frames_bar(self.show_progress, estimate * passes);

        bar.set_message("pass 1");
        let flags = (per_frame, direct_in_pass_one);
        let mut total = passes::pass_one(acc, sources, window, params.stride, span, flags, &bar)?;
        if total.frames == 0 {
            return Err(passes::empty_window(sources, window));
        }
        passes::note_missing(&total, sources, span, notes);
        let flux = if direct_in_pass_one {
            passes::momentum_flux(&total)
        } else {
            Vec::new()
        };
        let mut widths = derived::time_averages(acc, &mut total, per_frame);
        if direct_in_pass_one {
            let direct = passes::direct_from_pass_one(&total.bands, &flux, &widths, total.frames);
            derived::set_direct_kinetic_stress(&mut widths, direct);
        } else if params.direct_pass {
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
            earlier_commands: Vec::new(),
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

/// The kernels and mass elements of the parameters on `scene`, for the widths (of grids
/// `grids`) that `earlier` does not hold; the sources are ordered by the first width's grid
/// and their branches called nearly level by the widest width, of all the widths.
fn accumulator(
    params: &Params,
    scene: &SceneInfo,
    grids: &[Grid],
    earlier: &[WidthProfile],
) -> Accumulator {
    Accumulator {
        scene: scene.clone(),
        kernels: params
            .widths
            .iter()
            .zip(grids)
            .filter(|(w, _)| !earlier.iter().any(|e| e.width == **w))
            .map(|(&w, &grid)| {
                GridKernel::new(Kernel::new(w, params.cutoff_factor, scene.area), grid)
            })
            .collect(),
        order_grid: grids[0],
        level_rise: params
            .widths
            .iter()
            .map(|&w| Kernel::new(w, params.cutoff_factor, scene.area).level_rise())
            .fold(0.0, f64::max),
        elements: mass_elements(params.mass_model),
        fixed: params.fixed,
        orientation_bins: params.orientation_bins,
    }
}

/// Refuses earlier profiles that are not of the parameters' width set: a width not asked
/// for, or on another grid than the parameters give it (so made with other grid options).
fn check_earlier(params: &Params, grids: &[Grid], earlier: &[WidthProfile]) -> Result<(), CgError> {
    for profile in earlier {
        let asked = params.widths.iter().position(|&w| w == profile.width);
        match asked {
            Some(k) if grids[k] == profile.grid => {}
            Some(k) => {
                return Err(CgError::parameter(
                    "w",
                    profile.width,
                    format!(
                    "its earlier profile is on the grid {:?}, but these parameters give it {:?}",
                    profile.grid, grids[k]
                ),
                ))
            }
            None => {
                return Err(CgError::parameter(
                    "w",
                    profile.width,
                    "has an earlier profile but is not among the widths asked for",
                ))
            }
        }
    }
    Ok(())
}

/// The profiles `computed` and `earlier` in the order of `widths` (which holds each once).
fn in_width_order(
    widths: &[f64],
    computed: Vec<WidthProfile>,
    earlier: Vec<WidthProfile>,
) -> Vec<WidthProfile> {
    let mut all: Vec<WidthProfile> = computed.into_iter().chain(earlier).collect();
    all.sort_by_key(|p| widths.iter().position(|&w| w == p.width));
    all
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
