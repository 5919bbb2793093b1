//! The illum side of the live Mitsuba cross-check (`tests/mitsuba/crosscheck.py`):
//! renders a scene in the global mode at the given settings and compares it
//! with a Mitsuba render (`NAME.exr` and `NAME.var.exr`, per-pixel sample
//! variance) by `illum::crosscheck::compare`, the same test as
//! `tests/mitsuba_references.rs`. Prints one JSON object.
//!
//! cargo run --release --example mitsuba_compare -- SCENE --reference REF.exr --reference-spp N \
//!     --width W --height H --spp S --max-depth D [--seed K] [--sampler independent|sobol] [--save OUT.exr]
//!
//! Its sampler is `independent` unless `--sampler` says otherwise, though
//! `illum render`'s default is Sobol: the test's z-scores take illum's noise
//! from the per-pixel sample variance, the variance of a pixel's mean for
//! independent samples only (under Sobol they would be conservative).
//!
//! With `--candidate IMG.exr --candidate-spp N` it compares that image (and
//! its IMG.var.exr) with the reference instead of rendering SCENE: the
//! cross-check uses it to show Mitsuba's own error at scale 1 and whether
//! Mitsuba's renders at two scales agree.
//!
//! `--centre X,Y,Z --scale K` first moves the scene so that the centre is at
//! the origin and scales it by K (`illum::crosscheck::moved_and_scaled`);
//! with `--export-mitsuba DIR` it only writes that scene as Mitsuba XML
//! (`illum export-mitsuba --global-mode`) into DIR and prints `scene.xml`'s
//! path: the cross-check renders Mitsuba's side there.
//!
//! cargo run --release --example mitsuba_compare -- SCENE --centre X,Y,Z --scale K --export-mitsuba DIR

use clap::Parser;
use glam::DVec3;
use illum::crosscheck::{
    Estimate, compare, moved_and_scaled, render_global, variance_path, worst_block_change,
};
use illum::export_mitsuba::export_mitsuba;
use illum::image::{Tonemap, write_image};
use illum::sampler::SamplerKind;
use illum::scene::load_scene;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
struct Args {
    scene: PathBuf,
    /// The point moved to the origin before scaling (default: the origin).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    centre: Option<Vec<f64>>,
    /// The scale about the centre (positions ×K, point and spot intensities ×K²).
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Only export the (moved and scaled) scene to Mitsuba into this folder.
    #[arg(long)]
    export_mitsuba: Option<PathBuf>,
    #[arg(long, required_unless_present = "export_mitsuba")]
    reference: Option<PathBuf>,
    #[arg(long, required_unless_present = "export_mitsuba")]
    reference_spp: Option<u32>,
    #[arg(long, required_unless_present_any = ["export_mitsuba", "candidate"])]
    width: Option<u32>,
    #[arg(long, required_unless_present_any = ["export_mitsuba", "candidate"])]
    height: Option<u32>,
    #[arg(long, required_unless_present_any = ["export_mitsuba", "candidate"])]
    spp: Option<u32>,
    #[arg(
        long,
        allow_hyphen_values = true,
        required_unless_present_any = ["export_mitsuba", "candidate"]
    )]
    max_depth: Option<i32>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where illum's samples' numbers come from (see above: independent for the statistics).
    #[arg(long, default_value = "independent", value_parser = ["independent", "sobol"])]
    sampler: String,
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
        let scene = || -> Result<_, String> {
            let scene = load_scene(&args.scene).map_err(|e| e.to_string())?;
            let centre = match args.centre.as_deref() {
                None => DVec3::ZERO,
                Some(&[x, y, z]) => DVec3::new(x, y, z),
                Some(c) => return Err(format!("--centre needs 3 numbers, not {}", c.len())),
            };
            Ok(moved_and_scaled(&scene, centre, args.scale))
        };
        if let Some(dir) = &args.export_mitsuba {
            let summary = export_mitsuba(&scene()?, dir, true).map_err(|e| e.to_string())?;
            return Ok(serde_json::json!({ "scene_xml": summary.scene_xml }).to_string());
        }
        let reference = Estimate::read(
            args.reference.as_deref().expect("required"),
            args.reference_spp.expect("required"),
        )
        .map_err(|e| e.to_string())?;
        let (candidate, seconds, non_finite) =
            if let (Some(c), Some(spp)) = (&args.candidate, args.candidate_spp) {
                (Estimate::read(c, spp).map_err(|e| e.to_string())?, 0.0, 0)
            } else {
                let spp = args.spp.expect("required");
                let mut scene = scene()?;
                let r = &mut scene.render;
                (r.width, r.height, r.spp, r.max_depth, r.seed, r.sampler) = (
                    args.width.expect("required"),
                    args.height.expect("required"),
                    spp,
                    args.max_depth.expect("required"),
                    args.seed,
                    SamplerKind::from_name(&args.sampler).expect("clap checked the name"),
                );
                let rendered = render_global(&scene).map_err(|e| e.to_string())?;
                if let Some(out) = &args.save {
                    write_image(&rendered.image, out, 0.0, Tonemap::Clamp)
                        .map_err(|e| e.to_string())?;
                    write_image(&rendered.variance, &variance_path(out), 0.0, Tonemap::Clamp)
                        .map_err(|e| e.to_string())?;
                }
                let s = rendered.stats;
                (
                    Estimate::from_rendered(&rendered, spp),
                    s.wall.as_secs_f64(),
                    s.non_finite_samples,
                )
            };
        let v = compare(&candidate, &reference);
        let json = serde_json::json!({
            "relmse": v.relmse,
            "worst_block_change": worst_block_change(&candidate.image, &reference.image),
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
