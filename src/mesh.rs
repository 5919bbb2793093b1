//! Wavefront OBJ loading: an OBJ file (and its MTL materials) becomes
//! world-space [`TriangleMesh`]es, one per `tobj` model (an `o`/`g` group, split
//! again wherever `usemtl` changes the material).
//!
//! What [`load_obj`] does, in order:
//! 1. Reads the file, replacing invalid UTF-8 (warning), and pre-scans it:
//!    every face index is checked (0, out of range, relative index before the
//!    first vertex, unparsable) so that `tobj` never sees an index it could
//!    overflow on; such a file is an error naming the line. Polylines (`l`)
//!    and faces with fewer than 3 vertices are ignored (warning).
//! 2. Parses it with `tobj` (`triangulate`: polygons become fans from their
//!    first vertex). Positions and normals are indexed separately; vertices
//!    are rebuilt per mesh, one per distinct (position index, normal index)
//!    pair.
//! 3. Transforms positions by `to_world`, normals by its inverse transpose
//!    (renormalised). If `to_world` is a mirror (det < 0) every triangle is
//!    re-wound so that its geometric normal `(p1 − p0) × (p2 − p0)` keeps
//!    pointing to the side the file's counter-clockwise winding makes the front
//!    (= the inverse-transpose image of the local front), as the file's normals
//!    do.
//! 4. Drops, counts and reports (one warning line per mesh) triangles with a
//!    repeated vertex index, with a non-finite corner (NaN/Inf in the file or
//!    after the transform) or with zero world-space area. Vertices no kept
//!    triangle uses are dropped too, so every position in the output is finite.
//! 5. Normals: with `face_normals`, none (`normals: None`). Else the file's
//!    (a zero-length or non-finite `vn`, or a corner without `vn` in a file
//!    that has them, gets the computed normal below, counted). Else computed:
//!    angle-weighted (Thürmer and Wüthrich 1998) in world space after the
//!    transform, exactly as Mitsuba 3's `Mesh::recompute_vertex_normals`
//!    (f32, normalised face normal × corner angle, Mitsuba's `unit_angle`),
//!    vertices shared by OBJ position index across the whole file (also across
//!    groups and materials, as Mitsuba's one-mesh-per-file loader does). A
//!    vertex whose face normals cancel out gets the normal of its first face
//!    (Mitsuba: an arbitrary (1, 0, 0)), counted. Two differences from
//!    Mitsuba, both outside the project's meshes: Mitsuba's loader also splits
//!    vertices at texture seams (its key is v/vt/vn), so a file with `vt` and
//!    no `vn` gets creases there in Mitsuba and none here; and Mitsuba does not
//!    re-wind under a mirror, so its computed normals then point to the other
//!    side (here they stay on the front, see 3).
//! 6. Materials: see [`load_obj`].

use crate::geometry::TriangleMesh;
use crate::scene::Material;
use glam::{Mat3, Mat4, Vec3, Vec4};
use std::borrow::Cow;
use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// What [`load_obj`] returns.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadedObj {
    /// World-space meshes, each with one material (an index into the
    /// `materials` table passed to [`load_obj`]), none of them empty.
    pub meshes: Vec<TriangleMesh>,
    /// Human-readable warnings, each starting with the file or mesh name, at
    /// most one line per mesh plus a few per file (e.g. `bunny.obj: dropped 3
    /// zero-area triangles`). The caller decides how to show them.
    pub warnings: Vec<String>,
}

/// Why an OBJ could not be loaded. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The OBJ (or an MTL that exists) could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The OBJ or one of its MTL files is malformed; `line` is 1-based where known.
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        path: PathBuf,
        line: Option<usize>,
        message: String,
    },
    /// Nothing left to render: no faces, or every triangle was degenerate.
    #[error("{}: no triangles{detail}", path.display())]
    NoTriangles { path: PathBuf, detail: String },
    /// `to_world` is not a finite, invertible affine map.
    #[error("{}: unusable transform: {message}", path.display())]
    Transform { path: PathBuf, message: String },
}

