//! The global mode against closed forms and against the local mode
//! (MODEL.md, identities 1 and the bounce count).

mod common;

use common::{PACKET_TEST_OBJECTS, assert_packets_match_single_rays, image_bits};

use illum::cpu::Width;
use illum::render::{Mode, Rendered, Settings, render, render_global};
use illum::sampler::SamplerKind;
use illum::scene::{Scene, load_scene, parse_scene};
use illum::stats::block_z_test;
use illum::wavefront::Integrator;
use illum::world::World;
use std::path::Path;

fn scene(toml: &str) -> Scene {
    parse_scene(toml, Path::new("test.toml")).expect("scene parses")
}

/// The render of `scene` on the independent sampler: every check that uses
/// it takes its standard errors from the per-pixel sample variance, which is
/// the variance of a pixel's mean for independent samples only (`sampler.rs`).
fn rendered(scene: &Scene, mode: Mode) -> Rendered {
    let world = World::build(scene).expect("scene builds");
    let settings = Settings {
        sampler: SamplerKind::Independent,
        ..Settings::of(&scene.render)
    };
    render(&world, &settings, mode, &|| {})
}

/// The camera inside a unit sphere (kd, ks = 0) with a point light of
/// intensity π at its centre: the direct light is kd everywhere, each bounce
/// multiplies by kd, so at max_depth d every pixel is Σ_{k=1}^{d−1} kd^k
/// (pbrt-v4's test in Mitsuba's depth convention): 0.5, 0.75, 0.875 … and 1
/// at −1 for kd = 0.5; kd/(1 − kd) = 4 at −1 for kd = 0.8.
fn furnace(kd: f32, max_depth: i32, spp: u32) -> String {
    format!(
        r#"
        [render]
        width = 16
        height = 16
        spp = {spp}
        max_depth = {max_depth}
        [camera]
        eye = [0.1, -0.2, 0.05]
        target = [1, 0.3, 0.2]
        fov = 90
        [materials.wall]
        kd = [{kd}, {kd}, {kd}]
        [[objects]]
        shape = "sphere"
        material = "wall"
        [[lights]]
        type = "point"
        position = [0, 0, 0]
        intensity = [3.14159265358979, 3.14159265358979, 3.14159265358979]
        "#
    )
}

/// Checks every pixel and the image mean of `r` against `expect` within
/// their standard errors. In these furnaces every pixel's estimator has the
/// same distribution (the sphere is symmetric about the light; a diffuse
/// surface ignores where the eye is), so the per-pixel variance is estimated
/// from all pixels' samples together: past the Russian-roulette depth a
/// pixel's 256 samples alone may hold no surviving path, and its own sample
/// variance would then be zero. Per pixel z < 5 (256 pixels: a family-wise
/// level of about 1.5e-4); the mean z < 4; a noiseless image must match to
/// float precision.
fn assert_converges_to(r: &Rendered, spp: u32, expect: f32, what: &str) {
    let n = r.image.pixels.len() as f64;
    let pooled_variance = r.variance.pixels.iter().map(|v| v.x as f64).sum::<f64>() / n;
    let floor = 1e-6 * (expect as f64).max(1.0);
    let pixel_se = (pooled_variance / spp as f64).sqrt().max(floor);
    let mut sum = 0.0f64;
    for p in &r.image.pixels {
        let z = (p.x as f64 - expect as f64) / pixel_se;
        assert!(
            z.abs() < 5.0,
            "{what}: pixel {} vs {expect} (se {pixel_se:e})",
            p.x
        );
        sum += p.x as f64;
    }
    let mean = sum / n;
    let mean_se = (pixel_se / n.sqrt()).max(floor);
    assert!(
        ((mean - expect as f64) / mean_se).abs() < 4.0,
        "{what}: mean {mean} vs {expect} (se {mean_se:e})"
    );
}

