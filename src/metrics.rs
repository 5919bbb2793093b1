//! How far an image is from a reference: RMSE, relMSE and FLIP.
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
            rel += (x - y) * (x - y) / (y * y + 0.01);
        }
    }
    let n = (a.pixels.len() * 3).max(1) as f64;
    ErrorFigures {
        rmse: (se / n).sqrt(),
        relmse: rel / n,
    }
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
