//! The hot loops compiled twice: for the baseline x86-64 (SSE2) and for AVX2, chosen at run
//! time. The loops over a window's points and a sum's components vectorise; AVX2 doubles
//! the width of those vectors. Plain multiplies and adds in both (no fused multiply-add),
//! so that both give the same numbers.

/// Runs `f` compiled for AVX2 where the processor has it, else as built.
#[inline(always)]
pub(crate) fn dispatch<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the processor has AVX2.
        return unsafe { with_avx2(f) };
    }
    f()
}

/// `f()` with AVX2 enabled in its body and in what it inlines.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}
