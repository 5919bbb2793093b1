//! `illum compare` as a user runs it: every file it promises, and a
//! best-fit ambient that recovers a value known in closed form.

mod common;

use std::path::Path;

/// In `common::uniform_emitting_box` (Le = 1 inward, kd = ka = 0.5) the
/// indirect light is uniform and known: global = Le/(1 − kd) = 2 (max_depth
/// −1), direct = Le + kd·Le = 1.5, and direct + ka·Ia = global at
/// Ia* = Le·kd/(1 − kd) = 1.
#[test]
fn compare_writes_every_file_and_recovers_the_uniform_ambient() {
    let dir = common::temp_dir("compare", "box");
    let scene = dir.join("box.toml");
    std::fs::write(&scene, common::uniform_emitting_box(64)).unwrap();
    let out = dir.join("out");
    let o = common::illum(&[
        "compare",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--ladder",
        "2,3,-1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "local.exr",
        "local.png",
        "global.exr",
        "global.png",
        "direct.exr",
        "indirect.exr",
        "error.png",
        "compare.png",
        "report.json",
        "report.html",
        "ladder.png",
        "ladder_depth_2.exr",
        "ladder_depth_3.exr",
        "ladder_depth_inf.exr",
    ] {
        let path = out.join(f);
        assert!(
            path.metadata().map(|m| m.len() > 0).unwrap_or(false),
            "{f} missing or empty"
        );
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    for c in 0..3 {
        let ia = report["best_fit_ambient"][c].as_f64().unwrap();
        let se = report["best_fit_ambient_standard_error"][c]
            .as_f64()
            .unwrap();
        assert!(se > 0.0 && se < 0.05, "standard error {se}");
        assert!((ia - 1.0).abs() < 4.0 * se, "Ia* {ia} ± {se}, expected 1");
    }
    // The indirect share: (2 − 1.5)/2 = 25 %, within the noise of a 16×16 image.
    let share = report["indirect_fraction"].as_f64().unwrap();
    assert!((share - 0.25).abs() < 0.02, "indirect fraction {share}");
    // The ladder: depth 2 gives direct light, depth 3 adds one bounce (kd·Le·kd = 0.25),
    // and the image converges to 2.
    let ladder = report["ladder"].as_array().unwrap();
    let mean = |i: usize| ladder[i]["mean_radiance"][0].as_f64().unwrap();
    assert!((mean(0) - 1.5).abs() < 0.02, "depth 2: {}", mean(0));
    assert!((mean(1) - 1.75).abs() < 0.03, "depth 3: {}", mean(1));
    assert!((mean(2) - 2.0).abs() < 0.05, "no limit: {}", mean(2));
    // The page is self-contained: its images are embedded.
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("data:image/png;base64,"));
    assert!(!html.contains("src=\"compare.png\""));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("best-fit ambient Ia*"), "{stdout}");
}

#[test]
fn compare_runs_on_the_cornell_box() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = common::temp_dir("compare", "cornell");
    let o = common::illum(&[
        "compare",
        root.join("scenes/cornell.toml").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--width",
        "64",
        "--height",
        "64",
        "--spp",
        "16",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    // Mitsuba's Cornell box has no ambient light: local = direct, and a fair share of the light is indirect.
    assert_eq!(
        report["local_vs_global"]["rmse"],
        report["direct_vs_global"]["rmse"]
    );
    let share = report["indirect_fraction"].as_f64().unwrap();
    assert!(share > 0.15 && share < 0.4, "indirect fraction {share}");
}