/// Loads a Wavefront OBJ file as world-space triangle meshes.
///
/// * `to_world`: Mitsuba's `to_world` (column vectors); must be affine, finite
///   and invertible.
/// * `face_normals`: shade with face normals (`normals: None`), Mitsuba's
///   `face_normals`.
/// * `material_override`: `Some(i)`: every mesh uses material `i` and the MTL
///   is not read at all (so a missing one is no problem). `None`: each MTL
///   material that a mesh uses becomes a [`Material`] named `FILE.mtl:NAME`
///   with ka = `Ka` (= kd where `Ka` is missing, MODEL.md), kd = `Kd`, ks =
///   `Ks`, shininess = `Ns`, emission = `Ke`; a missing `Kd`, `Ks`, `Ns`, `Ke`
///   takes the scene-file default (0.5 grey, 0, 1, 0). Meshes without a
///   material (no `usemtl`, an unknown name, a missing MTL file: warnings)
///   get [`Material::default_grey`]. Materials are appended to `materials`
///   in MTL order, once each; one identical to an entry already in the table
///   (same name and values, e.g. the same OBJ loaded twice) is reused.
///
/// Errors: unreadable file, malformed OBJ/MTL (with the line where known),
/// unusable transform, no triangles. Never panics on bad input.
pub fn load_obj(
    path: &Path,
    to_world: Mat4,
    face_normals: bool,
    material_override: Option<u32>,
    materials: &mut Vec<Material>,
) -> Result<LoadedObj, MeshError> {
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    let transform = WorldTransform::new(path, to_world)?;

    let bytes = std::fs::read(path).map_err(|source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut warnings = Vec::new();
    let text = String::from_utf8_lossy(&bytes);
    if matches!(text, Cow::Owned(_)) {
        warnings.push(format!(
            "{file_name}: invalid UTF-8 replaced (not a text file?)"
        ));
    }

    let scan = scan(path, &text)?;
    if scan.small_faces > 0 {
        warnings.push(format!(
            "{file_name}: ignored {} faces with fewer than 3 vertices",
            scan.small_faces
        ));
    }
    let text: Cow<str> = if scan.polylines > 0 {
        warnings.push(format!(
            "{file_name}: ignored {} polylines (l)",
            scan.polylines
        ));
        Cow::Owned(blank_polylines(&text))
    } else {
        text
    };

    // tobj, with an MTL loader that records what happened to each library.
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mtl = RefCell::new(MtlLog::default());
    // `..Default::default()` covers fields tobj adds under its optional features.
    #[allow(clippy::needless_update)]
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    let parsed = tobj::load_obj_buf(&mut text.as_bytes(), &options, |lib: &Path| {
        if material_override.is_some() {
            return Ok(Default::default());
        }
        load_mtl_lib(&dir.join(lib), &mut mtl.borrow_mut())
    });
    let (models, tobj_materials) = parsed.map_err(|e| diagnose(path, &text, e))?;
    let mtl = mtl.into_inner();
    if let Some(e) = mtl.error {
        return Err(e);
    }
    for missing in &mtl.missing {
        warnings.push(format!(
            "{file_name}: material library {} not found; using the default grey material",
            missing.display()
        ));
    }
    let tobj_materials = tobj_materials.unwrap_or_default();
    if material_override.is_none() {
        for (name, line) in &scan.usemtl {
            if !tobj_materials.iter().any(|m| &m.name == name) && mtl.missing.is_empty() {
                warnings.push(format!(
                    "{file_name}:{line}: usemtl {name}: no such material in the material \
                     library; using the default grey material"
                ));
            }
        }
    }

    // Which file normals to trust, and how vertices are shared for computed normals.
    let use_file_normals = !face_normals && scan.corners_with_vn > 0;
    if scan.corners_with_vn == 0 && scan.nvn > 0 && !face_normals {
        warnings.push(format!(
            "{file_name}: has vn lines but no face uses them; normals are computed"
        ));
    }
    let mixed_vn = use_file_normals && scan.corners_without_vn > 0;
    let nonempty_models = models.iter().filter(|m| !m.mesh.indices.is_empty()).count();
    let corners_total: usize = models.iter().map(|m| m.mesh.indices.len()).sum();
    let need_corners = !face_normals && (mixed_vn || (!use_file_normals && nonempty_models > 1));
    let corners = if need_corners {
        let c = corner_table(&text, mixed_vn);
        if c.v.len() == corners_total {
            Some(c)
        } else {
            warnings.push(format!(
                "{file_name}: could not match faces to vertex indices; normals are \
                 smoothed within each group only"
            ));
            None
        }
    } else {
        None
    };
    if mixed_vn {
        warnings.push(format!(
            "{file_name}: {} face corners have no vn; their normals are computed",
            scan.corners_without_vn
        ));
    }

    // Per model: world positions, kept triangles (as corner numbers), counts.
    let mut prepared = Vec::with_capacity(models.len());
    let mut offset = 0usize;
    for model in &models {
        let p = prepare(model, offset, &transform);
        offset += model.mesh.indices.len();
        prepared.push(p);
    }

    // Angle-weighted normals, needed unless face normals or all file normals are usable.
    let global_share = corners.as_ref().map(|c| &c.v[..]);
    let mut global_acc = global_share.map(|_| NormalAcc::new(scan.nv));
    if let (Some(acc), Some(share)) = (global_acc.as_mut(), global_share) {
        for p in &prepared {
            acc.add_triangles(&p.world, &p.kept, |k| {
                (p.local_pos(k), share[p.offset + k as usize] as usize)
            });
        }
        acc.finish();
    }

    // Materials: used tobj materials in MTL order, then the default grey.
    let lib_of = mtl.lib_paths(tobj_materials.len());
    let mut material_index: HashMap<usize, u32> = HashMap::new();
    let mut grey_index = None;
    if material_override.is_none() {
        let mut used: Vec<usize> = prepared
            .iter()
            .filter(|p| !p.kept.is_empty())
            .filter_map(|p| p.material)
            .filter(|&m| m < tobj_materials.len())
            .collect();
        used.sort_unstable();
        used.dedup();
        for m in used {
            let mat = convert_material(&tobj_materials[m], &lib_of[m])?;
            material_index.insert(m, find_or_push(materials, mat));
        }
    }

    let mut meshes = Vec::new();
    let mut dropped_total = 0usize;
    for (model, p) in models.iter().zip(&prepared) {
        dropped_total += p.counts.dropped();
        if p.kept.is_empty() {
            if p.input_triangles > 0 {
                warnings.push(format!(
                    "{}: all {} triangles dropped ({})",
                    mesh_name(&file_name, model, &tobj_materials),
                    p.input_triangles,
                    p.counts.describe_drops()
                ));
            }
            continue;
        }
        let material = match material_override {
            Some(i) => i,
            None => match model.mesh.material_id.and_then(|m| material_index.get(&m)) {
                Some(&i) => i,
                None => *grey_index
                    .get_or_insert_with(|| find_or_push(materials, Material::default_grey())),
            },
        };
        let name = mesh_name(&file_name, model, &tobj_materials);
        let (mesh, counts) = build_mesh(
            model,
            p,
            &transform,
            face_normals,
            use_file_normals,
            corners.as_ref(),
            global_acc.as_ref(),
            name,
            material,
        );
        if let Some(w) = counts.warning(&mesh.name) {
            warnings.push(w);
        }
        meshes.push(mesh);
    }

    if meshes.is_empty() {
        let detail = if dropped_total > 0 {
            format!(" ({dropped_total} degenerate triangles dropped)")
        } else {
            String::new()
        };
        return Err(MeshError::NoTriangles {
            path: path.to_path_buf(),
            detail,
        });
    }
    Ok(LoadedObj { meshes, warnings })
}

/// Smooth vertex normals of an indexed triangle mesh, angle-weighted
/// (Thürmer and Wüthrich 1998) exactly as Mitsuba 3's
/// `Mesh::recompute_vertex_normals`: each triangle adds its unit normal
/// `normalize((p1 − p0) × (p2 − p0))` times its corner angle to each of its
/// vertices; zero-area triangles (and triangles with an index out of range)
/// add nothing. A vertex whose sum cancels out gets the normal of its first
/// triangle, or +z if it has none.
pub fn compute_vertex_normals(positions: &[Vec3], indices: &[[u32; 3]]) -> Vec<Vec3> {
    let mut acc = NormalAcc::new(positions.len());
    acc.add_triangles(positions, indices, |i| (i, i as usize));
    acc.finish();
    let mut normals: Vec<Option<Vec3>> = (0..positions.len()).map(|i| acc.normal(i)).collect();
    first_face_fallback(positions, indices, &mut normals);
    normals.into_iter().map(|n| n.unwrap_or(Vec3::Z)).collect()
}

/// Fills each `None` with the unit normal of the first non-degenerate
/// triangle using that vertex; returns how many were filled.
fn first_face_fallback(
    positions: &[Vec3],
    indices: &[[u32; 3]],
    normals: &mut [Option<Vec3>],
) -> usize {
    let mut missing = normals.iter().filter(|n| n.is_none()).count();
    let mut filled = 0;
    for tri in indices {
        if missing == 0 {
            break;
        }
        let Some(v) = tri
            .iter()
            .map(|&i| positions.get(i as usize).copied())
            .collect::<Option<Vec<_>>>()
        else {
            continue;
        };
        let n = (v[1] - v[0]).cross(v[2] - v[0]).normalize_or_zero();
        if n == Vec3::ZERO {
            continue;
        }
        for &i in tri {
            if let Some(slot @ None) = normals.get_mut(i as usize) {
                *slot = Some(n);
                missing -= 1;
                filled += 1;
            }
        }
    }
    filled
}

// ---------------------------------------------------------------------------
// Transform

struct WorldTransform {
    to_world: Mat4,
    normal_matrix: Mat3,
    /// det < 0: re-wind triangles.
    flip: bool,
}

impl WorldTransform {
    fn new(path: &Path, to_world: Mat4) -> Result<WorldTransform, MeshError> {
        let fail = |message: &str| MeshError::Transform {
            path: path.to_path_buf(),
            message: message.to_string(),
        };
        if !to_world.is_finite() {
            return Err(fail("not finite"));
        }
        if to_world.row(3) != Vec4::W {
            return Err(fail("not affine (last row is not 0 0 0 1)"));
        }
        let linear = Mat3::from_mat4(to_world);
        let det = linear.determinant();
        let normal_matrix = linear.inverse().transpose();
        if det == 0.0 || !det.is_finite() || !normal_matrix.is_finite() {
            return Err(fail("singular (determinant 0)"));
        }
        Ok(WorldTransform {
            to_world,
            normal_matrix,
            flip: det < 0.0,
        })
    }
}

// ---------------------------------------------------------------------------
// Pre-scan

#[derive(Default)]
struct Scan {
    nv: usize,
    nvn: usize,
    corners_with_vn: usize,
    corners_without_vn: usize,
    small_faces: usize,
    polylines: usize,
    /// Distinct `usemtl` names with the first line using each.
    usemtl: BTreeMap<String, usize>,
}

/// Face-index bookkeeping of [`scan`].
#[derive(Default)]
struct FaceCheck {
    /// `v`, `vt`, `vn` lines so far.
    counts: [usize; 3],
    /// Largest absolute index per kind, and its line.
    max_abs: [(usize, usize); 3],
    /// First relative index per kind that points before the first element.
    bad_rel: [Option<(usize, isize)>; 3],
    small_faces: usize,
    corners_with_vn: usize,
    corners_without_vn: usize,
}

impl FaceCheck {
    /// Checks one face line's vertices the way tobj resolves them.
    fn face<'a>(
        &mut self,
        lineno: usize,
        tokens: impl Iterator<Item = &'a [u8]>,
    ) -> Result<(), (usize, String)> {
        let mut n = 0usize;
        let mut with_vn = 0usize;
        for token in tokens {
            n += 1;
            let token_str = || String::from_utf8_lossy(token);
            for (k, part) in token.split(|&b| b == b'/').enumerate() {
                if k >= 3 {
                    return Err((
                        lineno,
                        format!("face vertex '{}' has more than 3 indices", token_str()),
                    ));
                }
                if part.is_empty() {
                    if k == 0 {
                        return Err((
                            lineno,
                            format!("face vertex '{}' has no vertex index", token_str()),
                        ));
                    }
                    continue;
                }
                let x = parse_isize(part).ok_or_else(|| {
                    (lineno, format!("cannot read face vertex '{}'", token_str()))
                })?;
                if k == 2 {
                    with_vn += 1;
                }
                if x == 0 {
                    return Err((
                        lineno,
                        format!(
                            "face vertex '{}': index 0 (OBJ indices start at 1)",
                            token_str()
                        ),
                    ));
                } else if x < 0 {
                    if x.unsigned_abs() > self.counts[k] && self.bad_rel[k].is_none() {
                        self.bad_rel[k] = Some((lineno, x));
                    }
                } else if x as usize > self.max_abs[k].0 {
                    self.max_abs[k] = (x as usize, lineno);
                }
            }
        }
        match n {
            0 => return Err((lineno, "face without vertices".to_string())),
            1 | 2 => self.small_faces += 1,
            _ => {
                self.corners_with_vn += with_vn;
                self.corners_without_vn += n - with_vn;
            }
        }
        Ok(())
    }
}

/// One pass over the text: counts, and every face index checked the way tobj
/// resolves it (relative indices against the counts so far, absolute ones
/// against the final counts, which tobj checks only when it exports a model).
fn scan(path: &Path, text: &str) -> Result<Scan, MeshError> {
    let err = |(line, message): (usize, String)| MeshError::Parse {
        path: path.to_path_buf(),
        line: Some(line),
        message,
    };
    const KIND: [&str; 3] = ["vertex", "texture coordinate", "normal"];
    let mut s = Scan::default();
    let mut f = FaceCheck::default();
    for (i, line) in text.lines().enumerate() {
        let lineno = i + 1;
        let bytes = line.as_bytes();
        // Fast paths for the common lines (the same first word as split_whitespace gives).
        if bytes.len() > 2 && is_space(bytes[1]) {
            match bytes[0] {
                b'v' => {
                    f.counts[0] += 1;
                    continue;
                }
                b'f' if line.is_ascii() => {
                    let tokens = bytes[2..].split(|&b| is_space(b)).filter(|t| !t.is_empty());
                    f.face(lineno, tokens).map_err(err)?;
                    continue;
                }
                _ => {}
            }
        }
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => f.counts[0] += 1,
            Some("vt") => f.counts[1] += 1,
            Some("vn") => f.counts[2] += 1,
            Some("f") => f.face(lineno, words.map(str::as_bytes)).map_err(err)?,
            Some("l") => s.polylines += 1,
            Some("usemtl") => {
                let name = line.split_once(' ').unwrap_or_default().1.trim();
                if !name.is_empty() && !s.usemtl.contains_key(name) {
                    s.usemtl.insert(name.to_string(), lineno);
                }
            }
            _ => {}
        }
    }
    // tobj ignores texture/normal indices when the file has no vt/vn at all.
    for (k, kind) in KIND.iter().enumerate() {
        if k > 0 && f.counts[k] == 0 {
            continue;
        }
        if let Some((line, x)) = f.bad_rel[k] {
            return Err(err((
                line,
                format!("relative {kind} index {x} points before the first one"),
            )));
        }
        if f.max_abs[k].0 > f.counts[k] {
            return Err(err((
                f.max_abs[k].1,
                format!(
                    "face refers to {kind} {} but the file has {}",
                    f.max_abs[k].0, f.counts[k]
                ),
            )));
        }
    }
    s.nv = f.counts[0];
    s.nvn = f.counts[2];
    s.small_faces = f.small_faces;
    if s.nvn == 0 {
        s.corners_without_vn = f.corners_with_vn + f.corners_without_vn;
    } else {
        s.corners_with_vn = f.corners_with_vn;
        s.corners_without_vn = f.corners_without_vn;
    }
    Ok(s)
}

