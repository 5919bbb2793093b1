//! A scene built for rendering: every object turned into world-space
//! geometry (`geometry.rs`), one BVH over all of it (`bvh.rs`), the lights
//! sorted by kind, and the camera for the chosen resolution. Built once from
//! the plain-data [`Scene`]; the integrators read only this.

use crate::area_light::AreaLight;
use crate::brdf::SurfaceMaterial;
use crate::bvh::Bvh;
use crate::camera::Camera;
use crate::float_error::{barycentric_error, disk_point_error, spawn_origin, sphere_point_error};
use crate::geometry::{Disk, Sphere, TriangleMesh, facing};
use crate::intersect::{Hit, Primitive, Ray};
use crate::light_sampler::LightSampler;
use crate::lights::DeltaLight;
use crate::mesh;
use crate::scene::{Light, Material, Model, Object, Rgb, Scene, Shape, read_physically};
use crate::shapes;
use glam::Vec3;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What the BVH's primitive `i` is in the world's geometry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrimRef {
    Triangle { mesh: u32, tri: u32 },
    Sphere(u32),
    Disk(u32),
}

/// A ray's hit, with what shading needs.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    pub p: Vec3,
    /// Unit geometric normal; its side is the front (area lights emit there).
    pub ng: Vec3,
    /// Unit shading normal (interpolated vertex normal, or `ng`); not flipped.
    pub ns: Vec3,
    pub material: u32,
    pub prim: PrimRef,
    /// Barycentric coordinates of the hit on a triangle (of vertices 1 and 2).
    pub b1: f32,
    pub b2: f32,
    /// A bound on the rounding error of each coordinate of `p`: rays leaving
    /// the surface start at [`spawn_origin`]`(p, p_error, ±ng)`.
    pub p_error: Vec3,
}

#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error("{object}: {source}")]
    Mesh {
        object: String,
        source: mesh::MeshError,
    },
    #[error(
        "{object}: reaches {extent:.3e} from the origin; geometry must lie within ±{MAX_COORDINATE:e}"
    )]
    OutOfRange { object: String, extent: f64 },
}

/// The largest world-space coordinate a primitive may reach. obvhs's BVH
/// builder sums f32 surface-area costs over the tree: the sum is at most
/// (nodes) · (the root box's half area) ≤ 2³¹ · 3·(2C)², which stays below
/// f32::MAX = 2¹²⁸ for C ≤ 2⁴⁶ ≈ 7·10¹³. Past that the costs become infinite
/// and the builder indexes out of bounds (a sphere of radius 2⁶⁴ panicked it).
/// 10¹³ keeps a margin.
pub const MAX_COORDINATE: f64 = 1e13;

/// Where the build spent its time.
#[derive(Clone, Copy, Debug, Default)]
pub struct BuildTimes {
    /// Loading meshes, tessellating and computing normals.
    pub geometry: Duration,
    pub bvh: Duration,
}

/// A scene built for rendering, read-only once built: its fields are
/// private and read through the methods of the same names. What may change
/// from one render to the next (samples, depth, shading, seed, ...) is not
/// here but in the [`render::Settings`](crate::render::Settings) each render
/// takes; what changes the world itself (geometry, materials, lights,
/// resolution) needs a new [`World::build`], or [`World::build_reusing`],
/// which keeps the geometry and its BVH where only the rest changed.
pub struct World {
    scene_path: PathBuf,
    model: Model,
    /// The image's size in pixels, the one the camera was built for.
    width: u32,
    height: u32,
    camera: Camera,
    /// The scene's materials, then the default grey, then those read from
    /// MTL files, prepared for shading.
    materials: Vec<SurfaceMaterial>,
    /// The objects' geometry and its BVH, shared by the worlds built over it.
    geometry: Arc<Geometry>,
    /// Point, spot and directional lights, prepared for shading.
    lights: Vec<DeltaLight>,
    /// The sum of the ambient lights' intensities, Ia.
    ambient: Rgb,
    area_lights: Vec<AreaLight>,
    /// For each primitive, the index of its area light, or `NO_LIGHT`.
    light_of_prim: Vec<u32>,
    /// The global mode's choice of one light per path vertex (`light_sampler.rs`).
    light_sampler: LightSampler,
    /// The geometry's messages (one per mesh), then the physical reading's.
    warnings: Vec<String>,
}