#[test]
fn bounce_counting_in_a_diffuse_sphere() {
    for (depth, expect) in [(1, 0.0f32), (2, 0.5), (3, 0.75), (4, 0.875), (6, 0.968_75)] {
        let r = rendered(&scene(&furnace(0.5, depth, 64)), Mode::Global);
        assert_converges_to(&r, 64, expect, &format!("kd 0.5, max_depth {depth}"));
    }
    let r = rendered(&scene(&furnace(0.5, -1, 256)), Mode::Global);
    assert_converges_to(&r, 256, 1.0, "kd 0.5, max_depth -1");
    let r = rendered(&scene(&furnace(0.8, -1, 1024)), Mode::Global);
    assert_converges_to(&r, 1024, 4.0, "kd 0.8, max_depth -1");
}

/// A white furnace: the inside of a closed box of six rectangles, each
/// emitting Le = 1 from its front side, which faces inward; with kd = 1,
/// ks = 0 every path segment adds exactly 1: 6 at max_depth 6. Any material
/// with kd + ks = 1 reflects at most that much (the modified Phong lobe loses
/// energy at grazing angles, never gains it), so its mean radiance never
/// exceeds 6 beyond its standard error.
fn emitting_furnace(kd: f32, ks: f32, alpha: f32, spp: u32) -> String {
    let mut toml = format!(
        r#"
        [render]
        width = 16
        height = 16
        spp = {spp}
        max_depth = 6
        [camera]
        eye = [0.1, -0.2, 0.05]
        target = [1, 0.3, 0.2]
        fov = 90
        [materials.wall]
        kd = [{kd}, {kd}, {kd}]
        ks = [{ks}, {ks}, {ks}]
        shininess = {alpha}
        emission = [1, 1, 1]
        "#
    );
    toml += &common::inward_box_of_rectangles();
    toml
}

#[test]
fn phong_with_kd_plus_ks_one_creates_no_energy() {
    let white = rendered(&scene(&emitting_furnace(1.0, 0.0, 1.0, 64)), Mode::Global);
    assert_converges_to(&white, 64, 6.0, "kd 1");
    for (kd, ks, alpha) in [
        (0.5f32, 0.5f32, 1.0f32),
        (0.2, 0.8, 10.0),
        (0.0, 1.0, 100.0),
        (0.7, 0.3, 1000.0),
    ] {
        let r = rendered(&scene(&emitting_furnace(kd, ks, alpha, 64)), Mode::Global);
        let n = r.image.pixels.len() as f64;
        let mean: f64 = r.image.pixels.iter().map(|p| p.x as f64).sum::<f64>() / n;
        let se = r
            .variance
            .pixels
            .iter()
            .map(|v| v.x as f64 / 64.0)
            .sum::<f64>()
            .sqrt()
            / n;
        assert!(
            mean <= 6.0 + 4.0 * se,
            "kd {kd} ks {ks} α {alpha}: mean {mean} > 6 (se {se})"
        );
        assert!(
            mean > 1.0,
            "kd {kd} ks {ks} α {alpha}: mean {mean}: the emission alone is 1"
        );
    }
}

/// MODEL.md identity 1: local (physical, no ambient, shadows, phong shading)
/// = global with max_depth 2, tested on 8×8 block means with standard errors
/// from both renders' per-pixel variance, at a family-wise level of 1e-3.
fn assert_identity_1(mut scene: Scene, width: u32, height: u32, spp_local: u32, spp_global: u32) {
    scene.render.width = width;
    scene.render.height = height;
    scene.render.max_depth = 2;
    scene
        .lights
        .retain(|l| !matches!(l, illum::scene::Light::Ambient { .. }));
    scene.model = illum::scene::Model::Physical;
    scene.render.shading = illum::scene::Shading::Phong;
    scene.render.shadows = true;
    scene.render.spp = spp_local;
    scene.render.seed = 1;
    let local = rendered(&scene, Mode::Local);
    scene.render.spp = spp_global;
    scene.render.seed = 2;
    let global = rendered(&scene, Mode::Global);
    let cmp = block_z_test(
        &local.image,
        &local.variance,
        spp_local,
        &global.image,
        &global.variance,
        spp_global,
        8,
        1e-3,
        1e-12,
    );
    assert!(cmp.passes(), "{}: {cmp:?}", scene.path.display());
    assert!(
        cmp.relative_bias.abs() < 0.01,
        "{}: {cmp:?}",
        scene.path.display()
    );
}

