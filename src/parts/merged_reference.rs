//! What `illum merge` writes beside its image so that a later `illum sweep
//! --reference` or `illum compare --reference` knows the image's samples and
//! noise, and can refuse it when it is of another scene or other settings.
//!
//! # The sidecar
//! `illum merge PART... -o NAME.exr` writes NAME.exr, NAME.var.exr (the
//! per-pixel unbiased sample variance) and NAME.json, each whole or not at
//! all (a temporary file renamed). A sidecar, rather than custom attributes in
//! the EXR's header, because the sweep already reads its reference's noise
//! from a REF.json beside REF.exr (the one a sweep writes when it renders its
//! reference, [`crate::sweep::ReferenceInfo`]): the merged JSON is a superset
//! of that one (`path`, `rendered`, `spp`, `max_depth`, `seconds`,
//! `noise_rmse`), so the sweep reads either, and `jq` or any JSON reader
//! reads it without an EXR library. Its further fields: `format`
//! ("illum merged render"), `variance` (the variance file's name, beside the
//! JSON), `scene`, `scene_hash`, `settings` (the parts' [`PartSettings`]),
//! `samples` [0, spp], `parts`, `rays`, `dropped_samples`.
//!
//! # The noise
//! `noise_rmse` is the reference's own noise in RMSE units: the standard
//! error of a pixel mean is √(s²/n) (s² the unbiased sample variance, n the
//! spp), and its RMS over the pixels and channels is √(mean(s²)/n)
//! ([`noise_rmse`], the same figure the sweep gives a reference it renders).
//!
//! # What a reference must match
//! A reference measures a render only if it has the same expected image:
//! the same scene content (`scene_hash`) and the same mode, size, max_depth,
//! shading, shadows and reading of the materials. Its spp, seed, sampler,
//! rr_depth and light_samples change its noise only (each is an unbiased
//! estimator of the same image), so they may differ.

use super::{Merged, PartSettings, scene_content_hash};
use crate::image::{Image, ImageError, read_exr, write_bytes_atomically};
use crate::scene::Scene;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The sidecar's `format`.
pub const FORMAT: &str = "illum merged render";

/// The sidecar NAME.json of a merged NAME.exr (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MergedInfo {
    pub format: String,
    /// The image, as `illum merge` was told to write it.
    pub path: String,
    /// False: not rendered by the sweep that reads it (the field of
    /// `sweep::ReferenceInfo`).
    pub rendered: bool,
    pub spp: Option<u32>,
    pub max_depth: Option<i32>,
    /// None: the parts' times are not known to the merge.
    pub seconds: Option<f64>,
    /// √(mean(s²)/spp); None for 1 spp (no variance).
    pub noise_rmse: Option<f64>,
    /// The variance image's file name, in the JSON's folder.
    pub variance: String,
    pub scene: String,
    pub scene_hash: String,
    pub settings: PartSettings,
    pub samples: [u32; 2],
    pub parts: usize,
    pub rays: u64,
    pub dropped_samples: u64,
}

/// The RMS over pixels and channels of the pixel means' standard errors,
/// √(mean(s²)/spp), of a render of `spp` samples whose per-pixel unbiased
/// sample variance is `variance`; None below 2 spp (no variance).
pub fn noise_rmse(variance: &Image, spp: u32) -> Option<f64> {
    let sum: f64 = variance.pixels.iter().map(|v| v.element_sum() as f64).sum();
    (spp > 1).then(|| (sum / (3 * variance.pixels.len().max(1)) as f64 / f64::from(spp)).sqrt())
}

/// Where the sidecar of the image at `image` goes: NAME.json beside NAME.exr
/// (where the sweep looks for its reference's REF.json).
pub fn info_path(image: &Path) -> PathBuf {
    image.with_extension("json")
}

/// The sidecar of `merged`, the merge of `parts` part files written to
/// `image` and `variance`.
pub fn info_of(merged: &Merged, image: &Path, variance: &Path, parts: usize) -> MergedInfo {
    let h = &merged.header;
    MergedInfo {
        format: FORMAT.into(),
        path: image.display().to_string(),
        rendered: false,
        spp: Some(h.settings.spp),
        max_depth: Some(h.settings.max_depth),
        seconds: None,
        noise_rmse: noise_rmse(&merged.variance, h.settings.spp),
        variance: variance
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        scene: h.scene.clone(),
        scene_hash: h.scene_hash.clone(),
        settings: h.settings.clone(),
        samples: [0, h.settings.spp],
        parts,
        rays: merged.rays,
        dropped_samples: merged.dropped_samples,
    }
}