/// What a scene's objects make, whatever the values of its materials and
/// lights: the world-space meshes, spheres and disks, the BVH over them, and
/// the materials the MTL files bring. Several worlds may share one
/// ([`World::build_reusing`]): an edit of lights or materials (the view's)
/// keeps the BVH. It is of a scene ([`Geometry::is_of`]) whose objects are
/// those it was built from and whose materials are as many (the index of
/// the default grey and of the MTL materials follows them). The mesh files
/// are read when it is built, not again.
#[derive(Clone)]
pub struct Geometry {
    /// What it was built from (see [`Geometry::is_of`]).
    objects: Vec<Object>,
    scene_material_count: usize,
    /// The default grey, then the MTL files' materials, as read (before any
    /// physical reading): they follow the scene's own in a world's materials.
    loaded_materials: Vec<Material>,
    meshes: Vec<TriangleMesh>,
    spheres: Vec<Sphere>,
    disks: Vec<Disk>,
    /// The object each mesh, sphere and disk came from (area lights' names).
    mesh_owner: Vec<usize>,
    sphere_owner: Vec<usize>,
    disk_owner: Vec<usize>,
    /// The BVH's primitives, in the order given to its builder.
    prims: Vec<PrimRef>,
    bvh: Bvh,
    /// For each primitive that is a triangle, its unit geometric normal
    /// ([`face_normal`]), computed once here rather than at every hit.
    face_normals: Vec<Vec3>,
    /// Messages from loading (degenerate triangles dropped, ...), one per mesh.
    warnings: Vec<String>,
    times: BuildTimes,
}

pub const NO_LIGHT: u32 = u32::MAX;

