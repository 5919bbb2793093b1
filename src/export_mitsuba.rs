//! `illum export-mitsuba`: a scene written as a Mitsuba 3 scene that means the
//! same thing, by the table at the end of `../shared/MODEL.md`.
//!
//! | illum | Mitsuba 3 (XML) |
//! |---|---|
//! | material, ks = 0 | `twosided` around `diffuse` (reflectance kd) |
//! | material, ks > 0 | `twosided` around `illum_phong` (kd, ks, shininess), the Python plugin of `tests/mitsuba/illum_plugins.py` |
//! | emission Le | `area` emitter (radiance Le) on the shape; Mitsuba emits from the front side only, as illum |
//! | rectangle, disk | `rectangle`, `disk` with the same `to_world` (both analytic in Mitsuba; illum's rectangle is two triangles over the same square) |
//! | cube | `cube` with the same `to_world` (12 triangles, Mitsuba's layout); under a mirror (det < 0) illum re-winds it so its front stays outside and Mitsuba does not, so a mirrored cube is written as illum's mesh instead |
//! | analytic sphere | `sphere` with illum's world-space centre and radius |
//! | tessellated sphere | illum's mesh (binary PLY, world space, its vertex normals) |
//! | OBJ mesh | one material, no `vn`/`vt`, no mirror: the file itself (copied) with the same `to_world`, so Mitsuba computes its own angle-weighted normals (a check of illum's); otherwise illum's meshes, split per material, as binary PLY in world space with illum's normals (Mitsuba's `obj` has one BSDF per file) |
//! | `face_normals` | `face_normals = true` |
//! | point light | `point` (position, intensity) |
//! | directional light | `directional` (direction, irradiance) |
//! | spot, exponent 0 with `beam_width` < cutoff | `spot` (to_world looking along the axis, cutoff_angle, beam_width, intensity) |
//! | any other spot | `illum_spot` (position, direction, intensity, cutoff_angle, exponent, optional beam_width), the Python plugin: Mitsuba's `spot` has no cos^e falloff and defaults beam_width to ¾ of the cutoff |
//! | camera | `perspective` (fov, fov_axis, to_world), `hdrfilm` (rgb, float32, `box` rfilter = illum's 1-pixel box), `independent` sampler |
//! | global mode | `path` integrator (max_depth, rr_depth, hide_emitters false) |
//!
//! Render settings are XML `default`s (`$width`, `$height`, `$spp`,
//! `$max_depth`, `$rr_depth`, `$seed`), so a script can override them when
//! it loads the file (`mi.load_file(path, spp=..., max_depth=...)`).
//!
//! Refused, each named in the error: the ambient light, the classic model,
//! shading other than phong and `shadows = false` (local-mode features), and
//! attenuation other than [0, 0, 1] (no Mitsuba light has it). With
//! `global_mode` the export writes what illum's *global* mode renders instead:
//! that mode drops the ambient light, always reads the coefficients
//! physically, shades with interpolated normals and always casts shadow rays
//! (MODEL.md), so only non-inverse-square attenuation is still refused.
//!
//! Not expressible either way and documented instead: Mitsuba's perspective
//! camera clips at `near_clip` (set to 1e-3 here; illum has no near plane) and
//! `far_clip` (set to 1e7).

use crate::geometry::Sphere;
use crate::mesh;
use crate::scene::{Light, Material, Model, Rgb, Scene, Shading, Shape};
use crate::shapes;
use glam::{Mat4, Vec3};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Name of the Python BSDF plugin for the modified Phong lobe.
pub const PHONG_PLUGIN: &str = "illum_phong";
/// Name of the Python emitter plugin for the cos^e spot.
pub const SPOT_PLUGIN: &str = "illum_spot";

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Features with no Mitsuba equivalent, one line each.
    #[error("{}: cannot export to Mitsuba 3: {}{hint}", path.display(), features.join("; "))]
    Unsupported {
        path: PathBuf,
        features: Vec<String>,
        hint: &'static str,
    },
    #[error("{object}: {source}")]
    Mesh {
        object: String,
        source: mesh::MeshError,
    },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What was exported, for the command's summary.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExportSummary {
    pub scene_xml: PathBuf,
    /// Mesh files written (copied OBJ files or PLY files), relative to the folder.
    pub mesh_files: Vec<String>,
    /// Python plugins the XML needs (`illum_phong`, `illum_spot`).
    pub plugins: Vec<&'static str>,
    /// What was dropped under `global_mode`, one line each.
    pub dropped: Vec<String>,
    /// One line per material whose kd + ks > 1 ([`Material::energy_warning`]).
    pub warnings: Vec<String>,
}

/// The export in memory: the XML and the files it references.
#[derive(Clone, Debug, Default)]
pub struct Exported {
    pub xml: String,
    /// (path relative to the XML's folder, contents)
    pub files: Vec<(String, Vec<u8>)>,
    pub plugins: Vec<&'static str>,
    pub dropped: Vec<String>,
    /// One line per material whose kd + ks > 1 ([`Material::energy_warning`]).
    pub warnings: Vec<String>,
}

