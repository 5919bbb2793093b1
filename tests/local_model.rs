//! The local model against closed forms, and the determinism of the image.

mod common;

use common::{PACKET_TEST_OBJECTS, assert_packets_match_single_rays, image_bits};
use glam::{DVec3, Vec3};
use illum::render::{Mode, Settings, render};
use illum::rng::Rng;
use illum::sampler::SamplerKind;
use illum::scene::parse_scene;
use illum::world::World;
use std::path::Path;

/// The world of `toml` and the settings of its `[render]` table.
fn world(toml: &str) -> (World, Settings) {
    let scene = parse_scene(toml, Path::new("test.toml")).expect("scene parses");
    let settings = Settings::of(&scene.render);
    (World::build(&scene).expect("scene builds"), settings)
}

/// `settings` on the independent sampler, for the tests that recompute a
/// pixel's jitter from its counter-based stream, `Rng::new(seed, pixel, s)`.
fn independent(settings: Settings) -> Settings {
    Settings {
        sampler: SamplerKind::Independent,
        ..settings
    }
}

/// A unit sphere under one directional light, 256×256: every pixel whose
/// sample ray hits the sphere must equal the closed form
/// L = kd/π · E · max(n·l, 0), computed here in f64 for the very ray the
/// renderer traced (its jitter is a pure function of seed, pixel and sample).
#[test]
fn lambert_sphere_matches_the_closed_form_pixel_by_pixel() {
    let (w, settings) = world(
        r#"
        [render]
        width = 256
        height = 256
        spp = 1
        [camera]
        eye = [0, 0, 4]
        target = [0, 0, 0]
        fov = 35
        [materials.matte]
        kd = [0.8, 0.6, 0.4]
        [[objects]]
        shape = "sphere"
        radius = 1
        material = "matte"
        [[lights]]
        type = "directional"
        direction = [-1, -1, -1]
        irradiance = [2, 2, 2]
        "#,
    );
    let image = render(&w, &independent(settings), Mode::Local, &|| {}).image;
    let kd = DVec3::new(0.8, 0.6, 0.4);
    let l = DVec3::new(1.0, 1.0, 1.0).normalize();
    let eye = DVec3::new(0.0, 0.0, 4.0);
    let (mut checked, mut near_terminator) = (0, 0);
    for y in 0..256u32 {
        for x in 0..256u32 {
            let mut rng = Rng::new(0, (y * 256 + x) as u64, 0);
            let (jx, jy) = rng.next_2d();
            let d = w
                .camera()
                .direction(x as f32 + jx, y as f32 + jy)
                .as_dvec3();
            // Ray/unit-sphere in f64: |eye + t d|² = 1, with a = d·d: the f32
            // direction is unit only to ~1e-7, which near the silhouette moves
            // the hit by ~1e-7/√disc.
            let a = d.length_squared();
            let b = eye.dot(d) / a;
            let disc = b * b - (eye.length_squared() - 1.0) / a;
            let got = image.get(x, y).as_dvec3();
            if disc < 1e-3 {
                continue; // off the sphere or within a hair of its silhouette
            }
            let n = eye + d * (-b - disc.sqrt());
            let cos = n.dot(l).max(0.0);
            let expect = kd / std::f64::consts::PI * 2.0 * cos;
            if cos >= 0.01 {
                // f32 rays carry an absolute error of ~1e-6 in n·l: under 1e-4 relative here.
                let rel = ((got - expect).abs() / expect).max_element();
                assert!(rel < 1e-4, "pixel ({x}, {y}): {got} vs {expect} ({rel:e})");
                checked += 1;
            } else {
                // Near the terminator, the same absolute error bound.
                let abs = (got - expect).abs().max_element();
                assert!(
                    abs < 1e-4 * 0.8 * 2.0 / std::f64::consts::PI,
                    "pixel ({x}, {y}): {got} vs {expect}"
                );
                near_terminator += 1;
            }
        }
    }
    assert!(checked > 10_000, "only {checked} pixels checked");
    assert!(near_terminator > 0);
}

