//! One pixel's sums over its samples, in fixed point: exact, so that the
//! order in which samples (or the sums of parts of a render) are added
//! changes nothing, and a render split into parts (`illum render --samples`,
//! `illum merge`) gives the one-process image bit for bit.
//!
//! # The rule
//! Each channel x of a sample (an f32) enters the sums as two integers:
//! - x in units of 2^−64, rounded toward zero: `trunc(x · 2^64)`, summed in an
//!   i128 ([`SampleSum::sum`]);
//! - x² (exact in f64: 24-bit mantissas make a 48-bit product) in units of
//!   2^−64, rounded toward zero: `trunc(x² · 2^64)`, summed in 192 bits, an
//!   unsigned low u128 and high u64 ([`SampleSum::sum_sq_low`], `sum_sq_high`).
//!
//! Integer addition is associative, so the sums are the same for any order and
//! any grouping of the samples.
//!
//! **Range**: a sample whose every channel has |x| < 2^31 (= 2147483648) is
//! summed; one with a NaN, an infinite or a larger channel is dropped (counted
//! as zero, as NaN and ∞ samples always were) and reported by the render's
//! warning. A pixel has fewer than 2^32 samples (spp is a u32), so |Σ| < 2^31 ·
//! 2^64 · 2^32 = 2^127 fits the i128, and Σx² < 2^62 · 2^64 · 2^32 = 2^158 the
//! 192 bits: no sum can overflow.
//!
//! **Resolution**: 2^−64 ≈ 5.4·10^−20 for both. A channel with |x| ≥ 2^−40 is
//! converted exactly (its f32 ulp is at least 2^−63), and so is the square of
//! one with |x| ≥ 2^−9; below that a sample loses less than 2^−64 to the
//! rounding. So for any radiance a render meets the sums are the exact sums of
//! the f32 samples, a little more accurate than the f32 running sums that
//! came before them.
//!
//! # From the sums to the pixel
//! With n the spp of the whole render (dropped samples count in n, as zeros):
//! mean = (Σ · 2^−64) / n, and the unbiased sample variance
//! (Σx² − Σ · mean) / (n − 1), clamped at 0 (0 for n = 1), both computed in f64
//! from the sums converted to f64, then rounded to f32. The sums are finite, so
//! neither is NaN or infinite.

use crate::scene::Rgb;

/// The fixed point's unit is 2^−SCALE_BITS.
pub const SCALE_BITS: u32 = 64;

/// A channel must be below this in magnitude (2^31) to be summed.
pub const CHANNEL_LIMIT: f32 = 2_147_483_648.0;

/// 2^64 as an f64.
const SCALE: f64 = 18_446_744_073_709_551_616.0;

/// The exact sums of a pixel's samples, per channel (R, G, B): see the module
/// documentation for the units.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SampleSum {
    /// Σ trunc(x · 2^64).
    pub sum: [i128; 3],
    /// The low 128 bits of Σ trunc(x² · 2^64).
    pub sum_sq_low: [u128; 3],
    /// The bits above those 128.
    pub sum_sq_high: [u64; 3],
}

/// Whether a sample is summed: every channel finite with |x| < 2^31 (NaN
/// fails the comparison).
#[inline]
pub fn in_range(l: Rgb) -> bool {
    l.abs().cmplt(Rgb::splat(CHANNEL_LIMIT)).all()
}

/// trunc(x · 2^64) for |x| < 2^31.
#[inline(always)]
fn fixed(x: f32) -> i128 {
    let m = f64::from(x.abs());
    let whole = m as i64;
    // The fraction of an f32 has at most 24 significant bits: exact in f64,
    // and so is its product with 2^64 (< 2^64).
    let fraction = ((m - whole as f64) * SCALE) as u64;
    let v = ((whole as i128) << 64) | fraction as i128;
    if x.is_sign_negative() { -v } else { v }
}

/// trunc(x² · 2^64) for |x| < 2^31, below 2^126.
#[inline(always)]
fn fixed_square(x: f32) -> u128 {
    let q = f64::from(x) * f64::from(x);
    let whole = q as u64;
    // q has at most 48 significant bits, so its fraction is exact too.
    let fraction = ((q - whole as f64) * SCALE) as u64;
    ((whole as u128) << 64) | fraction as u128
}

impl SampleSum {
    /// Adds a sample that [`in_range`] accepts.
    #[inline(always)]
    pub fn add_sample(&mut self, l: Rgb) {
        for c in 0..3 {
            self.sum[c] += fixed(l[c]);
            let (low, carry) = self.sum_sq_low[c].overflowing_add(fixed_square(l[c]));
            self.sum_sq_low[c] = low;
            self.sum_sq_high[c] += u64::from(carry);
        }
    }

    /// `self + other`, or `None` where a sum would overflow (which sums of at
    /// most 2^32 − 1 samples in range never do).
    pub fn checked_add(&self, other: &SampleSum) -> Option<SampleSum> {
        let mut out = *self;
        for c in 0..3 {
            out.sum[c] = self.sum[c].checked_add(other.sum[c])?;
            let (low, carry) = self.sum_sq_low[c].overflowing_add(other.sum_sq_low[c]);
            out.sum_sq_low[c] = low;
            out.sum_sq_high[c] = self.sum_sq_high[c]
                .checked_add(other.sum_sq_high[c])?
                .checked_add(u64::from(carry))?;
        }
        Some(out)
    }

    /// Σx per channel, in f64.
    fn sum_f64(&self, c: usize) -> f64 {
        self.sum[c] as f64 / SCALE
    }

