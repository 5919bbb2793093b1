//! Parts and merge (`illum render --samples A..B` / `--part K/N`, `illum
//! merge`): the merged image and variance are the one-process render's bit
//! for bit, for any split; every refusal says why and names the files.

mod common;

use common::{illum, image_bits, temp_dir};
use illum::image::read_exr;
use illum::render::{Mode, Settings, render};
use illum::sampler::SamplerKind;
use illum::scene::load_scene;
use illum::world::World;
use std::path::{Path, PathBuf};
use std::process::Output;

const SIZE: &str = "8";
const SPP: u32 = 1024;

fn cornell() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell.toml")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `illum render SCENE -o OUT` at 8×8, 1024 spp, with `extra` flags; asserts success.
fn render_ok(scene: &Path, out: &Path, extra: &[&str]) {
    let o = render_cli(scene, out, extra);
    assert!(o.status.success(), "{extra:?}: {}", stderr(&o));
}

fn render_cli(scene: &Path, out: &Path, extra: &[&str]) -> Output {
    render_cli_spp(scene, out, SPP, extra)
}

/// `illum render SCENE -o OUT` at 8×8, `spp` spp, with `extra` flags.
fn render_cli_spp(scene: &Path, out: &Path, spp: u32, extra: &[&str]) -> Output {
    let spp = spp.to_string();
    let mut args = vec![
        "render",
        s(scene),
        "-o",
        s(out),
        "--width",
        SIZE,
        "--height",
        SIZE,
        "--spp",
        &spp,
    ];
    args.extend_from_slice(extra);
    illum(&args)
}

fn merge_cli(parts: &[PathBuf], out: &Path) -> Output {
    let mut args = vec!["merge"];
    args.extend(parts.iter().map(|p| s(p)));
    args.extend(["-o", s(out)]);
    illum(&args)
}

/// Asserts that `merge` of `parts` fails with a message containing each of
/// `expected`, and writes nothing.
fn assert_merge_refused(dir: &Path, parts: &[&PathBuf], expected: &[&str]) {
    let out = dir.join("refused.exr");
    let parts: Vec<PathBuf> = parts.iter().map(|p| p.to_path_buf()).collect();
    let o = merge_cli(&parts, &out);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    for e in expected {
        assert!(err.contains(e), "expected {e:?} in: {err}");
    }
    assert!(!out.exists() && !dir.join("refused.var.exr").exists());
}

/// The library's one-process render of the Cornell box at 8×8, 1024 spp.
fn library_render(mode: Mode, sampler: SamplerKind) -> illum::render::Rendered {
    let mut scene = load_scene(&cornell()).unwrap();
    let r = &mut scene.render;
    (r.width, r.height, r.spp, r.sampler) = (8, 8, SPP, sampler);
    let world = World::build(&scene).unwrap();
    render(&world, &Settings::of(&scene.render), mode, &|| {})
}

/// The splits: 1, 2, 7 and 64 equal parts, and four unequal ones.
fn splits() -> Vec<Vec<Vec<String>>> {
    let part = |n: u32| {
        (1..=n)
            .map(|k| vec!["--part".to_string(), format!("{k}/{n}")])
            .collect::<Vec<_>>()
    };
    let unequal = ["0..1", "1..100", "100..1000", "1000..1024"]
        .map(|r| vec!["--samples".to_string(), r.to_string()])
        .to_vec();
    vec![part(1), part(2), part(7), part(64), unequal]
}

/// For each mode and sampler, and each split of the 1024 samples, the merge
/// of the parts (given in reverse order) writes the EXR `illum render`
/// writes, byte for byte, and the library render's image and variance, bit
/// for bit.
#[test]
fn merged_parts_are_the_one_process_render_bit_for_bit() {
    let dir = temp_dir("parts", "bits");
    for mode in ["local", "global"] {
        for sampler in ["independent", "sobol"] {
            let common = ["--mode", mode, "--sampler", sampler];
            let whole = dir.join(format!("{mode}-{sampler}.exr"));
            render_ok(&cornell(), &whole, &common);
            let whole_bytes = std::fs::read(&whole).unwrap();
            let lib = library_render(
                if mode == "local" {
                    Mode::Local
                } else {
                    Mode::Global
                },
                if sampler == "sobol" {
                    SamplerKind::Sobol
                } else {
                    SamplerKind::Independent
                },
            );
            assert!(lib.variance.mean().x > 0.0, "a variance to compare");
            assert_eq!(
                image_bits(&read_exr(&whole).unwrap()),
                image_bits(&lib.image)
            );
            for (n, split) in splits().iter().enumerate() {
                let label = format!("{mode} {sampler} split {n} ({} parts)", split.len());
                let mut parts = Vec::new();
                for (k, flags) in split.iter().enumerate() {
                    let part = dir.join(format!("part-{k}.npz"));
                    let mut extra: Vec<&str> = common.to_vec();
                    extra.extend(flags.iter().map(String::as_str));
                    render_ok(&cornell(), &part, &extra);
                    parts.push(part);
                }
                parts.reverse();
                let merged = dir.join("merged.exr");
                let o = merge_cli(&parts, &merged);
                assert!(o.status.success(), "{label}: {}", stderr(&o));
                assert_eq!(
                    std::fs::read(&merged).unwrap(),
                    whole_bytes,
                    "{label}: image"
                );
                let variance = read_exr(&dir.join("merged.var.exr")).unwrap();
                assert_eq!(
                    image_bits(&variance),
                    image_bits(&lib.variance),
                    "{label}: variance"
                );
                for p in &parts {
                    std::fs::remove_file(p).unwrap();
                }
            }
        }
    }
}

