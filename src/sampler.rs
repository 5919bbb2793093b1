//! The random numbers of one sample of one pixel: Owen-scrambled Sobol (the
//! default) or independent (`--sampler independent`, Mitsuba's
//! `independent`, which the statistical tests against Mitsuba and closed
//! forms use).
//!
//! Why Sobol is the default (issue #13): the default is whichever sampler
//! reaches equal error soonest and passes the Mitsuba reference tests. On the
//! Cornell box (256², global, max_depth 8) Sobol's RMSE at equal spp is 0.58×
//! the independent sampler's at 16 spp and 0.45× at 64 (README, "Command
//! line", `--sampler`: the independent sampler needs about 3× and 5× the spp
//! for those errors), for 1.12× the instructions per render, and it passes
//! `tests/mitsuba_references.rs` (`*_with_the_sobol_sampler`).
//!
//! What the choice changes for the figures: a pixel's per-pixel sample
//! variance s² estimates the variance σ² of one sample, and s²/spp is the
//! variance of the pixel's mean only for independent samples. Sobol's
//! stratified mean varies less than σ²/spp, and E[s²] = spp/(spp−1)·(σ² −
//! Var(mean)) (a sample identity, whatever the correlation), so s²/spp is
//! then about the independent sampler's σ²/spp: an over-estimate of Sobol's
//! noise (conservative) wherever Sobol does better than independent samples.
//! The statistical tests, whose z-scores need s²/spp to be the variance of
//! the mean, run on the independent sampler.
//!
//! Both are pure functions of (seed, pixel, sample index, dimension), so the
//! image stays bit-identical for any thread count.
//!
//! **Sobol** follows Burley, "Practical hash-based Owen scrambling" (JCGT
//! 2020), padded as pbrt-v4's `PaddedSobolSampler`: every request draws a
//! fresh dimension d (1D or 2D); the sample index is shuffled by a nested
//! uniform scramble seeded by (pixel, d), which maps the indices 0..2^k to an
//! aligned block of 2^k indices, so that the spp points of a pixel are a
//! (0, k, 2)-net whenever spp = 2^k; then the point of the first two Sobol
//! dimensions (van der Corput and its companion) at that index is
//! Owen-scrambled with seeds of its own. Each point is uniform on [0,1)^2, so
//! the estimator stays unbiased; the points of one pixel are stratified in
//! every pair of dimensions that one request draws, which is where direct
//! lighting and BRDF sampling spend their two numbers. For spp that is not a
//! power of two the points are still unbiased, with less stratification.

use crate::rng::{Rng, mix64};

/// Which sequence the samples draw from.
/// The default is Sobol (see the module documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SamplerKind {
    Independent,
    #[default]
    Sobol,
}

impl SamplerKind {
    /// "independent" or "sobol", as the command line and the reports write it.
    pub fn name(self) -> &'static str {
        match self {
            SamplerKind::Independent => "independent",
            SamplerKind::Sobol => "sobol",
        }
    }

    /// The sampler of that [`name`](SamplerKind::name) (a part file's header
    /// records it so); `None` for any other.
    pub fn from_name(name: &str) -> Option<SamplerKind> {
        [SamplerKind::Independent, SamplerKind::Sobol]
            .into_iter()
            .find(|k| k.name() == name)
    }
}

/// The random numbers of one sample of one pixel.
#[derive(Clone, Debug)]
pub enum Sampler {
    /// The counter-based stream of (seed, pixel, sample).
    Independent(Rng),
    Sobol(SobolState),
}

/// Where a sample is in a pixel's padded Sobol sequence.
#[derive(Clone, Debug)]
pub struct SobolState {
    /// The pixel's key (from the seed and the pixel index).
    key: u64,
    /// The sample index, bit-reversed: what the index shuffle starts from.
    reversed_index: u32,
    /// Dimensions drawn so far (a 2D draw takes one).
    dimension: u32,
}

impl Sampler {
    /// Sample `sample` of pixel `pixel` (row-major index) under `seed`.
    pub fn new(kind: SamplerKind, seed: u64, pixel: u64, sample: u64) -> Sampler {
        match kind {
            SamplerKind::Independent => Sampler::Independent(Rng::new(seed, pixel, sample)),
            SamplerKind::Sobol => Sampler::Sobol(SobolState {
                key: mix64(mix64(seed ^ 0x0005_0b01) ^ pixel),
                reversed_index: (sample as u32).reverse_bits(),
                dimension: 0,
            }),
        }
    }

