//! The `illum` command line: `illum render`, `compare`, `sweep`, `view`, `info` and `export-mitsuba`.

use clap::{Args, Parser, Subcommand, ValueEnum};
use illum::compare::{CompareOptions, CompareReport, compare};
use illum::image::{Tonemap, write_image};
use illum::render::{Mode, Rendered, Settings, render};
use illum::sampler::SamplerKind;
use illum::scene::file::check_render;
use illum::scene::{Scene, Shading, load_scene};
use illum::sweep::{SweepOptions, SweepReport, expand_spp, sweep};
use illum::world::World;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "illum",
    version,
    about = "Phong local illumination against global illumination, checked against Mitsuba 3"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene to an image (.png: 8-bit sRGB; .exr: linear float RGB).
    Render(RenderArgs),
    /// Render local and global side by side, with the difference and a report.
    Compare(CompareArgs),
    /// Speed against error: render at rising spp, each mode and depth, against a reference;
    /// writes sweep.csv, sweep.json and the chart sweep.png.
    Sweep(SweepArgs),
    /// Live: a local web page with the local and the global image side by side,
    /// the scene's lights and materials as controls, the figures as the global image converges.
    View(ViewArgs),
    /// Merge the part files of one render (`render --samples` or `--part`) into its image,
    /// bit for bit the one-process render's, and its per-pixel variance beside it (NAME.var.exr).
    Merge(MergeArgs),
    /// Describe a scene: objects, triangles, lights, materials, BVH.
    Info {
        /// The scene file (TOML).
        scene: PathBuf,
    },
    /// Write the scene as a Mitsuba 3 scene (DIR/scene.xml and its meshes) for the cross-check.
    ExportMitsuba {
        /// The scene file (TOML).
        scene: PathBuf,
        /// Folder for scene.xml and meshes/ (created if absent).
        #[arg(short, long)]
        output: PathBuf,
        /// Export what the global mode renders: drop the ambient light and the local-only
        /// settings, read a classic scene physically.
        #[arg(long)]
        global_mode: bool,
        /// Write materials with kd + ks > 1 as the file gives them, not scaled by
        /// 1/max(kd + ks) as illum's physical reading scales them (MODEL.md).
        #[arg(long)]
        keep_coefficients: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Local,
    Global,
}

#[derive(Clone, Copy, ValueEnum)]
enum ShadingArg {
    None,
    Flat,
    Gouraud,
    Phong,
}

impl ModeArg {
    fn mode(self) -> Mode {
        match self {
            ModeArg::Local => Mode::Local,
            ModeArg::Global => Mode::Global,
        }
    }
}

/// max_depth values given on the command line: the scene file's rule
/// (`scene::file::check_max_depth`), with `what` naming the flag.
fn check_depths(what: &str, depths: &[i32]) -> Result<(), String> {
    depths.iter().try_for_each(|&d| {
        illum::scene::file::check_max_depth(d).map_err(|e| format!("{what} {e}"))
    })
}

#[derive(Clone, Copy, ValueEnum)]
enum SamplerArg {
    /// Independent uniform numbers (Mitsuba's `independent`; what the statistical tests use).
    Independent,
    /// Owen-scrambled Sobol, padded (low discrepancy; best at power-of-two spp). The default.
    Sobol,
}

