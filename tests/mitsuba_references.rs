//! illum's global mode against the stored Mitsuba 3 references of
//! `tests/references/` (issues #4, #14), with no Python: each reference is a
//! Mitsuba 3.9.1 render (`NAME.exr`) of the scene moved so that a centre is at
//! the origin and scaled by k (`illum::crosscheck::moved_and_scaled`, where
//! Mitsuba's ray offset is negligible: MODEL.md, last paragraph; converged in
//! scale, k against 10k), its per-pixel sample variance (`NAME.var.exr`) and
//! how it was made (`NAME.json`, written by
//! `tests/mitsuba/regenerate_references.py`). illum renders the scene as it
//! is at the same resolution and max_depth, and `illum::crosscheck::compare`
//! (8×8 block z-scores and whole-image z-scores from both sides' variances,
//! Šidák-corrected at family-wise level 1e-3) decides, as in the live
//! cross-check `tests/mitsuba/crosscheck.py`.
//!
//! Where Mitsuba's own render at scale 1 is stored too (`NAME.scale1.exr`),
//! a test shows that it fails against the reference: the scaling is needed.
//!
//! The sensitivity tests show that the comparison can fail: the same scene
//! with its light 2 % brighter, or seen from a camera moved by one pixel,
//! must not pass.

use glam::{Mat4, Vec3};
use illum::crosscheck::{Estimate, Verdict, compare, render_global};
use illum::scene::{Light, Scene, load_scene};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn assets_present() -> bool {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/assets"))
        .join("bunny.obj")
        .exists()
}

struct Case {
    name: &'static str,
    meta: Value,
    reference: Estimate,
}

fn case(name: &'static str) -> Case {
    let dir = root().join("tests/references");
    let meta: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join(format!("{name}.json")))
            .unwrap_or_else(|e| panic!("{name}.json: {e}")),
    )
    .unwrap_or_else(|e| panic!("{name}.json: {e}"));
    let spp = meta["spp"].as_u64().expect("spp") as u32;
    let reference = Estimate::read(&dir.join(format!("{name}.exr")), spp)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(
        reference.image.width as u64,
        meta["width"].as_u64().unwrap()
    );
    assert_eq!(reference.variance.width, reference.image.width);
    Case {
        name,
        meta,
        reference,
    }
}

impl Case {
    /// The scene illum renders for this case, at the reference's settings,
    /// on the independent sampler: the z-scores take illum's noise from its
    /// per-pixel sample variance, the variance of a pixel's mean for
    /// independent samples only (`sampler.rs`; the Sobol tests below say
    /// what changes under Sobol).
    fn scene(&self) -> Scene {
        let m = &self.meta;
        let mut scene =
            load_scene(&root().join(m["scene"].as_str().unwrap())).expect("scene loads");
        let r = &mut scene.render;
        r.width = m["width"].as_u64().unwrap() as u32;
        r.height = m["height"].as_u64().unwrap() as u32;
        r.max_depth = m["max_depth"].as_i64().unwrap() as i32;
        r.rr_depth = m["rr_depth"].as_u64().unwrap() as u32;
        r.spp = m["illum_spp"].as_u64().unwrap() as u32;
        r.seed = 7;
        r.sampler = illum::sampler::SamplerKind::Independent;
        scene
    }

    fn uses_the_bunny(&self) -> bool {
        let scene = self.meta["scene"].as_str().unwrap();
        scene.contains("bunny") || scene.contains("ear")
    }

    /// Mitsuba's render of the scene as it is (scale 1), `NAME.scale1.exr`.
    fn mitsuba_at_scale_1(&self) -> Estimate {
        let m = &self.meta["scale_1"];
        let file = m["file"].as_str().expect("scale_1.file");
        Estimate::read(
            &root().join("tests/references").join(file),
            m["spp"].as_u64().expect("scale_1.spp") as u32,
        )
        .unwrap_or_else(|e| panic!("{file}: {e}"))
    }

    fn verdict(&self, scene: &Scene) -> Verdict {
        let rendered = render_global(scene).expect("scene builds");
        assert_eq!(rendered.stats.non_finite_samples, 0);
        let v = compare(
            &Estimate::from_rendered(&rendered, scene.render.spp),
            &self.reference,
        );
        eprintln!(
            "{} ({} at max_depth {}): {}",
            self.name,
            self.meta["scene"],
            scene.render.max_depth,
            v.summary()
        );
        v
    }
}

/// illum matches the reference.
fn matches(name: &'static str) {
    let c = case(name);
    if c.uses_the_bunny() && !assets_present() {
        panic!("../shared/assets/bunny.obj is missing");
    }
    let v = c.verdict(&c.scene());
    assert!(
        v.passes(),
        "{name}: illum differs from Mitsuba: {}",
        v.summary()
    );
}

#[test]
fn cornell_depth_2() {
    matches("cornell_d2");
}

#[test]
fn cornell_depth_3() {
    matches("cornell_d3");
}

#[test]
fn cornell_depth_8() {
    matches("cornell_d8");
}

#[test]
fn cornell_no_depth_limit() {
    matches("cornell_dinf");
}

#[test]
fn specular_spheres_point_and_directional_depth_2() {
    matches("specular_d2");
}

#[test]
fn specular_spheres_point_and_directional_depth_6() {
    matches("specular_d6");
}

#[test]
fn spot_scene_four_spots_depth_2() {
    matches("spot_d2");
}

#[test]
fn tilted_spots_both_kinds_depth_2() {
    matches("spots_d2");
}

#[test]
fn bunny_smooth_normals_depth_2() {
    matches("bunny_d2");
}

#[test]
fn bunny_smooth_normals_depth_5() {
    matches("bunny_d5");
}

