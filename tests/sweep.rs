//! `illum sweep` as a user runs it: the files it promises, a bias it must
//! find where the answer is known in closed form, and its errors on bad input.

mod common;

use common::illum;
use illum::image::{Image, Tonemap, write_image};
use std::path::{Path, PathBuf};

/// The inside of a closed box of rectangles that emit Le = 1 inward, with
/// kd = ka = 0.5 and an ambient Ia = 0.3. Every pixel's truth is known:
/// global (no depth limit) = Le/(1 − kd) = 2; the local model gives
/// Le + kd·Le + ka·Ia = 1.65, so its bias is 0.35 in every pixel and channel.
fn uniform_box(dir: &Path) -> PathBuf {
    let path = dir.join("box.toml");
    std::fs::write(&path, common::uniform_emitting_box(4)).unwrap();
    path
}

/// The box's exact global image (2 in every pixel and channel), as an EXR.
fn exact_reference(dir: &Path) -> PathBuf {
    let path = dir.join("truth.exr");
    write_image(
        &Image::filled(16, 16, glam::Vec3::splat(2.0)),
        &path,
        0.0,
        Tonemap::Clamp,
    )
    .unwrap();
    path
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn sweep_finds_the_local_models_bias_against_the_exact_answer() {
    let dir = common::temp_dir("sweep", "bias");
    let scene = uniform_box(&dir);
    let reference = exact_reference(&dir);
    let mitsuba = dir.join("mitsuba.csv");
    std::fs::write(
        &mitsuba,
        "variant,spp,seconds,error\nllvm_ad_rgb,4,0.01,0.2\nllvm_ad_rgb,16,0.03,0.1\n",
    )
    .unwrap();
    let out = dir.join("out");
    let o = illum(&[
        "sweep",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--reference",
        reference.to_str().unwrap(),
        "--spp",
        "4,16,...,256",
        "--mitsuba-csv",
        mitsuba.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["sweep.csv", "sweep.json", "sweep.png"] {
        assert!(
            out.join(f).metadata().map(|m| m.len() > 0).unwrap_or(false),
            "{f} missing or empty"
        );
    }
    assert!(
        !out.join("reference.exr").exists(),
        "a reference was given: none is rendered"
    );
    let png = image::open(out.join("sweep.png")).unwrap();
    assert_eq!(
        (png.width(), png.height()),
        (illum::plot::CHART_WIDTH, illum::plot::CHART_HEIGHT)
    );

    let report = read_json(&out.join("sweep.json"));
    // Two curves (local; global at the scene's depth) × 4 spp = 8 rows.
    assert_eq!(report["points"].as_array().unwrap().len(), 8);
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 9, "{csv}");
    assert!(
        csv.starts_with("mode,max_depth,sampler,spp,seconds,rays,"),
        "{csv}"
    );
    assert_eq!(report["mitsuba"].as_array().unwrap().len(), 2);

    let curve = |mode: &str| {
        report["curves"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["mode"] == mode)
            .unwrap()
            .clone()
    };
    // Local: the bias 0.35, to within what 256 spp of noise leaves (the
    // noise itself is about 0.03/√spp here, removed by the variance).
    let local = curve("local");
    let bias = local["bias_rmse"].as_f64().unwrap();
    assert!(
        (bias - 0.35).abs() < 0.01,
        "local bias {bias}, expected 0.35"
    );
    // The global mode is unbiased: what is left is a little noise.
    let global = curve("global");
    let gbias = global["bias_rmse"].as_f64().unwrap();
    assert!(gbias < 0.02, "global bias {gbias}");
    assert!(global["last_rmse"].as_f64().unwrap() < 0.35, "{global}");
    // And the report says when the global mode beats the local model's best.
    assert_eq!(
        report["global_beats_local"].as_array().unwrap().len(),
        1,
        "{report}"
    );
}

#[test]
fn sweep_without_a_reference_renders_one_and_says_so() {
    let dir = common::temp_dir("sweep", "own");
    let scene = uniform_box(&dir);
    let out = dir.join("out");
    let o = illum(&[
        "sweep",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--spp",
        "1,2",
        "--modes",
        "global",
        "--max-depth",
        "2,-1",
        "--reference-spp",
        "32",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("no --reference: rendering one first (global mode, no depth limit, 32 spp"),
        "{stderr}"
    );
    let reference = illum::image::read_exr(&out.join("reference.exr")).unwrap();
    assert_eq!((reference.width, reference.height), (16, 16));
    let report = read_json(&out.join("sweep.json"));
    assert_eq!(report["reference"]["rendered"], true);
    assert_eq!(report["reference"]["spp"], 32);
    // Two global curves, two spp each; no local curve.
    let points = report["points"].as_array().unwrap();
    assert_eq!(points.len(), 4);
    assert!(points.iter().all(|p| p["mode"] == "global"));
    assert_eq!(points[0]["max_depth"], 2);
    assert_eq!(points[3]["max_depth"], -1);
}

#[test]
fn a_reference_of_another_size_is_an_error_that_says_both_sizes() {
    let dir = common::temp_dir("sweep", "size");
    let scene = uniform_box(&dir);
    let reference = dir.join("small.exr");
    write_image(
        &Image::filled(8, 8, glam::Vec3::ONE),
        &reference,
        0.0,
        Tonemap::Clamp,
    )
    .unwrap();
    let o = illum(&[
        "sweep",
        scene.to_str().unwrap(),
        "-o",
        dir.join("out").to_str().unwrap(),
        "--reference",
        reference.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("small.exr: the reference is 8×8 pixels but the scene renders 16×16; pass --width 8 --height 8"),
        "{stderr}"
    );
}

#[test]
fn bad_sweep_arguments_are_named() {
    let dir = common::temp_dir("sweep", "args");
    let scene = uniform_box(&dir);
    let out = dir.join("out");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "sweep",
            scene.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = illum(&args);
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    assert!(run(&["--spp", "8,4"]).contains("error: --spp: the list must rise: 4 after 8"));
    assert!(
        run(&["--max-depth", "0"])
            .contains("error: --max-depth: each value must be -1 (no limit) or ≥ 1, got 0")
    );
    assert!(
        run(&["--time-budget", "0"])
            .contains("error: --time-budget must be a number of seconds above 0, got 0")
    );
    let missing = run(&["--reference", dir.join("none.exr").to_str().unwrap()]);
    assert!(
        missing.contains("cannot read") && missing.contains("none.exr"),
        "{missing}"
    );
    let csv = dir.join("m.csv");
    std::fs::write(&csv, "variant,spp,seconds,error\nllvm,4,0.1\n").unwrap();
    assert!(
        run(&["--mitsuba-csv", csv.to_str().unwrap()])
            .contains("m.csv:2: expected 4 fields, got 3")
    );
}

#[test]
fn a_spent_time_budget_skips_the_larger_spp_and_says_so() {
    let dir = common::temp_dir("sweep", "budget");
    let scene = uniform_box(&dir);
    let reference = exact_reference(&dir);
    let out = dir.join("out");
    let o = illum(&[
        "sweep",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--reference",
        reference.to_str().unwrap(),
        "--spp",
        "1,2,4",
        "--time-budget",
        "1e-9",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = read_json(&out.join("sweep.json"));
    // Any render outlasts a nanosecond: each curve keeps its first spp only.
    let points = report["points"].as_array().unwrap();
    assert_eq!(points.len(), 2, "{points:?}");
    assert!(points.iter().all(|p| p["spp"] == 1));
    let notes: Vec<&str> = report["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert!(
        notes.iter().any(
            |n| n.starts_with("local: the time budget (0.000000001 s) was spent")
                && n.ends_with("skipped spp [2, 4]")
        ),
        "{notes:?}"
    );
    assert!(
        String::from_utf8_lossy(&o.stdout)
            .contains("note: global, no depth limit: the time budget")
    );
}
