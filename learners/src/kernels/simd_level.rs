//! Which vector instructions aviary's own kernels use: chosen once per process at run time
//! from the CPU's features, so one binary runs the widest path the machine has (AVX-512 on
//! Xeon since Skylake-SP and EPYC since Genoa, AVX2 + FMA on older x86-64, the portable loops
//! elsewhere) and nobody has to build with `-C target-cpu`.
//!
//! `AVIARY_KERNELS=avx2` (or `portable`) caps the choice below what the CPU offers: to compare
//! the paths on one machine, or to rule one out when a result looks wrong. A value the CPU
//! cannot run, or one that names no path, leaves the detected choice and says so once.
//! The `gemm` crate's matrix products dispatch by themselves (its `x86-v4` feature).

use std::sync::OnceLock;

/// A kernel path, ordered from the narrowest to the widest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// Plain Rust lane loops, compiled for the build's baseline target.
    Portable,
    /// 8-lane `f32` vectors with fused multiply-add (x86-64 AVX2 + FMA).
    Avx2,
    /// 16-lane `f32` vectors (x86-64 AVX-512 Foundation).
    Avx512,
}

impl SimdLevel {
    /// The name `AVIARY_KERNELS` takes and benchmarks report.
    pub fn name(self) -> &'static str {
        match self {
            Self::Portable => "portable",
            Self::Avx2 => "avx2",
            Self::Avx512 => "avx512",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        [Self::Portable, Self::Avx2, Self::Avx512]
            .into_iter()
            .find(|l| l.name() == s.trim().to_ascii_lowercase())
    }
}

/// The widest path this CPU runs.
pub fn detected() -> SimdLevel {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return SimdLevel::Avx512;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return SimdLevel::Avx2;
        }
    }
    SimdLevel::Portable
}

/// The path the kernels take in this process: [`detected`], capped by `AVIARY_KERNELS`.
pub fn active() -> SimdLevel {
    static ACTIVE: OnceLock<SimdLevel> = OnceLock::new();
    *ACTIVE.get_or_init(|| {
        let best = detected();
        let Ok(wanted) = std::env::var("AVIARY_KERNELS") else {
            return best;
        };
        match SimdLevel::parse(&wanted) {
            Some(level) if level <= best => level,
            Some(level) => {
                tracing::warn!(
                    wanted = level.name(),
                    cpu = best.name(),
                    "AVIARY_KERNELS asks for a path this CPU cannot run; using the CPU's"
                );
                best
            }
            None => {
                tracing::warn!(
                    value = wanted,
                    "AVIARY_KERNELS is none of portable, avx2, avx512; ignored"
                );
                best
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_the_order_is_by_width() {
        for l in [SimdLevel::Portable, SimdLevel::Avx2, SimdLevel::Avx512] {
            assert_eq!(SimdLevel::parse(l.name()), Some(l));
        }
        assert_eq!(SimdLevel::parse(" AVX2 "), Some(SimdLevel::Avx2));
        assert_eq!(SimdLevel::parse("sse"), None);
        assert!(SimdLevel::Portable < SimdLevel::Avx2 && SimdLevel::Avx2 < SimdLevel::Avx512);
        assert!(active() <= detected());
    }
}
