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
//!
//! ## Where Mitsuba's side is rendered (issue #14; MODEL.md, last paragraph)
//!
//! Mitsuba 3.9.1 starts every spawned ray 8.94·10⁻⁵·(1 + max|p|) off the
//! surface at p (along the geometric normal), a fixed fraction of the
//! coordinates, not of the geometry: 0.9 units at 10⁴ (`far.toml` loses its
//! shadows) and 1.7·10⁻⁴ at the bunny's ear tip at scale 0.1, enough to move
//! the grazing shadow boundaries on the thin ear by up to a pixel in a
//! close-up (`tests/scenes/ear.toml`). illum's offset is the hit point's own
//! rounding-error bound (`float_error::spawn_origin`), so its image does not depend
//! on where the scene is or how large. So both scripts render Mitsuba's side
//! of the scene [`moved_and_scaled`]: the centre (the camera's target by
//! default, `mitsuba_common.CENTRES` per case) moved to the origin, then
//! scaled by k = 100; one transform of the `Scene` before the exporter, so
//! every shape, mesh, camera and light goes through the same export as at
//! scale 1 (exact: the map is applied in f64, radiance is unchanged; the
//! tests below render a scene both ways in illum). In scene units Mitsuba's
//! offset becomes 8.94·10⁻⁵·(1/k + max|p − centre|). Mitsuba's render at
//! k is the reference once its render at 10k (another seed) agrees with it by
//! the same block z-test; where it does not, the case is Mitsuba's ("Mitsuba
//! not converged in scale"), neither illum's pass nor its failure. `far.toml`
//! is the same idea: its centre is its camera's target (10⁴, 0, 10⁴).
//!
//! Figures, ear close-up at max_depth 2, 128², illum 1024 spp against
//! Mitsuba 4096 spp (`python3 tests/mitsuba/crosscheck.py
//! tests/scenes/ear.toml --depths 2 --spp 1024 --mitsuba-spp 4096`):
//!
//! - at scale 1 illum fails against Mitsuba: max|z| 152.8, image z −42.5
//!   (max|p| about 0.93, the offset 1.7·10⁻⁴);
//! - moved to the ear's lit rim (`CENTRES`) and scaled ×100: max|z| 2.71,
//!   image z −1.01, pass (max|p| up to about 14 at the frame's edges, so the
//!   offset is at most about 1.3·10⁻⁵ in scene units there and 9·10⁻⁷ at the
//!   rim); Mitsuba at ×1000 against ×100: max|z| 2.08;
//! - between scale 1 and ×100 (same seed) the worst 8×8 block
//!   ([`worst_block_change`]) of illum's image changes by 0.020 %, of
//!   Mitsuba's by 28.7 % (its scale-1 render against its ×100 one: max|z| 255).
//!
//! What converging in k does not show: the offset's remaining part,
//! 8.94·10⁻⁵·max|p − centre|, does not shrink with k, so two scales about one
//! centre cannot see it. About the camera's target (−0.06, 0.93, −0.06), the
//! ear's rim at block (7, 11) is 0.052 from the centre, and illum fails there
//! (max|z| 6.35, image z −1.29 at k = 100; 5.60 at k = 1000: `--centre=-0.06,0.93,-0.06
//! [--scale 1000]`) while Mitsuba's 10k and k agree (max|z| 2.08). The
//! independent computation: Mitsuba's render about that rim point instead
//! (its offset there 6× smaller) differs from its render about the target at
//! block (7, 11) (max|z| 5.09, both at ×1000) and agrees with illum (2.71 at
//! ×100, 2.37 at ×1000), whose image does not change with the centre or the
//! scale. So the ear's centre is that point; a scene whose offset-sensitive
//! regions are far apart would need one centre per image tile (not done).
//! The commands: README, "Mitsuba cross-check".

