//! The local image taken apart into the lecture's terms (AOVs: arbitrary
//! output variables): emission Le, ambient ka·Ia, diffuse, specular and the
//! shadow visibility V of MODEL.md's local formula
//! `L = Le + ka·Ia + Σ_lights A·S·V·[diffuse + specular]`
//! (`local::local_terms` defines each one; V is the mean over the lights
//! that reach a point of the fraction of their shadow rays unblocked).
//!
//! Each term is rendered as the local image is (`render::render_packets_with`:
//! the same camera rays, the same samplers, the same pixel means), one pass
//! per term, with the scalar shading (`local::local_terms`), so a term's
//! pixel is the mean over the pixel's samples of that term. The radiance of
//! each sample is `local_radiance`'s bit for bit; the terms add up to it up
//! to f32 rounding (`tests::the_terms_add_up_to_the_local_image` states the bound).
//!
//! `illum render --aov DIR` and `illum compare` write them as
//! `emission.exr`, `ambient.exr`, `diffuse.exr`, `specular.exr` and
//! `visibility.exr` (V in all three channels), all five or none ([`write_terms`]).

use crate::image::{Image, Tonemap, write_image};
use crate::intersect::Ray;
use crate::local::{LocalTerms, local_terms};
use crate::render::{Settings, render_packets_with};
use crate::sampler::Sampler;
use crate::scene::Rgb;
use crate::world::World;
use std::path::{Path, PathBuf};

/// The terms, in the order they are written and listed.
pub const TERM_NAMES: [&str; 5] = ["emission", "ambient", "diffuse", "specular", "visibility"];

/// The local image's terms, one image each.
#[derive(Clone, Debug)]
pub struct Terms {
    pub emission: Image,
    pub ambient: Image,
    pub diffuse: Image,
    pub specular: Image,
    /// V in every channel.
    pub visibility: Image,
}

