//! How far an image is from a reference: RMSE, relMSE, the robust relMSE
//! and FLIP.
//!
//! RMSE and relMSE are taken on the linear radiance, over every pixel and
//! channel. FLIP (Andersson et al. 2020, NVIDIA's perceptual difference, in
//! [0, 1]) is taken on what a user looks at: both images as the 8-bit sRGB
//! PNG that `illum render` writes (exposure 0, clamp), compared by the
//! reference implementation (`nv-flip`, NVIDIA's C++ code) at its default
//! 67 pixels per degree (a 0.7 m wide 4K monitor seen from 0.7 m).

use crate::image::{Image, Tonemap};
use serde::Serialize;

/// RMSE and relMSE of an image against a reference.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ErrorFigures {
    /// sqrt(mean((a − b)²)) over all pixels and channels.
    pub rmse: f64,
    /// mean((a − b)² / (b² + 0.01)) over all pixels and channels (the 0.01
    /// keeps black pixels of the reference from dominating, as in Rousselle
    /// et al. 2011 and the denoising literature after it).
    pub relmse: f64,
}

/// RMSE and relMSE of `a` against the reference `b` (same size).
pub fn error_figures(a: &Image, b: &Image) -> ErrorFigures {
    let (mut se, mut rel) = (0.0f64, 0.0f64);
    for (pa, pb) in a.pixels.iter().zip(&b.pixels) {
        for c in 0..3 {
            let (x, y) = (pa[c] as f64, pb[c] as f64);
            se += (x - y) * (x - y);
            rel += relative_squared_error(x, y);
        }
    }
    let n = (a.pixels.len() * 3).max(1) as f64;
    ErrorFigures {
        rmse: (se / n).sqrt(),
        relmse: rel / n,
    }
}

/// The relMSE's ε: (x − ref)² / (ref² + ε), so that black pixels of the
/// reference do not dominate.
pub const RELMSE_EPSILON: f64 = 0.01;

/// One channel's term of the relMSE: (x − ref)² / (ref² + ε).
#[inline]
fn relative_squared_error(x: f64, reference: f64) -> f64 {
    (x - reference) * (x - reference) / (reference * reference + RELMSE_EPSILON)
}

/// How many of `pixels` pixels the robust relMSE leaves out:
/// ceil(0.0001 · N), but never all of them (N − 1 at most, 0 for N = 0).
/// Counted in whole numbers (⌈N / 10 000⌉), so that `sweep_mitsuba.py`'s
/// `-(-n // 10000)` gives the same count.
pub fn robust_dropped_pixels(pixels: usize) -> usize {
    pixels.div_ceil(10_000).min(pixels.saturating_sub(1))
}

/// relMSE with the largest 0.01 % of per-pixel errors removed: a few
/// fireflies rule the RMSE (and the plain relMSE) of a Monte Carlo render,
/// this measures the rest of the image (the trimmed relMSE of the rendering
/// literature, e.g. Müller et al. 2017, Zwicker et al. 2015).
///
/// Per pixel, e = mean over its three channels of (x − ref)² / (ref² + ε)
/// with ε = [`RELMSE_EPSILON`] = 0.01; the pixels' e are sorted, the largest
/// [`robust_dropped_pixels`]`(N)` = ceil(0.0001 · N) dropped, and the result
/// is the mean of the others. `tests/mitsuba/error_metrics.py` computes the
/// same figure for Mitsuba's curve.
pub fn robust_relmse(a: &Image, reference: &Image) -> f64 {
    let mut per_pixel: Vec<f64> = a
        .pixels
        .iter()
        .zip(&reference.pixels)
        .map(|(pa, pb)| {
            (0..3)
                .map(|c| relative_squared_error(pa[c] as f64, pb[c] as f64))
                .sum::<f64>()
                / 3.0
        })
        .collect();
    let kept = per_pixel.len() - robust_dropped_pixels(per_pixel.len());
    if kept == 0 {
        return 0.0;
    }
    per_pixel.sort_unstable_by(f64::total_cmp);
    per_pixel[..kept].iter().sum::<f64>() / kept as f64
}