/// A whole render written as a part (`-o X.npz`, no --samples) merges alone
/// into the image; the part file does not depend on --threads; numpy's layout:
/// the header is JSON bytes with the settings and the range.
#[test]
fn a_part_is_the_same_for_any_thread_count_and_reads_back() {
    let dir = temp_dir("parts", "threads");
    let mut files = Vec::new();
    for threads in ["1", "2"] {
        let part = dir.join(format!("t{threads}.npz"));
        render_ok(
            &cornell(),
            &part,
            &[
                "--mode",
                "global",
                "--samples",
                "3..40",
                "--threads",
                threads,
            ],
        );
        files.push(std::fs::read(&part).unwrap());
    }
    assert_eq!(files[0], files[1], "--threads 1 and 2 differ");
    let part = illum::parts::read_part(&dir.join("t1.npz")).unwrap();
    let h = &part.header;
    assert_eq!(h.samples, [3, 40]);
    assert_eq!(
        (h.settings.width, h.settings.height, h.settings.spp),
        (8, 8, SPP)
    );
    // The sampler is the default's, Sobol (issue #13), recorded by name.
    assert_eq!(
        (h.settings.mode.as_str(), h.settings.sampler.as_str()),
        ("global", "sobol")
    );
    assert_eq!(h.format, "illum part");
    assert!(h.scene_hash.starts_with("sha256:") && h.scene_hash.len() == 7 + 64);
    assert_eq!(part.sums.len(), 64);
    // Written back, the same bytes.
    assert_eq!(part.to_npz(), files[0]);

    let whole_part = dir.join("whole.npz");
    render_ok(&cornell(), &whole_part, &[]);
    let (whole, merged) = (dir.join("whole.exr"), dir.join("merged.exr"));
    render_ok(&cornell(), &whole, &[]);
    let o = merge_cli(&[whole_part], &merged);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&merged).unwrap(),
        std::fs::read(&whole).unwrap()
    );
}

/// Renders part `range` (a `--samples` value) of `scene` to DIR/NAME.npz.
fn part(dir: &Path, scene: &Path, name: &str, range: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join(format!("{name}.npz"));
    let mut flags = vec!["--samples", range];
    flags.extend_from_slice(extra);
    render_ok(scene, &out, &flags);
    out
}

#[test]
fn merge_refuses_overlaps_gaps_and_missing_ends() {
    let dir = temp_dir("parts", "tiling");
    let c = cornell();
    let a = part(&dir, &c, "a", "0..600", &[]);
    let b = part(&dir, &c, "b", "500..1024", &[]);
    let d = part(&dir, &c, "d", "700..1024", &[]);
    let e = part(&dir, &c, "e", "0..1000", &[]);
    let f = part(&dir, &c, "f", "100..1024", &[]);
    let name = |p: &PathBuf| p.display().to_string();
    assert_merge_refused(
        &dir,
        &[&b, &a],
        &[
            "cannot merge: ",
            &format!(
                "{} (samples 0..600) and {} (samples 500..1024) overlap (samples 500..600 are in both)",
                name(&a),
                name(&b)
            ),
        ],
    );
    assert_merge_refused(
        &dir,
        &[&a, &d],
        &[&format!(
            "cannot merge: samples 600..700 are in no part (a gap between {} (samples 0..600) and {} (samples 700..1024))",
            name(&a),
            name(&d)
        )],
    );
    assert_merge_refused(
        &dir,
        &[&e],
        &[&format!(
            "cannot merge: samples 1000..1024 are in no part (the last, {} (samples 0..1000), ends at 1000; the render has 1024 spp)",
            name(&e)
        )],
    );
    assert_merge_refused(
        &dir,
        &[&f],
        &[&format!(
            "cannot merge: samples 0..100 are in no part (the first, {} (samples 100..1024), starts at 100)",
            name(&f)
        )],
    );
    // The same part twice overlaps itself.
    assert_merge_refused(&dir, &[&a, &a], &["overlap (samples 0..600 are in both)"]);
}

