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
//!   2^−46, rounded toward zero: `trunc(x² · 2^46)`, summed in 192 bits, an
//!   unsigned low u128 and high u64 ([`SampleSum::sum_sq_low`], `sum_sq_high`).
//!
//! Integer addition is associative, so the sums are the same for any order and
//! any grouping of the samples.
//!
//! **Range**: a sample whose every channel has |x| < 2^31 (= 2147483648) is
//! summed; one with a NaN, an infinite or a larger channel is dropped (counted
//! as zero, as NaN and ∞ samples always were) and reported by the render's
//! warning. A pixel has fewer than 2^32 samples (spp is a u32), so |Σ| < 2^31 ·
//! 2^64 · 2^32 = 2^127 fits the i128, and Σx² < 2^62 · 2^46 · 2^32 = 2^140 the
//! 192 bits: no sum can overflow.
//!
//! **Resolution**: 2^−64 ≈ 5.4·10^−20 for x, 2^−46 ≈ 1.4·10^−14 for x². A
//! channel with |x| ≥ 2^−40 is converted exactly (its f32 ulp is at least
//! 2^−63), and so is the square of one with |x| ≥ 1; below that a sample
//! loses less than one unit to the rounding. So the sums of the pixel values
//! are the exact sums of the f32 samples for any radiance a render meets,
//! more accurate than the f32 running sums that came before them.
//!
//! **Cost**: each conversion is two f64-to-i64 conversions (a whole part and
//! a fraction, both exact); a render adds them to i64 words of a
//! [`SampleRun`] (one instruction each), which it folds into the wide sums
//! every [`RUN_LENGTH`] samples, before any word can overflow.
//!
//! # From the sums to the pixel
//! With n the spp of the whole render (dropped samples count in n, as zeros):
//! mean = (Σ · 2^−64) / n, and the unbiased sample variance
//! (Σx² − Σ · mean) / (n − 1), clamped at 0 (0 for n = 1; and at f32::MAX,
//! which only sums no render makes reach), both computed in f64
//! from the sums converted to f64, then rounded to f32. The sums are finite, so
//! neither is NaN or infinite.

use crate::scene::Rgb;

/// The unit of [`SampleSum::sum`] is 2^−SUM_SCALE_BITS.
pub const SUM_SCALE_BITS: u32 = 64;
/// The unit of the squares' sum is 2^−SUM_SQ_SCALE_BITS.
pub const SUM_SQ_SCALE_BITS: u32 = 46;

/// A channel must be below this in magnitude (2^31) to be summed.
pub const CHANNEL_LIMIT: f32 = 2_147_483_648.0;

/// The most samples a [`SampleRun`] holds before it must be folded.
pub const RUN_LENGTH: u32 = 256;

const TWO_24: f64 = 16_777_216.0;
const TWO_40: f64 = 1_099_511_627_776.0;
const TWO_54: f64 = 18_014_398_509_481_984.0;
const TWO_MINUS_8: f64 = 1.0 / 256.0;

/// The exact sums of a pixel's samples, per channel (R, G, B): see the module
/// documentation for the units.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SampleSum {
    /// Σ trunc(x · 2^64).
    pub sum: [i128; 3],
    /// The low 128 bits of Σ trunc(x² · 2^46).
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

/// The sums of at most [`RUN_LENGTH`] samples, in i64 words per channel:
/// trunc(x · 2^64) = whole · 2^40 + fraction with whole = trunc(x · 2^24)
/// (|whole| < 2^55) and |fraction| < 2^40; trunc(x² · 2^46) =
/// whole_sq · 2^54 + fraction_sq with whole_sq = trunc(x² · 2^−8) < 2^54 and
/// fraction_sq < 2^54. 256 of each stay below 2^63.
#[derive(Clone, Copy, Debug, Default)]
pub struct SampleRun {
    whole: [i64; 3],
    fraction: [i64; 3],
    whole_sq: [i64; 3],
    fraction_sq: [i64; 3],
}

impl SampleRun {
    /// Adds the sample if [`in_range`] accepts it, and says whether it did.
    /// At most [`RUN_LENGTH`] samples between two [`SampleRun::fold_into`].
    #[inline(always)]
    pub fn add_sample(&mut self, l: Rgb) -> bool {
        if !in_range(l) {
            return false;
        }
        for c in 0..3 {
            let x = f64::from(l[c]);
            // Exact: x has at most 24 significant bits, x² at most 48, so
            // the products with powers of two and the fractions are exact.
            let y = x * TWO_24;
            let p = x * x * TWO_MINUS_8;
            // SAFETY: |x| < 2^31 (`in_range`), so |y| < 2^55, |(y − whole) ·
            // 2^40| < 2^40, 0 ≤ p < 2^54 and (p − whole_sq) · 2^54 < 2^54:
            // all finite and within i64, as `to_int_unchecked` needs.
            unsafe {
                let whole = y.to_int_unchecked::<i64>();
                let whole_sq = p.to_int_unchecked::<i64>();
                self.whole[c] += whole;
                self.fraction[c] += ((y - whole as f64) * TWO_40).to_int_unchecked::<i64>();
                self.whole_sq[c] += whole_sq;
                self.fraction_sq[c] += ((p - whole_sq as f64) * TWO_54).to_int_unchecked::<i64>();
            }
        }
        true
    }

