//! The page's edits, applied to the scene file's TOML document and checked by
//! the scene file's own rules.
//!
//! Rules:
//! - The scene is held as its TOML document (`toml::Table`). An edit sets
//!   values in a copy of it; the copy is written out as text and read back by
//!   [`parse_scene`], so an edited value passes exactly the checks a value in
//!   a file passes, and a bad one gets the same message, naming the field.
//!   Only an edit that parses replaces the document.
//! - What an edit may set: each light's `position`, `direction` (a spot's
//!   `target` is then dropped: the two are alternatives), `intensity`
//!   (`irradiance` for a directional light; an ambient light's is Ia),
//!   `attenuation` (point and spot), `cutoff`, `exponent` and `beam_width`
//!   (spot), `diffuse` and `specular` (point, spot, directional: the
//!   classic model's separate I_d and I_s, MODEL.md); each
//!   `[materials.NAME]`'s `preset`, `ka`, `kd`, `ks`, `shininess`,
//!   `emission`; the scene's `model`; `[render]`'s `shading`, `shadows`,
//!   `max_depth`; an object's place (`objects[i]`: a sphere's `center`,
//!   else its transform's translation, `translate` or the `matrix`'s last
//!   column; the page offers it for the area lights, the objects whose
//!   material emits: moving one rebuilds the BVH). Lights are named by
//!   their index in `[[lights]]`, objects in `[[objects]]`. A field
//!   the scene file does not allow on a light's type (a point light's
//!   `cutoff`) gets the file's message.
//! - The string `"none"` for an optional field takes it away: `beam_width`
//!   (no ramp), `diffuse` and `specular` (the light's one colour again),
//!   `preset` (no preset: the material's `ka`, `kd`, `ks` and `shininess`
//!   go back to the scene file's own, as loaded, or to the defaults where
//!   the file has none).
//! - A new `preset` replaces the material's coefficients: its `ka`, `kd`,
//!   `ks` and `shininess` are dropped from the table, so that the preset
//!   gives them, unless the same edit sets them (fields beside a preset
//!   override it, as in a file).
//! - JSON values map to TOML values one to one (integer to integer, float to
//!   float, string, boolean, array); the strings `"nan"`, `"inf"` and
//!   `"-inf"` stand for the floats JSON cannot write, so that the scene
//!   file's rule, not the transport, refuses them. `null` and objects are
//!   refused here, naming the field.
//! - An OBJ's MTL materials (a mesh without `material` uses them) are not in
//!   the scene file: the document holds them beside its TOML, as the meshes
//!   brought them ([`SceneDocument::set_mtl_materials`]) and as edited, by
//!   their names (`FILE.mtl:NAME`). An edit may set their `ka`, `kd`, `ks`,
//!   `shininess` (Ns) and `emission` (Ke), each checked by the MTL loader's
//!   rule (`mesh::mtl_value_out_of_range`: finite and ≥ 0); the scene it
//!   means carries the edited ones in `Scene::mtl_materials`.
//! - The saved scene is the document with each mesh's `file` made absolute
//!   (against the scene file's folder), so that it renders the same from
//!   any folder. A mesh that uses an edited MTL material is saved as a copy
//!   instead: its OBJ, unchanged, and its MTL files, the edited materials'
//!   Ka, Kd, Ks, Ke and Ns lines rewritten, in a folder of the save folder
//!   (`<scene>-view-meshes/<k>/`), under their own names, so that the meshes
//!   and their materials' names load as before ([`SceneDocument::saved`]).

use crate::scene::presets::PRESET_NAMES;
use crate::scene::{Light, Material, Model, Scene, SceneError, parse_scene};
use glam::Vec3;
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;
use std::path::{Path, PathBuf};
use toml::{Table, Value as Toml};

/// One edit from the page: every field is optional, absent ones stay as they are.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Edit {
    #[serde(default)]
    pub lights: Vec<LightEdit>,
    #[serde(default)]
    pub materials: Vec<MaterialEdit>,
    /// The meshes' MTL materials, by name (`FILE.mtl:NAME`).
    #[serde(default)]
    pub mtl_materials: Vec<MtlMaterialEdit>,
    /// Objects moved (the page offers it for area lights).
    #[serde(default)]
    pub objects: Vec<ObjectEdit>,
    /// The scene's `model`: "physical" or "classic".
    pub model: Option<Json>,
    pub shading: Option<Json>,
    pub shadows: Option<Json>,
    pub max_depth: Option<Json>,
}

/// New values for `[[lights]]` entry `index`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightEdit {
    pub index: usize,
    pub position: Option<Json>,
    pub direction: Option<Json>,
    /// `intensity`, or `irradiance` for a directional light.
    pub intensity: Option<Json>,
    /// [a, b, c] of 1/(a + b·d + c·d²); point and spot lights.
    pub attenuation: Option<Json>,
    /// A spot's half-angle in degrees.
    pub cutoff: Option<Json>,
    /// A spot's cos^e exponent e.
    pub exponent: Option<Json>,
    /// A spot's beam width in degrees (its edge ramps to zero at the cutoff), or "none".
    pub beam_width: Option<Json>,
    /// The classic model's I_d, or "none" (the light's one colour).
    pub diffuse: Option<Json>,
    /// The classic model's I_s, or "none" (the light's one colour).
    pub specular: Option<Json>,
}

/// A new place for `[[objects]]` entry `index`: `position`, the
/// translation of its `transform` (`translate`, or the last column of its
/// `matrix`), or, for a sphere, its `center`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectEdit {
    pub index: usize,
    pub position: Option<Json>,
}

/// New values for an MTL material of the scene's meshes, named as the
/// loader names it (`FILE.mtl:NAME`): a number or `[r, g, b]` for each
/// colour, a number for the shininess (MTL's Ns).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MtlMaterialEdit {
    pub name: String,
    pub ka: Option<Json>,
    pub kd: Option<Json>,
    pub ks: Option<Json>,
    pub shininess: Option<Json>,
    pub emission: Option<Json>,
}

/// New values for `[materials.NAME]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialEdit {
    pub name: String,
    /// A built-in material's name ([`PRESET_NAMES`]), or "none".
    pub preset: Option<Json>,
    pub ka: Option<Json>,
    pub kd: Option<Json>,
    pub ks: Option<Json>,
    pub shininess: Option<Json>,
    pub emission: Option<Json>,
}

