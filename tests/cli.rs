//! The command line as a user meets it: error messages for bad scenes, exit
//! codes, output files, and determinism across thread counts.

use std::path::Path;
mod common;

use common::illum;

const GOOD: &str = r#"[render]
width = 32
height = 24
spp = 2

[camera]
eye = [0, 0, 4]
target = [0, 0, 0]

[materials.white]
kd = [0.8, 0.8, 0.8]
shininess = 10

[[objects]]
shape = "sphere"
material = "white"

[[lights]]
type = "point"
position = [2, 2, 2]
intensity = [10, 10, 10]
"#;

/// Renders `toml` written to DIR/scene.toml; returns stderr, asserting failure.
fn render_error(dir: &Path, toml: &str) -> String {
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, toml).unwrap();
    let out = dir.join("out.png");
    let o = illum(&[
        "render",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!out.exists(), "no image is written for a bad scene");
    String::from_utf8(o.stderr).unwrap()
}

#[test]
fn scene_errors_name_the_file_the_line_and_the_field() {
    let dir = common::temp_dir("cli", "errors");
    let file = dir.join("scene.toml");
    let f = file.display().to_string();
    let cases: Vec<(String, String)> = vec![
        // An unknown field (line 16: `radiuss`).
        (
            GOOD.replace("shape = \"sphere\"", "shape = \"sphere\"\nradiuss = 2"),
            format!("{f}:16: objects[0].radiuss: unknown field `radiuss`"),
        ),
        // A wrong type.
        (
            GOOD.replace("spp = 2", "spp = \"many\""),
            format!("{f}:4: render.spp: invalid type: string \"many\""),
        ),
        // A negative shininess.
        (
            GOOD.replace("shininess = 10", "shininess = -1"),
            format!("{f}:12: materials.white.shininess: must be ≥ 0, got -1"),
        ),
        // A zero-length direction.
        (
            GOOD.replace(
                "type = \"point\"\nposition = [2, 2, 2]",
                "type = \"directional\"\ndirection = [0, 0, 0]",
            )
            .replace("intensity = [10, 10, 10]", "irradiance = [1, 1, 1]"),
            format!("{f}:20: lights[0].direction: must not be zero-length, got [0, 0, 0]"),
        ),
        // A missing mesh file.
        (
            GOOD.replace(
                "shape = \"sphere\"",
                "shape = \"mesh\"\nfile = \"meshes/nothere.obj\"",
            ),
            format!(
                "{f}:16: objects[0].file: mesh file not found: {}",
                dir.join("meshes/nothere.obj").display()
            ),
        ),
        // A non-uniform scale on an analytic sphere.
        (
            GOOD.replace(
                "material = \"white\"\n\n[[lights]]",
                "material = \"white\"\ntransform = { scale = [1, 2, 1] }\n\n[[lights]]",
            ),
            format!(
                "{f}:17: objects[0].transform: non-uniform scale or shear on an analytic sphere"
            ),
        ),
    ];
    for (toml, expect) in cases {
        let stderr = render_error(&dir, &toml);
        assert!(
            stderr.starts_with(&format!("error: {expect}")),
            "expected `{expect}`, got `{stderr}`"
        );
    }
}

#[test]
fn bad_command_lines_are_refused_with_a_message() {
    let dir = common::temp_dir("cli", "flags");
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, GOOD).unwrap();
    let s = scene.to_str().unwrap();
    let out = dir.join("x.png");
    let o = illum(&["render", s, "-o", out.to_str().unwrap(), "--spp", "0"]);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim(),
        "error: --spp: must be ≥ 1, got 0"
    );
    let o = illum(&["render", s, "-o", out.to_str().unwrap(), "--max-depth", "0"]);
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim(),
        "error: --max-depth: must be -1 (no limit) or ≥ 1, got 0"
    );
    let o = illum(&["render", s, "-o", dir.join("x.jpg").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("x.jpg"));
    let o = illum(&[
        "render",
        s,
        "-o",
        out.to_str().unwrap(),
        "--tonemap",
        "sepia",
    ]);
    assert_eq!(o.status.code(), Some(2), "clap refuses an unknown value");
    let o = illum(&[
        "render",
        dir.join("none.toml").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("none.toml"));
    assert!(!out.exists());
}

#[test]
fn threads_1_and_2_give_byte_identical_exr_files() {
    let dir = common::temp_dir("cli", "threads");
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, GOOD).unwrap();
    for mode in ["local", "global"] {
        let mut files = Vec::new();
        for threads in ["1", "2"] {
            let out = dir.join(format!("{mode}-{threads}.exr"));
            let o = illum(&[
                "render",
                scene.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
                "--mode",
                mode,
                "--threads",
                threads,
            ]);
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            let stdout = String::from_utf8_lossy(&o.stdout);
            // The closing line: time, rays, Mrays/s, the output path.
            assert!(
                stdout.contains(" rays, ") && stdout.contains("Mrays/s -> "),
                "{stdout}"
            );
            assert!(
                stdout.trim_end().ends_with(out.to_str().unwrap()),
                "{stdout}"
            );
            files.push(std::fs::read(&out).unwrap());
        }
        assert_eq!(
            files[0], files[1],
            "{mode}: --threads 1 and --threads 2 differ"
        );
        // No temporary file is left beside the output.
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains("tmp"))
            .collect();
        assert!(leftovers.is_empty());
    }
}

