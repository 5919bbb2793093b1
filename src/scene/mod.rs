//! The scene as plain data: what a scene file means, with every default filled
//! in and every direction normalised. Rendering starts from [`Scene`] and never
//! sees TOML; `file.rs` is the one place that reads scene files
//! (`../shared/SCENE_FORMAT.md`), `presets.rs` holds the built-in materials.
//!
//! Units and conventions are those of `../shared/MODEL.md`: colours are linear
//! RGB, angles here are in degrees as in the file, matrices are Mitsuba's
//! `to_world` (column vectors, `p_world = to_world * p_local`).

pub mod file;
pub mod presets;

use glam::{Mat4, Vec3};
use std::path::PathBuf;

pub use file::{SceneError, load_scene, parse_scene};

/// Linear RGB, one coefficient per channel (the lecture's nine coefficients).
pub type Rgb = Vec3;

/// Which reading of the Phong coefficients the local mode uses (MODEL.md, Materials).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Model {
    /// Normalised modified Phong BRDF (Lafortune and Willems 1994). The default.
    #[default]
    Physical,
    /// The lecture's formula as OpenGL's fixed pipeline computes it.
    Classic,
}

/// How the local model is evaluated across a triangle (MODEL.md, Shading).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Shading {
    /// The unlit colour kd.
    None,
    /// One evaluation per triangle, at its centroid, with the face normal.
    Flat,
    /// The model at the three vertices, colours interpolated.
    Gouraud,
    /// Normals interpolated, the model evaluated at the hit. The default.
    #[default]
    Phong,
}

/// `[render]`: every field can be overridden on the command line.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    /// Mitsuba's convention: 1 = emitters only, 2 = direct light, -1 = no limit.
    pub max_depth: i32,
    pub rr_depth: u32,
    pub shading: Shading,
    pub shadows: bool,
    /// Shadow rays per area light per sample (local mode).
    pub light_samples: u32,
    pub seed: u64,
    /// Where the samples' random numbers come from. Not a scene-file field
    /// (SCENE_FORMAT.md has none): the command line's `--sampler`.
    pub sampler: crate::sampler::SamplerKind,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            width: 512,
            height: 512,
            spp: 16,
            max_depth: 8,
            rr_depth: 5,
            shading: Shading::Phong,
            shadows: true,
            light_samples: 1,
            seed: 0,
            sampler: crate::sampler::SamplerKind::Independent,
        }
    }
}

/// Along which image axis `fov` is measured (Mitsuba's `fov_axis`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FovAxis {
    #[default]
    X,
    Y,
    Smaller,
    Larger,
}

/// A pinhole camera. `to_world` is Mitsuba's: the camera looks down its local
/// +z, local +y is up, local +x points to the image's left. A `look_at` in the
/// file is turned into this matrix exactly as Mitsuba's `Transform4f::look_at`.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub to_world: Mat4,
    /// Full field of view in degrees along `fov_axis`, in (0, 180).
    pub fov: f32,
    pub fov_axis: FovAxis,
}

/// A material (MODEL.md, Materials). All colours are ≥ 0.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// The table key in the file (`[materials.NAME]`), or `file.mtl:NAME` for
    /// materials read from an OBJ's MTL, or `default`.
    pub name: String,
    pub ka: Rgb,
    pub kd: Rgb,
    pub ks: Rgb,
    /// α ≥ 0, the lecture's exponent.
    pub shininess: f32,
    /// Radiance leaving the front side; > 0 makes the object an area light.
    pub emission: Rgb,
}

impl Material {
    /// The grey diffuse material an object gets when it names none.
    pub fn default_grey() -> Material {
        Material {
            name: "default".into(),
            ka: Vec3::splat(0.5),
            kd: Vec3::splat(0.5),
            ks: Vec3::ZERO,
            shininess: 1.0,
            emission: Vec3::ZERO,
        }
    }

    pub fn is_emissive(&self) -> bool {
        self.emission.max_element() > 0.0
    }
}

/// What an object is, in its local frame (before `Object::to_world`).
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// The square [-1, 1]² in the plane z = 0, normal +z (Mitsuba's `rectangle`).
    Rectangle,
    /// The unit disk in the plane z = 0, normal +z (Mitsuba's `disk`).
    Disk,
    /// [-1, 1]³ (Mitsuba's `cube`).
    Cube,
    /// A sphere; analytic unless `tessellate = [rings, segments]` is given.
    /// `to_world` of a sphere is a similarity (uniform scale), checked on loading.
    Sphere {
        center: Vec3,
        radius: f32,
        tessellate: Option<(u32, u32)>,
    },
    /// A Wavefront OBJ file; `path` is resolved against the scene file's folder
    /// and was checked to exist when the scene was loaded.
    Mesh { path: PathBuf, face_normals: bool },
}

/// One `[[objects]]` entry.
#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    /// `name` from the file, or `objects[i]` when absent; used in messages.
    pub name: String,
    pub shape: Shape,
    /// Index into `Scene::materials`. `None`: a mesh uses its MTL materials
    /// (grey where it has none); any other shape uses `Material::default_grey`.
    pub material: Option<usize>,
    pub to_world: Mat4,
}

/// One `[[lights]]` entry (MODEL.md, Lights). Directions are unit vectors.
/// `diffuse`/`specular` are the classic model's separate I_d and I_s
/// (MODEL.md: "a light's I_d and I_s default to its one colour"); the physical
/// model uses `intensity`/`irradiance` alone.
#[derive(Clone, Debug, PartialEq)]
pub enum Light {
    Ambient {
        intensity: Rgb,
    },
    Point {
        position: Vec3,
        intensity: Rgb,
        /// [a, b, c]: A = 1/(a + b·d + c·d²).
        attenuation: [f32; 3],
        diffuse: Option<Rgb>,
        specular: Option<Rgb>,
    },
    Spot {
        position: Vec3,
        /// The cone's axis, unit length (from `direction`, or `target - position`).
        direction: Vec3,
        intensity: Rgb,
        attenuation: [f32; 3],
        /// Half-angle of the cone in degrees, in (0, 180]. Default 20.
        cutoff: f32,
        exponent: f32,
        /// Degrees, ≤ cutoff; with it the edge ramps linearly to zero at cutoff.
        beam_width: Option<f32>,
        diffuse: Option<Rgb>,
        specular: Option<Rgb>,
    },
    Directional {
        /// Where the light travels, unit length.
        direction: Vec3,
        irradiance: Rgb,
        diffuse: Option<Rgb>,
        specular: Option<Rgb>,
    },
}

/// A whole scene file.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The file it came from (for messages and relative paths).
    pub path: PathBuf,
    pub model: Model,
    pub render: RenderSettings,
    pub camera: Camera,
    /// Every `[materials.*]` table, in file order (presets resolved).
    pub materials: Vec<Material>,
    pub objects: Vec<Object>,
    pub lights: Vec<Light>,
}
