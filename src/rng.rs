//! A counter-based random number generator.
//!
//! Every random number of a render is a pure function of (seed, pixel,
//! sample, counter): a sample's generator is keyed by the first three and
//! counts up from zero. No state is shared between pixels, so the image is
//! bit-identical whatever the number of threads or the order pixels are
//! rendered in (SCENE_FORMAT.md: "the same seed gives the same image,
//! whatever the thread count").
//!
//! The mixing function is SplitMix64's finaliser (Steele, Lea and Flood 2014),
//! which passes BigCrush when fed a counter; keys are chained through it so
//! that nearby (pixel, sample) pairs give unrelated streams.

/// SplitMix64's output function: a bijective 64-bit mixer.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

const GOLDEN_GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// The key of the stream of sample `sample` of pixel `pixel` under `seed`.
fn stream_key(seed: u64, pixel: u64, sample: u64) -> u64 {
    mix64(mix64(mix64(seed ^ 0x5eed) ^ pixel) ^ sample.wrapping_mul(GOLDEN_GAMMA))
}

/// The random stream of one sample of one pixel: number k (from 1) is
/// mix64(key + k·γ), γ the golden gamma, wrapping.
#[derive(Clone, Debug)]
pub struct Rng {
    /// key + k·γ of the last number drawn (the key itself before the first):
    /// each draw adds γ, which is the product k·γ without the multiplication.
    state: u64,
}

impl Rng {
    /// The stream for sample `sample` of pixel `pixel` (row-major index) under `seed`.
    pub fn new(seed: u64, pixel: u64, sample: u64) -> Rng {
        Rng {
            state: stream_key(seed, pixel, sample),
        }
    }

    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        mix64(self.state)
    }

    /// Skips `n` numbers: the next one drawn is the one after them.
    #[inline]
    pub fn skip(&mut self, n: u64) {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA.wrapping_mul(n));
    }

    /// Uniform in [0, 1): the top 24 bits, so every value is exact in f32 and 1 is never returned.
    #[inline]
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    /// Two uniforms in [0, 1).
    #[inline]
    pub fn next_2d(&mut self) -> (f32, f32) {
        (self.next_f32(), self.next_f32())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_key_same_stream_and_different_keys_differ() {
        let a: Vec<u64> = (0..8)
            .map({
                let mut r = Rng::new(1, 2, 3);
                move |_| r.next_u64()
            })
            .collect();
        let b: Vec<u64> = (0..8)
            .map({
                let mut r = Rng::new(1, 2, 3);
                move |_| r.next_u64()
            })
            .collect();
        let c: Vec<u64> = (0..8)
            .map({
                let mut r = Rng::new(1, 2, 4);
                move |_| r.next_u64()
            })
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    /// Number k of a stream is mix64(key + k·γ), the counter-based
    /// definition, for the key that `new` derives.
    #[test]
    fn the_stream_is_the_counter_based_definition() {
        let (seed, pixel, sample) = (3u64, 77u64, 5u64);
        let key = stream_key(seed, pixel, sample);
        let mut rng = Rng::new(seed, pixel, sample);
        for k in 1..=1000u64 {
            assert_eq!(
                rng.next_u64(),
                mix64(key.wrapping_add(k.wrapping_mul(GOLDEN_GAMMA)))
            );
        }
    }

    #[test]
    fn uniform_in_unit_interval_with_the_right_mean_and_variance() {
        // 10^5 samples: the mean of U(0,1) is 1/2 with standard error sqrt(1/12/n) ≈ 9.1e-4,
        // its variance 1/12 with standard error ≈ sqrt(1/180/n) ≈ 2.4e-4; test at 5σ.
        let n = 100_000;
        let mut sum = 0.0f64;
        let mut sum2 = 0.0f64;
        for i in 0..n {
            let x = Rng::new(7, i, 0).next_f32() as f64;
            assert!((0.0..1.0).contains(&x));
            sum += x;
            sum2 += x * x;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        assert!((mean - 0.5).abs() < 5.0 * 9.1e-4, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 5.0 * 2.4e-4, "variance {var}");
    }
}
