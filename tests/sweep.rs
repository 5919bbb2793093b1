//! `illum sweep` as a user runs it: the files it promises, a bias it must
//! find where the answer is known in closed form, its refusal of a reference
//! too noisy for its errors, the reference's depth, the Pareto front and the
//! target error, and its errors on bad input.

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

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn notes(report: &serde_json::Value) -> Vec<String> {
    report["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap().to_string())
        .collect()
}

/// No sweep result is written (a refused sweep writes only its reference).
fn assert_no_results(out: &Path) {
    for f in ["sweep.csv", "sweep.json", "sweep.png"] {
        assert!(!out.join(f).exists(), "a refused sweep wrote {f}");
    }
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
        // The bias is what is left once the noise, from the per-pixel
        // variance, is removed: exact for independent samples only.
        "--sampler",
        "independent",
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

    // The exact reference has no truth.json: its noise is unknown, and the
    // sweep says its figures are unverified instead of refusing.
    assert_eq!(report["reference_check"]["verified"], false);
    let notes = notes(&report);
    assert!(
        notes
            .iter()
            .any(|n| n.starts_with("the reference's own noise is unknown")
                && n.contains("truth.exr has no REF.json")
                && n.contains("unverified")),
        "{notes:?}"
    );
    // The old 4-column Mitsuba CSV is still read; its ratios are by RMSE, said
    // in a note, and unverified.
    assert!(
        notes
            .iter()
            .any(|n| n.starts_with("Mitsuba's CSV has no robust_relmse column")),
        "{notes:?}"
    );
    let equal = report["time_to_mitsuba_error"].as_array().unwrap();
    assert!(!equal.is_empty(), "{report}");
    for e in equal {
        assert_eq!(e["metric"], "rmse", "{e}");
        assert_eq!(e["verified"], false, "{e}");
    }
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("speed to equal RMSE over Mitsuba's")
            && stdout.contains("(unverified: the reference's noise is unknown)"),
        "{stdout}"
    );
    // The robust relMSE is in the CSV, the JSON and the table.
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .contains(",relmse,robust_relmse,flip,"),
        "{csv}"
    );
    assert!(report["points"][0]["robust_relmse"].as_f64().unwrap() > 0.0);
    assert!(stdout.contains(" robust "), "{stdout}");
    // For the local model (bias 0.35 in every pixel, little noise), the
    // robust relMSE at 256 spp is about 0.35² / (2² + 0.01) = 0.0306.
    let local_last = report["points"][3]["robust_relmse"].as_f64().unwrap();
    assert_eq!(report["points"][3]["mode"], "local");
    assert!((local_last - 0.0306).abs() < 0.002, "{local_last}");
    assert_pareto_front(&report);
}

