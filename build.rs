//! Tells the tests which SIMD instructions the build machine's CPU has, so
//! that a test needing AVX2 or AVX-512 shows as *ignored* where they are
//! missing instead of passing without testing anything:
//!
//! - `cfg(host_avx2)`: the CPU has everything `cpu::Avx2` stands for
//!   (AVX2, FMA, POPCNT, LZCNT, BMI1, BMI2);
//! - `cfg(host_avx512)`: and AVX-512 F, VL, DQ, BW and CD (`cpu::Avx512`).
//!
//! Such a test is marked `#[cfg_attr(not(host_avx2), ignore = "needs a CPU
//! with AVX2")]` and asserts the run-time token (`cpu::Avx2::detect`) at its
//! start, so a test binary carried to a CPU without the instructions fails
//! rather than passing. The cfgs are about the build machine only; the
//! library itself decides at run time (`cpu::Width::chosen`) and never reads
//! them. Nothing is set when cross-compiling (the host is not the target).

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rustc-check-cfg=cfg(host_avx2)");
    println!("cargo:rustc-check-cfg=cfg(host_avx512)");
    let (host, target) = (std::env::var("HOST"), std::env::var("TARGET"));
    if host.is_err() || host != target {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let avx2 = has!("avx2")
            && has!("fma")
            && has!("popcnt")
            && has!("lzcnt")
            && has!("bmi1")
            && has!("bmi2");
        let avx512 = avx2
            && has!("avx512f")
            && has!("avx512vl")
            && has!("avx512dq")
            && has!("avx512bw")
            && has!("avx512cd");
        if avx2 {
            println!("cargo:rustc-cfg=host_avx2");
        }
        if avx512 {
            println!("cargo:rustc-cfg=host_avx512");
        }
    }
}
