//! Scene pieces and helpers shared by the integration tests (each test file
//! uses some of them).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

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
