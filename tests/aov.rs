//! The local image's terms from the command line: `illum render --aov DIR`
//! and `illum compare` write emission, ambient, diffuse, specular and
//! visibility as EXRs that add up to the local image.

mod common;

use illum::image::{Image, read_exr};
use std::path::Path;

const TERMS: [&str; 5] = ["emission", "ambient", "diffuse", "specular", "visibility"];

fn cornell() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes/cornell.toml")
        .to_str()
        .unwrap()
        .to_string()
}

/// emission + ambient + diffuse + specular against `local`: every term is
/// ≥ 0, so the re-association of the per-sample sums and the per-term pixel
/// means (16 spp, 2 + 2 terms a sample on the Cornell box: one area light,
/// one light sample) move a pixel by at most (16 + 4 + 8)·ε·local.
fn assert_terms_add_up(dir: &Path, local: &Image, spp: u32) {
    let read = |name: &str| read_exr(&dir.join(format!("{name}.exr"))).unwrap();
    let sum = read("emission")
        .add(&read("ambient"))
        .add(&read("diffuse"))
        .add(&read("specular"));
    let k = (spp + 4 + 8) as f32;
    for (i, (s, l)) in sum.pixels.iter().zip(&local.pixels).enumerate() {
        for c in 0..3 {
            assert!(
                (s[c] - l[c]).abs() <= k * f32::EPSILON * l[c],
                "pixel {i} channel {c}: terms {} vs local {}",
                s[c],
                l[c]
            );
        }
    }
    let v = read("visibility");
    assert!(v.pixels.iter().all(|p| (0.0..=1.0).contains(&p.x)));
    assert!(v.pixels.iter().any(|p| p.x < 1.0), "the boxes cast shadows");
}

#[test]
fn render_aov_writes_the_terms_of_the_local_image() {
    let out = common::temp_dir("aov", "render");
    let image = out.join("local.exr");
    let terms = out.join("terms");
    let o = common::illum(&[
        "render",
        &cornell(),
        "-o",
        image.to_str().unwrap(),
        "--width",
        "32",
        "--height",
        "32",
        "--spp",
        "16",
        "--aov",
        terms.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut names: Vec<String> = std::fs::read_dir(&terms)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let mut want: Vec<String> = TERMS.iter().map(|t| format!("{t}.exr")).collect();
    want.sort();
    assert_eq!(names, want, "the five terms and nothing else");
    assert_terms_add_up(&terms, &read_exr(&image).unwrap(), 16);
}

#[test]
fn render_aov_refuses_the_global_mode() {
    let out = common::temp_dir("aov", "global");
    let terms = out.join("terms");
    let o = common::illum(&[
        "render",
        &cornell(),
        "-o",
        out.join("g.exr").to_str().unwrap(),
        "--mode",
        "global",
        "--aov",
        terms.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim(),
        "error: --aov: the terms are the local model's; use --mode local"
    );
    assert!(!terms.exists(), "nothing written");
}

#[test]
fn compare_writes_the_terms_beside_the_local_image() {
    let out = common::temp_dir("aov", "compare");
    let o = common::illum(&[
        "compare",
        &cornell(),
        "-o",
        out.to_str().unwrap(),
        "--width",
        "24",
        "--height",
        "24",
        "--spp",
        "16",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_terms_add_up(&out, &read_exr(&out.join("local.exr")).unwrap(), 16);
}