/// Why an edit was refused: the field it names and what is wrong.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EditError {
    pub field: String,
    pub message: String,
}

impl EditError {
    fn new(field: impl Into<String>, message: impl Into<String>) -> EditError {
        EditError {
            field: field.into(),
            message: message.into(),
        }
    }

    /// The scene file's error without its line (which would be a line of the
    /// generated text, not of the user's file).
    fn from_scene(e: SceneError) -> EditError {
        EditError::new(e.field, e.message)
    }
}

impl std::fmt::Display for EditError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

/// The scene being edited: its TOML document and where the file is.
#[derive(Clone, Debug)]
pub struct SceneDocument {
    /// The scene file: messages name it, relative mesh paths resolve against its folder.
    pub path: PathBuf,
    pub table: Table,
    /// The document as loaded from the file: what "no preset" returns a
    /// material's coefficients to.
    file: Table,
    /// The MTL materials the meshes bring, as read (none until
    /// [`SceneDocument::set_mtl_materials`]).
    mtl_loaded: Vec<Material>,
    /// Those of them an edit changed, with their new values, in
    /// `mtl_loaded`'s order.
    mtl_edited: Vec<Material>,
}

/// What [`SceneDocument::saved`] makes: the scene file's text, and the
/// copies of the meshes that use edited MTL materials (each file's path in
/// the save folder, and its bytes), to be written before the text.
#[derive(Debug)]
pub struct SavedScene {
    pub text: String,
    pub mesh_files: Vec<SavedFile>,
}

/// A file to write: its path and its bytes.
pub type SavedFile = (PathBuf, Vec<u8>);

impl SceneDocument {
    /// The document `table` of the scene file `path`, as loaded.
    pub fn new(path: PathBuf, table: Table) -> SceneDocument {
        SceneDocument {
            path,
            file: table.clone(),
            table,
            mtl_loaded: Vec::new(),
            mtl_edited: Vec::new(),
        }
    }

    /// The MTL materials that the scene's meshes bring, as read
    /// (`world::Geometry::mtl_materials`): what an edit of `mtl_materials`
    /// may name. Forgets earlier edits of them.
    pub fn set_mtl_materials(&mut self, loaded: Vec<Material>) {
        self.mtl_loaded = loaded;
        self.mtl_edited.clear();
    }

    /// The MTL material `name` as the document has it now (edited or as read).
    fn mtl_material(&self, name: &str) -> Option<&Material> {
        let edited = self.mtl_edited.iter().find(|m| m.name == name);
        edited.or_else(|| self.mtl_loaded.iter().find(|m| m.name == name))
    }

    /// Reads the scene file: its text must be a valid scene. The scene
    /// returned is the document's reading, as every edit's is: the same
    /// scene, but with `[materials.*]` in the document's (alphabetical)
    /// order rather than the file's, so that the objects' material indices
    /// do not change at the first edit (which would rebuild the BVH:
    /// `world::Geometry::is_of`).
    pub fn load(path: &Path) -> Result<(SceneDocument, Scene), String> {
        // The file's own reading first, for its messages with line numbers.
        crate::scene::load_scene(path).map_err(|e| e.to_string())?;
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read the scene file: {e}", path.display()))?;
        let table: Table = toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        let doc = SceneDocument::new(path.to_path_buf(), table);
        let scene = doc.parse().map_err(|e| e.to_string())?;
        Ok((doc, scene))
    }

    /// Sets `[render]` fields from the command line (`--width` …) in the
    /// document, so that a saved scene keeps them; checked as an edit is.
    pub fn override_render(&mut self, fields: &[(&str, u32)]) -> Result<Scene, EditError> {
        let mut doc = self.clone();
        let render = doc.render_table()?;
        for &(key, value) in fields {
            render.insert(key.to_string(), Toml::Integer(i64::from(value)));
        }
        let scene = doc.parse()?;
        *self = doc;
        Ok(scene)
    }

    /// The document's `[render]` table, added where it has none.
    fn render_table(&mut self) -> Result<&mut Table, EditError> {
        self.table
            .entry("render")
            .or_insert_with(|| Toml::Table(Table::new()))
            .as_table_mut()
            .ok_or_else(|| EditError::new("render", "must be a table"))
    }

    /// The document as TOML text.
    pub fn text(&self) -> Result<String, EditError> {
        toml::to_string(&self.table)
            .map_err(|e| EditError::new("<file>", format!("cannot be written as TOML: {e}")))
    }

    /// The document read as a scene, by the scene file's rules.
    pub fn parse(&self) -> Result<Scene, EditError> {
        let mut scene = parse_scene(&self.text()?, &self.path).map_err(EditError::from_scene)?;
        scene.mtl_materials = self.mtl_edited.clone();
        Ok(scene)
    }

    /// This document with `edit` applied, and the scene it means; `self` is
    /// untouched (a refused edit changes nothing).
    pub fn edited(&self, edit: &Edit) -> Result<(SceneDocument, Scene), EditError> {
        let mut doc = self.clone();
        doc.apply(edit)?;
        let scene = doc.parse()?;
        Ok((doc, scene))
    }

