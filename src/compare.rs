//! `illum compare`: one scene rendered with the local Phong model and with
//! global illumination over the same physical Phong BRDF, and an account of
//! the difference (MODEL.md, "Local and global modes").
//!
//! Both sides use the physical reading and Phong shading, whatever the scene
//! says, so that their difference is exactly the light that travels between
//! surfaces, less the ambient term that stands in for it. The renders share
//! the camera and the seed.
//!
//! - local: the local model with the scene's ambient light;
//! - direct: the local model without ambient (= global at max_depth 2 in
//!   expectation, MODEL.md identity 1);
//! - global: the path tracer at the scene's max_depth;
//! - indirect = global − direct: the light that arrives after two or more bounces;
//! - the best-fit ambient Ia*: local(Ia) = direct + K·Ia per pixel, with K
//!   the pixel's mean ka (an extra pass records it), is linear in Ia, so the
//!   Ia minimising Σ (local(Ia) − global)² is, per channel,
//!   Ia* = Σ K·(global − direct) / Σ K² (least squares; it may come out
//!   negative if the local model already overshoots).

use crate::canvas::{Canvas, viridis};
use crate::image::{
    Image, ImageError, KEY_VALUE, Tonemap, key_exposure, write_bytes_atomically, write_image,
    write_png_rgb8,
};
use crate::intersect::Ray;
pub use crate::metrics::{ErrorFigures, error_figures};
use crate::render::{Mode, Rendered, Settings};
use crate::sampler::{Sampler, SamplerKind};
use crate::scene::{Model, Rgb, Scene, Shading};
use crate::world::{BuildError, World};
use base64::Engine;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What `illum compare` takes besides the scene.
#[derive(Clone, Debug)]
pub struct CompareOptions {
    /// max_depth values for the bounce ladder (empty: no ladder).
    pub ladder: Vec<i32>,
    /// Exposure in stops for every PNG; `None`: [`key_exposure`] of the
    /// global image, one exposure for all of them.
    pub exposure: Option<f32>,
    pub tonemap: Tonemap,
    /// A merged render (`illum merge`, with its NAME.json and NAME.var.exr)
    /// to use as the global image instead of rendering it; refused unless of
    /// this scene at the comparison's global settings.
    pub reference: Option<PathBuf>,
    /// A global image already rendered (`illum view`'s current frame) to
    /// use instead of rendering it; it wins over `reference`.
    pub global: Option<GivenGlobal>,
}

/// A global image rendered elsewhere, of the comparison's scene at its
/// global settings but for the spp and seeds: its image and variance, its
/// spp, its sampler, and the report's note saying where it came from.
#[derive(Clone, Debug)]
pub struct GivenGlobal {
    pub rendered: Rendered,
    pub spp: u32,
    pub sampler: SamplerKind,
    pub note: String,
}

/// One render's figures.
#[derive(Clone, Debug, Serialize)]
pub struct RenderSummary {
    pub name: String,
    pub mode: &'static str,
    /// The path depth of a global render.
    pub max_depth: Option<i32>,
    pub seconds: f64,
    pub rays: u64,
    pub mrays_per_second: f64,
    pub mean_radiance: [f64; 3],
    pub non_finite_samples: u64,
}

