//! `illum sweep`: speed against error. The scene is rendered in each mode
//! (and, for the global mode, at each max_depth) at a rising number of
//! samples per pixel; every render's wall time, rays and error against a
//! reference go into `sweep.csv`, `sweep.json` and the chart `sweep.png`.
//!
//! - The reference is an EXR the user gives (read by [`read_exr`], the same
//!   code as everywhere else), or one the sweep renders first: global mode,
//!   `reference_spp` samples, at the deepest of the curves' max_depth (−1 if
//!   any is −1; the scene's without `--max-depth`) unless `reference_depth`
//!   says otherwise ([`reference::reference_depth`]), with a seed of its own so
//!   that its noise is independent of the renders it judges, and always the
//!   independent sampler, whose per-pixel variance gives its noise exactly.
//! - The curves: each mode, depth and sampler; without samplers, the default
//!   one (Sobol: what `illum render` renders).
//! - The reference's own noise must be at most a third of the smallest error
//!   measured against it, or the sweep is refused after its renders, before
//!   it writes any result ([`reference::check_reference`]); where that noise is
//!   unknown (an EXR without its REF.json), the results say they are unverified.
//! - Each render's error: RMSE, relMSE, FLIP, and the robust relMSE (relMSE
//!   with ε = 0.01 and the largest 0.01 % of per-pixel errors left out,
//!   [`robust_relmse`]), which a few fireflies cannot rule. The time to
//!   Mitsuba's errors, the Pareto front and the target error are all in the
//!   robust relMSE (by RMSE only against an old 4-column Mitsuba CSV, which
//!   has no robust column; a note says so).
//! - The sweep ends with the Pareto front of all its renders (error against
//!   time) and, given a target error, the least model that reaches it
//!   ([`front`]).
//! - As in `illum compare`, both modes use the physical reading, Phong
//!   shading and shadow rays, so the local mode's error is its distance from
//!   the truth, not a difference of conventions.
//! - Before the timed renders, each mode renders once at 1 spp, untimed
//!   (the first render of a process pays for the thread pool and cold caches).
//! - Each render's noise is known from its per-pixel sample variance:
//!   noise² = mean(variance) / spp (over pixels and channels), and so is the
//!   reference's when the sweep renders it. Since error² = bias² + noise² +
//!   reference noise² (independent samples), the bias left at a curve's last
//!   point is sqrt(max(0, rmse² − noise² − reference noise²)). For the local
//!   model this is its distance from the truth: the curve flattens where its
//!   own noise falls below that bias, and more samples no longer help. Under
//!   the Sobol sampler the per-pixel variance over-estimates a render's noise
//!   (it is about the independent sampler's at the same spp: `sampler.rs`),
//!   so a Sobol curve's noise is conservative (high), its bias estimate low,
//!   and the spp from which it is flat found late.

use crate::image::{ImageError, Tonemap, read_exr, write_bytes_atomically, write_image};
use crate::metrics::{error_figures, flip_mean, robust_relmse};
use crate::render::{Mode, Rendered, Settings};
use crate::sampler::SamplerKind;
use crate::scene::Scene;
use crate::world::{BuildError, World};
use serde::Serialize;
use std::path::{Path, PathBuf};

pub mod front;
pub mod reference;

pub use front::{TargetReport, pareto_front, target};
pub use reference::{ReferenceCheck, check_reference, reference_depth};

/// What `illum sweep` takes besides the scene.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Samples per pixel, rendered in this order for every curve.
    pub spp: Vec<u32>,
    pub modes: Vec<Mode>,
    /// The global mode's max_depth values (one curve each); empty: the scene's.
    pub max_depths: Vec<i32>,
    /// The samplers (one curve each per mode and depth); empty: the default one.
    pub samplers: Vec<SamplerKind>,
    /// Seconds one curve may spend: once its renders add up to this, its
    /// larger spp are skipped (and listed in the notes).
    pub time_budget: Option<f64>,
    /// An EXR of the truth; `None`: render one first.
    pub reference: Option<PathBuf>,
    /// Samples per pixel of the reference the sweep renders.
    pub reference_spp: u32,
    /// max_depth of the reference the sweep renders; None: the deepest
    /// curve's ([`reference_depth`]).
    pub reference_depth: Option<i32>,
    /// Mitsuba's curve (variant, spp, seconds, error[, robust_relmse]), as
    /// `tests/mitsuba/sweep_mitsuba.py` writes it.
    pub mitsuba_csv: Option<PathBuf>,
    /// A robust relMSE to reach: the sweep names the least model that does.
    pub target_error: Option<f64>,
}

