//! Noise-aware comparison of two Monte Carlo images: block means, their
//! standard errors from the per-pixel sample variances, z-scores, and a
//! Šidák-corrected threshold so that a correct renderer fails a whole-image
//! test with probability `alpha` (Mitsuba 3's own render tests use the same
//! idea per pixel).
//!
//! For an image rendered at n spp with per-pixel sample variance s², the
//! pixel mean's variance is s²/n; pixels are independent (each has its own
//! random stream), so a B×B block mean has variance Σ s²/n / B⁴.

use crate::image::Image;

/// The result of `block_z_test`.
#[derive(Clone, Debug)]
pub struct BlockComparison {
    pub blocks: usize,
    /// Largest |z| over the blocks.
    pub max_abs_z: f64,
    /// Where it is (block column, block row, channel).
    pub worst_block: (u32, u32, usize),
    /// Fraction of block-channels with |z| > 4.
    pub fraction_beyond_4_sigma: f64,
    /// Σ(a − b) / Σ b over all pixels and channels: the mean signed relative bias of a against b.
    pub relative_bias: f64,
    /// |z| beyond which the test fails: the two-sided Šidák-corrected level for all block-channels.
    pub threshold: f64,
}

impl BlockComparison {
    pub fn passes(&self) -> bool {
        self.max_abs_z <= self.threshold
    }
}

/// Complementary error function, |error| < 1.2e-7 (Numerical Recipes' erfcc, Chebyshev fit).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.265_512_23
            + t * (1.000_023_68
                + t * (0.374_091_96
                    + t * (0.096_784_18
                        + t * (-0.186_288_06
                            + t * (0.278_868_07
                                + t * (-1.135_203_98
                                    + t * (1.488_515_87
                                        + t * (-0.822_152_23 + t * 0.170_872_77)))))))))
            .exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// The |z| whose two-sided normal tail probability is `p` (bisection on erfc).
pub fn two_sided_z(p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 40.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if erfc(mid / std::f64::consts::SQRT_2) > p {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

/// diff / sqrt(var): the z-score of a difference of means with variance
/// `var`; 0 for an exact match with no variance, ∞ for any other difference
/// without variance.
pub fn z_score(diff: f64, var: f64) -> f64 {
    if var > 0.0 {
        diff / var.sqrt()
    } else if diff == 0.0 {
        0.0
    } else {
        f64::INFINITY
    }
}

/// The |z| each of `tests` tests must stay under for the family to be at
/// level `alpha`: Šidák's correction, each test at 1 − (1 − alpha)^(1/tests).
pub fn sidak_threshold(alpha: f64, tests: f64) -> f64 {
    two_sided_z(1.0 - (1.0 - alpha).powf(1.0 / tests))
}

/// Compares image `a` (rendered at `spp_a`, per-pixel sample variance
/// `var_a`) with `b` likewise, over `block`×`block` pixel blocks (partial
/// blocks at the edges are dropped), at family-wise level `alpha`.
/// `floor` is added to every block's variance (use 0 for two noisy images;
/// a tiny value keeps noiseless blocks from dividing by zero).
#[allow(clippy::too_many_arguments)]
#[allow(clippy::needless_range_loop)] // channels index several arrays at once
pub fn block_z_test(
    a: &Image,
    var_a: &Image,
    spp_a: u32,
    b: &Image,
    var_b: &Image,
    spp_b: u32,
    block: u32,
    alpha: f64,
    floor: f64,
) -> BlockComparison {
    assert_eq!(
        (a.width, a.height),
        (b.width, b.height),
        "images of different sizes"
    );
    let (bw, bh) = (a.width / block, a.height / block);
    let per_block = (block * block) as f64;
    let mut max_abs_z = 0.0f64;
    let mut worst = (0, 0, 0);
    let mut beyond = 0usize;
    for by in 0..bh {
        for bx in 0..bw {
            let mut sums = [[0.0f64; 3]; 4];
            for y in by * block..(by + 1) * block {
                for x in bx * block..(bx + 1) * block {
                    for c in 0..3 {
                        sums[0][c] += a.get(x, y)[c] as f64;
                        sums[1][c] += var_a.get(x, y)[c] as f64 / spp_a as f64;
                        sums[2][c] += b.get(x, y)[c] as f64;
                        sums[3][c] += var_b.get(x, y)[c] as f64 / spp_b as f64;
                    }
                }
            }
            for c in 0..3 {
                let diff = (sums[0][c] - sums[2][c]) / per_block;
                let var = (sums[1][c] + sums[3][c]) / (per_block * per_block) + floor;
                let z = z_score(diff, var);
                if z.abs() > 4.0 {
                    beyond += 1;
                }
                if z.abs() > max_abs_z || z.is_nan() {
                    max_abs_z = if z.is_nan() { f64::INFINITY } else { z.abs() };
                    worst = (bx, by, c);
                }
            }
        }
    }
    let tests = (bw * bh * 3) as f64;
    let (sum_a, sum_b) = a
        .pixels
        .iter()
        .zip(&b.pixels)
        .fold((0.0f64, 0.0f64), |(sa, sb), (pa, pb)| {
            (sa + pa.element_sum() as f64, sb + pb.element_sum() as f64)
        });
    BlockComparison {
        blocks: (bw * bh) as usize,
        max_abs_z,
        worst_block: worst,
        fraction_beyond_4_sigma: beyond as f64 / tests,
        relative_bias: if sum_b != 0.0 {
            (sum_a - sum_b) / sum_b
        } else {
            0.0
        },
        threshold: sidak_threshold(alpha, tests),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_tail_values() {
        // Two-sided: P(|Z| > 1.959964) = 0.05, P(|Z| > 3.290527) = 0.001.
        assert!((two_sided_z(0.05) - 1.959_964).abs() < 1e-4);
        assert!((two_sided_z(0.001) - 3.290_527).abs() < 1e-4);
        assert!((erfc(0.0) - 1.0).abs() < 1e-7);
    }

    #[test]
    fn identical_images_pass_and_a_shifted_one_fails() {
        let mut a = Image::new(16, 16);
        let mut var = Image::new(16, 16);
        for p in a.pixels.iter_mut() {
            *p = glam::Vec3::splat(1.0);
        }
        for p in var.pixels.iter_mut() {
            *p = glam::Vec3::splat(0.01);
        }
        let same = block_z_test(&a, &var, 4, &a, &var, 4, 8, 0.01, 0.0);
        assert!(same.passes());
        assert_eq!(same.max_abs_z, 0.0);
        // Block mean variance: 2·64·0.01/4 / 64² = 7.8e-5, σ = 8.8e-3: a 5 % shift is 5.7σ.
        let mut b = a.clone();
        for p in b.pixels.iter_mut() {
            *p *= 1.05;
        }
        let shifted = block_z_test(&b, &var, 4, &a, &var, 4, 8, 0.01, 0.0);
        assert!(!shifted.passes(), "{shifted:?}");
        assert!((shifted.relative_bias - 0.05).abs() < 1e-6);
    }
}