impl Geometry {
    /// Loads and tessellates `scene`'s objects and builds the BVH over them.
    fn build(scene: &Scene) -> Result<Geometry, BuildError> {
        let start = Instant::now();
        let mut materials = scene.materials.clone();
        let default_material = materials.len() as u32;
        materials.push(Material::default_grey());

        let mut meshes = Vec::new();
        let mut spheres = Vec::new();
        let mut disks = Vec::new();
        let mut warnings = Vec::new();
        // Which object each mesh/sphere/disk came from, for area-light names.
        let (mut mesh_owner, mut sphere_owner, mut disk_owner) =
            (Vec::new(), Vec::new(), Vec::new());
        for (index, object) in scene.objects.iter().enumerate() {
            let material = object.material.map_or(default_material, |m| m as u32);
            let name = object.name.as_str();
            match &object.shape {
                Shape::Rectangle => meshes.push(shapes::rectangle(object.to_world, material, name)),
                Shape::Cube => meshes.push(shapes::cube(object.to_world, material, name)),
                Shape::Disk => {
                    disks.push(Disk::new(object.to_world, material));
                    disk_owner.push(index);
                }
                Shape::Sphere {
                    center,
                    radius,
                    tessellate: None,
                } => {
                    spheres.push(Sphere::from_object(
                        *center,
                        *radius,
                        object.to_world,
                        material,
                    ));
                    sphere_owner.push(index);
                }
                Shape::Sphere {
                    center,
                    radius,
                    tessellate: Some((rings, segments)),
                } => meshes.push(shapes::tessellated_sphere(
                    *center,
                    *radius,
                    *rings,
                    *segments,
                    object.to_world,
                    material,
                    name,
                )),
                Shape::Mesh { path, face_normals } => {
                    let loaded = mesh::load_obj(
                        path,
                        object.to_world,
                        *face_normals,
                        object.material.map(|m| m as u32),
                        &mut materials,
                    )
                    .map_err(|source| BuildError::Mesh {
                        object: object.name.clone(),
                        source,
                    })?;
                    warnings.extend(loaded.warnings);
                    meshes.extend(loaded.meshes);
                }
            }
            mesh_owner.resize(meshes.len(), index);
        }
        let geometry_time = start.elapsed();

        // Refuse geometry the BVH builder cannot take (see MAX_COORDINATE).
        let name_of = |i: usize| scene.objects[i].name.clone();
        let reach = |lo: Vec3, hi: Vec3| lo.abs().max(hi.abs()).max_element() as f64;
        let out_of_range =
            |object: String, extent: f64| Err(BuildError::OutOfRange { object, extent });
        for (m, mesh) in meshes.iter().enumerate() {
            let extent = mesh
                .positions
                .iter()
                .filter(|p| p.is_finite())
                .map(|p| p.abs().max_element() as f64)
                .fold(0.0, f64::max);
            if extent > MAX_COORDINATE {
                return out_of_range(name_of(mesh_owner[m]), extent);
            }
        }
        for (i, s) in spheres.iter().enumerate() {
            if let Some((lo, hi)) = crate::intersect::primitive_bounds(&Primitive::Sphere {
                center: s.center,
                radius: s.radius,
            }) && reach(lo, hi) > MAX_COORDINATE
            {
                return out_of_range(name_of(sphere_owner[i]), reach(lo, hi));
            }
        }
        for (i, d) in disks.iter().enumerate() {
            if let Some((lo, hi)) = crate::intersect::primitive_bounds(&Primitive::Disk {
                to_local: d.to_local,
            }) && reach(lo, hi) > MAX_COORDINATE
            {
                return out_of_range(name_of(disk_owner[i]), reach(lo, hi));
            }
        }

        // One primitive list for the BVH: every triangle, then every sphere,
        // then every disk (`World::assemble` walks them in this order).
        let mut prims = Vec::new();
        let mut geometry = Vec::new();
        let mut face_normals = Vec::new();
        for (m, mesh) in meshes.iter().enumerate() {
            for tri in 0..mesh.indices.len() {
                prims.push(PrimRef::Triangle {
                    mesh: m as u32,
                    tri: tri as u32,
                });
                let corners = mesh.corners(tri);
                face_normals.push(face_normal(corners));
                geometry.push(Primitive::Triangle(corners));
            }
        }
        for (i, s) in spheres.iter().enumerate() {
            prims.push(PrimRef::Sphere(i as u32));
            geometry.push(Primitive::Sphere {
                center: s.center,
                radius: s.radius,
            });
        }
        for (i, d) in disks.iter().enumerate() {
            prims.push(PrimRef::Disk(i as u32));
            geometry.push(Primitive::Disk {
                to_local: d.to_local,
            });
        }
        let bvh_start = Instant::now();
        let bvh = Bvh::build(&geometry);
        let bvh_time = bvh_start.elapsed();
        drop(geometry);

        Ok(Geometry {
            objects: scene.objects.clone(),
            scene_material_count: scene.materials.len(),
            loaded_materials: materials.split_off(scene.materials.len()),
            meshes,
            spheres,
            disks,
            mesh_owner,
            sphere_owner,
            disk_owner,
            prims,
            bvh,
            face_normals,
            warnings,
            times: BuildTimes {
                geometry: geometry_time,
                bvh: bvh_time,
            },
        })
    }

    /// Whether this is the geometry of `scene`: built from the same objects
    /// (shapes, transforms, mesh files, material indices, names) with as many
    /// scene materials. Lights, the values of materials, the camera, the
    /// image's size and the render settings may differ.
    pub fn is_of(&self, scene: &Scene) -> bool {
        self.scene_material_count == scene.materials.len() && self.objects == scene.objects
    }

    /// The materials the meshes' MTL files bring (named `FILE.mtl:NAME`),
    /// as read, in the order the world appends them; without the default
    /// grey that meshes without a material get.
    pub fn mtl_materials(&self) -> impl Iterator<Item = &Material> {
        let grey = Material::default_grey();
        self.loaded_materials.iter().filter(move |m| **m != grey)
    }
}