impl SamplerArg {
    fn kind(self) -> SamplerKind {
        match self {
            SamplerArg::Independent => SamplerKind::Independent,
            SamplerArg::Sobol => SamplerKind::Sobol,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum TonemapArg {
    Clamp,
    Reinhard,
    Aces,
}

/// `[render]` overrides, shared by the commands that render.
#[derive(Args)]
struct Overrides {
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
    /// Samples per pixel.
    #[arg(long)]
    spp: Option<u32>,
    /// Global mode: path segments, Mitsuba's convention (-1 = no limit).
    #[arg(long, allow_hyphen_values = true)]
    max_depth: Option<i32>,
    #[arg(long, value_enum)]
    shading: Option<ShadingArg>,
    /// Turn shadow rays off (the raster pipeline's look).
    #[arg(long)]
    no_shadows: bool,
    #[arg(long)]
    seed: Option<u64>,
    /// Where the samples' random numbers come from (default sobol: the lower error at
    /// equal spp). Under sobol the per-pixel variance (merge's NAME.var.exr, compare's
    /// standard error) over-estimates the noise: it is about the independent sampler's.
    #[arg(long, value_enum)]
    sampler: Option<SamplerArg>,
    /// Worker threads (default: all cores). The image does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Read materials with kd + ks > 1 physically as the file gives them, instead of
    /// scaling their kd and ks by 1/max(kd + ks) (MODEL.md): the global image may diverge.
    #[arg(long)]
    keep_coefficients: bool,
}

#[derive(Args)]
struct RenderArgs {
    /// The scene file (TOML).
    scene: PathBuf,
    /// Output image: .png or .exr.
    #[arg(short, long)]
    output: PathBuf,
    #[arg(long, value_enum, default_value = "local")]
    mode: ModeArg,
    #[command(flatten)]
    overrides: Overrides,
    /// Exposure in stops, for PNG output.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    exposure: f32,
    /// Tone curve for PNG output.
    #[arg(long, value_enum, default_value = "clamp")]
    tonemap: TonemapArg,
    /// Render only sample indices A to B−1 of every pixel, to a part file (-o PART.npz)
    /// for `illum merge`.
    #[arg(long, value_name = "A..B", conflicts_with = "part")]
    samples: Option<String>,
    /// Render the K-th of N equal ranges of the spp (K counts from 1: 1/4 is the first
    /// quarter), to a part file (-o PART.npz) for `illum merge`.
    #[arg(long, value_name = "K/N")]
    part: Option<String>,
    /// Also write the local image's terms into DIR: emission.exr, ambient.exr,
    /// diffuse.exr, specular.exr and visibility.exr (local mode; all five or none).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["samples", "part"])]
    aov: Option<PathBuf>,
}

/// `illum merge`'s arguments.
#[derive(Args)]
struct MergeArgs {
    /// The part files (.npz), in any order; their sample ranges must tile 0..spp.
    #[arg(required = true)]
    parts: Vec<PathBuf>,
    /// Output image: .exr (or .png); the variance is written beside it as NAME.var.exr.
    #[arg(short, long)]
    output: PathBuf,
    /// Exposure in stops, for PNG output.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    exposure: f32,
    /// Tone curve for PNG output.
    #[arg(long, value_enum, default_value = "clamp")]
    tonemap: TonemapArg,
}

#[derive(Args)]
struct CompareArgs {
    /// The scene file (TOML).
    scene: PathBuf,
    /// Folder for the images and the report (created if absent).
    #[arg(short, long)]
    output: PathBuf,
    /// Global images at these max_depth values, side by side, with the energy each bounce adds.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    ladder: Vec<i32>,
    #[command(flatten)]
    overrides: Overrides,
    /// Exposure in stops, shared by every PNG image (default: the one that maps the
    /// global image's log-average luminance to 0.18, Reinhard's key value).
    #[arg(long, allow_hyphen_values = true)]
    exposure: Option<f32>,
    /// Tone curve for the PNG images.
    #[arg(long, value_enum, default_value = "clamp")]
    tonemap: TonemapArg,
    /// The global image from a merged render (`illum merge -o REF.exr`, with the REF.json
    /// and REF.var.exr it writes) instead of rendering it: its spp and variance are read
    /// from those; refused unless of this scene at these settings.
    #[arg(long)]
    reference: Option<PathBuf>,
}

#[derive(Args)]
struct SweepArgs {
    /// The scene file (TOML).
    scene: PathBuf,
    /// Folder for sweep.csv, sweep.json, sweep.png (created if absent).
    #[arg(short, long)]
    output: PathBuf,
    /// The truth, as a linear EXR of the scene's size (its noise is read from REF.json
    /// beside it, when an earlier sweep or `illum merge` wrote one; a merged one of another
    /// scene or settings is refused). Without it the sweep renders one first: global
    /// mode, --reference-spp samples, at --reference-depth.
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Samples per pixel of the reference the sweep renders (at least 2: its noise is
    /// measured from the spread of its samples, and must be at most a third of the
    /// smallest error, or the sweep is refused).
    #[arg(long, default_value_t = 1024)]
    reference_spp: u32,
    /// max_depth of the reference the sweep renders (-1 = no limit). Default: the
    /// deepest --max-depth (-1 if any is -1), or the scene's max_depth without --max-depth.
    #[arg(long, allow_hyphen_values = true)]
    reference_depth: Option<i32>,
    /// A robust relMSE (relMSE without the largest 0.01 % of pixel errors) to reach: the
    /// sweep names each curve's cheapest render that reaches it, and the cheapest of all.
    #[arg(long, allow_hyphen_values = true)]
    target_error: Option<f64>,
    /// Samples per pixel, rising; `...` goes on doubling: 1,2,4,...,1024.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,...,256")]
    spp: Vec<String>,
    /// The modes to sweep.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "local,global"
    )]
    modes: Vec<ModeArg>,
    /// The global mode's max_depth values, one curve each (default: the scene's).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    max_depth: Vec<i32>,
    /// Seconds each curve may spend; its larger spp are skipped once it has.
    #[arg(long)]
    time_budget: Option<f64>,
    /// Samplers to sweep, one curve each (default: sobol, the one `illum render` uses;
    /// `independent,sobol` compares the two). The reference the sweep renders always uses
    /// the independent one, whose per-pixel variance gives its noise exactly.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "sobol")]
    sampler: Vec<SamplerArg>,
    /// Mitsuba's curve (CSV: variant,spp,seconds,error,robust_relmse, as
    /// tests/mitsuba/sweep_mitsuba.py writes it; or the older form without
    /// robust_relmse), drawn on the same axes.
    #[arg(long)]
    mitsuba_csv: Option<PathBuf>,
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (default: all cores). The images do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Read materials with kd + ks > 1 physically as the file gives them (MODEL.md):
    /// the reference and the global curves may diverge.
    #[arg(long)]
    keep_coefficients: bool,
}

impl TonemapArg {
    fn tonemap(self) -> Tonemap {
        match self {
            TonemapArg::Clamp => Tonemap::Clamp,
            TonemapArg::Reinhard => Tonemap::Reinhard,
            TonemapArg::Aces => Tonemap::Aces,
        }
    }
}

impl Overrides {
    /// Applies the flags to `scene.render`, then checks the result with the
    /// scene file's own limits (`check_render`).
    fn apply(&self, scene: &mut Scene) -> Result<(), String> {
        let r = &mut scene.render;
        r.width = self.width.unwrap_or(r.width);
        r.height = self.height.unwrap_or(r.height);
        r.spp = self.spp.unwrap_or(r.spp);
        r.max_depth = self.max_depth.unwrap_or(r.max_depth);
        r.seed = self.seed.unwrap_or(r.seed);
        if let Some(s) = self.sampler {
            r.sampler = s.kind();
        }
        if let Some(s) = self.shading {
            r.shading = match s {
                ShadingArg::None => Shading::None,
                ShadingArg::Flat => Shading::Flat,
                ShadingArg::Gouraud => Shading::Gouraud,
                ShadingArg::Phong => Shading::Phong,
            };
        }
        if self.no_shadows {
            r.shadows = false;
        }
        scene.keep_coefficients |= self.keep_coefficients;
        check_render(r).map_err(|(field, message)| {
            let flag = field.replace('_', "-");
            if flag.is_empty() {
                message
            } else {
                format!("--{flag}: {message}")
            }
        })?;
        illum::render::check_memory(r.width, r.height, illum::render::machine_memory())
    }
}

fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, String> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        if n == 0 {
            return Err("--threads must be at least 1".into());
        }
        builder = builder.num_threads(n);
    }
    builder.build().map_err(|e| e.to_string())
}