/// Writes the sidecar of a merge, whole or not at all.
pub fn write_info(image: &Path, info: &MergedInfo) -> Result<(), ImageError> {
    let json = serde_json::to_string_pretty(info).expect("the merge's figures serialise");
    write_bytes_atomically(&info_path(image), json.as_bytes())
}

/// The sidecar beside `image`, if `illum merge` wrote one: None when there is
/// no NAME.json or it is another JSON (an earlier sweep's REF.json); an error,
/// naming the file, when it says it is a merge's and cannot be read as one.
pub fn read_info(image: &Path) -> Result<Option<MergedInfo>, String> {
    let path = info_path(image);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let value: serde_json::Value = match serde_json::from_str(&text) {
        Ok(v) => v,
        Err(_) => return Ok(None),
    };
    if value.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
        return Ok(None);
    }
    serde_json::from_value(value).map(Some).map_err(|e| {
        format!(
            "{}: a merged render's sidecar that cannot be read: {e}",
            path.display()
        )
    })
}

/// The settings of a reference that change its expected image, as
/// (name, value) pairs: what [`check_matches`] compares.
fn expectation(s: &PartSettings) -> [(&'static str, String); 8] {
    [
        ("mode", s.mode.clone()),
        ("width", s.width.to_string()),
        ("height", s.height.to_string()),
        ("max_depth", s.max_depth.to_string()),
        ("shading", s.shading.clone()),
        ("shadows", s.shadows.to_string()),
        ("keep_coefficients", s.keep_coefficients.to_string()),
        ("model", s.model.clone()),
    ]
}

/// Refuses the merged reference `info` (of the image at `image`) for a
/// render of `scene` with `wanted`'s settings, unless it is of the same scene
/// content and has the same expected image (the module documentation says
/// which settings count). `who` names the command ("the sweep").
pub fn check_matches(
    image: &Path,
    info: &MergedInfo,
    scene: &Scene,
    wanted: &PartSettings,
    who: &str,
) -> Result<(), String> {
    let (hash, _) = scene_content_hash(scene)?;
    if info.scene_hash != hash {
        return Err(format!(
            "{}: a reference of another scene: it was merged from parts of {} ({}), and {who} renders {} ({hash}); render the reference from this scene",
            image.display(),
            info.scene,
            info.scene_hash,
            scene.path.display()
        ));
    }
    let differing: Vec<String> = expectation(&info.settings)
        .into_iter()
        .zip(expectation(wanted))
        .filter(|(a, b)| a.1 != b.1)
        .map(|((name, a), (_, b))| format!("{name} {a} against {b}"))
        .collect();
    if !differing.is_empty() {
        return Err(format!(
            "{}: a reference of other settings ({}: the reference's against what {who} measures); render it with {who}'s settings",
            image.display(),
            differing.join(", ")
        ));
    }
    Ok(())
}

/// A merged reference read back: the image, its variance and its sidecar.
pub struct MergedReference {
    pub image: Image,
    pub variance: Image,
    pub info: MergedInfo,
}

/// Reads the merged reference at `image` with its sidecar and variance,
/// refusing it (see [`check_matches`]) unless it suits `scene` at `wanted`;
/// the errors name the files.
pub fn read_reference(
    image: &Path,
    scene: &Scene,
    wanted: &PartSettings,
    who: &str,
) -> Result<MergedReference, String> {
    let info = read_info(image)?.ok_or_else(|| {
        format!(
            "{}: not a merged render: {who} needs the {} that `illum merge` writes beside it (its spp, settings and scene)",
            image.display(),
            info_path(image).display()
        )
    })?;
    check_matches(image, &info, scene, wanted, who)?;
    let variance_path = image.with_file_name(&info.variance);
    let read = |path: &Path, what: &str| {
        let img = read_exr(path).map_err(|e| e.to_string())?;
        if (img.width, img.height) != (wanted.width, wanted.height) {
            return Err(format!(
                "{}: {what} is {}×{} pixels, its sidecar says {}×{}",
                path.display(),
                img.width,
                img.height,
                wanted.width,
                wanted.height
            ));
        }
        Ok(img)
    };
    Ok(MergedReference {
        image: read(image, "the image")?,
        variance: read(&variance_path, "the variance")?,
        info,
    })
}
