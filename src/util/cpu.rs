//! What the CPU offers beyond the baseline the crate is compiled for: the hot path's copies
//! compiled for AVX2 + FMA are chosen by this test, made once when a network or engine is built.

/// Whether this CPU has AVX2 and FMA.
pub fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