fn progress_bar(rows: u32, label: &str) -> ProgressBar {
    let bar = ProgressBar::new(rows as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} rows, {elapsed} (eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(label.to_string());
    bar
}

fn build(scene: &Scene) -> Result<World, String> {
    let world = World::build(scene).map_err(|e| format!("{}: {e}", scene.path.display()))?;
    for w in world.warnings() {
        eprintln!("warning: {w}");
    }
    Ok(world)
}

/// Renders with a progress bar on stderr.
fn render_with_progress(world: &World, settings: &Settings, mode: Mode, label: &str) -> Rendered {
    let bar = progress_bar(world.height(), label);
    let rendered = render(world, settings, mode, &|| bar.inc(1));
    bar.finish_and_clear();
    rendered
}

fn report_non_finite(label: &str, r: &Rendered) {
    report_dropped(label, r.stats.non_finite_samples, r.stats.first_non_finite);
}

fn report_dropped(label: &str, count: u64, first: Option<(u32, u32)>) {
    if count > 0 {
        let (x, y) = first.unwrap_or_default();
        eprintln!(
            "warning: {label}: {count} samples were NaN, infinite or of magnitude 2^31 or more and were dropped (first at pixel {x}, {y})"
        );
    }
}

/// The renderer of the commands that render several images: a progress bar
/// per render, the scene's warnings once (with the first render), and a
/// warning for a render that dropped NaN or infinite samples.
fn console_renderer() -> impl FnMut(&World, &Settings, Mode, &str) -> Rendered {
    let mut warned = false;
    move |world, settings, mode, label| {
        if !warned {
            for w in world.warnings() {
                eprintln!("warning: {w}");
            }
            warned = true;
        }
        let r = render_with_progress(world, settings, mode, label);
        report_non_finite(label, &r);
        r
    }
}

fn run_compare(args: &CompareArgs) -> Result<(), String> {
    let mut scene = load_scene(&args.scene).map_err(|e| e.to_string())?;
    args.overrides.apply(&mut scene)?;
    check_depths("--ladder: each max_depth", &args.ladder)?;
    if let Some(e) = args.exposure.filter(|e| !e.is_finite()) {
        return Err(format!(
            "--exposure must be a finite number of stops, got {e}"
        ));
    }
    let pool = thread_pool(args.overrides.threads)?;
    let options = CompareOptions {
        ladder: args.ladder.clone(),
        exposure: args.exposure,
        tonemap: args.tonemap.tonemap(),
        reference: args.reference.clone(),
        global: None,
    };
    let report = pool
        .install(|| compare(&scene, &options, &args.output, &mut console_renderer()))
        .map_err(|e| format!("{}: {e}", scene.path.display()))?;
    print_compare_table(&report);
    println!("-> {}", args.output.join("report.html").display());
    Ok(())
}

fn run_sweep(args: &SweepArgs) -> Result<(), String> {
    let mut scene = load_scene(&args.scene).map_err(|e| e.to_string())?;
    let overrides = Overrides {
        width: args.width,
        height: args.height,
        spp: None,
        max_depth: None,
        shading: None,
        no_shadows: false,
        seed: args.seed,
        sampler: None,
        threads: args.threads,
        keep_coefficients: args.keep_coefficients,
    };
    overrides.apply(&mut scene)?;
    let spp = expand_spp(&args.spp).map_err(|e| format!("--spp: {e}"))?;
    check_depths("--max-depth: each value", &args.max_depth)?;
    if args.reference_spp < 2 {
        return Err(format!(
            "--reference-spp must be at least 2 (the reference's noise is measured from the spread of its samples), got {}",
            args.reference_spp
        ));
    }
    if let Some(d) = args.reference_depth {
        check_depths("--reference-depth", &[d])?;
    }
    if let Some(e) = args.target_error.filter(|e| !(*e > 0.0 && e.is_finite())) {
        return Err(format!(
            "--target-error must be a robust relMSE above 0, got {e}"
        ));
    }
    if let Some(t) = args.time_budget.filter(|t| !(*t > 0.0 && t.is_finite())) {
        return Err(format!(
            "--time-budget must be a number of seconds above 0, got {t}"
        ));
    }
    let mut modes: Vec<Mode> = Vec::new();
    for m in args.modes.iter().map(|m| m.mode()) {
        if !modes.contains(&m) {
            modes.push(m);
        }
    }
    let options = SweepOptions {
        spp,
        modes,
        max_depths: args.max_depth.clone(),
        samplers: args.sampler.iter().map(|s| s.kind()).collect(),
        time_budget: args.time_budget,
        reference: args.reference.clone(),
        reference_spp: args.reference_spp,
        reference_depth: args.reference_depth,
        mitsuba_csv: args.mitsuba_csv.clone(),
        target_error: args.target_error,
    };
    if options.reference.is_none() {
        let depth = illum::sweep::reference_depth(
            options.reference_depth,
            &options.max_depths,
            scene.render.max_depth,
        );
        eprintln!(
            "no --reference: rendering one first (global mode, {}, {} spp, seed {}) to {}",
            illum::sweep::reference::depth_words(depth),
            options.reference_spp,
            illum::sweep::reference_seed(scene.render.seed),
            args.output.join("reference.exr").display()
        );
    }
    let pool = thread_pool(args.threads)?;
    let report = pool
        .install(|| sweep(&scene, &options, &args.output, &mut console_renderer()))
        .map_err(|e| format!("{}: {e}", scene.path.display()))?;
    print_sweep_table(&report);
    println!("-> {}", args.output.join("sweep.png").display());
    Ok(())
}

/// The sweep's table: one row per render (RMSE, relMSE, robust relMSE:
/// relMSE without the largest 0.01 % of pixel errors, FLIP), the curves'
/// bias and slope, the time to Mitsuba's errors, the Pareto front, the
/// target, the reference's noise and the notes.
fn print_sweep_table(r: &SweepReport) {
    println!(
        "{:<30} {:>6} {:>9} {:>9} {:>11} {:>11} {:>11} {:>8}",
        "curve", "spp", "seconds", "Mrays/s", "RMSE", "relMSE", "robust", "FLIP"
    );
    for p in &r.points {
        let label = &p.curve;
        println!(
            "{label:<30} {:>6} {:>9.3} {:>9.2} {:>11.3e} {:>11.3e} {:>11.3e} {:>8.4}",
            p.spp, p.seconds, p.mrays_per_second, p.rmse, p.relmse, p.robust_relmse, p.flip
        );
    }
    for c in &r.curves {
        let slope = c
            .slope
            .map(|s| format!("{s:.2}"))
            .unwrap_or_else(|| "-".into());
        let flat = c
            .flattens_at_spp
            .map(|n| format!(", flat from {n} spp"))
            .unwrap_or_default();
        if c.mode == "local" {
            println!(
                "{:<30} its bias, left at {} spp: RMSE {:.3e}{flat}; log-log slope {slope}",
                c.label, c.last_spp, c.bias_rmse
            );
        } else {
            println!(
                "{:<30} log-log slope {slope} (unbiased Monte Carlo: -0.5)",
                c.label
            );
        }
    }
    for (label, seconds, spp) in &r.global_beats_local {
        println!(
            "{label} is closer to the truth than the local model can get (its bias) from {spp} spp, {seconds:.3} s"
        );
    }
    for c in r.curves.iter().filter(|c| c.mode == "global") {
        let equal: Vec<&illum::sweep::EqualError> = r
            .time_to_mitsuba_error
            .iter()
            .filter(|e| e.curve == c.label)
            .collect();
        let Some(first) = equal.first() else {
            continue;
        };
        let mut ratios: Vec<(f64, u32)> = equal
            .iter()
            .map(|e| (e.mitsuba_seconds / e.seconds, e.mitsuba_spp))
            .collect();
        let list: Vec<String> = ratios
            .iter()
            .map(|(q, spp)| format!("{q:.2} at {spp}"))
            .collect();
        ratios.sort_by(|a, b| a.0.total_cmp(&b.0));
        let unverified = if first.verified {
            ""
        } else {
            " (unverified: the reference's noise is unknown)"
        };
        println!(
            "{}: speed to equal {} over Mitsuba's, median {:.2}× ({} spp of Mitsuba's){unverified}",
            c.label,
            first.metric.name(),
            ratios[ratios.len() / 2].0,
            list.join(", ")
        );
    }
    println!("Pareto front (no render is both faster and closer, robust relMSE), by time:");
    for p in &r.pareto_front {
        println!(
            "  {:<30} {:>6} spp {:>9.3} s  robust relMSE {:.3e}",
            p.curve, p.spp, p.seconds, p.robust_relmse
        );
    }
    if let Some(t) = &r.target {
        println!("target: {}", t.summary);
    }
    let check = &r.reference_check;
    match check.noise_rmse {
        Some(n) => println!(
            "the reference's own noise: RMSE {n:.3e}, at most a third of the smallest error, RMSE {:.3e} ({})",
            check.smallest_rmse, check.smallest_at
        ),
        None => println!("the reference's own noise: unknown (see the note)"),
    }
    for n in &r.notes {
        println!("note: {n}");
    }
}

fn print_compare_table(r: &CompareReport) {
    let rgb = |v: [f64; 3]| format!("{:>8.4} {:>8.4} {:>8.4}", v[0], v[1], v[2]);
    println!(
        "{:<22} {:>26} {:>9} {:>9}",
        "render", "mean radiance R G B", "seconds", "Mrays/s"
    );
    for s in &r.renders {
        println!(
            "{:<22} {} {:>9.3} {:>9.2}",
            s.name,
            rgb(s.mean_radiance),
            s.seconds,
            s.mrays_per_second
        );
    }
    println!(
        "indirect share of global energy  {:.1} %",
        100.0 * r.indirect_fraction
    );
    println!("ambient in the scene Ia          {}", rgb(r.scene_ambient));
    println!(
        "best-fit ambient Ia*             {}",
        rgb(r.best_fit_ambient)
    );
    println!(
        "  its standard error             {}",
        rgb(r.best_fit_ambient_standard_error)
    );
    println!(
        "exposure of the PNGs              {:+.2} stops ({})",
        r.exposure, r.exposure_from
    );
    for (name, e) in [
        ("local vs global", r.local_vs_global),
        ("direct vs global", r.direct_vs_global),
        ("local(Ia*) vs global", r.best_fit_vs_global),
    ] {
        println!("{name:<22} RMSE {:.5}  relMSE {:.5}", e.rmse, e.relmse);
    }
    if !r.ladder.is_empty() {
        println!(
            "{:<10} {:>26} {:>26} {:>8}",
            "max_depth", "mean radiance", "added", "of last"
        );
        for s in &r.ladder {
            let d = illum::compare::depth_label(s.max_depth);
            println!(
                "{d:<10} {} {} {:>7.1}%",
                rgb(s.mean_radiance),
                rgb(s.added),
                100.0 * s.fraction_of_last
            );
        }
    }
    for n in &r.notes {
        println!("note: {n}");
    }
}

/// Makes the folder `output` goes in if it is absent (README: `-o
/// out/cornell.png` on a fresh clone).
fn create_output_folder(output: &std::path::Path) -> Result<(), String> {
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create folder {}: {e}", dir.display()))?;
    }
    Ok(())
}