#[test]
fn identity_1_local_equals_global_depth_2_on_the_cornell_box() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scene = load_scene(&root.join("scenes/cornell.toml")).expect("cornell.toml loads");
    assert_identity_1(scene, 64, 64, 64, 64);
}

#[test]
fn identity_1_with_point_spot_directional_lights_and_specular_materials() {
    let s = scene(
        r#"
        [render]
        spp = 4
        [camera]
        eye = [0, 1.5, 4]
        target = [0, 0, 0]
        fov = 50
        [materials.shiny]
        kd = [0.3, 0.2, 0.1]
        ks = [0.5, 0.5, 0.5]
        shininess = 30
        [materials.glossy]
        kd = [0.1, 0.4, 0.2]
        ks = [0.3, 0.3, 0.3]
        shininess = 5
        [[objects]]
        shape = "rectangle"
        material = "glossy"
        transform = { scale = 3, rotate = { axis = [1, 0, 0], angle = -90 }, translate = [0, -1, 0] }
        [[objects]]
        shape = "sphere"
        radius = 0.8
        material = "shiny"
        [[objects]]
        shape = "cube"
        transform = { scale = 0.3, translate = [1.3, -0.7, 0.5] }
        [[lights]]
        type = "point"
        position = [1.5, 2, 1]
        intensity = [6, 6, 6]
        [[lights]]
        type = "spot"
        position = [-1.5, 2.5, 1]
        target = [0, -1, 0]
        intensity = [10, 8, 6]
        cutoff = 35
        exponent = 5
        [[lights]]
        type = "spot"
        position = [0, 3, -1]
        target = [0, 0, 0]
        intensity = [5, 5, 5]
        cutoff = 30
        beam_width = 20
        [[lights]]
        type = "directional"
        direction = [1, -1, -0.5]
        irradiance = [0.5, 0.5, 0.6]
        [[lights]]
        type = "ambient"
        intensity = [0.2, 0.2, 0.2]
        "#,
    );
    // 512 global spp: the global mode samples one of the four lights per
    // vertex (`light_sampler.rs`), and at 64 spp the noise of its image mean
    // was 0.40 % (bvh, the default; 0.44 % uniform, 0.71 % power), too close
    // to the 1 % bound on the relative bias for the check to mean anything;
    // at 512 spp it is 0.14–0.25 %, the bound 4σ or more away.
    assert_identity_1(s, 64, 64, 16, 512);
}

/// The global mode traces each packet of 8 pixels' camera rays together
/// (`path::path_radiance_packet`) and every later ray one at a time; one
/// path at a time (`render_with` over `path_radiance`), and without AVX2
/// (`World::set_width(Width::Scalar)`: single rays throughout), the image and the rays
/// counted are the same, bit for bit: every kind of light, an area light, a
/// specular sphere, a mesh, pixels that miss, the Sobol sampler.
#[test]
fn camera_ray_packets_and_single_paths_give_the_same_image() {
    for sampler in [SamplerKind::Independent, SamplerKind::Sobol] {
        let mut s = scene(&format!(
            r#"
            [render]
            width = 45
            height = 29
            spp = 3
            max_depth = -1
            {PACKET_TEST_OBJECTS}
            [[lights]]
            type = "point"
            position = [2, 2, 2]
            intensity = [4, 4, 4]
            [[lights]]
            type = "spot"
            position = [-2, 3, 1]
            target = [0, 0, 0]
            intensity = [6, 5, 4]
            cutoff = 30
            exponent = 5
            [[lights]]
            type = "directional"
            direction = [0.3, -1, -0.2]
            irradiance = [0.6, 0.6, 0.7]
            "#
        ));
        s.render.sampler = sampler;
        let mut w = World::build(&s).expect("scene builds");
        let packets = assert_packets_match_single_rays(
            &mut w,
            &Settings::of(&s.render),
            Mode::Global,
            illum::path::path_radiance,
            &format!("{sampler:?}"),
        );
        // Not trivial: lit pixels, and pixels that miss everything.
        let lit = packets.image.pixels.iter().filter(|p| p.x > 0.0).count();
        assert!(lit > 500 && lit < 45 * 29, "{sampler:?}: {lit} lit pixels");
    }
}

