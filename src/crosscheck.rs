//! The Mitsuba cross-check's comparison (issue #4): an illum render against a
//! Mitsuba render of the same exported scene, both Monte Carlo estimates with
//! per-pixel variances, by the noise-aware test of `stats.rs`:
//!
//! - 8×8-pixel block means, their standard errors from both sides' per-pixel
//!   sample variances (`stats::block_z_test`), one z-score per block and channel;
//! - three whole-image z-scores (one per channel) of the image mean, which see
//!   a small bias spread over the whole image (a light 2 % too bright) that no
//!   single block resolves;
//! - a pixel whose samples were all equal on one side (sample variance 0)
//!   while the other side's were not takes the other side's per-sample
//!   variance: a zero sample variance is no estimate. This is the rare-event
//!   case, a sliver of geometry covering 0.4 % of a pixel that 256 samples
//!   miss (cornell at max_depth 2, the floor's front edge), which otherwise
//!   gives |z| ≈ 4 against a reference that saw it; a pixel that is exactly
//!   deterministic on both sides (an emitter seen directly) keeps 0;
//! - the case passes when every |z| is within the two-sided Šidák-corrected
//!   threshold for all these tests together at family-wise level [`ALPHA`]: a
//!   correct renderer fails a case with probability [`ALPHA`].
//!
//! Also reported: relMSE (`compare::error_figures`), the fraction of
//! block-channels beyond 4σ and the mean signed relative bias.
//!
//! Used by `tests/mitsuba_references.rs` (stored references) and by
//! `examples/mitsuba_compare.rs`, which `tests/mitsuba/crosscheck.py` runs for
//! the live cross-check: one implementation of the test for both.

use crate::compare::error_figures;
use crate::image::{Image, ImageError, read_exr};
use crate::render::{Mode, Rendered, render};
use crate::scene::Scene;
use crate::stats::{block_z_test, sidak_threshold, z_score};
use crate::world::{BuildError, World};
use std::path::{Path, PathBuf};

/// Block size in pixels.
pub const BLOCK: u32 = 8;
/// Family-wise level of one case: a correct renderer fails it with this probability.
pub const ALPHA: f64 = 1e-3;

/// A Monte Carlo image with its per-pixel sample variance: the pixel mean's
/// variance is `variance / spp`.
#[derive(Clone, Debug)]
pub struct Estimate {
    pub image: Image,
    pub variance: Image,
    pub spp: u32,
}

impl Estimate {
    pub fn from_rendered(r: &Rendered, spp: u32) -> Estimate {
        Estimate {
            image: r.image.clone(),
            variance: r.variance.clone(),
            spp,
        }
    }

    /// `NAME.exr` (mean) and `NAME.var.exr` (per-pixel sample variance) as
    /// written by `tests/mitsuba/regenerate_references.py`.
    pub fn read(mean_exr: &Path, spp: u32) -> Result<Estimate, ImageError> {
        let image = read_exr(mean_exr)?;
        let variance = read_exr(&variance_path(mean_exr))?;
        Ok(Estimate {
            image,
            variance,
            spp,
        })
    }
}

/// `NAME.exr` → `NAME.var.exr`.
pub fn variance_path(mean_exr: &Path) -> PathBuf {
    mean_exr.with_extension("var.exr")
}

/// The outcome of one comparison.
#[derive(Clone, Debug)]
pub struct Verdict {
    pub relmse: f64,
    /// Largest |z| of the blocks and of the whole-image means.
    pub max_abs_z: f64,
    /// Largest block |z| and where it is (block column, block row, channel).
    pub max_block_z: f64,
    pub worst_block: (u32, u32, usize),
    /// Whole-image mean z-score per channel.
    pub image_z: [f64; 3],
    pub fraction_beyond_4_sigma: f64,
    /// Σ(a − b) / Σ b over every pixel and channel.
    pub relative_bias: f64,
    /// The median over blocks of the standard error of the block's grey
    /// (R + G + B) mean relative to that mean, both sides' noise together:
    /// the test's resolution.
    pub median_block_noise: f64,
    pub threshold: f64,
    pub tests: usize,
}

impl Verdict {
    pub fn passes(&self) -> bool {
        self.max_abs_z <= self.threshold
    }

    pub fn summary(&self) -> String {
        format!(
            "relMSE {:.2e}, max|z| {:.2} (threshold {:.2}; worst block {:?} z {:.2}; image z {:.2} {:.2} {:.2}), \
             beyond 4σ {:.2} %, bias {:+.3} %, block noise {:.2} % -> {}",
            self.relmse,
            self.max_abs_z,
            self.threshold,
            self.worst_block,
            self.max_block_z,
            self.image_z[0],
            self.image_z[1],
            self.image_z[2],
            100.0 * self.fraction_beyond_4_sigma,
            100.0 * self.relative_bias,
            100.0 * self.median_block_noise,
            if self.passes() { "pass" } else { "FAIL" }
        )
    }
}