/// One render of the sweep.
#[derive(Clone, Debug, Serialize)]
pub struct SweepPoint {
    /// Its curve's label ([`Curve::label`]).
    pub curve: String,
    pub mode: &'static str,
    /// Global mode only.
    pub max_depth: Option<i32>,
    pub sampler: &'static str,
    pub spp: u32,
    pub seconds: f64,
    pub rays: u64,
    pub mrays_per_second: f64,
    /// Camera samples (pixels × spp) per second.
    pub samples_per_second: f64,
    pub rmse: f64,
    pub relmse: f64,
    /// relMSE without the largest 0.01 % of per-pixel errors (metrics.rs).
    pub robust_relmse: f64,
    /// Mean LDR-FLIP of the PNG a user would see (metrics.rs).
    pub flip: f64,
    /// sqrt(mean(variance) / spp): the render's own noise, in RMSE units
    /// (None at 1 spp, where one sample says nothing of its variance). For
    /// the Sobol sampler an over-estimate: about the independent sampler's.
    pub noise_rmse: Option<f64>,
}

/// One point of Mitsuba's curve.
#[derive(Clone, Debug, Serialize)]
pub struct MitsubaPoint {
    pub variant: String,
    pub spp: u32,
    pub seconds: f64,
    /// RMSE against the same reference.
    pub error: f64,
    /// Its robust relMSE against the same reference (None: an old CSV of
    /// four columns).
    pub robust_relmse: Option<f64>,
}

/// The error a time-to-equal-error ratio is taken in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    Rmse,
    RobustRelmse,
}

impl Metric {
    /// A render's error in this metric.
    pub fn of(self, p: &SweepPoint) -> f64 {
        match self {
            Metric::Rmse => p.rmse,
            Metric::RobustRelmse => p.robust_relmse,
        }
    }

    /// A Mitsuba render's error in this metric (None: not in its CSV).
    pub fn of_mitsuba(self, m: &MitsubaPoint) -> Option<f64> {
        match self {
            Metric::Rmse => Some(m.error),
            Metric::RobustRelmse => m.robust_relmse,
        }
    }

    /// "RMSE", "robust relMSE".
    pub fn name(self) -> &'static str {
        match self {
            Metric::Rmse => "RMSE",
            Metric::RobustRelmse => "robust relMSE",
        }
    }
}

/// The time a curve takes to reach an error of Mitsuba's.
#[derive(Clone, Debug, Serialize)]
pub struct EqualError {
    pub curve: String,
    /// The error both are measured in: the robust relMSE, or RMSE where
    /// Mitsuba's CSV has no robust column.
    pub metric: Metric,
    /// False where the reference's noise is unknown: the errors may be the
    /// reference's own noise, and the ratio then means nothing.
    pub verified: bool,
    pub mitsuba_spp: u32,
    pub mitsuba_seconds: f64,
    /// Mitsuba's error there, in `metric`.
    pub error: f64,
    /// When the curve first gets that low: interpolated in log-log between
    /// the two renders around the crossing.
    pub seconds: f64,
}

/// When the points (in rising spp) first reach `error` in `metric`: log-log
/// interpolation between the last render above it and the first at or below
/// it (that render's time where an error is 0); None if none gets there.
pub fn seconds_to_error(points: &[&SweepPoint], error: f64, metric: Metric) -> Option<f64> {
    let k = points.iter().position(|p| metric.of(p) <= error)?;
    let at = points[k];
    let Some(before) = k.checked_sub(1).map(|j| points[j]) else {
        return Some(at.seconds);
    };
    let (e0, e1) = (metric.of(before), metric.of(at));
    if !(error > 0.0 && e1 > 0.0) {
        return Some(at.seconds);
    }
    let f = (e0.ln() - error.ln()) / (e0.ln() - e1.ln());
    Some((before.seconds.ln() + f * (at.seconds.ln() - before.seconds.ln())).exp())
}

/// Where the reference came from. A sweep that renders its reference also
/// writes this beside it (DIR/reference.json), and a later sweep given that
/// EXR reads it back, so the reference's noise stays known.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct ReferenceInfo {
    pub path: String,
    /// True when this sweep rendered it.
    pub rendered: bool,
    pub spp: Option<u32>,
    pub max_depth: Option<i32>,
    pub seconds: Option<f64>,
    /// Its own noise in RMSE units, when known (the sweep rendered it).
    pub noise_rmse: Option<f64>,
}

