//! Scene pieces and helpers shared by the integration tests (each test file
//! uses some of them).
#![allow(dead_code)]

use illum::intersect::Ray;
use illum::render::{Mode, Rendered, Settings, render, render_with};
use illum::sampler::Sampler;
use illum::scene::Rgb;
use illum::world::World;
use std::path::PathBuf;
use std::process::{Command, Output};

/// An image's pixels as bits, for bit-for-bit comparisons.
pub fn image_bits(img: &illum::image::Image) -> Vec<u32> {
    img.pixels
        .iter()
        .flat_map(|p| p.to_array().map(f32::to_bits))
        .collect()
}

/// The camera, materials and objects of the tests that hold packets to one
/// ray at a time (`local_model`, `global_mode`): a floor, a specular sphere
/// (analytic), a specular cube (a mesh), an emitting rectangle (an area
/// light), and pixels that miss them all. Each test adds its `[render]` and
/// its lights.
pub const PACKET_TEST_OBJECTS: &str = r#"
[camera]
eye = [0, 1.5, 5]
target = [0, 0, 0]
[materials.lamp]
kd = [0, 0, 0]
emission = [3, 3, 3]
[materials.shiny]
kd = [0.3, 0.5, 0.2]
ks = [0.5, 0.4, 0.4]
shininess = 40
[[objects]]
shape = "rectangle"
transform = { scale = 3, rotate = { axis = [1, 0, 0], angle = -90 }, translate = [0, -1, 0] }
[[objects]]
shape = "sphere"
material = "shiny"
[[objects]]
shape = "cube"
material = "shiny"
transform = { scale = 0.4, translate = [1.6, -0.6, 0.5] }
[[objects]]
shape = "rectangle"
material = "lamp"
transform = { scale = 0.4, rotate = { axis = [1, 0, 0], angle = 90 }, translate = [-1, 2, 0] }
"#;

/// Renders `w` at `settings` in `mode` three ways: with packets (`render`, AVX2 where
/// the process's width allows it), one camera ray at a time through `single` (the mode's
/// one-ray integrator, via `render_with`), and at `Width::Scalar`; asserts
/// the three images are the same bit for bit and the first two count the
/// same rays. `label` names the case in the messages. Returns the packet
/// render, for the caller's own checks.
pub fn assert_packets_match_single_rays(
    w: &mut World,
    settings: &Settings,
    mode: Mode,
    single: impl Fn(&World, &Settings, &Ray, &mut Sampler, &mut u64) -> Rgb + Sync,
    label: &str,
) -> Rendered {
    // The packets (AVX2) run wherever the process's width allows it: else
    // this would compare the single-ray path with itself.
    assert_eq!(
        w.bvh().width(),
        illum::cpu::Width::chosen().min(illum::cpu::Width::Avx2)
    );
    let packets = render(w, settings, mode, &|| {});
    let one_at_a_time = render_with(w, settings, single, &|| {});
    assert_eq!(
        image_bits(&packets.image),
        image_bits(&one_at_a_time.image),
        "{label}: one at a time"
    );
    assert_eq!(
        packets.stats.rays, one_at_a_time.stats.rays,
        "{label}: rays counted"
    );
    w.set_width(illum::cpu::Width::Scalar);
    let scalar = render(w, settings, mode, &|| {});
    assert_eq!(
        image_bits(&packets.image),
        image_bits(&scalar.image),
        "{label}: without AVX2"
    );
    packets
}

/// Runs the `illum` binary with `args`.
pub fn illum(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_illum"))
        .args(args)
        .output()
        .expect("illum runs")
}

/// A fresh empty folder for one test of one suite.
pub fn temp_dir(suite: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("illum-{suite}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The inside of a closed box of six rectangles that emit Le = 1 inward and
/// reflect with kd = ka = 0.5, under an ambient Ia = 0.3, seen at 16×16 with
/// no depth limit. Every point receives the same radiance from every
/// direction, so the answers are known: global = Le/(1 − kd) = 2, direct =
/// Le + kd·Le = 1.5, local = direct + ka·Ia = 1.65.
pub fn uniform_emitting_box(spp: u32) -> String {
    let mut toml = format!(
        "[render]\nwidth = 16\nheight = 16\nspp = {spp}\nmax_depth = -1\n\
         [camera]\neye = [0.1, -0.2, 0.05]\ntarget = [1, 0.3, 0.2]\nfov = 90\n\
         [materials.wall]\nkd = [0.5, 0.5, 0.5]\nemission = [1, 1, 1]\n\
         [[lights]]\ntype = \"ambient\"\nintensity = [0.3, 0.3, 0.3]\n",
    );
    toml += &inward_box_of_rectangles();
    toml
}

/// `[[objects]]` entries for the closed box [-1, 1]³ built of six
/// rectangles of material `wall`, each with its front (its local +z, where
/// an emitting rectangle emits) facing the box's centre.
pub fn inward_box_of_rectangles() -> String {
    let mut toml = String::new();
    for (axis, angle, translate) in [
        ("[1, 0, 0]", 0, "[0, 0, -1]"),
        ("[1, 0, 0]", 180, "[0, 0, 1]"),
        ("[1, 0, 0]", -90, "[0, -1, 0]"),
        ("[1, 0, 0]", 90, "[0, 1, 0]"),
        ("[0, 1, 0]", 90, "[-1, 0, 0]"),
        ("[0, 1, 0]", -90, "[1, 0, 0]"),
    ] {
        toml += &format!(
            "[[objects]]\nshape = \"rectangle\"\nmaterial = \"wall\"\ntransform = {{ rotate = {{ axis = {axis}, angle = {angle} }}, translate = {translate} }}\n"
        );
    }
    toml
}
