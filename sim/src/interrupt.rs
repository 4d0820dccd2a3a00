//! Requests to stop: SIGINT (Ctrl-C), SIGTERM (what Slurm sends at a time limit, and
//! `kill`'s default) and SIGHUP are handled alike, in every phase. The first sets one
//! process-wide flag: a run stops at its next output step with a checkpoint and an end
//! record, a base being settled stops at its next check, and the program exits with status
//! 130; a second signal exits at once with status 130.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

/// Exit status of a program stopped by a signal, whichever signal it was.
pub const EXIT_INTERRUPTED: u8 = 130;

fn flag_cell() -> &'static Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| Arc::new(AtomicBool::new(false)))
}

/// Installs the handler of SIGINT, SIGTERM and SIGHUP (once; later calls do nothing);
/// warns when it cannot, as the signals then kill the process without a checkpoint.
pub fn install() {
    static INSTALLED: OnceLock<()> = OnceLock::new();
    INSTALLED.get_or_init(|| {
        let f = flag_cell().clone();
        let installed = ctrlc::set_handler(move || {
            // A second signal, while the run saves its checkpoint, exits at once.
            if f.swap(true, Ordering::SeqCst) {
                std::process::exit(EXIT_INTERRUPTED.into());
            }
        });
        if let Err(e) = installed {
            eprintln!(
                "warning: signal handler not installed ({e}); Ctrl-C or SIGTERM kills the run without a checkpoint"
            );
        }
    });
}

/// The process-wide stop flag (set by the handler, or by a caller that wants a run to
/// stop), for [`crate::run::RunOptions::stop`].
pub fn flag() -> Arc<AtomicBool> {
    flag_cell().clone()
}

/// Whether a stop was requested.
pub fn requested() -> bool {
    flag_cell().load(Ordering::SeqCst)
}