/// A curve's summary: its last point, the bias left there, and (local mode)
/// where it flattens.
#[derive(Clone, Debug, Serialize)]
pub struct CurveSummary {
    pub label: String,
    pub mode: &'static str,
    pub max_depth: Option<i32>,
    pub sampler: &'static str,
    pub last_spp: u32,
    pub last_rmse: f64,
    /// sqrt(max(0, rmse² − noise² − reference noise²)) at the last point
    /// (noise taken as 0 when unknown: a sweep that ends at 1 spp).
    pub bias_rmse: f64,
    /// The first spp whose own noise is below the bias: from there on the
    /// curve is flat (None: it never got there).
    pub flattens_at_spp: Option<u32>,
    /// Slope of log(rmse) against log(seconds) over the curve's points past
    /// its first (Monte Carlo without bias: −0.5).
    pub slope: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SweepReport {
    pub scene: String,
    pub width: u32,
    pub height: u32,
    pub seed: u64,
    pub reference: ReferenceInfo,
    /// The reference's noise against the smallest error ([`check_reference`]).
    pub reference_check: ReferenceCheck,
    pub points: Vec<SweepPoint>,
    pub curves: Vec<CurveSummary>,
    /// For each global curve, the first of its renders that is closer to the
    /// reference than the local model can ever get (its bias): (label, seconds, spp).
    pub global_beats_local: Vec<(String, f64, u32)>,
    /// For each global curve of the deepest max_depth (Mitsuba's) and each of
    /// Mitsuba's renders, the time the curve takes to reach that render's
    /// error (when given Mitsuba's curve), in the robust relMSE (RMSE for an
    /// old CSV without it).
    pub time_to_mitsuba_error: Vec<EqualError>,
    pub mitsuba: Vec<MitsubaPoint>,
    /// The renders no other beats on both time and robust relMSE, by time.
    pub pareto_front: Vec<SweepPoint>,
    /// The least model that reaches `--target-error` (None: not given).
    pub target: Option<TargetReport>,
    pub notes: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("{0}")]
    Build(#[from] BuildError),
    #[error("{0}")]
    Image(#[from] ImageError),
    #[error("{path}: {message}")]
    Input { path: String, message: String },
    /// The reference is too noisy for the errors it is to measure, or (a
    /// merged one) of another scene or other settings.
    #[error("{0}")]
    Refused(String),
}

/// One curve of the sweep: a mode, its depth (global mode) and a sampler.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Curve {
    pub mode: Mode,
    pub max_depth: Option<i32>,
    pub sampler: SamplerKind,
}

impl Curve {
    /// "local", "global, max_depth 8", "global, no depth limit, sobol": a
    /// Sobol curve is named, an independent one is not (as before Sobol became
    /// the default, so that the labels of older sweep.json files mean the same).
    pub fn label(&self) -> String {
        let mut label = match (self.mode, self.max_depth) {
            (Mode::Global, Some(d)) if d < 0 => "global, no depth limit".to_string(),
            (Mode::Global, Some(d)) => format!("global, max_depth {d}"),
            _ => self.mode.name().to_string(),
        };
        if self.sampler != SamplerKind::Independent {
            label += &format!(", {}", self.sampler.name());
        }
        label
    }
}

/// sqrt(mean over pixels and channels of variance / spp); None at 1 spp.
fn noise_rmse(r: &Rendered, spp: u32) -> Option<f64> {
    crate::parts::merged_reference::noise_rmse(&r.variance, spp)
}

/// Parses a spp list already split at commas: numbers, and `...` to go on
/// doubling (or by the ratio of the two numbers before it) up to the next
/// number: `1,2,4,...,1024`.
pub fn expand_spp(items: &[String]) -> Result<Vec<u32>, String> {
    let mut out: Vec<u32> = Vec::new();
    let mut pending_ellipsis = false;
    for item in items.iter().map(|s| s.trim()) {
        if item == "..." {
            if out.is_empty() || pending_ellipsis {
                return Err("`...` must follow a number".into());
            }
            pending_ellipsis = true;
            continue;
        }
        let n: u32 = item
            .parse()
            .map_err(|_| format!("{item:?} is not a whole number of samples"))?;
        if n == 0 {
            return Err("samples per pixel must be at least 1".into());
        }
        if pending_ellipsis {
            let last = *out.last().expect("checked above");
            let ratio = match out.len() {
                1 => 2,
                k => (last / out[k - 2].max(1)).max(2),
            };
            let mut next = last.saturating_mul(ratio);
            while next < n {
                out.push(next);
                next = next.saturating_mul(ratio);
            }
            pending_ellipsis = false;
        }
        if out.last().is_some_and(|&last| n <= last) {
            return Err(format!(
                "the list must rise: {n} after {}",
                out.last().unwrap()
            ));
        }
        out.push(n);
    }
    if pending_ellipsis {
        return Err("`...` must be followed by the last number".into());
    }
    if out.is_empty() {
        return Err("no samples per pixel given".into());
    }
    Ok(out)
}

/// The header of Mitsuba's curve as `sweep_mitsuba.py` writes it: `error`
/// is the RMSE; `robust_relmse` the robust relMSE (metrics.rs).
pub const MITSUBA_CSV_HEADER: &str = "variant,spp,seconds,error,robust_relmse";

/// Reads Mitsuba's curve: a header [`MITSUBA_CSV_HEADER`], or the older
/// `variant,spp,seconds,error` (no robust relMSE), and one row per render.
pub fn read_mitsuba_csv(path: &Path) -> Result<Vec<MitsubaPoint>, SweepError> {
    let err = |line: usize, message: String| SweepError::Input {
        path: format!("{}:{line}", path.display()),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| SweepError::Input {
        path: path.display().to_string(),
        message: format!("cannot read: {e}"),
    })?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(err(
            1,
            format!("empty file; expected the header {MITSUBA_CSV_HEADER}"),
        ));
    };
    let header_text = header
        .split(',')
        .map(str::trim)
        .collect::<Vec<_>>()
        .join(",");
    let width = match header_text.as_str() {
        MITSUBA_CSV_HEADER => 5,
        "variant,spp,seconds,error" => 4,
        _ => {
            return Err(err(
                1,
                format!(
                    "header must be {MITSUBA_CSV_HEADER} (or the older variant,spp,seconds,error), got {header:?}"
                ),
            ));
        }
    };
    let mut points = Vec::new();
    for (i, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != width {
            return Err(err(
                i + 1,
                format!("expected {width} fields, got {}", fields.len()),
            ));
        }
        let number = |k: usize, name: &str| -> Result<f64, SweepError> {
            match fields[k].parse::<f64>() {
                Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
                _ => Err(err(
                    i + 1,
                    format!("{name}: {:?} is not a finite number ≥ 0", fields[k]),
                )),
            }
        };
        let spp = fields[1]
            .parse::<u32>()
            .map_err(|_| err(i + 1, format!("spp: {:?} is not a whole number", fields[1])))?;
        let (seconds, error) = (number(2, "seconds")?, number(3, "error")?);
        let robust_relmse = match width {
            5 => Some(number(4, "robust_relmse")?),
            _ => None,
        };
        if seconds <= 0.0 {
            return Err(err(
                i + 1,
                "seconds: must be above 0 (the chart's axis is logarithmic)".into(),
            ));
        }
        points.push(MitsubaPoint {
            variant: fields[0].to_string(),
            spp,
            seconds,
            error,
            robust_relmse,
        });
    }
    Ok(points)
}

