//! Limits checked from the scene alone, before anything is built: the bodies, the memory of
//! each engine and the output volume a scene implies, against `--max-memory` and
//! `--max-output`, so that a scene beyond them is refused at once with the key and the
//! figure instead of growing until the machine kills it.

use std::path::Path;

use serde::Serialize;

use crate::config::{Backend, BaseKind, ConfigError, RunConfig};
use crate::estimate::estimate_output;

/// Host bytes per body (flowing particle or base sphere) of the CPU engine and of the run
/// around it. Measured: `chute-sim run` of 500 and 8000 rods (ζ = 1.5, no base) peaked at
/// 9.3 and 18.3 MB (`/usr/bin/time -v`), 1.2 KB per particle in the dilute start; a dense
/// flow has several times the neighbours and springs, hence the margin.
pub const CPU_BYTES_PER_BODY: u64 = 3 << 10;
/// Bytes per body of the GPU engine: `chute-sim plan --backend gpu` lists 12.8 MB of
/// buffers for 8000 rods (1.6 KB each) at the initial neighbour capacity, which grows on
/// overflow, plus the host copies of the state; hence the margin.
pub const GPU_BYTES_PER_BODY: u64 = 4 << 10;
/// Default `--max-memory`: this fraction of the machine's memory.
pub const MEMORY_FRACTION: f64 = 0.5;
/// Default `--max-output`: this fraction of the free space of the output folder.
pub const OUTPUT_FRACTION: f64 = 0.9;
/// `--max-memory` where the machine's memory cannot be read (no `/proc/meminfo`).
pub const FALLBACK_MEMORY: u64 = 4_000_000_000;
/// Most particles `plan` inserts to build the engine (more are planned from the scene).
pub const PLAN_BUILD_PARTICLES: u64 = 20_000;
/// Most spheres of an uncached slab `plan` settles (the default scene's 137 settle in
/// 0.4 s; a 16l × 16l slab of about 1000 takes several seconds).
pub const PLAN_BUILD_SETTLING: f64 = 300.0;
/// Frames in flight besides the engine: the writer's queue (8) and the ones being encoded.
const FRAMES_IN_FLIGHT: u64 = 10;

/// The limits a scene is checked against, in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Limits {
    /// Peak memory of the run (set-up or engine, whichever is larger).
    pub max_memory: u64,
    /// Size of the output file (uncompressed estimate).
    pub max_output: u64,
}

impl Limits {
    /// The defaults: [`MEMORY_FRACTION`] of the machine's memory and [`OUTPUT_FRACTION`]
    /// of the free space where `output` goes, each replaced by the value given.
    pub fn for_output(output: &Path, max_memory: Option<u64>, max_output: Option<u64>) -> Limits {
        Limits {
            max_memory: max_memory.unwrap_or_else(|| {
                chute_formats::host::machine_memory()
                    .map_or(FALLBACK_MEMORY, |m| (m as f64 * MEMORY_FRACTION) as u64)
            }),
            max_output: max_output.unwrap_or_else(|| {
                free_space(output).map_or(u64::MAX, |f| (f as f64 * OUTPUT_FRACTION) as u64)
            }),
        }
    }
}

/// What a scene costs, computed from the configuration alone.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Footprint {
    /// Flowing particles.
    pub particles: u64,
    /// Base spheres (0 for a slab cut at a height, known only once settled).
    pub base: u64,
    /// Spheres of the slab settled to make a slab base (0 for other bases).
    pub settling: f64,
    /// Peak bytes of the CPU engine that settles that slab before the run (0 without one).
    pub settling_bytes: f64,
    /// Peak bytes with the CPU engine.
    pub cpu_bytes: f64,
    /// Peak bytes with the GPU engine.
    pub gpu_bytes: f64,
    /// Bytes of the output file, uncompressed.
    pub output_bytes: f64,
}

impl Footprint {
    /// The footprint of `cfg`; `record` false leaves out particle and contact frames.
    /// Reals, not integers, so that no figure overflows whatever the scene.
    pub fn of(cfg: &RunConfig, record: bool) -> Footprint {
        let mut cfg = cfg.clone();
        if !record {
            cfg.cadence.particles = 0;
            cfg.cadence.contacts = 0;
        }
        let particles = cfg.count as u64;
        let base = cfg.base.count as u64;
        let settling = match cfg.base.kind {
            BaseKind::Slab => crate::setup::settling_count(&cfg.base, cfg.physics.box_size),
            _ => 0.0,
        };
        let out = estimate_output(&cfg, particles);
        let frame = out
            .particle_frame_bytes
            .max(out.contact_frame_bytes)
            .max(out.checkpoint_bytes) as f64;
        let bodies = (particles + base) as f64;
        let in_flight = FRAMES_IN_FLIGHT as f64 * frame;
        // The slab settles on the CPU before the run: the peak is the larger of the two.
        let setup = settling * CPU_BYTES_PER_BODY as f64;
        Footprint {
            particles,
            base,
            settling,
            settling_bytes: setup,
            cpu_bytes: setup.max(bodies * CPU_BYTES_PER_BODY as f64 + in_flight),
            gpu_bytes: setup.max(bodies * GPU_BYTES_PER_BODY as f64 + in_flight),
            output_bytes: out.total_bytes as f64,
        }
    }

    /// Whether the scene is set up within about a second, so that `plan` can build it to
    /// list the engine's buffers: few enough particles to insert, and a base that is
    /// cached (`cached`) or quick to settle.
    pub fn quick_setup(&self, cached: bool) -> bool {
        self.particles <= PLAN_BUILD_PARTICLES && (cached || self.settling <= PLAN_BUILD_SETTLING)
    }

