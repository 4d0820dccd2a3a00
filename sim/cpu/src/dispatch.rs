//! The one dispatch of the engine's kernels: from the scene's [`Effects`] to a kernel
//! monomorphised on them (`RODS`, `FRICTION`, `ROTATION`, `DAMPING`), so that a
//! frictionless sphere scene runs a loop with no segment geometry, no springs and no
//! torques, compiled for AVX2 when the CPU has it.
//!
//! Each stage states its work on one chunk as a [`Kernel`]; [`run`] picks the
//! instantiation. AVX2 changes no result: Rust never contracts a·b + c into a fused
//! multiply-add, so every operation rounds as in the portable build.

use chute_model::plan::Effects;

/// The work of one task of a stage, generic over the effects it is compiled for.
pub trait Kernel {
    /// What the task returns (its largest overlap, tip shift, …).
    type Output;
    /// Runs the task compiled for these effects. Implementations are `#[inline(always)]`,
    /// so that the body is compiled inside the AVX2 entry of [`run`].
    fn run<const RODS: bool, const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
        self,
    ) -> Self::Output;
}

/// Runs `kernel` compiled for `effects`. Rotation is on exactly with rods or friction (as
/// `Effects::of` sets it), so three switches pick one of eight instantiations.
pub fn run<K: Kernel>(effects: &Effects, kernel: K) -> K::Output {
    debug_assert_eq!(effects.rotation, effects.rods || effects.friction);
    match (effects.rods, effects.friction, effects.damping) {
        (false, false, false) => fastest::<K, false, false, false, false>(kernel),
        (false, false, true) => fastest::<K, false, false, false, true>(kernel),
        (false, true, false) => fastest::<K, false, true, true, false>(kernel),
        (false, true, true) => fastest::<K, false, true, true, true>(kernel),
        (true, false, false) => fastest::<K, true, false, true, false>(kernel),
        (true, false, true) => fastest::<K, true, false, true, true>(kernel),
        (true, true, false) => fastest::<K, true, true, true, false>(kernel),
        (true, true, true) => fastest::<K, true, true, true, true>(kernel),
    }
}

/// `kernel` compiled for AVX2 when the CPU has it, as it is otherwise.
#[inline(always)]
fn fastest<
    K: Kernel,
    const RODS: bool,
    const FRICTION: bool,
    const ROTATION: bool,
    const DAMPING: bool,
>(
    kernel: K,
) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU supports AVX2 (checked at run time just above).
        return unsafe { with_avx2::<K, RODS, FRICTION, ROTATION, DAMPING>(kernel) };
    }
    kernel.run::<RODS, FRICTION, ROTATION, DAMPING>()
}

/// The kernel with AVX2 enabled (VEX encoding, wider registers).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn with_avx2<
    K: Kernel,
    const RODS: bool,
    const FRICTION: bool,
    const ROTATION: bool,
    const DAMPING: bool,
>(
    kernel: K,
) -> K::Output {
    kernel.run::<RODS, FRICTION, ROTATION, DAMPING>()
}

/// Whether the CPU has AVX2 (the detection result is cached by the standard library).
#[cfg(target_arch = "x86_64")]
#[inline]
fn has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}
