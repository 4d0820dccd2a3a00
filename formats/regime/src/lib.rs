//! The flow-regime verdict of a chute run, written once for both programs: `chute-sim`
//! judges its energy channel while it runs (and `chute-sim judge` replays it), `chute-cg`
//! judges files that have no end record and checks the windows it averages over. A file's
//! verdict is therefore the same whichever program reads it. The crate knows the trajectory
//! format's types and nothing of either program.
//!
//! - [`stats`]: correlated time series: the integrated autocorrelation time, block means
//!   and slopes with honest standard errors.
//! - [`transient`]: where the initial transient of a series ends (White's MSER, and
//!   Chodera's maximum effective sample size as a cross-check).
//! - [`drift`]: whether a window still drifts (relative drift with its error) and the
//!   exponential approach v∞ − A e^(−t/T) that it is drifting along.
//! - [`verdict`]: the regime of a window (arrested, steady, relaxing, accelerating,
//!   undetermined) and the moving-window monitor of a run.
//! - [`replicas`]: the plateau test over replicas (runs of one scene with other seeds)
//!   judged together, whose scatter counts the slow wander one run's blocks miss.
//! - [`summary`]: the summary of a file that `chute-sim info` and `chute-cg summary` print,
//!   with the verdict of a file that has no end record.

pub mod drift;
pub mod replicas;
pub mod stats;
pub mod summary;
#[doc(hidden)]
pub mod testing;
pub mod transient;
pub mod verdict;

pub use verdict::*;