    fn apply(&mut self, edit: &Edit) -> Result<(), EditError> {
        for l in &edit.lights {
            let field = format!("lights[{}]", l.index);
            let light = entry(&mut self.table, "lights", "light", l.index)?;
            let directional = light.get("type").and_then(Toml::as_str) == Some("directional");
            set(light, &field, "position", &l.position)?;
            if l.direction.is_some() {
                light.remove("target");
            }
            set(light, &field, "direction", &l.direction)?;
            let intensity = if directional {
                "irradiance"
            } else {
                "intensity"
            };
            set(light, &field, intensity, &l.intensity)?;
            set(light, &field, "attenuation", &l.attenuation)?;
            set(light, &field, "cutoff", &l.cutoff)?;
            set(light, &field, "exponent", &l.exponent)?;
            set(light, &field, "beam_width", &l.beam_width)?;
            set(light, &field, "diffuse", &l.diffuse)?;
            set(light, &field, "specular", &l.specular)?;
        }
        for m in &edit.materials {
            let field = format!("materials.{}", m.name);
            let in_file = self.file_material(&m.name);
            let Some(material) = self
                .table
                .get_mut("materials")
                .and_then(Toml::as_table_mut)
                .and_then(|t| t.get_mut(&m.name))
                .and_then(Toml::as_table_mut)
            else {
                return Err(EditError::new(field, "no such material in the scene file"));
            };
            if m.preset.is_some() {
                for key in PRESET_FIELDS {
                    material.remove(key);
                }
            }
            if is_none(&m.preset) {
                for key in PRESET_FIELDS {
                    if let Some(v) = in_file.get(key) {
                        material.insert(key.to_string(), v.clone());
                    }
                }
            }
            set(material, &field, "preset", &m.preset)?;
            set(material, &field, "ka", &m.ka)?;
            set(material, &field, "kd", &m.kd)?;
            set(material, &field, "ks", &m.ks)?;
            set(material, &field, "shininess", &m.shininess)?;
            set(material, &field, "emission", &m.emission)?;
        }
        for m in &edit.mtl_materials {
            self.apply_mtl(m)?;
        }
        for o in &edit.objects {
            self.apply_object(o)?;
        }
        set(&mut self.table, "", "model", &edit.model)?;
        if edit.shading.is_some() || edit.shadows.is_some() || edit.max_depth.is_some() {
            let render = self.render_table()?;
            set(render, "render", "shading", &edit.shading)?;
            set(render, "render", "shadows", &edit.shadows)?;
            set(render, "render", "max_depth", &edit.max_depth)?;
        }
        Ok(())
    }

    /// Moves an object (see [`ObjectEdit`]): a sphere's `center`; else the
    /// `transform`'s `translate` (the table made where the object has none),
    /// or, where it is a `matrix`, the matrix's last column; the scene file's
    /// rules check the values.
    fn apply_object(&mut self, edit: &ObjectEdit) -> Result<(), EditError> {
        let field = format!("objects[{}]", edit.index);
        let object = entry(&mut self.table, "objects", "object", edit.index)?;
        let Some(position) = &edit.position else {
            return Ok(());
        };
        if object.get("shape").and_then(Toml::as_str) == Some("sphere") {
            return set(object, &field, "center", &edit.position);
        }
        let at = format!("{field}.transform");
        let transform = object
            .entry("transform")
            .or_insert_with(|| Toml::Table(Table::new()))
            .as_table_mut()
            .ok_or_else(|| EditError::new(&at, "must be a table"))?;
        match transform.get_mut("matrix").and_then(Toml::as_array_mut) {
            Some(rows) => {
                let Json::Array(p) = position else {
                    return Err(EditError::new(
                        format!("{at}.matrix"),
                        "a position must be [x, y, z]",
                    ));
                };
                if p.len() != 3 || rows.len() < 3 {
                    return Err(EditError::new(
                        format!("{at}.matrix"),
                        format!("a position must be [x, y, z], got {} numbers", p.len()),
                    ));
                }
                for (r, value) in p.iter().enumerate() {
                    let cell = format!("{at}.matrix[{r}][3]");
                    match rows[r].as_array_mut().and_then(|row| row.get_mut(3)) {
                        Some(slot) => *slot = to_toml(value, &cell)?,
                        None => return Err(EditError::new(cell, "the matrix has no such entry")),
                    }
                }
                Ok(())
            }
            None => set(transform, &at, "translate", &edit.position),
        }
    }

    /// Sets the values `edit` gives its MTL material, checked by the MTL
    /// loader's rule; a material back at its file's values is no longer
    /// edited.
    fn apply_mtl(&mut self, edit: &MtlMaterialEdit) -> Result<(), EditError> {
        let field = format!("mtl_materials.{}", edit.name);
        let Some(mut m) = self.mtl_material(&edit.name).cloned() else {
            return Err(EditError::new(
                field,
                format!(
                    "no such MTL material in the scene's meshes (they bring {})",
                    self.mtl_loaded.len()
                ),
            ));
        };
        let colour = |v: &Option<Json>, key: &str, c: &mut Vec3| -> Result<(), EditError> {
            if let Some(v) = v {
                *c = json_colour(v, &format!("{field}.{key}"))?;
            }
            Ok(())
        };
        colour(&edit.ka, "ka", &mut m.ka)?;
        colour(&edit.kd, "kd", &mut m.kd)?;
        colour(&edit.ks, "ks", &mut m.ks)?;
        colour(&edit.emission, "emission", &mut m.emission)?;
        if let Some(v) = &edit.shininess {
            m.shininess = json_number(v, &format!("{field}.shininess"))?;
        }
        if let Some(key) = crate::mesh::mtl_value_out_of_range(&m) {
            let name = match key {
                "Ka" => "ka",
                "Kd" => "kd",
                "Ks" => "ks",
                "Ke" => "emission",
                _ => "shininess",
            };
            return Err(EditError::new(
                format!("{field}.{name}"),
                format!("must be finite and ≥ 0 (the MTL file's rule for {key})"),
            ));
        }
        let loaded = &self.mtl_loaded;
        let mut edited: Vec<Material> = loaded
            .iter()
            .filter_map(|l| {
                let now = if l.name == m.name {
                    &m
                } else {
                    self.mtl_edited.iter().find(|e| e.name == l.name)?
                };
                (now != l).then(|| now.clone())
            })
            .collect();
        std::mem::swap(&mut self.mtl_edited, &mut edited);
        Ok(())
    }

    /// The scene file's own `[materials.NAME]` table, as loaded (empty
    /// where the file has none).
    fn file_material(&self, name: &str) -> Table {
        self.file
            .get("materials")
            .and_then(Toml::as_table)
            .and_then(|t| t.get(name))
            .and_then(Toml::as_table)
            .cloned()
            .unwrap_or_default()
    }