/// One rung of the bounce ladder.
#[derive(Clone, Debug, Serialize)]
pub struct LadderStep {
    pub max_depth: i32,
    pub mean_radiance: [f64; 3],
    /// Mean radiance this depth adds over the previous rung (over nothing for the first).
    pub added: [f64; 3],
    /// This rung's mean (over channels) as a fraction of the last rung's.
    pub fraction_of_last: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct CompareReport {
    pub scene: String,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub max_depth: i32,
    pub seed: u64,
    pub renders: Vec<RenderSummary>,
    /// The exposure (stops) that every PNG of the comparison shares.
    pub exposure: f32,
    /// Where it came from: `--exposure`, or the global image's key value.
    pub exposure_from: String,
    /// The scene's ambient intensity Ia.
    pub scene_ambient: [f64; 3],
    /// Σ indirect / Σ global over all pixels and channels.
    pub indirect_fraction: f64,
    pub local_vs_global: ErrorFigures,
    pub direct_vs_global: ErrorFigures,
    pub best_fit_ambient: [f64; 3],
    /// Standard error of Ia* from the per-pixel sample variances of the
    /// global and direct renders (K held fixed). Exact in expectation for the
    /// independent sampler; under Sobol (the default) an over-estimate,
    /// about the independent sampler's (`sampler.rs`), and a note says so.
    pub best_fit_ambient_standard_error: [f64; 3],
    pub best_fit_vs_global: ErrorFigures,
    pub ladder: Vec<LadderStep>,
    /// Things the reader should know (overrides of the scene's settings, …).
    pub notes: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("{0}")]
    Build(#[from] BuildError),
    #[error("{0}")]
    Image(#[from] ImageError),
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    /// A `--reference` that cannot be read or is of another scene or settings.
    #[error("{0}")]
    Reference(String),
}

/// Ia* per channel: the least-squares fit of direct + K·Ia to global.
pub fn best_fit_ambient(direct: &Image, ka: &Image, global: &Image) -> [f64; 3] {
    let mut num = [0.0f64; 3];
    let mut den = [0.0f64; 3];
    for ((d, k), g) in direct.pixels.iter().zip(&ka.pixels).zip(&global.pixels) {
        for c in 0..3 {
            num[c] += k[c] as f64 * (g[c] as f64 - d[c] as f64);
            den[c] += k[c] as f64 * k[c] as f64;
        }
    }
    [0, 1, 2].map(|c| if den[c] > 0.0 { num[c] / den[c] } else { 0.0 })
}

/// The standard error of `best_fit_ambient`: Var Ia* = Σ K²·(s²_G/n_G + s²_D/n_D) / (Σ K²)²,
/// with n_G and n_D the global and direct renders' spp (they differ when the
/// global image is a merged reference). s²/n is the variance of a pixel's
/// mean for independent samples only; for Sobol's stratified samples it is
/// about the independent sampler's variance at that spp, so the standard
/// error is then conservative: too large wherever Sobol beats independent
/// samples (`sampler.rs` has the identity).
pub fn best_fit_ambient_standard_error(
    direct_variance: &Image,
    direct_spp: u32,
    ka: &Image,
    global_variance: &Image,
    global_spp: u32,
) -> [f64; 3] {
    let mut num = [0.0f64; 3];
    let mut den = [0.0f64; 3];
    for ((k, vg), vd) in ka
        .pixels
        .iter()
        .zip(&global_variance.pixels)
        .zip(&direct_variance.pixels)
    {
        for c in 0..3 {
            let k2 = k[c] as f64 * k[c] as f64;
            num[c] +=
                k2 * (vg[c] as f64 / f64::from(global_spp) + vd[c] as f64 / f64::from(direct_spp));
            den[c] += k2;
        }
    }
    [0, 1, 2].map(|c| {
        if den[c] > 0.0 {
            num[c].sqrt() / den[c]
        } else {
            0.0
        }
    })
}

/// K: the mean ka of the first hit over each pixel (what multiplies Ia
/// there in direct + K·Ia), at `settings`' spp and seed, rendered while
/// `keep_going()` (`None` where stopped). `illum view` renders it for its
/// live Ia* as `illum compare` does.
pub fn ambient_coefficient_image(
    world: &World,
    settings: &Settings,
    keep_going: &(dyn Fn() -> bool + Sync),
) -> Option<Rendered> {
    crate::render::render_with_while(world, settings, ambient_coefficient, keep_going)
}

/// The mean ka of the first hit over each pixel (what multiplies Ia there).
fn ambient_coefficient(
    world: &World,
    _settings: &Settings,
    ray: &Ray,
    _sampler: &mut Sampler,
    rays: &mut u64,
) -> Rgb {
    *rays += 1;
    match world.bvh().closest_hit(ray) {
        Some(hit) => world.materials()[world.surface_point(ray, &hit).material as usize].ka,
        None => Rgb::ZERO,
    }
}

/// Per pixel ‖global − local‖₁ / ‖global‖₁ (0 where both are black, 1 where only global is).
pub fn relative_error_map(local: &Image, global: &Image) -> Vec<f32> {
    local
        .pixels
        .iter()
        .zip(&global.pixels)
        .map(|(l, g)| {
            let diff = (*g - *l).abs().element_sum();
            let base = g.abs().element_sum();
            if base > 0.0 {
                diff / base
            } else if diff > 0.0 {
                1.0
            } else {
                0.0
            }
        })
        .collect()
}

fn error_canvas(map: &[f32], width: u32, height: u32) -> Canvas {
    let mut c = Canvas::new(width, height, [0, 0, 0]);
    for (i, e) in map.iter().enumerate() {
        c.put(i as u32 % width, i as u32 / width, viridis(*e));
    }
    c
}

/// A max_depth as reports write it: the number, or "no limit" for −1.
pub fn depth_label(d: i32) -> String {
    if d < 0 {
        "no limit".into()
    } else {
        d.to_string()
    }
}

fn file_depth(d: i32) -> String {
    if d < 0 { "inf".into() } else { d.to_string() }
}

fn summary(name: &str, mode: Mode, max_depth: Option<i32>, r: &Rendered) -> RenderSummary {
    RenderSummary {
        name: name.into(),
        mode: mode.name(),
        max_depth,
        seconds: r.stats.wall.as_secs_f64(),
        rays: r.stats.rays,
        mrays_per_second: r.stats.mrays_per_second(),
        mean_radiance: r.image.mean_f64(),
        non_finite_samples: r.stats.non_finite_samples,
    }
}

/// The scene as both modes can render it alike: the physical reading, Phong
/// shading and shadow rays (what the global mode must use), with a note for
/// each setting of the scene's this overrides; `who` names the command in them.
pub fn comparable(scene: &Scene, who: &str) -> (Scene, Vec<String>) {
    let mut notes = Vec::new();
    let mut scene = scene.clone();
    if scene.model != Model::Physical {
        notes.push(format!(
            "the scene asks for the classic model; {who} uses the physical reading on both sides"
        ));
        scene.model = Model::Physical;
    }
    if scene.render.shading != Shading::Phong {
        notes.push(format!(
            "the scene asks for {:?} shading; {who} uses Phong shading",
            scene.render.shading
        ));
        scene.render.shading = Shading::Phong;
    }
    if !scene.render.shadows {
        notes.push(format!(
            "the scene turns shadows off; {who} traces shadow rays, as the global mode must"
        ));
        scene.render.shadows = true;
    }
    (scene, notes)
}

/// The global side read from the merged reference at `path` instead of
/// rendered: its image and variance, its spp, and the report's note. Refused
/// unless it is of `scene` at the comparison's global settings (mode global,
/// the scene's size and max_depth, Phong shading, shadows, the physical
/// reading; `parts::merged_reference::check_matches`).
fn merged_global(
    path: &Path,
    scene: &Scene,
) -> Result<(Rendered, u32, String, SamplerKind), CompareError> {
    let wanted = crate::parts::PartSettings::of(scene, Mode::Global);
    let r = crate::parts::merged_reference::read_reference(path, scene, &wanted, "the comparison")
        .map_err(CompareError::Reference)?;
    let s = &r.info.settings;
    let note = format!(
        "the global image is the merged reference {} ({} spp, seed {}, {} sampler), not rendered here",
        path.display(),
        s.spp,
        s.seed,
        s.sampler
    );
    let stats = crate::render::RenderStats {
        rays: r.info.rays,
        non_finite_samples: r.info.dropped_samples,
        ..Default::default()
    };
    let global = Rendered {
        image: r.image,
        variance: r.variance,
        stats,
    };
    // A name this illum does not know is read as Sobol: its note is the cautious one.
    let sampler = SamplerKind::from_name(&s.sampler).unwrap_or(SamplerKind::Sobol);
    Ok((global, s.spp, note, sampler))
}

/// Renders the comparison of `scene` (its `[render]` already carries the
/// command line's overrides) and writes every file into `dir`. `renderer`
/// renders one image of a world at some settings (the command line wraps it
/// in a progress bar).
pub fn compare(
    scene: &Scene,
    options: &CompareOptions,
    dir: &Path,
    renderer: &mut dyn FnMut(&World, &Settings, Mode, &str) -> Rendered,
) -> Result<CompareReport, CompareError> {
    std::fs::create_dir_all(dir).map_err(|e| CompareError::Io {
        path: dir.display().to_string(),
        message: e.to_string(),
    })?;
    let (scene, mut notes) = comparable(scene, "the comparison");
    let world = World::build(&scene)?;
    let ambient = world.ambient();
    let settings = Settings::of(&scene.render);
    let without_ambient = Settings {
        ambient: false,
        ..settings
    };

    let local = renderer(&world, &settings, Mode::Local, "local");
    // The local image's terms (aov.rs: emission, ambient, diffuse, specular, visibility).
    let terms = crate::aov::render_terms(&world, &settings, &|| true)
        .expect("an uncancelled render gives its terms");
    let direct = renderer(&world, &without_ambient, Mode::Local, "direct");
    let ka = ambient_coefficient_image(&world, &settings, &|| true).expect("not cancelled");
    let (global, global_spp, global_sampler) = match &options.reference {
        _ if options.global.is_some() => {
            let given = options.global.clone().expect("matched as given");
            notes.push(given.note);
            (given.rendered, given.spp, given.sampler)
        }
        None => (
            renderer(&world, &settings, Mode::Global, "global"),
            scene.render.spp,
            scene.render.sampler,
        ),
        Some(path) => {
            let (global, spp, note, sampler) = merged_global(path, &scene)?;
            notes.push(note);
            (global, spp, sampler)
        }
    };
    if scene.render.sampler == SamplerKind::Sobol || global_sampler == SamplerKind::Sobol {
        notes.push(
            "the standard error of Ia* is from the per-pixel sample variance, which for the Sobol \
             sampler is about the independent sampler's: an over-estimate (conservative)"
                .into(),
        );
    }
    let indirect = global.image.sub(&direct.image);

    let mut renders = vec![
        summary("local", Mode::Local, None, &local),
        summary("direct", Mode::Local, None, &direct),
        summary(
            "global",
            Mode::Global,
            Some(scene.render.max_depth),
            &global,
        ),
    ];

    let best = best_fit_ambient(&direct.image, &ka.image, &global.image);
    let best_rgb = Rgb::new(best[0] as f32, best[1] as f32, best[2] as f32);
    let best_local = direct.image.zip_map(&ka.image, |d, k| d + k * best_rgb);
    let global_sum: f64 = global
        .image
        .pixels
        .iter()
        .map(|p| p.element_sum() as f64)
        .sum();
    let indirect_sum: f64 = indirect.pixels.iter().map(|p| p.element_sum() as f64).sum();

    // Files: the renders. Every PNG (local, global, the strip's panels, the
    // ladder) shares one exposure, so that local and global are seen at the
    // same brightness: the user's, or the one that puts the global image's
    // log-average luminance at middle grey (Reinhard's key value).
    let tonemap = options.tonemap;
    let (exposure, exposure_from) = match options.exposure {
        Some(e) => (e, "--exposure".to_string()),
        None => (
            key_exposure(&global.image),
            format!(
                "the global image's log-average luminance at {KEY_VALUE} (Reinhard et al. 2002's key value)"
            ),
        ),
    };
    write_image(&local.image, &dir.join("local.exr"), exposure, tonemap)?;
    write_image(&local.image, &dir.join("local.png"), exposure, tonemap)?;
    write_image(&global.image, &dir.join("global.exr"), exposure, tonemap)?;
    write_image(&global.image, &dir.join("global.png"), exposure, tonemap)?;
    write_image(&direct.image, &dir.join("direct.exr"), exposure, tonemap)?;
    write_image(&indirect, &dir.join("indirect.exr"), exposure, tonemap)?;
    crate::aov::write_terms(dir, &terms).map_err(|message| CompareError::Io {
        path: dir.display().to_string(),
        message,
    })?;

    // The error map with its colour bar, and the strip.
    let (w, h) = (global.image.width, global.image.height);
    let error_map = relative_error_map(&local.image, &global.image);
    let errors = error_canvas(&error_map, w, h);
    let bar = Canvas::colour_bar(w, "|global - local| / global", ["0", "50%", ">=100%"]);
    let error_with_bar = errors.above(&bar);
    write_png_rgb8(
        &dir.join("error.png"),
        error_with_bar.width,
        error_with_bar.height,
        &error_with_bar.rgb,
    )?;
    let strip = Canvas::labelled_strip(&[
        (
            "local".into(),
            Canvas::from_image(&local.image, exposure, tonemap),
        ),
        (
            "global".into(),
            Canvas::from_image(&global.image, exposure, tonemap),
        ),
        (
            "indirect".into(),
            Canvas::from_image(&indirect, exposure, tonemap),
        ),
        ("error".into(), error_with_bar),
    ]);
    write_png_rgb8(
        &dir.join("compare.png"),
        strip.width,
        strip.height,
        &strip.rgb,
    )?;

    // The bounce ladder.
    let mut ladder = Vec::new();
    let mut ladder_panels = Vec::new();
    let mut previous = [0.0f64; 3];
    for &d in &options.ladder {
        let at_depth = Settings {
            max_depth: d,
            ..settings
        };
        let r = renderer(
            &world,
            &at_depth,
            Mode::Global,
            &format!("depth {}", depth_label(d)),
        );
        write_image(
            &r.image,
            &dir.join(format!("ladder_depth_{}.exr", file_depth(d))),
            exposure,
            tonemap,
        )?;
        let mean = r.image.mean_f64();
        ladder.push(LadderStep {
            max_depth: d,
            mean_radiance: mean,
            added: [0, 1, 2].map(|c| mean[c] - previous[c]),
            fraction_of_last: 0.0,
        });
        previous = mean;
        renders.push(summary(
            &format!("ladder depth {}", depth_label(d)),
            Mode::Global,
            Some(d),
            &r,
        ));
        ladder_panels.push((
            format!("depth {}", depth_label(d)),
            Canvas::from_image(&r.image, exposure, tonemap),
        ));
    }
    if let Some(last) = ladder.last().map(|s| s.mean_radiance.iter().sum::<f64>()) {
        for step in &mut ladder {
            step.fraction_of_last = if last > 0.0 {
                step.mean_radiance.iter().sum::<f64>() / last
            } else {
                0.0
            };
        }
        let strip = Canvas::labelled_strip(&ladder_panels);
        write_png_rgb8(
            &dir.join("ladder.png"),
            strip.width,
            strip.height,
            &strip.rgb,
        )?;
    }

    let report = CompareReport {
        scene: scene.path.display().to_string(),
        width: scene.render.width,
        height: scene.render.height,
        spp: scene.render.spp,
        max_depth: scene.render.max_depth,
        seed: scene.render.seed,
        renders,
        exposure,
        exposure_from,
        scene_ambient: ambient.to_array().map(f64::from),
        indirect_fraction: if global_sum > 0.0 {
            indirect_sum / global_sum
        } else {
            0.0
        },
        local_vs_global: error_figures(&local.image, &global.image),
        direct_vs_global: error_figures(&direct.image, &global.image),
        best_fit_ambient: best,
        best_fit_ambient_standard_error: best_fit_ambient_standard_error(
            &direct.variance,
            scene.render.spp,
            &ka.image,
            &global.variance,
            global_spp,
        ),
        best_fit_vs_global: error_figures(&best_local, &global.image),
        ladder,
        notes,
    };
    let json = serde_json::to_string_pretty(&report).expect("the report serialises");
    write_bytes_atomically(&dir.join("report.json"), json.as_bytes())?;
    write_bytes_atomically(
        &dir.join("report.html"),
        report_html(&report, dir)?.as_bytes(),
    )?;
    Ok(report)
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn rgb(v: [f64; 3]) -> String {
    format!("{:.4}, {:.4}, {:.4}", v[0], v[1], v[2])
}

/// One self-contained page: the pictures embedded as data URIs, the numbers in tables.
fn report_html(r: &CompareReport, dir: &Path) -> Result<String, CompareError> {
    let embed = |name: &str| -> Result<String, CompareError> {
        let path = dir.join(name);
        let bytes = std::fs::read(&path).map_err(|e| CompareError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Ok(format!(
            "<img alt=\"{name}\" src=\"data:image/png;base64,{}\">",
            base64::engine::general_purpose::STANDARD.encode(bytes)
        ))
    };
    let mut html = String::new();
    html += "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n";
    html += &format!("<title>illum compare: {}</title>\n", escape(&r.scene));
    html += "<style>body{font-family:sans-serif;margin:2em;background:#fafafa;color:#222}\
             table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 10px;text-align:right}\
             th{background:#eee}td:first-child,th:first-child{text-align:left}img{max-width:100%;image-rendering:pixelated}</style>\n";
    html += "</head><body>\n";
    html += &format!("<h1>Local against global: {}</h1>\n", escape(&r.scene));
    html += &format!(
        "<p>{}×{} pixels, {} samples per pixel, global max_depth {}, seed {}. Both sides use the physical Phong BRDF \
         (MODEL.md); <em>indirect</em> = global − direct is the light that travels between surfaces, which the local \
         model replaces by the ambient term.</p>\n",
        r.width,
        r.height,
        r.spp,
        depth_label(r.max_depth),
        r.seed
    );
    for note in &r.notes {
        html += &format!("<p><strong>Note:</strong> {}</p>\n", escape(note));
    }
    html += &format!(
        "<p>Every picture is shown at one exposure, {:+.2} stops ({}).</p>\n",
        r.exposure,
        escape(&r.exposure_from)
    );
    html += &embed("compare.png")?;
    html += "\n<h2>Numbers</h2>\n<table>\n<tr><th>figure</th><th>value</th></tr>\n";
    html += &format!(
        "<tr><td>indirect share of the global image's energy</td><td>{:.1} %</td></tr>\n",
        100.0 * r.indirect_fraction
    );
    html += &format!(
        "<tr><td>ambient in the scene, Ia</td><td>{}</td></tr>\n",
        rgb(r.scene_ambient)
    );
    html += &format!(
        "<tr><td>best-fit ambient Ia* (± standard error)</td><td>{} (± {})</td></tr>\n",
        rgb(r.best_fit_ambient),
        rgb(r.best_fit_ambient_standard_error)
    );
    for (name, e) in [
        ("local (scene's ambient) vs global", r.local_vs_global),
        ("direct (no ambient) vs global", r.direct_vs_global),
        ("local with Ia* vs global", r.best_fit_vs_global),
    ] {
        html += &format!(
            "<tr><td>{name}: RMSE / relMSE</td><td>{:.5} / {:.5}</td></tr>\n",
            e.rmse, e.relmse
        );
    }
    html += "</table>\n<h2>Renders</h2>\n<table>\n<tr><th>render</th><th>mean radiance (R, G, B)</th><th>seconds</th><th>rays</th><th>Mrays/s</th></tr>\n";
    for s in &r.renders {
        html += &format!(
            "<tr><td>{}</td><td>{}</td><td>{:.3}</td><td>{}</td><td>{:.2}</td></tr>\n",
            escape(&s.name),
            rgb(s.mean_radiance),
            s.seconds,
            s.rays,
            s.mrays_per_second
        );
    }
    html += "</table>\n";
    if !r.ladder.is_empty() {
        html += "<h2>Bounce by bounce</h2>\n";
        html += &embed("ladder.png")?;
        html += "\n<table>\n<tr><th>max_depth</th><th>mean radiance</th><th>added by this depth</th><th>share of the last</th></tr>\n";
        for s in &r.ladder {
            html += &format!(
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.1} %</td></tr>\n",
                depth_label(s.max_depth),
                rgb(s.mean_radiance),
                rgb(s.added),
                100.0 * s.fraction_of_last
            );
        }
        html += "</table>\n";
    }
    html += "<h2>Relative error</h2>\n";
    html += &embed("error.png")?;
    html += "\n</body></html>\n";
    Ok(html)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn least_squares_ambient_recovers_a_known_offset() {
        // global = direct + K·(0.3, 0.2, 0.1) exactly.
        let direct = Image::from_fn(4, 4, |x, y| Vec3::splat((x + y) as f32 * 0.1));
        let ka = Image::from_fn(4, 4, |x, _| Vec3::splat(0.2 + 0.1 * x as f32));
        let global = direct.zip_map(&ka, |d, k| d + k * Vec3::new(0.3, 0.2, 0.1));
        let ia = best_fit_ambient(&direct, &ka, &global);
        for (got, want) in ia.iter().zip([0.3, 0.2, 0.1]) {
            assert!((got - want).abs() < 1e-6, "{ia:?}");
        }
    }

    /// Var Ia* = Σ K²·(s²_G/n_G + s²_D/n_D) / (Σ K²)² with each render's own
    /// spp: 4 pixels of K = 1, s²_G = 2 at 16 spp, s²_D = 0.5 at 4 spp:
    /// √(4 · (2/16 + 0.5/4)) / 4 = 0.25; the spp swapped, √(4 · (2/4 + 0.5/16)) / 4.
    #[test]
    fn ambient_standard_error_weighs_each_render_by_its_own_spp() {
        let variance = |v: f32| Image::filled(2, 2, Vec3::splat(v));
        let (direct, global) = (variance(0.5), variance(2.0));
        let ka = Image::filled(2, 2, Vec3::ONE);
        let se = best_fit_ambient_standard_error(&direct, 4, &ka, &global, 16);
        assert_eq!(se, [0.25; 3]);
        let swapped = best_fit_ambient_standard_error(&direct, 16, &ka, &global, 4);
        let want = (4.0f64 * (2.0 / 4.0 + 0.5 / 16.0)).sqrt() / 4.0;
        assert!(
            swapped.iter().all(|s| (s - want).abs() < 1e-15),
            "{swapped:?}"
        );
    }

    #[test]
    fn error_figures_by_hand() {
        let a = Image::filled(2, 1, Vec3::splat(1.1));
        let b = Image::filled(2, 1, Vec3::splat(1.0));
        let e = error_figures(&a, &b);
        assert!((e.rmse - 0.1).abs() < 1e-6);
        assert!((e.relmse - 0.01 / 1.01).abs() < 1e-6);
    }

    #[test]
    fn relative_error_map_cases() {
        let l = Image::from_pixels(3, 1, vec![Vec3::splat(0.5), Vec3::ZERO, Vec3::ZERO]);
        let g = Image::from_pixels(3, 1, vec![Vec3::splat(1.0), Vec3::ZERO, Vec3::ONE]);
        assert_eq!(relative_error_map(&l, &g), vec![0.5, 0.0, 1.0]);
    }
}
