//! The illum side of the live Mitsuba cross-check (`tests/mitsuba/crosscheck.py`):
//! renders a scene in the global mode at the given settings and compares it
//! with a Mitsuba render (`NAME.exr` and `NAME.var.exr`, per-pixel sample
//! variance) by `illum::crosscheck::compare`, the same test as
//! `tests/mitsuba_references.rs`. Prints one JSON object.
//!
//! cargo run --release --example mitsuba_compare -- SCENE --reference REF.exr --reference-spp N \
//!     --width W --height H --spp S --max-depth D [--seed K] [--save OUT.exr]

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
}

fn main() -> ExitCode {
    let args = Args::parse();
    let run = || -> Result<String, String> {
        let mut scene = load_scene(&args.scene).map_err(|e| e.to_string())?;
        let r = &mut scene.render;
        (r.width, r.height, r.spp, r.max_depth, r.seed) = (args.width, args.height, args.spp, args.max_depth, args.seed);
        let rendered = render_global(&scene).map_err(|e| e.to_string())?;
        if let Some(out) = &args.save {
            write_image(&rendered.image, out, 0.0, Tonemap::Clamp).map_err(|e| e.to_string())?;
            write_image(&rendered.variance, &variance_path(out), 0.0, Tonemap::Clamp).map_err(|e| e.to_string())?;
        }
        let reference = Estimate::read(&args.reference, args.reference_spp).map_err(|e| e.to_string())?;
        let v = compare(&Estimate::from_rendered(&rendered, args.spp), &reference);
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
            "illum_seconds": rendered.stats.wall.as_secs_f64(),
            "non_finite_samples": rendered.stats.non_finite_samples,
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
