//! Reading scene files (`../shared/SCENE_FORMAT.md`) into [`Scene`].
//!
//! # Approach
//!
//! 1. serde + toml deserialise the text into private `Raw*` structs that
//!    mirror the file one to one. Every struct is `deny_unknown_fields`, every
//!    value that is checked later is wrapped in [`toml::Spanned`], so that its
//!    byte range, and with it its line, is known. Fixed-length arrays use a
//!    visitor of their own that refuses extra elements (serde's `[T; N]`
//!    silently ignores them).
//! 2. A toml error (syntax, unknown field, wrong type, missing field) keeps
//!    toml's message text; its line comes from the error's byte span, and its
//!    field path (`objects[2].radius`) from finding that span in toml's spanned
//!    document tree ([`toml::de::DeTable`]); where even that fails (a syntax
//!    error the parser could not recover from) the path is guessed from the
//!    text: the last `[table]` / `[[array]]` header above the error and the key
//!    on its line.
//! 3. The raw structs are validated and converted to the contract types of
//!    `super` (plain data, every default filled in, every direction
//!    normalised). Each check is an error of its own, naming the field.
//!
//! Every error is a [`SceneError`], displayed as `{file}:{line}: {field}: {message}`.
//! No input makes this module panic: numbers are checked for finiteness and
//! for the f32 range before any arithmetic, vectors for length before any
//! normalisation.
//!
//! # Rules and where they come from
//!
//! * Fields, defaults and units: SCENE_FORMAT.md; meaning of each number:
//!   MODEL.md. "An unknown field, a wrong type, a value out of range or a
//!   missing file is an error that names the file, the line and the field,
//!   never a panic and never a silent default" (SCENE_FORMAT.md).
//! * "Directions (`direction`, `up`, a rotation `axis`) need not be unit length:
//!   they are normalised; a zero-length one is an error" (SCENE_FORMAT.md).
//! * A scene needs `[camera]` and at least one object (SCENE_FORMAT.md).
//! * Material `ka` defaults to `kd` (MODEL.md): to the final kd, after the preset
//!   and the fields beside it, unless `ka` is given or a preset gave one (every
//!   preset does).
//! * Colours are arrays of three numbers (integers or floats), each finite and
//!   ≥ 0 (MODEL.md). As a convenience a single number `c` means the grey
//!   `[c, c, c]`; the same holds for `scale` (SCENE_FORMAT.md: `scale = 0.3`).
//! * Lights also accept `diffuse` and `specular` (RGB, optional): the classic
//!   model's separate I_d and I_s (MODEL.md: "A light's I_d and I_s default to
//!   its one colour"). They are not in SCENE_FORMAT.md; an ambient light takes
//!   only `intensity`.
//! * A spot's `cutoff` is the half-angle of the cone in (0, 180], default 20 as
//!   in Mitsuba; `beam_width` in (0, cutoff]; `exponent` ≥ 0 (MODEL.md).
//! * An analytic sphere's `to_world` must be a similarity (uniform scale,
//!   no shear; checked with a relative tolerance of 1e-4), since the renderer
//!   intersects it as a sphere; a tessellated one may be scaled freely.
//!
//! Where the spec is silent this module follows Mitsuba 3 and says so:
//!
//! * `[camera]` `eye`/`target`/`up` become `to_world` exactly as Mitsuba's
//!   `Transform4f::look_at` computes it; `matrix` is Mitsuba's `to_world`,
//!   written row by row. Like Mitsuba's `perspective` ("Scale factors in the
//!   camera-to-world transformation are not allowed!") a camera matrix must be
//!   a rotation (or reflection) and a translation: `M·Mᵀ = I` within 1e-3, as
//!   Mitsuba's `has_scale` tests it.
//! * `rr_depth` must be ≥ 1 (Mitsuba's path integrator refuses 0) and at
//!   most 1000 (with max_depth = -1 nothing else ends a path before it);
//!   pixels × spp × light_samples at most 2^40, as pixels × spp;
//!   `max_depth` is -1 or ≥ 1 (0 would render nothing).
//! * A transform `rotate` is Mitsuba's `Transform4f::rotate`: right-handed, the
//!   angle in degrees, counter-clockwise seen from the tip of the axis.
//!
//! Decisions of this module where neither says anything:
//!
//! * Every matrix (camera and object) must be affine: its last row is
//!   `[0, 0, 0, 1]`. A projective `to_world` means nothing to a ray tracer.
//! * A light's `position`, `direction` (or a spot's `target`) and
//!   `intensity`/`irradiance` have no default shown in SCENE_FORMAT.md and are
//!   required.
//! * A sphere's `tessellate = [rings, segments]` needs rings ≥ 2 and
//!   segments ≥ 3, and at most 2^24 quads.
//! * Errors about the file as a whole (unreadable, not UTF-8) name the field
//!   `<file>`; an unreadable file has line 0.

use std::collections::BTreeMap;
use std::fmt::{self, Write as _};
use std::marker::PhantomData;
use std::ops::Range;
use std::path::{Path, PathBuf};

use glam::{DMat3, DMat4, DVec3, Mat4, Vec3};
use serde::Deserialize;
use serde::de::{self, IgnoredAny, SeqAccess, Visitor};
use toml::Spanned;
use toml::de::{DeTable, DeValue};

use super::presets::{PRESET_NAMES, preset};
use super::{
    Camera, FovAxis, Light, Material, Model, Object, RenderSettings, Rgb, Scene, Shading, Shape,
};

// ---------------------------------------------------------------------------
// The error
// ---------------------------------------------------------------------------

/// What is wrong with a scene file, and where.
///
/// Displayed as `{file}:{line}: {field}: {message}`, e.g.
/// `scene.toml:7: materials.white.shininess: must be ≥ 0, got -1`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{}:{line}: {field}: {message}", file.display())]
pub struct SceneError {
    /// The scene file, as given to [`load_scene`] / [`parse_scene`].
    pub file: PathBuf,
    /// 1-based line; 0 when the file could not be read at all.
    pub line: usize,
    /// Dotted path of the field: `objects[2].radius`, `materials.gold.shininess`,
    /// `camera`, or `<file>` for the file as a whole.
    pub field: String,
    pub message: String,
}

/// Reads and parses the scene file `path` (see [`parse_scene`]). A file that
/// cannot be read, or is not UTF-8, is an error naming it.
pub fn load_scene(path: &Path) -> Result<Scene, SceneError> {
    let bytes = std::fs::read(path).map_err(|e| SceneError {
        file: path.to_path_buf(),
        line: 0,
        field: "<file>".into(),
        message: format!("cannot read the scene file: {e}"),
    })?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let line = 1 + e.as_bytes()[..at].iter().filter(|&&b| b == b'\n').count();
        SceneError {
            file: path.to_path_buf(),
            line,
            field: "<file>".into(),
            message: format!("not valid UTF-8 (at byte {at})"),
        }
    })?;
    parse_scene(&text, path)
}

/// Parses the scene `text`. `path` is where it came from: it names the file in
/// errors, and relative mesh paths are resolved against its folder (joined,
/// not canonicalised). Mesh files must exist.
pub fn parse_scene(text: &str, path: &Path) -> Result<Scene, SceneError> {
    let cx = Cx { text, file: path };
    let raw: RawScene = toml::from_str(text).map_err(|e| cx.toml_error(&e))?;
    cx.scene(raw)
}

/// The largest `rr_depth` (see `check_render`).
pub const MAX_RR_DEPTH: u32 = 1000;

/// `max_depth` in Mitsuba's convention: −1 (no limit) or at least 1 path
/// segment. The scene file's and the command line's rule.
pub fn check_max_depth(d: i32) -> Result<(), String> {
    if d < -1 || d == 0 {
        Err(format!("must be -1 (no limit) or ≥ 1, got {d}"))
    } else {
        Ok(())
    }
}

/// The limits on `[render]` (after the command line's overrides, too):
/// `Err((field, message))` names the first one broken, `field` being the name
/// inside `[render]` (`"width"`, …) or `""` for the image size as a whole.
pub fn check_render(r: &RenderSettings) -> Result<(), (&'static str, String)> {
    for (field, v) in [
        ("width", r.width),
        ("height", r.height),
        ("spp", r.spp),
        ("light_samples", r.light_samples),
    ] {
        if v == 0 {
            return Err((field, "must be ≥ 1, got 0".into()));
        }
    }
    check_max_depth(r.max_depth).map_err(|e| ("max_depth", e))?;
    if r.rr_depth == 0 {
        return Err(("rr_depth", "must be ≥ 1 (as in Mitsuba), got 0".into()));
    }
    // Without a depth limit only Russian roulette ends a path, and before
    // rr_depth nothing does: in a closed scene of albedo 1 a path would run
    // rr_depth bounces (4·10⁹ at most), a hang. 1000 bounds it.
    if r.rr_depth > MAX_RR_DEPTH {
        return Err((
            "rr_depth",
            format!(
                "must be at most {MAX_RR_DEPTH} (paths are never that long; a larger one could run without end), got {}",
                r.rr_depth
            ),
        ));
    }
    let pixels = u64::from(r.width) * u64::from(r.height);
    if pixels > 1 << 28 {
        return Err((
            "",
            format!(
                "image too large: {} × {} = {pixels} pixels, at most 2^28 = {}",
                r.width,
                r.height,
                1u64 << 28
            ),
        ));
    }
    let samples = u128::from(pixels) * u128::from(r.spp);
    if samples > 1 << 40 {
        return Err((
            "",
            format!(
                "too large: {} × {} pixels × {} spp = {samples} samples, at most 2^40 = {}",
                r.width,
                r.height,
                r.spp,
                1u64 << 40
            ),
        ));
    }
    // Shadow rays to area lights: spp × light_samples per pixel and light.
    let light_samples = u128::from(pixels) * u128::from(r.spp) * u128::from(r.light_samples);
    if light_samples > 1 << 40 {
        return Err((
            "light_samples",
            format!(
                "too large: {} × {} pixels × {} spp × {} light samples = {light_samples} shadow rays per area light, at most 2^40",
                r.width, r.height, r.spp, r.light_samples
            ),
        ));
    }
    Ok(())
}

/// Mitsuba 3's `Transform4f::look_at(origin, target, up)`: the camera looks
/// down its local +z towards `target`, local +y is up, local +x to the left.
/// The caller checks that `target - origin` is not zero and not parallel to `up`.
pub fn look_at(origin: Vec3, target: Vec3, up: Vec3) -> Mat4 {
    look_at_f64(origin.as_dvec3(), target.as_dvec3(), up.as_dvec3()).as_mat4()
}

fn look_at_f64(origin: DVec3, target: DVec3, up: DVec3) -> DMat4 {
    let dir = (target - origin).normalize();
    let left = up.cross(dir).normalize();
    let new_up = dir.cross(left);
    DMat4::from_cols(
        left.extend(0.0),
        new_up.extend(0.0),
        dir.extend(0.0),
        origin.extend(1.0),
    )
}

// ---------------------------------------------------------------------------
// Raw, file-shaped types
// ---------------------------------------------------------------------------

/// Exactly `N` elements (serde's `[T; N]` would ignore extra ones).
#[derive(Clone, Copy, Debug)]
struct Arr<T, const N: usize>([T; N]);

/// What the elements of an [`Arr`] are called in messages.
trait Elem {
    const WHAT: &'static str;
}
impl Elem for f64 {
    const WHAT: &'static str = "numbers";
}
impl Elem for u32 {
    const WHAT: &'static str = "integers";
}
impl<T, const N: usize> Elem for Arr<T, N> {
    const WHAT: &'static str = "arrays";
}

struct ArrVisitor<T, const N: usize>(PhantomData<T>);

impl<'de, T: Deserialize<'de> + Elem, const N: usize> Visitor<'de> for ArrVisitor<T, N> {
    type Value = Arr<T, N>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "an array of {N} {}", T::WHAT)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Self::Value, A::Error> {
        read_exact(seq, &self).map(Arr)
    }
}

/// Reads exactly `N` elements from `seq`, or says how many there were.
fn read_exact<'de, T: Deserialize<'de>, const N: usize, A: SeqAccess<'de>>(
    mut seq: A,
    expected: &dyn de::Expected,
) -> Result<[T; N], A::Error> {
    let mut items = Vec::with_capacity(N);
    while items.len() < N {
        match seq.next_element::<T>()? {
            Some(v) => items.push(v),
            None => return Err(de::Error::invalid_length(items.len(), expected)),
        }
    }
    let mut n = N;
    while seq.next_element::<IgnoredAny>()?.is_some() {
        n += 1;
    }
    if n != N {
        return Err(de::Error::invalid_length(n, expected));
    }
    items
        .try_into()
        .map_err(|_| de::Error::invalid_length(n, expected))
}

impl<'de, T: Deserialize<'de> + Elem, const N: usize> Deserialize<'de> for Arr<T, N> {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_seq(ArrVisitor::<T, N>(PhantomData))
    }
}

type V3 = Arr<f64, 3>;
type M4 = Arr<Arr<f64, 4>, 4>;

/// A colour or a scale: three numbers, or one for all three.
#[derive(Clone, Copy, Debug)]
struct NumOr3([f64; 3]);