impl Terms {
    /// The images with their names ([`TERM_NAMES`]' order).
    pub fn named(&self) -> [(&'static str, &Image); 5] {
        [
            ("emission", &self.emission),
            ("ambient", &self.ambient),
            ("diffuse", &self.diffuse),
            ("specular", &self.specular),
            ("visibility", &self.visibility),
        ]
    }

    /// The term called `name`.
    pub fn get(&self, name: &str) -> Option<&Image> {
        self.named()
            .into_iter()
            .find(|(n, _)| *n == name)
            .map(|(_, i)| i)
    }

    /// emission + ambient + diffuse + specular, pixel by pixel, in that order.
    pub fn sum(&self) -> Image {
        self.emission
            .add(&self.ambient)
            .add(&self.diffuse)
            .add(&self.specular)
    }
}

/// Renders the terms of `world`'s local image at `settings` (spp, seed,
/// shading, shadows). `keep_going` is asked per packet: once it says
/// false the passes stop and `None` is returned.
pub fn render_terms(
    world: &World,
    settings: &Settings,
    keep_going: &(dyn Fn() -> bool + Sync),
) -> Option<Terms> {
    let pass = |pick: fn(&LocalTerms) -> Rgb| -> Option<Image> {
        let rendered = render_packets_with(
            world,
            settings,
            |w: &World,
             s: &Settings,
             rays: &[Ray],
             samplers: &mut [Sampler],
             count: &mut u64,
             out: &mut [Rgb]| {
                if !keep_going() {
                    out.fill(Rgb::ZERO);
                    return;
                }
                for ((ray, sampler), out) in rays.iter().zip(samplers.iter_mut()).zip(out) {
                    *out = pick(&local_terms(w, s, ray, sampler, count).1);
                }
            },
            &|| {},
        );
        keep_going().then_some(rendered.image)
    };
    Some(Terms {
        emission: pass(|t| t.emission)?,
        ambient: pass(|t| t.ambient)?,
        diffuse: pass(|t| t.diffuse)?,
        specular: pass(|t| t.specular)?,
        visibility: pass(|t| Rgb::splat(t.visibility))?,
    })
}

/// Writes the terms into `dir` (made if absent) as `NAME.exr`, whole or not
/// at all: each is written to a temporary name first, and only when all five
/// are written are they renamed; on an error the temporary files are removed
/// and the error names the file.
pub fn write_terms(dir: &Path, terms: &Terms) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("cannot create folder {}: {e}", dir.display()))?;
    let pid = std::process::id();
    let mut written: Vec<(PathBuf, PathBuf)> = Vec::new();
    let remove = |written: &[(PathBuf, PathBuf)]| {
        for (tmp, _) in written {
            let _ = std::fs::remove_file(tmp);
        }
    };
    for (name, image) in terms.named() {
        let path = dir.join(format!("{name}.exr"));
        let tmp = dir.join(format!(".{name}.partial-{pid}.exr"));
        if let Err(e) = write_image(image, &tmp, 0.0, Tonemap::Clamp) {
            remove(&written);
            return Err(format!("cannot write {}: {e}", path.display()));
        }
        written.push((tmp, path));
    }
    for (i, (tmp, path)) in written.iter().enumerate() {
        if let Err(e) = std::fs::rename(tmp, path) {
            remove(&written[i..]);
            return Err(format!("cannot write {}: {e}", path.display()));
        }
    }
    Ok(written.into_iter().map(|(_, p)| p).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Mode, render};
    use crate::scene::{Shading, parse_scene};

    /// Two spheres (one shiny, one tessellated) on a floor under a point
    /// light, a spot, an emitting rectangle and a small emitting sphere in
    /// view (area lights) and an ambient light.
    const SCENE: &str = r#"
        [render]
        width = 24
        height = 16
        spp = 3
        light_samples = 2
        [camera]
        eye = [0, 1.5, 5]
        target = [0, 0, 0]
        [materials.shiny]
        kd = [0.3, 0.5, 0.2]
        ks = [0.5, 0.4, 0.4]
        shininess = 30
        [materials.lamp]
        kd = 0
        emission = 3
        [[objects]]
        shape = "rectangle"
        transform = { scale = 3, rotate = { axis = [1, 0, 0], angle = -90 }, translate = [0, -1, 0] }
        [[objects]]
        shape = "sphere"
        material = "shiny"
        transform = { translate = [0.8, 0, 0] }
        [[objects]]
        shape = "sphere"
        material = "shiny"
        tessellate = [6, 12]
        transform = { scale = 0.6, translate = [-1, -0.4, 0.5] }
        [[objects]]
        shape = "rectangle"
        material = "lamp"
        transform = { scale = 0.4, rotate = { axis = [1, 0, 0], angle = 90 }, translate = [-1, 2, 0] }
        [[objects]]
        shape = "sphere"
        material = "lamp"
        transform = { scale = 0.15, translate = [0, 0.7, -0.5] }
        [[lights]]
        type = "point"
        position = [1, 3, 2]
        intensity = 8
        [[lights]]
        type = "spot"
        position = [-2, 3, 1]
        target = [0, -1, 0]
        cutoff = 25
        intensity = 10
        [[lights]]
        type = "ambient"
        intensity = 0.1
    "#;

    fn world(model: &str, shading: Shading) -> (World, Settings) {
        let text = format!("model = \"{model}\"\n{SCENE}");
        let mut scene = parse_scene(&text, Path::new("aov-test.toml")).unwrap();
        scene.render.shading = shading;
        (World::build(&scene).unwrap(), Settings::of(&scene.render))
    }

    /// emission + ambient + diffuse + specular is the local image (the one
    /// `illum render` writes) in every mode and reading, within f32 rounding:
    /// every term is ≥ 0, so re-associating a sum of k terms moves it by at
    /// most k·ε·(the sum), and the pixel means add one more rounding per
    /// term image and per sample; the bound is (terms + spp + 8)·ε·local
    /// with terms = 2 (Le, ka·Ia) + 2 per light sample (1 + 1 + 2 × 2 light samples).
    #[test]
    fn the_terms_add_up_to_the_local_image() {
        for model in ["physical", "classic"] {
            for shading in [
                Shading::Phong,
                Shading::Flat,
                Shading::Gouraud,
                Shading::None,
            ] {
                let (world, settings) = world(model, shading);
                let local = render(&world, &settings, Mode::Local, &|| {}).image;
                let terms = render_terms(&world, &settings, &|| true).unwrap();
                let sum = terms.sum();
                let k = (2 + 2 * 6 + 3 + 8) as f32;
                let (mut specular, mut diffuse, mut ambient, mut emission) = (0.0, 0.0, 0.0, 0.0);
                for (i, (s, l)) in sum.pixels.iter().zip(&local.pixels).enumerate() {
                    for c in 0..3 {
                        let bound = k * f32::EPSILON * l[c];
                        assert!(
                            (s[c] - l[c]).abs() <= bound,
                            "{model} {shading:?} pixel {i} channel {c}: terms {} vs local {}",
                            s[c],
                            l[c]
                        );
                    }
                    specular += terms.specular.pixels[i].element_sum();
                    diffuse += terms.diffuse.pixels[i].element_sum();
                    ambient += terms.ambient.pixels[i].element_sum();
                    emission += terms.emission.pixels[i].element_sum();
                }
                // Every term shows somewhere (none: only kd and Le).
                assert!(diffuse > 0.0 && emission > 0.0, "{model} {shading:?}");
                if shading != Shading::None {
                    assert!(
                        specular > 0.0 && ambient > 0.0,
                        "{model} {shading:?}: specular {specular}, ambient {ambient}"
                    );
                }
            }
        }
    }

    /// V: 1 with shadows off; in [0, 1]; 0 somewhere (the floor behind a
    /// sphere, away from the lamp) and 1 somewhere with shadows on; and 0 off
    /// the scene (no hit).
    #[test]
    fn visibility_is_the_fraction_of_shadow_rays_unblocked() {
        let (lit, settings) = world("physical", Shading::Phong);
        let v = render_terms(&lit, &settings, &|| true).unwrap().visibility;
        assert!(v.pixels.iter().all(|p| p.x == p.y && p.y == p.z));
        assert!(v.pixels.iter().all(|p| (0.0..=1.0).contains(&p.x)));
        assert!(v.pixels.iter().any(|p| p.x == 1.0));
        assert!(
            v.pixels.iter().any(|p| p.x > 0.0 && p.x < 1.0),
            "a partial shadow"
        );
        // The top row looks over the floor's far edge: nothing there.
        assert_eq!(v.get(0, 0).x, 0.0, "no hit: V = 0");

        let unshadowed = Settings {
            shadows: false,
            ..settings
        };
        let v = render_terms(&lit, &unshadowed, &|| true)
            .unwrap()
            .visibility;
        let hit = |x: u32, y: u32| v.get(x, y).x;
        assert_eq!(
            hit(12, 12),
            1.0,
            "shadows off: V = 1 where the floor is hit"
        );
    }

    /// The five files or none: into a folder that cannot be made, nothing.
    #[test]
    fn the_terms_are_written_whole() {
        let (world, settings) = world("physical", Shading::Phong);
        let terms = render_terms(&world, &settings, &|| true).unwrap();
        let dir = std::env::temp_dir().join(format!("illum-aov-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let written = write_terms(&dir, &terms).unwrap();
        assert_eq!(written.len(), 5);
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "ambient.exr",
                "diffuse.exr",
                "emission.exr",
                "specular.exr",
                "visibility.exr"
            ]
        );
        let back = crate::image::read_exr(&dir.join("specular.exr")).unwrap();
        assert_eq!(
            back.pixels
                .iter()
                .map(|p| p.to_array().map(f32::to_bits))
                .collect::<Vec<_>>(),
            terms
                .specular
                .pixels
                .iter()
                .map(|p| p.to_array().map(f32::to_bits))
                .collect::<Vec<_>>()
        );
        // A file where the folder should be: an error naming it, no files.
        let blocked = dir.join("blocked");
        std::fs::write(&blocked, "a file").unwrap();
        let err = write_terms(&blocked.join("sub"), &terms).unwrap_err();
        assert!(err.contains("blocked"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A stop asked for mid-render gives no terms.
    #[test]
    fn a_stop_gives_no_terms() {
        let (world, settings) = world("physical", Shading::Phong);
        assert!(render_terms(&world, &settings, &|| false).is_none());
    }
}