/// ASCII whitespace as `char::is_whitespace` (and so tobj's `split_whitespace`) sees it.
#[inline]
fn is_space(b: u8) -> bool {
    matches!(b, b' ' | b'\t'..=b'\r')
}

/// `isize::from_str` (optional sign, decimal digits, no overflow), faster.
#[inline]
fn parse_isize(b: &[u8]) -> Option<isize> {
    let (neg, digits) = match b.first()? {
        b'-' => (true, &b[1..]),
        b'+' => (false, &b[1..]),
        _ => (false, b),
    };
    if digits.is_empty() {
        return None;
    }
    let mut x: isize = 0;
    for &d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        let d = (d - b'0') as isize;
        x = x.checked_mul(10)?;
        x = if neg {
            x.checked_sub(d)?
        } else {
            x.checked_add(d)?
        };
    }
    Some(x)
}

/// The text with every polyline (`l`) line emptied, line numbers unchanged.
fn blank_polylines(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for line in text.split_inclusive('\n') {
        if line.split_whitespace().next() == Some("l") {
            if line.ends_with('\n') {
                out.push('\n');
            }
        } else {
            out.push_str(line);
        }
    }
    out
}

/// Per triangulated face corner, in tobj's order (file order, fans from the
/// first vertex): its global (0-based) position index, and whether it has a
/// normal index.
struct Corners {
    v: Vec<u32>,
    has_vn: Vec<bool>,
}

fn corner_table(text: &str, want_vn: bool) -> Corners {
    let mut c = Corners {
        v: Vec::new(),
        has_vn: Vec::new(),
    };
    let mut nv = 0usize;
    let mut face: Vec<(u32, bool)> = Vec::new();
    for line in text.lines() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => nv += 1,
            Some("f") => {
                face.clear();
                for token in words {
                    let mut parts = token.split('/');
                    let v = parts
                        .next()
                        .and_then(|s| s.parse::<isize>().ok())
                        .unwrap_or(0);
                    let v = if v < 0 { nv as isize + v } else { v - 1 };
                    let has_vn = parts.nth(1).is_some_and(|s| !s.is_empty());
                    face.push((v.max(0) as u32, has_vn));
                }
                for i in 2..face.len().max(2) {
                    for &(v, has_vn) in [face[0], face[i - 1], face[i]].iter() {
                        c.v.push(v);
                        if want_vn {
                            c.has_vn.push(has_vn);
                        }
                    }
                }
            }
            _ => {}
        }
    }
    c
}

/// Finds the line of a tobj error by re-checking each line the way tobj parses it.
fn diagnose(path: &Path, text: &str, e: tobj::LoadError) -> MeshError {
    let floats = |words: &mut std::str::SplitWhitespace, n: usize| {
        (0..n).all(|_| words.next().is_some_and(|w| w.parse::<f32>().is_ok()))
    };
    let mut found = None;
    for (i, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        let problem = match words.next() {
            Some("v") => {
                if !floats(&mut words, 3) {
                    Some("cannot read vertex position (need 3 numbers)")
                } else {
                    let rest: Vec<&str> = words.collect();
                    match rest.len() {
                        0 => None,
                        1 => match rest[0].parse::<f32>() {
                            Ok(0.0) => Some("vertex with w = 0"),
                            Ok(_) => None,
                            Err(_) => Some("cannot read vertex w"),
                        },
                        3 => None,
                        _ => Some("vertex with a wrong number of values (3, 4 or 6)"),
                    }
                }
            }
            Some("vt") => (!floats(&mut words, 2))
                .then_some("cannot read texture coordinate (need 2 numbers)"),
            Some("vn") => {
                (!floats(&mut words, 3)).then_some("cannot read vertex normal (need 3 numbers)")
            }
            Some("usemtl") => line
                .split_once(' ')
                .is_none_or(|(_, n)| n.trim().is_empty())
                .then_some("usemtl without a material name"),
            _ => None,
        };
        if let Some(p) = problem {
            found = Some((i + 1, p));
            break;
        }
    }
    match found {
        Some((line, p)) => MeshError::Parse {
            path: path.to_path_buf(),
            line: Some(line),
            message: p.to_string(),
        },
        None => MeshError::Parse {
            path: path.to_path_buf(),
            line: None,
            message: format!("cannot parse OBJ: {e}"),
        },
    }
}

// ---------------------------------------------------------------------------
// MTL

#[derive(Default)]
struct MtlLog {
    /// Libraries loaded, in tobj's merge order: path and material count.
    libs: Vec<(PathBuf, usize)>,
    missing: Vec<PathBuf>,
    error: Option<MeshError>,
}

impl MtlLog {
    /// The library of each of tobj's merged materials.
    fn lib_paths(&self, n: usize) -> Vec<PathBuf> {
        let mut paths: Vec<PathBuf> = self
            .libs
            .iter()
            .flat_map(|(path, count)| std::iter::repeat_n(path.clone(), *count))
            .collect();
        paths.resize(n, PathBuf::from("mtl"));
        paths
    }
}

fn load_mtl_lib(path: &Path, log: &mut MtlLog) -> tobj::MTLLoadResult {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            log.missing.push(path.to_path_buf());
            return Err(tobj::LoadError::OpenFileFailed);
        }
        Err(source) => {
            log.error.get_or_insert(MeshError::Io {
                path: path.to_path_buf(),
                source,
            });
            return Err(tobj::LoadError::OpenFileFailed);
        }
    };
    let text = String::from_utf8_lossy(&bytes);
    let clean = match sanitize_mtl(&text) {
        Ok(t) => t,
        Err((line, message)) => {
            log.error.get_or_insert(MeshError::Parse {
                path: path.to_path_buf(),
                line: Some(line),
                message,
            });
            return Err(tobj::LoadError::MaterialParseError);
        }
    };
    match tobj::load_mtl_buf(&mut clean.as_bytes()) {
        Ok((mats, map)) => {
            log.libs.push((path.to_path_buf(), mats.len()));
            Ok((mats, map))
        }
        Err(e) => {
            log.error.get_or_insert(MeshError::Parse {
                path: path.to_path_buf(),
                line: None,
                message: format!("cannot parse MTL: {e}"),
            });
            Err(e)
        }
    }
}

/// Checks every MTL line that tobj parses (tobj panics on a colour with fewer
/// than 3 numbers) and expands a one-number colour `Kd r` to `Kd r r r` (the
/// MTL rule: g and b default to r).
fn sanitize_mtl(text: &str) -> Result<Cow<'_, str>, (usize, String)> {
    let mut out: Option<String> = None;
    let mut consumed = 0usize;
    for (i, raw) in text.split_inclusive('\n').enumerate() {
        let mut words = raw.split_whitespace();
        let key = words.next();
        let values: Vec<&str> = words.collect();
        let num = |s: &str| s.parse::<f32>().is_ok();
        let mut replacement = None;
        match key {
            Some(k @ ("Ka" | "Kd" | "Ks" | "Ke")) => {
                if values
                    .first()
                    .is_some_and(|v| *v == "spectral" || *v == "xyz")
                {
                    return Err((
                        i + 1,
                        format!("{k} {}: only RGB colours are supported", values[0]),
                    ));
                }
                match values.len() {
                    1 if num(values[0]) => {
                        replacement = Some(format!("{k} {0} {0} {0}\n", values[0]))
                    }
                    n if n >= 3 && values[..3].iter().all(|v| num(v)) => {}
                    _ => return Err((i + 1, format!("{k} needs 3 numbers"))),
                }
            }
            Some(k @ ("Ns" | "Ni" | "d")) if values.first().is_none_or(|v| !num(v)) => {
                return Err((i + 1, format!("{k} needs a number")));
            }
            Some("illum") if values.first().is_none_or(|v| v.parse::<u8>().is_err()) => {
                return Err((i + 1, "illum needs an integer 0-255".to_string()));
            }
            Some("newmtl") if values.is_empty() => {
                return Err((i + 1, "newmtl without a name".to_string()));
            }
            Some(k) if (k.starts_with("map_") || k == "bump") && values.is_empty() => {
                return Err((i + 1, format!("{k} without a file name")));
            }
            _ => {}
        }
        match replacement {
            Some(r) => out
                .get_or_insert_with(|| text[..consumed].to_string())
                .push_str(&r),
            None => {
                if let Some(o) = out.as_mut() {
                    o.push_str(raw);
                }
            }
        }
        consumed += raw.len();
    }
    Ok(match out {
        Some(o) => Cow::Owned(o),
        None => Cow::Borrowed(text),
    })
}

