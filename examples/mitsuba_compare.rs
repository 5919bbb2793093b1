//! The illum side of the live Mitsuba cross-check (`tests/mitsuba/crosscheck.py`):
//! renders a scene in the global mode at the given settings and compares it
//! with a Mitsuba render (`NAME.exr` and `NAME.var.exr`, per-pixel sample
//! variance) by `illum::crosscheck::compare`, the same test as
//! `tests/mitsuba_references.rs`. Prints one JSON object.
//!
//! cargo run --release --example mitsuba_compare -- SCENE --reference REF.exr --reference-spp N \
//!     --width W --height H --spp S --max-depth D [--seed K] [--save OUT.exr]
//!
//! With `--candidate IMG.exr --candidate-spp N` it compares that image (and
//! its IMG.var.exr) with the reference instead of rendering SCENE: the
//! cross-check uses it to show Mitsuba's own far-from-origin error.

use clap::Parser;
use illum::crosscheck::{Estimate, compare, render_global, variance_path};
use illum::image::{Tonemap, write_image};
use illum::scene::load_scene;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
struct Args {
    scene: PathBuf,
    #[arg(long)]
    reference: PathBuf,
    #[arg(long)]
    reference_spp: u32,
    #[arg(long)]
    width: u32,
    #[arg(long)]
    height: u32,
    #[arg(long)]
    spp: u32,
    #[arg(long, allow_hyphen_values = true)]
    max_depth: i32,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write illum's image (and its variance beside it, NAME.var.exr).
    #[arg(long)]
    save: Option<PathBuf>,
    /// Compare this image (with IMG.var.exr) instead of rendering SCENE.
    #[arg(long, requires = "candidate_spp")]
    candidate: Option<PathBuf>,
    #[arg(long)]
    candidate_spp: Option<u32>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let run = || -> Result<String, String> {
        let reference =
            Estimate::read(&args.reference, args.reference_spp).map_err(|e| e.to_string())?;
        let (candidate, seconds, non_finite) =
            if let (Some(c), Some(spp)) = (&args.candidate, args.candidate_spp) {
                (Estimate::read(c, spp).map_err(|e| e.to_string())?, 0.0, 0)
            } else {
                let mut scene = load_scene(&args.scene).map_err(|e| e.to_string())?;
                let r = &mut scene.render;
                (r.width, r.height, r.spp, r.max_depth, r.seed) =
                    (args.width, args.height, args.spp, args.max_depth, args.seed);
                let rendered = render_global(&scene).map_err(|e| e.to_string())?;
                if let Some(out) = &args.save {
                    write_image(&rendered.image, out, 0.0, Tonemap::Clamp)
                        .map_err(|e| e.to_string())?;
                    write_image(&rendered.variance, &variance_path(out), 0.0, Tonemap::Clamp)
                        .map_err(|e| e.to_string())?;
                }
                let s = rendered.stats;
                (
                    Estimate::from_rendered(&rendered, args.spp),
                    s.wall.as_secs_f64(),
                    s.non_finite_samples,
                )
            };
        let v = compare(&candidate, &reference);
        let json = serde_json::json!({
            "relmse": v.relmse,
            "max_abs_z": v.max_abs_z,
            "max_block_z": v.max_block_z,
            "worst_block": [v.worst_block.0, v.worst_block.1, v.worst_block.2],
            "image_z": v.image_z,
            "fraction_beyond_4_sigma": v.fraction_beyond_4_sigma,
            "relative_bias": v.relative_bias,
            "median_block_noise": v.median_block_noise,
            "threshold": v.threshold,
            "tests": v.tests,
            "passes": v.passes(),
            "illum_seconds": seconds,
            "non_finite_samples": non_finite,
            "summary": v.summary(),
        });
        Ok(json.to_string())
    };
    match run() {
        Ok(json) => {
            println!("{json}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