    /// One number, uniform in [0, 1).
    #[inline]
    pub fn next_1d(&mut self) -> f32 {
        match self {
            Sampler::Independent(rng) => rng.next_f32(),
            Sampler::Sobol(s) => {
                s.dimension += 1;
                sobol_1d(s.key, s.reversed_index, s.dimension)
            }
        }
    }

    /// Skips the number [`Sampler::next_1d`] would draw, without computing
    /// it: the draws after it are the ones they would have been. For a
    /// number that a vertex draws whether or not it reads it (the order of
    /// the draws must not depend on the choices before them), where it does
    /// not read it.
    #[inline]
    pub fn skip_1d(&mut self) {
        match self {
            Sampler::Independent(rng) => rng.skip(1),
            Sampler::Sobol(s) => s.dimension += 1,
        }
    }

    /// Skips the two numbers [`Sampler::next_2d`] would draw, as
    /// [`Sampler::skip_1d`] does one.
    #[inline]
    pub fn skip_2d(&mut self) {
        match self {
            Sampler::Independent(rng) => rng.skip(2),
            Sampler::Sobol(s) => s.dimension += 1,
        }
    }

    /// Two numbers, uniform in [0, 1)^2 (stratified together under Sobol).
    /// (Always inlined: LLVM kept the path tracer's BRDF-sampling call out
    /// of line, 3 M instructions on the 64² Cornell box at 16 spp.)
    #[inline(always)]
    pub fn next_2d(&mut self) -> (f32, f32) {
        match self {
            Sampler::Independent(rng) => rng.next_2d(),
            Sampler::Sobol(s) => {
                s.dimension += 1;
                sobol_2d(s.key, s.reversed_index, s.dimension)
            }
        }
    }
}