fn run_render(args: &RenderArgs) -> Result<(), String> {
    let mut scene = load_scene(&args.scene).map_err(|e| e.to_string())?;
    args.overrides.apply(&mut scene)?;
    let part = part_samples(args, &scene.render)?;
    let mode = args.mode.mode();
    let pool = thread_pool(args.overrides.threads)?;
    create_output_folder(&args.output)?;
    if mode == Mode::Global {
        // MODEL.md: the global mode always uses the physical reading (so a
        // classic scene's materials are scaled as a physical one's).
        scene.model = illum::scene::Model::Physical;
    }
    if args.aov.is_some() && mode != Mode::Local {
        return Err("--aov: the terms are the local model's; use --mode local".into());
    }
    let world = build(&scene)?;
    if let Some(samples) = part {
        return pool.install(|| run_render_part(&scene, &world, mode, samples, &args.output));
    }
    let label = mode.name();
    let settings = Settings::of(&scene.render);
    let rendered = pool.install(|| render_with_progress(&world, &settings, mode, label));
    write_image(
        &rendered.image,
        &args.output,
        args.exposure,
        args.tonemap.tonemap(),
    )
    .map_err(|e| e.to_string())?;
    report_non_finite(label, &rendered);
    let s = &rendered.stats;
    println!(
        "{:.3} s, {} rays, {:.2} Mrays/s -> {}",
        s.wall.as_secs_f64(),
        s.rays,
        s.mrays_per_second(),
        args.output.display()
    );
    if let Some(dir) = &args.aov {
        let terms = pool
            .install(|| illum::aov::render_terms(&world, &settings, &|| true))
            .expect("an uncancelled render gives its terms");
        illum::aov::write_terms(dir, &terms)?;
        println!(
            "terms ({}) -> {}",
            illum::aov::TERM_NAMES.join(", "),
            dir.display()
        );
    }
    Ok(())
}