/// Point, spot, directional and ambient lights on a floor seen from above,
/// one pixel at a time against MODEL.md's formulas (classic reading).
#[test]
fn classic_model_on_a_floor_matches_the_formula() {
    let (w, settings) = world(
        r#"
        model = "classic"
        [render]
        width = 64
        height = 64
        spp = 1
        [camera]
        eye = [0, 5, 0]
        target = [0, 0, 0]
        up = [0, 0, -1]
        fov = 60
        [materials.floor]
        kd = [0.5, 0.5, 0.5]
        ks = [0.25, 0.25, 0.25]
        shininess = 8
        ka = [0.2, 0.2, 0.2]
        [[objects]]
        shape = "rectangle"
        material = "floor"
        transform = { scale = 10, rotate = { axis = [1, 0, 0], angle = -90 } }
        [[lights]]
        type = "point"
        position = [1, 2, 0]
        intensity = [3, 3, 3]
        attenuation = [1, 0.5, 0.25]
        [[lights]]
        type = "spot"
        position = [0, 3, 0]
        direction = [0, -1, 0]
        intensity = [2, 2, 2]
        cutoff = 40
        exponent = 4
        [[lights]]
        type = "directional"
        direction = [0, -1, -1]
        irradiance = [0.5, 0.5, 0.5]
        [[lights]]
        type = "ambient"
        intensity = [0.1, 0.1, 0.1]
        "#,
    );
    let image = render(&w, &independent(settings), Mode::Local, &|| {}).image;
    let eye = Vec3::new(0.0, 5.0, 0.0);
    let n = Vec3::Y;
    let (kd, ks, ka, alpha) = (0.5f32, 0.25f32, 0.2f32, 8.0f32);
    let phong = |p: Vec3, l: Vec3, i: f32| {
        let cos = l.dot(n);
        if cos <= 0.0 {
            return 0.0;
        }
        let v = (eye - p).normalize();
        let r = 2.0 * cos * n - l;
        kd * i * cos + ks * i * r.dot(v).max(0.0).powf(alpha)
    };
    for (x, y) in [(32u32, 32u32), (10, 50), (50, 12), (40, 33), (3, 3)] {
        let mut rng = Rng::new(0, (y * 64 + x) as u64, 0);
        let (jx, jy) = rng.next_2d();
        let d = w.camera().direction(x as f32 + jx, y as f32 + jy);
        let p = eye + d * (5.0 / -d.y);
        let mut expect = ka * 0.1;
        // point: A = 1/(1 + 0.5 d + 0.25 d²)
        let to_point = Vec3::new(1.0, 2.0, 0.0) - p;
        let dist = to_point.length();
        expect += phong(
            p,
            to_point / dist,
            3.0 / (1.0 + 0.5 * dist + 0.25 * dist * dist),
        );
        // spot: S = cos^4 φs inside 40°, inverse square
        let to_spot = Vec3::new(0.0, 3.0, 0.0) - p;
        let ds = to_spot.length();
        let cos_phi = (-to_spot / ds).dot(Vec3::NEG_Y);
        if cos_phi >= 40f32.to_radians().cos() {
            expect += phong(p, to_spot / ds, 2.0 * cos_phi.powi(4) / (ds * ds));
        }
        // directional: l = −direction
        expect += phong(p, Vec3::new(0.0, 1.0, 1.0).normalize(), 0.5);
        let got = image.get(x, y).x;
        assert!(
            (got - expect).abs() < 1e-5 * expect.max(1.0),
            "pixel ({x}, {y}): {got} vs {expect}"
        );
    }
}

/// The same scene and seed give the same image, bit for bit, whatever the thread count.
#[test]
fn image_is_bit_identical_for_any_thread_count() {
    let (w, settings) = world(
        r#"
        [render]
        width = 48
        height = 40
        spp = 3
        light_samples = 2
        [camera]
        eye = [0, 1, 4]
        target = [0, 0, 0]
        [materials.lamp]
        kd = [0, 0, 0]
        emission = [5, 5, 5]
        [materials.shiny]
        ks = [0.4, 0.4, 0.4]
        shininess = 20
        [[objects]]
        shape = "rectangle"
        transform = { scale = 3, rotate = { axis = [1, 0, 0], angle = -90 }, translate = [0, -1, 0] }
        [[objects]]
        shape = "sphere"
        material = "shiny"
        [[objects]]
        shape = "rectangle"
        material = "lamp"
        transform = { scale = 0.5, rotate = { axis = [1, 0, 0], angle = 90 }, translate = [0, 2, 0] }
        [[lights]]
        type = "point"
        position = [2, 2, 2]
        intensity = [4, 4, 4]
        "#,
    );
    let run = |threads: usize, mode: Mode| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| render(&w, &settings, mode, &|| {}).image)
    };
    for mode in [Mode::Local, Mode::Global] {
        let one = run(1, mode);
        let two = run(2, mode);
        let five = run(5, mode);
        assert_eq!(image_bits(&one), image_bits(&two), "{mode:?}");
        assert_eq!(image_bits(&one), image_bits(&five), "{mode:?}");
        assert!(one.mean().x > 0.0);
    }
}