/// The seed of dimension `dimension` of the pixel of `key`.
#[inline(always)]
fn dimension_seed(key: u64, dimension: u32) -> u64 {
    mix64(key ^ u64::from(dimension).wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// The sample index shuffled for the dimension of `seed` by a nested
/// uniform scramble (the spp indices of a pixel map to an aligned block):
/// `nested_uniform_scramble(index, seed)`, its first reversal done once per
/// sample (`reversed_index`).
#[inline(always)]
fn shuffled_index(reversed_index: u32, seed: u64) -> u32 {
    // The same steps as the first dimension's, on the reversed index.
    scrambled_van_der_corput(reversed_index, seed as u32)
}

/// The 1D draw of dimension `dimension` (counted from 1) of the sample whose
/// index is `reversed_index` reversed, in the pixel of `key`: the scrambled
/// van der Corput point at the shuffled index ([`Sampler::next_1d`]).
#[inline(always)]
fn sobol_1d(key: u64, reversed_index: u32, dimension: u32) -> f32 {
    let seed = dimension_seed(key, dimension);
    let index = shuffled_index(reversed_index, seed);
    to_unit(scrambled_van_der_corput(index, (seed >> 32) as u32))
}

/// The 2D draw of dimension `dimension`, as [`sobol_1d`]: the scrambled
/// first and second Sobol dimensions at the shuffled index.
#[inline(always)]
fn sobol_2d(key: u64, reversed_index: u32, dimension: u32) -> (f32, f32) {
    let seed = dimension_seed(key, dimension);
    let index = shuffled_index(reversed_index, seed);
    let more = mix64(seed);
    // scrambled_van_der_corput and scrambled_second_dimension, their final
    // bit reversals done as one.
    let (x, y) = reverse_bits_pair(
        laine_karras_permutation(index, (seed >> 32) as u32),
        laine_karras_permutation(second_dimension_reversed(index), more as u32),
    );
    (to_unit(x), to_unit(y))
}

/// A 32-bit fixed-point fraction as an f32 in [0, 1) (its top 24 bits, exact).
#[inline(always)]
fn to_unit(v: u32) -> f32 {
    (v >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// Sobol's second dimension's direction numbers: v_0 = 2^31 and
/// v_k = v_{k−1} ⊕ (v_{k−1} >> 1) (primitive polynomial x + 1).
const SOBOL_DIRECTIONS: [u32; 32] = {
    let mut v = [0u32; 32];
    v[0] = 1 << 31;
    let mut k = 1;
    while k < 32 {
        v[k] = v[k - 1] ^ (v[k - 1] >> 1);
        k += 1;
    }
    v
};

/// The XOR of the direction numbers of every set bit of each byte value, per
/// byte of the index: four lookups instead of a loop over 32 bits.
const SOBOL_BYTE_TABLES: [[u32; 256]; 4] = {
    let mut t = [[0u32; 256]; 4];
    let mut byte = 0;
    while byte < 4 {
        let mut value = 0;
        while value < 256 {
            let mut x = 0u32;
            let mut bit = 0;
            while bit < 8 {
                if value & (1 << bit) != 0 {
                    x ^= SOBOL_DIRECTIONS[8 * byte + bit];
                }
                bit += 1;
            }
            t[byte][value] = x;
            value += 1;
        }
        byte += 1;
    }
    t
};

/// `SOBOL_BYTE_TABLES` with every entry bit-reversed.
const SOBOL_BYTE_TABLES_REVERSED: [[u32; 256]; 4] = {
    let mut t = SOBOL_BYTE_TABLES;
    let mut byte = 0;
    while byte < 4 {
        let mut value = 0;
        while value < 256 {
            t[byte][value] = t[byte][value].reverse_bits();
            value += 1;
        }
        byte += 1;
    }
    t
};

/// Sobol's first dimension (van der Corput: `index.reverse_bits()` as a
/// fraction), Owen-scrambled: `nested_uniform_scramble(index.reverse_bits(),
/// seed)`, whose first reversal undoes the radical inverse's.
#[inline(always)]
fn scrambled_van_der_corput(index: u32, seed: u32) -> u32 {
    laine_karras_permutation(index, seed).reverse_bits()
}

/// Sobol's second dimension, Owen-scrambled:
/// `nested_uniform_scramble(sobol_second_dimension(index), seed)`, its first
/// reversal taken by the reversed tables (a reversal distributes over XOR).
#[cfg(test)]
fn scrambled_second_dimension(index: u32, seed: u32) -> u32 {
    laine_karras_permutation(second_dimension_reversed(index), seed).reverse_bits()
}

/// `sobol_second_dimension(index).reverse_bits()`, from the reversed tables.
#[inline(always)]
fn second_dimension_reversed(index: u32) -> u32 {
    let [b0, b1, b2, b3] = index.to_le_bytes();
    let t = &SOBOL_BYTE_TABLES_REVERSED;
    t[0][b0 as usize] ^ t[1][b1 as usize] ^ t[2][b2 as usize] ^ t[3][b3 as usize]
}

/// `(a.reverse_bits(), b.reverse_bits())` by one 64-bit reversal (x86 has
/// no bit-reversal instruction; a reversal is a dozen shifts and masks,
/// whatever its width): reversing a·2³² + b puts a's reversal in the low
/// half and b's in the high half.
#[inline(always)]
fn reverse_bits_pair(a: u32, b: u32) -> (u32, u32) {
    let r = (u64::from(a) << 32 | u64::from(b)).reverse_bits();
    (r as u32, (r >> 32) as u32)
}

/// Sobol's second dimension at `index`, as a 32-bit fraction: the XOR of the
/// direction numbers of the index's set bits. (The definition the sampler's
/// faster forms are tested against.)
#[cfg(test)]
fn sobol_second_dimension(index: u32) -> u32 {
    let [b0, b1, b2, b3] = index.to_le_bytes();
    SOBOL_BYTE_TABLES[0][b0 as usize]
        ^ SOBOL_BYTE_TABLES[1][b1 as usize]
        ^ SOBOL_BYTE_TABLES[2][b2 as usize]
        ^ SOBOL_BYTE_TABLES[3][b3 as usize]
}

/// Burley's hash-based Laine–Karras permutation: bit j of the result depends
/// only on bits ≤ j of `x` (and the seed).
#[inline(always)]
fn laine_karras_permutation(mut x: u32, seed: u32) -> u32 {
    x = x.wrapping_add(seed);
    x ^= x.wrapping_mul(0x6c50_b47c);
    x ^= x.wrapping_mul(0xb82f_1e52);
    x ^= x.wrapping_mul(0xc7af_e638);
    x ^= x.wrapping_mul(0x8d22_f6e6);
    x
}

/// Owen scrambling of a 32-bit fraction (its top bit is 1/2): each bit is
/// flipped by a hash of the bits above it. (The definition; the sampler uses
/// it in the forms above, with their bit reversals cancelled.)
#[cfg(test)]
fn nested_uniform_scramble(x: u32, seed: u32) -> u32 {
    laine_karras_permutation(x.reverse_bits(), seed).reverse_bits()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sampler's forms, without the reversals that cancel, against the
    /// definitions: Burley's nested uniform scramble of the index, of its
    /// van der Corput point, and of its second Sobol dimension.
    #[test]
    fn the_fast_forms_are_the_nested_uniform_scrambles() {
        let mut rng = Rng::new(9, 9, 9);
        for _ in 0..100_000 {
            let x = rng.next_u64();
            let (index, seed) = (x as u32, (x >> 32) as u32);
            assert_eq!(
                shuffled_index(index.reverse_bits(), u64::from(seed)),
                nested_uniform_scramble(index, seed)
            );
            assert_eq!(
                scrambled_van_der_corput(index, seed),
                nested_uniform_scramble(index.reverse_bits(), seed)
            );
            assert_eq!(
                scrambled_second_dimension(index, seed),
                nested_uniform_scramble(sobol_second_dimension(index), seed)
            );
        }
    }

    /// A skipped draw leaves the later draws as they would have been.
    #[test]
    fn skipping_a_draw_leaves_the_next_draws_unchanged() {
        for kind in [SamplerKind::Independent, SamplerKind::Sobol] {
            for pixel in 0..20 {
                let mut drawn = Sampler::new(kind, 3, pixel, 5);
                let mut skipped = drawn.clone();
                drawn.next_1d();
                skipped.skip_1d();
                assert_eq!(drawn.next_2d(), skipped.next_2d());
                drawn.next_2d();
                skipped.skip_2d();
                assert_eq!(drawn.next_1d(), skipped.next_1d());
                assert_eq!(drawn.next_2d(), skipped.next_2d());
            }
        }
    }

    /// `next_2d` is the scrambled first and second dimensions at the
    /// shuffled index, as `next_1d` and the definitions give them.
    #[test]
    fn next_2d_is_the_two_scrambled_dimensions() {
        let mut rng = Rng::new(8, 8, 8);
        for _ in 0..100_000 {
            let x = rng.next_u64();
            let (a, b) = (x as u32, (x >> 32) as u32);
            assert_eq!(
                reverse_bits_pair(a, b),
                (a.reverse_bits(), b.reverse_bits())
            );
        }
        for pixel in 0..50 {
            for sample in 0..16 {
                let mut sampler = Sampler::new(SamplerKind::Sobol, 2, pixel, sample);
                let Sampler::Sobol(state) = sampler.clone() else {
                    unreachable!()
                };
                let mut state = state;
                for _ in 0..8 {
                    state.dimension += 1;
                    let seed = dimension_seed(state.key, state.dimension);
                    let index = shuffled_index(state.reversed_index, seed);
                    let want = (
                        to_unit(scrambled_van_der_corput(index, (seed >> 32) as u32)),
                        to_unit(scrambled_second_dimension(index, mix64(seed) as u32)),
                    );
                    let got = sampler.next_2d();
                    assert_eq!(
                        (got.0.to_bits(), got.1.to_bits()),
                        (want.0.to_bits(), want.1.to_bits())
                    );
                }
            }
        }
    }

    #[test]
    fn the_byte_tables_are_the_direction_numbers() {
        for index in [0u32, 1, 2, 3, 255, 256, 0x1234_5678, u32::MAX] {
            let mut x = 0;
            for (k, v) in SOBOL_DIRECTIONS.iter().enumerate() {
                if index & (1 << k) != 0 {
                    x ^= v;
                }
            }
            assert_eq!(sobol_second_dimension(index), x, "index {index}");
        }
    }

    #[test]
    fn sobol_second_dimension_by_hand() {
        // v_0 = 1/2 = 0.1b, v_1 = 0.1b ⊕ 0.01b = 0.11b = 3/4, v_2 = 0.11b ⊕ 0.011b = 0.101b = 5/8;
        // index 3 = v_0 ⊕ v_1 = 1/4, 5 = v_0 ⊕ v_2 = 1/8, 6 = v_1 ⊕ v_2 = 3/8, 7 = all three = 7/8.
        let want = [0.0, 0.5, 0.75, 0.25, 0.625, 0.125, 0.375, 0.875];
        for (i, w) in want.iter().enumerate() {
            assert_eq!(
                sobol_second_dimension(i as u32) as f64 / 2f64.powi(32),
                *w,
                "index {i}"
            );
        }
    }

    /// 2^k points of one pixel in one 2D request: one in each cell of every
    /// 2^a × 2^b grid with a + b = k (a (0, k, 2)-net), for many pixels and dimensions.
    #[test]
    fn each_request_of_a_power_of_two_spp_is_a_net() {
        for k in [2u32, 4, 6] {
            let n = 1u32 << k;
            for pixel in 0..20 {
                for request in 0..6 {
                    let points: Vec<(f32, f32)> = (0..n)
                        .map(|s| {
                            let mut sampler = Sampler::new(SamplerKind::Sobol, 7, pixel, s as u64);
                            for _ in 0..request {
                                sampler.next_2d();
                            }
                            sampler.next_2d()
                        })
                        .collect();
                    for a in 0..=k {
                        let (cols, rows) = (1u32 << a, 1u32 << (k - a));
                        let mut seen = vec![false; n as usize];
                        for &(x, y) in &points {
                            let cell = (y * rows as f32) as u32 * cols + (x * cols as f32) as u32;
                            assert!(
                                !seen[cell as usize],
                                "spp {n}, pixel {pixel}, request {request}: two points in a {cols}×{rows} cell"
                            );
                            seen[cell as usize] = true;
                        }
                    }
                }
            }
        }
    }

    /// 1D requests are stratified too: 2^k samples, one in each 1/2^k interval.
    #[test]
    fn each_1d_request_is_stratified() {
        let n = 32u32;
        for pixel in 0..20 {
            let mut seen = vec![false; n as usize];
            for s in 0..n {
                let mut sampler = Sampler::new(SamplerKind::Sobol, 3, pixel, s as u64);
                sampler.next_2d();
                let u = sampler.next_1d();
                let cell = (u * n as f32) as usize;
                assert!(!seen[cell], "pixel {pixel}: two samples in interval {cell}");
                seen[cell] = true;
            }
        }
    }

    /// Over many pixels, every dimension is uniform: the mean of u and of u² are 1/2 and 1/3.
    #[test]
    fn sobol_numbers_are_uniform_across_pixels() {
        let (mut sum, mut sum_sq, mut count) = ([0.0f64; 6], [0.0f64; 6], 0.0);
        for pixel in 0..4000 {
            for s in 0..4 {
                let mut sampler = Sampler::new(SamplerKind::Sobol, 1, pixel, s);
                let (a, b) = sampler.next_2d();
                let c = sampler.next_1d();
                let (d, e) = sampler.next_2d();
                let f = sampler.next_1d();
                for (i, u) in [a, b, c, d, e, f].into_iter().enumerate() {
                    assert!((0.0..1.0).contains(&u));
                    sum[i] += u as f64;
                    sum_sq[i] += (u * u) as f64;
                }
                count += 1.0;
            }
        }
        for i in 0..6 {
            // Standard errors: 0.29/√16000 ≈ 0.0023 and 0.30/√16000 ≈ 0.0024; 5 of them.
            assert!(
                (sum[i] / count - 0.5).abs() < 0.012,
                "dimension {i}: mean {}",
                sum[i] / count
            );
            assert!(
                (sum_sq[i] / count - 1.0 / 3.0).abs() < 0.012,
                "dimension {i}: mean of u² {}",
                sum_sq[i] / count
            );
        }
    }

    /// Issue #13: the library's settings, and so a scene file (which has no
    /// sampler field) and every command without `--sampler`, use Sobol; a
    /// part header's name reads back as its sampler.
    #[test]
    fn the_default_is_sobol_and_the_names_read_back() {
        assert_eq!(SamplerKind::default(), SamplerKind::Sobol);
        assert_eq!(
            crate::scene::RenderSettings::default().sampler,
            SamplerKind::Sobol
        );
        for kind in [SamplerKind::Independent, SamplerKind::Sobol] {
            assert_eq!(SamplerKind::from_name(kind.name()), Some(kind));
        }
        assert_eq!(SamplerKind::from_name("stratified"), None);
    }

    #[test]
    fn the_independent_sampler_is_the_counter_based_stream() {
        let mut sampler = Sampler::new(SamplerKind::Independent, 4, 5, 6);
        let mut rng = Rng::new(4, 5, 6);
        assert_eq!(sampler.next_1d(), rng.next_f32());
        assert_eq!(sampler.next_2d(), rng.next_2d());
    }
}