/// The samples of a part render: `--samples` or `--part`, or all of them for
/// an `-o` ending in .npz; `None` for an image. A part goes to a .npz only.
fn part_samples(
    args: &RenderArgs,
    render: &illum::scene::RenderSettings,
) -> Result<Option<std::ops::Range<u32>>, String> {
    let spp = render.spp;
    let npz = args
        .output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npz"));
    let samples =
        illum::parts::requested_samples(args.samples.as_deref(), args.part.as_deref(), spp)?;
    let samples = match (samples, npz) {
        (Some(_), false) => {
            return Err(format!(
                "{}: --samples and --part write a part file, whose name ends in .npz",
                args.output.display()
            ));
        }
        (None, true) => Some(0..spp),
        (samples, _) => samples,
    };
    if samples.is_some() {
        let memory = illum::render::machine_memory();
        illum::parts::check_part_memory(render.width, render.height, memory)?;
    }
    Ok(samples)
}

/// `illum render` of a part: the sums of samples `samples` to the part file `output`.
fn run_render_part(
    scene: &Scene,
    world: &World,
    mode: Mode,
    samples: std::ops::Range<u32>,
    output: &std::path::Path,
) -> Result<(), String> {
    let label = format!("{} {}..{}", mode.name(), samples.start, samples.end);
    let bar = progress_bar(world.height(), &label);
    let (part, stats) = illum::parts::render_part(scene, world, mode, samples, &|| bar.inc(1))?;
    bar.finish_and_clear();
    part.write(output).map_err(|e| e.to_string())?;
    report_dropped(&label, stats.non_finite_samples, stats.first_non_finite);
    println!(
        "{:.3} s, {} rays, {:.2} Mrays/s, samples {}..{} of {} -> {}",
        stats.wall.as_secs_f64(),
        stats.rays,
        stats.mrays_per_second(),
        part.header.samples[0],
        part.header.samples[1],
        part.header.settings.spp,
        output.display()
    );
    Ok(())
}