/// Compares estimate `a` (illum) with `b` (the reference).
#[allow(clippy::needless_range_loop)] // channels index several arrays at once
pub fn compare(a: &Estimate, b: &Estimate) -> Verdict {
    assert_eq!(
        (a.image.width, a.image.height),
        (b.image.width, b.image.height),
        "images of different sizes"
    );
    // A tiny variance floor: blocks that are exactly deterministic on both
    // sides (an emitter seen directly) may differ by float rounding alone.
    let mean = b.image.mean();
    let floor = (1e-6 * mean.max_element() as f64).powi(2);
    let a = &Estimate {
        variance: a.variance.zip_map(&b.variance, zero_takes_other),
        ..a.clone()
    };
    let b = &Estimate {
        variance: b.variance.zip_map(&a.variance, zero_takes_other),
        ..b.clone()
    };
    let blocks = block_z_test(
        &a.image,
        &a.variance,
        a.spp,
        &b.image,
        &b.variance,
        b.spp,
        BLOCK,
        ALPHA,
        floor,
    );

    // Whole-image means, per channel.
    let n = a.image.pixels.len() as f64;
    let mut image_z = [0.0f64; 3];
    for c in 0..3 {
        let (mut sa, mut sb, mut va, mut vb) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for i in 0..a.image.pixels.len() {
            sa += a.image.pixels[i][c] as f64;
            sb += b.image.pixels[i][c] as f64;
            va += a.variance.pixels[i][c] as f64 / a.spp as f64;
            vb += b.variance.pixels[i][c] as f64 / b.spp as f64;
        }
        let var = (va + vb) / (n * n) + floor;
        let diff = (sa - sb) / n;
        image_z[c] = z_score(diff, var);
    }

    // Median relative noise of a block mean.
    let (bw, bh) = (a.image.width / BLOCK, a.image.height / BLOCK);
    let per = (BLOCK * BLOCK) as f64;
    let mut noise = Vec::new();
    for by in 0..bh {
        for bx in 0..bw {
            let (mut m, mut v) = (0.0f64, 0.0f64);
            for y in by * BLOCK..(by + 1) * BLOCK {
                for x in bx * BLOCK..(bx + 1) * BLOCK {
                    m += b.image.get(x, y).element_sum() as f64;
                    v += (a.variance.get(x, y).element_sum() as f64) / a.spp as f64
                        + (b.variance.get(x, y).element_sum() as f64) / b.spp as f64;
                }
            }
            if m > 0.0 {
                // Σ over channels: the grey block's relative error.
                noise.push((v / (per * per)).sqrt() / (m / per));
            }
        }
    }
    noise.sort_by(|x, y| x.total_cmp(y));
    let median_block_noise = noise.get(noise.len() / 2).copied().unwrap_or(0.0);

    let tests = blocks.blocks * 3 + 3;
    let threshold = sidak_threshold(ALPHA, tests as f64);
    let max_image_z = image_z.iter().fold(0.0f64, |m, z| {
        if z.is_nan() {
            f64::INFINITY
        } else {
            m.max(z.abs())
        }
    });
    Verdict {
        relmse: error_figures(&a.image, &b.image).relmse,
        max_abs_z: blocks.max_abs_z.max(max_image_z),
        max_block_z: blocks.max_abs_z,
        worst_block: blocks.worst_block,
        image_z,
        fraction_beyond_4_sigma: blocks.fraction_beyond_4_sigma,
        relative_bias: blocks.relative_bias,
        median_block_noise,
        threshold,
        tests,
    }
}

/// Per channel: `own` where it is > 0, else `other` (see the module notes).
fn zero_takes_other(own: glam::Vec3, other: glam::Vec3) -> glam::Vec3 {
    glam::Vec3::select(own.cmpgt(glam::Vec3::ZERO), own, other)
}

/// Renders `scene` in the global mode (the one Mitsuba's `path` integrator
/// matches) at its `[render]` settings.
pub fn render_global(scene: &Scene) -> Result<Rendered, BuildError> {
    let world = World::build(scene)?;
    Ok(render(&world, Mode::Global, &|| {}))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn flat(value: f32, var: f32, spp: u32) -> Estimate {
        Estimate {
            image: Image::filled(32, 32, Vec3::splat(value)),
            variance: Image::filled(32, 32, Vec3::splat(var)),
            spp,
        }
    }

    #[test]
    fn a_uniform_bias_too_small_for_any_block_fails_on_the_image_mean() {
        // A block mean's σ is sqrt(2·64·(1/100))/64 = 1.77 % of 1, so a 3 %
        // bias is 1.7σ per block, under the threshold (≈ 4.1 for 51 tests);
        // the image mean of 16 blocks has σ = 0.44 %, so there it is 6.8σ.
        let b = flat(1.0, 1.0, 100);
        let same = compare(&flat(1.0, 1.0, 100), &b);
        assert!(same.passes(), "{}", same.summary());
        let biased = compare(&flat(1.03, 1.0, 100), &b);
        assert!(
            biased.max_block_z < biased.threshold,
            "{}",
            biased.summary()
        );
        assert!(!biased.passes(), "{}", biased.summary());
        assert!((biased.relative_bias - 0.03).abs() < 1e-6);
        // Of the grey (R + G + B) block mean: σ/(μ·√3) for three equal channels.
        assert!(
            (biased.median_block_noise - (2.0f64 / 100.0 / 64.0 / 3.0).sqrt()).abs() < 1e-6,
            "{}",
            biased.median_block_noise
        );
    }

    #[test]
    fn a_side_that_saw_no_event_borrows_the_other_sides_variance() {
        // One pixel in 64 has a rare event in the reference; illum saw none.
        let mut b = flat(0.0, 0.0, 4096);
        let a = flat(0.0, 0.0, 256);
        b.image.set(3, 3, Vec3::splat(7.6e-4));
        b.variance.set(3, 3, Vec3::splat(1.5e-4));
        let v = compare(&a, &b);
        // With illum's variance 0 this block would be at 4σ; with the
        // reference's variance at 256 spp it is 0.99σ.
        assert!(v.max_block_z < 1.0 && v.passes(), "{}", v.summary());
    }

    #[test]
    fn exactly_deterministic_blocks_tolerate_rounding_only() {
        let b = flat(18.387, 0.0, 64);
        let rounding = compare(&flat(18.387 + 2e-6, 0.0, 64), &b);
        assert!(rounding.passes(), "{}", rounding.summary());
        let off = compare(&flat(18.39, 0.0, 64), &b);
        assert!(!off.passes(), "{}", off.summary());
    }
}