fn fmt_f(v: f32) -> String {
    // Rust's shortest round-trip representation: Mitsuba reads back the same f32.
    if v == 0.0 { "0".into() } else { format!("{v}") }
}

/// `s` as the text of an XML comment, which may not hold "--" nor end in "-":
/// every "--" becomes "- -" (repeated until none is left), and a trailing "-"
/// gets a space after it.
fn comment_safe(s: &str) -> String {
    let mut out = s.to_string();
    while out.contains("--") {
        out = out.replace("--", "- -");
    }
    if out.ends_with('-') {
        out.push(' ');
    }
    out
}

fn fmt_rgb(c: Rgb) -> String {
    format!("{}, {}, {}", fmt_f(c.x), fmt_f(c.y), fmt_f(c.z))
}

fn fmt_matrix(m: &Mat4) -> String {
    let mut out = Vec::with_capacity(16);
    for r in 0..4 {
        for c in 0..4 {
            out.push(fmt_f(m.col(c)[r]));
        }
    }
    out.join(" ")
}

fn xyz(name: &str, tag: &str, v: Vec3) -> String {
    format!(
        r#"<{tag} name="{name}" x="{}" y="{}" z="{}"/>"#,
        fmt_f(v.x),
        fmt_f(v.y),
        fmt_f(v.z)
    )
}

/// What cannot be exported (empty: everything can), and, under
/// `global_mode`, what is dropped because the global mode ignores it.
fn check(scene: &Scene, global_mode: bool) -> (Vec<String>, Vec<String>) {
    let (mut refused, mut local) = (Vec::new(), Vec::new());
    let mut local_only = |what: String| local.push(what);
    if scene.model == Model::Classic {
        local_only("model = \"classic\" (the lecture's formula has no BRDF; the global mode reads it physically)".into());
    }
    if scene.render.shading != Shading::Phong {
        let name = format!("{:?}", scene.render.shading).to_lowercase();
        local_only(format!(
            "shading = \"{name}\" (no Mitsuba equivalent: Mitsuba interpolates normals, as illum's phong shading)"
        ));
    }
    if !scene.render.shadows {
        local_only("shadows = false (Mitsuba always tests visibility)".into());
    }
    for (i, light) in scene.lights.iter().enumerate() {
        match light {
            Light::Ambient { .. } => {
                local_only(format!("lights[{i}]: ambient light (local mode only)"))
            }
            Light::Point { attenuation, .. } | Light::Spot { attenuation, .. }
                if *attenuation != [0.0, 0.0, 1.0] =>
            {
                refused.push(format!(
                    "lights[{i}]: attenuation {attenuation:?} (Mitsuba's lights fall off as 1/d², attenuation [0, 0, 1])"
                ));
            }
            _ => {}
        }
    }
    if global_mode {
        (refused, local)
    } else {
        (local.into_iter().chain(refused).collect(), Vec::new())
    }
}