use crate::compare::error_figures;
use crate::image::{Image, ImageError, read_exr};
use crate::render::{Mode, Rendered, render};
use crate::scene::{Light, Scene};
use crate::stats::{block_z_test, sidak_threshold, z_score};
use crate::world::{BuildError, World};
use glam::{DMat4, DVec3};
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
            let m = block_grey_sum(&b.image, bx, by);
            let mut v = 0.0f64;
            for y in by * BLOCK..(by + 1) * BLOCK {
                for x in bx * BLOCK..(bx + 1) * BLOCK {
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
    let settings = crate::render::Settings::of(&scene.render);
    Ok(render(&world, &settings, Mode::Global, &|| {}))
}

/// The same scene moved so that `centre` is at the origin, then scaled by
/// `k` about it: every point p goes to k·(p − centre). Where Mitsuba's side
/// of the cross-check is rendered (see the module notes and MODEL.md's last
/// paragraph: Mitsuba offsets spawned rays by 8.94·10⁻⁵·(1 + max|p|)).
///
/// Radiance is unchanged in exact arithmetic, so the scaled scene's image is
/// the original's: the Phong BRDF (MODEL.md, Materials) depends on directions
/// only, which a translation and a uniform scale keep; an area light's
/// radiance and a directional light's irradiance stay as they are (a solid
/// angle is unchanged); a point or spot light's radiant intensity I is
/// multiplied by k² (its irradiance I·A·cos θ with A = 1/d² (MODEL.md,
/// Lights) at the distance k·d stays the same), and a general attenuation
/// [a, b, c] becomes [a·k², b·k, c], so that A' = A/k² at d' = k·d and
/// I'·A' = I·A. The camera keeps its rotation and field of view (Mitsuba's
/// `perspective` refuses a scale in its `to_world`); its eye moves as every
/// point. Each object's `to_world` is composed with the map in f64.
pub fn moved_and_scaled(scene: &Scene, centre: DVec3, k: f64) -> Scene {
    assert!(
        k > 0.0 && k.is_finite(),
        "scale {k} is not a positive number"
    );
    let map = DMat4::from_scale(DVec3::splat(k)) * DMat4::from_translation(-centre);
    let point = |p: glam::Vec3| (k * (p.as_dvec3() - centre)).as_vec3();
    let k2 = (k * k) as f32;
    let intensity = |i: &mut glam::Vec3| *i *= k2;
    let attenuation = |a: &mut [f32; 3]| {
        a[0] = (a[0] as f64 * k * k) as f32;
        a[1] = (a[1] as f64 * k) as f32;
    };
    let mut out = scene.clone();
    let cam = &mut out.camera.to_world;
    cam.w_axis = point(cam.w_axis.truncate()).extend(1.0);
    for object in &mut out.objects {
        object.to_world = (map * object.to_world.as_dmat4()).as_mat4();
    }
    for light in &mut out.lights {
        match light {
            Light::Ambient { .. } | Light::Directional { .. } => {}
            Light::Point {
                position,
                intensity: i,
                attenuation: a,
                diffuse,
                specular,
            }
            | Light::Spot {
                position,
                intensity: i,
                attenuation: a,
                diffuse,
                specular,
                ..
            } => {
                *position = point(*position);
                intensity(i);
                attenuation(a);
                diffuse
                    .iter_mut()
                    .chain(specular.iter_mut())
                    .for_each(intensity);
            }
        }
    }
    out
}

/// Σ (R + G + B) over the pixels of block (bx, by), row by row.
fn block_grey_sum(img: &Image, bx: u32, by: u32) -> f64 {
    let mut m = 0.0f64;
    for y in by * BLOCK..(by + 1) * BLOCK {
        for x in bx * BLOCK..(bx + 1) * BLOCK {
            m += img.get(x, y).element_sum() as f64;
        }
    }
    m
}

/// The largest relative change of an 8×8 block's grey (R + G + B) mean
/// from `b` to `a`, |ā − b̄| / b̄, over the blocks whose b̄ is at least 1 % of
/// the brightest block's (darker blocks are noise over almost nothing): how
/// much an image changes between two renders of one scene, e.g. at two
/// scales (the module notes' figures).
pub fn worst_block_change(a: &Image, b: &Image) -> f64 {
    assert_eq!(
        (a.width, a.height),
        (b.width, b.height),
        "images of different sizes"
    );
    let block_mean =
        |img: &Image, bx: u32, by: u32| block_grey_sum(img, bx, by) / (BLOCK * BLOCK) as f64;
    let blocks: Vec<(f64, f64)> = (0..b.height / BLOCK)
        .flat_map(|by| (0..b.width / BLOCK).map(move |bx| (bx, by)))
        .map(|(bx, by)| (block_mean(a, bx, by), block_mean(b, bx, by)))
        .collect();
    let brightest = blocks.iter().fold(0.0f64, |m, &(_, mb)| m.max(mb));
    blocks
        .iter()
        .filter(|&&(_, mb)| mb > 0.0 && mb >= 0.01 * brightest)
        .fold(0.0f64, |m, &(ma, mb)| m.max((ma - mb).abs() / mb))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Mat4, Vec3};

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

    /// Every light type, shape and a non-default attenuation (local mode).
    const SCALING_SCENE: &str = r#"
[render]
width = 32
height = 32
spp = 4
max_depth = 3

[camera]
eye = [0.4, 1.6, 3.2]
target = [0, 0.2, 0]
fov = 45

[materials.floor]
kd = [0.6, 0.6, 0.6]

[materials.ball]
kd = [0.2, 0.4, 0.6]
ks = [0.3, 0.3, 0.3]
shininess = 20

[materials.lamp]
kd = [0, 0, 0]
emission = [4, 4, 3]

[[objects]]
shape = "rectangle"
material = "floor"
transform = { scale = 2, rotate = { axis = [1, 0, 0], angle = -90 } }

[[objects]]
shape = "cube"
transform = { scale = 0.25, rotate = { axis = [0, 1, 0], angle = 25 }, translate = [-0.5, 0.25, -0.2] }

[[objects]]
shape = "sphere"
center = [0.5, 0.35, 0.2]
radius = 0.35
material = "ball"

[[objects]]
shape = "disk"
material = "lamp"
transform = { scale = 0.3, rotate = { axis = [1, 0, 0], angle = 90 }, translate = [-0.6, 1.8, 0.6] }

[[lights]]
type = "point"
position = [1, 2, 1.5]
intensity = [3, 3, 3]
attenuation = [0.5, 0.3, 1]

[[lights]]
type = "spot"
position = [-1, 2, 1]
target = [0, 0, 0]
intensity = [4, 4, 4]
cutoff = 30
exponent = 5

[[lights]]
type = "directional"
direction = [0.3, -1, -0.4]
irradiance = [0.5, 0.5, 0.5]
"#;

    fn scaling_scene() -> Scene {
        crate::scene::parse_scene(SCALING_SCENE, Path::new("scaling.toml")).expect("scene parses")
    }

    #[test]
    fn a_moved_and_scaled_scene_has_the_same_image() {
        let scene = scaling_scene();
        let world = World::build(&scene).unwrap();
        let settings = crate::render::Settings::of(&scene.render);
        let original = render(&world, &settings, Mode::Local, &|| {}).image;
        for (centre, k) in [
            (DVec3::new(0.3, -0.2, 0.1), 100.0),
            (DVec3::new(-2.0, 1.0, 5.0), 0.01),
        ] {
            let moved = moved_and_scaled(&scene, centre, k);
            let world = World::build(&moved).unwrap();
            let image = render(&world, &settings, Mode::Local, &|| {}).image;
            let change = worst_block_change(&image, &original);
            // Rounding only: the same samples see the same scene.
            assert!(
                change < 1e-4,
                "centre {centre}, k {k}: worst block changed by {change}"
            );
        }
        // The test can fail: the scene scaled ×10 without its intensities' k².
        let unscaled_light = {
            let mut s = moved_and_scaled(&scene, DVec3::ZERO, 10.0);
            s.lights = scene.lights.clone();
            s
        };
        let world = World::build(&unscaled_light).unwrap();
        let image = render(&world, &settings, Mode::Local, &|| {}).image;
        assert!(worst_block_change(&image, &original) > 0.5);
    }

    #[test]
    fn a_moved_and_scaled_scene_has_the_same_global_image() {
        let scene = scaling_scene();
        let original = render_global(&scene).unwrap();
        let moved =
            render_global(&moved_and_scaled(&scene, DVec3::new(0.3, -0.2, 0.1), 100.0)).unwrap();
        let change = worst_block_change(&moved.image, &original.image);
        assert!(change < 1e-3, "worst block changed by {change}");
    }

    #[test]
    fn far_moved_to_the_origin_is_far_origin() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenes");
        let far = crate::scene::load_scene(&root.join("far.toml")).unwrap();
        let origin = crate::scene::load_scene(&root.join("far_origin.toml")).unwrap();
        let moved = moved_and_scaled(&far, DVec3::new(1e4, 0.0, 1e4), 1.0);
        // far.toml's numbers are far_origin.toml's plus 10⁴, rounded to f32 there
        // (ulp 10⁻³).
        let close = |a: Mat4, b: Mat4| a.abs_diff_eq(b, 2e-3);
        assert!(close(moved.camera.to_world, origin.camera.to_world));
        // A sphere's centre and radius are in its local frame.
        let placement = |o: &crate::scene::Object| match o.shape {
            crate::scene::Shape::Sphere { center, radius, .. } => {
                o.to_world * Mat4::from_translation(center) * Mat4::from_scale(Vec3::splat(radius))
            }
            _ => o.to_world,
        };
        for (a, b) in moved.objects.iter().zip(&origin.objects) {
            assert!(close(placement(a), placement(b)), "{}", a.name);
        }
        assert_eq!(moved.lights.len(), origin.lights.len());
        for (a, b) in moved.lights.iter().zip(&origin.lights) {
            match (a, b) {
                (
                    Light::Point {
                        position: p,
                        intensity: i,
                        ..
                    },
                    Light::Point {
                        position: q,
                        intensity: j,
                        ..
                    },
                ) => {
                    assert!(p.abs_diff_eq(*q, 2e-3) && i == j);
                }
                (a, b) => assert_eq!(a, b),
            }
        }
    }
}