fn run_merge(args: &MergeArgs) -> Result<(), String> {
    use illum::parts::merged_reference;
    let merged = illum::parts::merge(&args.parts)?;
    create_output_folder(&args.output)?;
    let variance_path = illum::parts::variance_path(&args.output);
    if variance_path == args.output || merged_reference::info_path(&args.output) == args.output {
        return Err(format!(
            "{}: the image and its variance or its sidecar (NAME.var.exr, NAME.json) would be one file; name the image otherwise",
            args.output.display()
        ));
    }
    let tonemap = args.tonemap.tonemap();
    write_image(&merged.image, &args.output, args.exposure, tonemap).map_err(|e| e.to_string())?;
    write_image(&merged.variance, &variance_path, 0.0, tonemap).map_err(|e| e.to_string())?;
    let info = merged_reference::info_of(&merged, &args.output, &variance_path, args.parts.len());
    merged_reference::write_info(&args.output, &info).map_err(|e| e.to_string())?;
    let label = format!("merge of {} parts", args.parts.len());
    report_dropped(
        &label,
        merged.dropped_samples,
        merged.first_dropped.map(|[x, y]| (x, y)),
    );
    let s = &merged.header.settings;
    println!(
        "{} parts, {} × {}, {} spp, {} mode, {} rays -> {} (variance: {}; spp, noise and settings: {})",
        args.parts.len(),
        s.width,
        s.height,
        s.spp,
        s.mode,
        merged.rays,
        args.output.display(),
        variance_path.display(),
        merged_reference::info_path(&args.output).display()
    );
    Ok(())
}

