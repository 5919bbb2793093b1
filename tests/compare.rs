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

/// Every PNG of a comparison is encoded at one exposure: without
/// `--exposure`, log₂(0.18 / L̄) with L̄ the log-average Rec. 709 luminance
/// of the global image's lit pixels (Reinhard's key value; recomputed here
/// from global.exr), and with it, the given stops. Checked by decoding
/// local.png and global.png against their EXRs encoded at the report's
/// exposure, byte for byte.
#[test]
fn every_png_shares_one_exposure_from_the_global_image_or_the_flag() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for flag in [None, Some("1.5")] {
        let out = common::temp_dir("compare", &format!("exposure_{}", flag.unwrap_or("key")));
        let scene = root.join("scenes/cornell.toml");
        let mut args = vec![
            "compare",
            scene.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--width",
            "16",
            "--height",
            "16",
            "--spp",
            "4",
        ];
        if let Some(e) = flag {
            args.extend(["--exposure", e]);
        }
        let o = common::illum(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap())
                .unwrap();
        let exposure = report["exposure"].as_f64().unwrap() as f32;
        let global = illum::image::read_exr(&out.join("global.exr")).unwrap();
        match flag {
            Some(_) => assert_eq!(exposure, 1.5),
            None => {
                let lit: Vec<f64> = global
                    .pixels
                    .iter()
                    .map(|p| 0.2126 * p.x as f64 + 0.7152 * p.y as f64 + 0.0722 * p.z as f64)
                    .filter(|&l| l > 0.0)
                    .collect();
                let log_average =
                    (lit.iter().map(|l| l.ln()).sum::<f64>() / lit.len() as f64).exp();
                let expected = (0.18 / log_average).log2();
                assert!(
                    (f64::from(exposure) - expected).abs() < 1e-4,
                    "{exposure} vs {expected}"
                );
                assert!(
                    report["exposure_from"]
                        .as_str()
                        .unwrap()
                        .contains("key value"),
                    "{}",
                    report["exposure_from"]
                );
            }
        }
        for name in ["local", "global"] {
            let linear = illum::image::read_exr(&out.join(format!("{name}.exr"))).unwrap();
            let png = ::image::open(out.join(format!("{name}.png")))
                .unwrap()
                .to_rgb8();
            for (p, q) in linear.pixels.iter().zip(png.pixels()) {
                let expected = [p.x, p.y, p.z].map(|c| {
                    illum::image::encode_channel(c, exposure, illum::image::Tonemap::Clamp)
                });
                assert_eq!(q.0, expected, "{name}.png at exposure {exposure}");
            }
        }
    }
}
