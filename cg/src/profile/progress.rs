//! The progress bar of a profile run: frames read, over both passes.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar over `total` frames on stderr, when `show` and stderr is a terminal (a bar
/// written into a log or a pipe is noise); otherwise a hidden one.
pub(super) fn frames_bar(show: bool, total: u64) -> ProgressBar {
    if !(show && std::io::stderr().is_terminal()) {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}")
    {
        bar.set_style(style);
    }
    bar
}
