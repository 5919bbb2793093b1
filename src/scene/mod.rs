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
    /// (SCENE_FORMAT.md has none): the command line's `--sampler`, else
    /// [`SamplerKind::default`](crate::sampler::SamplerKind), Sobol.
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
            sampler: crate::sampler::SamplerKind::default(),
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

    /// MODEL.md, "Physical reading of a classic material": m = max over
    /// channels of kd + ks, where it exceeds 1 (the coefficients create
    /// energy when read physically); `None` where they do not. The test is
    /// on the f32 sums (0.6 + 0.4 is 1 there, as in the file's decimals,
    /// though their f32 values add to 1 + 1.5e-8 in f64); m itself is
    /// summed in f64, so that kd + ks near f32::MAX does not overflow.
    pub fn energy_excess(&self) -> Option<f64> {
        if (self.kd + self.ks).max_element() <= 1.0 {
            return None;
        }
        let sum = |c: usize| f64::from(self.kd[c]) + f64::from(self.ks[c]);
        Some(sum(0).max(sum(1)).max(sum(2)))
    }

    /// The coefficients the physical reading uses (MODEL.md, "Physical
    /// reading of a classic material"): kd/m and ks/m where
    /// m = [`energy_excess`](Self::energy_excess) > 1, one factor for both so
    /// that the hue and the diffuse/specular balance stay; the material as
    /// it is otherwise. ka (the local model's ambient coefficient, which the
    /// global mode drops), α and Le keep the file's values: the rule names
    /// kd and ks only.
    pub fn physical_reading(&self) -> Material {
        let Some(m) = self.energy_excess() else {
            return self.clone();
        };
        let scaled = |c: Rgb| c.as_dvec3() / m;
        Material {
            kd: scaled(self.kd).as_vec3(),
            ks: scaled(self.ks).as_vec3(),
            ..self.clone()
        }
    }

    /// The warning line for a material whose coefficients create energy in
    /// the physical reading (`None` for one that does not): the factor it is
    /// scaled by, or, with `keep_coefficients`, that it is kept and what
    /// follows.
    pub fn energy_warning(&self, keep_coefficients: bool) -> Option<String> {
        let m = self.energy_excess()?;
        Some(if keep_coefficients {
            format!(
                "material `{}` has kd + ks = {} > 1 in a channel, kept as the file gives it (--keep-coefficients): it reflects more light than it receives, and the global image may diverge",
                self.name,
                readable(m)
            )
        } else {
            format!(
                "material `{}` has kd + ks = {} > 1 in a channel: the physical reading scales its kd and ks by {} (MODEL.md; --keep-coefficients keeps the file's numbers)",
                self.name,
                readable(m),
                readable(1.0 / m)
            )
        })
    }
}

/// A material table as the physical reading uses it (MODEL.md, "Physical
/// reading of a classic material"): each material's
/// [`Material::physical_reading`], or the file's numbers with
/// `keep_coefficients`; and one [`Material::energy_warning`] line per
/// material whose kd + ks exceeds 1. The one place `World::build` and the
/// Mitsuba export apply the rule.
pub fn read_physically(
    materials: &[Material],
    keep_coefficients: bool,
) -> (Vec<Material>, Vec<String>) {
    let read = materials
        .iter()
        .map(|m| {
            if keep_coefficients {
                m.clone()
            } else {
                m.physical_reading()
            }
        })
        .collect();
    let warnings = materials
        .iter()
        .filter_map(|m| m.energy_warning(keep_coefficients))
        .collect();
    (read, warnings)
}

/// Four decimals for the usual magnitudes, four significant digits in
/// scientific notation beyond them (a factor of 5e-21 is not "0.0000").
fn readable(x: f64) -> String {
    if (1e-2..1e4).contains(&x) {
        format!("{x:.4}")
    } else {
        format!("{x:.3e}")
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
    /// Read the coefficients physically as the file gives them, even where
    /// kd + ks > 1 ([`Material::physical_reading`] is not applied). Not a
    /// scene-file field: the command line's `--keep-coefficients` (MODEL.md:
    /// "A command-line flag keeps the file's numbers").
    pub keep_coefficients: bool,
    /// Not a scene-file field either: new values for materials that the
    /// meshes' MTL files bring (`illum view`'s edits), each replacing the MTL
    /// material of its name (`FILE.mtl:NAME`, [`crate::mesh`]) wherever the
    /// meshes use it. Empty: the MTL files' own values.
    pub mtl_materials: Vec<Material>,
    pub render: RenderSettings,
    pub camera: Camera,
    /// Every `[materials.*]` table, in file order (presets resolved).
    pub materials: Vec<Material>,
    pub objects: Vec<Object>,
    pub lights: Vec<Light>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lecture's brass: kd + ks in red = 0.780392 + 0.992157 = 1.772549,
    /// so the physical reading divides kd and ks by 1.772549 (×0.564158):
    /// kd' = [0.440265, 0.320796, 0.064159], ks' = [0.559735, 0.530973,
    /// 0.455752] (by hand), whose red sum is 1; ka, α and Le stay.
    #[test]
    fn the_physical_reading_scales_brass_by_one_factor() {
        let brass = presets::preset("brass").unwrap();
        let m = brass.energy_excess().expect("brass creates energy");
        assert!((m - 1.772549).abs() < 1e-6, "{m}");
        let p = brass.physical_reading();
        let close = |a: Rgb, b: [f32; 3]| (0..3).all(|i| (a[i] - b[i]).abs() < 2e-6);
        assert!(close(p.kd, [0.440265, 0.320796, 0.064159]), "{}", p.kd);
        assert!(close(p.ks, [0.559735, 0.530973, 0.455752]), "{}", p.ks);
        assert!(((p.kd + p.ks).max_element() - 1.0).abs() < 1e-6);
        assert_eq!(
            (p.ka, p.shininess, p.emission),
            (brass.ka, brass.shininess, brass.emission)
        );
        assert_eq!(
            brass.energy_warning(false).unwrap(),
            "material `brass` has kd + ks = 1.7725 > 1 in a channel: the physical reading scales its kd and ks by 0.5642 (MODEL.md; --keep-coefficients keeps the file's numbers)"
        );
        assert_eq!(
            brass.energy_warning(true).unwrap(),
            "material `brass` has kd + ks = 1.7725 > 1 in a channel, kept as the file gives it (--keep-coefficients): it reflects more light than it receives, and the global image may diverge"
        );
    }

    /// kd + ks ≤ 1 (in the f32 sums, as the file's decimals say) is left alone.
    #[test]
    fn materials_that_conserve_energy_are_unchanged() {
        let mut m = Material::default_grey();
        m.kd = Vec3::splat(0.6);
        m.ks = Vec3::splat(0.4);
        assert_eq!(m.energy_excess(), None);
        assert_eq!(m.physical_reading(), m);
        assert_eq!(m.energy_warning(false), None);
        // The lecture's black plastic: kd + ks = 0.01 + 0.50 (its polished
        // silver, 0.2775 + 0.773911 = 1.051, is scaled).
        let plastic = presets::preset("black_plastic").unwrap();
        assert_eq!(plastic.physical_reading(), plastic);
        assert!(
            presets::preset("polished_silver")
                .unwrap()
                .energy_excess()
                .is_some()
        );
    }
}