fn convert_material(m: &tobj::Material, lib: &Path) -> Result<Material, MeshError> {
    let lib_name = lib
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    let rgb = |c: Option<[f32; 3]>, default: Vec3| c.map(Vec3::from_array).unwrap_or(default);
    let kd = rgb(m.diffuse.map(to_f32x3), Vec3::splat(0.5));
    let mat = Material {
        name: format!("{lib_name}:{}", m.name),
        ka: rgb(m.ambient.map(to_f32x3), kd),
        kd,
        ks: rgb(m.specular.map(to_f32x3), Vec3::ZERO),
        shininess: m.shininess.map(to_f32).unwrap_or(1.0),
        emission: rgb(m.emissive.map(to_f32x3), Vec3::ZERO),
    };
    if let Some(key) = mtl_value_out_of_range(&mat) {
        return Err(MeshError::Parse {
            path: lib.to_path_buf(),
            line: None,
            message: format!("material {}: {key} must be finite and ≥ 0", m.name),
        });
    }
    Ok(mat)
}

/// The MTL key (`Ka`, `Kd`, `Ks`, `Ke` or `Ns`) of the first of `m`'s values
/// that breaks the MTL rule, every value finite and ≥ 0; `None` where all
/// keep it. The loader and `illum view`'s edits of MTL materials both ask it.
pub fn mtl_value_out_of_range(m: &Material) -> Option<&'static str> {
    [
        ("Ka", m.ka),
        ("Kd", m.kd),
        ("Ks", m.ks),
        ("Ke", m.emission),
        ("Ns", Vec3::splat(m.shininess)),
    ]
    .into_iter()
    .find(|(_, v)| !v.is_finite() || v.min_element() < 0.0)
    .map(|(key, _)| key)
}

/// tobj's float type (f32, or f64 with its `use_f64` feature) to f32.
fn to_f32(x: impl Into<f64>) -> f32 {
    x.into() as f32
}

fn to_f32x3<T: Into<f64> + Copy>(c: [T; 3]) -> [f32; 3] {
    c.map(to_f32)
}

fn find_or_push(materials: &mut Vec<Material>, m: Material) -> u32 {
    match materials.iter().position(|x| *x == m) {
        Some(i) => i as u32,
        None => {
            materials.push(m);
            materials.len() as u32 - 1
        }
    }
}

fn mesh_name(file: &str, model: &tobj::Model, mats: &[tobj::Material]) -> String {
    let mut name = file.to_string();
    if !model.name.is_empty() && model.name != "unnamed_object" {
        name.push(':');
        name.push_str(&model.name);
    }
    if let Some(m) = model.mesh.material_id.and_then(|m| mats.get(m)) {
        name.push(':');
        name.push_str(&m.name);
    }
    name
}

// ---------------------------------------------------------------------------
// Geometry

#[derive(Default)]
struct Counts {
    repeated: usize,
    non_finite: usize,
    zero_area: usize,
    bad_index: usize,
    bad_normals: usize,
    missing_normals: usize,
    cancelled_normals: usize,
}

impl Counts {
    fn dropped(&self) -> usize {
        self.repeated + self.non_finite + self.zero_area + self.bad_index
    }

    fn describe_drops(&self) -> String {
        let mut parts = Vec::new();
        let mut add = |n: usize, what: &str| {
            if n > 0 {
                parts.push(format!("{n} {what}"));
            }
        };
        add(self.zero_area, "zero-area");
        add(self.repeated, "with a repeated vertex");
        add(
            self.non_finite,
            "with a non-finite vertex (NaN or infinite)",
        );
        add(self.bad_index, "with an invalid index");
        parts.join(", ")
    }

    fn warning(&self, mesh: &str) -> Option<String> {
        let mut parts = Vec::new();
        if self.dropped() > 0 {
            parts.push(format!(
                "dropped {} triangles: {}",
                self.dropped(),
                self.describe_drops()
            ));
        }
        if self.bad_normals > 0 {
            parts.push(format!(
                "replaced {} zero-length or non-finite normals by computed ones",
                self.bad_normals
            ));
        }
        if self.missing_normals > 0 {
            parts.push(format!(
                "computed {} normals missing in the file",
                self.missing_normals
            ));
        }
        if self.cancelled_normals > 0 {
            parts.push(format!(
                "{} vertices whose face normals cancel out use their first face's normal",
                self.cancelled_normals
            ));
        }
        (!parts.is_empty()).then(|| format!("{mesh}: {}", parts.join("; ")))
    }
}

/// A tobj model after the transform and the degenerate-triangle filter.
struct Prepared<'a> {
    /// First corner of this model in the file's corner sequence.
    offset: usize,
    /// World positions of the model's (tobj-local) positions.
    world: Vec<Vec3>,
    /// Model-local position index of each corner (tobj's `indices`).
    pos_of_corner: &'a [u32],
    /// Kept triangles as corner numbers (indices into `pos_of_corner`), re-wound if needed.
    kept: Vec<[u32; 3]>,
    input_triangles: usize,
    material: Option<usize>,
    counts: Counts,
}

impl Prepared<'_> {
    #[inline]
    fn local_pos(&self, corner: u32) -> u32 {
        self.pos_of_corner[corner as usize]
    }
}

fn prepare<'a>(model: &'a tobj::Model, offset: usize, t: &WorldTransform) -> Prepared<'a> {
    let m = &model.mesh;
    let world: Vec<Vec3> = m
        .positions
        .chunks_exact(3)
        .map(|p| {
            t.to_world
                .transform_point3(Vec3::new(to_f32(p[0]), to_f32(p[1]), to_f32(p[2])))
        })
        .collect();
    let finite: Vec<bool> = world.iter().map(|p| p.is_finite()).collect();
    let mut counts = Counts::default();
    let n_tris = m.indices.len() / 3;
    let mut kept = Vec::with_capacity(n_tris);
    for tri in 0..n_tris {
        let k = 3 * tri as u32;
        let mut c = [k, k + 1, k + 2];
        if t.flip {
            c.swap(1, 2);
        }
        let [a, b, cc] = c.map(|k| m.indices[k as usize] as usize);
        if a >= world.len() || b >= world.len() || cc >= world.len() {
            counts.bad_index += 1;
        } else if a == b || b == cc || a == cc {
            counts.repeated += 1;
        } else if !(finite[a] && finite[b] && finite[cc]) {
            counts.non_finite += 1;
        } else {
            let n2 = (world[b] - world[a])
                .cross(world[cc] - world[a])
                .length_squared();
            if n2 > 0.0 && n2.is_finite() {
                kept.push(c);
            } else if n2 == 0.0 {
                counts.zero_area += 1;
            } else {
                counts.non_finite += 1;
            }
        }
    }
    Prepared {
        offset,
        world,
        pos_of_corner: &m.indices,
        kept,
        input_triangles: n_tris,
        material: m.material_id,
        counts,
    }
}

/// Accumulates angle-weighted face normals per shared vertex (Mitsuba's
/// `recompute_vertex_normals`).
struct NormalAcc {
    sum: Vec<Vec3>,
}

/// Triangle count from which [`NormalAcc::add_triangles`] uses a second thread.
/// The split (two fixed halves, summed in a fixed order) does not depend on
/// the machine, so the normals are the same everywhere.
const PARALLEL_TRIANGLES: usize = 1 << 17;

impl NormalAcc {
    fn new(n: usize) -> NormalAcc {
        NormalAcc {
            sum: vec![Vec3::ZERO; n],
        }
    }

    /// `key(c)` maps a triangle entry to (index into `positions`, shared
    /// vertex id). Out-of-range entries are skipped.
    fn add_triangles<K>(&mut self, positions: &[Vec3], tris: &[[u32; 3]], key: K)
    where
        K: Fn(u32) -> (u32, usize) + Sync,
    {
        if tris.len() < PARALLEL_TRIANGLES {
            accumulate(&mut self.sum, positions, tris, &key);
            return;
        }
        let (first, second) = tris.split_at(tris.len() / 2);
        let mut other = vec![Vec3::ZERO; self.sum.len()];
        let sum = &mut self.sum;
        let parallel = std::thread::scope(|s| {
            let spawned = std::thread::Builder::new()
                .spawn_scoped(s, || accumulate(&mut other, positions, second, &key));
            accumulate(sum, positions, first, &key);
            spawned.is_ok_and(|h| h.join().is_ok())
        });
        if !parallel {
            other.fill(Vec3::ZERO);
            accumulate(&mut other, positions, second, &key);
        }
        for (s, o) in self.sum.iter_mut().zip(&other) {
            *s += *o;
        }
    }

    /// Normalises the sums in place (zero where they cancel).
    fn finish(&mut self) {
        for s in &mut self.sum {
            let len = s.length();
            *s = if len != 0.0 && len.is_finite() {
                *s / len
            } else {
                Vec3::ZERO
            };
        }
    }

    /// The finished normal of `s`, `None` where the face normals cancel out
    /// (or `s` has no face).
    fn normal(&self, s: usize) -> Option<Vec3> {
        self.sum.get(s).copied().filter(|n| *n != Vec3::ZERO)
    }
}