/// The seed of the reference the sweep renders: not the renders' own, so
/// that its noise is independent of theirs.
pub fn reference_seed(seed: u64) -> u64 {
    seed ^ 0x5EED_0F7E_F00D
}

/// Runs the sweep and writes DIR/sweep.{csv,json,png} (and DIR/reference.exr
/// with its reference.json when it renders the reference). `renderer`
/// renders a world in a mode with a label (the command line puts a progress
/// bar around it). A sweep whose reference is too noisy for its errors is
/// refused ([`SweepError::Refused`]) after its renders and before it writes
/// sweep.*: nothing but the reference is written then.
pub fn sweep(
    scene: &Scene,
    options: &SweepOptions,
    dir: &Path,
    renderer: &mut dyn FnMut(&World, &Settings, Mode, &str) -> Rendered,
) -> Result<SweepReport, SweepError> {
    std::fs::create_dir_all(dir).map_err(|e| SweepError::Input {
        path: dir.display().to_string(),
        message: format!("cannot create folder: {e}"),
    })?;
    let (scene, mut notes) = crate::compare::comparable(scene, "the sweep");
    let mitsuba = match &options.mitsuba_csv {
        Some(p) => read_mitsuba_csv(p)?,
        None => Vec::new(),
    };
    let world = World::build(&scene)?;
    let settings = Settings::of(&scene.render);
    let (width, height) = (world.width(), world.height());

    // The reference.
    let (reference, reference_info) = match &options.reference {
        Some(path) => {
            let depth = reference_depth(
                options.reference_depth,
                &options.max_depths,
                scene.render.max_depth,
            );
            given_reference(path, &scene, depth)?
        }
        None => {
            let depth = reference_depth(
                options.reference_depth,
                &options.max_depths,
                scene.render.max_depth,
            );
            let reference_settings = Settings {
                spp: options.reference_spp,
                max_depth: depth,
                seed: reference_seed(settings.seed),
                sampler: SamplerKind::Independent,
                ..settings
            };
            let r = renderer(&world, &reference_settings, Mode::Global, "reference");
            let path = dir.join("reference.exr");
            write_image(&r.image, &path, 0.0, Tonemap::Clamp)?;
            let info = ReferenceInfo {
                path: path.display().to_string(),
                rendered: true,
                spp: Some(options.reference_spp),
                max_depth: Some(depth),
                seconds: Some(r.stats.wall.as_secs_f64()),
                noise_rmse: noise_rmse(&r, options.reference_spp),
            };
            let json =
                serde_json::to_string_pretty(&info).expect("the reference's figures serialise");
            write_bytes_atomically(&path.with_extension("json"), json.as_bytes())?;
            (r.image, info)
        }
    };

    let curves = curves_of(&scene, options);
    // One untimed 1-spp render per mode first: the first render of a process
    // also pays for the thread pool's start and cold caches, which would
    // bend the curves at their first point.
    let warm_up = Settings { spp: 1, ..settings };
    for &mode in &options.modes {
        renderer(&world, &warm_up, mode, &format!("{} warm-up", mode.name()));
    }
    let pixels = f64::from(width) * f64::from(height);
    let mut points = Vec::new();
    for curve in &curves {
        let (mode, max_depth, label) = (curve.mode, curve.max_depth, curve.label());
        let curve_settings = Settings {
            max_depth: max_depth.unwrap_or(scene.render.max_depth),
            sampler: curve.sampler,
            ..settings
        };
        let mut spent = 0.0;
        for (k, &spp) in options.spp.iter().enumerate() {
            if let Some(budget) = options.time_budget
                && spent >= budget
            {
                notes.push(format!("{label}: the time budget ({budget} s) was spent after {spent:.2} s; skipped spp {:?}", &options.spp[k..]));
                break;
            }
            let r = renderer(
                &world,
                &Settings {
                    spp,
                    ..curve_settings
                },
                mode,
                &format!("{label}, {spp} spp"),
            );
            let seconds = r.stats.wall.as_secs_f64();
            spent += seconds;
            let e = error_figures(&r.image, &reference);
            points.push(SweepPoint {
                curve: label.clone(),
                mode: mode.name(),
                max_depth,
                sampler: curve.sampler.name(),
                spp,
                seconds,
                rays: r.stats.rays,
                mrays_per_second: r.stats.mrays_per_second(),
                samples_per_second: pixels * f64::from(spp) / seconds.max(1e-9),
                rmse: e.rmse,
                relmse: e.relmse,
                robust_relmse: robust_relmse(&r.image, &reference),
                flip: flip_mean(&r.image, &reference, 0.0, Tonemap::Clamp),
                noise_rmse: noise_rmse(&r, spp),
            });
        }
    }

    // Is the reference good enough for these errors? Refused before any result is written.
    let (smallest_rmse, smallest_at) = smallest_error(&points, &mitsuba);
    let reference_check = check_reference(&reference_info, smallest_rmse, &smallest_at)
        .map_err(SweepError::Refused)?;
    if !reference_check.verified {
        notes.push(reference::unknown_noise_note(
            &reference_info.path,
            &reference_check,
        ));
    }

    let curve_summaries: Vec<CurveSummary> = curves
        .iter()
        .filter_map(|c| summarise(&points, c, reference_info.noise_rmse.unwrap_or(0.0)))
        .collect();
    let global_beats_local = match curve_summaries.iter().find(|c| c.mode == "local") {
        Some(local) => curve_summaries
            .iter()
            .filter(|c| c.mode == "global")
            .filter_map(|c| {
                let first = points
                    .iter()
                    .find(|p| p.curve == c.label && p.rmse < local.bias_rmse)?;
                Some((c.label.clone(), first.seconds, first.spp))
            })
            .collect(),
        None => Vec::new(),
    };

    // Mitsuba's curve is of the deepest global curve's depth (benches/sweep.sh
    // renders it so): the shallower curves end at their own bias instead.
    let deepest = curve_summaries
        .iter()
        .filter_map(|c| c.max_depth)
        .max_by_key(|&d| if d < 0 { i32::MAX } else { d });
    let deepest_curves: Vec<String> = curve_summaries
        .iter()
        .filter(|c| c.mode == "global" && c.max_depth == deepest)
        .map(|c| c.label.clone())
        .collect();
    let metric = if mitsuba.iter().all(|m| m.robust_relmse.is_some()) {
        Metric::RobustRelmse
    } else {
        notes.push(
            "Mitsuba's CSV has no robust_relmse column (an older sweep_mitsuba.py): the time-to-equal-error ratios are by RMSE, \
             which a few fireflies can rule; rerun tests/mitsuba/sweep_mitsuba.py for the robust relMSE"
                .into(),
        );
        Metric::Rmse
    };
    let mut time_to_mitsuba_error = Vec::new();
    for label in &deepest_curves {
        let own: Vec<&SweepPoint> = points.iter().filter(|p| &p.curve == label).collect();
        for m in &mitsuba {
            let Some(error) = metric.of_mitsuba(m) else {
                continue;
            };
            if let Some(seconds) = seconds_to_error(&own, error, metric) {
                time_to_mitsuba_error.push(EqualError {
                    curve: label.clone(),
                    metric,
                    verified: reference_check.verified,
                    mitsuba_spp: m.spp,
                    mitsuba_seconds: m.seconds,
                    error,
                    seconds,
                });
            }
        }
    }

    let labels: Vec<String> = curve_summaries.iter().map(|c| c.label.clone()).collect();
    let report = SweepReport {
        scene: scene.path.display().to_string(),
        width,
        height,
        seed: scene.render.seed,
        reference: reference_info,
        reference_check,
        pareto_front: pareto_front(&points),
        target: options
            .target_error
            .map(|e| target(&points, &labels, &deepest_curves, e)),
        points,
        curves: curve_summaries,
        global_beats_local,
        time_to_mitsuba_error,
        mitsuba,
        notes,
    };
    write_bytes_atomically(&dir.join("sweep.csv"), sweep_csv(&report).as_bytes())?;
    let json = serde_json::to_string_pretty(&report).expect("the report serialises");
    write_bytes_atomically(&dir.join("sweep.json"), json.as_bytes())?;
    let png = crate::plot::sweep_chart(&report);
    crate::image::write_png_rgb8(&dir.join("sweep.png"), png.width, png.height, &png.rgb)?;
    Ok(report)
}