/// Renders `scene` in the global mode by `integrator` on a pool of
/// `threads` threads.
fn rendered_by(scene: &Scene, integrator: Integrator, threads: usize) -> Rendered {
    let world = World::build(scene).expect("scene builds");
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
        .install(|| render_global(&world, &Settings::of(&scene.render), integrator, &|| {}))
}

/// The wavefront (`wavefront.rs`) against `path.rs`, one path at a time:
/// the same image and sample variances bit for bit, the same rays counted
/// and samples dropped, for batches of 1, 13 and 2048 paths (a batch
/// narrower than a row, one that splits rows and samples unevenly, several
/// samples a batch) and 1 or 3 threads, with both samplers, on: the Cornell
/// box (one area light, max_depth 8); the packet test's scene with point,
/// spot and directional lights, a rectangle and a sphere area light and a
/// specular material, no depth limit (Russian roulette from depth 5); the
/// bunny (an OBJ mesh with vertex normals, a disk area light and a point
/// light, max_depth 5); the many-lights scene (64 point lights, the light
/// sampler's choice of one per vertex, max_depth 8).
#[test]
fn wavefront_matches_the_path_tracer_bit_for_bit() {
    let mut cornell = load_scene(Path::new("scenes/cornell.toml")).expect("cornell loads");
    (
        cornell.render.width,
        cornell.render.height,
        cornell.render.spp,
    ) = (24, 20, 5);
    let mut lights = scene(&format!(
        r#"
        [render]
        width = 23
        height = 17
        spp = 4
        max_depth = -1
        {PACKET_TEST_OBJECTS}
        [materials.bulb]
        kd = [0, 0, 0]
        emission = [2, 1.5, 1]
        [[objects]]
        shape = "sphere"
        center = [0.8, 1.2, -0.5]
        radius = 0.2
        material = "bulb"
        [[lights]]
        type = "point"
        position = [2, 2, 2]
        intensity = [4, 4, 4]
        [[lights]]
        type = "spot"
        position = [-2, 3, 1]
        target = [0, 0, 0]
        intensity = [6, 5, 4]
        cutoff = 30
        exponent = 5
        [[lights]]
        type = "directional"
        direction = [0.3, -1, -0.2]
        irradiance = [0.6, 0.6, 0.7]
        "#
    ));
    lights.render.rr_depth = 5;
    let mut bunny = load_scene(Path::new("tests/scenes/bunny.toml")).expect("bunny loads");
    (bunny.render.width, bunny.render.height, bunny.render.spp) = (20, 20, 3);
    let mut many = load_scene(Path::new("scenes/many_lights.toml")).expect("many_lights loads");
    (many.render.width, many.render.height, many.render.spp) = (24, 18, 3);
    for (name, mut s) in [
        ("cornell", cornell),
        ("lights", lights),
        ("bunny", bunny),
        ("many_lights", many),
    ] {
        for sampler in [SamplerKind::Independent, SamplerKind::Sobol] {
            s.render.sampler = sampler;
            let path = rendered_by(&s, Integrator::Path, 2);
            let lit = path.image.pixels.iter().filter(|p| p.x > 0.0).count();
            assert!(lit > 100, "{name}: {lit} lit pixels");
            let widths = Width::supported();
            let cases = [
                (1, 1, widths[0]),
                (13, 3, *widths.last().unwrap()),
                (2048, 2, widths[widths.len() / 2]),
            ];
            for (batch_paths, threads, width) in cases {
                let label = format!(
                    "{name}, {sampler:?}, batch {batch_paths}, {threads} threads, {}",
                    width.name()
                );
                let wave = rendered_by(&s, Integrator::Wavefront { batch_paths, width }, threads);
                assert_eq!(image_bits(&wave.image), image_bits(&path.image), "{label}");
                assert_eq!(
                    image_bits(&wave.variance),
                    image_bits(&path.variance),
                    "{label}: variance"
                );
                assert_eq!(wave.stats.rays, path.stats.rays, "{label}: rays");
                assert_eq!(
                    (wave.stats.non_finite_samples, wave.stats.first_non_finite),
                    (path.stats.non_finite_samples, path.stats.first_non_finite),
                    "{label}: dropped samples"
                );
            }
        }
    }
}