fn accumulate<K>(sum: &mut [Vec3], positions: &[Vec3], tris: &[[u32; 3]], key: &K)
where
    K: Fn(u32) -> (u32, usize),
{
    for tri in tris {
        let ids = tri.map(key);
        let (Some(&v0), Some(&v1), Some(&v2)) = (
            positions.get(ids[0].0 as usize),
            positions.get(ids[1].0 as usize),
            positions.get(ids[2].0 as usize),
        ) else {
            continue;
        };
        // Mitsuba: n = normalize((v1 − v0) × (v2 − v0)), corner angles between
        // the normalised edges leaving each corner.
        let (e01, e12, e20) = (v1 - v0, v2 - v1, v0 - v2);
        let n = e01.cross(v2 - v0);
        let len2 = n.length_squared();
        if !(len2 > 0.0 && len2.is_finite()) {
            continue;
        }
        let n = n * len2.sqrt().recip();
        let (u01, u12, u20) = (
            e01.normalize_or_zero(),
            e12.normalize_or_zero(),
            e20.normalize_or_zero(),
        );
        let angles = [
            unit_angle(u01, -u20),
            unit_angle(u12, -u01),
            unit_angle(u20, -u12),
        ];
        for j in 0..3 {
            if let Some(s) = sum.get_mut(ids[j].1)
                && angles[j].is_finite()
            {
                *s += n * angles[j];
            }
        }
    }
}

/// The angle between two unit vectors, computed as Dr.Jit's `unit_angle`
/// (accurate also for nearly parallel vectors).
#[inline]
fn unit_angle(a: Vec3, b: Vec3) -> f32 {
    if a.dot(b) >= 0.0 {
        2.0 * (0.5 * (b - a).length()).asin()
    } else {
        std::f32::consts::PI - 2.0 * (0.5 * (b + a).length()).asin()
    }
}

/// Sentinel normal index: the corner has no (usable) file normal.
const NO_NORMAL: u32 = u32::MAX;