fn run_info(path: &std::path::Path) -> Result<(), String> {
    let scene = load_scene(path).map_err(|e| e.to_string())?;
    let world = build(&scene)?;
    println!("scene       {}", path.display());
    println!("model       {:?}", scene.model);
    let r = &scene.render;
    println!(
        "render      {}×{}, {} spp, max_depth {}, rr_depth {}, shading {:?}, shadows {}, light_samples {}, seed {}",
        r.width,
        r.height,
        r.spp,
        r.max_depth,
        r.rr_depth,
        r.shading,
        r.shadows,
        r.light_samples,
        r.seed
    );
    println!("objects     {}", scene.objects.len());
    for o in &scene.objects {
        println!("  {:<20} {}", o.name, shape_name(&o.shape));
    }
    println!(
        "primitives  {} triangles in {} meshes, {} spheres, {} disks",
        world.triangle_count(),
        world.meshes().len(),
        world.spheres().len(),
        world.disks().len()
    );
    println!(
        "lights      {} (+ {} area lights), ambient {:?}",
        world.lights().len(),
        world.area_lights().len(),
        world.ambient().to_array()
    );
    for l in world.area_lights() {
        println!(
            "  area {:<15} Le {:?}, area {:.4}",
            l.name,
            l.emission.to_array(),
            l.area
        );
    }
    // The default grey is only listed when something uses it.
    println!("materials   {}", world.materials().len());
    for m in world.materials() {
        println!(
            "  {:<24} kd {:?} ks {:?} α {} Le {:?}",
            m.name,
            m.kd.to_array(),
            m.ks.to_array(),
            m.shininess,
            m.emission.to_array()
        );
    }
    println!(
        "bvh         {} nodes, depth {}, built in {:.1} ms (geometry {:.1} ms)",
        world.bvh().node_count(),
        world.bvh().depth(),
        world.times().bvh.as_secs_f64() * 1e3,
        world.times().geometry.as_secs_f64() * 1e3
    );
    Ok(())
}