#[test]
fn merge_refuses_parts_of_different_settings() {
    let dir = temp_dir("parts", "settings");
    let c = cornell();
    let a = part(&dir, &c, "a", "0..512", &[]);
    for (name, flags, difference) in [
        ("seed", &["--seed", "7"][..], "seed 0 against 7"),
        (
            "mode",
            &["--mode", "global"][..],
            "mode \"local\" against \"global\"",
        ),
        (
            "sampler",
            &["--sampler", "independent"][..],
            "sampler \"sobol\" against \"independent\"",
        ),
        ("depth", &["--max-depth", "3"][..], "max_depth 8 against 3"),
        (
            "shadows",
            &["--no-shadows"][..],
            "shadows true against false",
        ),
        (
            "keep",
            &["--keep-coefficients"][..],
            "keep_coefficients false against true",
        ),
    ] {
        let b = part(&dir, &c, name, "512..1024", flags);
        assert_merge_refused(
            &dir,
            &[&a, &b],
            &[&format!(
                "cannot merge {} and {}: parts of different settings ({difference})",
                a.display(),
                b.display()
            )],
        );
    }
    // Parts of the independent sampler (as all parts were before Sobol became the
    // default) against a default one: the message says how to match them.
    assert_merge_refused(
        &dir,
        &[&a, &dir.join("sampler.npz")],
        &[
            "); the sampler is sobol unless --sampler says otherwise: render every part with the same --sampler",
        ],
    );
    // The whole render's spp is a setting: 0..512 of 1024 is not 0..512 of 512.
    let out = dir.join("spp.npz");
    let o = render_cli_spp(&c, &out, 512, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_merge_refused(
        &dir,
        &[&a, &out],
        &["parts of different settings (spp 1024 against 512)"],
    );
}

/// The scene's content, not its name: a byte changed in the scene file, in
/// a mesh's OBJ or in its MTL makes another scene; a copy elsewhere is the same.
#[test]
fn merge_refuses_parts_of_different_scenes() {
    let dir = temp_dir("parts", "scenes");
    let toml = std::fs::read_to_string(cornell()).unwrap();
    let (one, two) = (dir.join("one.toml"), dir.join("two.toml"));
    std::fs::write(&one, &toml).unwrap();
    std::fs::write(&two, format!("{toml}\n# changed\n")).unwrap();
    let a = part(&dir, &one, "a", "0..512", &[]);
    let b = part(&dir, &two, "b", "512..1024", &[]);
    assert_merge_refused(
        &dir,
        &[&a, &b],
        &[&format!(
            "cannot merge {} and {}: parts of different scenes (the content of {} and {} differs: sha256:",
            a.display(),
            b.display(),
            one.display(),
            two.display()
        )],
    );
    // A copy of the same bytes under another name is the same scene.
    let copy = dir.join("copy.toml");
    std::fs::write(&copy, &toml).unwrap();
    let c = part(&dir, &copy, "c", "512..1024", &[]);
    let o = merge_cli(&[a, c], &dir.join("ok.exr"));
    assert!(o.status.success(), "{}", stderr(&o));

    // A mesh and its material library.
    let mesh_scene = dir.join("mesh.toml");
    std::fs::write(
        &mesh_scene,
        "[render]\nwidth = 8\nheight = 8\n[camera]\neye = [0, 0, 3]\ntarget = [0, 0, 0]\n\
         [[objects]]\nshape = \"mesh\"\nfile = \"tri.obj\"\n\
         [[lights]]\ntype = \"point\"\nposition = [0, 0, 2]\nintensity = [5, 5, 5]\n",
    )
    .unwrap();
    let obj = "mtllib tri.mtl\nv -1 -1 0\nv 1 -1 0\nv 0 1 0\nusemtl red\nf 1 2 3\n";
    let mtl = "newmtl red\nKd 0.8 0.1 0.1\n";
    let write_mesh = |obj: &str, mtl: &str| {
        std::fs::write(dir.join("tri.obj"), obj).unwrap();
        std::fs::write(dir.join("tri.mtl"), mtl).unwrap();
    };
    write_mesh(obj, mtl);
    let first = part(&dir, &mesh_scene, "m1", "0..512", &[]);
    let header = illum::parts::read_header(&first).unwrap();
    assert_eq!(header.scene_files.len(), 3, "{:?}", header.scene_files);
    for (name, obj, mtl) in [
        ("obj", format!("{obj}# changed\n"), mtl.to_string()),
        ("mtl", obj.to_string(), format!("{mtl}Ks 0.1 0.1 0.1\n")),
    ] {
        write_mesh(&obj, &mtl);
        let second = part(&dir, &mesh_scene, name, "512..1024", &[]);
        assert_merge_refused(&dir, &[&first, &second], &["parts of different scenes"]);
    }
}

#[test]
fn merge_refuses_what_is_not_a_part_file() {
    let dir = temp_dir("parts", "not-parts");
    let good = part(&dir, &cornell(), "good", "0..1024", &[]);
    let text = dir.join("text.npz");
    std::fs::write(&text, "not a zip").unwrap();
    assert_merge_refused(
        &dir,
        &[&good, &text],
        &[&format!(
            "{}: not an illum part file (not an .npz file (a zip archive): ",
            text.display()
        )],
    );
    let exr = dir.join("image.exr");
    render_ok(&cornell(), &exr, &[]);
    assert_merge_refused(
        &dir,
        &[&exr],
        &[&format!(
            "{}: not an illum part file (not an .npz file",
            exr.display()
        )],
    );
    let missing = dir.join("missing.npz");
    assert_merge_refused(
        &dir,
        &[&missing],
        &[&format!("cannot read {}: ", missing.display())],
    );
    // An .npz without the arrays of a part (numpy's own would do the same).
    let other = dir.join("other.npz");
    std::fs::write(
        &other,
        illum::npz::to_npz(&[("x", &illum::npz::Array::bytes(vec![1, 2]))]),
    )
    .unwrap();
    assert_merge_refused(
        &dir,
        &[&other],
        &[&format!(
            "{}: not an illum part file (no array \"header\" in the archive)",
            other.display()
        )],
    );
    // A header that is not a part's JSON.
    let json = dir.join("json.npz");
    std::fs::write(
        &json,
        illum::npz::to_npz(&[(
            "header",
            &illum::npz::Array::bytes(b"{\"format\": 1}".to_vec()),
        )]),
    )
    .unwrap();
    assert_merge_refused(
        &dir,
        &[&json],
        &[&format!(
            "{}: not an illum part file (its header: ",
            json.display()
        )],
    );
    // Sums of the wrong shape for the header's image: a header that says 4 wide.
    let file = std::fs::File::open(&good).unwrap();
    let [header, sum, sum_sq] = illum::npz::read_arrays(file, ["header", "sum", "sum_sq"]).unwrap();
    let text = String::from_utf8(header.data).unwrap();
    assert!(text.contains("\"width\": 8"), "{text}");
    let narrow =
        illum::npz::Array::bytes(text.replace("\"width\": 8", "\"width\": 4").into_bytes());
    let bad_shape = dir.join("shape.npz");
    std::fs::write(
        &bad_shape,
        illum::npz::to_npz(&[("header", &narrow), ("sum", &sum), ("sum_sq", &sum_sq)]),
    )
    .unwrap();
    assert_merge_refused(
        &dir,
        &[&bad_shape],
        &[&format!(
            "{}: array sum is <u8 of shape [8, 8, 3, 2]; the header's 4 × 8 image needs uint64 (<u8) of shape [8, 4, 3, K], K from 1 to 2",
            bad_shape.display()
        )],
    );
}

/// Bad --samples and --part values: each refused, naming the flag and the rule.
#[test]
fn bad_sample_ranges_are_refused() {
    let dir = temp_dir("parts", "flags");
    let out = dir.join("p.npz");
    for (flags, expected) in [
        (
            &["--samples", "5..5"][..],
            "--samples 5..5: the range is empty (A must be below B)",
        ),
        (
            &["--samples", "9..3"][..],
            "--samples 9..3: the range is empty (A must be below B)",
        ),
        (
            &["--samples", "0..1025"][..],
            "--samples 0..1025: B = 1025 is beyond the render's spp 1024 (the samples are 0..1024)",
        ),
        (
            &["--samples", "0-9"][..],
            "--samples expects A..B (sample indices A to B−1, e.g. 0..256), got \"0-9\"",
        ),
        (
            &["--samples", "..9"][..],
            "--samples expects A..B (sample indices A to B−1, e.g. 0..256), got \"..9\"",
        ),
        (
            &["--part", "0/4"][..],
            "--part 0/4: K must be 1 to 4 (parts count from 1)",
        ),
        (
            &["--part", "5/4"][..],
            "--part 5/4: K must be 1 to 4 (parts count from 1)",
        ),
        (&["--part", "1/0"][..], "--part 1/0: N must be at least 1"),
        (
            &["--part", "1/2048"][..],
            "--part 1/2048: 1024 spp split into at most 1024 parts",
        ),
        (
            &["--part", "half"][..],
            "--part expects K/N (the K-th of N parts, from 1, e.g. 1/4), got \"half\"",
        ),
        (
            &["--part", "1/4/2"][..],
            "--part expects K/N (the K-th of N parts, from 1, e.g. 1/4), got \"1/4/2\"",
        ),
    ] {
        let o = render_cli(&cornell(), &out, flags);
        assert_eq!(o.status.code(), Some(1), "{flags:?}: {}", stderr(&o));
        assert_eq!(stderr(&o), format!("error: {expected}\n"), "{flags:?}");
        assert!(!out.exists());
    }
    // A part goes to a .npz only.
    let exr = dir.join("p.exr");
    let o = render_cli(&cornell(), &exr, &["--part", "1/2"]);
    assert_eq!(
        stderr(&o),
        format!(
            "error: {}: --samples and --part write a part file, whose name ends in .npz\n",
            exr.display()
        )
    );
    assert!(!exr.exists());
    // Not both.
    let o = render_cli(&cornell(), &out, &["--part", "1/2", "--samples", "0..9"]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "clap refuses both: {}",
        stderr(&o)
    );
    assert!(stderr(&o).contains("cannot be used with"), "{}", stderr(&o));
}

/// Renders cornell (or `scene`) in the global mode at 8×8, `spp` spp, as two
/// parts, and merges them into DIR/NAME.exr (with NAME.var.exr and NAME.json).
fn merged_reference(dir: &Path, scene: &Path, name: &str, spp: u32) -> PathBuf {
    merged_reference_with(dir, scene, name, spp, &[])
}

/// `merged_reference` with `extra` flags for the parts.
fn merged_reference_with(
    dir: &Path,
    scene: &Path,
    name: &str,
    spp: u32,
    extra: &[&str],
) -> PathBuf {
    let parts: Vec<PathBuf> = ["1/2", "2/2"]
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let out = dir.join(format!("{name}{i}.npz"));
            let mut flags = vec!["--mode", "global", "--part", k];
            flags.extend_from_slice(extra);
            let o = render_cli_spp(scene, &out, spp, &flags);
            assert!(o.status.success(), "{}", stderr(&o));
            out
        })
        .collect();
    let out = dir.join(format!("{name}.exr"));
    let o = merge_cli(&parts, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `illum merge` writes NAME.json with the spp and the noise √(mean(s²)/spp)
/// of NAME.var.exr; `illum sweep --reference NAME.exr` reads both from it,
/// and `illum compare --reference NAME.exr` uses the merged image and its
/// variance as its global side: since a 64-spp merge is the 64-spp render bit
/// for bit (same seed), every figure of the report is the one of the
/// comparison that renders its global image itself, exactly.
#[test]
fn sweep_and_compare_read_a_merged_references_spp_and_noise() {
    let dir = temp_dir("parts", "reference");
    let scene = cornell();
    let reference = merged_reference(&dir, &cornell(), "ref", 64);
    let info = json(&dir.join("ref.json"));
    assert_eq!(info["format"], "illum merged render");
    assert_eq!(info["spp"], 64);
    assert_eq!(info["max_depth"], 8);
    assert_eq!(info["variance"], "ref.var.exr");
    assert_eq!(info["samples"], serde_json::json!([0, 64]));
    assert_eq!(info["parts"], 2);
    // The noise by hand from the variance image: √(Σ s² / (3 · 64 pixels) / 64 spp).
    let var = read_exr(&dir.join("ref.var.exr")).unwrap();
    let sum: f64 = var
        .pixels
        .iter()
        .flat_map(|p| p.to_array())
        .map(f64::from)
        .sum();
    let noise = (sum / (3.0 * 64.0) / 64.0).sqrt();
    let recorded = info["noise_rmse"].as_f64().unwrap();
    // f32 channel sums in the library against f64 here: 1e-6 relative.
    assert!(
        (recorded - noise).abs() <= 1e-6 * noise,
        "{recorded} against {noise}"
    );

    let sweep_dir = dir.join("sweep");
    let o = illum(&[
        "sweep",
        s(&scene),
        "-o",
        s(&sweep_dir),
        "--reference",
        s(&reference),
        "--width",
        SIZE,
        "--height",
        SIZE,
        "--spp",
        "1,2",
        "--modes",
        "local",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = json(&sweep_dir.join("sweep.json"));
    assert_eq!(report["reference"]["spp"], 64);
    assert_eq!(report["reference"]["max_depth"], 8);
    assert_eq!(report["reference"]["noise_rmse"].as_f64(), Some(recorded));
    assert_eq!(report["reference_check"]["verified"], true);
    assert_eq!(
        report["reference_check"]["noise_rmse"].as_f64(),
        Some(recorded)
    );

    let compare = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "compare",
            s(&scene),
            "-o",
            s(out),
            "--width",
            SIZE,
            "--height",
            SIZE,
            "--spp",
            "64",
        ];
        args.extend_from_slice(extra);
        let o = illum(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        json(&out.join("report.json"))
    };
    let rendered = compare(&dir.join("rendered"), &[]);
    let merged = compare(&dir.join("merged"), &["--reference", s(&reference)]);
    for figure in [
        "indirect_fraction",
        "local_vs_global",
        "direct_vs_global",
        "best_fit_ambient",
        "best_fit_ambient_standard_error",
        "best_fit_vs_global",
        "exposure",
    ] {
        assert_eq!(merged[figure], rendered[figure], "{figure}");
    }
    let notes = merged["notes"].to_string();
    assert!(
        notes.contains(&format!(
            "the global image is the merged reference {} (64 spp, seed 0, sobol sampler), not rendered here",
            reference.display()
        )),
        "{notes}"
    );
    assert_eq!(
        std::fs::read(dir.join("merged/global.exr")).unwrap(),
        std::fs::read(dir.join("rendered/global.exr")).unwrap()
    );
    // Under Sobol, the default, the report says that Ia*'s standard error is conservative.
    let sobol_note = "the standard error of Ia* is from the per-pixel sample variance, which for the Sobol sampler is about the independent sampler's: an over-estimate (conservative)";
    assert!(notes.contains(sobol_note), "{notes}");
    assert!(rendered["notes"].to_string().contains(sobol_note));

    // A reference merged from parts of the independent sampler, as every part was
    // before Sobol became the default, is still the global side of the independent
    // comparison, figure for figure, and that report has no such note.
    let independent = ["--sampler", "independent"];
    let old = merged_reference_with(&dir, &cornell(), "old", 64, &independent);
    let rendered = compare(&dir.join("rendered-independent"), &independent);
    let merged = compare(
        &dir.join("merged-independent"),
        &["--sampler", "independent", "--reference", s(&old)],
    );
    for figure in [
        "best_fit_ambient",
        "best_fit_ambient_standard_error",
        "best_fit_vs_global",
    ] {
        assert_eq!(merged[figure], rendered[figure], "independent: {figure}");
    }
    let notes = merged["notes"].to_string();
    assert!(
        notes.contains("(64 spp, seed 0, independent sampler)"),
        "{notes}"
    );
    assert!(!notes.contains(sobol_note), "{notes}");
}

/// A merged reference of another scene's content, or of settings that change
/// its expected image, is refused by sweep and compare with the reason; an
/// EXR without the merge's sidecar is refused by compare.
#[test]
fn a_merged_reference_of_another_scene_or_settings_is_refused() {
    let dir = temp_dir("parts", "reference_refused");
    let scene = cornell();
    let other = dir.join("other.toml");
    let toml = std::fs::read_to_string(cornell()).unwrap();
    std::fs::write(&other, format!("{toml}\n# changed\n")).unwrap();
    let reference = merged_reference(&dir, &other, "other", 16);
    let fails = |args: &[&str]| {
        let o = illum(args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        stderr(&o)
    };
    let sweep = |extra: &[&str]| {
        let out = dir.join("sweep");
        let mut args = vec![
            "sweep",
            s(&scene),
            "-o",
            s(&out),
            "--reference",
            s(&reference),
            "--spp",
            "1,2",
            "--modes",
            "local",
        ];
        args.extend_from_slice(extra);
        fails(&args)
    };
    let e = sweep(&["--width", SIZE, "--height", SIZE]);
    assert!(
        e.contains(&format!(
            "{}: a reference of another scene: it was merged from parts of {} (sha256:",
            reference.display(),
            other.display()
        )) && e.contains(&format!(
            "and the sweep renders {} (sha256:",
            cornell().display()
        )),
        "{e}"
    );
    assert!(!dir.join("sweep/sweep.json").exists());

    // The same scene, other settings.
    let reference = merged_reference(&dir, &cornell(), "same", 16);
    let sweep = |extra: &[&str]| {
        let out = dir.join("sweep2");
        let mut args = vec![
            "sweep",
            s(&scene),
            "-o",
            s(&out),
            "--reference",
            s(&reference),
            "--spp",
            "1,2",
            "--modes",
            "local",
        ];
        args.extend_from_slice(extra);
        fails(&args)
    };
    let e = sweep(&["--width", "16", "--height", "16"]);
    assert!(
        e.contains(&format!(
            "{}: a reference of other settings (width 8 against 16, height 8 against 16: the reference's against what the sweep measures)",
            reference.display()
        )),
        "{e}"
    );
    let e = sweep(&["--width", SIZE, "--height", SIZE, "--reference-depth", "3"]);
    assert!(e.contains("(max_depth 8 against 3: "), "{e}");
    let e = fails(&[
        "compare",
        s(&scene),
        "-o",
        s(&dir.join("cmp")),
        "--width",
        SIZE,
        "--height",
        SIZE,
        "--max-depth",
        "-1",
        "--reference",
        s(&reference),
    ]);
    assert!(
        e.contains("a reference of other settings (max_depth 8 against -1: the reference's against what the comparison measures)"),
        "{e}"
    );
    // An EXR without the sidecar: compare needs its spp and variance.
    let plain = dir.join("plain.exr");
    render_ok(&cornell(), &plain, &["--mode", "global"]);
    let e = fails(&[
        "compare",
        s(&scene),
        "-o",
        s(&dir.join("cmp")),
        "--width",
        SIZE,
        "--height",
        SIZE,
        "--reference",
        s(&plain),
    ]);
    assert!(
        e.contains(&format!(
            "{}: not a merged render: the comparison needs the {} that `illum merge` writes beside it",
            plain.display(),
            dir.join("plain.json").display()
        )),
        "{e}"
    );
}

/// The part file built in memory, as it was before the writer streamed
/// (issue 16), from the module documentation's rule: each channel's words,
/// lowest first, `sum` the i128 and `sum_sq` the 192 bits, each array with
/// the fewest words a channel that hold all its values (the words left out
/// being the sign's extension for `sum`, 0 for `sum_sq`).
fn part_npz_built_in_memory(part: &illum::parts::Part) -> Vec<u8> {
    use std::io::Write;
    use zip::write::SimpleFileOptions;
    let s = &part.header.settings;
    let (h, w) = (s.height as usize, s.width as usize);
    let sum_words: Vec<[u64; 2]> = part
        .sums
        .iter()
        .flat_map(|p| p.sum.map(|v| [v as u64, (v >> 64) as u64]))
        .collect();
    let sum_sq_words: Vec<[u64; 3]> = part
        .sums
        .iter()
        .flat_map(|p| {
            std::array::from_fn::<_, 3, _>(|c| {
                let low = p.sum_sq_low[c];
                [low as u64, (low >> 64) as u64, p.sum_sq_high[c]]
            })
        })
        .collect();
    let k_sum = if part
        .sums
        .iter()
        .all(|p| p.sum.iter().all(|&v| i64::try_from(v).is_ok()))
    {
        1
    } else {
        2
    };
    let k_sq = (1..=3)
        .find(|&k| sum_sq_words.iter().all(|w| w[k..].iter().all(|&x| x == 0)))
        .unwrap();
    let bytes = |words: Vec<&[u64]>| -> Vec<u8> {
        words
            .iter()
            .flat_map(|w| w.iter().flat_map(|x| x.to_le_bytes()))
            .collect()
    };
    let sum = bytes(sum_words.iter().map(|w| &w[..k_sum]).collect());
    let sum_sq = bytes(sum_sq_words.iter().map(|w| &w[..k_sq]).collect());
    let words = |shape: Vec<usize>, data: Vec<u8>| illum::npz::Array {
        descr: "<u8".into(),
        shape,
        data,
    };
    let header = serde_json::to_vec_pretty(&part.header).unwrap();
    let arrays = [
        ("header", illum::npz::Array::bytes(header)),
        ("sum", words(vec![h, w, 3, k_sum], sum)),
        ("sum_sq", words(vec![h, w, 3, k_sq], sum_sq)),
    ];
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for (name, array) in &arrays {
        let options =
            SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
        zip.start_file(format!("{name}.npy"), options).unwrap();
        zip.write_all(&array.to_npy()).unwrap();
    }
    zip.finish().unwrap().into_inner()
}

/// The part file `illum render` streams to disk is byte for byte the one
/// built in memory by the documented rule, in both modes, with `sum` in 2
/// words a channel and `sum_sq` in 1 (the Cornell box's sums of 32 samples);
/// read back and written again, the same bytes.
#[test]
fn a_streamed_part_file_is_the_in_memory_one_of_before() {
    let dir = temp_dir("parts", "streamed");
    for mode in ["local", "global"] {
        let path = part(&dir, &cornell(), mode, "5..37", &["--mode", mode]);
        let file = std::fs::read(&path).unwrap();
        let part = illum::parts::read_part(&path).unwrap();
        assert_eq!(part.sums.len(), 64);
        assert!(
            part.sums.iter().any(|p| p.sum != [0; 3]),
            "{mode}: no light"
        );
        assert!(
            file == part_npz_built_in_memory(&part),
            "{mode}: the file differs"
        );
        let [_, sum, sum_sq] = illum::npz::read_arrays(
            std::fs::File::open(&path).unwrap(),
            ["header", "sum", "sum_sq"],
        )
        .unwrap();
        assert_eq!(sum.shape, [8, 8, 3, 2], "{mode}");
        assert_eq!(sum_sq.shape, [8, 8, 3, 1], "{mode}");
        let again = dir.join(format!("{mode}-again.npz"));
        part.write(&again).unwrap();
        assert!(
            std::fs::read(&again).unwrap() == file,
            "{mode}: written again"
        );
    }
}

/// A part file that cannot be written whole is not written at all: the
/// error names the path, an older file there is left as it was, and no
/// temporary file remains.
#[test]
fn a_part_file_is_written_whole_or_not_at_all() {
    let dir = temp_dir("parts", "atomic");
    let path = part(&dir, &cornell(), "old", "0..8", &[]);
    let old = std::fs::read(&path).unwrap();
    let mut bad = illum::parts::read_part(&path).unwrap();
    bad.sums.truncate(63);
    let e = bad.write(&path).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "cannot write {}: 63 pixels of sums for the header's 8 × 8 image",
            path.display()
        )
    );
    assert!(std::fs::read(&path).unwrap() == old, "the old file changed");
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["old.npz"]);
    let missing = dir.join("no such folder/p.npz");
    assert_eq!(
        bad.write(&missing).unwrap_err().to_string(),
        format!(
            "cannot write {}: folder {} does not exist",
            missing.display(),
            dir.join("no such folder").display()
        )
    );
}

