//! chute-cg: coarse-graining of chute trajectory files (model.md §5–6), and looking at them:
//! [`export`] for OVITO and ParaView, [`snapshot`] pictures, [`history`] time series.
//!
//! x–z-averaged profiles in y of density, velocity, contact and kinetic stress, the
//! Artoni–Richard scale-free kinetic stress and the orientation order, for several kernel
//! widths in one pass over the frames:
//!
//! ```no_run
//! use chute_cg::{Params, Profiler};
//! let profiles = Profiler::new(Params::default()).run(&["run.mcap"])?;
//! chute_cg::output::write_all(&profiles, "out".as_ref())?;
//! # Ok::<(), chute_cg::CgError>(())
//! ```

#![warn(missing_docs)]

pub mod accumulate;
pub mod direct;
pub mod error;
pub mod export;
pub mod field_set;
mod file_commit;
pub mod grid_kernel;
pub mod header;
pub mod history;
pub mod incremental;
pub mod kernel;
pub mod mass;
pub mod output;
pub mod params;
pub mod plateau;
pub mod plot;
pub mod profile;
mod scratch;
pub mod snapshot;
pub mod synthetic;
pub mod tensor;

pub use error::CgError;
pub use header::SceneInfo;
pub use kernel::Kernel;
pub use params::{FixedConvention, Grid, GridSpec, KineticDefinition, MassModel, Params};
pub use profile::{FramePair, OrientationHistogram, ProfileRow, Profiler, Profiles, WidthProfile};
