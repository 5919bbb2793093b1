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

/// The complementary error function, erfc(x) = 2/√π ∫ₓ^∞ e^(−t²) dt:
/// `statrs`' implementation (Boost's rational fits). In statrs 0.19.1 its
/// relative error is about 1e-10 everywhere, the far tail included (1.03e-10
/// at most on [0, 6] against mpmath; the fits' interval constants carry 10
/// digits, which statrs' pull request #412 restores after that release).
/// The thresholds do not go through it: `two_sided_z` uses statrs' erfc⁻¹,
/// accurate to 3e-16 relative on p in [1e-15, 1] (same comparison).
pub use statrs::function::erf::erfc;

/// The |z| whose two-sided standard normal tail probability P(|Z| > z) is
/// `p`: z = √2 · erfc⁻¹(p). `p` in (0, 1] gives z in [0, ∞); `p` = 0 gives
/// ∞; `p` outside [0, 1] (no probability of a two-sided tail) or NaN gives NaN.
pub fn two_sided_z(p: f64) -> f64 {
    if (0.0..=1.0).contains(&p) {
        std::f64::consts::SQRT_2 * statrs::function::erf::erfc_inv(p)
    } else {
        f64::NAN
    }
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
/// level `alpha`: Šidák's correction, each test at level `sidak_level`.
/// `alpha` outside [0, 1] gives NaN (see `two_sided_z`).
pub fn sidak_threshold(alpha: f64, tests: f64) -> f64 {
    two_sided_z(sidak_level(alpha, tests))
}

/// The per-test level of Šidák's correction for `tests` tests at
/// family-wise level `alpha`: 1 − (1 − alpha)^(1/tests), evaluated as
/// −expm1(ln(1 − alpha) / tests), which keeps its digits where
/// (1 − alpha)^(1/tests) is within 1e-7 of 1 (the plain formula's
/// subtraction loses half of them there).
pub fn sidak_level(alpha: f64, tests: f64) -> f64 {
    -((-alpha).ln_1p() / tests).exp_m1()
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

    /// |a − b| within `rel` of |b|.
    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs()
    }

    #[test]
    fn erfc_matches_its_tabulated_tail() {
        // erfc(4) and erfc(5) from mpmath 1.3 at 40 digits (erfc(4) =
        // 1.5417257900280018852e-8, erfc(5) = 1.5374597944280348502e-12);
        // the former Numerical Recipes fit (|error| < 1.2e-7) was wrong there
        // by more than the values themselves. 1e-9 relative: statrs 0.19.1's
        // erfc is good to 1e-10 (see `erfc`), 2.5e-11 at these two points.
        assert!(
            close(erfc(4.0), 1.541_725_790_028_002e-8, 1e-9),
            "{}",
            erfc(4.0)
        );
        assert!(
            close(erfc(5.0), 1.537_459_794_428_035e-12, 1e-9),
            "{}",
            erfc(5.0)
        );
        assert_eq!(erfc(0.0), 1.0);
        // erfc(−x) = 2 − erfc(x), erfc(1) = 0.15729920705028513 (mpmath).
        assert!(close(erfc(-1.0), 2.0 - 0.157_299_207_050_285_13, 1e-9));
    }

    #[test]
    fn two_sided_z_matches_published_normal_quantiles() {
        // Standard normal percentage points, as tabulated in Abramowitz &
        // Stegun, Handbook of Mathematical Functions, ch. 26 (the same digits
        // from mpmath 1.3, √2·erfinv(1 − p)): P(|Z| > z) = p for
        // z_0.975 = 1.959964, z_0.9995 = 3.290527, z_0.99995 = 3.890592,
        // z_(1 − 1e-6/2) = 4.891638.
        for (p, z) in [
            (0.05, 1.959_964),
            (1e-3, 3.290_527),
            (1e-4, 3.890_592),
            (1e-6, 4.891_638),
        ] {
            assert!(
                (two_sided_z(p) - z).abs() < 1e-6,
                "p {p}: {}",
                two_sided_z(p)
            );
        }
        assert_eq!(two_sided_z(1.0), 0.0);
        assert_eq!(two_sided_z(0.0), f64::INFINITY);
        assert!(two_sided_z(-0.1).is_nan() && two_sided_z(1.5).is_nan());
        assert!(two_sided_z(f64::NAN).is_nan());
    }

    #[test]
    fn two_sided_z_inverts_the_normal_tail() {
        // P(|Z| > z) = erfc(z/√2): the two are each other's inverse far into
        // the tail, to erfc's 1e-10 (see `erfc`).
        for p in [0.3, 1e-3, 3.25e-7, 1e-12] {
            let tail = erfc(two_sided_z(p) / std::f64::consts::SQRT_2);
            assert!(close(tail, p, 1e-9), "p {p}: {tail}");
        }
        // z for p = 1e-12 from mpmath 1.3 at 40 digits: 7.1305068481713244607.
        assert!((two_sided_z(1e-12) - 7.130_506_848_171_324).abs() < 1e-12);
    }

    #[test]
    fn sidak_thresholds_match_independent_values() {
        // One test: the plain two-sided quantile, z_0.975 = 1.959964.
        assert!((sidak_threshold(0.05, 1.0) - 1.959_964).abs() < 1e-6);
        // The family level whose per-test level is exactly 1e-6 over 1000
        // tests, α = 1 − (1 − 1e-6)^1000, gives back z_(1 − 1e-6/2) = 4.891638.
        let alpha = 1.0 - (1.0 - 1e-6f64).powi(1000);
        assert!(close(sidak_level(alpha, 1000.0), 1e-6, 1e-9));
        assert!((sidak_threshold(alpha, 1000.0) - 4.891_638).abs() < 1e-6);
        // The cross-check's case at 256×256 (1024 blocks × 3 channels + 3
        // image means) at α = 1e-3, and 768 tests at α = 0.01; per-test level
        // 1 − (1 − α)^(1/m) and z = √2·erfinv(1 − p) from mpmath 1.3 at 40
        // digits: p = 3.25365909209488e-7, z = 5.10812817999248;
        // p = 1.30862891830174e-5, z = 4.35865722461063.
        assert!(close(
            sidak_level(1e-3, 3075.0),
            3.253_659_092_094_88e-7,
            1e-12
        ));
        assert!((sidak_threshold(1e-3, 3075.0) - 5.108_128_179_992_48).abs() < 1e-12);
        assert!(close(
            sidak_level(0.01, 768.0),
            1.308_628_918_301_74e-5,
            1e-12
        ));
        assert!((sidak_threshold(0.01, 768.0) - 4.358_657_224_610_63).abs() < 1e-12);
        assert!(sidak_threshold(1.5, 10.0).is_nan());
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