#[allow(clippy::too_many_arguments)]
fn build_mesh(
    model: &tobj::Model,
    p: &Prepared<'_>,
    t: &WorldTransform,
    face_normals: bool,
    use_file_normals: bool,
    corners: Option<&Corners>,
    global: Option<&NormalAcc>,
    name: String,
    material: u32,
) -> (TriangleMesh, Counts) {
    let m = &model.mesh;
    let mut counts = Counts {
        repeated: p.counts.repeated,
        non_finite: p.counts.non_finite,
        zero_area: p.counts.zero_area,
        bad_index: p.counts.bad_index,
        ..Default::default()
    };
    let file_normals =
        use_file_normals && m.normal_indices.len() == m.indices.len() && !m.normals.is_empty();

    // Output vertex per distinct key: position index, or (position, normal) pair.
    let mut positions = Vec::new();
    let mut vertex_normal_src: Vec<u32> = Vec::new(); // tobj normal index or NO_NORMAL
    let mut vertex_pos: Vec<u32> = Vec::new(); // model-local position index
    let mut vertex_corner: Vec<u32> = Vec::new(); // one corner using it (for the shared id)
    let mut indices = Vec::with_capacity(p.kept.len());
    if file_normals {
        let n_normals = m.normals.len() / 3;
        // Most positions have one normal: a table per position, a map for the rest.
        let mut first: Vec<Option<(u32, u32)>> = vec![None; p.world.len()];
        let mut more: HashMap<(u32, u32), u32> = HashMap::new();
        for tri in &p.kept {
            let out = tri.map(|k| {
                let pos = p.local_pos(k);
                let mut nrm = m.normal_indices[k as usize];
                let missing = corners
                    .is_some_and(|c| !c.has_vn.get(p.offset + k as usize).copied().unwrap_or(true));
                if missing || nrm as usize >= n_normals {
                    nrm = NO_NORMAL;
                }
                let mut new_vertex = || {
                    positions.push(p.world[pos as usize]);
                    vertex_pos.push(pos);
                    vertex_normal_src.push(nrm);
                    vertex_corner.push(k);
                    positions.len() as u32 - 1
                };
                match first[pos as usize] {
                    Some((n, out)) if n == nrm => out,
                    Some(_) => *more.entry((pos, nrm)).or_insert_with(new_vertex),
                    None => {
                        let out = new_vertex();
                        first[pos as usize] = Some((nrm, out));
                        out
                    }
                }
            });
            indices.push(out);
        }
    } else {
        let mut remap = vec![u32::MAX; p.world.len()];
        for tri in &p.kept {
            let out = tri.map(|k| {
                let pos = p.local_pos(k);
                let r = &mut remap[pos as usize];
                if *r == u32::MAX {
                    *r = positions.len() as u32;
                    positions.push(p.world[pos as usize]);
                    vertex_pos.push(pos);
                    vertex_corner.push(k);
                }
                *r
            });
            indices.push(out);
        }
    }

    let normals = if face_normals {
        None
    } else {
        let mut normals = vec![Vec3::ZERO; positions.len()];
        let mut needs_computed = Vec::new();
        if file_normals {
            for (i, &src) in vertex_normal_src.iter().enumerate() {
                if src == NO_NORMAL {
                    counts.missing_normals += 1;
                    needs_computed.push(i);
                    continue;
                }
                let s = src as usize * 3;
                let n = Vec3::new(
                    to_f32(m.normals[s]),
                    to_f32(m.normals[s + 1]),
                    to_f32(m.normals[s + 2]),
                );
                let w = (t.normal_matrix * n).normalize_or_zero();
                if w == Vec3::ZERO {
                    counts.bad_normals += 1;
                    needs_computed.push(i);
                } else {
                    normals[i] = w;
                }
            }
        } else {
            needs_computed.extend(0..positions.len());
        }
        if !needs_computed.is_empty() {
            // Shared ids: global OBJ position indices when known, else model-local ones.
            let local;
            let (acc, share): (&NormalAcc, Box<dyn Fn(usize) -> usize>) = match (global, corners) {
                (Some(g), Some(c)) => {
                    let vc = &vertex_corner;
                    (
                        g,
                        Box::new(move |i: usize| c.v[p.offset + vc[i] as usize] as usize),
                    )
                }
                _ => {
                    let mut a = NormalAcc::new(p.world.len());
                    a.add_triangles(&p.world, &p.kept, |k| {
                        let pos = p.local_pos(k);
                        (pos, pos as usize)
                    });
                    a.finish();
                    local = a;
                    (&local, Box::new(|i: usize| vertex_pos[i] as usize))
                }
            };
            let mut cancelled = Vec::new();
            for &i in &needs_computed {
                match acc.normal(share(i)) {
                    Some(n) => normals[i] = n,
                    None => cancelled.push(i),
                }
            }
            if !cancelled.is_empty() {
                counts.cancelled_normals += cancelled.len();
                let mut fallback: Vec<Option<Vec3>> = normals.iter().map(|&n| Some(n)).collect();
                for &i in &cancelled {
                    fallback[i] = None;
                }
                first_face_fallback(&positions, &indices, &mut fallback);
                for &i in &cancelled {
                    normals[i] = fallback[i].unwrap_or(Vec3::Z);
                }
            }
        }
        Some(normals)
    };

    (
        TriangleMesh {
            name,
            positions,
            normals,
            indices,
            material,
        },
        counts,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn assets() -> PathBuf {
        let here = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/assets"));
        if here.join("bunny.obj").exists() {
            here
        } else {
            PathBuf::from("/work/shared/assets")
        }
    }

    /// A fresh temporary directory for one test, removed when dropped.
    struct TempDir(PathBuf);

    impl std::ops::Deref for TempDir {
        type Target = Path;
        fn deref(&self) -> &Path {
            &self.0
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn temp_dir(name: &str) -> TempDir {
        static N: AtomicUsize = AtomicUsize::new(0);
        let d = std::env::temp_dir().join(format!(
            "illum-mesh-{}-{}-{name}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }

    fn write(dir: &Path, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, contents).unwrap();
        p
    }

    fn load(path: &Path) -> Result<LoadedObj, MeshError> {
        load_obj(path, Mat4::IDENTITY, false, None, &mut Vec::new())
    }

    fn tri_count(o: &LoadedObj) -> usize {
        o.meshes.iter().map(|m| m.indices.len()).sum()
    }

    fn geometric_normal(m: &TriangleMesh, t: usize) -> Vec3 {
        let [a, b, c] = m.corners(t);
        (b - a).cross(c - a).normalize()
    }

    #[test]
    fn kitchen_materials_triangles_normals() {
        let path = assets().join("kitchen.obj");
        let mut materials = vec![Material::default_grey()];
        let o = load_obj(&path, Mat4::IDENTITY, false, None, &mut materials).unwrap();
        // The file has 56,939 faces (all triangles); 25 of them have exactly zero
        // area in f32 (checked independently) and are dropped, with warnings.
        assert_eq!(tri_count(&o), 56_939 - 25, "{:?}", o.warnings);
        let dropped: usize = o
            .warnings
            .iter()
            .map(|w| {
                let n = w
                    .split("dropped ")
                    .nth(1)
                    .unwrap()
                    .split(' ')
                    .next()
                    .unwrap();
                assert!(w.ends_with(&format!("{n} zero-area")), "{w}");
                n.parse::<usize>().unwrap()
            })
            .sum();
        assert_eq!(dropped, 25);
        // 33 MTL materials after the grey one already there; none is grey.
        assert_eq!(materials.len(), 1 + 33);
        let mut names: Vec<&str> = materials[1..].iter().map(|m| m.name.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 33);
        assert!(names.iter().all(|n| n.starts_with("kitchen.mtl:")));
        // Black_Metal in kitchen.mtl: Ns 657.527649, Ka 0.222798, Kd 0.007193, Ks 0.5, Ke 0.
        let bm = materials
            .iter()
            .find(|m| m.name == "kitchen.mtl:Black_Metal")
            .unwrap();
        let f = |s: &str| s.parse::<f32>().unwrap();
        assert_eq!(bm.shininess, f("657.527649"));
        assert_eq!(bm.ka, Vec3::splat(f("0.222798")));
        assert_eq!(bm.kd, Vec3::splat(f("0.007193")));
        assert_eq!(bm.ks, Vec3::splat(0.5));
        assert_eq!(bm.emission, Vec3::ZERO);
        let glass = materials
            .iter()
            .find(|m| m.name == "kitchen.mtl:Blue_Glass")
            .unwrap();
        assert_eq!(glass.kd, Vec3::new(0.103765, 0.342384, 0.342384));
        // Every mesh refers to one of them and has unit normals.
        for m in &o.meshes {
            assert!((1..=33).contains(&m.material), "{}", m.name);
            let n = m.normals.as_ref().unwrap();
            assert_eq!(n.len(), m.positions.len());
            assert!(n.iter().all(|n| (n.length() - 1.0).abs() < 1e-5));
        }
        // The file's normals come through: the first face is `f 90/1/1 99/2/1 3/3/1`
        // (object Bay_Window), all three corners with vn 1.
        let text = std::fs::read_to_string(&path).unwrap();
        let v: Vec<Vec3> = text
            .lines()
            .filter_map(|l| l.strip_prefix("v "))
            .map(|l| {
                let x: Vec<f32> = l.split_whitespace().map(|w| w.parse().unwrap()).collect();
                Vec3::new(x[0], x[1], x[2])
            })
            .collect();
        let vn1: Vec<f32> = text
            .lines()
            .find_map(|l| l.strip_prefix("vn "))
            .unwrap()
            .split_whitespace()
            .map(|w| w.parse().unwrap())
            .collect();
        let vn1 = Vec3::new(vn1[0], vn1[1], vn1[2]).normalize();
        let first = &o.meshes[0];
        assert!(
            first.name.starts_with("kitchen.obj:Bay_Window"),
            "{}",
            first.name
        );
        let [a, b, c] = first.indices[0];
        let n = first.normals.as_ref().unwrap();
        for (i, obj_index) in [(a, 90), (b, 99), (c, 3)] {
            assert_eq!(first.positions[i as usize], v[obj_index - 1]);
            assert!((n[i as usize] - vn1).length() < 1e-6);
        }
        // Flat-shaded faces (`s 0`): the normal agrees with the counter-clockwise winding.
        assert!(geometric_normal(first, 0).dot(vn1) > 0.99);
        // Overall, geometric and shading normals agree for almost all triangles.
        let (mut agree, mut total) = (0, 0);
        for m in &o.meshes {
            let n = m.normals.as_ref().unwrap();
            for t in 0..m.indices.len() {
                let avg: Vec3 = m.indices[t].iter().map(|&i| n[i as usize]).sum();
                total += 1;
                agree += usize::from(geometric_normal(m, t).dot(avg) > 0.0);
            }
        }
        assert!(agree as f64 > 0.99 * total as f64, "{agree}/{total}");
        // Loading again reuses the same 33 entries.
        let o2 = load_obj(&path, Mat4::IDENTITY, false, None, &mut materials).unwrap();
        assert_eq!(materials.len(), 34);
        assert_eq!(o2.meshes[0].material, o.meshes[0].material);
    }

    #[test]
    fn kitchen_without_vn_gets_computed_normals_across_groups() {
        // Strip the normal indices: 323 models, normals computed by shared position index.
        let text = std::fs::read_to_string(assets().join("kitchen.obj")).unwrap();
        let stripped: String = text
            .lines()
            .map(|l| {
                if let Some(rest) = l.strip_prefix("f ") {
                    let corners: Vec<&str> = rest
                        .split_whitespace()
                        .map(|c| c.rsplit_once('/').map_or(c, |(a, _)| a))
                        .collect();
                    format!("f {}\n", corners.join(" "))
                } else if l.starts_with("vn ") || l.starts_with("mtllib") {
                    "\n".to_string()
                } else {
                    format!("{l}\n")
                }
            })
            .collect();
        let dir = temp_dir("kitchen_novn");
        let path = write(&dir, "k.obj", stripped);
        let o = load(&path).unwrap();
        assert_eq!(tri_count(&o), 56_939 - 25);
        // Same OBJ position in different meshes ⇒ same normal.
        let mut by_position: HashMap<[u32; 3], Vec3> = HashMap::new();
        let mut shared = 0;
        for m in &o.meshes {
            for (p, n) in m.positions.iter().zip(m.normals.as_ref().unwrap()) {
                assert!((n.length() - 1.0).abs() < 1e-5);
                let key = p.to_array().map(f32::to_bits);
                if let Some(prev) = by_position.insert(key, *n) {
                    // Coincident but distinct `v` lines may differ; identical ones must not.
                    shared += usize::from(prev == *n);
                }
            }
        }
        assert!(shared > 0);
    }

    #[test]
    fn kitchen_face_normals_and_override() {
        let path = assets().join("kitchen.obj");
        let mut materials = Vec::new();
        let o = load_obj(&path, Mat4::IDENTITY, true, Some(5), &mut materials).unwrap();
        assert!(materials.is_empty());
        assert_eq!(tri_count(&o), 56_939 - 25);
        assert!(
            o.meshes
                .iter()
                .all(|m| m.material == 5 && m.normals.is_none())
        );
    }

    #[test]
    fn bunny_counts_and_normals() {
        let mut materials = Vec::new();
        let o = load_obj(
            &assets().join("bunny.obj"),
            Mat4::IDENTITY,
            false,
            None,
            &mut materials,
        )
        .unwrap();
        assert_eq!(o.meshes.len(), 1);
        let m = &o.meshes[0];
        assert_eq!(m.name, "bunny.obj");
        assert_eq!(m.indices.len(), 3_674, "{:?}", o.warnings);
        assert_eq!(m.positions.len(), 1_839);
        assert_eq!(materials, vec![Material::default_grey()]);
        assert_eq!(m.material, 0);
        let n = m.normals.as_ref().unwrap();
        assert_eq!(n.len(), m.positions.len());
        assert!(n.iter().all(|n| (n.length() - 1.0).abs() < 1e-5));
        // Same as the public helper on the same data.
        assert_eq!(n, &compute_vertex_normals(&m.positions, &m.indices));
        // Shading normals agree with the outward (counter-clockwise) winding.
        let agree = (0..m.indices.len())
            .filter(|&t| {
                let avg: Vec3 = m.indices[t].iter().map(|&i| n[i as usize]).sum();
                geometric_normal(m, t).dot(avg) > 0.0
            })
            .count();
        assert!(agree as f64 > 0.99 * m.indices.len() as f64);
        // With face normals: none.
        let f = load_obj(
            &assets().join("bunny.obj"),
            Mat4::IDENTITY,
            true,
            Some(0),
            &mut Vec::new(),
        )
        .unwrap();
        assert!(f.meshes[0].normals.is_none());
    }

    /// The angle-weighted normal of a fan vertex, against a hand computation.
    #[test]
    fn angle_weighted_normal_by_hand() {
        // Apex O at the origin with three faces around it:
        //   F1 = (O, A, B), A = (1,0,0), B = (0,1,0): normal +z, angle at O = 90°.
        //   F2 = (O, B, C), C = (-1,1,1): normal B×C = (1,0,1)/√2, angle at O = 45°
        //        (cos = B·C/|C| = 1/√3 → 54.7356°; see below, computed exactly).
        //   F3 = (O, C, A): normal C×A = (0,1,1)/√2... (computed below).
        let dir = temp_dir("fan");
        let path = write(
            &dir,
            "fan.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv -1 1 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\n",
        );
        let o = load(&path).unwrap();
        let m = &o.meshes[0];
        let apex = m.positions.iter().position(|p| *p == Vec3::ZERO).unwrap();
        let got = m.normals.as_ref().unwrap()[apex];

        // By hand, in f64: unit face normals and apex angles.
        let (a, b, c) = ([1.0f64, 0.0, 0.0], [0.0f64, 1.0, 0.0], [-1.0f64, 1.0, 1.0]);
        let cross = |u: [f64; 3], v: [f64; 3]| {
            [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ]
        };
        let dot = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
        let norm = |u: [f64; 3]| dot(u, u).sqrt();
        let unit = |u: [f64; 3]| u.map(|x| x / norm(u));
        // F1: n = +z, θ = 90°.
        let n1 = [0.0, 0.0, 1.0];
        let t1 = std::f64::consts::FRAC_PI_2;
        // F2: n = B×C = (1·1 − 0·1, 0·(−1) − 0·1, 0·1 − 1·(−1)) = (1, 0, 1)/√2, cos θ = 1/√3.
        let n2 = [1.0 / 2f64.sqrt(), 0.0, 1.0 / 2f64.sqrt()];
        let t2 = (1.0 / 3f64.sqrt()).acos();
        // F3: n = C×A = (1·0 − 1·0, 1·1 − (−1)·0, (−1)·0 − 1·1) = (0, 1, −1)/√2, cos θ = −1/√3.
        let n3 = [0.0, 1.0 / 2f64.sqrt(), -1.0 / 2f64.sqrt()];
        let t3 = (-1.0 / 3f64.sqrt()).acos();
        assert_eq!(unit(cross(b, c)), n2);
        assert!((0..3).all(|i| (unit(cross(c, a))[i] - n3[i]).abs() < 1e-15));
        let sum = [0, 1, 2].map(|i| n1[i] * t1 + n2[i] * t2 + n3[i] * t3);
        let expected = unit(sum);
        for i in 0..3 {
            assert!(
                (f64::from(got[i]) - expected[i]).abs() < 1e-6,
                "{got} vs {expected:?}"
            );
        }
        // Area weighting would give a different answer (|F1| = 1/2, |F2| = |F3| = √2/2).
        let area_w = unit([0, 1, 2].map(|i| n1[i] * 0.5 + (n2[i] + n3[i]) * 2f64.sqrt() / 2.0));
        assert!((0..3).any(|i| (area_w[i] - expected[i]).abs() > 1e-2));
        // The other corners of this open fan: each is in two faces, e.g. A in F1 and F3.
        let a_idx = m.positions.iter().position(|p| *p == Vec3::X).unwrap();
        let ta1 = std::f64::consts::FRAC_PI_4; // angle at A in (O, A, B)
        let (ao, ac) = ([-1.0, 0.0, 0.0], [-2.0, 1.0, 1.0]);
        let ta3 = (dot(ao, ac) / (norm(ao) * norm(ac))).acos();
        let ea = unit([0, 1, 2].map(|i| n1[i] * ta1 + n3[i] * ta3));
        let ga = m.normals.as_ref().unwrap()[a_idx];
        assert!(
            (0..3).all(|i| (f64::from(ga[i]) - ea[i]).abs() < 1e-6),
            "{ga} vs {ea:?}"
        );
    }

    #[test]
    fn tetrahedron_corner_normals_point_outward() {
        // A regular-ish tetrahedron with outward counter-clockwise faces: each vertex
        // normal is the direction from the centroid for the regular one.
        let dir = temp_dir("tet");
        let path = write(
            &dir,
            "tet.obj",
            "v 1 1 1\nv 1 -1 -1\nv -1 1 -1\nv -1 -1 1\nf 1 2 3\nf 1 4 2\nf 1 3 4\nf 2 4 3\n",
        );
        let o = load(&path).unwrap();
        let m = &o.meshes[0];
        for (p, n) in m.positions.iter().zip(m.normals.as_ref().unwrap()) {
            assert!((*n - p.normalize()).length() < 1e-6, "{p}: {n}");
        }
        for t in 0..4 {
            let [a, b, c] = m.corners(t);
            assert!(geometric_normal(m, t).dot((a + b + c) / 3.0) > 0.0);
        }
    }

    #[test]
    fn transforms_positions_and_normals() {
        let scale = Vec3::new(2.0, 0.5, 3.0);
        let to_world = Mat4::from_translation(Vec3::new(1.0, -2.0, 0.5)) * Mat4::from_scale(scale);
        // A triangle in the plane x + y + z = 1 with a given (unnormalised) vn.
        let dir = temp_dir("xf");
        let path = write(
            &dir,
            "plane.obj",
            "v 1 0 0\nv 0 1 0\nv 0 0 1\nvn 1 1 1\nf 1//1 2//1 3//1\n",
        );
        let o = load_obj(&path, to_world, false, None, &mut Vec::new()).unwrap();
        let m = &o.meshes[0];
        assert_eq!(m.positions[0], Vec3::new(3.0, -2.0, 0.5));
        assert_eq!(m.positions[1], Vec3::new(1.0, -1.5, 0.5));
        assert_eq!(m.positions[2], Vec3::new(1.0, -2.0, 3.5));
        // Normal via the inverse transpose: (1/2, 2, 1/3), normalised; it is
        // perpendicular to the transformed plane, the scaled normal is not.
        let expected = Vec3::new(0.5, 2.0, 1.0 / 3.0).normalize();
        let n = m.normals.as_ref().unwrap();
        for ni in n {
            assert!((*ni - expected).length() < 1e-6, "{ni}");
        }
        assert!(n[0].dot(m.positions[1] - m.positions[0]).abs() < 1e-6);
        assert!((geometric_normal(m, 0) - expected).length() < 1e-6);
        // Computed normals come out the same (world space, after the transform).
        let path2 = write(&dir, "plane2.obj", "v 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n");
        let o2 = load_obj(&path2, to_world, false, None, &mut Vec::new()).unwrap();
        for n in o2.meshes[0].normals.as_ref().unwrap() {
            assert!((*n - expected).length() < 1e-6);
        }
    }

    #[test]
    fn mirror_transform_keeps_front() {
        let dir = temp_dir("mirror");
        let path = write(
            &dir,
            "t.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n",
        );
        let mirror = Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0));
        let o = load_obj(&path, mirror, false, None, &mut Vec::new()).unwrap();
        let m = &o.meshes[0];
        // The file's front is +z; the inverse transpose of +z under x ↦ −x is +z.
        assert!((geometric_normal(m, 0) - Vec3::Z).length() < 1e-6);
        assert!((m.normals.as_ref().unwrap()[0] - Vec3::Z).length() < 1e-6);
        let path2 = write(&dir, "u.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
        let o = load_obj(&path2, mirror, false, None, &mut Vec::new()).unwrap();
        assert!((o.meshes[0].normals.as_ref().unwrap()[0] - Vec3::Z).length() < 1e-6);
        assert!((geometric_normal(&o.meshes[0], 0) - Vec3::Z).length() < 1e-6);
    }

    #[test]
    fn quads_and_polygons_are_triangulated() {
        let dir = temp_dir("quad");
        let path = write(
            &dir,
            "q.obj",
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 1.5 0\nf 1 2 3 4\nf 4 3 5\nf -5 -4 -3 -1 -2\n",
        );
        let o = load(&path).unwrap();
        assert_eq!(tri_count(&o), 2 + 1 + 3);
        let m = &o.meshes[0];
        for t in 0..m.indices.len() {
            assert!((geometric_normal(m, t) - Vec3::Z).length() < 1e-6);
        }
    }

    #[test]
    fn groups_share_vertices_for_computed_normals() {
        // Two groups meeting at an edge at 90°: the shared vertices get the
        // average of both faces' normals, as in one mesh (Mitsuba).
        let dir = temp_dir("groups");
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\ng a\nf 1 2 3\ng b\nf 1 4 2\n";
        let path = write(&dir, "g.obj", text);
        let o = load(&path).unwrap();
        assert_eq!(o.meshes.len(), 2);
        assert_eq!(o.meshes[0].name, "g.obj:a");
        let m = &o.meshes[0];
        let i = m.positions.iter().position(|p| *p == Vec3::ZERO).unwrap();
        let n = m.normals.as_ref().unwrap()[i];
        // Face a = (O, x̂, ŷ): normal +z; face b = (O, ẑ, x̂): normal ẑ × x̂ = +y; both 90° at O.
        let expected = (Vec3::Z + Vec3::Y).normalize();
        assert!((n - expected).length() < 1e-6, "{n}");
        let m2 = &o.meshes[1];
        let i2 = m2.positions.iter().position(|p| *p == Vec3::ZERO).unwrap();
        assert_eq!(m2.normals.as_ref().unwrap()[i2], n);
        // Vertex 3 is only in group a: its own face normal.
        let i3 = m.positions.iter().position(|p| *p == Vec3::Y).unwrap();
        assert!((m.normals.as_ref().unwrap()[i3] - Vec3::Z).length() < 1e-6);
    }

    #[test]
    fn mtl_defaults_missing_and_override() {
        let dir = temp_dir("mtl");
        write(
            &dir,
            "m.mtl",
            "newmtl lamp\nKd 0 0 0\nKe 10 9 8\nnewmtl red\nKd 0.8 0.1 0.1\nKs 0.2\nNs 20\nnewmtl unused\nKd 1 1 1\n",
        );
        let obj = "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl red\nf 1 2 3\nusemtl lamp\nf 1 3 2\nusemtl nosuch\nf 2 3 1\n";
        let path = write(&dir, "m.obj", obj);
        let mut materials = Vec::new();
        let o = load_obj(&path, Mat4::IDENTITY, false, None, &mut materials).unwrap();
        let names: Vec<&str> = materials.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["m.mtl:lamp", "m.mtl:red", "default"]);
        let lamp = &materials[0];
        assert_eq!(lamp.emission, Vec3::new(10.0, 9.0, 8.0));
        assert_eq!(lamp.ka, Vec3::ZERO); // ka = kd when Ka is missing
        let red = &materials[1];
        assert_eq!(red.kd, Vec3::new(0.8, 0.1, 0.1));
        assert_eq!(red.ka, red.kd);
        assert_eq!(red.ks, Vec3::splat(0.2)); // one number = grey
        assert_eq!(red.shininess, 20.0);
        let mats: Vec<u32> = o.meshes.iter().map(|m| m.material).collect();
        assert_eq!(mats, [1, 0, 2]);
        assert!(
            o.warnings.iter().any(|w| w.contains("usemtl nosuch")),
            "{:?}",
            o.warnings
        );

        // Missing MTL: grey with a warning; with an override, no warning.
        let path = write(&dir, "n.obj", obj.replace("m.mtl", "gone.mtl"));
        let mut materials = Vec::new();
        let o = load_obj(&path, Mat4::IDENTITY, false, None, &mut materials).unwrap();
        assert_eq!(materials, vec![Material::default_grey()]);
        assert!(o.meshes.iter().all(|m| m.material == 0));
        assert!(
            o.warnings
                .iter()
                .any(|w| w.contains("gone.mtl") && w.contains("not found")),
            "{:?}",
            o.warnings
        );
        let o = load_obj(&path, Mat4::IDENTITY, false, Some(3), &mut materials).unwrap();
        assert!(o.warnings.is_empty(), "{:?}", o.warnings);
        assert!(o.meshes.iter().all(|m| m.material == 3));
        assert_eq!(materials.len(), 1);
    }

    #[test]
    fn broken_mtl_is_an_error_with_line() {
        let dir = temp_dir("badmtl");
        // tobj 4.0.5 would panic on "Kd 0.5 0.5" (fewer than 3 numbers).
        write(&dir, "b.mtl", "newmtl x\nKd 0.5 0.5\n");
        let path = write(
            &dir,
            "b.obj",
            "mtllib b.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl x\nf 1 2 3\n",
        );
        let e = load(&path).unwrap_err().to_string();
        assert!(e.contains("b.mtl:2") && e.contains("Kd"), "{e}");
        write(&dir, "c.mtl", "newmtl x\nKd 0.5 -0.5 0.5\n");
        let path = write(
            &dir,
            "c.obj",
            "mtllib c.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl x\nf 1 2 3\n",
        );
        let e = load(&path).unwrap_err().to_string();
        assert!(e.contains("c.mtl") && e.contains("≥ 0"), "{e}");
        write(&dir, "d.mtl", "newmtl x\nKd\nNs\n");
        let path = write(
            &dir,
            "d.obj",
            "mtllib d.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl x\nf 1 2 3\n",
        );
        assert!(load(&path).is_err());
    }

    /// Runs the loader on text, returning the error or the result; must never panic.
    fn try_text(name: &str, contents: &[u8]) -> Result<LoadedObj, MeshError> {
        let dir = temp_dir(name);
        let path = write(&dir, &format!("{name}.obj"), contents);
        let r = load(&path);
        let r2 = load_obj(&path, Mat4::IDENTITY, true, Some(0), &mut Vec::new());
        assert_eq!(r.is_ok(), r2.is_ok(), "{name}");
        r
    }

    #[test]
    fn degenerate_nan_vertex() {
        let o = try_text(
            "nan",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 0\nv 1e39 0 0\nf 1 2 3\nf 1 2 4\nf 1 5 3\n",
        )
        .unwrap();
        assert_eq!(tri_count(&o), 1);
        assert!(o.meshes[0].positions.iter().all(|p| p.is_finite()));
        assert_eq!(o.warnings.len(), 1, "{:?}", o.warnings);
        assert!(
            o.warnings[0].contains("dropped 2 triangles") && o.warnings[0].contains("non-finite")
        );
    }

    #[test]
    fn degenerate_index_out_of_range() {
        for (name, text, line) in [
            ("oob", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", 4),
            ("zero", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", 4),
            ("rel", "v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 0 1 0\n", 3),
            (
                "huge",
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n",
                4,
            ),
            (
                "hugevn",
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//4611686018427387904\n",
                5,
            ),
            (
                "relvn",
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//-9223372036854775808\n",
                5,
            ),
            (
                "relvt",
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/-3 2/1 3/1\n",
                5,
            ),
            ("novertex", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf /1 2 3\n", 4),
            ("badtoken", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", 4),
            ("toomany", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1/1/1 2 3\n", 4),
            ("emptyface", "v 0 0 0\nf\n", 2),
        ] {
            match try_text(name, text.as_bytes()) {
                Err(MeshError::Parse { line: Some(l), .. }) => assert_eq!(l, line, "{name}"),
                other => panic!("{name}: {other:?}"),
            }
        }
        // Texture indices are ignored when the file has no vt at all (as tobj does).
        assert!(try_text("novt", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/7 2/7 3/7\n").is_ok());
    }

    #[test]
    fn degenerate_zero_area_and_repeated() {
        let o = try_text(
            "zeroarea",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nv 0 0 0\nf 1 2 3\nf 1 2 4\nf 1 1 2\nf 1 5 2\n",
        )
        .unwrap();
        assert_eq!(tri_count(&o), 1);
        assert_eq!(o.meshes[0].positions.len(), 3); // unused vertices dropped
        assert_eq!(o.warnings.len(), 1, "{:?}", o.warnings);
        let w = &o.warnings[0];
        assert!(w.starts_with("zeroarea.obj: dropped 3 triangles"), "{w}");
        assert!(
            w.contains("2 zero-area") && w.contains("1 with a repeated vertex"),
            "{w}"
        );
    }

    #[test]
    fn degenerate_zero_length_normal() {
        let o = try_text(
            "zerovn",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 0 0\nf 1//1 2//2 3//1\n",
        )
        .unwrap();
        let m = &o.meshes[0];
        assert!(
            m.normals
                .as_ref()
                .unwrap()
                .iter()
                .all(|n| (*n - Vec3::Z).length() < 1e-6)
        );
        assert_eq!(o.warnings.len(), 1);
        assert!(
            o.warnings[0].contains("replaced 1 zero-length"),
            "{:?}",
            o.warnings
        );
        // A corner without vn in a file with normals gets a computed one.
        let o = try_text(
            "mixedvn",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2 3//1\n",
        )
        .unwrap();
        assert!(
            o.meshes[0]
                .normals
                .as_ref()
                .unwrap()
                .iter()
                .all(|n| (*n - Vec3::Z).length() < 1e-6)
        );
        assert!(
            o.warnings.iter().any(|w| w.contains("no vn")),
            "{:?}",
            o.warnings
        );
    }

    #[test]
    fn degenerate_empty_garbage_and_friends() {
        for (name, text) in [
            ("empty", &b""[..]),
            ("comments", b"# nothing\n\n"),
            ("onlyverts", b"v 0 0 0\nv 1 0 0\n"),
            (
                "garbage",
                b"\x00\xff\xfe\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xde\xad\xbe\xef",
            ),
            ("allzero", b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"),
            ("points", b"v 0 0 0\nv 1 0 0\nf 1\nf 1 2\nl 1 2\n"),
        ] {
            match try_text(name, text) {
                Err(MeshError::NoTriangles { .. }) => {}
                other => panic!("{name}: {other:?}"),
            }
        }
        let e = try_text("allzero2", b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n").unwrap_err();
        assert!(e.to_string().contains("no triangles (1 degenerate"), "{e}");
        for (name, text, line) in [
            ("badv", &b"v 0 0\nv 1 0 0\n"[..], 1),
            ("badvn", b"v 0 0 0\nvn 1 x 0\n", 2),
            ("badw", b"v 0 0 0 0\n", 1),
            ("badcolor", b"v 0 0 0 1 1\n", 1),
            ("badusemtl", b"v 0 0 0\nusemtl\n", 2),
        ] {
            match try_text(name, text) {
                Err(MeshError::Parse { line: Some(l), .. }) => assert_eq!(l, line, "{name}"),
                other => panic!("{name}: {other:?}"),
            }
        }
        // Invalid UTF-8 in a comment only costs a warning; polylines are skipped.
        let o = try_text(
            "latin1",
            b"# caf\xe9\nv 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2 3\nf 1 2 3\n",
        )
        .unwrap();
        assert_eq!(tri_count(&o), 1);
        assert_eq!(o.warnings.len(), 2, "{:?}", o.warnings);
        // A missing file and a bad transform are errors.
        assert!(matches!(
            load(Path::new("/nonexistent/x.obj")),
            Err(MeshError::Io { .. })
        ));
        let dir = temp_dir("xf_bad");
        let p = write(&dir, "t.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
        for m in [
            Mat4::ZERO,
            Mat4::from_scale(Vec3::new(1.0, 0.0, 1.0)),
            Mat4::from_cols_array(&[f32::NAN; 16]),
        ] {
            assert!(matches!(
                load_obj(&p, m, false, None, &mut Vec::new()),
                Err(MeshError::Transform { .. })
            ));
        }
    }

    #[test]
    fn cancelling_normals_fall_back_to_a_face() {
        // Two triangles on the same vertices, opposite windings: sums cancel.
        let o = try_text("cancel", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 3 2\n").unwrap();
        let n = o.meshes[0].normals.as_ref().unwrap();
        assert!(n.iter().all(|n| (n.length() - 1.0).abs() < 1e-6));
        assert!(
            o.warnings.iter().any(|w| w.contains("cancel")),
            "{:?}",
            o.warnings
        );
    }

    /// The full dragon loads whole: 871,414 faces, 108 of them with exactly
    /// zero area in f32 (checked independently), dropped. (Its load time is
    /// measured by `cargo bench --bench render`, `build/dragon_871k_scene`.)
    #[test]
    fn dragon_loads_with_its_triangle_count() {
        let o = load_obj(
            &assets().join("dragon.obj"),
            Mat4::IDENTITY,
            false,
            None,
            &mut Vec::new(),
        )
        .unwrap();
        assert_eq!(tri_count(&o), 871_414 - 108);
        assert!(o.meshes.iter().all(|m| {
            m.normals
                .as_ref()
                .is_some_and(|n| n.len() == m.positions.len())
        }));
    }
}