    /// The scene to save into the folder `dir`: the document with every
    /// mesh `file` absolute, resolved against the scene file's folder; a
    /// mesh without `material` whose MTL files hold an edited material
    /// points instead at its copy in `dir/<meshes>/<k>/`, `meshes` being
    /// the saved file's name with `-meshes` for `.toml`, `k` counting the
    /// OBJ files copied: the OBJ as it is, its MTL files beside it at the
    /// paths its `mtllib` lines give, the edited materials rewritten
    /// ([`rewrite_mtl`]). An `mtllib` path that leaves the OBJ's folder
    /// (absolute, or through `..`) cannot be copied so, and is refused.
    pub fn saved(&self, dir: &Path, meshes: &str) -> Result<SavedScene, String> {
        let mut doc = self.clone();
        let folder = self.path.parent().unwrap_or(Path::new(""));
        let folder = std::path::absolute(folder).unwrap_or_else(|_| folder.to_path_buf());
        let mut mesh_files = Vec::new();
        // Each OBJ file copied, and its copy.
        let mut copies: Vec<(PathBuf, PathBuf)> = Vec::new();
        if let Some(objects) = doc.table.get_mut("objects").and_then(Toml::as_array_mut) {
            for o in objects.iter_mut().filter_map(Toml::as_table_mut) {
                let uses_mtl = !o.contains_key("material");
                let Some(Toml::String(file)) = o.get_mut("file") else {
                    continue;
                };
                let absolute = folder.join(&*file);
                let copy = if uses_mtl && !self.mtl_edited.is_empty() {
                    match copies.iter().find(|(from, _)| *from == absolute) {
                        Some((_, to)) => Some(to.clone()),
                        None => {
                            let to_dir = dir.join(meshes).join(copies.len().to_string());
                            let files = copy_with_edited_mtl(&absolute, &to_dir, &self.mtl_edited)?;
                            files.map(|files| {
                                let to = files[0].0.clone();
                                mesh_files.extend(files);
                                copies.push((absolute.clone(), to.clone()));
                                to
                            })
                        }
                    }
                } else {
                    None
                };
                let path = copy.unwrap_or(absolute);
                let path = std::path::absolute(&path).unwrap_or(path);
                *file = path.to_string_lossy().into_owned();
            }
        }
        let text = doc.text().map_err(|e| e.to_string())?;
        Ok(SavedScene { text, mesh_files })
    }
}

/// The fields a preset gives a material.
const PRESET_FIELDS: [&str; 4] = ["ka", "kd", "ks", "shininess"];

/// Entry `index` of the document's array of tables `array` (`lights`,
/// `objects`), or the error naming it: `ARRAY[INDEX]: no such WHAT (the
/// scene has N)`.
fn entry<'a>(
    table: &'a mut Table,
    array: &str,
    what: &str,
    index: usize,
) -> Result<&'a mut Table, EditError> {
    let entries = table.get_mut(array).and_then(Toml::as_array_mut);
    let count = entries.as_ref().map_or(0, |a| a.len());
    entries
        .and_then(|a| a.get_mut(index))
        .and_then(Toml::as_table_mut)
        .ok_or_else(|| {
            EditError::new(
                format!("{array}[{index}]"),
                format!("no such {what} (the scene has {count})"),
            )
        })
}