    /// Peak bytes with `backend` (`auto`: the larger of the two engines).
    pub fn memory(&self, backend: Backend) -> f64 {
        match backend {
            Backend::Cpu => self.cpu_bytes,
            Backend::Gpu => self.gpu_bytes,
            Backend::Auto => self.cpu_bytes.max(self.gpu_bytes),
        }
    }

    /// Refuses a scene beyond `limits`, naming the key that sets the excess and the figures,
    /// and then one whose particles do not fit its box ([`RunConfig::check_room`]).
    pub fn check(&self, cfg: &RunConfig, limits: &Limits) -> Result<(), ConfigError> {
        self.check_limits(cfg, limits)?;
        cfg.check_room()
    }

    /// Refuses a scene beyond `limits`, naming the key that sets the excess and the figures.
    fn check_limits(&self, cfg: &RunConfig, limits: &Limits) -> Result<(), ConfigError> {
        let memory = self.memory(cfg.backend);
        if memory > limits.max_memory as f64 {
            let o = &cfg.origins;
            let by_base = self.settling.max(self.base as f64) > self.particles as f64;
            let key = if by_base { &o.box_size } else { &o.count };
            let lower = if by_base {
                "a smaller box or a larger base.radius"
            } else {
                "fewer particles"
            };
            return Err(ConfigError::at_key(
                &cfg.source,
                key,
                format!(
                    "the run needs about {} of memory ({} particles, {} base spheres{}, {} engine), beyond --max-memory = {}: give {lower}, or raise --max-memory",
                    size(memory),
                    self.particles,
                    self.base,
                    if self.settling > 0.0 {
                        format!(", a slab of {:.4e} spheres to settle", self.settling)
                    } else {
                        String::new()
                    },
                    cfg.backend,
                    size(limits.max_memory as f64)
                ),
            ));
        }
        if self.output_bytes > limits.max_output as f64 {
            let o = &cfg.origins;
            let c = &cfg.cadence;
            // The key of the densest output: frames every few steps, or a long run.
            let key = [
                (c.particles, &o.particle_interval),
                (c.contacts, &o.contact_interval),
                (c.checkpoint, &o.checkpoint_interval),
            ]
            .into_iter()
            .filter(|(k, _)| *k > 0)
            .min_by_key(|(k, _)| *k)
            .map_or(&o.run_length, |(_, key)| key);
            return Err(ConfigError::at_key(
                &cfg.source,
                key,
                format!(
                    "the run would write about {} ({} steps, particle frames every {} steps), beyond --max-output = {}: give a longer interval or a shorter {}, or raise --max-output",
                    size(self.output_bytes),
                    cfg.steps,
                    c.particles,
                    size(limits.max_output as f64),
                    o.run_length.key
                ),
            ));
        }
        Ok(())
    }

    /// One line for `plan`.
    pub fn describe(&self, backend: Backend, limits: &Limits) -> String {
        format!(
            "limits: memory about {} (cpu {}, gpu {}) of --max-memory {}; output about {} of --max-output {}",
            size(self.memory(backend)),
            size(self.cpu_bytes),
            size(self.gpu_bytes),
            size(limits.max_memory as f64),
            size(self.output_bytes),
            size(limits.max_output as f64)
        )
    }
}

/// Bytes in words, in powers of 10 as the rest of chute-sim prints them.
pub fn size(bytes: f64) -> String {
    match bytes {
        b if b >= 1e15 => format!("{:.4e} bytes", b),
        b if b >= 1e9 => format!("{:.1} GB", b / 1e9),
        b => format!("{:.1} MB", b / 1e6),
    }
}

/// Parses a size such as `500M`, `8G`, `1.5T` or `123456` (bytes; powers of 10, an
/// optional trailing `B`).
pub fn parse_size(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let t = t.strip_suffix(['B', 'b']).unwrap_or(t);
    let (number, scale) = match t.char_indices().last() {
        Some((k, c)) if c.is_ascii_alphabetic() => {
            let scale = match c.to_ascii_uppercase() {
                'K' => 1e3,
                'M' => 1e6,
                'G' => 1e9,
                'T' => 1e12,
                _ => return Err(format!("size `{text}`: unknown unit `{c}` (K, M, G or T)")),
            };
            (&t[..k], scale)
        }
        _ => (t, 1.0),
    };
    let value: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("size `{text}`: expected a number with K, M, G or T, such as 8G"))?;
    crate::config::whole(value * scale, u64::MAX >> 11)
        .ok_or_else(|| format!("size `{text}`: must be a non-negative size"))
}

/// Free bytes (for an unprivileged user) of the file system that `output` would go to: of
/// its nearest existing folder.
fn free_space(output: &Path) -> Option<u64> {
    let absolute = std::path::absolute(output).ok()?;
    let dir = absolute.ancestors().skip(1).find(|d| d.is_dir())?;
    statvfs_free(dir)
}

#[cfg(unix)]
fn statvfs_free(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid NUL-terminated path and `s` a writable statvfs.
    if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
        return None;
    }
    (s.f_bavail as u64).checked_mul(s.f_frsize as u64)
}

#[cfg(not(unix))]
fn statvfs_free(_dir: &Path) -> Option<u64> {
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_units() {
        assert_eq!(parse_size("8G"), Ok(8_000_000_000));
        assert_eq!(parse_size("500MB"), Ok(500_000_000));
        assert_eq!(parse_size("1.5k"), Ok(1500));
        assert_eq!(parse_size("123"), Ok(123));
        assert!(parse_size("-1G").is_err());
        assert!(parse_size("8X").unwrap_err().contains("unknown unit"));
    }
}