    /// Σx² per channel, in f64.
    fn sum_sq_f64(&self, c: usize) -> f64 {
        self.sum_sq_high[c] as f64 * SCALE + self.sum_sq_low[c] as f64 / SCALE
    }

    /// The pixel's mean over `n` samples (n ≥ 1).
    pub fn mean(&self, n: u32) -> Rgb {
        let n = f64::from(n.max(1));
        Rgb::from_array(std::array::from_fn(|c| (self.sum_f64(c) / n) as f32))
    }

    /// The unbiased sample variance over `n` samples, clamped at 0; 0 for n ≤ 1.
    pub fn variance(&self, n: u32) -> Rgb {
        if n <= 1 {
            return Rgb::ZERO;
        }
        let n = f64::from(n);
        Rgb::from_array(std::array::from_fn(|c| {
            let sum = self.sum_f64(c);
            let mean = sum / n;
            ((self.sum_sq_f64(c) - sum * mean) / (n - 1.0)).max(0.0) as f32
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The conversion against the definition, in exact integer arithmetic
    /// from the f32's bits: trunc(x · 2^64) and trunc(x² · 2^64).
    fn reference(x: f32) -> (i128, u128) {
        let bits = x.abs().to_bits();
        let (exp, man) = ((bits >> 23) as i32, u128::from(bits & 0x7f_ffff));
        // |x| = m · 2^k.
        let (m, k) = if exp == 0 {
            (man, -149)
        } else {
            (man | 0x80_0000, exp - 150)
        };
        let shift = |v: u128, by: i32| if by >= 0 { v << by } else { v >> -by };
        let v = shift(m, k + 64) as i128;
        let sq = if 2 * k + 64 < -127 {
            0
        } else {
            shift(m * m, 2 * k + 64)
        };
        (if x.is_sign_negative() { -v } else { v }, sq)
    }

    #[test]
    fn fixed_point_is_the_truncated_product() {
        let mut values = vec![
            0.0f32,
            -0.0,
            1.0,
            0.5,
            0.1,
            -0.1,
            3.75,
            1e-6,
            2f32.powi(-40),
            2f32.powi(-41) * 1.5,
            1e-30,
            f32::from_bits(1),
            -f32::from_bits(1),
            2_147_483_520.0, // the largest f32 below 2^31
            -2_147_483_520.0,
            123_456.79,
        ];
        let mut state = 0x1234_5678u32;
        for _ in 0..10_000 {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            let x = f32::from_bits(state);
            if in_range(Rgb::splat(x)) {
                values.push(x);
            }
        }
        for x in values {
            let (v, sq) = reference(x);
            assert_eq!(fixed(x), v, "{x:e}");
            assert_eq!(fixed_square(x), sq, "{x:e}");
        }
    }

    #[test]
    fn only_finite_samples_below_the_limit_are_summed() {
        assert!(in_range(Rgb::new(2_147_483_520.0, -2_147_483_520.0, 0.0)));
        for bad in [
            CHANNEL_LIMIT,
            -CHANNEL_LIMIT,
            f32::NAN,
            f32::INFINITY,
            f32::MAX,
        ] {
            assert!(!in_range(Rgb::new(0.5, bad, 0.5)), "{bad}");
        }
    }

    /// Samples summed in any grouping give the same sums; the mean and
    /// variance are those of the samples (by hand: 1, 2, 4 → mean 7/3,
    /// variance ((1 + 4 + 16) − 7 · 7/3) / 2 = 7/3).
    #[test]
    fn sums_are_exact_in_any_grouping() {
        let samples = [1.0f32, 2.0, 4.0, 0.1, 1e-12, 3e8];
        let mut all = SampleSum::default();
        samples.iter().for_each(|&x| all.add_sample(Rgb::splat(x)));
        for split in 0..=samples.len() {
            let (mut a, mut b) = (SampleSum::default(), SampleSum::default());
            samples[..split]
                .iter()
                .for_each(|&x| a.add_sample(Rgb::splat(x)));
            samples[split..]
                .iter()
                .rev()
                .for_each(|&x| b.add_sample(Rgb::splat(x)));
            assert_eq!(b.checked_add(&a), Some(all), "split at {split}");
        }
        let mut three = SampleSum::default();
        [1.0f32, 2.0, 4.0]
            .iter()
            .for_each(|&x| three.add_sample(Rgb::new(x, -x, 0.0)));
        assert_eq!(three.mean(3), Rgb::new(7.0 / 3.0, -7.0 / 3.0, 0.0));
        let v = three.variance(3);
        assert_eq!(v, Rgb::new(7.0 / 3.0, 7.0 / 3.0, 0.0), "{v}");
        assert_eq!(three.variance(1), Rgb::ZERO);
    }

    /// The square sums carry into their high word, and the largest sums a
    /// render can make stay finite.
    #[test]
    fn the_square_sums_carry_and_stay_finite() {
        let big = 2_147_483_520.0f32;
        let mut s = SampleSum::default();
        for _ in 0..8 {
            s.add_sample(Rgb::splat(big));
        }
        // 8 · big² · 2^64 = big² · 2^67: above 2^128.
        let exact = (big as u128).pow(2) << 3;
        assert_eq!(s.sum_sq_high[0], (exact >> 64) as u64);
        assert_eq!(s.sum_sq_low[0], exact << 64);
        let huge = SampleSum {
            sum: [i128::MAX; 3],
            sum_sq_low: [u128::MAX; 3],
            sum_sq_high: [u64::MAX; 3],
        };
        assert!(huge.mean(1).is_finite() && huge.variance(2).is_finite());
        assert_eq!(huge.checked_add(&huge), None);
    }
}