impl World {
    /// Builds `scene` for an image of its `[render]` width and height (the
    /// command line overrides them in the `Scene` before this).
    pub fn build(scene: &Scene) -> Result<World, BuildError> {
        World::build_reusing(scene, None)
    }

    /// Builds `scene` over `geometry` (and its BVH, shared, not copied)
    /// where that is `scene`'s ([`Geometry::is_of`]: only lights, material
    /// values, camera or settings differ); otherwise as [`World::build`].
    /// Either way the world renders what `World::build(scene)` renders, bit
    /// for bit. [`World::geometry`] says which geometry it got.
    pub fn build_reusing(
        scene: &Scene,
        geometry: Option<&Arc<Geometry>>,
    ) -> Result<World, BuildError> {
        let geometry = match geometry {
            Some(g) if g.is_of(scene) => g.clone(),
            _ => Arc::new(Geometry::build(scene)?),
        };
        Ok(World::assemble(scene, geometry))
    }

    /// The world of `scene` over its `geometry`: materials, area lights,
    /// delta and ambient lights, the light sampler and the camera.
    fn assemble(scene: &Scene, geometry: Arc<Geometry>) -> World {
        let mut materials = scene.materials.clone();
        // The MTL materials, each as `scene.mtl_materials` gives it where
        // that names it (the view's edits), else as its file gives it.
        materials.extend(geometry.loaded_materials.iter().map(|loaded| {
            scene
                .mtl_materials
                .iter()
                .find(|m| m.name == loaded.name)
                .unwrap_or(loaded)
                .clone()
        }));

        // Each emissive mesh, sphere or disk is an area light, its
        // primitives' `light_of_prim` its index, in the BVH's primitive
        // order (meshes, spheres, disks).
        let mut area_lights = Vec::new();
        let mut light_of_prim = Vec::with_capacity(geometry.prims.len());
        let object_name = |i: usize| scene.objects[i].name.clone();
        for (m, mesh) in geometry.meshes.iter().enumerate() {
            let count = mesh.indices.len();
            let material = &materials[mesh.material as usize];
            let light = material
                .is_emissive()
                .then(|| {
                    let corners = (0..count).map(|t| mesh.corners(t)).collect();
                    AreaLight::from_triangles(
                        object_name(geometry.mesh_owner[m]),
                        material.emission,
                        corners,
                    )
                })
                .flatten();
            let index = push_light(&mut area_lights, light);
            light_of_prim.resize(light_of_prim.len() + count, index);
        }
        for (i, s) in geometry.spheres.iter().enumerate() {
            let material = &materials[s.material as usize];
            let light = material.is_emissive().then(|| {
                AreaLight::from_sphere(object_name(geometry.sphere_owner[i]), material.emission, *s)
            });
            light_of_prim.push(push_light(&mut area_lights, light));
        }
        for (i, d) in geometry.disks.iter().enumerate() {
            let material = &materials[d.material as usize];
            let light = material.is_emissive().then(|| {
                AreaLight::from_disk(object_name(geometry.disk_owner[i]), material.emission, *d)
            });
            light_of_prim.push(push_light(&mut area_lights, light));
        }

        let ambient = scene
            .lights
            .iter()
            .map(|l| {
                if let Light::Ambient { intensity } = l {
                    *intensity
                } else {
                    Rgb::ZERO
                }
            })
            .sum();
        let lights: Vec<DeltaLight> = scene.lights.iter().filter_map(DeltaLight::new).collect();
        let mut warnings = geometry.warnings.clone();
        // MODEL.md, "Physical reading of a classic material": the physical
        // reading scales a material whose kd + ks exceeds 1 (one line each,
        // the default grey and MTL materials included); the classic reading
        // keeps the file's numbers and says nothing.
        if scene.model == Model::Physical {
            let (read, energy_warnings) = read_physically(&materials, scene.keep_coefficients);
            materials = read;
            warnings.extend(energy_warnings);
        }

        World {
            scene_path: scene.path.clone(),
            model: scene.model,
            width: scene.render.width,
            height: scene.render.height,
            camera: Camera::new(&scene.camera, scene.render.width, scene.render.height),
            materials: materials.iter().map(SurfaceMaterial::new).collect(),
            light_sampler: LightSampler::new(
                &lights,
                &area_lights,
                0.5 * geometry.bvh.cwbvh().total_aabb.diagonal().length(),
            ),
            geometry,
            lights,
            ambient,
            area_lights,
            light_of_prim,
            warnings,
        }
    }