/// The local mode traces 8 pixels' rays as packets and shades them 8 at a
/// time (AVX2); one ray at a time (`render_with` over `local_radiance`), and
/// without AVX2 (`World::set_width(Width::Scalar)`: single rays, scalar shading), the
/// image is the same, bit for bit: every kind of light, both readings, a
/// specular sphere, a mesh, an area light, pixels that miss.
#[test]
fn packets_and_single_rays_give_the_same_image() {
    for model in ["physical", "classic"] {
        let (mut w, settings) = world(&format!(
            r#"
            model = "{model}"
            [render]
            width = 61
            height = 37
            spp = 2
            light_samples = 3
            {PACKET_TEST_OBJECTS}
            [[lights]]
            type = "ambient"
            intensity = [0.05, 0.05, 0.05]
            [[lights]]
            type = "point"
            position = [2, 2, 2]
            intensity = [4, 4, 4]
            attenuation = [0.5, 0.2, 0.1]
            [[lights]]
            type = "spot"
            position = [-2, 3, 1]
            target = [0, 0, 0]
            intensity = [6, 5, 4]
            cutoff = 30
            beam_width = 20
            exponent = 5
            [[lights]]
            type = "directional"
            direction = [0.3, -1, -0.2]
            irradiance = [0.6, 0.6, 0.7]
            "#
        ));
        let packets = assert_packets_match_single_rays(
            &mut w,
            &settings,
            Mode::Local,
            illum::local::local_radiance,
            model,
        );
        // Not trivial: lit pixels, and pixels that miss everything.
        let lit = packets.image.pixels.iter().filter(|p| p.x > 0.0).count();
        assert!(lit > 1000 && lit < 61 * 37, "{model}: {lit} lit pixels");
    }
}

/// A convex object cannot shadow itself where the model lights it. Gouraud
/// evaluates at vertices shared by faces that turn away from the light, and
/// flat at face centroids: with shadow rays started on the viewer's side of
/// the face (`SpawnSide`), a tessellated sphere renders bit-identically with
/// and without shadows under any light direction. (Started on the light's
/// side, a vertex ray would begin inside the mesh near the terminator and
/// paint a dark sawtooth there.)
#[test]
fn convex_mesh_does_not_shadow_itself_in_gouraud_and_flat_shading() {
    for shading in ["gouraud", "flat"] {
        for direction in [
            "[-1, -0.3, -0.4]",
            "[0.2, 1, -0.1]",
            "[1, 0, 0.05]",
            "[0, 0, 1]",
        ] {
            let toml = format!(
                r#"
                [render]
                width = 96
                height = 96
                spp = 1
                shading = "{shading}"
                [camera]
                eye = [0, 0, 4]
                target = [0, 0, 0]
                fov = 40
                [materials.m]
                kd = [0.6, 0.6, 0.6]
                ks = [0.3, 0.3, 0.3]
                shininess = 20
                [[objects]]
                shape = "sphere"
                tessellate = [8, 16]
                material = "m"
                [[lights]]
                type = "directional"
                direction = {direction}
                irradiance = [3, 3, 3]
                [[lights]]
                type = "point"
                position = [1.5, 1.2, 1.6]
                intensity = [2, 2, 2]
                "#
            );
            let scene = parse_scene(&toml, Path::new("convex.toml")).unwrap();
            let w = World::build(&scene).unwrap();
            let settings = Settings::of(&scene.render);
            let with_shadows = render(&w, &settings, Mode::Local, &|| {}).image;
            let no_shadows = Settings {
                shadows: false,
                ..settings
            };
            let without = render(&w, &no_shadows, Mode::Local, &|| {}).image;
            let differ = with_shadows
                .pixels
                .iter()
                .zip(&without.pixels)
                .filter(|(a, b)| a != b)
                .count();
            assert_eq!(
                differ, 0,
                "{shading}, light {direction}: {differ} pixels self-shadowed"
            );
            assert!(with_shadows.mean().x > 0.01);
        }
    }
}
