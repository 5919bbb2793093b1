//! The global mode against closed forms and against the local mode
//! (MODEL.md, identities 1 and the bounce count).

mod common;

use common::{PACKET_TEST_OBJECTS, image_bits};

use illum::cpu::Width;
use illum::render::{Mode, Rendered, Settings, render, render_global};
use illum::sampler::SamplerKind;
use illum::scene::{Scene, load_scene, parse_scene};
use illum::stats::block_z_test;
use illum::wavefront::{DEFAULT_BATCH_PATHS, Wavefront};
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

/// Renders `world` at `settings` in the global mode by `wavefront` on a
/// pool of `threads` threads.
fn rendered_by(
    world: &World,
    settings: &Settings,
    wavefront: Wavefront,
    threads: usize,
) -> Rendered {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
        .install(|| render_global(world, settings, wavefront, &|| {}))
}

/// Asserts that `got` is `want` bit for bit: image, sample variances, rays
/// counted, samples dropped.
fn assert_same_render(got: &Rendered, want: &Rendered, label: &str) {
    assert_eq!(image_bits(&got.image), image_bits(&want.image), "{label}");
    assert_eq!(
        image_bits(&got.variance),
        image_bits(&want.variance),
        "{label}: variance"
    );
    assert_eq!(got.stats.rays, want.stats.rays, "{label}: rays");
    assert_eq!(
        (got.stats.non_finite_samples, got.stats.first_non_finite),
        (want.stats.non_finite_samples, want.stats.first_non_finite),
        "{label}: dropped samples"
    );
}

/// The scenes of the bit-identity tests, small: the Cornell box (one area
/// light, max_depth 8); the packet test's scene with point, spot and
/// directional lights, a rectangle and a sphere area light and a specular
/// material, no depth limit (Russian roulette from depth 5), pixels that
/// miss; the bunny (an OBJ mesh with vertex normals, a disk area light and a
/// point light, max_depth 5); the many-lights scene (64 point lights, the
/// light sampler's choice of one per vertex, max_depth 8).
fn bit_identity_scenes() -> Vec<(&'static str, Scene)> {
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
    vec![
        ("cornell", cornell),
        ("lights", lights),
        ("bunny", bunny),
        ("many_lights", many),
    ]
}

/// The wavefront's image depends neither on its batch size nor on the
/// thread count: batches of 1 path, of 13 (splitting rows and samples
/// unevenly), of the default 2048 (several samples a batch) and of 10^6
/// (more than a row holds), on 1, 2 or 3 threads, give the same image and
/// sample variances bit for bit, the same rays counted and samples dropped,
/// with both samplers, on [`bit_identity_scenes`].
#[test]
fn the_image_does_not_depend_on_the_batch_size_or_the_thread_count() {
    let width = Width::chosen();
    for (name, mut s) in bit_identity_scenes() {
        for sampler in [SamplerKind::Independent, SamplerKind::Sobol] {
            s.render.sampler = sampler;
            let world = World::build(&s).expect("scene builds");
            let settings = Settings::of(&s.render);
            let wavefront = |batch_paths| Wavefront { batch_paths, width };
            let want = rendered_by(&world, &settings, wavefront(DEFAULT_BATCH_PATHS), 2);
            let lit = want.image.pixels.iter().filter(|p| p.x > 0.0).count();
            assert!(lit > 100, "{name}: {lit} lit pixels");
            for (batch_paths, threads) in
                [(1, 1), (13, 3), (1_000_000, 2), (DEFAULT_BATCH_PATHS, 1)]
            {
                let got = rendered_by(&world, &settings, wavefront(batch_paths), threads);
                let label = format!("{name}, {sampler:?}, batch {batch_paths}, {threads} threads");
                assert_same_render(&got, &want, &label);
            }
        }
    }
}

/// The global mode's image is the same bit for bit at every SIMD width:
/// the wavefront's diffuse BRDF lanes (`wavefront/diffuse.rs`: 1, 8 or 16
/// lanes) crossed with the BVH's traversal (`World::set_width`: single rays
/// throughout at `Scalar`, the camera rays as 8-ray packets with AVX2),
/// against scalar lanes on a scalar BVH, with both samplers, on
/// [`bit_identity_scenes`], at the default batch size and at 13 (batches
/// that leave padding lanes).
#[test]
#[cfg_attr(not(host_avx2), ignore = "needs a CPU with AVX2")]
fn the_image_is_the_same_at_every_simd_width() {
    assert!(illum::cpu::Avx2::detect().is_some(), "no AVX2 on this CPU");
    let widths = Width::supported();
    assert!(widths.len() >= 2, "{widths:?}");
    for (name, mut s) in bit_identity_scenes() {
        for sampler in [SamplerKind::Independent, SamplerKind::Sobol] {
            s.render.sampler = sampler;
            let mut world = World::build(&s).expect("scene builds");
            let settings = Settings::of(&s.render);
            world.set_width(Width::Scalar);
            let scalar = |batch_paths| Wavefront {
                batch_paths,
                width: Width::Scalar,
            };
            let want = rendered_by(&world, &settings, scalar(DEFAULT_BATCH_PATHS), 2);
            for &asked in &widths {
                // The BVH's widest traversal may be narrower than the CPU.
                let bvh_width = world.set_width(asked);
                for &lanes in &widths {
                    for batch_paths in [DEFAULT_BATCH_PATHS, 13] {
                        let reference = (Width::Scalar, Width::Scalar, DEFAULT_BATCH_PATHS);
                        if (asked, lanes, batch_paths) == reference {
                            continue;
                        }
                        let wavefront = Wavefront {
                            batch_paths,
                            width: lanes,
                        };
                        let got = rendered_by(&world, &settings, wavefront, 2);
                        let label = format!(
                            "{name}, {sampler:?}, BVH {}, lanes {}, batch {batch_paths}",
                            bvh_width.name(),
                            lanes.name()
                        );
                        assert_same_render(&got, &want, &label);
                    }
                }
            }
        }
    }
}