/// The copy of the OBJ file `obj` and of its MTL files into the folder
/// `to_dir` (see [`SceneDocument::saved`]), `edited`'s materials rewritten:
/// the OBJ first; `None` where none of its MTL files holds an edited
/// material (the mesh keeps the original). An MTL file that cannot be read
/// is left out, as loading it leaves it out.
fn copy_with_edited_mtl(
    obj: &Path,
    to_dir: &Path,
    edited: &[Material],
) -> Result<Option<Vec<SavedFile>>, String> {
    let bytes =
        std::fs::read(obj).map_err(|e| format!("{}: cannot read the mesh: {e}", obj.display()))?;
    let libs = mtllib_paths(&String::from_utf8_lossy(&bytes));
    let lib_name = |lib: &Path| {
        lib.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let holds_edited = |lib: &Path| {
        let prefix = format!("{}:", lib_name(lib));
        edited.iter().any(|m| m.name.starts_with(&prefix))
    };
    if !libs.iter().any(|lib| holds_edited(lib)) {
        return Ok(None);
    }
    let obj_name = obj
        .file_name()
        .ok_or_else(|| format!("{}: not a file name", obj.display()))?;
    let mut files = vec![(to_dir.join(obj_name), bytes)];
    let obj_dir = obj.parent().unwrap_or(Path::new(""));
    for lib in &libs {
        let inside = lib
            .components()
            .all(|c| matches!(c, std::path::Component::Normal(_)));
        if !inside {
            return Err(format!(
                "{}: mtllib {}: cannot be saved beside a copy of the mesh (the path leaves the \
                 OBJ's folder); edit the materials in a copy whose MTL files sit beside the OBJ",
                obj.display(),
                lib.display()
            ));
        }
        let Ok(text) = std::fs::read_to_string(obj_dir.join(lib)) else {
            continue;
        };
        let text = rewrite_mtl(&text, &lib_name(lib), edited);
        files.push((to_dir.join(lib), text.into_bytes()));
    }
    Ok(Some(files))
}

/// The paths of an OBJ text's `mtllib` lines, as tobj reads them (the rest
/// of the line, trimmed: a name may hold spaces).
fn mtllib_paths(obj: &str) -> Vec<PathBuf> {
    obj.lines()
        .map(str::trim)
        .filter(|l| l.split_whitespace().next() == Some("mtllib"))
        .filter_map(|l| l.split_once(char::is_whitespace))
        .map(|(_, rest)| PathBuf::from(rest.trim()))
        .filter(|p| !p.as_os_str().is_empty())
        .collect()
}

/// The MTL text `text` of the file named `lib_name` with each material that
/// `edited` names (`lib_name:NAME`) given its values: its Ka, Kd, Ks, Ke and
/// Ns lines dropped and written anew right after its `newmtl` line (f32's
/// shortest decimal, which the loader reads back to the same f32); every
/// other line as it was.
pub fn rewrite_mtl(text: &str, lib_name: &str, edited: &[Material]) -> String {
    let colour = |c: Vec3| format!("{} {} {}", c.x, c.y, c.z);
    let mut out = String::with_capacity(text.len());
    let mut rewriting = false;
    for line in text.lines() {
        let trimmed = line.trim();
        let key = trimmed.split_whitespace().next();
        if key == Some("newmtl") {
            let name = format!("{lib_name}:{}", trimmed["newmtl".len()..].trim());
            out.push_str(line);
            out.push('\n');
            let m = edited.iter().find(|m| m.name == name);
            rewriting = m.is_some();
            if let Some(m) = m {
                out.push_str(&format!(
                    "Ka {}\nKd {}\nKs {}\nKe {}\nNs {}\n",
                    colour(m.ka),
                    colour(m.kd),
                    colour(m.ks),
                    colour(m.emission),
                    m.shininess
                ));
            }
            continue;
        }
        if rewriting && matches!(key, Some("Ka" | "Kd" | "Ks" | "Ke" | "Ns")) {
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

/// A JSON number (or one of the strings that stand for the floats JSON
/// cannot write, see the module's rules) as an f32.
fn json_number(v: &Json, field: &str) -> Result<f32, EditError> {
    match to_toml(v, field)? {
        Toml::Integer(i) => Ok(i as f32),
        Toml::Float(x) => Ok(x as f32),
        _ => Err(EditError::new(field, "must be a number")),
    }
}

/// A colour: a number (grey) or `[r, g, b]`.
fn json_colour(v: &Json, field: &str) -> Result<Vec3, EditError> {
    match v {
        Json::Array(items) if items.len() == 3 => {
            let c = |i: usize| json_number(&items[i], &format!("{field}[{i}]"));
            Ok(Vec3::new(c(0)?, c(1)?, c(2)?))
        }
        Json::Array(items) => Err(EditError::new(
            field,
            format!("must be a number or [r, g, b], got {} numbers", items.len()),
        )),
        _ => Ok(Vec3::splat(json_number(v, field)?)),
    }
}

/// Whether `value` is the string "none", which takes an optional field away.
fn is_none(value: &Option<Json>) -> bool {
    matches!(value, Some(Json::String(s)) if s == "none")
}

/// Sets `table[key]` to `value` converted to TOML, when given; "none"
/// removes it (see the module's rules).
fn set(table: &mut Table, at: &str, key: &str, value: &Option<Json>) -> Result<(), EditError> {
    if is_none(value) {
        table.remove(key);
        return Ok(());
    }
    if let Some(v) = value {
        let field = if at.is_empty() {
            key.to_string()
        } else {
            format!("{at}.{key}")
        };
        table.insert(key.to_string(), to_toml(v, &field)?);
    }
    Ok(())
}

/// A JSON value as the TOML value a file would hold (see the module's rules).
fn to_toml(v: &Json, field: &str) -> Result<Toml, EditError> {
    Ok(match v {
        Json::Bool(b) => Toml::Boolean(*b),
        Json::Number(n) => match n.as_i64() {
            Some(i) => Toml::Integer(i),
            None => Toml::Float(n.as_f64().unwrap_or(f64::NAN)),
        },
        Json::String(s) => match s.as_str() {
            "nan" | "NaN" => Toml::Float(f64::NAN),
            "inf" | "Infinity" => Toml::Float(f64::INFINITY),
            "-inf" | "-Infinity" => Toml::Float(f64::NEG_INFINITY),
            _ => Toml::String(s.clone()),
        },
        Json::Array(items) => Toml::Array(
            items
                .iter()
                .enumerate()
                .map(|(i, x)| to_toml(x, &format!("{field}[{i}]")))
                .collect::<Result<_, _>>()?,
        ),
        Json::Null => return Err(EditError::new(field, "must be a value, got null")),
        Json::Object(_) => return Err(EditError::new(field, "must be a value, got an object")),
    })
}

/// What the page's controls are built from: the scene's current values.
#[derive(Debug, Serialize)]
pub struct Controls {
    pub scene: String,
    pub width: u32,
    pub height: u32,
    pub lights: Vec<LightControl>,
    pub materials: Vec<MaterialControl>,
    /// The meshes' MTL materials, in the order they load.
    pub mtl_materials: Vec<MtlMaterialControl>,
    /// The objects that are area lights (their material, one of the file's,
    /// emits), with where they are.
    pub area_lights: Vec<AreaLightControl>,
    /// The built-in materials a `preset` may name.
    pub presets: &'static [&'static str],
    /// "physical" or "classic".
    pub model: &'static str,
    pub shading: &'static str,
    pub shadows: bool,
    pub max_depth: i32,
}

#[derive(Debug, Serialize)]
pub struct LightControl {
    pub index: usize,
    /// "point", "spot", "directional" or "ambient".
    pub kind: &'static str,
    pub position: Option<[f32; 3]>,
    /// Unit length, as the scene reads it.
    pub direction: Option<[f32; 3]>,
    /// Intensity (irradiance for a directional light, Ia for an ambient one).
    pub intensity: [f32; 3],
    /// [a, b, c]; point and spot lights only.
    pub attenuation: Option<[f32; 3]>,
    /// Degrees; spot lights only.
    pub cutoff: Option<f32>,
    /// Spot lights only.
    pub exponent: Option<f32>,
    /// Degrees; spot lights only, `None` without a ramp.
    pub beam_width: Option<f32>,
    /// The classic model's I_d and I_s where the file gives them (point,
    /// spot and directional lights; else the light's one colour).
    pub diffuse: Option<[f32; 3]>,
    pub specular: Option<[f32; 3]>,
}

#[derive(Debug, Serialize)]
pub struct MaterialControl {
    pub name: String,
    /// The `preset` the file's table names, if any.
    pub preset: Option<String>,
    pub ka: [f32; 3],
    /// Whether `ka` is the default, kd (neither the table nor a preset gives it).
    pub ka_is_kd: bool,
    pub kd: [f32; 3],
    pub ks: [f32; 3],
    pub shininess: f32,
    pub emission: [f32; 3],
}

/// An area light's object and its place ([`ObjectEdit`]).
#[derive(Debug, Serialize)]
pub struct AreaLightControl {
    /// Its index in `[[objects]]`.
    pub index: usize,
    pub name: String,
    /// "center" for a sphere (its `center`), else "position" (the
    /// translation of its transform).
    pub field: &'static str,
    pub position: [f32; 3],
}

/// An MTL material's values, as edited (MTL's Ka, Kd, Ks, Ns, Ke).
#[derive(Debug, Serialize)]
pub struct MtlMaterialControl {
    pub name: String,
    pub ka: [f32; 3],
    pub kd: [f32; 3],
    pub ks: [f32; 3],
    pub shininess: f32,
    pub emission: [f32; 3],
}

impl Controls {
    /// The controls of `scene` (`materials`: the `[materials.*]` tables;
    /// `mtl_materials`: the document's MTL materials, as edited).
    pub fn of(scene: &Scene, doc: &SceneDocument) -> Controls {
        let in_file = doc.table.get("materials").and_then(Toml::as_table);
        let lights = scene
            .lights
            .iter()
            .enumerate()
            .map(|(index, l)| {
                let mut control = LightControl {
                    index,
                    kind: "ambient",
                    position: None,
                    direction: None,
                    intensity: [0.0; 3],
                    attenuation: None,
                    cutoff: None,
                    exponent: None,
                    beam_width: None,
                    diffuse: None,
                    specular: None,
                };
                match l {
                    Light::Ambient { intensity } => control.intensity = intensity.to_array(),
                    Light::Point {
                        position,
                        intensity,
                        attenuation,
                        diffuse,
                        specular,
                    } => {
                        control.kind = "point";
                        control.position = Some(position.to_array());
                        control.intensity = intensity.to_array();
                        control.attenuation = Some(*attenuation);
                        control.diffuse = diffuse.map(|c| c.to_array());
                        control.specular = specular.map(|c| c.to_array());
                    }
                    Light::Spot {
                        position,
                        direction,
                        intensity,
                        attenuation,
                        cutoff,
                        exponent,
                        beam_width,
                        diffuse,
                        specular,
                    } => {
                        control.kind = "spot";
                        control.beam_width = *beam_width;
                        control.diffuse = diffuse.map(|c| c.to_array());
                        control.specular = specular.map(|c| c.to_array());
                        control.position = Some(position.to_array());
                        control.direction = Some(direction.to_array());
                        control.intensity = intensity.to_array();
                        control.attenuation = Some(*attenuation);
                        control.cutoff = Some(*cutoff);
                        control.exponent = Some(*exponent);
                    }
                    Light::Directional {
                        direction,
                        irradiance,
                        diffuse,
                        specular,
                    } => {
                        control.kind = "directional";
                        control.diffuse = diffuse.map(|c| c.to_array());
                        control.specular = specular.map(|c| c.to_array());
                        control.direction = Some(direction.to_array());
                        control.intensity = irradiance.to_array();
                    }
                }
                control
            })
            .collect();
        let materials = scene
            .materials
            .iter()
            .filter_map(|m| Some((m, in_file?.get(&m.name)?.as_table()?)))
            .map(|(m, table)| MaterialControl {
                name: m.name.clone(),
                preset: table
                    .get("preset")
                    .and_then(Toml::as_str)
                    .map(str::to_string),
                ka: m.ka.to_array(),
                ka_is_kd: !table.contains_key("ka") && !table.contains_key("preset"),
                kd: m.kd.to_array(),
                ks: m.ks.to_array(),
                shininess: m.shininess,
                emission: m.emission.to_array(),
            })
            .collect();
        let mtl_materials = doc
            .mtl_loaded
            .iter()
            .filter_map(|l| doc.mtl_material(&l.name))
            .map(|m| MtlMaterialControl {
                name: m.name.clone(),
                ka: m.ka.to_array(),
                kd: m.kd.to_array(),
                ks: m.ks.to_array(),
                shininess: m.shininess,
                emission: m.emission.to_array(),
            })
            .collect();
        let area_lights = scene
            .objects
            .iter()
            .enumerate()
            .filter(|(_, o)| o.material.is_some_and(|m| scene.materials[m].is_emissive()))
            .map(|(index, o)| {
                let (field, position) = match &o.shape {
                    crate::scene::Shape::Sphere { center, .. } => ("center", *center),
                    _ => ("position", o.to_world.w_axis.truncate()),
                };
                AreaLightControl {
                    index,
                    name: o.name.clone(),
                    field,
                    position: position.to_array(),
                }
            })
            .collect();
        let r = &scene.render;
        Controls {
            scene: doc.path.display().to_string(),
            width: r.width,
            height: r.height,
            lights,
            materials,
            mtl_materials,
            area_lights,
            presets: PRESET_NAMES,
            model: match scene.model {
                Model::Physical => "physical",
                Model::Classic => "classic",
            },
            shading: match r.shading {
                crate::scene::Shading::None => "none",
                crate::scene::Shading::Flat => "flat",
                crate::scene::Shading::Gouraud => "gouraud",
                crate::scene::Shading::Phong => "phong",
            },
            shadows: r.shadows,
            max_depth: r.max_depth,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SCENE: &str = r#"
[camera]
eye = [0, 0, 3]
target = [0, 0, 0]
[materials.white]
kd = 0.5
[[objects]]
shape = "sphere"
material = "white"
[[lights]]
type = "spot"
position = [0, 2, 0]
target = [0, 0, 0]
intensity = 4
[[lights]]
type = "directional"
direction = [0, -1, 0]
irradiance = 1
"#;

    fn doc() -> SceneDocument {
        SceneDocument::new(
            PathBuf::from("view-test.toml"),
            toml::from_str(SCENE).unwrap(),
        )
    }

    fn edit(json: &str) -> Edit {
        serde_json::from_str(json).unwrap()
    }

    /// A spot's new direction replaces its target; a directional light's
    /// intensity control sets its irradiance.
    #[test]
    fn edits_set_the_fields_a_file_would_hold() {
        let e = edit(
            r#"{"lights": [{"index": 0, "direction": [0, -2, 0]}, {"index": 1, "intensity": [2, 3, 4]}],
                "materials": [{"name": "white", "shininess": 7.5}], "shading": "flat", "max_depth": -1}"#,
        );
        let (doc, scene) = doc().edited(&e).unwrap();
        let light = doc.table["lights"][0].as_table().unwrap();
        assert!(!light.contains_key("target"));
        match &scene.lights[0] {
            Light::Spot { direction, .. } => assert_eq!(direction.to_array(), [0.0, -1.0, 0.0]),
            l => panic!("{l:?}"),
        }
        match &scene.lights[1] {
            Light::Directional { irradiance, .. } => {
                assert_eq!(irradiance.to_array(), [2.0, 3.0, 4.0])
            }
            l => panic!("{l:?}"),
        }
        assert_eq!(scene.materials[0].shininess, 7.5);
        assert_eq!(scene.render.shading, crate::scene::Shading::Flat);
        assert_eq!(scene.render.max_depth, -1);
    }

    /// A value out of range gets the scene file's message for that field
    /// (the same text a file with that value gets), and changes nothing.
    #[test]
    fn a_bad_value_gets_the_scene_files_message() {
        let d = doc();
        let e = edit(r#"{"materials": [{"name": "white", "shininess": "nan"}]}"#);
        let err = d.edited(&e).unwrap_err();
        let file = SCENE.replace("kd = 0.5", "kd = 0.5\nshininess = nan");
        let want = parse_scene(&file, Path::new("x.toml")).unwrap_err();
        assert_eq!((err.field, err.message), (want.field, want.message));
        assert_eq!(d.table, doc().table);

        let e = edit(r#"{"lights": [{"index": 5, "intensity": 1}]}"#);
        assert_eq!(
            d.edited(&e).unwrap_err().to_string(),
            "lights[5]: no such light (the scene has 2)"
        );
        let e = edit(r#"{"materials": [{"name": "gold", "kd": 1}]}"#);
        assert_eq!(
            d.edited(&e).unwrap_err().to_string(),
            "materials.gold: no such material in the scene file"
        );
        let e = edit(r#"{"materials": [{"name": "white", "kd": [1, null, 1]}]}"#);
        assert_eq!(
            d.edited(&e).unwrap_err().to_string(),
            "materials.white.kd[1]: must be a value, got null"
        );
    }

    /// The spot's cone and attenuation, a material's ka and preset and the
    /// scene's model are set as a file would hold them; a new preset gives
    /// the coefficients the edit does not set.
    #[test]
    fn the_spot_the_preset_ka_and_the_model_are_edited() {
        let e = edit(
            r#"{"lights": [{"index": 0, "cutoff": 35, "exponent": 2.5, "attenuation": [1, 0.5, 0]}],
                "materials": [{"name": "white", "preset": "brass", "shininess": 3}], "model": "classic"}"#,
        );
        let (edited, scene) = doc().edited(&e).unwrap();
        match &scene.lights[0] {
            Light::Spot {
                cutoff,
                exponent,
                attenuation,
                ..
            } => assert_eq!(
                (*cutoff, *exponent, *attenuation),
                (35.0, 2.5, [1.0, 0.5, 0.0])
            ),
            l => panic!("{l:?}"),
        }
        let brass = crate::scene::presets::preset("brass").unwrap();
        let white = &scene.materials[0];
        assert_eq!(
            (white.kd, white.ka, white.shininess),
            (brass.kd, brass.ka, 3.0)
        );
        assert_eq!(scene.model, Model::Classic);
        let c = Controls::of(&scene, &edited);
        assert_eq!(c.model, "classic");
        assert_eq!(c.materials[0].preset.as_deref(), Some("brass"));
        assert!(!c.materials[0].ka_is_kd);
        assert_eq!((c.lights[0].cutoff, c.lights[1].cutoff), (Some(35.0), None));

        let e = edit(r#"{"materials": [{"name": "white", "ka": [0, 0, 1]}]}"#);
        let (_, scene) = doc().edited(&e).unwrap();
        assert_eq!(scene.materials[0].ka.to_array(), [0.0, 0.0, 1.0]);
        assert!(Controls::of(&doc().parse().unwrap(), &doc()).materials[0].ka_is_kd);
    }

    /// A spot's beam width and a light's I_d and I_s are set as a file
    /// would hold them, and "none" takes them away; "no preset" gives back
    /// the file's own coefficients (kd 0.5 here), whatever the preset and
    /// the edits since set.
    #[test]
    fn beam_width_light_colours_and_no_preset_are_edited() {
        let e = edit(
            r#"{"lights": [{"index": 0, "cutoff": 30, "beam_width": 12, "diffuse": [1, 0, 0]},
                           {"index": 1, "specular": 2}],
                "materials": [{"name": "white", "preset": "gold"}]}"#,
        );
        let (edited, scene) = doc().edited(&e).unwrap();
        match &scene.lights[0] {
            Light::Spot {
                beam_width,
                diffuse,
                specular,
                ..
            } => assert_eq!(
                (*beam_width, *diffuse, *specular),
                (Some(12.0), Some(glam::Vec3::X), None)
            ),
            l => panic!("{l:?}"),
        }
        let c = Controls::of(&scene, &edited);
        assert_eq!(c.lights[0].beam_width, Some(12.0));
        assert_eq!(c.lights[0].diffuse, Some([1.0, 0.0, 0.0]));
        assert_eq!(c.lights[1].specular, Some([2.0; 3]));
        assert_eq!(c.lights[1].beam_width, None);

        let (edited, _) = edited
            .edited(&edit(
                r#"{"materials": [{"name": "white", "kd": 0.9, "shininess": 4}]}"#,
            ))
            .unwrap();
        let e = edit(
            r#"{"lights": [{"index": 0, "beam_width": "none", "diffuse": "none"}],
                "materials": [{"name": "white", "preset": "none"}]}"#,
        );
        let (back, scene) = edited.edited(&e).unwrap();
        let light = back.table["lights"][0].as_table().unwrap();
        assert!(!light.contains_key("beam_width") && !light.contains_key("diffuse"));
        assert_eq!(back.table["materials"], doc().table["materials"]);
        let original = doc().parse().unwrap();
        assert_eq!(scene.materials, original.materials);
        assert_eq!(Controls::of(&scene, &back).materials[0].preset, None);
    }

    /// Out of range: the scene file's message naming the field, nothing changed.
    #[test]
    fn a_bad_cone_preset_or_model_names_its_field() {
        let d = doc();
        for (json, field) in [
            (
                r#"{"lights": [{"index": 0, "cutoff": 181}]}"#,
                "lights[0].cutoff",
            ),
            (
                r#"{"lights": [{"index": 0, "exponent": -1}]}"#,
                "lights[0].exponent",
            ),
            (
                r#"{"lights": [{"index": 0, "attenuation": [0, 0, 0]}]}"#,
                "lights[0].attenuation",
            ),
            (
                r#"{"lights": [{"index": 1, "cutoff": 30}]}"#,
                "lights[1].cutoff",
            ),
            (
                r#"{"materials": [{"name": "white", "preset": "unobtainium"}]}"#,
                "materials.white.preset",
            ),
            (r#"{"model": "foo"}"#, "model"),
            (
                r#"{"lights": [{"index": 0, "beam_width": 25}]}"#,
                "lights[0].beam_width",
            ),
            (
                r#"{"lights": [{"index": 1, "diffuse": [1, -1, 0]}]}"#,
                "lights[1].diffuse",
            ),
        ] {
            let err = d.edited(&edit(json)).unwrap_err();
            assert_eq!(err.field, field, "{json}: {err}");
        }
        assert_eq!(d.table, doc().table);
    }

    /// Two MTL materials as a mesh loader names them.
    fn mtl_loaded() -> Vec<Material> {
        let m = |name: &str, kd: f32| Material {
            name: name.into(),
            ka: Vec3::splat(kd),
            kd: Vec3::splat(kd),
            ks: Vec3::ZERO,
            shininess: 10.0,
            emission: Vec3::ZERO,
        };
        vec![m("room.mtl:Wood", 0.6), m("room.mtl:Tile", 0.3)]
    }

    /// An edit of an MTL material sets the values given, the others stay
    /// as read; the scene carries the edited material alone; values back at
    /// the file's make it unedited again.
    #[test]
    fn mtl_materials_are_edited_by_name() {
        let mut d = doc();
        d.set_mtl_materials(mtl_loaded());
        let e = edit(
            r#"{"mtl_materials": [{"name": "room.mtl:Tile", "kd": [0.1, 0.2, 0.25], "shininess": 3, "emission": 2}]}"#,
        );
        let (d, scene) = d.edited(&e).unwrap();
        assert_eq!(scene.mtl_materials.len(), 1);
        let tile = &scene.mtl_materials[0];
        assert_eq!(tile.name, "room.mtl:Tile");
        assert_eq!(tile.kd.to_array(), [0.1, 0.2, 0.25]);
        assert_eq!(tile.ka, Vec3::splat(0.3));
        assert_eq!(tile.shininess, 3.0);
        assert_eq!(tile.emission, Vec3::splat(2.0));
        let c = Controls::of(&scene, &d);
        let names: Vec<&str> = c.mtl_materials.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["room.mtl:Wood", "room.mtl:Tile"]);
        assert_eq!(c.mtl_materials[1].kd, [0.1, 0.2, 0.25]);
        assert_eq!(c.mtl_materials[0].kd, [0.6; 3]);

        let back = edit(
            r#"{"mtl_materials": [{"name": "room.mtl:Tile", "kd": 0.3, "shininess": 10, "emission": 0}]}"#,
        );
        let (_, scene) = d.edited(&back).unwrap();
        assert!(scene.mtl_materials.is_empty(), "{:?}", scene.mtl_materials);
    }

    /// An MTL value that breaks the MTL loader's rule, a malformed one or an
    /// unknown material is refused, naming the field, and changes nothing.
    #[test]
    fn a_bad_mtl_value_gets_the_mtl_rule_and_changes_nothing() {
        let mut d = doc();
        d.set_mtl_materials(mtl_loaded());
        let refused = |json: &str| d.edited(&edit(json)).unwrap_err().to_string();
        assert_eq!(
            refused(r#"{"mtl_materials": [{"name": "room.mtl:Wood", "ks": [0, -1, 0]}]}"#),
            "mtl_materials.room.mtl:Wood.ks: must be finite and ≥ 0 (the MTL file's rule for Ks)"
        );
        assert_eq!(
            refused(r#"{"mtl_materials": [{"name": "room.mtl:Wood", "shininess": "inf"}]}"#),
            "mtl_materials.room.mtl:Wood.shininess: must be finite and ≥ 0 (the MTL file's rule for Ns)"
        );
        assert_eq!(
            refused(r#"{"mtl_materials": [{"name": "room.mtl:Wood", "kd": [1, 2]}]}"#),
            "mtl_materials.room.mtl:Wood.kd: must be a number or [r, g, b], got 2 numbers"
        );
        assert_eq!(
            refused(r#"{"mtl_materials": [{"name": "room.mtl:Wood", "ka": [1, "red", 1]}]}"#),
            "mtl_materials.room.mtl:Wood.ka[1]: must be a number"
        );
        assert_eq!(
            refused(r#"{"mtl_materials": [{"name": "room.mtl:Stone", "kd": 1}]}"#),
            "mtl_materials.room.mtl:Stone: no such MTL material in the scene's meshes (they bring 2)"
        );
        assert!(d.parse().unwrap().mtl_materials.is_empty());
    }

    /// The rewritten MTL gives the edited material its values on lines of
    /// its own, drops its old Ka/Kd/Ks/Ke/Ns lines, and keeps every other
    /// line; the loader reads the numbers back as the same f32s.
    #[test]
    fn the_rewritten_mtl_holds_the_edited_values_and_nothing_else_changes() {
        let text = "# room\nnewmtl Wood\nKa 1 1 1\nKd 0.6 0.6 0.6\nillum 2\nNs 10\n\nnewmtl Tile\n  Kd 0.3 0.3 0.3\nd 1\n";
        let mut tile = mtl_loaded()[1].clone();
        tile.kd = Vec3::new(0.1, 1.0 / 3.0, 0.7);
        tile.ks = Vec3::splat(0.05);
        tile.shininess = 12.5;
        let out = rewrite_mtl(text, "room.mtl", std::slice::from_ref(&tile));
        let wood = "# room\nnewmtl Wood\nKa 1 1 1\nKd 0.6 0.6 0.6\nillum 2\nNs 10\n\n";
        assert!(out.starts_with(wood), "{out}");
        assert_eq!(
            &out[wood.len()..],
            "newmtl Tile\nKa 0.3 0.3 0.3\nKd 0.1 0.33333334 0.7\nKs 0.05 0.05 0.05\nKe 0 0 0\nNs 12.5\nd 1\n"
        );
        let (read, _) = tobj::load_mtl_buf(&mut out.as_bytes()).unwrap();
        let read = &read[1];
        assert_eq!(read.name, "Tile");
        assert_eq!(read.diffuse.unwrap(), tile.kd.to_array());
        assert_eq!(read.shininess.unwrap(), 12.5);
        // A material of another library of the same name is not touched.
        assert_eq!(rewrite_mtl(text, "other.mtl", &[tile]), text);
    }

    #[test]
    fn mtllib_lines_are_read_as_tobj_reads_them() {
        let obj =
            "v 0 0 0\nmtllib a.mtl\n  mtllib my materials/b.mtl \nmtllibx c\n# mtllib d.mtl\n";
        assert_eq!(
            mtllib_paths(obj),
            [PathBuf::from("a.mtl"), PathBuf::from("my materials/b.mtl")]
        );
    }
}