/// Issue #13: without `--sampler` a render uses Sobol; `--sampler
/// independent` still gives the independent sampler's image, the library's
/// `SamplerKind::Independent` (the counter-based stream: `sampler.rs` tests
/// it is `Rng`'s), bit for bit, and the two differ. In both modes: the local
/// mode draws the jitter only, the global mode many numbers per sample.
#[test]
fn the_default_sampler_is_sobol_and_independent_is_still_there() {
    use illum::render::{Mode, Settings, render};
    use illum::sampler::SamplerKind;
    let dir = common::temp_dir("cli", "sampler");
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, GOOD).unwrap();
    let parsed = illum::scene::load_scene(&scene).unwrap();
    let world = illum::world::World::build(&parsed).unwrap();
    for (mode, name) in [(Mode::Local, "local"), (Mode::Global, "global")] {
        let cli = |sampler: &str, extra: &[&str]| {
            let out = dir.join(format!("{name}-{sampler}.exr"));
            let mut args = vec![
                "render",
                scene.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
                "--mode",
                name,
            ];
            args.extend_from_slice(extra);
            let o = illum(&args);
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            common::image_bits(&illum::image::read_exr(&out).unwrap())
        };
        let library = |sampler: SamplerKind| {
            let settings = Settings {
                sampler,
                ..Settings::of(&parsed.render)
            };
            common::image_bits(&render(&world, &settings, mode, &|| {}).image)
        };
        let default = cli("default", &[]);
        let independent = cli("independent", &["--sampler", "independent"]);
        assert_eq!(default, cli("sobol", &["--sampler", "sobol"]), "{name}");
        assert_eq!(default, library(SamplerKind::Sobol), "{name}");
        assert_eq!(independent, library(SamplerKind::Independent), "{name}");
        assert_ne!(default, independent, "{name}: the samplers gave one image");
    }
}

#[test]
fn info_describes_the_scene() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = illum(&["info", root.join("scenes/cornell.toml").to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    // mi.cornell_box(): 6 rectangles (2 triangles each) and 2 cubes (12 each).
    assert!(
        stdout.contains("primitives  36 triangles in 8 meshes, 0 spheres, 0 disks"),
        "{stdout}"
    );
    assert!(stdout.contains("(+ 1 area lights)"), "{stdout}");
    assert!(
        stdout.contains("bvh ") && stdout.contains(" nodes, depth "),
        "{stdout}"
    );
}

#[test]
fn render_makes_the_output_folder() {
    let dir = common::temp_dir("cli", "folder");
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, GOOD).unwrap();
    let out = dir.join("new/deeper/image.png");
    let o = illum(&[
        "render",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.metadata().unwrap().len() > 0);
}

/// The lecture's scene (classic model) in the global mode: its brass
/// (kd + ks = 1.7725 in red) and polished silver (1.0514) are read
/// physically scaled, one warning line each with the factor; with
/// `--keep-coefficients` the warning says the global image may diverge.
/// `illum compare --exposure nan` is refused.
#[test]
fn energy_creating_materials_are_named_with_their_factor() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = common::temp_dir("cli", "energy");
    let scene = root.join("scenes/lecture.toml");
    let out = dir.join("g.exr");
    let base = [
        "render",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--mode",
        "global",
        "--width",
        "8",
        "--height",
        "8",
        "--spp",
        "1",
    ];
    let o = illum(&base);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("warning: material `brass` has kd + ks = 1.7725 > 1 in a channel: the physical reading scales its kd and ks by 0.5642"),
        "{stderr}"
    );
    assert!(
        stderr.contains("warning: material `silver` has kd + ks = 1.0514 > 1"),
        "{stderr}"
    );
    let o = illum(&[&base[..], &["--keep-coefficients"]].concat());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("`brass` has kd + ks = 1.7725 > 1 in a channel, kept as the file gives it (--keep-coefficients)"),
        "{stderr}"
    );
    // The local mode of a classic scene keeps the file's numbers: no warning.
    let o = illum(&base[..4]);
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("kd + ks"));

    let o = illum(&[
        "compare",
        scene.to_str().unwrap(),
        "-o",
        dir.join("c").to_str().unwrap(),
        "--exposure",
        "nan",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim(),
        "error: --exposure must be a finite number of stops, got NaN"
    );
}