/// Renders `scene` with `illum render --mode global` at 20×15, 3 spp, with
/// the environment `env` and the extra arguments `args`, into `dir/name`;
/// returns the EXR's bytes and the stderr.
fn illum_render(
    dir: &Path,
    name: &str,
    scene: &str,
    env: &[(&str, &str)],
    args: &[&str],
) -> (Vec<u8>, String) {
    let out = dir.join(name);
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_illum"));
    command.args(["render", scene, "--mode", "global"]);
    command.args(["--width", "20", "--height", "15", "--spp", "3"]);
    command.args(args).arg("-o").arg(&out);
    for var in ["ILLUM_SIMD", "ILLUM_BATCH_PATHS", "ILLUM_LIGHT_SAMPLER"] {
        command.env_remove(var);
    }
    command.envs(env.iter().copied());
    let output = command.output().expect("illum runs");
    assert!(output.status.success(), "{output:?}");
    (
        std::fs::read(&out).expect("image written"),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// Under every light sampler `ILLUM_LIGHT_SAMPLER` can pick (read once a
/// process, so each strategy is its own `illum render`), for `bvh`,
/// `power`, `uniform` and the every-light estimator `all`: the scalar lanes
/// and BVH with batches of 13 paths on 3 threads (`ILLUM_SIMD=scalar`,
/// `ILLUM_BATCH_PATHS=13`, `--threads 3`) and batches of one path on one
/// thread write the EXR of the default run (the CPU's widest width, 2048
/// paths a batch, every core) byte for byte, on the bunny (a disk area
/// light and a point light: delta and area lights in one choice, and under
/// `all` both) and the many-lights scene (64 point lights), while the
/// strategies' images differ (each is its own estimator).
#[test]
fn the_image_is_the_same_at_every_width_and_batch_size_under_every_light_sampler() {
    let dir = common::temp_dir("global_mode", "light_samplers");
    for scene in ["tests/scenes/bunny.toml", "scenes/many_lights.toml"] {
        let mut images = Vec::new();
        for strategy in ["bvh", "power", "uniform", "all"] {
            let sampler = ("ILLUM_LIGHT_SAMPLER", strategy);
            let render = |name: &str, env: &[(&str, &str)], args: &[&str]| {
                let (exr, stderr) = illum_render(&dir, name, scene, env, args);
                assert!(!stderr.contains("warning: ILLUM_"), "{stderr}");
                exr
            };
            let default = render("default.exr", &[sampler], &[]);
            let scalar = render(
                "scalar.exr",
                &[
                    sampler,
                    ("ILLUM_SIMD", "scalar"),
                    ("ILLUM_BATCH_PATHS", "13"),
                ],
                &["--threads", "3"],
            );
            let single = render(
                "single.exr",
                &[sampler, ("ILLUM_BATCH_PATHS", "1")],
                &["--threads", "1"],
            );
            assert!(scalar == default, "{scene}, {strategy}: scalar, batch 13");
            assert!(single == default, "{scene}, {strategy}: batch 1");
            images.push(default);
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

/// `ILLUM_BATCH_PATHS` takes a positive number of paths; anything else is
/// refused with a warning naming the default, and the default renders (the
/// same EXR byte for byte as without the variable).
#[test]
fn an_unknown_batch_size_warns_and_renders_with_the_default() {
    let dir = common::temp_dir("global_mode", "batch_paths");
    let scene = "scenes/cornell.toml";
    let (default, _) = illum_render(&dir, "default.exr", scene, &[], &[]);
    let (zero, warning) = illum_render(&dir, "zero.exr", scene, &[("ILLUM_BATCH_PATHS", "0")], &[]);
    assert!(zero == default, "the EXRs differ");
    assert!(
        warning.contains(&format!(
            "warning: ILLUM_BATCH_PATHS=\"0\" is not a positive number of paths; using {DEFAULT_BATCH_PATHS}"
        )),
        "{warning}"
    );
}