/// A reference the user gives: of the scene's size, finite, and with its
/// noise from the REF.json beside it when an earlier sweep wrote one, or its
/// spp, noise and settings from the one `illum merge` wrote; a merged one of
/// another scene, or of other settings than a global render at `depth`, is
/// refused (`parts::merged_reference::check_matches`).
fn given_reference(
    path: &Path,
    scene: &Scene,
    depth: i32,
) -> Result<(crate::image::Image, ReferenceInfo), SweepError> {
    let (width, height) = (scene.render.width, scene.render.height);
    let input = |message: String| SweepError::Input {
        path: path.display().to_string(),
        message,
    };
    if let Some(merged) = crate::parts::merged_reference::read_info(path).map_err(input)? {
        let mut at_depth = scene.clone();
        at_depth.render.max_depth = depth;
        let wanted = crate::parts::PartSettings::of(&at_depth, Mode::Global);
        crate::parts::merged_reference::check_matches(path, &merged, scene, &wanted, "the sweep")
            .map_err(SweepError::Refused)?;
    }
    let img = read_exr(path)?;
    if (img.width, img.height) != (width, height) {
        return Err(SweepError::Input {
            path: path.display().to_string(),
            message: format!(
                "the reference is {}×{} pixels but the scene renders {width}×{height}; pass --width {} --height {} or another reference",
                img.width, img.height, img.width, img.height
            ),
        });
    }
    if let Some(i) = img.pixels.iter().position(|p| !p.is_finite()) {
        return Err(SweepError::Input {
            path: path.display().to_string(),
            message: format!(
                "pixel ({}, {}) is not finite",
                i as u32 % width,
                i as u32 / width
            ),
        });
    }
    // A reference that an earlier sweep rendered says how noisy it is
    // in the REF.json beside it.
    let info = std::fs::read_to_string(path.with_extension("json"))
        .ok()
        .and_then(|text| serde_json::from_str::<ReferenceInfo>(&text).ok())
        .map(|saved| ReferenceInfo {
            path: path.display().to_string(),
            rendered: false,
            ..saved
        })
        .unwrap_or(ReferenceInfo {
            path: path.display().to_string(),
            rendered: false,
            spp: None,
            max_depth: None,
            seconds: None,
            noise_rmse: None,
        });
    Ok((img, info))
}