    /// The geometry and BVH this world renders (shared with the worlds
    /// built over it by [`World::build_reusing`]).
    pub fn geometry(&self) -> &Arc<Geometry> {
        &self.geometry
    }

    pub fn triangle_count(&self) -> usize {
        self.geometry.meshes.iter().map(|m| m.indices.len()).sum()
    }

    /// The scene file this world was built from.
    pub fn scene_path(&self) -> &std::path::Path {
        &self.scene_path
    }

    /// Which reading of the materials the scene asks for.
    pub fn model(&self) -> Model {
        self.model
    }

    /// The image's width in pixels (the camera's).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// The image's height in pixels (the camera's).
    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The scene's materials, then the default grey, then those read from
    /// MTL files, prepared for shading; a [`SurfacePoint`]'s `material`
    /// indexes them.
    #[inline]
    pub fn materials(&self) -> &[SurfaceMaterial] {
        &self.materials
    }

    pub fn meshes(&self) -> &[TriangleMesh] {
        &self.geometry.meshes
    }

    pub fn spheres(&self) -> &[Sphere] {
        &self.geometry.spheres
    }

    pub fn disks(&self) -> &[Disk] {
        &self.geometry.disks
    }

    /// The BVH's primitives, in the order given to its builder: a hit's
    /// `prim` indexes them.
    #[inline]
    pub fn prims(&self) -> &[PrimRef] {
        &self.geometry.prims
    }

    /// The one BVH over every primitive.
    #[inline]
    pub fn bvh(&self) -> &Bvh {
        &self.geometry.bvh
    }

    /// Point, spot and directional lights, prepared for shading.
    #[inline]
    pub fn lights(&self) -> &[DeltaLight] {
        &self.lights
    }

    /// The sum of the ambient lights' intensities, Ia.
    #[inline]
    pub fn ambient(&self) -> Rgb {
        self.ambient
    }

    /// One per emissive mesh, sphere or disk.
    #[inline]
    pub fn area_lights(&self) -> &[AreaLight] {
        &self.area_lights
    }

    /// For each primitive, the index of its area light in
    /// [`area_lights`](World::area_lights), or [`NO_LIGHT`].
    #[inline]
    pub fn light_of_prim(&self) -> &[u32] {
        &self.light_of_prim
    }

    /// The global mode's choice of one light per path vertex (`light_sampler.rs`).
    #[inline]
    pub fn light_sampler(&self) -> &LightSampler {
        &self.light_sampler
    }

    /// Messages from loading (degenerate triangles dropped, ...), one per
    /// mesh, then those of the physical reading (a material scaled).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// Where the build of its geometry spent its time (the first world's,
    /// for worlds sharing one).
    pub fn times(&self) -> BuildTimes {
        self.geometry.times
    }

    /// Runs the SIMD code at `width` as far as the CPU allows
    /// ([`Bvh::set_width`]: the BVH's traversal, and the local mode's
    /// 8-point shading, which follows it); returns the width that now runs.
    /// The image does not change (every width is bit-identical); for tests
    /// and benchmarks that compare them. A world is built at
    /// [`Width::chosen`](crate::cpu::Width::chosen).
    pub fn set_width(&mut self, width: crate::cpu::Width) -> crate::cpu::Width {
        Arc::make_mut(&mut self.geometry).bvh.set_width(width)
    }