/// `pareto_front` of a real sweep: sorted by time with falling errors, every
/// member one of the renders, none beaten by any render on both counts, and
/// every render left out beaten by a member.
fn assert_pareto_front(report: &serde_json::Value) {
    let key = |p: &serde_json::Value| {
        (
            p["seconds"].as_f64().unwrap(),
            p["robust_relmse"].as_f64().unwrap(),
        )
    };
    let points: Vec<(f64, f64)> = report["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(key)
        .collect();
    let front: Vec<(f64, f64)> = report["pareto_front"]
        .as_array()
        .unwrap()
        .iter()
        .map(key)
        .collect();
    assert!(!front.is_empty());
    for w in front.windows(2) {
        assert!(w[0].0 <= w[1].0 && w[0].1 > w[1].1, "{front:?}");
    }
    let beats = |a: (f64, f64), b: (f64, f64)| a.0 <= b.0 && a.1 <= b.1 && (a.0 < b.0 || a.1 < b.1);
    for f in &front {
        assert!(points.contains(f), "{f:?} is no render");
        assert!(!points.iter().any(|&p| beats(p, *f)), "{f:?} is beaten");
    }
    for p in points.iter().filter(|p| !front.contains(p)) {
        assert!(
            front.iter().any(|&f| beats(f, *p) || f == *p),
            "{p:?} is left out but not beaten"
        );
    }
}

#[test]
fn a_reference_too_noisy_for_the_errors_is_refused_with_both_numbers() {
    let dir = common::temp_dir("sweep", "refused");
    let scene = uniform_box(&dir);
    let out = dir.join("out");
    // A 2-spp reference against 64-spp renders: the renders' errors are the
    // reference's noise.
    let o = illum(&[
        "sweep",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--spp",
        "64",
        "--modes",
        "global",
        "--reference-spp",
        "2",
        // The message names the independent curve by its label.
        "--sampler",
        "independent",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("error: ")
            && e.contains("box.toml: sweep refused: the reference's own noise, RMSE "),
        "{e}"
    );
    assert!(
        e.contains(", is more than a third of the smallest error it is to measure, RMSE ")
            && e.contains(" (global, no depth limit, 64 spp); every error here would be mostly the reference's noise"),
        "{e}"
    );
    assert!(
        e.contains("render a better one: more --reference-spp (it had 2;")
            && e.contains("--reference-depth D")
            && e.contains("Nothing but the reference was written."),
        "{e}"
    );
    // The two numbers: the noise above a third of the error.
    let number_after = |marker: &str| -> f64 {
        let rest = &e[e.find(marker).unwrap() + marker.len()..];
        rest[..rest.find([',', ' ']).unwrap()].parse().unwrap()
    };
    let noise = number_after("own noise, RMSE ");
    let smallest = number_after("to measure, RMSE ");
    assert!(3.0 * noise > smallest, "{noise} {smallest}");
    assert_no_results(&out);
    assert!(out.join("reference.exr").exists() && out.join("reference.json").exists());
}

#[test]
fn a_given_reference_whose_json_declares_more_noise_than_the_errors_is_refused() {
    let dir = common::temp_dir("sweep", "refused-json");
    let scene = uniform_box(&dir);
    let reference = exact_reference(&dir);
    std::fs::write(
        dir.join("truth.json"),
        r#"{"path": "truth.exr", "rendered": true, "spp": 4, "max_depth": -1, "seconds": 0.1, "noise_rmse": 0.5}"#,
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
        "16",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("sweep refused: the reference's own noise, RMSE 5.000e-1, is more than a third of the smallest error it is to measure, RMSE "),
        "{e}"
    );
    assert!(
        e.contains("pass a better --reference (rendered with more spp, or with a depth limit if its paths diverge)"),
        "{e}"
    );
    assert_no_results(&out);
}

#[test]
fn the_reference_is_rendered_at_the_deepest_curves_depth_unless_told() {
    let dir = common::temp_dir("sweep", "depth");
    let scene = uniform_box(&dir);
    let run = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let mut args = vec![
            "sweep",
            scene.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--spp",
            "4",
            "--modes",
            "global",
            "--max-depth",
            "2,3",
            "--reference-spp",
            "64",
        ];
        args.extend_from_slice(extra);
        let o = illum(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        (stderr(&o), read_json(&out.join("reference.json")))
    };
    // The scene says max_depth = -1, the curves 2 and 3: the reference is rendered at 3.
    let (e, info) = run("deepest", &[]);
    assert!(
        e.contains("no --reference: rendering one first (global mode, max_depth 3, 64 spp"),
        "{e}"
    );
    assert_eq!(info["max_depth"], 3);
    let (e, info) = run("told", &["--reference-depth", "-1"]);
    assert!(
        e.contains("no --reference: rendering one first (global mode, no depth limit, 64 spp"),
        "{e}"
    );
    assert_eq!(info["max_depth"], -1);
}

#[test]
fn a_target_error_names_each_curves_cheapest_render_and_the_least_model() {
    let dir = common::temp_dir("sweep", "target");
    let scene = uniform_box(&dir);
    let reference = exact_reference(&dir);
    let mitsuba = dir.join("mitsuba.csv");
    std::fs::write(
        &mitsuba,
        "variant,spp,seconds,error,robust_relmse\nllvm_ad_rgb,4,0.01,0.2,0.01\nllvm_ad_rgb,16,0.03,0.1,0.003\n",
    )
    .unwrap();
    let out = dir.join("out");
    let target = 5e-3;
    let o = illum(&[
        "sweep",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--reference",
        reference.to_str().unwrap(),
        "--spp",
        "4,16,64",
        "--max-depth",
        "6,-1",
        "--target-error",
        "5e-3",
        "--mitsuba-csv",
        mitsuba.to_str().unwrap(),
        // The curves named below are the independent sampler's.
        "--sampler",
        "independent",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = read_json(&out.join("sweep.json"));
    let t = &report["target"];
    assert_eq!(t["metric"], "robust_relmse");
    assert_eq!(t["error"], target);
    let points = report["points"].as_array().unwrap();
    let curves = t["curves"].as_array().unwrap();
    assert_eq!(curves.len(), 3, "{t}");
    // Each curve's cheapest render at or below the target, recomputed.
    for c in curves {
        let fastest = points
            .iter()
            .filter(|p| p["curve"] == c["curve"] && p["robust_relmse"].as_f64().unwrap() <= target)
            .min_by(|a, b| {
                a["seconds"]
                    .as_f64()
                    .unwrap()
                    .total_cmp(&b["seconds"].as_f64().unwrap())
            });
        match fastest {
            Some(p) => assert_eq!(&c["reached"], p, "{c}"),
            None => assert!(c["reached"].is_null(), "{c}"),
        }
    }
    // The local model's bias (robust relMSE 0.03) is above the target; max_depth 6
    // (bias (2 − 1.96875)²/4.01 = 2.4e-4) and the full model get there.
    assert_eq!(curves[0]["curve"], "local");
    assert!(curves[0]["reached"].is_null());
    assert!(
        !curves[1]["reached"].is_null() && !curves[2]["reached"].is_null(),
        "{t}"
    );
    // The least model is the fastest of those, and the full model is the deepest curve.
    let fastest_reached = curves
        .iter()
        .map(|c| &c["reached"])
        .filter(|p| !p.is_null())
        .min_by(|a, b| {
            a["seconds"]
                .as_f64()
                .unwrap()
                .total_cmp(&b["seconds"].as_f64().unwrap())
        })
        .unwrap();
    assert_eq!(&t["cheapest"], fastest_reached);
    assert_eq!(t["full_model_curve"], "global, no depth limit");
    assert_eq!(t["full_model"], curves[2]["reached"]);
    let summary = t["summary"].as_str().unwrap();
    assert!(
        summary.starts_with("robust relMSE ≤ 5.000e-3: local cannot reach it (lowest "),
        "{summary}"
    );
    let cheapest = &t["cheapest"];
    assert!(
        summary.contains(&format!(
            "The least model that reaches it{} {}, {} spp, ",
            if cheapest["curve"] == "global, no depth limit" {
                " is the full model:"
            } else {
                ":"
            },
            cheapest["curve"].as_str().unwrap(),
            cheapest["spp"]
        )),
        "{summary}"
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains(&format!("target: {summary}")), "{stdout}");
    assert!(
        stdout.contains(
            "Pareto front (no render is both faster and closer, robust relMSE), by time:"
        )
    );
    assert_pareto_front(&report);
    // Mitsuba's CSV has the robust column: the ratios are in the robust relMSE.
    let equal = report["time_to_mitsuba_error"].as_array().unwrap();
    assert!(!equal.is_empty(), "{report}");
    assert!(
        equal.iter().all(|e| e["metric"] == "robust_relmse"),
        "{equal:?}"
    );
    assert!(
        stdout.contains("speed to equal robust relMSE over Mitsuba's"),
        "{stdout}"
    );
    assert!(
        !notes(&report)
            .iter()
            .any(|n| n.contains("no robust_relmse column")),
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
    // The deepest of the curves' depths is -1: no depth limit.
    assert!(
        stderr.contains("no --reference: rendering one first (global mode, no depth limit, 32 spp"),
        "{stderr}"
    );
    let reference = illum::image::read_exr(&out.join("reference.exr")).unwrap();
    assert_eq!((reference.width, reference.height), (16, 16));
    let report = read_json(&out.join("sweep.json"));
    assert_eq!(report["reference"]["rendered"], true);
    assert_eq!(report["reference"]["spp"], 32);
    assert_eq!(report["reference"]["max_depth"], -1);
    // Its noise is known, and at most a third of the smallest error.
    let check = &report["reference_check"];
    assert_eq!(check["verified"], true, "{check}");
    assert!(
        3.0 * check["noise_rmse"].as_f64().unwrap() <= check["smallest_rmse"].as_f64().unwrap(),
        "{check}"
    );
    // Two global curves, two spp each; no local curve.
    let points = report["points"].as_array().unwrap();
    assert_eq!(points.len(), 4);
    assert!(points.iter().all(|p| p["mode"] == "global"));
    assert_eq!(points[0]["max_depth"], 2);
    assert_eq!(points[3]["max_depth"], -1);
    // Without --sampler the curves are the default sampler's, Sobol, named so.
    assert!(points.iter().all(|p| p["sampler"] == "sobol"), "{points:?}");
    assert_eq!(points[3]["curve"], "global, no depth limit, sobol");
    // The reference is the independent sampler's (its variance gives its noise
    // exactly): `illum render` at its settings gives it bit for bit, and the
    // Sobol render at those settings differs.
    let render = |sampler: &str| {
        let path = out.join(format!("again-{sampler}.exr"));
        let seed = illum::sweep::reference_seed(0).to_string();
        let o = illum(&[
            "render",
            scene.to_str().unwrap(),
            "-o",
            path.to_str().unwrap(),
            "--mode",
            "global",
            "--spp",
            "32",
            "--max-depth",
            "-1",
            "--seed",
            &seed,
            "--sampler",
            sampler,
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        common::image_bits(&illum::image::read_exr(&path).unwrap())
    };
    let reference = common::image_bits(&reference);
    assert_eq!(render("independent"), reference);
    assert_ne!(render("sobol"), reference);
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
    assert!(run(&["--reference-spp", "1"]).contains(
        "error: --reference-spp must be at least 2 (the reference's noise is measured from the spread of its samples), got 1"
    ));
    assert!(
        run(&["--reference-depth", "0"])
            .contains("error: --reference-depth must be -1 (no limit) or ≥ 1, got 0")
    );
    assert!(
        run(&["--target-error", "-1"])
            .contains("error: --target-error must be a robust relMSE above 0, got -1")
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
        // The notes name the independent curves by their labels.
        "--sampler",
        "independent",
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