/// The sweep's curves: each mode, each of its depths (global mode), each sampler.
fn curves_of(scene: &Scene, options: &SweepOptions) -> Vec<Curve> {
    let samplers = if options.samplers.is_empty() {
        vec![SamplerKind::default()]
    } else {
        options.samplers.clone()
    };
    let mut curves: Vec<Curve> = Vec::new();
    for &mode in &options.modes {
        let depths: Vec<Option<i32>> = match mode {
            Mode::Local => vec![None],
            Mode::Global if options.max_depths.is_empty() => vec![Some(scene.render.max_depth)],
            Mode::Global => options.max_depths.iter().map(|&d| Some(d)).collect(),
        };
        for max_depth in depths {
            curves.extend(samplers.iter().map(|&sampler| Curve {
                mode,
                max_depth,
                sampler,
            }));
        }
    }
    curves
}

/// The smallest RMSE measured against the reference, the sweep's renders'
/// and Mitsuba's, and which render it is (∞ and "" when there is none).
fn smallest_error(points: &[SweepPoint], mitsuba: &[MitsubaPoint]) -> (f64, String) {
    let ours = points
        .iter()
        .map(|p| (p.rmse, format!("{}, {} spp", p.curve, p.spp)));
    let theirs = mitsuba
        .iter()
        .map(|m| (m.error, format!("Mitsuba 3 {}, {} spp", m.variant, m.spp)));
    ours.chain(theirs)
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or((f64::INFINITY, String::new()))
}