impl<'de> Deserialize<'de> for NumOr3 {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = NumOr3;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an array of 3 numbers (or one number for all three)")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<NumOr3, E> {
                Ok(NumOr3([v as f64; 3]))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<NumOr3, E> {
                Ok(NumOr3([v as f64; 3]))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<NumOr3, E> {
                Ok(NumOr3([v; 3]))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<NumOr3, A::Error> {
                read_exact::<f64, 3, A>(seq, &self).map(NumOr3)
            }
        }
        d.deserialize_any(V)
    }
}

/// A table, and nothing else: serde's derived struct visitors also accept an
/// array (as a tuple of the fields), which gives confusing messages.
struct Tbl<T>(T);

impl<T> std::ops::Deref for Tbl<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Tbl<T> {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T>(PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = Tbl<T>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a table")
            }
            fn visit_map<A: de::MapAccess<'de>>(self, map: A) -> Result<Tbl<T>, A::Error> {
                T::deserialize(de::value::MapAccessDeserializer::new(map)).map(Tbl)
            }
        }
        d.deserialize_any(V(PhantomData))
    }
}

#[derive(Deserialize, Clone, Copy, Debug)]
#[serde(rename_all = "lowercase")]
enum ModelIn {
    Physical,
    Classic,
}

#[derive(Deserialize, Clone, Copy, Debug)]
#[serde(rename_all = "lowercase")]
enum ShadingIn {
    None,
    Flat,
    Gouraud,
    Phong,
}

#[derive(Deserialize, Clone, Copy, Debug)]
#[serde(rename_all = "lowercase")]
enum FovAxisIn {
    X,
    Y,
    Smaller,
    Larger,
}

#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum ShapeKind {
    Rectangle,
    Cube,
    Sphere,
    Disk,
    Mesh,
}

impl ShapeKind {
    fn name(self) -> &'static str {
        match self {
            ShapeKind::Rectangle => "rectangle",
            ShapeKind::Cube => "cube",
            ShapeKind::Sphere => "sphere",
            ShapeKind::Disk => "disk",
            ShapeKind::Mesh => "mesh",
        }
    }
}

#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum LightKind {
    Ambient,
    Point,
    Spot,
    Directional,
}

impl LightKind {
    fn name(self) -> &'static str {
        match self {
            LightKind::Ambient => "ambient",
            LightKind::Point => "point",
            LightKind::Spot => "spot",
            LightKind::Directional => "directional",
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    model: Option<ModelIn>,
    render: Option<Spanned<Tbl<RawRender>>>,
    camera: Option<Spanned<Tbl<RawCamera>>>,
    #[serde(default)]
    materials: BTreeMap<String, Spanned<Tbl<RawMaterial>>>,
    #[serde(default)]
    objects: Vec<Spanned<Tbl<RawObject>>>,
    #[serde(default)]
    lights: Vec<Spanned<Tbl<RawLight>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRender {
    width: Option<Spanned<u32>>,
    height: Option<Spanned<u32>>,
    spp: Option<Spanned<u32>>,
    max_depth: Option<Spanned<i32>>,
    rr_depth: Option<Spanned<u32>>,
    shading: Option<ShadingIn>,
    shadows: Option<bool>,
    light_samples: Option<Spanned<u32>>,
    seed: Option<u64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    eye: Option<Spanned<V3>>,
    target: Option<Spanned<V3>>,
    up: Option<Spanned<V3>>,
    fov: Option<Spanned<f64>>,
    fov_axis: Option<FovAxisIn>,
    matrix: Option<Spanned<M4>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMaterial {
    preset: Option<Spanned<String>>,
    ka: Option<Spanned<NumOr3>>,
    kd: Option<Spanned<NumOr3>>,
    ks: Option<Spanned<NumOr3>>,
    shininess: Option<Spanned<f64>>,
    emission: Option<Spanned<NumOr3>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObject {
    name: Option<String>,
    shape: ShapeKind,
    material: Option<Spanned<String>>,
    transform: Option<Spanned<Tbl<RawTransform>>>,
    // sphere
    center: Option<Spanned<V3>>,
    radius: Option<Spanned<f64>>,
    tessellate: Option<Spanned<Arr<u32, 2>>>,
    // mesh
    file: Option<Spanned<String>>,
    face_normals: Option<Spanned<bool>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTransform {
    matrix: Option<Spanned<M4>>,
    scale: Option<Spanned<NumOr3>>,
    rotate: Option<Spanned<Tbl<RawRotate>>>,
    translate: Option<Spanned<V3>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRotate {
    axis: Spanned<V3>,
    /// Degrees.
    angle: Spanned<f64>,
}

/// One `[[lights]]` table. Besides SCENE_FORMAT.md's fields, point, spot and
/// directional lights take optional `diffuse` and `specular` colours: the
/// classic model's separate I_d and I_s (MODEL.md: "A light's I_d and I_s
/// default to its one colour").
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLight {
    #[serde(rename = "type")]
    kind: LightKind,
    position: Option<Spanned<V3>>,
    intensity: Option<Spanned<NumOr3>>,
    attenuation: Option<Spanned<V3>>,
    direction: Option<Spanned<V3>>,
    target: Option<Spanned<V3>>,
    cutoff: Option<Spanned<f64>>,
    exponent: Option<Spanned<f64>>,
    beam_width: Option<Spanned<f64>>,
    irradiance: Option<Spanned<NumOr3>>,
    diffuse: Option<Spanned<NumOr3>>,
    specular: Option<Spanned<NumOr3>>,
}

// ---------------------------------------------------------------------------
// Messages: numbers and paths
// ---------------------------------------------------------------------------

/// A number as a person would write it: `-1`, `0.5`, `1e300`, `nan`, `inf`.
fn num(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf".into() } else { "-inf".into() }
    } else if v != 0.0 && (v.abs() >= 1e16 || v.abs() < 1e-5) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn nums(v: &[f64]) -> String {
    let mut s = String::from("[");
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        s.push_str(&num(*x));
    }
    s.push(']');
    s
}

/// A table key as a path segment: bare if TOML allows it bare, quoted otherwise.
fn seg(key: &str) -> String {
    if !key.is_empty()
        && key
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        key.to_owned()
    } else {
        format!("{key:?}")
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        seg(key)
    } else {
        format!("{path}.{}", seg(key))
    }
}

/// Finds the most specific key or value in `table` whose span contains `span`.
fn locate(table: &DeTable<'_>, span: &Range<usize>) -> Option<String> {
    let mut best: Option<(usize, String)> = None;
    walk_table(table, "", span, &mut best);
    best.map(|(_, p)| p)
}

fn consider(
    node: Range<usize>,
    path: &str,
    span: &Range<usize>,
    best: &mut Option<(usize, String)>,
) {
    let inside = node.start <= span.start && span.end <= node.end && node.start < node.end;
    if inside && best.as_ref().is_none_or(|(len, _)| node.len() <= *len) {
        *best = Some((node.len(), path.to_owned()));
    }
}

fn walk_table(
    table: &DeTable<'_>,
    path: &str,
    span: &Range<usize>,
    best: &mut Option<(usize, String)>,
) {
    for (k, v) in table.iter() {
        let p = join(path, k.get_ref());
        consider(k.span(), &p, span, best);
        walk_value(v, &p, span, best);
    }
}

fn walk_value(
    v: &Spanned<DeValue<'_>>,
    path: &str,
    span: &Range<usize>,
    best: &mut Option<(usize, String)>,
) {
    consider(v.span(), path, span, best);
    match v.get_ref() {
        DeValue::Table(t) => walk_table(t, path, span, best),
        DeValue::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                walk_value(e, &format!("{path}[{i}]"), span, best);
            }
        }
        _ => {}
    }
}

/// Best guess of the field at byte `pos` from the text alone: the last table
/// header above it and the key on its line (for syntax errors).
fn guess_field(text: &str, pos: usize) -> String {
    let bytes = text.as_bytes();
    let pos = pos.min(bytes.len());
    // '\n' never occurs inside a multi-byte character: these are char boundaries.
    let line_start = bytes[..pos]
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let line_end = bytes[pos..]
        .iter()
        .position(|&b| b == b'\n')
        .map_or(bytes.len(), |i| pos + i);
    let line = &text[line_start..line_end];
    let before = &text[..line_start];

    let header_of = |l: &str| -> Option<(bool, String)> {
        let l = l.trim();
        if let Some(rest) = l.strip_prefix("[[") {
            let name = rest.split("]]").next().unwrap_or("").trim();
            Some((true, name.to_owned()))
        } else if let Some(rest) = l.strip_prefix('[') {
            let name = rest.split(']').next().unwrap_or("").trim();
            Some((false, name.to_owned()))
        } else {
            None
        }
    };

    let on_header = header_of(line).is_some();
    let mut path = String::new();
    let header = header_of(line).or_else(|| before.lines().rev().find_map(header_of));
    if let Some((is_array, name)) = header {
        path = name.clone();
        if is_array {
            // The index of this [[name]]: how many came before it.
            let count = text[..line_end]
                .lines()
                .filter(|l| matches!(header_of(l), Some((true, ref n)) if *n == name))
                .count();
            let _ = write!(path, "[{}]", count.saturating_sub(1));
        }
    }
    if !on_header {
        // `key = …`, or a bare key with no `=` at all
        let key = match line.split_once('=') {
            Some((key, _)) => key.trim(),
            None => line.split_whitespace().next().unwrap_or(""),
        };
        let plausible = !key.is_empty()
            && key
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"_-.\"' ".contains(&b));
        if plausible {
            path = if path.is_empty() {
                key.to_owned()
            } else {
                format!("{path}.{key}")
            };
        }
    }
    path
}

// ---------------------------------------------------------------------------
// Validation and conversion
// ---------------------------------------------------------------------------

/// The file being read: for errors.
struct Cx<'a> {
    text: &'a str,
    file: &'a Path,
}

type Res<T> = Result<T, SceneError>;

/// A field's name, where it is in the file (if given), and which shapes or
/// light types have it.
type FieldOf<'a, K> = (&'a str, Option<Range<usize>>, K);