fn shape_name(shape: &illum::scene::Shape) -> String {
    use illum::scene::Shape;
    match shape {
        Shape::Rectangle => "rectangle".into(),
        Shape::Disk => "disk".into(),
        Shape::Cube => "cube".into(),
        Shape::Sphere {
            tessellate: None, ..
        } => "sphere".into(),
        Shape::Sphere {
            tessellate: Some((r, s)),
            ..
        } => format!("sphere, tessellated {r}×{s}"),
        Shape::Mesh { path, .. } => format!("mesh {}", path.display()),
    }
}

#[derive(Args)]
struct ViewArgs {
    /// The scene file (TOML).
    scene: PathBuf,
    /// Port to listen on (0: any free one).
    #[arg(long, default_value_t = 7878)]
    port: u16,
    /// Address to listen on; anything but the loopback lets others on that network use the page.
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// Open the page in the default browser (xdg-open).
    #[arg(long)]
    open: bool,
    /// Folder that "save" writes the edited scene into (created if absent).
    #[arg(long, default_value = "illum-view-out")]
    save_dir: PathBuf,
    /// Over the scene's [render] (a saved scene keeps them).
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
    /// Samples per pixel of the local image (the global one refines on its own).
    #[arg(long)]
    spp: Option<u32>,
}

fn run_view(args: &ViewArgs) -> Result<(), String> {
    use std::net::ToSocketAddrs;
    let addr = (args.host.as_str(), args.port)
        .to_socket_addrs()
        .map_err(|e| format!("--host {}: {e}", args.host))?
        .next()
        .ok_or_else(|| format!("--host {}: no address", args.host))?;
    let render = [
        ("width", args.width),
        ("height", args.height),
        ("spp", args.spp),
    ]
    .into_iter()
    .filter_map(|(field, v)| v.map(|v| (field, v)))
    .collect();
    let options = illum::view::ViewOptions {
        save_dir: args.save_dir.clone(),
        render,
    };
    let server = illum::view::serve(&args.scene, addr, options)?;
    if !server.addr().ip().is_loopback() {
        eprintln!(
            "warning: listening on {}: anyone who can reach this machine on that network can use the page (render, edit, save into {})",
            server.addr(),
            args.save_dir.display()
        );
    }
    println!("illum view: {}", server.url());
    if args.open
        && let Err(e) = std::process::Command::new("xdg-open")
            .arg(server.url())
            .spawn()
    {
        eprintln!(
            "warning: cannot open a browser (xdg-open: {e}); open {} yourself",
            server.url()
        );
    }
    server.wait();
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Render(args) => run_render(args),
        Command::Compare(args) => run_compare(args),
        Command::Sweep(args) => run_sweep(args),
        Command::View(args) => run_view(args),
        Command::Merge(args) => run_merge(args),
        Command::Info { scene } => run_info(scene),
        Command::ExportMitsuba {
            scene,
            output,
            global_mode,
            keep_coefficients,
        } => illum::export_mitsuba::run_cli(scene, output, *global_mode, *keep_coefficients),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}
