//! Which SIMD width runs, decided in this one place, at run time, from the
//! CPU the program finds itself on (as Mitsuba 3's LLVM backend compiles its
//! kernels for the CPU it runs on): 16 lanes of AVX-512 where the CPU has
//! them, 8 of AVX2 otherwise, and the portable scalar code elsewhere.
//!
//! Code that executes AVX2 or AVX-512 instructions takes a token, [`Avx2`]
//! or [`Avx512`], that only [`Avx2::detect`] / [`Avx512::detect`] can make,
//! after `is_x86_feature_detected!` said yes: holding one is the proof that
//! the instructions exist, so a `#[target_feature]` function behind a safe
//! wrapper that asks for the token cannot be reached on a CPU without them.
//!
//! `ILLUM_SIMD=scalar|avx2|avx512` caps the width for a whole process (for
//! benchmarks that compare widths, and for tests of the narrower paths on a
//! wide CPU); it can only narrow, never claim instructions the CPU lacks.

use std::sync::OnceLock;

/// A SIMD width the renderer has kernels for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Width {
    /// One lane: portable code, any CPU.
    Scalar,
    /// 8 lanes of `f32` (AVX2 with FMA and the bit-manipulation
    /// instructions every AVX2 CPU has).
    Avx2,
    /// 16 lanes of `f32` (AVX-512 F, VL, DQ, BW, CD, on top of AVX2).
    Avx512,
}

impl Width {
    /// `f32` lanes of a vector of this width.
    pub fn lanes(self) -> usize {
        match self {
            Width::Scalar => 1,
            Width::Avx2 => 8,
            Width::Avx512 => 16,
        }
    }

    /// The name `ILLUM_SIMD` takes and reports print.
    pub fn name(self) -> &'static str {
        match self {
            Width::Scalar => "scalar",
            Width::Avx2 => "avx2",
            Width::Avx512 => "avx512",
        }
    }

    fn parse(name: &str) -> Option<Width> {
        match name.trim().to_ascii_lowercase().as_str() {
            "scalar" | "portable" | "1" => Some(Width::Scalar),
            "avx2" | "8" => Some(Width::Avx2),
            "avx512" | "avx-512" | "16" => Some(Width::Avx512),
            _ => None,
        }
    }

    /// The widest width this CPU has, whatever `ILLUM_SIMD` says.
    pub fn widest_supported() -> Width {
        if Avx512::detect().is_some() {
            Width::Avx512
        } else if Avx2::detect().is_some() {
            Width::Avx2
        } else {
            Width::Scalar
        }
    }

    /// Every width this CPU can run, narrowest first.
    pub fn supported() -> Vec<Width> {
        [Width::Scalar, Width::Avx2, Width::Avx512]
            .into_iter()
            .filter(|w| *w <= Width::widest_supported())
            .collect()
    }

    /// The width that runs: the widest the CPU has, narrowed by
    /// `ILLUM_SIMD` when it is set (an unknown value is ignored with a
    /// warning on stderr, once). Read once per process.
    pub fn chosen() -> Width {
        static CHOSEN: OnceLock<Width> = OnceLock::new();
        *CHOSEN.get_or_init(|| {
            let widest = Width::widest_supported();
            match std::env::var("ILLUM_SIMD") {
                Err(_) => widest,
                Ok(value) => match Width::parse(&value) {
                    Some(asked) => asked.min(widest),
                    None => {
                        eprintln!(
                            "warning: ILLUM_SIMD={value:?} is not one of scalar, avx2, avx512; using {}",
                            widest.name()
                        );
                        widest
                    }
                },
            }
        })
    }
}

/// Runs `$kernel::<N>(state)` at the lanes of `$width`: N = 16 in a
/// function compiled for AVX-512, 8 in one compiled for AVX2, where the CPU
/// has them ([`Avx512::detect`], [`Avx2::detect`]), else 1 in portable code.
/// `$kernel` is a function generic over the lane count that takes
/// `&mut $state`. The one place that says which `#[target_feature]`s a width
/// compiles its kernels with.
macro_rules! run_kernel_at {
    ($width:expr, $kernel:ident, $state:ty, $value:expr) => {{
        let value: &mut $state = $value;
        match $width {
            #[cfg(target_arch = "x86_64")]
            $crate::cpu::Width::Avx512 if $crate::cpu::Avx512::detect().is_some() => {
                #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx512cd,avx2,fma")]
                fn wide(s: &mut $state) {
                    $kernel::<16>(s)
                }
                // SAFETY: `Avx512::detect` found these features on this CPU.
                unsafe { wide(value) }
            }
            #[cfg(target_arch = "x86_64")]
            $crate::cpu::Width::Avx2 if $crate::cpu::Avx2::detect().is_some() => {
                #[target_feature(enable = "avx2,fma")]
                fn wide(s: &mut $state) {
                    $kernel::<8>(s)
                }
                // SAFETY: `Avx2::detect` found these features on this CPU.
                unsafe { wide(value) }
            }
            _ => $kernel::<1>(value),
        }
    }};
}
pub(crate) use run_kernel_at;

/// Proof that the CPU has AVX2, FMA, POPCNT, LZCNT, BMI1 and BMI2 (every
/// AVX2 CPU has the last four; the BVH's traversal is compiled for them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Avx2(());

impl Avx2 {
    /// The token, where the CPU has the features.
    pub fn detect() -> Option<Avx2> {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx2")
                && has!("fma")
                && has!("popcnt")
                && has!("lzcnt")
                && has!("bmi1")
                && has!("bmi2")
            {
                return Some(Avx2(()));
            }
        }
        None
    }

    /// The token where [`Width::chosen`] is at least AVX2.
    pub fn chosen() -> Option<Avx2> {
        if Width::chosen() >= Width::Avx2 {
            Avx2::detect()
        } else {
            None
        }
    }
}

/// Proof that the CPU has AVX-512 F, VL, DQ, BW and CD, and everything
/// [`Avx2`] stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Avx512(());

impl Avx512 {
    /// The token, where the CPU has the features.
    pub fn detect() -> Option<Avx512> {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if Avx2::detect().is_some()
                && has!("avx512f")
                && has!("avx512vl")
                && has!("avx512dq")
                && has!("avx512bw")
                && has!("avx512cd")
            {
                return Some(Avx512(()));
            }
        }
        None
    }

    /// The token where [`Width::chosen`] is AVX-512.
    pub fn chosen() -> Option<Avx512> {
        if Width::chosen() >= Width::Avx512 {
            Avx512::detect()
        } else {
            None
        }
    }

    /// An AVX-512 CPU has AVX2 too.
    pub fn avx2(self) -> Avx2 {
        Avx2(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_lanes_double() {
        for w in [Width::Scalar, Width::Avx2, Width::Avx512] {
            assert_eq!(Width::parse(w.name()), Some(w));
        }
        assert_eq!(Width::parse(" AVX-512 "), Some(Width::Avx512));
        assert_eq!(Width::parse("sse"), None);
        assert_eq!(
            [Width::Scalar, Width::Avx2, Width::Avx512].map(Width::lanes),
            [1, 8, 16]
        );
    }

    #[test]
    fn tokens_agree_with_the_widest_width() {
        let widest = Width::widest_supported();
        assert_eq!(Avx2::detect().is_some(), widest >= Width::Avx2);
        assert_eq!(Avx512::detect().is_some(), widest == Width::Avx512);
        assert!(Width::chosen() <= widest);
        assert_eq!(*Width::supported().last().unwrap(), widest);
        assert_eq!(Width::supported()[0], Width::Scalar);
    }
}