impl Cx<'_> {
    fn line(&self, pos: usize) -> usize {
        let bytes = self.text.as_bytes();
        1 + bytes[..pos.min(bytes.len())]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
    }

    fn err(&self, span: Range<usize>, field: &str, message: impl Into<String>) -> SceneError {
        SceneError {
            file: self.file.to_path_buf(),
            line: self.line(span.start),
            field: field.to_owned(),
            message: message.into(),
        }
    }

    /// A toml error, with its message, located by its span.
    fn toml_error(&self, e: &toml::de::Error) -> SceneError {
        let message = e.message().trim_end().to_owned();
        let span = e.span();
        let mut field = match &span {
            Some(s) => {
                let (tree, _) = DeTable::parse_recoverable(self.text);
                locate(tree.get_ref(), s).unwrap_or_else(|| guess_field(self.text, s.start))
            }
            None => String::new(),
        };
        if let Some(name) = message
            .strip_prefix("missing field `")
            .and_then(|r| r.split('`').next())
        {
            field = join(&field, name);
        }
        if field.is_empty() {
            field = "(top level)".into();
        }
        SceneError {
            file: self.file.to_path_buf(),
            line: span.map_or(1, |s| self.line(s.start)),
            field,
            message,
        }
    }

    /// A finite number in the f32 range, as f32.
    fn float(&self, v: f64, span: Range<usize>, field: &str) -> Res<f32> {
        if !v.is_finite() {
            return Err(self.err(
                span,
                field,
                format!("must be a finite number, got {}", num(v)),
            ));
        }
        if v.abs() > f64::from(f32::MAX) {
            return Err(self.err(
                span,
                field,
                format!("is too large (beyond the f32 range), got {}", num(v)),
            ));
        }
        Ok(v as f32)
    }

    fn number(&self, v: &Spanned<f64>, field: &str) -> Res<f32> {
        self.float(*v.get_ref(), v.span(), field)
    }

    /// Three finite numbers in the f32 range.
    fn triple(&self, v: &[f64; 3], span: Range<usize>, field: &str) -> Res<Vec3> {
        if v.iter().any(|x| !x.is_finite()) {
            return Err(self.err(span, field, format!("must be finite, got {}", nums(v))));
        }
        if v.iter().any(|x| x.abs() > f64::from(f32::MAX)) {
            return Err(self.err(
                span,
                field,
                format!("is too large (beyond the f32 range), got {}", nums(v)),
            ));
        }
        Ok(Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32))
    }

    fn point(&self, v: &Spanned<V3>, field: &str) -> Res<Vec3> {
        self.triple(&v.get_ref().0, v.span(), field)
    }

    /// A direction: finite and not zero-length; normalised.
    fn direction(&self, v: &Spanned<V3>, field: &str) -> Res<Vec3> {
        let p = self.point(v, field)?.as_dvec3();
        let len = p.length();
        if len == 0.0 {
            return Err(self.err(
                v.span(),
                field,
                format!("must not be zero-length, got {}", nums(&v.get_ref().0)),
            ));
        }
        Ok((p / len).as_vec3())
    }

    /// A colour: three (or one) finite numbers, each ≥ 0.
    fn colour(&self, v: &Spanned<NumOr3>, field: &str) -> Res<Rgb> {
        let raw = &v.get_ref().0;
        let c = self.triple(raw, v.span(), field)?;
        if c.min_element() < 0.0 {
            return Err(self.err(
                v.span(),
                field,
                format!("colour components must be ≥ 0, got {}", nums(raw)),
            ));
        }
        // -0 → +0
        Ok(c + Vec3::ZERO)
    }

    fn scene(&self, raw: RawScene) -> Res<Scene> {
        let model = match raw.model {
            None | Some(ModelIn::Physical) => Model::Physical,
            Some(ModelIn::Classic) => Model::Classic,
        };
        let render = self.render(raw.render)?;
        let camera = raw.camera.map(|c| self.camera(c)).transpose()?;

        // File order: toml's map is sorted by key, the spans are not.
        let mut raw_materials: Vec<(String, Spanned<Tbl<RawMaterial>>)> =
            raw.materials.into_iter().collect();
        raw_materials.sort_by_key(|(_, m)| m.span().start);
        let materials = raw_materials
            .iter()
            .map(|(k, m)| self.material(k, m))
            .collect::<Res<Vec<_>>>()?;

        let objects = raw
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| self.object(i, o, &materials))
            .collect::<Res<Vec<_>>>()?;
        let lights = raw
            .lights
            .iter()
            .enumerate()
            .map(|(i, l)| self.light(i, l))
            .collect::<Res<Vec<_>>>()?;

        let Some(camera) = camera else {
            return Err(self.err(
                0..0,
                "camera",
                "missing: a scene needs a [camera] table and at least one object",
            ));
        };
        if objects.is_empty() {
            return Err(self.err(
                0..0,
                "objects",
                "none given: a scene needs at least one [[objects]] entry (and a [camera])",
            ));
        }
        // Tessellated spheres together: at most 2^24 quads (2^25 triangles,
        // about 10 GB built with the BVH), or 100 spheres of 2^24 each would
        // ask for a terabyte.
        let mut quads = 0u64;
        for (i, o) in objects.iter().enumerate() {
            if let Shape::Sphere {
                tessellate: Some((rings, segments)),
                ..
            } = o.shape
            {
                quads += u64::from(rings) * u64::from(segments);
                if quads > 1 << 24 {
                    let o = &raw.objects[i];
                    let span = o
                        .get_ref()
                        .tessellate
                        .as_ref()
                        .map_or(o.span(), |t| t.span());
                    return Err(self.err(
                        span,
                        &format!("objects[{i}].tessellate"),
                        format!("too large: the tessellated spheres up to this one have {quads} quads, at most 2^24 in a scene"),
                    ));
                }
            }
        }
        Ok(Scene {
            path: self.file.to_path_buf(),
            model,
            keep_coefficients: false,
            mtl_materials: Vec::new(),
            render,
            camera,
            materials,
            objects,
            lights,
        })
    }

    fn render(&self, raw: Option<Spanned<Tbl<RawRender>>>) -> Res<RenderSettings> {
        let mut s = RenderSettings::default();
        let Some(raw) = raw else { return Ok(s) };
        let table = raw.span();
        let r = raw.into_inner().0;
        let get = |v: &Option<Spanned<u32>>, d: u32| v.as_ref().map_or(d, |v| *v.get_ref());
        s.width = get(&r.width, s.width);
        s.height = get(&r.height, s.height);
        s.spp = get(&r.spp, s.spp);
        s.rr_depth = get(&r.rr_depth, s.rr_depth);
        s.light_samples = get(&r.light_samples, s.light_samples);
        if let Some(d) = &r.max_depth {
            s.max_depth = *d.get_ref();
        }
        if let Some(sh) = r.shading {
            s.shading = match sh {
                ShadingIn::None => Shading::None,
                ShadingIn::Flat => Shading::Flat,
                ShadingIn::Gouraud => Shading::Gouraud,
                ShadingIn::Phong => Shading::Phong,
            };
        }
        if let Some(b) = r.shadows {
            s.shadows = b;
        }
        if let Some(seed) = r.seed {
            s.seed = seed;
        }
        if let Err((field, message)) = check_render(&s) {
            let span = match field {
                "width" => r.width.map(|v| v.span()),
                "height" => r.height.map(|v| v.span()),
                "spp" => r.spp.map(|v| v.span()),
                "light_samples" => r.light_samples.map(|v| v.span()),
                "rr_depth" => r.rr_depth.map(|v| v.span()),
                "max_depth" => r.max_depth.map(|v| v.span()),
                _ => None,
            };
            let path = if field.is_empty() {
                "render".to_owned()
            } else {
                format!("render.{field}")
            };
            return Err(self.err(span.unwrap_or(table), &path, message));
        }
        Ok(s)
    }

    fn camera(&self, raw: Spanned<Tbl<RawCamera>>) -> Res<Camera> {
        let table = raw.span();
        let c = raw.into_inner().0;
        let fov = match &c.fov {
            Some(f) => {
                let v = self.number(f, "camera.fov")?;
                if !(v > 0.0 && v < 180.0) {
                    return Err(self.err(
                        f.span(),
                        "camera.fov",
                        format!("must be in (0, 180) degrees, got {}", num(*f.get_ref())),
                    ));
                }
                v
            }
            None => 45.0,
        };
        let fov_axis = match c.fov_axis {
            None | Some(FovAxisIn::X) => FovAxis::X,
            Some(FovAxisIn::Y) => FovAxis::Y,
            Some(FovAxisIn::Smaller) => FovAxis::Smaller,
            Some(FovAxisIn::Larger) => FovAxis::Larger,
        };

        let to_world = if let Some(m) = &c.matrix {
            if c.eye.is_some() || c.target.is_some() || c.up.is_some() {
                return Err(self.err(
                    m.span(),
                    "camera.matrix",
                    "give either `matrix` or `eye`/`target`/`up`, not both",
                ));
            }
            let mat = self.matrix(m, "camera.matrix")?;
            let a = DMat3::from_mat4(mat);
            // Mitsuba's Transform4f::has_scale: M·Mᵀ = I within 1e-3.
            let mmt = a * a.transpose();
            let off = (0..3).any(|i| {
                (0..3).any(|j| (mmt.col(j)[i] - if i == j { 1.0 } else { 0.0 }).abs() > 1e-3)
            });
            if off {
                return Err(self.err(
                    m.span(),
                    "camera.matrix",
                    "must be a rotation and a translation: scale or shear in a camera's to_world is not allowed (as in Mitsuba)",
                ));
            }
            mat.as_mat4()
        } else {
            let eye = c.eye.as_ref().ok_or_else(|| {
                self.err(
                    table.clone(),
                    "camera.eye",
                    "missing: give `eye` and `target` (or `matrix`)",
                )
            })?;
            let target = c.target.as_ref().ok_or_else(|| {
                self.err(
                    table.clone(),
                    "camera.target",
                    "missing: give `eye` and `target` (or `matrix`)",
                )
            })?;
            let e = self.point(eye, "camera.eye")?.as_dvec3();
            let t = self.point(target, "camera.target")?.as_dvec3();
            let up = match &c.up {
                Some(u) => self.direction(u, "camera.up")?.as_dvec3(),
                None => DVec3::Y,
            };
            let d = t - e;
            let len = d.length();
            if len == 0.0 {
                return Err(self.err(
                    target.span(),
                    "camera.target",
                    "equals camera.eye: the view direction is zero-length",
                ));
            }
            if !len.is_finite() {
                return Err(self.err(
                    target.span(),
                    "camera.target",
                    "is too far from camera.eye (the distance overflows)",
                ));
            }
            if up.cross(d / len).length() < 1e-6 {
                return Err(match &c.up {
                    Some(u) => self.err(u.span(), "camera.up", "is parallel to the view direction (target - eye)"),
                    None => self.err(
                        table,
                        "camera.up",
                        "the default up [0, 1, 0] is parallel to the view direction (target - eye); give `up`",
                    ),
                });
            }
            look_at_f64(e, t, up).as_mat4()
        };
        Ok(Camera {
            to_world,
            fov,
            fov_axis,
        })
    }

    /// A row-major 4×4 matrix from the file: finite, affine, not singular.
    fn matrix(&self, m: &Spanned<M4>, field: &str) -> Res<DMat4> {
        let mut rows = [[0.0f64; 4]; 4];
        for (i, row) in m.get_ref().0.iter().enumerate() {
            for (j, &v) in row.0.iter().enumerate() {
                if !v.is_finite() || v.abs() > f64::from(f32::MAX) {
                    return Err(self.err(
                        m.span(),
                        field,
                        format!(
                            "must be finite (in the f32 range), got {} in row {}",
                            num(v),
                            i + 1
                        ),
                    ));
                }
                rows[i][j] = f64::from(v as f32);
            }
        }
        if rows[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err(self.err(
                m.span(),
                field,
                format!(
                    "the last row must be [0, 0, 0, 1] (an affine transform), got {}",
                    nums(&rows[3])
                ),
            ));
        }
        // The TOML rows are matrix rows; glam's arrays are columns.
        let mat = DMat4::from_cols_array_2d(&rows).transpose();
        if singular(&mat) {
            return Err(self.err(
                m.span(),
                field,
                "is singular: its upper-left 3×3 part has no inverse",
            ));
        }
        Ok(mat)
    }

    /// An object's `transform`: `matrix`, or T · R · S.
    fn transform(&self, t: &Spanned<Tbl<RawTransform>>, base: &str) -> Res<Mat4> {
        let field = format!("{base}.transform");
        let tr = t.get_ref();
        if let Some(m) = &tr.matrix {
            if tr.scale.is_some() || tr.rotate.is_some() || tr.translate.is_some() {
                return Err(self.err(
                    t.span(),
                    &field,
                    "give either `matrix` or `scale`/`rotate`/`translate`, not both",
                ));
            }
            return Ok(self.matrix(m, &format!("{field}.matrix"))?.as_mat4());
        }
        let s = match &tr.scale {
            Some(s) => self
                .triple(&s.get_ref().0, s.span(), &format!("{field}.scale"))?
                .as_dvec3(),
            None => DVec3::ONE,
        };
        let r = match &tr.rotate {
            Some(r) => {
                let r = r.get_ref();
                let axis = self
                    .direction(&r.axis, &format!("{field}.rotate.axis"))?
                    .as_dvec3();
                let angle = self.number(&r.angle, &format!("{field}.rotate.angle"))?;
                DMat4::from_axis_angle(axis, f64::from(angle).to_radians())
            }
            None => DMat4::IDENTITY,
        };
        let tl = match &tr.translate {
            Some(v) => self.point(v, &format!("{field}.translate"))?.as_dvec3(),
            None => DVec3::ZERO,
        };
        let m = (DMat4::from_translation(tl) * r * DMat4::from_scale(s)).as_mat4();
        if !m.is_finite() {
            return Err(self.err(t.span(), &field, "is not finite (it overflows f32)"));
        }
        if singular(&m.as_dmat4()) {
            return Err(self.err(
                t.span(),
                &field,
                "is singular (a scale of 0?): its 3×3 part has no inverse",
            ));
        }
        Ok(m)
    }

    fn material(&self, key: &str, m: &Spanned<Tbl<RawMaterial>>) -> Res<Material> {
        let base = join("materials", key);
        let f = |name: &str| format!("{base}.{name}");
        let r = m.get_ref();
        let mut mat = Material::default_grey();
        let mut ka_given = false;
        if let Some(p) = &r.preset {
            match preset(p.get_ref()) {
                Some(pm) => {
                    mat = pm;
                    ka_given = true;
                }
                None => {
                    return Err(self.err(
                        p.span(),
                        &f("preset"),
                        format!(
                            "unknown preset `{}`; known presets: {}",
                            p.get_ref(),
                            PRESET_NAMES.join(", ")
                        ),
                    ));
                }
            }
        }
        mat.name = key.to_owned();
        if let Some(c) = &r.kd {
            mat.kd = self.colour(c, &f("kd"))?;
        }
        if let Some(c) = &r.ks {
            mat.ks = self.colour(c, &f("ks"))?;
        }
        if let Some(c) = &r.emission {
            mat.emission = self.colour(c, &f("emission"))?;
        }
        if let Some(c) = &r.ka {
            mat.ka = self.colour(c, &f("ka"))?;
            ka_given = true;
        }
        if !ka_given {
            mat.ka = mat.kd;
        }
        if let Some(s) = &r.shininess {
            let v = self.number(s, &f("shininess"))?;
            if v < 0.0 {
                return Err(self.err(
                    s.span(),
                    &f("shininess"),
                    format!("must be ≥ 0, got {}", num(*s.get_ref())),
                ));
            }
            mat.shininess = v + 0.0;
        }
        Ok(mat)
    }

    fn object(&self, i: usize, o: &Spanned<Tbl<RawObject>>, materials: &[Material]) -> Res<Object> {
        let base = format!("objects[{i}]");
        let f = |name: &str| format!("{base}.{name}");
        let r = o.get_ref();
        let kind = r.shape;

        // Fields that belong to one shape only.
        let only: [FieldOf<ShapeKind>; 5] = [
            (
                "center",
                r.center.as_ref().map(Spanned::span),
                ShapeKind::Sphere,
            ),
            (
                "radius",
                r.radius.as_ref().map(Spanned::span),
                ShapeKind::Sphere,
            ),
            (
                "tessellate",
                r.tessellate.as_ref().map(Spanned::span),
                ShapeKind::Sphere,
            ),
            ("file", r.file.as_ref().map(Spanned::span), ShapeKind::Mesh),
            (
                "face_normals",
                r.face_normals.as_ref().map(Spanned::span),
                ShapeKind::Mesh,
            ),
        ];
        for (name, span, owner) in only {
            if let Some(span) = span
                && owner != kind
            {
                return Err(self.err(
                    span,
                    &f(name),
                    format!(
                        "not a field of shape `{}` (only `{}` has it)",
                        kind.name(),
                        owner.name()
                    ),
                ));
            }
        }

        let material = match &r.material {
            None => None,
            Some(m) => {
                let name = m.get_ref();
                match materials.iter().position(|x| x.name == *name) {
                    Some(idx) => Some(idx),
                    None => {
                        let defined = if materials.is_empty() {
                            "none are defined".to_owned()
                        } else {
                            let names: Vec<&str> =
                                materials.iter().map(|x| x.name.as_str()).collect();
                            format!("defined: {}", names.join(", "))
                        };
                        let hint = if preset(name).is_some() {
                            format!(
                                "; to use the preset, add [materials.{}] with preset = {name:?}",
                                seg(name)
                            )
                        } else {
                            String::new()
                        };
                        return Err(self.err(
                            m.span(),
                            &f("material"),
                            format!("no material named `{name}` ({defined}){hint}"),
                        ));
                    }
                }
            }
        };

        let to_world = match &r.transform {
            Some(t) => self.transform(t, &base)?,
            None => Mat4::IDENTITY,
        };

        let shape = match kind {
            ShapeKind::Rectangle => Shape::Rectangle,
            ShapeKind::Disk => Shape::Disk,
            ShapeKind::Cube => Shape::Cube,
            ShapeKind::Sphere => {
                let center = match &r.center {
                    Some(c) => self.point(c, &f("center"))?,
                    None => Vec3::ZERO,
                };
                let radius = match &r.radius {
                    Some(rad) => {
                        let v = self.number(rad, &f("radius"))?;
                        if v <= 0.0 {
                            return Err(self.err(
                                rad.span(),
                                &f("radius"),
                                format!("must be > 0, got {}", num(*rad.get_ref())),
                            ));
                        }
                        v
                    }
                    None => 1.0,
                };
                let tessellate = match &r.tessellate {
                    Some(t) => {
                        let [rings, segments] = t.get_ref().0;
                        if rings < 2 || segments < 3 {
                            return Err(self.err(
                                t.span(),
                                &f("tessellate"),
                                format!("[rings, segments] needs rings ≥ 2 and segments ≥ 3, got [{rings}, {segments}]"),
                            ));
                        }
                        if u64::from(rings) * u64::from(segments) > 1 << 24 {
                            return Err(self.err(
                                t.span(),
                                &f("tessellate"),
                                format!("too large: {rings} × {segments} quads, at most 2^24"),
                            ));
                        }
                        Some((rings, segments))
                    }
                    None => None,
                };
                if tessellate.is_none()
                    && let Some(t) = &r.transform
                    && !is_similarity(&to_world)
                {
                    return Err(self.err(
                        t.span(),
                        &f("transform"),
                        "non-uniform scale or shear on an analytic sphere; scale it uniformly, or tessellate it",
                    ));
                }
                Shape::Sphere {
                    center,
                    radius,
                    tessellate,
                }
            }
            ShapeKind::Mesh => {
                let file = r.file.as_ref().ok_or_else(|| {
                    self.err(o.span(), &f("file"), "missing: a mesh needs `file`")
                })?;
                let rel = Path::new(file.get_ref());
                let path = match self.file.parent() {
                    Some(dir) => dir.join(rel),
                    None => rel.to_path_buf(),
                };
                if !path.is_file() {
                    let what = if path.exists() {
                        "is not a file"
                    } else {
                        "not found"
                    };
                    return Err(self.err(
                        file.span(),
                        &f("file"),
                        format!("mesh file {what}: {}", path.display()),
                    ));
                }
                let face_normals = r.face_normals.as_ref().is_some_and(|b| *b.get_ref());
                Shape::Mesh { path, face_normals }
            }
        };

        Ok(Object {
            name: r.name.clone().unwrap_or(base),
            shape,
            material,
            to_world,
        })
    }

    fn light(&self, i: usize, l: &Spanned<Tbl<RawLight>>) -> Res<Light> {
        use LightKind::{Ambient, Directional, Point, Spot};
        let base = format!("lights[{i}]");
        let f = |name: &str| format!("{base}.{name}");
        let r = l.get_ref();
        let kind = r.kind;

        fn sp<T>(v: &Option<Spanned<T>>) -> Option<Range<usize>> {
            v.as_ref().map(Spanned::span)
        }
        let fields: [FieldOf<&[LightKind]>; 11] = [
            ("position", sp(&r.position), &[Point, Spot]),
            ("intensity", sp(&r.intensity), &[Ambient, Point, Spot]),
            ("attenuation", sp(&r.attenuation), &[Point, Spot]),
            ("direction", sp(&r.direction), &[Spot, Directional]),
            ("target", sp(&r.target), &[Spot]),
            ("cutoff", sp(&r.cutoff), &[Spot]),
            ("exponent", sp(&r.exponent), &[Spot]),
            ("beam_width", sp(&r.beam_width), &[Spot]),
            ("irradiance", sp(&r.irradiance), &[Directional]),
            ("diffuse", sp(&r.diffuse), &[Point, Spot, Directional]),
            ("specular", sp(&r.specular), &[Point, Spot, Directional]),
        ];
        for (name, span, owners) in fields {
            if let Some(span) = span
                && !owners.contains(&kind)
            {
                let names: Vec<&str> = owners.iter().map(|k| k.name()).collect();
                return Err(self.err(
                    span,
                    &f(name),
                    format!(
                        "not a field of a `{}` light (only {} lights have it)",
                        kind.name(),
                        names.join(", ")
                    ),
                ));
            }
        }

        let missing = |name: &str| {
            self.err(
                l.span(),
                &f(name),
                format!("missing: a {} light needs `{name}`", kind.name()),
            )
        };
        let opt_colour = |v: &Option<Spanned<NumOr3>>, name: &str| {
            v.as_ref().map(|c| self.colour(c, &f(name))).transpose()
        };

        let attenuation = || -> Res<[f32; 3]> {
            let Some(a) = &r.attenuation else {
                return Ok([0.0, 0.0, 1.0]);
            };
            let raw = &a.get_ref().0;
            let v = self.triple(raw, a.span(), &f("attenuation"))?;
            if v.min_element() < 0.0 {
                return Err(self.err(
                    a.span(),
                    &f("attenuation"),
                    format!("coefficients must be ≥ 0, got {}", nums(raw)),
                ));
            }
            if v == Vec3::ZERO {
                return Err(self.err(
                    a.span(),
                    &f("attenuation"),
                    "must not be all zero: 1/(a + b·d + c·d²) would be infinite",
                ));
            }
            Ok((v + Vec3::ZERO).to_array())
        };

        Ok(match kind {
            Ambient => {
                let intensity = self.colour(
                    r.intensity.as_ref().ok_or_else(|| missing("intensity"))?,
                    &f("intensity"),
                )?;
                Light::Ambient { intensity }
            }
            Point => {
                let position = self.point(
                    r.position.as_ref().ok_or_else(|| missing("position"))?,
                    &f("position"),
                )?;
                let intensity = self.colour(
                    r.intensity.as_ref().ok_or_else(|| missing("intensity"))?,
                    &f("intensity"),
                )?;
                Light::Point {
                    position,
                    intensity,
                    attenuation: attenuation()?,
                    diffuse: opt_colour(&r.diffuse, "diffuse")?,
                    specular: opt_colour(&r.specular, "specular")?,
                }
            }
            Spot => {
                let position = self.point(
                    r.position.as_ref().ok_or_else(|| missing("position"))?,
                    &f("position"),
                )?;
                let intensity = self.colour(
                    r.intensity.as_ref().ok_or_else(|| missing("intensity"))?,
                    &f("intensity"),
                )?;
                let direction = match (&r.direction, &r.target) {
                    (Some(_), Some(t)) => {
                        return Err(self.err(
                            t.span(),
                            &f("target"),
                            "give either `direction` or `target`, not both",
                        ));
                    }
                    (Some(d), None) => self.direction(d, &f("direction"))?,
                    (None, Some(t)) => {
                        let p = self.point(t, &f("target"))?.as_dvec3();
                        let d = p - position.as_dvec3();
                        let len = d.length();
                        if len == 0.0 {
                            return Err(self.err(
                                t.span(),
                                &f("target"),
                                "equals the position: the direction is zero-length",
                            ));
                        }
                        (d / len).as_vec3()
                    }
                    (None, None) => {
                        return Err(self.err(
                            l.span(),
                            &f("direction"),
                            "missing: a spot light needs `direction` or `target`",
                        ));
                    }
                };
                let cutoff = match &r.cutoff {
                    Some(c) => {
                        let v = self.number(c, &f("cutoff"))?;
                        if !(v > 0.0 && v <= 180.0) {
                            return Err(self.err(
                                c.span(),
                                &f("cutoff"),
                                format!("must be in (0, 180] degrees, got {}", num(*c.get_ref())),
                            ));
                        }
                        v
                    }
                    None => 20.0,
                };
                let exponent = match &r.exponent {
                    Some(e) => {
                        let v = self.number(e, &f("exponent"))?;
                        if v < 0.0 {
                            return Err(self.err(
                                e.span(),
                                &f("exponent"),
                                format!("must be ≥ 0, got {}", num(*e.get_ref())),
                            ));
                        }
                        v + 0.0
                    }
                    None => 0.0,
                };
                let beam_width = match &r.beam_width {
                    Some(b) => {
                        let v = self.number(b, &f("beam_width"))?;
                        if !(v > 0.0 && v <= cutoff) {
                            return Err(self.err(
                                b.span(),
                                &f("beam_width"),
                                format!(
                                    "must be in (0, cutoff] = (0, {}] degrees, got {}",
                                    num(f64::from(cutoff)),
                                    num(*b.get_ref())
                                ),
                            ));
                        }
                        Some(v)
                    }
                    None => None,
                };
                Light::Spot {
                    position,
                    direction,
                    intensity,
                    attenuation: attenuation()?,
                    cutoff,
                    exponent,
                    beam_width,
                    diffuse: opt_colour(&r.diffuse, "diffuse")?,
                    specular: opt_colour(&r.specular, "specular")?,
                }
            }
            Directional => {
                let direction = self.direction(
                    r.direction.as_ref().ok_or_else(|| missing("direction"))?,
                    &f("direction"),
                )?;
                let irradiance = self.colour(
                    r.irradiance.as_ref().ok_or_else(|| missing("irradiance"))?,
                    &f("irradiance"),
                )?;
                Light::Directional {
                    direction,
                    irradiance,
                    diffuse: opt_colour(&r.diffuse, "diffuse")?,
                    specular: opt_colour(&r.specular, "specular")?,
                }
            }
        })
    }
}