    /// The unit geometric normal of primitive `prim`, a triangle
    /// ([`face_normal`], computed at build).
    #[inline]
    pub(crate) fn face_normal_of(&self, prim: u32) -> Vec3 {
        self.geometry.face_normals[prim as usize]
    }

    /// The hit's position, normals and material. (Always inlined, as are
    /// `spawn_origin`, `mutual_ray` and `AreaLight::sample_from`: out of
    /// line, LLVM passes their points and rays through memory, once per
    /// path vertex.)
    #[inline(always)]
    pub fn surface_point(&self, ray: &Ray, hit: &Hit) -> SurfacePoint {
        let prim = self.geometry.prims[hit.prim as usize];
        match prim {
            PrimRef::Triangle { mesh, tri } => {
                let m = &self.geometry.meshes[mesh as usize];
                let [a, b, c] = m.corners(tri as usize);
                let (b1, b2) = (hit.b1, hit.b2);
                let b0 = 1.0 - b1 - b2;
                // The point from its barycentrics, not o + t·d: exact on the
                // triangle's plane up to rounding (Wächter and Binder 2019).
                let p = a * b0 + b * b1 + c * b2;
                let ng = self.face_normal_of(hit.prim);
                let ns = match &m.normals {
                    Some(normals) => {
                        let [i, j, k] = m.indices[tri as usize];
                        let n = normals[i as usize] * b0
                            + normals[j as usize] * b1
                            + normals[k as usize] * b2;
                        let len = n.length();
                        if len > 0.0 && len.is_finite() {
                            n / len
                        } else {
                            ng
                        }
                    }
                    None => ng,
                };
                let p_error = barycentric_error(a, b, c, b0, b1, b2);
                SurfacePoint {
                    p,
                    ng,
                    ns,
                    material: m.material,
                    prim,
                    b1,
                    b2,
                    p_error,
                }
            }
            PrimRef::Sphere(i) => {
                let s = &self.geometry.spheres[i as usize];
                let on_ray = ray.origin + ray.dir * hit.t;
                // Divided by the radius first: the squared length of p − c
                // under- or overflows f32 on spheres of radius below ~1e-19 or
                // above ~1e19, and normalize() then gives 0 or NaN.
                let n = ((on_ray - s.center) / s.radius).normalize();
                // Re-project onto the sphere to remove the error of t.
                let p_error = sphere_point_error(s.center, s.radius);
                SurfacePoint {
                    p: s.center + s.radius * n,
                    ng: n,
                    ns: n,
                    material: s.material,
                    prim,
                    b1: 0.0,
                    b2: 0.0,
                    p_error,
                }
            }
            PrimRef::Disk(i) => {
                let d = &self.geometry.disks[i as usize];
                // o + t·d is off the plane by the error of t times |d|, which
                // grows with the distance from the ray's origin: project onto
                // the plane through the centre c (in f64), which leaves the
                // error of the stored normal (a few u times |p − c|) and the
                // final rounding.
                let c = d.to_world.w_axis.truncate();
                let n = d.normal.as_dvec3();
                let q = (ray.origin + ray.dir * hit.t).as_dvec3();
                let p = (q - n * (q - c.as_dvec3()).dot(n)).as_vec3();
                let p_error = disk_point_error(p, c);
                SurfacePoint {
                    p,
                    ng: d.normal,
                    ns: d.normal,
                    material: d.material,
                    prim,
                    b1: 0.0,
                    b2: 0.0,
                    p_error,
                }
            }
        }
    }
}

/// Appends `light`, if any, to `lights`: the index it gets there, or
/// [`NO_LIGHT`] (what `light_of_prim` holds for its primitives).
fn push_light(lights: &mut Vec<AreaLight>, light: Option<AreaLight>) -> u32 {
    match light {
        Some(light) => {
            lights.push(light);
            (lights.len() - 1) as u32
        }
        None => NO_LIGHT,
    }
}