/// A curve's last point, its bias and where it flattens.
fn summarise(points: &[SweepPoint], curve: &Curve, reference_noise: f64) -> Option<CurveSummary> {
    let label = curve.label();
    let own: Vec<&SweepPoint> = points.iter().filter(|p| p.curve == label).collect();
    let last = own.last()?;
    let bias =
        (last.rmse.powi(2) - last.noise_rmse.unwrap_or(0.0).powi(2) - reference_noise.powi(2))
            .max(0.0)
            .sqrt();
    let flattens_at_spp = own
        .iter()
        .find(|p| p.noise_rmse.is_some_and(|n| n < bias))
        .map(|p| p.spp);
    // Least-squares slope in log-log over the points past the first (the
    // first render pays the thread pool's start).
    let fit: Vec<(f64, f64)> = own
        .iter()
        .skip(1)
        .filter(|p| p.rmse > 0.0)
        .map(|p| (p.seconds.max(1e-9).ln(), p.rmse.ln()))
        .collect();
    let slope = (fit.len() >= 2).then(|| {
        let n = fit.len() as f64;
        let (mx, my) = (
            fit.iter().map(|p| p.0).sum::<f64>() / n,
            fit.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let sxx: f64 = fit.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let sxy: f64 = fit.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        if sxx > 0.0 { sxy / sxx } else { f64::NAN }
    });
    Some(CurveSummary {
        label,
        mode: curve.mode.name(),
        max_depth: curve.max_depth,
        sampler: curve.sampler.name(),
        last_spp: last.spp,
        last_rmse: last.rmse,
        bias_rmse: bias,
        flattens_at_spp,
        slope: slope.filter(|s| s.is_finite()),
    })
}

/// sweep.csv: one row per render.
pub fn sweep_csv(report: &SweepReport) -> String {
    let mut s = String::from(
        "mode,max_depth,sampler,spp,seconds,rays,mrays_per_second,samples_per_second,rmse,relmse,robust_relmse,flip,noise_rmse\n",
    );
    for p in &report.points {
        let depth = p.max_depth.map(|d| d.to_string()).unwrap_or_default();
        s += &format!(
            "{},{depth},{},{},{:.6},{},{:.3},{:.1},{:.6e},{:.6e},{:.6e},{:.6},{}\n",
            p.mode,
            p.sampler,
            p.spp,
            p.seconds,
            p.rays,
            p.mrays_per_second,
            p.samples_per_second,
            p.rmse,
            p.relmse,
            p.robust_relmse,
            p.flip,
            p.noise_rmse.map(|n| format!("{n:.6e}")).unwrap_or_default()
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strings(s: &str) -> Vec<String> {
        s.split(',').map(String::from).collect()
    }

    #[test]
    fn spp_lists_expand_their_ellipsis() {
        assert_eq!(
            expand_spp(&strings("1,2,4,...,64")).unwrap(),
            vec![1, 2, 4, 8, 16, 32, 64]
        );
        assert_eq!(expand_spp(&strings("1,...,8")).unwrap(), vec![1, 2, 4, 8]);
        assert_eq!(
            expand_spp(&strings("1,4,...,64")).unwrap(),
            vec![1, 4, 16, 64]
        );
        assert_eq!(
            expand_spp(&strings("1,2,...,100")).unwrap(),
            vec![1, 2, 4, 8, 16, 32, 64, 100]
        );
        assert_eq!(expand_spp(&strings("3, 5")).unwrap(), vec![3, 5]);
        assert!(
            expand_spp(&strings("...,4"))
                .unwrap_err()
                .contains("must follow a number")
        );
        assert!(
            expand_spp(&strings("1,2,..."))
                .unwrap_err()
                .contains("followed by the last number")
        );
        assert!(
            expand_spp(&strings("4,2"))
                .unwrap_err()
                .contains("must rise")
        );
        assert!(
            expand_spp(&strings("0,2"))
                .unwrap_err()
                .contains("at least 1")
        );
        assert!(
            expand_spp(&strings("1,x"))
                .unwrap_err()
                .contains("\"x\" is not a whole number")
        );
    }

    fn point(
        mode: &'static str,
        spp: u32,
        seconds: f64,
        rmse: f64,
        noise: Option<f64>,
    ) -> SweepPoint {
        SweepPoint {
            curve: mode.to_string(),
            mode,
            max_depth: None,
            sampler: "independent",
            spp,
            seconds,
            rays: 0,
            mrays_per_second: 0.0,
            samples_per_second: 0.0,
            rmse,
            relmse: 0.0,
            robust_relmse: rmse * rmse,
            flip: 0.0,
            noise_rmse: noise,
        }
    }

    #[test]
    fn a_biased_curve_reports_its_bias_and_where_it_flattens() {
        // bias 0.1, noise 0.4 / sqrt(spp): rmse² = 0.01 + 0.16 / spp.
        let pts: Vec<SweepPoint> = [1u32, 4, 16, 64, 256]
            .iter()
            .map(|&n| {
                let noise = 0.4 / (n as f64).sqrt();
                point(
                    "local",
                    n,
                    n as f64,
                    (0.01 + noise * noise).sqrt(),
                    (n > 1).then_some(noise),
                )
            })
            .collect();
        let c = summarise(
            &pts,
            &Curve {
                mode: Mode::Local,
                max_depth: None,
                sampler: SamplerKind::Independent,
            },
            0.0,
        )
        .unwrap();
        assert!((c.bias_rmse - 0.1).abs() < 1e-12, "{}", c.bias_rmse);
        // Noise (unknown at 1 spp) 0.2, 0.1, 0.05: first below 0.1 at 64 spp.
        assert_eq!(c.flattens_at_spp, Some(64));
        assert!(c.slope.unwrap() > -0.5 && c.slope.unwrap() < 0.0);
    }

    #[test]
    fn an_unbiased_curve_falls_as_one_over_root_time() {
        let pts: Vec<SweepPoint> = [1u32, 2, 4, 8, 16]
            .iter()
            .map(|&n| {
                point(
                    "global",
                    n,
                    0.1 * n as f64,
                    0.3 / (n as f64).sqrt(),
                    Some(0.3 / (n as f64).sqrt()),
                )
            })
            .collect();
        let c = summarise(
            &pts,
            &Curve {
                mode: Mode::Global,
                max_depth: None,
                sampler: SamplerKind::Independent,
            },
            0.0,
        )
        .unwrap();
        assert!((c.slope.unwrap() + 0.5).abs() < 1e-9);
        assert!(c.bias_rmse < 1e-6);
        assert_eq!(c.flattens_at_spp, None);
    }

    #[test]
    fn the_time_to_an_error_is_interpolated_in_log_log() {
        // rmse = 0.4/√t: 0.1 is reached at t = 16, between the renders at 8 and 32.
        let pts: Vec<SweepPoint> = [2.0f64, 8.0, 32.0]
            .iter()
            .map(|&t| point("global", 1, t, 0.4 / t.sqrt(), None))
            .collect();
        let refs: Vec<&SweepPoint> = pts.iter().collect();
        let rmse = Metric::Rmse;
        assert!((seconds_to_error(&refs, 0.1, rmse).unwrap() - 16.0).abs() < 1e-9);
        assert_eq!(seconds_to_error(&refs, 0.5, rmse), Some(2.0));
        assert_eq!(seconds_to_error(&refs, 0.01, rmse), None);
        // The same in the robust relMSE (here rmse²: 0.16/t): 0.01 at t = 16.
        let robust = Metric::RobustRelmse;
        assert!((seconds_to_error(&refs, 0.01, robust).unwrap() - 16.0).abs() < 1e-9);
        assert_eq!(seconds_to_error(&refs, 1e-4, robust), None);
    }

    #[test]
    fn mitsuba_csv_errors_name_the_line_and_column() {
        let dir = std::env::temp_dir().join(format!("illum-sweep-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let good = write(
            "good.csv",
            "variant,spp,seconds,error\nllvm_ad_rgb,4,0.12,0.05\nllvm_ad_rgb,16,0.3,0.025\n",
        );
        // The older form, of four columns: no robust relMSE.
        let pts = read_mitsuba_csv(&good).unwrap();
        assert_eq!(pts.len(), 2);
        assert_eq!((pts[1].spp, pts[1].seconds, pts[1].error), (16, 0.3, 0.025));
        assert_eq!(pts[1].robust_relmse, None);
        let robust = write(
            "robust.csv",
            "variant,spp,seconds,error,robust_relmse\nllvm_ad_rgb,4,0.12,0.05,0.0031\n",
        );
        let pts = read_mitsuba_csv(&robust).unwrap();
        assert_eq!((pts[0].error, pts[0].robust_relmse), (0.05, Some(0.0031)));
        let short = write(
            "short.csv",
            "variant,spp,seconds,error,robust_relmse\nllvm_ad_rgb,4,0.12,0.05\n",
        );
        let e = read_mitsuba_csv(&short).unwrap_err().to_string();
        assert!(e.ends_with("short.csv:2: expected 5 fields, got 4"), "{e}");
        let bad = write(
            "bad.csv",
            "variant,spp,seconds,error\nllvm_ad_rgb,4,0.12,0.05\nllvm_ad_rgb,16,fast,0.025\n",
        );
        let e = read_mitsuba_csv(&bad).unwrap_err().to_string();
        assert!(
            e.ends_with("bad.csv:3: seconds: \"fast\" is not a finite number ≥ 0"),
            "{e}"
        );
        let header = write("header.csv", "spp,seconds\n1,2\n");
        let e = read_mitsuba_csv(&header).unwrap_err().to_string();
        assert!(
            e.contains("header.csv:1: header must be variant,spp,seconds,error,robust_relmse (or the older variant,spp,seconds,error), got \"spp,seconds\""),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