/// `ILLUM_INTEGRATOR` picks the global mode's integrator for `illum render`:
/// `wavefront` and `path` (the default) write the same EXR byte for byte,
/// and an unknown name is refused with a warning naming the choices (and
/// renders with `path`).
#[test]
fn illum_integrator_selects_the_integrator_and_warns_on_an_unknown_one() {
    let dir = common::temp_dir("global_mode", "integrator");
    let render = |integrator: Option<&str>, name: &str| {
        let out = dir.join(name);
        let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_illum"));
        command.args(["render", "scenes/cornell.toml", "--mode", "global"]);
        command.args(["--width", "16", "--height", "12", "--spp", "3", "-o"]);
        command.arg(&out);
        command.env_remove("ILLUM_INTEGRATOR");
        if let Some(integrator) = integrator {
            command.env("ILLUM_INTEGRATOR", integrator);
        }
        let output = command.output().expect("illum runs");
        assert!(output.status.success(), "{output:?}");
        (
            std::fs::read(&out).expect("image written"),
            String::from_utf8_lossy(&output.stderr).into_owned(),
        )
    };
    let (default, _) = render(None, "default.exr");
    let (path, _) = render(Some("path"), "path.exr");
    let (wavefront, _) = render(Some("wavefront"), "wavefront.exr");
    let (unknown, warning) = render(Some("stream"), "unknown.exr");
    assert_eq!(path, default);
    assert_eq!(wavefront, default);
    assert_eq!(unknown, default);
    assert!(
        warning.contains(
            "warning: ILLUM_INTEGRATOR=\"stream\" is not one of wavefront, path; using path"
        ),
        "{warning}"
    );
}

/// The wavefront does `path.rs`'s next-event estimation under every light
/// sampler `ILLUM_LIGHT_SAMPLER` can pick (read once a process, so each
/// strategy is its own `illum render`): for `bvh`, `power`, `uniform` and
/// the every-light estimator `all`, `ILLUM_INTEGRATOR=wavefront` writes the
/// EXR of `ILLUM_INTEGRATOR=path` byte for byte, on the bunny (a disk area
/// light and a point light: delta and area lights in one choice, and
/// under `all` both in `path.rs`'s order) and the many-lights scene (64 point
/// lights), while the strategies' images differ (each is its own estimator).
#[test]
fn wavefront_matches_the_path_tracer_under_every_light_sampler() {
    let dir = common::temp_dir("global_mode", "light_samplers");
    let render = |scene: &str, integrator: &str, strategy: &str| {
        let out = dir.join(format!("{integrator}-{strategy}.exr"));
        let output = std::process::Command::new(env!("CARGO_BIN_EXE_illum"))
            .args(["render", scene, "--mode", "global"])
            .args(["--width", "20", "--height", "15", "--spp", "3", "-o"])
            .arg(&out)
            .env("ILLUM_INTEGRATOR", integrator)
            .env("ILLUM_LIGHT_SAMPLER", strategy)
            .output()
            .expect("illum runs");
        assert!(output.status.success(), "{output:?}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!stderr.contains("warning: ILLUM_"), "{stderr}");
        std::fs::read(&out).expect("image written")
    };
    for scene in ["tests/scenes/bunny.toml", "scenes/many_lights.toml"] {
        let mut images = Vec::new();
        for strategy in ["bvh", "power", "uniform", "all"] {
            let path = render(scene, "path", strategy);
            let wavefront = render(scene, "wavefront", strategy);
            assert!(path == wavefront, "{scene}, {strategy}: the EXRs differ");
            images.push(path);
        }
        for i in 0..images.len() {
            for j in i + 1..images.len() {
                assert!(
                    images[i] != images[j],
                    "{scene}: strategies {i} and {j} agree"
                );
            }
        }
    }
}