/// NumPy reads a part file as the module documentation says (`numpy.load`:
/// the header's JSON bytes, `sum` and `sum_sq` uint64 of shapes (8, 8, 3, K)),
/// and README's recipe, run by NumPy, gives from the words the very sums
/// illum reads.
#[test]
#[ignore = "needs python3 with numpy: .ci/run runs it after tests/mitsuba/setup.sh installs numpy"]
fn numpy_reads_a_part_file() {
    let dir = temp_dir("parts", "numpy");
    let path = part(&dir, &cornell(), "p", "0..16", &["--mode", "global"]);
    // The recipe of README's "The part file", word for word.
    let script = r#"
import json, sys
import numpy as np
def value(words, signed):      # uint64 words (..., K), lowest first -> Python ints
    w = words.astype(object)
    v = sum(w[..., k] << (64 * k) for k in range(w.shape[-1]))
    bits = 64 * w.shape[-1]
    return np.where(v >= 2**(bits - 1), v - 2**bits, v) if signed else v
f = np.load(sys.argv[1])
print(json.dumps({
    "names": sorted(f.files),
    "header": json.loads(f["header"].tobytes()),
    "dtypes": [str(f["sum"].dtype), str(f["sum_sq"].dtype)],
    "shapes": [list(f["sum"].shape), list(f["sum_sq"].shape)],
    "sum": [str(v) for v in value(f["sum"], True).ravel()],
    "sum_sq": [str(v) for v in value(f["sum_sq"], False).ravel()],
}))
"#;
    let o = std::process::Command::new("python3")
        .args(["-c", script, s(&path)])
        .output()
        .expect("python3");
    assert!(o.status.success(), "{}", stderr(&o));
    let got: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let part = illum::parts::read_part(&path).unwrap();
    assert_eq!(got["names"], serde_json::json!(["header", "sum", "sum_sq"]));
    assert_eq!(got["header"], serde_json::to_value(&part.header).unwrap());
    assert_eq!(got["dtypes"], serde_json::json!(["uint64", "uint64"]));
    assert_eq!(
        got["shapes"],
        serde_json::json!([[8, 8, 3, 2], [8, 8, 3, 1]])
    );
    let (mut sum, mut sum_sq) = (Vec::new(), Vec::new());
    for p in &part.sums {
        for c in 0..3 {
            sum.push(p.sum[c].to_string());
            let wide = (u128::from(p.sum_sq_high[c]), p.sum_sq_low[c]);
            assert_eq!(wide.0, 0, "a 192-bit sum beyond u128");
            sum_sq.push(wide.1.to_string());
        }
    }
    assert!(
        sum.iter().any(|v| v.parse::<i128>().unwrap() > 1 << 64),
        "two words"
    );
    assert_eq!(got["sum"], serde_json::json!(sum));
    assert_eq!(got["sum_sq"], serde_json::json!(sum_sq));
}