/// The unit geometric normal of the triangle (a, b, c), (b − a) × (c − a)
/// normalised in f64: its squared length underflows f32 for triangles with
/// edges below ~1e-10 (2⁻³⁵).
pub(crate) fn face_normal([a, b, c]: [Vec3; 3]) -> Vec3 {
    (b - a).cross(c - a).as_dvec3().normalize().as_vec3()
}

/// Which side of a surface a shadow ray starts on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SpawnSide {
    /// The side the ray leaves into (Mitsuba's `spawn_ray`: the geometric
    /// normal flipped toward the ray's direction). For points on a surface.
    TowardRay,
    /// Always this side (a unit normal). For a Gouraud vertex, which several
    /// faces share: it is shaded from the viewer's side of the face being
    /// drawn, so its shadow rays start there too; starting on the light's
    /// side would put the origin inside a closed mesh wherever the face
    /// turns away from the light but the vertex normal does not.
    Fixed(Vec3),
}

impl SpawnSide {
    #[inline]
    fn normal(self, ng: Vec3, dir: Vec3) -> Vec3 {
        match self {
            SpawnSide::TowardRay => facing(ng, dir),
            SpawnSide::Fixed(n) => n,
        }
    }
}

/// The shadow ray from surface point `p` (coordinates within `p_error` of
/// the surface, geometric normal `ng`) toward the light in direction `dir`
/// (unit) at `distance` (∞ for a directional light): from [`spawn_origin`]
/// on `side`, ending at the light (an occluder must lie strictly before it).
#[inline]
pub fn shadow_ray(
    p: Vec3,
    p_error: Vec3,
    ng: Vec3,
    side: SpawnSide,
    dir: Vec3,
    distance: f32,
) -> Ray {
    let origin = spawn_origin(p, p_error, side.normal(ng, dir));
    let tmax = if distance.is_finite() {
        (p + dir * distance - origin).length()
    } else {
        f32::INFINITY
    };
    Ray { origin, dir, tmax }
}

/// The ray between surface points `p` (normal `ng`, error bound `p_error`,
/// leaving on `side`) and `q` (normal `nq`, error bound `q_error`, on a
/// light), both ends offset off their surfaces toward each other; `None`
/// where the two offset ends coincide (or are not finite): no ray, and no
/// light seen.
#[inline(always)]
pub fn mutual_ray(
    p: Vec3,
    p_error: Vec3,
    ng: Vec3,
    side: SpawnSide,
    q: Vec3,
    q_error: Vec3,
    nq: Vec3,
) -> Option<Ray> {
    let d = q - p;
    let origin = spawn_origin(p, p_error, side.normal(ng, d));
    let target = spawn_origin(q, q_error, facing(nq, -d));
    let to_target = target - origin;
    let tmax = to_target.length();
    (tmax > 0.0 && tmax.is_finite()).then(|| Ray {
        origin,
        dir: to_target / tmax,
        tmax,
    })
}

/// Shadow rays: MODEL.md's visibility V. Each is spawned from a point offset
/// along the geometric normal toward the side it leaves ([`spawn_origin`],
/// from the error bound of the point), so no fixed epsilon and no dependence
/// on the scene's scale; an occluder must lie strictly between the two ends.
impl World {
    /// Whether the light in direction `dir` (unit) at `distance` (∞ for a
    /// directional light) is seen from surface point `p` (coordinates within
    /// `p_error` of the surface) with geometric normal `ng`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn shadow_ray_visibility(
        &self,
        p: Vec3,
        p_error: Vec3,
        ng: Vec3,
        side: SpawnSide,
        dir: Vec3,
        distance: f32,
        rays: &mut u64,
    ) -> bool {
        *rays += 1;
        !self
            .geometry
            .bvh
            .occluded(&shadow_ray(p, p_error, ng, side, dir, distance))
    }

    /// Whether the surface points `p` (normal `ng`, error bound `p_error`) and
    /// `q` (normal `nq`, error bound `q_error`, on a light) see each other.
    /// Both ends are offset off their surfaces toward each other, so neither
    /// surface occludes the ray.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn mutual_visibility(
        &self,
        p: Vec3,
        p_error: Vec3,
        ng: Vec3,
        side: SpawnSide,
        q: Vec3,
        q_error: Vec3,
        nq: Vec3,
        rays: &mut u64,
    ) -> bool {
        *rays += 1;
        mutual_ray(p, p_error, ng, side, q, q_error, nq)
            .is_some_and(|ray| !self.geometry.bvh.occluded(&ray))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Mode, Settings, render};
    use crate::scene::parse_scene;
    use std::path::Path;

    /// A sphere and a floor under a point light, an emitting disk, ambient.
    const SCENE: &str = r#"