/// Binary little-endian PLY of a world-space mesh: positions, normals when
/// it has them, triangles.
fn ply(positions: &[Vec3], normals: Option<&[Vec3]>, indices: &[[u32; 3]]) -> Vec<u8> {
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by illum export-mitsuba\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n",
        positions.len()
    );
    if normals.is_some() {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    let _ = write!(
        header,
        "element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        indices.len()
    );
    let mut out = header.into_bytes();
    for (i, p) in positions.iter().enumerate() {
        for v in p.to_array() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        if let Some(n) = normals {
            for v in n[i].to_array() {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    for t in indices {
        out.push(3);
        for &i in t {
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    out
}

/// Whether an OBJ file has `vn` or `vt` lines.
fn obj_has_normals_or_uvs(text: &str) -> bool {
    text.lines().any(|l| {
        let l = l.trim_start();
        l.starts_with("vn ")
            || l.starts_with("vt ")
            || l.starts_with("vn\t")
            || l.starts_with("vt\t")
    })
}

struct Writer {
    materials: Vec<Material>,
    /// XML of each material definition, emitted once, by material index.
    used: Vec<bool>,
    plugins: Vec<&'static str>,
}

impl Writer {
    fn use_plugin(&mut self, name: &'static str) {
        if !self.plugins.contains(&name) {
            self.plugins.push(name);
        }
    }

    fn material_ref(&mut self, index: usize) -> String {
        self.used[index] = true;
        if self.materials[index].ks != Rgb::ZERO {
            self.use_plugin(PHONG_PLUGIN);
        }
        format!(r#"<ref id="mat{index}"/>"#)
    }

    fn material_xml(&self, index: usize) -> String {
        let m = &self.materials[index];
        let name = comment_safe(&m.name);
        let inner = if m.ks == Rgb::ZERO {
            format!(
                r#"<bsdf type="diffuse"><rgb name="reflectance" value="{}"/></bsdf>"#,
                fmt_rgb(m.kd)
            )
        } else {
            format!(
                r#"<bsdf type="{PHONG_PLUGIN}"><rgb name="kd" value="{}"/><rgb name="ks" value="{}"/><float name="shininess" value="{}"/></bsdf>"#,
                fmt_rgb(m.kd),
                fmt_rgb(m.ks),
                fmt_f(m.shininess)
            )
        };
        format!(
            "    <!-- {name} -->\n    <bsdf type=\"twosided\" id=\"mat{index}\">{inner}</bsdf>\n"
        )
    }

    /// The `<shape>` body lines shared by every shape: material and emitter.
    fn appearance(&mut self, index: usize) -> String {
        let mut s = format!("        {}\n", self.material_ref(index));
        let e = self.materials[index].emission;
        if e.max_element() > 0.0 {
            let _ = writeln!(
                s,
                r#"        <emitter type="area"><rgb name="radiance" value="{}"/></emitter>"#,
                fmt_rgb(e)
            );
        }
        s
    }
}

/// A `look_at` up vector that is not parallel to `d`.
fn any_up(d: Vec3) -> Vec3 {
    if d.y.abs() < 0.9 { Vec3::Y } else { Vec3::X }
}

/// Writes `scene` as Mitsuba 3 XML in memory.
pub fn to_mitsuba(scene: &Scene, global_mode: bool) -> Result<Exported, ExportError> {
    let (refused, dropped) = check(scene, global_mode);
    if !refused.is_empty() {
        let hint = if global_mode {
            ""
        } else {
            " (local-mode features are tested against formulas instead; --global-mode exports what the \
             global mode renders, which drops the ambient light and reads every scene physically)"
        };
        return Err(ExportError::Unsupported {
            path: scene.path.clone(),
            features: refused,
            hint,
        });
    }
    let mut materials = scene.materials.clone();
    let default_material = materials.len();
    materials.push(Material::default_grey());
    let mut files: Vec<(String, Vec<u8>)> = Vec::new();
    let mut shapes_xml = String::new();
    let mut w = Writer {
        used: Vec::new(),
        materials: Vec::new(),
        plugins: Vec::new(),
    };

    // Meshes first, since OBJ files add their MTL materials to the table.
    struct Pending {
        object: usize,
        body: PendingBody,
    }
    enum PendingBody {
        Canonical {
            kind: &'static str,
            to_world: Mat4,
            material: usize,
        },
        Sphere {
            center: Vec3,
            radius: f32,
            material: usize,
        },
        Ply {
            file: String,
            face_normals: bool,
            material: usize,
        },
        Obj {
            file: String,
            to_world: Mat4,
            face_normals: bool,
            material: usize,
        },
    }
    /// The mesh `m` as PLY file `file` in `files`, and the shape that reads it.
    fn ply_shape(
        files: &mut Vec<(String, Vec<u8>)>,
        file: String,
        m: &crate::geometry::TriangleMesh,
        material: usize,
    ) -> PendingBody {
        files.push((
            file.clone(),
            ply(&m.positions, m.normals.as_deref(), &m.indices),
        ));
        PendingBody::Ply {
            file,
            face_normals: m.normals.is_none(),
            material,
        }
    }
    let mut pending = Vec::new();
    for (oi, object) in scene.objects.iter().enumerate() {
        let material = object.material.unwrap_or(default_material);
        let mirror = shapes::flips(&object.to_world);
        let mut push = |body| pending.push(Pending { object: oi, body });
        match &object.shape {
            Shape::Rectangle => push(PendingBody::Canonical {
                kind: "rectangle",
                to_world: object.to_world,
                material,
            }),
            Shape::Disk => push(PendingBody::Canonical {
                kind: "disk",
                to_world: object.to_world,
                material,
            }),
            Shape::Cube if !mirror => push(PendingBody::Canonical {
                kind: "cube",
                to_world: object.to_world,
                material,
            }),
            Shape::Cube => {
                let m = shapes::cube(object.to_world, material as u32, &object.name);
                // A cube has no vertex normals: flat faces.
                let file = format!("meshes/object{oi}_cube.ply");
                push(ply_shape(&mut files, file, &m, material));
            }
            Shape::Sphere {
                center,
                radius,
                tessellate: None,
            } => {
                let world = Sphere::from_object(*center, *radius, object.to_world, 0);
                push(PendingBody::Sphere {
                    center: world.center,
                    radius: world.radius,
                    material,
                });
            }
            Shape::Sphere {
                center,
                radius,
                tessellate: Some((rings, segments)),
            } => {
                let m = shapes::tessellated_sphere(
                    *center,
                    *radius,
                    *rings,
                    *segments,
                    object.to_world,
                    material as u32,
                    &object.name,
                );
                let file = format!("meshes/object{oi}_sphere.ply");
                push(ply_shape(&mut files, file, &m, material));
            }
            Shape::Mesh { path, face_normals } => {
                let loaded = mesh::load_obj(
                    path,
                    object.to_world,
                    *face_normals,
                    object.material.map(|m| m as u32),
                    &mut materials,
                )
                .map_err(|source| ExportError::Mesh {
                    object: object.name.clone(),
                    source,
                })?;
                let text = std::fs::read(path).map_err(|source| ExportError::Io {
                    path: path.clone(),
                    source,
                })?;
                let plain = !obj_has_normals_or_uvs(&String::from_utf8_lossy(&text));
                let stem = path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let stem: String = stem
                    .chars()
                    .map(|c| {
                        if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                            c
                        } else {
                            '_'
                        }
                    })
                    .collect();
                if loaded.meshes.len() == 1 && plain && !mirror {
                    // Mitsuba reads the file itself and computes its own normals.
                    let file = format!("meshes/object{oi}_{stem}.obj");
                    files.push((file.clone(), text));
                    let material = loaded.meshes[0].material as usize;
                    push(PendingBody::Obj {
                        file,
                        to_world: object.to_world,
                        face_normals: *face_normals,
                        material,
                    });
                } else {
                    for (k, m) in loaded.meshes.iter().enumerate() {
                        let file = format!("meshes/object{oi}_{stem}_{k}.ply");
                        push(ply_shape(&mut files, file, m, m.material as usize));
                    }
                }
            }
        }
    }
    w.used = vec![false; materials.len()];
    // Mitsuba renders the physical reading (the classic model is refused, or
    // read physically under `global_mode`), so it gets the same scaled kd
    // and ks as illum (MODEL.md, "Physical reading of a classic material").
    let (read, warnings) = crate::scene::read_physically(&materials, scene.keep_coefficients);
    w.materials = read;

    for p in &pending {
        let name = comment_safe(&scene.objects[p.object].name);
        let _ = writeln!(shapes_xml, "    <!-- {name} -->");
        match &p.body {
            PendingBody::Canonical {
                kind,
                to_world,
                material,
            } => {
                let _ = writeln!(shapes_xml, "    <shape type=\"{kind}\">");
                let _ = writeln!(
                    shapes_xml,
                    "        <transform name=\"to_world\"><matrix value=\"{}\"/></transform>",
                    fmt_matrix(to_world)
                );
                shapes_xml.push_str(&w.appearance(*material));
            }
            PendingBody::Sphere {
                center,
                radius,
                material,
            } => {
                let _ = writeln!(shapes_xml, "    <shape type=\"sphere\">");
                let _ = writeln!(shapes_xml, "        {}", xyz("center", "point", *center));
                let _ = writeln!(
                    shapes_xml,
                    "        <float name=\"radius\" value=\"{}\"/>",
                    fmt_f(*radius)
                );
                shapes_xml.push_str(&w.appearance(*material));
            }
            PendingBody::Ply {
                file,
                face_normals,
                material,
            } => {
                let _ = writeln!(shapes_xml, "    <shape type=\"ply\">");
                let _ = writeln!(
                    shapes_xml,
                    "        <string name=\"filename\" value=\"{file}\"/>"
                );
                let _ = writeln!(
                    shapes_xml,
                    "        <boolean name=\"face_normals\" value=\"{face_normals}\"/>"
                );
                shapes_xml.push_str(&w.appearance(*material));
            }
            PendingBody::Obj {
                file,
                to_world,
                face_normals,
                material,
            } => {
                let _ = writeln!(shapes_xml, "    <shape type=\"obj\">");
                let _ = writeln!(
                    shapes_xml,
                    "        <string name=\"filename\" value=\"{file}\"/>"
                );
                let _ = writeln!(
                    shapes_xml,
                    "        <boolean name=\"face_normals\" value=\"{face_normals}\"/>"
                );
                let _ = writeln!(
                    shapes_xml,
                    "        <transform name=\"to_world\"><matrix value=\"{}\"/></transform>",
                    fmt_matrix(to_world)
                );
                shapes_xml.push_str(&w.appearance(*material));
            }
        }
        shapes_xml.push_str("    </shape>\n");
    }

    let mut lights_xml = String::new();
    for (i, light) in scene.lights.iter().enumerate() {
        match light {
            Light::Ambient { .. } => {} // dropped (global mode) or refused above
            Light::Point {
                position,
                intensity,
                ..
            } => {
                let _ = writeln!(
                    lights_xml,
                    "    <emitter type=\"point\"> <!-- lights[{i}] -->\n        {}\n        <rgb name=\"intensity\" value=\"{}\"/>\n    </emitter>",
                    xyz("position", "point", *position),
                    fmt_rgb(*intensity)
                );
            }
            Light::Directional {
                direction,
                irradiance,
                ..
            } => {
                let _ = writeln!(
                    lights_xml,
                    "    <emitter type=\"directional\"> <!-- lights[{i}] -->\n        {}\n        <rgb name=\"irradiance\" value=\"{}\"/>\n    </emitter>",
                    xyz("direction", "vector", *direction),
                    fmt_rgb(*irradiance)
                );
            }
            Light::Spot {
                position,
                direction,
                intensity,
                cutoff,
                exponent,
                beam_width,
                ..
            } => {
                match beam_width {
                    Some(beam) if *exponent == 0.0 && beam < cutoff => {
                        // Mitsuba's own spot: the cone along the local +z of a look_at.
                        let target = *position + *direction;
                        let up = any_up(*direction);
                        let _ = writeln!(
                            lights_xml,
                            "    <emitter type=\"spot\"> <!-- lights[{i}] -->\n        <transform name=\"to_world\"><lookat origin=\"{}\" target=\"{}\" up=\"{}\"/></transform>\n        <rgb name=\"intensity\" value=\"{}\"/>\n        <float name=\"cutoff_angle\" value=\"{}\"/>\n        <float name=\"beam_width\" value=\"{}\"/>\n    </emitter>",
                            fmt_rgb(*position),
                            fmt_rgb(target),
                            fmt_rgb(up),
                            fmt_rgb(*intensity),
                            fmt_f(*cutoff),
                            fmt_f(*beam)
                        );
                    }
                    _ => {
                        w.use_plugin(SPOT_PLUGIN);
                        let beam = beam_width
                            .map(|b| {
                                format!(
                                    "\n        <float name=\"beam_width\" value=\"{}\"/>",
                                    fmt_f(b)
                                )
                            })
                            .unwrap_or_default();
                        let _ = writeln!(
                            lights_xml,
                            "    <emitter type=\"{SPOT_PLUGIN}\"> <!-- lights[{i}] -->\n        {}\n        {}\n        <rgb name=\"intensity\" value=\"{}\"/>\n        <float name=\"cutoff_angle\" value=\"{}\"/>\n        <float name=\"exponent\" value=\"{}\"/>{beam}\n    </emitter>",
                            xyz("position", "point", *position),
                            xyz("direction", "vector", *direction),
                            fmt_rgb(*intensity),
                            fmt_f(*cutoff),
                            fmt_f(*exponent)
                        );
                    }
                }
            }
        }
    }

    let r = &scene.render;
    let cam = &scene.camera;
    let fov_axis = format!("{:?}", cam.fov_axis).to_lowercase();
    let mut xml = String::new();
    let _ = writeln!(xml, "<?xml version=\"1.0\" encoding=\"utf-8\"?>");
    let _ = writeln!(
        xml,
        "<!-- Written by `illum export-mitsuba`{} from {}.\n     Needs the Python plugins {} (tests/mitsuba/illum_plugins.py) registered before loading. -->",
        if global_mode {
            " in the global mode's reading"
        } else {
            ""
        },
        comment_safe(&scene.path.display().to_string()),
        if w.plugins.is_empty() {
            "(none)".to_string()
        } else {
            w.plugins.join(", ")
        }
    );
    for d in &dropped {
        let _ = writeln!(
            xml,
            "<!-- dropped (the global mode ignores it): {} -->",
            comment_safe(d)
        );
    }
    let _ = writeln!(xml, "<scene version=\"3.0.0\">");
    for (name, value) in [
        ("width", r.width.to_string()),
        ("height", r.height.to_string()),
        ("spp", r.spp.to_string()),
        ("max_depth", r.max_depth.to_string()),
        ("rr_depth", r.rr_depth.to_string()),
        ("seed", r.seed.to_string()),
    ] {
        let _ = writeln!(xml, "    <default name=\"{name}\" value=\"{value}\"/>");
    }
    xml.push_str(
        "    <integrator type=\"path\">\n        <integer name=\"max_depth\" value=\"$max_depth\"/>\n        <integer name=\"rr_depth\" value=\"$rr_depth\"/>\n        <boolean name=\"hide_emitters\" value=\"false\"/>\n    </integrator>\n",
    );
    let _ = writeln!(xml, "    <sensor type=\"perspective\">");
    let _ = writeln!(
        xml,
        "        <float name=\"fov\" value=\"{}\"/>",
        fmt_f(cam.fov)
    );
    let _ = writeln!(
        xml,
        "        <string name=\"fov_axis\" value=\"{fov_axis}\"/>"
    );
    let _ = writeln!(xml, "        <float name=\"near_clip\" value=\"0.001\"/>");
    let _ = writeln!(xml, "        <float name=\"far_clip\" value=\"10000000\"/>");
    let _ = writeln!(
        xml,
        "        <transform name=\"to_world\"><matrix value=\"{}\"/></transform>",
        fmt_matrix(&cam.to_world)
    );
    xml.push_str(
        "        <sampler type=\"independent\">\n            <integer name=\"sample_count\" value=\"$spp\"/>\n            <integer name=\"seed\" value=\"$seed\"/>\n        </sampler>\n",
    );
    xml.push_str(
        "        <film type=\"hdrfilm\">\n            <integer name=\"width\" value=\"$width\"/>\n            <integer name=\"height\" value=\"$height\"/>\n            <string name=\"pixel_format\" value=\"rgb\"/>\n            <string name=\"component_format\" value=\"float32\"/>\n            <rfilter type=\"box\"/>\n        </film>\n",
    );
    let _ = writeln!(xml, "    </sensor>");
    for (i, used) in w.used.iter().enumerate() {
        if *used {
            xml.push_str(&w.material_xml(i));
        }
    }
    xml.push_str(&shapes_xml);
    xml.push_str(&lights_xml);
    xml.push_str("</scene>\n");
    Ok(Exported {
        xml,
        files,
        plugins: w.plugins,
        dropped,
        warnings,
    })
}

/// Writes `scene` into `dir` (created if absent): `scene.xml` and `meshes/`.
pub fn export_mitsuba(
    scene: &Scene,
    dir: &Path,
    global_mode: bool,
) -> Result<ExportSummary, ExportError> {
    let exported = to_mitsuba(scene, global_mode)?;
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ExportError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    for (name, bytes) in &exported.files {
        let path = dir.join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(io(parent))?;
        }
        std::fs::write(&path, bytes).map_err(io(&path))?;
    }
    let scene_xml = dir.join("scene.xml");
    std::fs::write(&scene_xml, &exported.xml).map_err(io(&scene_xml))?;
    Ok(ExportSummary {
        scene_xml,
        mesh_files: exported.files.iter().map(|(n, _)| n.clone()).collect(),
        plugins: exported.plugins,
        dropped: exported.dropped,
        warnings: exported.warnings,
    })
}

/// `illum export-mitsuba SCENE -o DIR [--global-mode]`: loads, exports and
/// prints what it wrote.
pub fn run_cli(
    scene_path: &Path,
    dir: &Path,
    global_mode: bool,
    keep_coefficients: bool,
) -> Result<(), String> {
    let mut scene = crate::scene::load_scene(scene_path).map_err(|e| e.to_string())?;
    scene.keep_coefficients = keep_coefficients;
    let summary = export_mitsuba(&scene, dir, global_mode).map_err(|e| e.to_string())?;
    for w in &summary.warnings {
        eprintln!("warning: {w}");
    }
    for d in &summary.dropped {
        eprintln!("note: dropped (the global mode ignores it): {d}");
    }
    println!(
        "{} ({} mesh files; plugins: {}) -> {}",
        scene_path.display(),
        summary.mesh_files.len(),
        if summary.plugins.is_empty() {
            "none".to_string()
        } else {
            summary.plugins.join(", ")
        },
        summary.scene_xml.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::parse_scene;

    #[test]
    fn comment_text_never_holds_a_double_dash() {
        assert_eq!(comment_safe("a--b"), "a- -b");
        assert_eq!(comment_safe("a---b"), "a- - -b");
        assert_eq!(comment_safe("wall-"), "wall- ");
        assert_eq!(comment_safe("plain"), "plain");
    }

    fn scene(toml: &str) -> Scene {
        parse_scene(toml, Path::new("test.toml")).expect("scene parses")
    }

    const CAMERA: &str = "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n";

    #[test]
    fn local_only_features_are_refused_by_name() {
        let s = scene(&format!(
            "model = \"classic\"\n[render]\nshading = \"gouraud\"\nshadows = false\n{CAMERA}\
             [[objects]]\nshape = \"sphere\"\n\
             [[lights]]\ntype = \"ambient\"\nintensity = [0.1, 0.1, 0.1]\n\
             [[lights]]\ntype = \"point\"\nposition = [0, 2, 0]\nintensity = [1, 1, 1]\nattenuation = [1, 0, 0]\n"
        ));
        let message = to_mitsuba(&s, false).unwrap_err().to_string();
        for needle in [
            "cannot export to Mitsuba 3",
            "model = \"classic\"",
            "shading = \"gouraud\"",
            "shadows = false",
            "lights[0]: ambient light",
            "lights[1]: attenuation [1.0, 0.0, 0.0]",
        ] {
            assert!(message.contains(needle), "`{needle}` not in: {message}");
        }
        // The global mode ignores all of these but the attenuation.
        let message = to_mitsuba(&s, true).unwrap_err().to_string();
        assert!(message.contains("lights[1]: attenuation"), "{message}");
        assert!(!message.contains("ambient"), "{message}");
        assert!(!message.contains("classic"), "{message}");
    }

    #[test]
    fn global_mode_drops_what_the_global_mode_ignores() {
        let s = scene(&format!(
            "model = \"classic\"\n{CAMERA}[[objects]]\nshape = \"sphere\"\n\
             [[lights]]\ntype = \"ambient\"\nintensity = [0.1, 0.1, 0.1]\n"
        ));
        let e = to_mitsuba(&s, true).unwrap();
        assert_eq!(e.dropped.len(), 2, "{:?}", e.dropped);
        assert!(!e.xml.contains("<emitter"), "{}", e.xml);
        assert!(
            e.xml
                .contains("<!-- dropped (the global mode ignores it): lights[0]: ambient light"),
            "{}",
            e.xml
        );
    }

    /// MODEL.md, "Physical reading of a classic material": Mitsuba gets the
    /// scaled coefficients illum renders with. kd 0.9, ks [0.6, 0.3, 0.1]:
    /// m = 1.5, kd' = 0.59999996 (0.9 is 0.899999976 in f32), ks' = [0.4,
    /// 0.2, 0.06666667] (f32 shortest forms, which Mitsuba reads back exactly).
    #[test]
    fn energy_creating_materials_are_exported_scaled_unless_kept() {
        let toml = format!(
            "{CAMERA}[materials.hot]\nkd = [0.9, 0.9, 0.9]\nks = [0.6, 0.3, 0.1]\nshininess = 8\n\
             [[objects]]\nshape = \"rectangle\"\nmaterial = \"hot\"\n"
        );
        let mut s = scene(&toml);
        let e = to_mitsuba(&s, false).unwrap();
        assert!(
            e.xml.contains(r#"<rgb name="kd" value="0.59999996, 0.59999996, 0.59999996"/><rgb name="ks" value="0.4, 0.2, 0.06666667"/>"#),
            "{}",
            e.xml
        );
        assert_eq!(e.warnings.len(), 1, "{:?}", e.warnings);
        assert!(
            e.warnings[0].contains("scales its kd and ks by 0.6667"),
            "{:?}",
            e.warnings
        );
        s.keep_coefficients = true;
        let e = to_mitsuba(&s, false).unwrap();
        assert!(
            e.xml.contains(
                r#"<rgb name="kd" value="0.9, 0.9, 0.9"/><rgb name="ks" value="0.6, 0.3, 0.1"/>"#
            ),
            "{}",
            e.xml
        );
        assert!(e.warnings[0].contains("may diverge"), "{:?}", e.warnings);
    }

    #[test]
    fn shapes_materials_and_lights_map_to_their_mitsuba_equivalents() {
        let s = scene(&format!(
            "[render]\nwidth = 64\nheight = 32\nspp = 7\nmax_depth = 3\n{CAMERA}fov_axis = \"smaller\"\nfov = 30\n\
             [materials.matte]\nkd = [0.5, 0.25, 0.125]\n\
             [materials.shiny]\nkd = [0.2, 0.2, 0.2]\nks = [0.5, 0.5, 0.5]\nshininess = 20\n\
             [materials.lamp]\nkd = [0, 0, 0]\nemission = [4, 4, 4]\n\
             [[objects]]\nshape = \"rectangle\"\nmaterial = \"matte\"\ntransform = {{ translate = [0, 0, -1] }}\n\
             [[objects]]\nshape = \"sphere\"\ncenter = [0, 1, 0]\nradius = 0.5\nmaterial = \"shiny\"\ntransform = {{ scale = 2 }}\n\
             [[objects]]\nshape = \"disk\"\nmaterial = \"lamp\"\n\
             [[lights]]\ntype = \"spot\"\nposition = [0, 2, 0]\ndirection = [0, -1, 0]\nintensity = [1, 1, 1]\ncutoff = 30\nbeam_width = 20\n\
             [[lights]]\ntype = \"spot\"\nposition = [0, 2, 0]\ndirection = [0, -1, 0]\nintensity = [1, 1, 1]\ncutoff = 30\nexponent = 5\n\
             [[lights]]\ntype = \"directional\"\ndirection = [0, -1, 0]\nirradiance = [2, 2, 2]\n"
        ));
        let e = to_mitsuba(&s, false).unwrap();
        let x = &e.xml;
        for needle in [
            r#"<default name="width" value="64"/>"#,
            r#"<default name="spp" value="7"/>"#,
            r#"<default name="max_depth" value="3"/>"#,
            r#"<string name="fov_axis" value="smaller"/>"#,
            r#"<float name="fov" value="30"/>"#,
            r#"<rfilter type="box"/>"#,
            r#"<integrator type="path">"#,
            r#"<sampler type="independent">"#,
            r#"<bsdf type="twosided" id="mat0"><bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.25, 0.125"/>"#,
            r#"<bsdf type="twosided" id="mat1"><bsdf type="illum_phong"><rgb name="kd" value="0.2, 0.2, 0.2"/><rgb name="ks" value="0.5, 0.5, 0.5"/><float name="shininess" value="20"/>"#,
            r#"<shape type="rectangle">"#,
            r#"<matrix value="1 0 0 0 0 1 0 0 0 0 1 -1 0 0 0 1"/>"#,
            // The sphere in world space: centre scaled by 2, radius 1.
            r#"<point name="center" x="0" y="2" z="0"/>"#,
            r#"<float name="radius" value="1"/>"#,
            r#"<shape type="disk">"#,
            r#"<emitter type="area"><rgb name="radiance" value="4, 4, 4"/></emitter>"#,
            r#"<emitter type="spot">"#,
            r#"<float name="beam_width" value="20"/>"#,
            r#"<emitter type="illum_spot">"#,
            r#"<float name="exponent" value="5"/>"#,
            r#"<emitter type="directional">"#,
            r#"<rgb name="irradiance" value="2, 2, 2"/>"#,
        ] {
            assert!(x.contains(needle), "`{needle}` not in:\n{x}");
        }
        assert_eq!(e.plugins, vec![PHONG_PLUGIN, SPOT_PLUGIN]);
        assert!(e.files.is_empty());
    }

    #[test]
    fn a_spot_without_beam_width_needs_the_plugin_even_at_exponent_zero() {
        let s = scene(&format!(
            "{CAMERA}[[objects]]\nshape = \"sphere\"\n\
             [[lights]]\ntype = \"spot\"\nposition = [0, 2, 0]\ndirection = [0, -1, 0]\nintensity = [1, 1, 1]\n"
        ));
        let e = to_mitsuba(&s, false).unwrap();
        assert!(
            e.xml.contains(r#"<emitter type="illum_spot">"#),
            "{}",
            e.xml
        );
        assert!(!e.xml.contains("beam_width"), "{}", e.xml);
        // The default grey material for an object that names none.
        assert!(
            e.xml
                .contains(r#"<rgb name="reflectance" value="0.5, 0.5, 0.5"/>"#)
        );
    }

    #[test]
    fn meshes_plain_obj_as_is_and_several_materials_split_into_world_space_ply() {
        let dir = std::env::temp_dir().join(format!("illum-export-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // One material, no normals: Mitsuba reads the file and computes the normals.
        std::fs::write(
            dir.join("plain.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n",
        )
        .unwrap();
        // Two MTL materials: split, one PLY each, in world space.
        std::fs::write(
            dir.join("two.mtl"),
            "newmtl a\nKd 0.1 0.2 0.3\nnewmtl b\nKd 0.4 0.5 0.6\nKs 0.2 0.2 0.2\nNs 10\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("two.obj"),
            "mtllib two.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nusemtl a\nf 1 2 3\nusemtl b\nf 2 4 3\n",
        )
        .unwrap();
        let toml = format!(
            "{CAMERA}[materials.m]\nkd = [0.3, 0.3, 0.3]\n\
             [[objects]]\nshape = \"mesh\"\nfile = \"plain.obj\"\nmaterial = \"m\"\ntransform = {{ translate = [0, 0, 2] }}\n\
             [[objects]]\nshape = \"mesh\"\nfile = \"two.obj\"\ntransform = {{ translate = [0, 0, 3] }}\n"
        );
        let s = parse_scene(&toml, &dir.join("scene.toml")).expect("scene parses");
        let summary = export_mitsuba(&s, &dir.join("out"), false).unwrap();
        let xml = std::fs::read_to_string(&summary.scene_xml).unwrap();
        assert!(
            xml.contains(r#"<shape type="obj">"#) && xml.contains("meshes/object0_plain.obj"),
            "{xml}"
        );
        assert!(
            xml.contains(r#"<matrix value="1 0 0 0 0 1 0 0 0 0 1 2 0 0 0 1"/>"#),
            "{xml}"
        );
        assert_eq!(
            std::fs::read(dir.join("out/meshes/object0_plain.obj")).unwrap(),
            std::fs::read(dir.join("plain.obj")).unwrap()
        );
        assert_eq!(summary.mesh_files.len(), 3, "{:?}", summary.mesh_files);
        assert_eq!(xml.matches(r#"<shape type="ply">"#).count(), 2, "{xml}");
        // The MTL materials: diffuse for a, the Phong plugin for b.
        assert!(
            xml.contains(r#"<rgb name="reflectance" value="0.1, 0.2, 0.3"/>"#),
            "{xml}"
        );
        assert!(xml.contains(r#"<rgb name="kd" value="0.4, 0.5, 0.6"/><rgb name="ks" value="0.2, 0.2, 0.2"/><float name="shininess" value="10"/>"#), "{xml}");
        // The PLY is in world space (z = 3) with one triangle.
        let ply = std::fs::read(dir.join("out/meshes/object1_two_0.ply")).unwrap();
        let end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let header = String::from_utf8_lossy(&ply[..end]).into_owned();
        assert!(header.contains("element face 1\n"), "{header}");
        let z = f32::from_le_bytes(ply[end + 8..end + 12].try_into().unwrap());
        assert_eq!(z, 3.0);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn ply_layout() {
        let p = ply(
            &[Vec3::ZERO, Vec3::X, Vec3::Y],
            Some(&[Vec3::Z; 3]),
            &[[0, 1, 2]],
        );
        let header_end = p.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        assert_eq!(p.len() - header_end, 3 * 6 * 4 + 1 + 3 * 4);
        let header = String::from_utf8_lossy(&p[..header_end]);
        assert!(header.contains("element vertex 3\n") && header.contains("property float nz\n"));
    }
}
