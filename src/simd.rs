//! The vector instruction sets the hot loops (the rasteriser, BP's kernel sums, the pose
//! mean's sums) are
//! compiled for, and which of them this CPU has. Each loop is compiled once per set and
//! the widest supported is chosen at run time; every variant runs the same IEEE operations
//! (Rust never fuses a multiply and an add on its own), so they all give the same bits.

/// A vector instruction set a hot loop is compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Isa {
    /// What the target guarantees (SSE2 on x86-64).
    Baseline,
    /// AVX2 (x86-64-v3).
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// AVX-512 with its F, BW, DQ and VL subsets (x86-64-v4), and AVX2.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// Every set this CPU supports, widest first; the baseline is always last.
    pub(crate) fn supported() -> Vec<Self> {
        let mut all = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = std::arch::is_x86_feature_detected!("avx2");
            if avx2
                && std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx512dq")
                && std::arch::is_x86_feature_detected!("avx512vl")
            {
                all.push(Isa::Avx512);
            }
            if avx2 {
                all.push(Isa::Avx2);
            }
        }
        all.push(Isa::Baseline);
        all
    }

    /// The widest set this CPU supports (detected once per process).
    pub(crate) fn detect() -> Self {
        static WIDEST: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
        *WIDEST.get_or_init(|| Self::supported()[0])
    }

    /// Its name in reports: `baseline`, `avx2` or `avx512`.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => "avx512",
        }
    }
}
