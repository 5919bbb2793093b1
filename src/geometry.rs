//! World-space geometry, as the renderer sees it after a scene is built:
//! triangle meshes (rectangles, cubes, tessellated spheres and OBJ files all
//! become these), analytic spheres and analytic disks.

use glam::{DVec3, Mat4, Vec3};

/// `n` flipped, if need be, to the side of `d`: `n` where n·d ≥ 0, else −n.
/// Every surface reflects on both sides (MODEL.md, Notation), so shading
/// normals face the viewer and ray offsets the side a ray leaves into.
#[inline]
pub fn facing(n: Vec3, d: Vec3) -> Vec3 {
    if n.dot(d) >= 0.0 { n } else { -n }
}

/// A triangle mesh in world space with one material.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriangleMesh {
    /// For messages: the object's name (and the OBJ's group / material).
    pub name: String,
    pub positions: Vec<Vec3>,
    /// Per-vertex unit shading normals (same length as `positions`), or `None`
    /// when the mesh is shaded with its face normals (`face_normals = true`,
    /// rectangles, cubes).
    pub normals: Option<Vec<Vec3>>,
    pub indices: Vec<[u32; 3]>,
    /// Index into the scene's material table.
    pub material: u32,
}

impl TriangleMesh {
    /// The three corners of triangle `tri`.
    #[inline]
    pub fn corners(&self, tri: usize) -> [Vec3; 3] {
        let [a, b, c] = self.indices[tri];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }
}

/// An analytic sphere in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sphere {
    pub center: Vec3,
    pub radius: f32,
    pub material: u32,
}

impl Sphere {
    /// The sphere of `center` and `radius` in its object's frame, in world
    /// space. `to_world` is a similarity (checked on loading): the centre
    /// moves, the radius scales.
    pub fn from_object(center: Vec3, radius: f32, to_world: Mat4, material: u32) -> Sphere {
        let scale = to_world.transform_vector3(Vec3::X).length();
        Sphere {
            center: to_world.transform_point3(center),
            radius: radius * scale,
            material,
        }
    }
}

/// An analytic disk: the unit disk in the local z = 0 plane, mapped by
/// `to_world` (any invertible affine map, so in world space an ellipse).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disk {
    pub to_world: Mat4,
    pub to_local: Mat4,
    /// Unit geometric normal in world space (the local +z, through the inverse transpose).
    pub normal: Vec3,
    /// World-space area: π·|to_world·x̂ × to_world·ŷ|.
    pub area: f32,
    pub material: u32,
}

impl Disk {
    /// In f64: in f32 the inverse's determinant and the normal's squared
    /// length under- or overflow for disks smaller than ~1e-13 or larger than
    /// ~1e13 (a scale of 2^±66 gave a zero normal and an infinite inverse).
    pub fn new(to_world: Mat4, material: u32) -> Disk {
        let m = to_world.as_dmat4();
        let inverse = m.inverse();
        let to_local = inverse.as_mat4();
        let normal = inverse
            .transpose()
            .transform_vector3(DVec3::Z)
            .normalize()
            .as_vec3();
        let ex = m.transform_vector3(DVec3::X);
        let ey = m.transform_vector3(DVec3::Y);
        Disk {
            to_world,
            to_local,
            normal,
            area: (std::f64::consts::PI * ex.cross(ey).length()) as f32,
            material,
        }
    }
}