    /// Adds the run to `sum` and empties it.
    #[inline]
    pub fn fold_into(&mut self, sum: &mut SampleSum) {
        for c in 0..3 {
            sum.sum[c] += ((self.whole[c] as i128) << 40) + self.fraction[c] as i128;
            let sq = ((self.whole_sq[c] as u128) << 54) + self.fraction_sq[c] as u128;
            let (low, carry) = sum.sum_sq_low[c].overflowing_add(sq);
            sum.sum_sq_low[c] = low;
            sum.sum_sq_high[c] += u64::from(carry);
        }
        *self = SampleRun::default();
    }
}

/// The mean that a pixel's exact sum gives after the one sample `l`
/// (`SampleSum::mean(1)` of a sum holding only `l`), without the sum: `l`
/// truncated toward zero to a multiple of 2^−SUM_SCALE_BITS, or `None` where
/// [`in_range`] refuses it (the pixel's mean is then 0 and the sample is
/// counted as dropped). For a render of one sample a pixel (the local mode's
/// default), whose exact sums would cost more than its shading.
///
/// Bit for bit the sum's: its Σ is trunc(x·2^64), which has at most 24
/// significant bits, so it and its products with powers of two are exact in
/// f64, and the result has at most 24 significant bits and is exact in f32.
#[inline]
pub fn one_sample_mean(l: Rgb) -> Option<Rgb> {
    if !in_range(l) {
        return None;
    }
    let (scale, unit) = (
        (SUM_SCALE_BITS as f64).exp2(),
        (-(SUM_SCALE_BITS as f64)).exp2(),
    );
    Some(Rgb::from_array(std::array::from_fn(|c| {
        // + 0.0: an integer sum has no −0, so −0 and the negatives that
        // truncate to 0 give +0 as it does.
        ((f64::from(l[c]) * scale).trunc() * unit + 0.0) as f32
    })))
}

impl SampleSum {
    /// Adds one sample if [`in_range`] accepts it, and says whether it did
    /// (a render adds its samples through a [`SampleRun`]).
    pub fn add_sample(&mut self, l: Rgb) -> bool {
        let mut run = SampleRun::default();
        let added = run.add_sample(l);
        run.fold_into(self);
        added
    }

    /// `self + other`, or `None` where a sum would overflow (which sums of at
    /// most 2^32 − 1 samples in range never do).
    pub fn checked_add(&self, other: &SampleSum) -> Option<SampleSum> {
        let mut out = *self;
        out.try_add(other).then_some(out)
    }

    /// Adds `other` to `self` in place, and says whether no sum overflowed;
    /// where one did, `self` holds the sums modulo their widths, of no use.
    /// Branch-free: the merge adds every pixel of every part with it.
    #[inline]
    pub fn try_add(&mut self, other: &SampleSum) -> bool {
        let mut overflow = false;
        for c in 0..3 {
            let (sum, o1) = self.sum[c].overflowing_add(other.sum[c]);
            let (low, carry) = self.sum_sq_low[c].overflowing_add(other.sum_sq_low[c]);
            let (high, o2) = self.sum_sq_high[c].overflowing_add(other.sum_sq_high[c]);
            let (high, o3) = high.overflowing_add(u64::from(carry));
            self.sum[c] = sum;
            self.sum_sq_low[c] = low;
            self.sum_sq_high[c] = high;
            overflow |= o1 | o2 | o3;
        }
        !overflow
    }

    /// Σx per channel, in f64.
    fn sum_f64(&self, c: usize) -> f64 {
        self.sum[c] as f64 * (-(SUM_SCALE_BITS as f64)).exp2()
    }

    /// Σx² per channel, in f64: (high · 2^128 + low) · 2^−46.
    fn sum_sq_f64(&self, c: usize) -> f64 {
        let unit = (-(SUM_SQ_SCALE_BITS as f64)).exp2();
        self.sum_sq_high[c] as f64 * (128.0f64.exp2() * unit) + self.sum_sq_low[c] as f64 * unit
    }

    /// The pixel's mean over `n` samples (n ≥ 1).
    pub fn mean(&self, n: u32) -> Rgb {
        let n = f64::from(n.max(1));
        Rgb::from_array(std::array::from_fn(|c| (self.sum_f64(c) / n) as f32))
    }