[render]
width = 16
height = 12
spp = 2
max_depth = 3
[camera]
eye = [0, 1, 4]
target = [0, 0, 0]
[materials.shiny]
kd = [0.4, 0.3, 0.2]
ks = 0.3
shininess = 20
[materials.lamp]
kd = 0
emission = 2
[[objects]]
shape = "sphere"
material = "shiny"
[[objects]]
shape = "rectangle"
transform = { scale = 3, rotate = { axis = [1, 0, 0], angle = -90 }, translate = [0, -1, 0] }
[[objects]]
shape = "disk"
material = "lamp"
transform = { scale = 0.5, rotate = { axis = [1, 0, 0], angle = 90 }, translate = [0, 2, 0] }
[[lights]]
type = "point"
position = [1, 2, 2]
intensity = 5
[[lights]]
type = "ambient"
intensity = 0.1
"#;

    fn scene(text: &str) -> Scene {
        parse_scene(text, Path::new("world-test.toml")).unwrap()
    }

    fn bits(world: &World, scene: &Scene, mode: Mode) -> Vec<u32> {
        let image = render(world, &Settings::of(&scene.render), mode, &|| {}).image;
        image
            .pixels
            .iter()
            .flat_map(|p| p.to_array().map(f32::to_bits))
            .collect()
    }

    /// An edit of lights and material values (an emitter's emission
    /// included, which changes the area lights) and of the model keeps the
    /// geometry, shared, and the world renders what a fresh build renders,
    /// bit for bit, in both modes; moving an object or adding a material
    /// builds the geometry anew.
    #[test]
    fn a_world_over_the_same_geometry_renders_as_a_fresh_build() {
        let first = scene(SCENE);
        let world = World::build(&first).unwrap();
        let edited = scene(
            &SCENE
                .replace("position = [1, 2, 2]", "position = [-1, 1.5, 2]")
                .replace("emission = 2", "emission = [4, 1, 0.5]")
                .replace("shininess = 20", "shininess = 3\nka = 0.2")
                .replace("[render]", "model = \"classic\"\n[render]"),
        );
        let reused = World::build_reusing(&edited, Some(world.geometry())).unwrap();
        assert!(Arc::ptr_eq(reused.geometry(), world.geometry()));
        let fresh = World::build(&edited).unwrap();
        assert!(!Arc::ptr_eq(fresh.geometry(), world.geometry()));
        for mode in [Mode::Local, Mode::Global] {
            assert_eq!(
                bits(&reused, &edited, mode),
                bits(&fresh, &edited, mode),
                "{mode:?}"
            );
            assert_ne!(
                bits(&reused, &edited, mode),
                bits(&world, &first, mode),
                "the edit changes the image ({mode:?})"
            );
        }

        let moved = scene(&SCENE.replace("translate = [0, 2, 0]", "translate = [0, 1.8, 0]"));
        assert!(!world.geometry().is_of(&moved));
        let rebuilt = World::build_reusing(&moved, Some(world.geometry())).unwrap();
        assert!(!Arc::ptr_eq(rebuilt.geometry(), world.geometry()));
        let more = scene(&format!("{SCENE}\n[materials.spare]\nkd = 0.1\n"));
        assert!(!world.geometry().is_of(&more));
    }
}
