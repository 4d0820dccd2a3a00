//! What the machine offers a process, read the same way by both programs: the memory the
//! default limits of `chute-sim` and the width budget of `chute-cg` are fractions of.

/// Total memory of the machine (`MemTotal` of `/proc/meminfo`); `None` where it cannot be
/// read.
pub fn machine_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kb.checked_mul(1024)
}

/// The memory this process may use: the machine's, or the address-space limit (`ulimit -v`)
/// where that is lower; `None` where neither can be read.
pub fn process_memory() -> Option<u64> {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: a valid pointer to a writable rlimit.
    let capped = (unsafe { libc::getrlimit(libc::RLIMIT_AS, &mut limit) } == 0
        && limit.rlim_cur != libc::RLIM_INFINITY)
        .then_some(limit.rlim_cur);
    match (machine_memory(), capped) {
        (Some(m), Some(c)) => Some(m.min(c)),
        (m, c) => m.or(c),
    }
}