    /// The unbiased sample variance over `n` samples, clamped to 0..f32::MAX;
    /// 0 for n ≤ 1.
    pub fn variance(&self, n: u32) -> Rgb {
        if n <= 1 {
            return Rgb::ZERO;
        }
        let n = f64::from(n);
        Rgb::from_array(std::array::from_fn(|c| {
            let sum = self.sum_f64(c);
            let mean = sum / n;
            // The clamp above only matters for sums no render makes (a
            // part file's own), which could otherwise reach f32's ∞.
            ((self.sum_sq_f64(c) - sum * mean) / (n - 1.0)).clamp(0.0, f64::from(f32::MAX)) as f32
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The one-sample mean is the exact sum's mean of that sample, bit for
    /// bit, over every magnitude f32 has (tiny values are truncated to
    /// multiples of 2^−64 by both), both signs, and the values refused.
    #[test]
    fn one_sample_mean_is_the_sums_mean() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut values = vec![
            0.0,
            -0.0,
            1.0,
            0.5,
            1e-19,
            5.4e-20,
            2e-20,
            1e-30,
            f32::MIN_POSITIVE,
            1e-45,
            2_147_483_520.0,
            2_147_483_648.0,
            f32::MAX,
            f32::INFINITY,
            f32::NAN,
        ];
        for _ in 0..200_000 {
            state = crate::rng::mix64(state);
            // Random bits: every exponent and mantissa, NaNs included.
            values.push(f32::from_bits(state as u32));
        }
        for pair in values.chunks(3) {
            let l = Rgb::new(pair[0], pair[pair.len() / 2], -pair[pair.len() - 1]);
            let mut sum = SampleSum::default();
            let added = sum.add_sample(l);
            let fast = one_sample_mean(l);
            assert_eq!(fast.is_some(), added, "{l:?}");
            let mean = fast.unwrap_or(Rgb::ZERO);
            assert_eq!(
                mean.to_array().map(f32::to_bits),
                sum.mean(1).to_array().map(f32::to_bits),
                "{l:?}"
            );
            assert_eq!(sum.variance(1), Rgb::ZERO);
        }
    }

    /// The conversion against the definition, in exact integer arithmetic
    /// from the f32's bits: trunc(x · 2^64) and trunc(x² · 2^46).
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
        let sq = if 2 * k + 46 < -127 {
            0
        } else {
            shift(m * m, 2 * k + 46)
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
            let mut s = SampleSum::default();
            assert!(s.add_sample(Rgb::new(x, 0.0, 0.0)));
            assert_eq!(s.sum[0], v, "{x:e}");
            assert_eq!((s.sum_sq_low[0], s.sum_sq_high[0]), (sq, 0), "{x:e}");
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
        samples
            .iter()
            .for_each(|&x| assert!(all.add_sample(Rgb::splat(x))));
        for split in 0..=samples.len() {
            let (mut a, mut b) = (SampleSum::default(), SampleSum::default());
            samples[..split]
                .iter()
                .for_each(|&x| assert!(a.add_sample(Rgb::splat(x))));
            samples[split..]
                .iter()
                .rev()
                .for_each(|&x| assert!(b.add_sample(Rgb::splat(x))));
            assert_eq!(b.checked_add(&a), Some(all), "split at {split}");
        }
        let mut three = SampleSum::default();
        [1.0f32, 2.0, 4.0]
            .iter()
            .for_each(|&x| assert!(three.add_sample(Rgb::new(x, -x, 0.0))));
        assert_eq!(three.mean(3), Rgb::new(7.0 / 3.0, -7.0 / 3.0, 0.0));
        let v = three.variance(3);
        assert_eq!(v, Rgb::new(7.0 / 3.0, 7.0 / 3.0, 0.0), "{v}");
        assert_eq!(three.variance(1), Rgb::ZERO);
    }

    /// The square sums carry into their high word (2^22 samples of the
    /// largest channel: big² · 2^46 · 2^22 > 2^128), runs fold exactly, and
    /// the largest sums a render can make stay finite.
    #[test]
    fn the_square_sums_carry_and_stay_finite() {
        let big = 2_147_483_520.0f32;
        let mut s = SampleSum::default();
        let mut run = SampleRun::default();
        for k in 0..(1u32 << 22) {
            assert!(run.add_sample(Rgb::splat(big)));
            if k % RUN_LENGTH == RUN_LENGTH - 1 {
                run.fold_into(&mut s);
            }
        }
        run.fold_into(&mut s);
        // big² · 2^68 as 192 bits: big² < 2^62 shifted by 68.
        let square = (big as u128).pow(2);
        assert_eq!(s.sum_sq_high[0], (square >> 60) as u64);
        assert_eq!(s.sum_sq_low[0], square << 68);
        assert_eq!(s.sum[0], (big as i128) << 86);
        assert_eq!(s.mean(1 << 22).x, big);
        let huge = SampleSum {
            sum: [i128::MAX; 3],
            sum_sq_low: [u128::MAX; 3],
            sum_sq_high: [u64::MAX; 3],
        };
        assert!(huge.mean(1).is_finite() && huge.variance(2).is_finite());
        assert_eq!(huge.checked_add(&huge), None);
    }
}