/// Mean LDR-FLIP of `test` against `reference` (same size), both shown as
/// 8-bit sRGB after `exposure` stops and `tonemap`: 0 for identical images.
pub fn flip_mean(test: &Image, reference: &Image, exposure: f32, tonemap: Tonemap) -> f64 {
    assert_eq!(
        (test.width, test.height),
        (reference.width, reference.height),
        "FLIP needs images of one size"
    );
    let as_flip = |img: &Image| {
        nv_flip::FlipImageRgb8::with_data(img.width, img.height, &img.to_srgb8(exposure, tonemap))
    };
    let map = nv_flip::flip(
        as_flip(reference),
        as_flip(test),
        nv_flip::DEFAULT_PIXELS_PER_DEGREE,
    );
    nv_flip::FlipPool::from_image(&map).mean() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn rmse_and_relmse_by_hand() {
        // One pixel: a = (1, 0, 0.5), b = (0, 0, 0.5): squared errors 1, 0, 0.
        let a = Image::filled(1, 1, Vec3::new(1.0, 0.0, 0.5));
        let b = Image::filled(1, 1, Vec3::new(0.0, 0.0, 0.5));
        let e = error_figures(&a, &b);
        assert!((e.rmse - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((e.relmse - (1.0 / 0.01) / 3.0).abs() < 1e-9);
    }

    #[test]
    fn the_robust_relmse_drops_the_largest_pixel_errors_by_hand() {
        // 2×2 reference of 0.1 (ref² + ε = 0.02); the test image differs by
        // 0.1 in one channel of pixel 0 (e = 0.01/0.02/3 = 1/6), 0.2 in all
        // channels of pixel 1 (e = 0.04/0.02 = 2), nothing in pixel 2, and
        // by 10 in every channel of pixel 3 (a firefly: e = 100/0.02 = 5000).
        // N = 4: ceil(0.0004) = 1 pixel dropped, the firefly; the mean of the
        // other three is (1/6 + 2 + 0)/3 = 13/18.
        let reference = Image::filled(2, 2, Vec3::splat(0.1));
        let mut a = reference.clone();
        a.pixels[0] = Vec3::new(0.2, 0.1, 0.1);
        a.pixels[1] = Vec3::splat(0.3);
        a.pixels[3] = Vec3::splat(10.1);
        let robust = robust_relmse(&a, &reference);
        assert!((robust - 13.0 / 18.0).abs() < 1e-6, "{robust}");
        // The plain relMSE keeps the firefly: (1/6 + 2 + 0 + 5000)/4.
        let plain = error_figures(&a, &reference).relmse;
        assert!(
            (plain - (1.0 / 6.0 + 2.0 + 5000.0) / 4.0).abs() < 1e-2,
            "{plain}"
        );
    }

    #[test]
    fn the_robust_relmse_drops_one_pixel_in_ten_thousand_rounded_up() {
        assert_eq!(robust_dropped_pixels(0), 0);
        assert_eq!(robust_dropped_pixels(1), 0);
        assert_eq!(robust_dropped_pixels(4), 1);
        assert_eq!(robust_dropped_pixels(10_000), 1);
        assert_eq!(robust_dropped_pixels(10_001), 2);
        assert_eq!(robust_dropped_pixels(320 * 180), 6);
        // One pixel: nothing is dropped, the figure is its relMSE.
        let a = Image::filled(1, 1, Vec3::splat(0.2));
        let b = Image::filled(1, 1, Vec3::splat(0.1));
        assert!((robust_relmse(&a, &b) - 0.5).abs() < 1e-6);
    }

    fn noisy(amplitude: f32) -> Image {
        // A grey ramp with a deterministic ± amplitude checker on it.
        Image::from_fn(64, 64, |x, y| {
            let sign = if (x + y) % 2 == 0 { 1.0 } else { -1.0 };
            Vec3::splat(0.2 + 0.5 * x as f32 / 63.0 + sign * amplitude)
        })
    }

    #[test]
    fn flip_is_zero_for_identical_images_and_grows_with_the_noise() {
        let clean = noisy(0.0);
        assert_eq!(flip_mean(&clean, &clean, 0.0, Tonemap::Clamp), 0.0);
        let small = flip_mean(&noisy(0.02), &clean, 0.0, Tonemap::Clamp);
        let large = flip_mean(&noisy(0.1), &clean, 0.0, Tonemap::Clamp);
        assert!(
            0.0 < small && small < large && large <= 1.0,
            "FLIP {small} then {large}"
        );
    }

    #[test]
    fn flip_of_black_against_white_is_near_its_maximum() {
        let black = Image::filled(32, 32, Vec3::ZERO);
        let white = Image::filled(32, 32, Vec3::ONE);
        let f = flip_mean(&black, &white, 0.0, Tonemap::Clamp);
        assert!(f > 0.9 && f <= 1.0, "FLIP black vs white {f}");
    }
}