/// The upper-left 3×3 part has no inverse (relative to its columns' lengths).
fn singular(m: &DMat4) -> bool {
    let a = DMat3::from_mat4(*m);
    let scale = a.x_axis.length() * a.y_axis.length() * a.z_axis.length();
    let invertible = scale.is_finite() && scale > 0.0 && a.determinant().abs() > 1e-6 * scale;
    !invertible
}

/// The upper-left 3×3 part has orthogonal columns of equal length (relative
/// tolerance 1e-4): a rotation (or reflection) times a uniform scale.
fn is_similarity(m: &Mat4) -> bool {
    let a = DMat3::from_mat4(m.as_dmat4());
    let cols = [a.x_axis, a.y_axis, a.z_axis];
    let len = cols.map(DVec3::length);
    let max = len[0].max(len[1]).max(len[2]);
    if max == 0.0 || !max.is_finite() {
        return false;
    }
    let tol = 1e-4;
    (0..3).all(|i| (len[i] - max).abs() <= tol * max)
        && (0..3).all(|i| (i + 1..3).all(|j| cols[i].dot(cols[j]).abs() <= tol * len[i] * len[j]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn parse(text: &str) -> Result<Scene, SceneError> {
        parse_scene(text, Path::new("scene.toml"))
    }

    fn err(text: &str) -> String {
        match parse(text) {
            Ok(_) => panic!("expected an error from:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    /// Lines 1-3: a camera; lines 4-5: a cube.
    const BASE: &str =
        "[camera]\neye = [0, 0, 3.9]\ntarget = [0, 0, 0]\n[[objects]]\nshape = \"cube\"\n";

    /// `BASE` and `extra`, which starts on line 6.
    fn with(extra: &str) -> String {
        format!("{BASE}{extra}")
    }

    fn close(a: Vec3, b: Vec3) -> bool {
        (a - b).abs().max_element() < 1e-6
    }

    fn mat_close(a: Mat4, b: Mat4) -> bool {
        a.to_cols_array()
            .iter()
            .zip(b.to_cols_array())
            .all(|(x, y)| (x - y).abs() < 1e-6)
    }

    /// A fresh folder under the system's temp dir.
    fn temp_dir() -> PathBuf {
        static N: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "illum-scene-test-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(dir.join("meshes")).unwrap();
        std::fs::write(
            dir.join("meshes/bunny.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        )
        .unwrap();
        dir
    }

    // ----- defaults --------------------------------------------------------

    #[test]
    fn defaults() {
        let s = parse(BASE).unwrap();
        assert_eq!(s.path, PathBuf::from("scene.toml"));
        assert_eq!(s.model, Model::Physical);
        assert_eq!(s.render, RenderSettings::default());
        assert_eq!(s.render.width, 512);
        assert_eq!(s.render.height, 512);
        assert_eq!(s.render.spp, 16);
        assert_eq!(s.render.max_depth, 8);
        assert_eq!(s.render.rr_depth, 5);
        assert_eq!(s.render.shading, Shading::Phong);
        assert!(s.render.shadows);
        assert_eq!(s.render.light_samples, 1);
        assert_eq!(s.render.seed, 0);
        assert_eq!(s.camera.fov, 45.0);
        assert_eq!(s.camera.fov_axis, FovAxis::X);
        assert_eq!(
            s.camera.to_world,
            look_at(Vec3::new(0.0, 0.0, 3.9), Vec3::ZERO, Vec3::Y)
        );
        assert!(s.materials.is_empty());
        assert!(s.lights.is_empty());
        let o = &s.objects[0];
        assert_eq!(o.name, "objects[0]");
        assert_eq!(o.shape, Shape::Cube);
        assert_eq!(o.material, None);
        assert_eq!(o.to_world, Mat4::IDENTITY);
    }

    #[test]
    fn material_defaults_and_ka() {
        let s = parse(&with(
            "[materials.plain]\n\
             [materials.red]\nkd = [1, 0, 0]\n\
             [materials.gold]\npreset = \"brass\"\nkd = [0.1, 0.2, 0.3]\n\
             [materials.own_ka]\nkd = [0.2, 0.2, 0.2]\nka = [0, 0, 1]\n",
        ))
        .unwrap();
        let plain = &s.materials[0];
        assert_eq!(plain.name, "plain");
        assert_eq!(plain.kd, Vec3::splat(0.5));
        assert_eq!(plain.ks, Vec3::ZERO);
        assert_eq!(plain.shininess, 1.0);
        assert_eq!(plain.ka, Vec3::splat(0.5));
        assert_eq!(plain.emission, Vec3::ZERO);
        // ka defaults to the final kd
        assert_eq!(s.materials[1].ka, Vec3::new(1.0, 0.0, 0.0));
        // the preset gives ka; the file's key is the name; fields beside it override
        let gold = &s.materials[2];
        let brass = preset("brass").unwrap();
        assert_eq!(gold.name, "gold");
        assert_eq!(gold.kd, Vec3::new(0.1, 0.2, 0.3));
        assert_eq!(gold.ka, brass.ka);
        assert_eq!(gold.ks, brass.ks);
        assert_eq!(gold.shininess, brass.shininess);
        assert_eq!(s.materials[3].ka, Vec3::new(0.0, 0.0, 1.0));
    }

    #[test]
    fn light_and_shape_defaults() {
        let dir = temp_dir();
        let text = with(
            "[[objects]]\nshape = \"sphere\"\n\
             [[objects]]\nshape = \"mesh\"\nfile = \"meshes/bunny.obj\"\n\
             [[lights]]\ntype = \"point\"\nposition = [0, 1, 0]\nintensity = [1, 1, 1]\n\
             [[lights]]\ntype = \"spot\"\nposition = [0, 1, 0]\ndirection = [0, -2, 0]\nintensity = 3\n",
        );
        let s = parse_scene(&text, &dir.join("scene.toml")).unwrap();
        assert_eq!(
            s.objects[1].shape,
            Shape::Sphere {
                center: Vec3::ZERO,
                radius: 1.0,
                tessellate: None
            }
        );
        assert_eq!(
            s.objects[2].shape,
            Shape::Mesh {
                path: dir.join("meshes/bunny.obj"),
                face_normals: false
            }
        );
        assert_eq!(
            s.lights[0],
            Light::Point {
                position: Vec3::Y,
                intensity: Vec3::ONE,
                attenuation: [0.0, 0.0, 1.0],
                diffuse: None,
                specular: None
            }
        );
        assert_eq!(
            s.lights[1],
            Light::Spot {
                position: Vec3::Y,
                direction: -Vec3::Y,
                intensity: Vec3::splat(3.0),
                attenuation: [0.0, 0.0, 1.0],
                cutoff: 20.0,
                exponent: 0.0,
                beam_width: None,
                diffuse: None,
                specular: None
            }
        );
        std::fs::remove_dir_all(dir).ok();
    }

    // ----- every field -----------------------------------------------------

    #[test]
    fn every_field() {
        let dir = temp_dir();
        let text = r#"
model = "classic"

[render]
width = 320
height = 200
spp = 4
max_depth = -1
rr_depth = 3
shading = "gouraud"
shadows = false
light_samples = 7
seed = 42

[camera]
eye = [1, 1, 1]
target = [1, 2, 1]
up = [0, 0, 5]
fov = 30.5
fov_axis = "larger"

[materials.all]
kd = [0.1, 0.2, 0.3]
ks = [0.4, 0.5, 0.6]
ka = [0.7, 0.8, 0.9]
shininess = 12.5
emission = [1, 2, 3]

[materials.grey]
kd = 0.25

[[objects]]
name = "ball"
shape = "sphere"
center = [1, 2, 3]
radius = 0.5
tessellate = [8, 16]
material = "all"
transform = { scale = [1, 2, 3] }

[[objects]]
shape = "mesh"
file = "meshes/bunny.obj"
face_normals = true
material = "grey"

[[objects]]
shape = "rectangle"

[[objects]]
shape = "disk"

[[lights]]
type = "ambient"
intensity = [0.1, 0.2, 0.3]

[[lights]]
type = "point"
position = [1, 2, 3]
intensity = [4, 5, 6]
attenuation = [1, 0.5, 0]
diffuse = [1, 0, 0]
specular = [0, 1, 0]

[[lights]]
type = "spot"
position = [0, 0, 0]
target = [0, 0, -10]
intensity = [1, 1, 1]
attenuation = [0, 1, 0]
cutoff = 30
exponent = 10
beam_width = 20
diffuse = 2
specular = [0, 0, 3]

[[lights]]
type = "directional"
direction = [0, -3, 0]
irradiance = [1, 2, 3]
diffuse = [0.5, 0.5, 0.5]
specular = [0.25, 0.25, 0.25]
"#;
        let s = parse_scene(text, &dir.join("scene.toml")).unwrap();
        assert_eq!(s.model, Model::Classic);
        assert_eq!(
            s.render,
            RenderSettings {
                width: 320,
                height: 200,
                spp: 4,
                max_depth: -1,
                rr_depth: 3,
                shading: Shading::Gouraud,
                shadows: false,
                light_samples: 7,
                seed: 42,
                sampler: crate::sampler::SamplerKind::Sobol,
            }
        );
        assert_eq!(s.camera.fov, 30.5);
        assert_eq!(s.camera.fov_axis, FovAxis::Larger);
        // Mitsuba's docs example: origin (1, 1, 1), target (1, 2, 1), up (0, 0, 1).
        let c = s.camera.to_world;
        assert!(close(c.x_axis.truncate(), Vec3::new(-1.0, 0.0, 0.0)));
        assert!(close(c.y_axis.truncate(), Vec3::new(0.0, 0.0, 1.0)));
        assert!(close(c.z_axis.truncate(), Vec3::new(0.0, 1.0, 0.0)));
        assert!(close(c.w_axis.truncate(), Vec3::ONE));

        let m = &s.materials[0];
        assert_eq!(m.name, "all");
        assert_eq!(m.kd, Vec3::new(0.1, 0.2, 0.3));
        assert_eq!(m.ks, Vec3::new(0.4, 0.5, 0.6));
        assert_eq!(m.ka, Vec3::new(0.7, 0.8, 0.9));
        assert_eq!(m.shininess, 12.5);
        assert_eq!(m.emission, Vec3::new(1.0, 2.0, 3.0));
        assert!(m.is_emissive());
        assert_eq!(s.materials[1].kd, Vec3::splat(0.25));
        assert_eq!(s.materials[1].ka, Vec3::splat(0.25));

        let ball = &s.objects[0];
        assert_eq!(ball.name, "ball");
        assert_eq!(
            ball.shape,
            Shape::Sphere {
                center: Vec3::new(1.0, 2.0, 3.0),
                radius: 0.5,
                tessellate: Some((8, 16))
            }
        );
        assert_eq!(ball.material, Some(0));
        // a tessellated sphere may be scaled non-uniformly
        assert_eq!(ball.to_world, Mat4::from_scale(Vec3::new(1.0, 2.0, 3.0)));
        assert_eq!(
            s.objects[1].shape,
            Shape::Mesh {
                path: dir.join("meshes/bunny.obj"),
                face_normals: true
            }
        );
        assert_eq!(s.objects[1].material, Some(1));
        assert_eq!(s.objects[1].name, "objects[1]");
        assert_eq!(s.objects[2].shape, Shape::Rectangle);
        assert_eq!(s.objects[3].shape, Shape::Disk);

        assert_eq!(
            s.lights[0],
            Light::Ambient {
                intensity: Vec3::new(0.1, 0.2, 0.3)
            }
        );
        assert_eq!(
            s.lights[1],
            Light::Point {
                position: Vec3::new(1.0, 2.0, 3.0),
                intensity: Vec3::new(4.0, 5.0, 6.0),
                attenuation: [1.0, 0.5, 0.0],
                diffuse: Some(Vec3::X),
                specular: Some(Vec3::Y),
            }
        );
        assert_eq!(
            s.lights[2],
            Light::Spot {
                position: Vec3::ZERO,
                direction: -Vec3::Z,
                intensity: Vec3::ONE,
                attenuation: [0.0, 1.0, 0.0],
                cutoff: 30.0,
                exponent: 10.0,
                beam_width: Some(20.0),
                diffuse: Some(Vec3::splat(2.0)),
                specular: Some(Vec3::new(0.0, 0.0, 3.0)),
            }
        );
        assert_eq!(
            s.lights[3],
            Light::Directional {
                direction: -Vec3::Y,
                irradiance: Vec3::new(1.0, 2.0, 3.0),
                diffuse: Some(Vec3::splat(0.5)),
                specular: Some(Vec3::splat(0.25)),
            }
        );
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn enum_values() {
        for (text, want) in [
            ("none", Shading::None),
            ("flat", Shading::Flat),
            ("gouraud", Shading::Gouraud),
            ("phong", Shading::Phong),
        ] {
            let s = parse(&format!("[render]\nshading = \"{text}\"\n{BASE}")).unwrap();
            assert_eq!(s.render.shading, want);
        }
        for (text, want) in [
            ("x", FovAxis::X),
            ("y", FovAxis::Y),
            ("smaller", FovAxis::Smaller),
            ("larger", FovAxis::Larger),
        ] {
            let s = parse(&format!("{BASE}[camera]\n")).err();
            assert!(s.is_some()); // [camera] twice is a TOML error
            let s = parse(&format!("[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\nfov_axis = \"{text}\"\n[[objects]]\nshape = \"cube\"\n")).unwrap();
            assert_eq!(s.camera.fov_axis, want);
        }
        assert_eq!(
            parse(&format!("model = \"physical\"\n{BASE}"))
                .unwrap()
                .model,
            Model::Physical
        );
        assert_eq!(
            parse(&format!("model = \"classic\"\n{BASE}"))
                .unwrap()
                .model,
            Model::Classic
        );
    }

    #[test]
    fn materials_keep_file_order() {
        let s = parse(&with(
            "[materials.zeta]\n[materials.alpha]\n[materials.mid]\n[[objects]]\nshape = \"disk\"\nmaterial = \"alpha\"\n",
        ))
        .unwrap();
        let names: Vec<&str> = s.materials.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["zeta", "alpha", "mid"]);
        assert_eq!(s.objects[1].material, Some(1));
    }

    // ----- matrices --------------------------------------------------------

    #[test]
    fn look_at_matches_hand_computed() {
        let s = parse(BASE).unwrap();
        let want = Mat4::from_cols(
            Vec3::new(-1.0, 0.0, 0.0).extend(0.0),
            Vec3::new(0.0, 1.0, 0.0).extend(0.0),
            Vec3::new(0.0, 0.0, -1.0).extend(0.0),
            Vec3::new(0.0, 0.0, 3.9).extend(1.0),
        );
        assert!(
            mat_close(s.camera.to_world, want),
            "{:?}",
            s.camera.to_world
        );
        // `up` need not be unit length nor orthogonal to the view direction
        let s2 = parse("[camera]\neye = [0, 0, 3.9]\ntarget = [0, 0, 0]\nup = [0, 7, 1]\n[[objects]]\nshape = \"cube\"\n").unwrap();
        assert!(mat_close(s2.camera.to_world, want));
    }

    #[test]
    fn camera_matrix_is_row_major() {
        let s = parse(
            "[camera]\nmatrix = [[-1,0,0,0],[0,1,0,0],[0,0,-1,3.9],[0,0,0,1]]\nfov = 39.3077\n[[objects]]\nshape = \"cube\"\n",
        )
        .unwrap();
        let want = parse(BASE).unwrap().camera.to_world;
        assert!(mat_close(s.camera.to_world, want));
        assert_eq!(
            s.camera.to_world.w_axis,
            Vec3::new(0.0, 0.0, 3.9).extend(1.0)
        );
    }

    #[test]
    fn object_matrix_is_row_major() {
        let s = parse(&with(
            "[[objects]]\nshape = \"rectangle\"\ntransform = { matrix = [[1,0,0,0],[0,0,1,-1],[0,-1,0,0],[0,0,0,1]] }\n",
        ))
        .unwrap();
        let m = s.objects[1].to_world;
        assert_eq!(m.transform_point3(Vec3::ZERO), Vec3::new(0.0, -1.0, 0.0));
        // the rectangle's normal +z becomes +y: a floor
        assert_eq!(m.transform_vector3(Vec3::Z), Vec3::Y);
        assert_eq!(m.transform_vector3(Vec3::Y), -Vec3::Z);
        assert_eq!(m.row(1), glam::Vec4::new(0.0, 0.0, 1.0, -1.0));
    }

    #[test]
    fn scale_rotate_translate_order() {
        let s = parse(&with(
            "[[objects]]\nshape = \"cube\"\ntransform = { rotate = { axis = [0, 0, 1], angle = 90 } }\n\
             [[objects]]\nshape = \"cube\"\ntransform = { translate = [0, 0, 5], rotate = { axis = [0, 0, 2], angle = 90 }, scale = [2, 1, 1] }\n\
             [[objects]]\nshape = \"cube\"\ntransform = { scale = 0.3 }\n",
        ))
        .unwrap();
        // rotate 90° about z maps +x to +y (right-handed, counter-clockwise seen from +z)
        assert!(close(
            s.objects[1].to_world.transform_point3(Vec3::X),
            Vec3::Y
        ));
        // scale first: (1,0,0) → (2,0,0); then rotate: (0,2,0); then translate: (0,2,5)
        assert!(close(
            s.objects[2].to_world.transform_point3(Vec3::X),
            Vec3::new(0.0, 2.0, 5.0)
        ));
        assert!(close(
            s.objects[2].to_world.transform_point3(Vec3::Y),
            Vec3::new(-1.0, 0.0, 5.0)
        ));
        assert_eq!(s.objects[3].to_world, Mat4::from_scale(Vec3::splat(0.3)));
    }

    #[test]
    fn transform_as_a_sub_table() {
        let s = parse(&with("[[objects]]\nshape = \"cube\"\n[objects.transform]\nscale = 2\ntranslate = [1, 0, 0]\n")).unwrap();
        assert_eq!(
            s.objects[1].to_world.transform_point3(Vec3::X),
            Vec3::new(3.0, 0.0, 0.0)
        );
    }

    #[test]
    fn sphere_with_uniform_scale_and_rotation_is_accepted() {
        let s = parse(&with(
            "[[objects]]\nshape = \"sphere\"\ntransform = { scale = -2, rotate = { axis = [1, 1, 0], angle = 33 }, translate = [1, 2, 3] }\n",
        ));
        assert!(s.is_ok(), "{s:?}");
    }

    // ----- the full example of SCENE_FORMAT.md -------------------------------

    const FULL_EXAMPLE: &str = r#"model = "physical"            # physical (default) | classic

[render]                      # every field can be overridden on the command line
width = 512                   # default 512
height = 512                  # default 512
spp = 16                      # samples per pixel, default 16
max_depth = 8                 # global mode, Mitsuba's convention, -1 = no limit; default 8
rr_depth = 5                  # default 5
shading = "phong"             # none | flat | gouraud | phong (default)
shadows = true                # default true
light_samples = 1             # shadow rays per area light per sample, local mode; default 1
seed = 0                      # default 0; the same seed gives the same image, whatever the thread count

[camera]
eye = [0, 0, 3.9]
target = [0, 0, 0]
up = [0, 1, 0]                # default [0, 1, 0]
fov = 39.3077                 # degrees, default 45
fov_axis = "smaller"          # x (default) | y | smaller | larger
# matrix = [[-1,0,0,0],[0,1,0,0],[0,0,-1,3.9],[0,0,0,1]]   # instead of eye/target/up: Mitsuba's to_world

[materials.white]
kd = [0.885809, 0.698859, 0.666422]   # default [0.5, 0.5, 0.5]
ks = [0, 0, 0]                # default [0, 0, 0]
shininess = 1                 # α, default 1
# ka = [...]                  # default = kd
# emission = [...]            # radiance; default [0, 0, 0]; > 0 makes every object with it an area light

[materials.lamp]
kd = [0, 0, 0]
emission = [18.387, 13.9873, 6.75357]

[materials.gold]
preset = "brass"              # a built-in material; fields given beside it override it

[[objects]]
name = "floor"                # optional, used in messages
shape = "rectangle"           # rectangle | cube | sphere | disk | mesh
material = "white"            # default: a grey diffuse material
transform = { matrix = [[1,0,0,0],[0,0,1,-1],[0,-1,0,0],[0,0,0,1]] }   # Mitsuba's to_world, row-major

[[objects]]
shape = "cube"                # [-1, 1]^3
material = "white"
transform = { scale = [0.3, 0.6, 0.3], rotate = { axis = [0, 1, 0], angle = 18 }, translate = [-0.33, -0.4, -0.28] }   # scale, then rotate (degrees, right-handed: counter-clockwise seen from the tip of the axis), then translate

[[objects]]
shape = "sphere"              # analytic
center = [0, -0.6, 0.3]
radius = 0.4
material = "gold"
# tessellate = [32, 64]       # rings, segments: a triangle mesh instead, for flat and Gouraud shading

[[objects]]
shape = "mesh"
file = "meshes/bunny.obj"     # Wavefront OBJ; its MTL materials (Ka, Kd, Ks, Ns, Ke) are used where `material` is absent
face_normals = false          # default false
material = "white"
transform = { scale = 0.3, translate = [0, -1, 0] }

[[lights]]
type = "point"
position = [0, 0.9, 0]
intensity = [5, 5, 5]
attenuation = [0, 0, 1]       # a + b·d + c·d², default [0, 0, 1]

[[lights]]
type = "spot"
position = [0.5, 0.9, 0.5]
target = [0, -1, 0]           # or direction = [...]
intensity = [10, 10, 10]
cutoff = 30                   # degrees from the axis (half-angle of the cone), default 20 as in Mitsuba
exponent = 10                 # default 0
# beam_width = 20             # degrees; with it, the edge ramps linearly to zero at cutoff (Mitsuba's spot)

[[lights]]
type = "directional"
direction = [0, -1, -0.5]     # where the light travels
irradiance = [1, 1, 1]

[[lights]]
type = "ambient"
intensity = [0.05, 0.05, 0.05]
"#;

    #[test]
    fn full_example_parses() {
        let dir = temp_dir();
        let path = dir.join("scene.toml");
        std::fs::write(&path, FULL_EXAMPLE).unwrap();
        let s = load_scene(&path).unwrap();
        assert_eq!(s.path, path);
        assert_eq!(s.render, RenderSettings::default());
        assert_eq!(s.camera.fov, 39.3077);
        assert_eq!(s.camera.fov_axis, FovAxis::Smaller);
        let names: Vec<&str> = s.materials.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["white", "lamp", "gold"]);
        assert_eq!(s.materials[0].ka, s.materials[0].kd);
        assert!(s.materials[1].is_emissive());
        assert_eq!(s.materials[2].kd, preset("brass").unwrap().kd);
        assert_eq!(s.objects.len(), 4);
        assert_eq!(s.objects[0].name, "floor");
        assert_eq!(s.objects[0].material, Some(0));
        assert_eq!(s.objects[2].material, Some(2));
        assert_eq!(
            s.objects[2].shape,
            Shape::Sphere {
                center: Vec3::new(0.0, -0.6, 0.3),
                radius: 0.4,
                tessellate: None
            }
        );
        assert_eq!(
            s.objects[3].shape,
            Shape::Mesh {
                path: dir.join("meshes/bunny.obj"),
                face_normals: false
            }
        );
        assert!(close(
            s.objects[3].to_world.transform_point3(Vec3::X),
            Vec3::new(0.3, -1.0, 0.0)
        ));
        assert_eq!(s.lights.len(), 4);
        match &s.lights[1] {
            Light::Spot {
                direction,
                cutoff,
                exponent,
                ..
            } => {
                let want = (Vec3::new(0.0, -1.0, 0.0) - Vec3::new(0.5, 0.9, 0.5)).normalize();
                assert!(close(*direction, want));
                assert_eq!((*cutoff, *exponent), (30.0, 10.0));
            }
            other => panic!("{other:?}"),
        }
        match &s.lights[2] {
            Light::Directional { direction, .. } => {
                assert!(close(*direction, Vec3::new(0.0, -1.0, -0.5).normalize()))
            }
            other => panic!("{other:?}"),
        }
        // Without the mesh file it is an error naming the resolved path.
        std::fs::remove_file(dir.join("meshes/bunny.obj")).unwrap();
        let e = load_scene(&path).unwrap_err();
        assert_eq!(e.line, 56);
        assert_eq!(e.field, "objects[3].file");
        assert_eq!(
            e.message,
            format!(
                "mesh file not found: {}",
                dir.join("meshes/bunny.obj").display()
            )
        );
        std::fs::remove_dir_all(dir).ok();
    }

    // ----- errors: the file ------------------------------------------------

    #[test]
    fn unreadable_and_non_utf8_files() {
        let e = load_scene(Path::new("/nonexistent/dir/scene.toml")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("/nonexistent/dir/scene.toml:0: <file>: cannot read the scene file: "),
            "{e}"
        );
        let dir = temp_dir();
        let path = dir.join("bad.toml");
        std::fs::write(&path, b"[camera]\n\xff\xfe = 1\n").unwrap();
        let e = load_scene(&path).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("{}:2: <file>: not valid UTF-8 (at byte 9)", path.display())
        );
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn missing_camera_and_objects() {
        assert_eq!(
            err(""),
            "scene.toml:1: camera: missing: a scene needs a [camera] table and at least one object"
        );
        assert_eq!(
            err("[[objects]]\nshape = \"cube\"\n"),
            "scene.toml:1: camera: missing: a scene needs a [camera] table and at least one object"
        );
        assert_eq!(
            err("[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\n"),
            "scene.toml:1: objects: none given: a scene needs at least one [[objects]] entry (and a [camera])"
        );
        assert_eq!(
            err("objects = []\n[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\n"),
            "scene.toml:1: objects: none given: a scene needs at least one [[objects]] entry (and a [camera])"
        );
    }

    // ----- errors from toml ------------------------------------------------

    #[test]
    fn toml_errors_name_line_and_field() {
        // unknown field: the enclosing table's path and the key
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"sphere\"\n[[objects]]\nshape = \"sphere\"\nradiuss = 1\n"
            )),
            "scene.toml:10: objects[2].radiuss: unknown field `radiuss`, expected one of `name`, `shape`, `material`, \
             `transform`, `center`, `radius`, `tessellate`, `file`, `face_normals`"
        );
        assert_eq!(
            err(&with("[render]\nwidht = 3\n")),
            "scene.toml:7: render.widht: unknown field `widht`, expected one of `width`, `height`, `spp`, `max_depth`, \
             `rr_depth`, `shading`, `shadows`, `light_samples`, `seed`"
        );
        assert_eq!(
            err(&format!("colour = 1\n{BASE}")),
            "scene.toml:1: colour: unknown field `colour`, expected one of `model`, `render`, `camera`, `materials`, `objects`, `lights`"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { rotate = { axis = [0, 1, 0], angel = 3 } }\n"
            )),
            "scene.toml:8: objects[1].transform.rotate.angel: unknown field `angel`, expected `axis` or `angle`"
        );
        // wrong type
        assert_eq!(
            err(&with("[materials.white]\nshininess = \"high\"\n")),
            "scene.toml:7: materials.white.shininess: invalid type: string \"high\", expected f64"
        );
        assert_eq!(
            err(&with("[materials.white]\nkd = [1, \"0\", 0]\n")),
            "scene.toml:7: materials.white.kd[1]: invalid type: string \"0\", expected f64"
        );
        assert_eq!(
            err(&with("[materials.white]\nkd = [1, 0]\n")),
            "scene.toml:7: materials.white.kd: invalid length 2, expected an array of 3 numbers (or one number for all three)"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"point\"\nposition = [1, 2, 3, 4]\nintensity = 1\n"
            )),
            "scene.toml:8: lights[0].position: invalid length 4, expected an array of 3 numbers"
        );
        assert_eq!(
            err(&with("[render]\nspp = -1\n")),
            "scene.toml:7: render.spp: invalid value: integer `-1`, expected u32"
        );
        assert_eq!(
            err(&with("[render]\nwidth = 1.5\n")),
            "scene.toml:7: render.width: invalid type: floating point `1.5`, expected u32"
        );
        assert_eq!(
            err(&with("[render]\nheight = 99999999999\n")),
            "scene.toml:7: render.height: invalid value: integer `99999999999`, expected u32"
        );
        assert_eq!(
            err(&with("[render]\nshadows = 1\n")),
            "scene.toml:7: render.shadows: invalid type: integer `1`, expected a boolean"
        );
        assert_eq!(
            err(&with("[render]\nshading = \"smooth\"\n")),
            "scene.toml:7: render.shading: unknown variant `smooth`, expected one of `none`, `flat`, `gouraud`, `phong`"
        );
        assert_eq!(
            err(&with("[[objects]]\nshape = \"cylinder\"\n")),
            "scene.toml:7: objects[1].shape: unknown variant `cylinder`, expected one of `rectangle`, `cube`, `sphere`, `disk`, `mesh`"
        );
        // a table where an array is expected, and the other way round
        assert_eq!(
            err(&with("[lights]\ntype = \"point\"\n")),
            "scene.toml:6: lights: invalid type: map, expected a sequence"
        );
        assert_eq!(
            err(&format!("camera = 3\n{BASE}")),
            "scene.toml:2: camera: duplicate key"
        );
        assert_eq!(
            err(&with("[materials]\nkd = [1, 1, 1]\n")),
            "scene.toml:7: materials.kd: invalid type: sequence, expected a table"
        );
        assert_eq!(
            err(&with("[[objects]]\nshape = \"cube\"\ntransform = 5\n")),
            "scene.toml:8: objects[1].transform: invalid type: integer `5`, expected a table"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\n[objects.transform]\nscal = 2\n"
            )),
            "scene.toml:9: objects[1].transform.scal: unknown field `scal`, expected one of `matrix`, `scale`, `rotate`, `translate`"
        );
        assert_eq!(
            err(&format!("model = \"fancy\"\n{BASE}")),
            "scene.toml:1: model: unknown variant `fancy`, expected `physical` or `classic`"
        );
        // missing field: the table's path and the field
        assert_eq!(
            err(&with("[[objects]]\nname = \"x\"\n")),
            "scene.toml:6: objects[1].shape: missing field `shape`"
        );
        assert_eq!(
            err(&with("[[lights]]\nintensity = 1\n")),
            "scene.toml:6: lights[0].type: missing field `type`"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { rotate = { axis = [0, 1, 0] } }\n"
            )),
            "scene.toml:8: objects[1].transform.rotate.angle: missing field `angle`"
        );
    }

    #[test]
    fn toml_syntax_errors() {
        let e = parse(&with("[render]\nwidth = 5x\n")).unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (7, "render.width"), "{e}");
        let e = parse(&with("[materials.white]\nkd = [1, 0, 0\n")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "scene.toml:7: materials.white.kd[2]: unclosed array, expected `]`"
        );
        let e = parse("[camera\n").unwrap_err();
        assert_eq!(e.line, 1, "{e}");
        let e = parse(&with("[render]\nwidth = 1\nwidth = 2\n")).unwrap_err();
        assert_eq!(e.to_string(), "scene.toml:8: render.width: duplicate key");
        assert_eq!(
            err("garbage\n"),
            "scene.toml:1: garbage: key with no value, expected `=`"
        );
        assert_eq!(
            err("[render\n"),
            "scene.toml:1: render: unclosed table, expected `]`"
        );
    }

    // ----- errors from validation -----------------------------------------

    #[test]
    fn colour_errors() {
        assert_eq!(
            err(&with("[materials.white]\nkd = [-1, 0, 0]\n")),
            "scene.toml:7: materials.white.kd: colour components must be ≥ 0, got [-1, 0, 0]"
        );
        assert_eq!(
            err(&with("[materials.white]\nks = [nan, 0, 0]\n")),
            "scene.toml:7: materials.white.ks: must be finite, got [nan, 0, 0]"
        );
        assert_eq!(
            err(&with("[materials.white]\nemission = inf\n")),
            "scene.toml:7: materials.white.emission: must be finite, got [inf, inf, inf]"
        );
        assert_eq!(
            err(&with("[materials.white]\nka = [1e300, 0, 0]\n")),
            "scene.toml:7: materials.white.ka: is too large (beyond the f32 range), got [1e300, 0, 0]"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"ambient\"\nintensity = [0, -0.5, 0]\n"
            )),
            "scene.toml:8: lights[0].intensity: colour components must be ≥ 0, got [0, -0.5, 0]"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"point\"\nposition = [0, 0, 0]\nintensity = 1\ndiffuse = [0, 0, -1]\n"
            )),
            "scene.toml:10: lights[0].diffuse: colour components must be ≥ 0, got [0, 0, -1]"
        );
    }

    #[test]
    fn material_errors() {
        assert_eq!(
            err(
                "[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\n[[objects]]\nshape = \"cube\"\n[materials.white]\nshininess = -1\n"
            ),
            "scene.toml:7: materials.white.shininess: must be ≥ 0, got -1"
        );
        assert_eq!(
            err(&with("[materials.white]\nshininess = nan\n")),
            "scene.toml:7: materials.white.shininess: must be a finite number, got nan"
        );
        assert_eq!(
            err(&with("[materials.gold]\npreset = \"brasss\"\n")),
            format!(
                "scene.toml:7: materials.gold.preset: unknown preset `brasss`; known presets: {}",
                PRESET_NAMES.join(", ")
            )
        );
        assert_eq!(
            err(&with("[materials.\"my gold\"]\nshininess = -2\n")),
            "scene.toml:7: materials.\"my gold\".shininess: must be ≥ 0, got -2"
        );
        assert_eq!(
            err(&with(
                "[materials.white]\n[[objects]]\nshape = \"cube\"\nmaterial = \"whte\"\n"
            )),
            "scene.toml:9: objects[1].material: no material named `whte` (defined: white)"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\nmaterial = \"gold\"\n"
            )),
            "scene.toml:8: objects[1].material: no material named `gold` (none are defined); \
             to use the preset, add [materials.gold] with preset = \"gold\""
        );
    }

    #[test]
    fn direction_errors() {
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"directional\"\ndirection = [0, 0, 0]\nirradiance = 1\n"
            )),
            "scene.toml:8: lights[0].direction: must not be zero-length, got [0, 0, 0]"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"spot\"\nposition = [0, 0, 0]\nintensity = 1\ndirection = [0, 0, 0]\n"
            )),
            "scene.toml:10: lights[0].direction: must not be zero-length, got [0, 0, 0]"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"spot\"\nposition = [1, 2, 3]\nintensity = 1\ntarget = [1, 2, 3]\n"
            )),
            "scene.toml:10: lights[0].target: equals the position: the direction is zero-length"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { rotate = { axis = [0, 0, 0], angle = 3 } }\n"
            )),
            "scene.toml:8: objects[1].transform.rotate.axis: must not be zero-length, got [0, 0, 0]"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { rotate = { axis = [0, 0, 1], angle = inf } }\n"
            )),
            "scene.toml:8: objects[1].transform.rotate.angle: must be a finite number, got inf"
        );
        assert_eq!(
            err(
                "[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\nup = [0, 0, 0]\n[[objects]]\nshape = \"cube\"\n"
            ),
            "scene.toml:4: camera.up: must not be zero-length, got [0, 0, 0]"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"point\"\nposition = [nan, 0, 0]\nintensity = 1\n"
            )),
            "scene.toml:8: lights[0].position: must be finite, got [nan, 0, 0]"
        );
    }

    #[test]
    fn spot_errors() {
        let spot = |extra: &str| {
            with(&format!(
                "[[lights]]\ntype = \"spot\"\nposition = [0, 0, 0]\nintensity = 1\ndirection = [0, -1, 0]\n{extra}"
            ))
        };
        // the extra line is line 11
        assert_eq!(
            err(&spot("cutoff = 0\n")),
            "scene.toml:11: lights[0].cutoff: must be in (0, 180] degrees, got 0"
        );
        assert_eq!(
            err(&spot("cutoff = 180.5\n")),
            "scene.toml:11: lights[0].cutoff: must be in (0, 180] degrees, got 180.5"
        );
        assert!(parse(&spot("cutoff = 180\n")).is_ok());
        assert_eq!(
            err(&spot("cutoff = 30\nbeam_width = 40\n")),
            "scene.toml:12: lights[0].beam_width: must be in (0, cutoff] = (0, 30] degrees, got 40"
        );
        assert_eq!(
            err(&spot("beam_width = 0\n")),
            "scene.toml:11: lights[0].beam_width: must be in (0, cutoff] = (0, 20] degrees, got 0"
        );
        assert!(parse(&spot("beam_width = 20\n")).is_ok());
        assert_eq!(
            err(&spot("exponent = -1\n")),
            "scene.toml:11: lights[0].exponent: must be ≥ 0, got -1"
        );
        assert_eq!(
            err(&spot("target = [0, -1, 0]\n")),
            "scene.toml:11: lights[0].target: give either `direction` or `target`, not both"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"spot\"\nposition = [0, 0, 0]\nintensity = 1\n"
            )),
            "scene.toml:6: lights[0].direction: missing: a spot light needs `direction` or `target`"
        );
    }

    #[test]
    fn attenuation_errors() {
        let point = |a: &str| {
            with(&format!(
                "[[lights]]\ntype = \"point\"\nposition = [0, 0, 0]\nintensity = 1\nattenuation = {a}\n"
            ))
        };
        assert_eq!(
            err(&point("[1, -0.5, 0]")),
            "scene.toml:10: lights[0].attenuation: coefficients must be ≥ 0, got [1, -0.5, 0]"
        );
        assert_eq!(
            err(&point("[0, 0, 0]")),
            "scene.toml:10: lights[0].attenuation: must not be all zero: 1/(a + b·d + c·d²) would be infinite"
        );
        assert!(parse(&point("[1, 0, 0]")).is_ok());
    }

    #[test]
    fn light_field_errors() {
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"ambient\"\nintensity = 1\nposition = [0, 0, 0]\n"
            )),
            "scene.toml:9: lights[0].position: not a field of a `ambient` light (only point, spot lights have it)"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"point\"\nposition = [0, 0, 0]\nintensity = 1\ncutoff = 3\n"
            )),
            "scene.toml:10: lights[0].cutoff: not a field of a `point` light (only spot lights have it)"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"directional\"\ndirection = [0, -1, 0]\nintensity = 1\n"
            )),
            "scene.toml:9: lights[0].intensity: not a field of a `directional` light (only ambient, point, spot lights have it)"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"ambient\"\nintensity = 1\nspecular = 1\n"
            )),
            "scene.toml:9: lights[0].specular: not a field of a `ambient` light (only point, spot, directional lights have it)"
        );
        assert_eq!(
            err(&with("[[lights]]\ntype = \"point\"\nintensity = 1\n")),
            "scene.toml:6: lights[0].position: missing: a point light needs `position`"
        );
        assert_eq!(
            err(&with("[[lights]]\ntype = \"ambient\"\n")),
            "scene.toml:6: lights[0].intensity: missing: a ambient light needs `intensity`"
        );
        assert_eq!(
            err(&with(
                "[[lights]]\ntype = \"directional\"\ndirection = [0, 0, 1]\n"
            )),
            "scene.toml:6: lights[0].irradiance: missing: a directional light needs `irradiance`"
        );
    }

    #[test]
    fn shape_errors() {
        assert_eq!(
            err(&with("[[objects]]\nshape = \"sphere\"\nradius = 0\n")),
            "scene.toml:8: objects[1].radius: must be > 0, got 0"
        );
        assert_eq!(
            err(&with("[[objects]]\nshape = \"sphere\"\nradius = -1\n")),
            "scene.toml:8: objects[1].radius: must be > 0, got -1"
        );
        assert_eq!(
            err(&with("[[objects]]\nshape = \"cube\"\nradius = 1\n")),
            "scene.toml:8: objects[1].radius: not a field of shape `cube` (only `sphere` has it)"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"rectangle\"\nfile = \"a.obj\"\n"
            )),
            "scene.toml:8: objects[1].file: not a field of shape `rectangle` (only `mesh` has it)"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"sphere\"\nface_normals = true\n"
            )),
            "scene.toml:8: objects[1].face_normals: not a field of shape `sphere` (only `mesh` has it)"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"mesh\"\ncenter = [0, 0, 0]\nfile = \"x.obj\"\n"
            )),
            "scene.toml:8: objects[1].center: not a field of shape `mesh` (only `sphere` has it)"
        );
        assert_eq!(
            err(&with("[[objects]]\nshape = \"mesh\"\n")),
            "scene.toml:6: objects[1].file: missing: a mesh needs `file`"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"mesh\"\nfile = \"meshes/nope.obj\"\n"
            )),
            "scene.toml:8: objects[1].file: mesh file not found: meshes/nope.obj"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"sphere\"\ntessellate = [1, 8]\n"
            )),
            "scene.toml:8: objects[1].tessellate: [rings, segments] needs rings ≥ 2 and segments ≥ 3, got [1, 8]"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"sphere\"\ntessellate = [4, 2]\n"
            )),
            "scene.toml:8: objects[1].tessellate: [rings, segments] needs rings ≥ 2 and segments ≥ 3, got [4, 2]"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"sphere\"\ntessellate = [100000, 100000]\n"
            )),
            "scene.toml:8: objects[1].tessellate: too large: 100000 × 100000 quads, at most 2^24"
        );
        assert!(
            parse(&with(
                "[[objects]]\nshape = \"sphere\"\ntessellate = [2, 3]\n"
            ))
            .is_ok()
        );
    }

    #[test]
    fn mesh_paths_are_relative_to_the_scene_file() {
        let dir = temp_dir();
        let text = with("[[objects]]\nshape = \"mesh\"\nfile = \"meshes/bunny.obj\"\n");
        let s = parse_scene(&text, &dir.join("scene.toml")).unwrap();
        assert_eq!(
            s.objects[1].shape,
            Shape::Mesh {
                path: dir.join("meshes/bunny.obj"),
                face_normals: false
            }
        );
        let e = parse_scene(
            &with("[[objects]]\nshape = \"mesh\"\nfile = \"meshes\"\n"),
            &dir.join("scene.toml"),
        )
        .unwrap_err();
        assert_eq!(
            e.message,
            format!("mesh file is not a file: {}", dir.join("meshes").display())
        );
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn sphere_transform_errors() {
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"sphere\"\ntransform = { scale = [1, 2, 1] }\n"
            )),
            "scene.toml:8: objects[1].transform: non-uniform scale or shear on an analytic sphere; scale it uniformly, or tessellate it"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"sphere\"\ntransform = { matrix = [[1,0.5,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]] }\n"
            )),
            "scene.toml:8: objects[1].transform: non-uniform scale or shear on an analytic sphere; scale it uniformly, or tessellate it"
        );
        // within the relative tolerance 1e-4
        assert!(
            parse(&with(
                "[[objects]]\nshape = \"sphere\"\ntransform = { scale = [2, 2.0001, 2] }\n"
            ))
            .is_ok()
        );
        assert!(
            parse(&with(
                "[[objects]]\nshape = \"sphere\"\ntransform = { scale = [2, 2.001, 2] }\n"
            ))
            .is_err()
        );
        // scaled non-uniformly, but not a sphere: fine
        assert!(
            parse(&with(
                "[[objects]]\nshape = \"disk\"\ntransform = { scale = [1, 2, 1] }\n"
            ))
            .is_ok()
        );
    }

    #[test]
    fn transform_errors() {
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { matrix = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], translate = [1, 0, 0] }\n"
            )),
            "scene.toml:8: objects[1].transform: give either `matrix` or `scale`/`rotate`/`translate`, not both"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { matrix = [[1,0,0,0],[0,1,0,0],[0,0,0,0],[0,0,0,1]] }\n"
            )),
            "scene.toml:8: objects[1].transform.matrix: is singular: its upper-left 3×3 part has no inverse"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { matrix = [[1,2,3,0],[4,5,6,0],[7,8,9,0],[0,0,0,1]] }\n"
            )),
            "scene.toml:8: objects[1].transform.matrix: is singular: its upper-left 3×3 part has no inverse"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { matrix = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,1,1]] }\n"
            )),
            "scene.toml:8: objects[1].transform.matrix: the last row must be [0, 0, 0, 1] (an affine transform), got [0, 0, 1, 1]"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { matrix = [[1,0,0,nan],[0,1,0,0],[0,0,1,0],[0,0,0,1]] }\n"
            )),
            "scene.toml:8: objects[1].transform.matrix: must be finite (in the f32 range), got nan in row 1"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { matrix = [[1,0,0,0],[0,1,0,0],[0,0,1,0]] }\n"
            )),
            "scene.toml:8: objects[1].transform.matrix: invalid length 3, expected an array of 4 arrays"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { scale = 0 }\n"
            )),
            "scene.toml:8: objects[1].transform: is singular (a scale of 0?): its 3×3 part has no inverse"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { scale = [1, 1, nan] }\n"
            )),
            "scene.toml:8: objects[1].transform.scale: must be finite, got [1, 1, nan]"
        );
        assert_eq!(
            err(&with(
                "[[objects]]\nshape = \"cube\"\ntransform = { translate = [1, 1, -inf] }\n"
            )),
            "scene.toml:8: objects[1].transform.translate: must be finite, got [1, 1, -inf]"
        );
    }

    #[test]
    fn render_errors() {
        for field in ["width", "height", "spp", "light_samples"] {
            assert_eq!(
                err(&format!("[render]\n{field} = 0\n{BASE}")),
                format!("scene.toml:2: render.{field}: must be ≥ 1, got 0")
            );
        }
        assert_eq!(
            err(&format!("[render]\nmax_depth = 0\n{BASE}")),
            "scene.toml:2: render.max_depth: must be -1 (no limit) or ≥ 1, got 0"
        );
        assert_eq!(
            err(&format!("[render]\nmax_depth = -2\n{BASE}")),
            "scene.toml:2: render.max_depth: must be -1 (no limit) or ≥ 1, got -2"
        );
        assert_eq!(
            err(&format!("[render]\nrr_depth = 0\n{BASE}")),
            "scene.toml:2: render.rr_depth: must be ≥ 1 (as in Mitsuba), got 0"
        );
        assert_eq!(
            err(&format!(
                "[render]\nwidth = 100000\nheight = 100000\n{BASE}"
            )),
            "scene.toml:1: render: image too large: 100000 × 100000 = 10000000000 pixels, at most 2^28 = 268435456"
        );
        assert_eq!(
            err(&format!(
                "[render]\nwidth = 16384\nheight = 16384\nspp = 4097\n{BASE}"
            )),
            "scene.toml:1: render: too large: 16384 × 16384 pixels × 4097 spp = 1099780063232 samples, at most 2^40 = 1099511627776"
        );
        assert!(
            parse(&format!(
                "[render]\nwidth = 16384\nheight = 16384\nspp = 4096\n{BASE}"
            ))
            .is_ok()
        );
        assert!(parse(&format!("[render]\nmax_depth = 1\nrr_depth = 1\n{BASE}")).is_ok());
        assert!(check_render(&RenderSettings::default()).is_ok());
        assert_eq!(
            check_render(&RenderSettings {
                spp: 0,
                ..Default::default()
            })
            .unwrap_err()
            .0,
            "spp"
        );
    }

    #[test]
    fn camera_errors() {
        let cam = |body: &str| format!("[camera]\n{body}[[objects]]\nshape = \"cube\"\n");
        assert_eq!(
            err(&cam("eye = [0, 5, 0]\ntarget = [0, 0, 0]\n")),
            "scene.toml:1: camera.up: the default up [0, 1, 0] is parallel to the view direction (target - eye); give `up`"
        );
        assert_eq!(
            err(&cam(
                "eye = [0, 5, 0]\ntarget = [0, 0, 0]\nup = [0, -2, 0]\n"
            )),
            "scene.toml:4: camera.up: is parallel to the view direction (target - eye)"
        );
        assert!(
            parse(&cam(
                "eye = [0, 5, 0]\ntarget = [0, 0, 0]\nup = [0, 0, -1]\n"
            ))
            .is_ok()
        );
        assert_eq!(
            err(&cam("eye = [1, 2, 3]\ntarget = [1, 2, 3]\n")),
            "scene.toml:3: camera.target: equals camera.eye: the view direction is zero-length"
        );
        assert_eq!(
            err(&cam("eye = [0, 0, 1]\ntarget = [0, 0, 0]\nfov = 180\n")),
            "scene.toml:4: camera.fov: must be in (0, 180) degrees, got 180"
        );
        assert_eq!(
            err(&cam("eye = [0, 0, 1]\ntarget = [0, 0, 0]\nfov = 0\n")),
            "scene.toml:4: camera.fov: must be in (0, 180) degrees, got 0"
        );
        assert_eq!(
            err(&cam("eye = [0, 0, 1]\ntarget = [0, 0, 0]\nfov = 1e-300\n")),
            "scene.toml:4: camera.fov: must be in (0, 180) degrees, got 1e-300"
        );
        assert_eq!(
            err(&cam("eye = [0, 0, 1]\ntarget = [0, 0, 0]\nfov = nan\n")),
            "scene.toml:4: camera.fov: must be a finite number, got nan"
        );
        assert_eq!(
            err(&cam("target = [0, 0, 0]\n")),
            "scene.toml:1: camera.eye: missing: give `eye` and `target` (or `matrix`)"
        );
        assert_eq!(
            err(&cam("eye = [0, 0, 0]\n")),
            "scene.toml:1: camera.target: missing: give `eye` and `target` (or `matrix`)"
        );
        assert_eq!(
            err(&cam(
                "eye = [0, 0, 1]\nmatrix = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n"
            )),
            "scene.toml:3: camera.matrix: give either `matrix` or `eye`/`target`/`up`, not both"
        );
        assert_eq!(
            err(&cam("matrix = [[1,0,0,0],[0,1,0,0],[0,0,0,0],[0,0,0,1]]\n")),
            "scene.toml:2: camera.matrix: is singular: its upper-left 3×3 part has no inverse"
        );
        assert_eq!(
            err(&cam(
                "matrix = [[1,0,0,0],[0,1,0,0],[0,0,1,inf],[0,0,0,1]]\n"
            )),
            "scene.toml:2: camera.matrix: must be finite (in the f32 range), got inf in row 3"
        );
        assert_eq!(
            err(&cam("matrix = [[2,0,0,0],[0,2,0,0],[0,0,2,0],[0,0,0,1]]\n")),
            "scene.toml:2: camera.matrix: must be a rotation and a translation: scale or shear in a camera's to_world is not allowed (as in Mitsuba)"
        );
        // a mirrored camera is allowed (Mitsuba's has_scale allows it too)
        assert!(
            parse(&cam(
                "matrix = [[-1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n"
            ))
            .is_ok()
        );
    }

    // ----- robustness ------------------------------------------------------

    /// xorshift64*: a small deterministic generator for the fuzz tests.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }
    }

    #[test]
    fn prefixes_and_garbage_never_panic() {
        let path = Path::new("scene.toml");
        let mut ok = 0;
        for (i, _) in FULL_EXAMPLE.char_indices() {
            if parse_scene(&FULL_EXAMPLE[..i], path).is_ok() {
                ok += 1;
            }
        }
        // those that end after the first object and before the mesh
        assert!(ok > 0);

        let mut rng = Rng(0x1234_5678_9abc_def0);
        let alphabet = b"[]{}=,.\"'#\n -+0123456789eEinfatrux_objectsmaterialsligh";
        for round in 0..4000 {
            let len = (rng.next() % 200) as usize;
            let bytes: Vec<u8> = if round % 2 == 0 {
                (0..len).map(|_| rng.next() as u8).collect()
            } else {
                (0..len)
                    .map(|_| alphabet[(rng.next() % alphabet.len() as u64) as usize])
                    .collect()
            };
            let text = String::from_utf8_lossy(&bytes);
            let _ = parse_scene(&text, path);
        }
        // mutations of a valid file: one byte replaced, or a line dropped
        let base = BASE.to_owned()
            + "[[objects]]\nshape = \"sphere\"\nradius = 2\n[[lights]]\ntype = \"spot\"\nposition = [0, 1, 0]\ntarget = [0, 0, 0]\nintensity = 1\ncutoff = 30\nbeam_width = 10\n[render]\nspp = 2\n[materials.a]\npreset = \"gold\"\n";
        assert!(parse_scene(&base, path).is_ok());
        for _ in 0..4000 {
            let mut bytes = base.clone().into_bytes();
            let at = (rng.next() as usize) % bytes.len();
            bytes[at] = alphabet[(rng.next() % alphabet.len() as u64) as usize];
            let text = String::from_utf8_lossy(&bytes);
            if let Err(e) = parse_scene(&text, path) {
                assert!(
                    e.line >= 1 && !e.field.is_empty() && !e.message.is_empty(),
                    "{e:?}"
                );
            }
        }
        // edge cases
        for text in [
            "",
            "\n",
            "\u{feff}",
            "=",
            "[",
            "[[",
            "[[objects]]",
            "[[objects]]\nshape = \"sphere\"\nradius = 1e39",
            "a = [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]",
            "[render]\nseed = -1\n",
            "[render]\nmax_depth = 9999999999999\n",
            "[render]\nseed = 1979-05-27\n",
            "[camera]\neye = [1e38, 1e38, 1e38]\ntarget = [-1e38, -1e38, -1e38]\n[[objects]]\nshape = \"cube\"\n",
            "[camera]\nfov = 1e-300\neye = [0, 0, 1]\ntarget = [0, 0, 0]\n[[objects]]\nshape = \"cube\"\n",
            "[camera]\neye = [0, 0, 1e-45]\ntarget = [0, 0, 0]\n[[objects]]\nshape = \"cube\"\n",
            "[materials]\nx = 1\n",
            "materials = []\n",
            "objects = [1]\n",
            "lights = [{}]\n",
        ] {
            let _ = parse_scene(text, path);
        }
        let deep = "a = ".to_owned() + &"[".repeat(100_000) + &"]".repeat(100_000);
        let _ = parse_scene(&deep, path);
    }
}