/// MODEL.md: far from the origin illum renders what Mitsuba renders at the origin.
///
/// Found by this test: illum's Wächter–Binder offset (`intersect::offset_ray_origin`, since removed,
/// 256 ulps per coordinate) moves a spawned ray 256 ulps of 10^4 = 0.25 units,
/// and not along the normal (x and z are 10^4, y is < 1): on the spheres and
/// box sides of far.toml that lifts shadow and bounce rays past what they
/// should hit (|z| up to 13 around the objects). Branch `hard-cases`
/// (commit eac9fe3, "Spawn secondary rays from the hit point's error bound
/// (PBRT's offset)", merged) fixed it in illum (`float_error::spawn_origin`).
#[test]
fn grazing_light_far_from_origin_matches_mitsuba_at_the_origin() {
    matches("far_d3");
}

/// Mitsuba's own render of far.toml where it is (10^4 from the origin) loses
/// the shadows: it fails against its render moved to the origin and scaled,
/// so the reference must be made there (MODEL.md, last paragraph).
#[test]
fn mitsuba_far_from_the_origin_fails_against_its_render_at_the_origin() {
    mitsuba_at_scale_1_fails("far_d3");
}

/// MODEL.md: a close-up of the bunny's ear (`tests/scenes/ear.toml`), whose
/// grazing shadow boundaries Mitsuba's offset moves at scale 1.
#[test]
fn ear_tip_close_up_matches_mitsuba_scaled_up() {
    matches("ear_d2");
}

/// Mitsuba's own render of the ear close-up at scale 1 fails against its
/// render scaled ×100 about the ear (its offset, 8.94·10⁻⁵·(1 + max|p|),
/// about 1.7·10⁻⁴ there, moves the shadow boundaries on the ear), so the
/// reference must be made scaled up. Both Mitsuba renders use the same seed:
/// their noise is correlated, the test's z-scores understate the difference.
#[test]
fn mitsuba_ear_tip_close_up_at_scale_1_fails_against_its_render_scaled_up() {
    mitsuba_at_scale_1_fails("ear_d2");
}

/// Mitsuba's stored render at scale 1 does not pass against the reference.
fn mitsuba_at_scale_1_fails(name: &'static str) {
    let c = case(name);
    let v = compare(&c.mitsuba_at_scale_1(), &c.reference);
    eprintln!("{name}, Mitsuba at scale 1: {}", v.summary());
    assert!(
        !v.passes(),
        "{name}: Mitsuba's render at scale 1 passed against its render scaled up: {}",
        v.summary()
    );
}

// ---- The Sobol sampler (`--sampler sobol`) converges to the same images. Its
// per-pixel sample variance overstates the error of a stratified mean, so the
// test is conservative about noise; the 2 % brighter light shows that it
// still sees a bias.

/// The scene with its (first) emitter's Le scaled by `factor`.
fn with_brighter_light(mut scene: Scene, factor: f32) -> Scene {
    let lamp = scene
        .materials
        .iter_mut()
        .find(|m| m.is_emissive())
        .expect("an emitter");
    lamp.emission *= factor;
    scene
}

fn sobol_scene(c: &Case) -> Scene {
    let mut scene = c.scene();
    scene.render.sampler = illum::sampler::SamplerKind::Sobol;
    scene
}

/// illum with the Sobol sampler matches the reference.
fn matches_with_sobol(name: &'static str) {
    let c = case(name);
    let v = c.verdict(&sobol_scene(&c));
    assert!(
        v.passes(),
        "{name}, sobol: illum differs from Mitsuba: {}",
        v.summary()
    );
}

#[test]
fn cornell_depth_3_with_the_sobol_sampler() {
    matches_with_sobol("cornell_d3");
}

#[test]
fn cornell_depth_8_with_the_sobol_sampler() {
    matches_with_sobol("cornell_d8");
}

#[test]
fn cornell_with_the_sobol_sampler_and_the_light_2_percent_brighter_fails() {
    let c = case("cornell_d3");
    let v = c.verdict(&with_brighter_light(sobol_scene(&c), 1.02));
    assert!(
        !v.passes(),
        "sobol: a 2 % brighter light passed: {}",
        v.summary()
    );
}

// ---- Sensitivity: the comparison must be able to fail.

#[test]
fn cornell_with_the_light_2_percent_brighter_fails() {
    let c = case("cornell_d3");
    let v = c.verdict(&with_brighter_light(c.scene(), 1.02));
    assert!(!v.passes(), "a 2 % brighter light passed: {}", v.summary());
}

#[test]
fn cornell_seen_from_a_camera_moved_by_one_pixel_fails() {
    let c = case("cornell_d3");
    let mut scene = c.scene();
    // One pixel at the distance of the back wall (4.9 from the eye): the
    // image spans 2·4.9·tan(fov/2) there over `width` pixels. Move along the
    // camera's local x.
    let fov = scene.camera.fov.to_radians();
    let pixel = 2.0 * 4.9 * (0.5 * fov).tan() / scene.render.width as f32;
    scene.camera.to_world *= Mat4::from_translation(Vec3::new(pixel, 0.0, 0.0));
    let v = c.verdict(&scene);
    assert!(
        !v.passes(),
        "a camera moved by one pixel passed: {}",
        v.summary()
    );
}

#[test]
fn specular_with_the_point_light_2_percent_brighter_fails() {
    let c = case("specular_d2");
    let mut scene = c.scene();
    for l in &mut scene.lights {
        if let Light::Point { intensity, .. } = l {
            *intensity *= 1.02;
        }
    }
    let v = c.verdict(&scene);
    assert!(
        !v.passes(),
        "a 2 % brighter point light passed: {}",
        v.summary()
    );
}
