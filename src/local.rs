//! The local illumination model (MODEL.md, "Local and global modes"): for
//! each camera ray the nearest hit, then emission, ambient, and one
//! shadow-ray-tested term per light, several samples per area light. No light
//! travels between surfaces.
//!
//! L = Le + ka·Ia + Σ_lights A·S·V·[reflected light]
//!
//! with the reflected light of the physical or classic reading (`brdf.rs`).
//! Shading modes (MODEL.md, "Shading across a triangle"):
//! - `none`: the unlit colour kd (plus Le, so lamps still show);
//! - `flat`: the model once per triangle, at its centroid with the face
//!   normal (v toward the eye from the centroid; shadow rays from the centroid);
//! - `gouraud`: the model at the three vertices (vertex normal, v toward the
//!   eye, shadow rays from each vertex), interpolated with the barycentrics;
//! - `phong`: normals interpolated, the model at the hit.
//!
//! Analytic spheres and disks have no vertices or faces: `flat` and
//! `gouraud` shade them as `phong` (MODEL.md: tessellate a sphere to see
//! flat or Gouraud shading).

use crate::brdf;
use crate::brdf::SurfaceMaterial;
use crate::geometry::facing;
use crate::intersect::Ray;
use crate::lights::sample_light;
use crate::sampler::Sampler;
use crate::scene::{Model, Rgb, Shading};
use crate::world::{PrimRef, SpawnSide, World, barycentric_error};
use glam::Vec3;

/// The radiance the local model sends back along `ray`; `rays` counts the
/// rays cast (this camera ray included).
pub fn local_radiance(world: &World, ray: &Ray, sampler: &mut Sampler, rays: &mut u64) -> Rgb {
    *rays += 1;
    let Some(hit) = world.bvh.closest_hit(ray) else {
        return Rgb::ZERO; // no environment: black, as Mitsuba without an envmap
    };
    let sp = world.surface_point(ray, &hit);
    let m = &world.materials[sp.material as usize];
    // Le leaves the front side only (Mitsuba's `area`).
    let emitted = if sp.ng.dot(ray.dir) < 0.0 {
        m.emission
    } else {
        Rgb::ZERO
    };
    let eye = world.camera.eye;

    let triangle = match sp.prim {
        PrimRef::Triangle { mesh, tri } => Some((&world.meshes[mesh as usize], tri as usize)),
        _ => None,
    };
    let reflected = match (world.settings.shading, triangle) {
        (Shading::None, _) => m.kd,
        (Shading::Flat, Some((mesh, tri))) => {
            let [a, b, c] = mesh.corners(tri);
            let third = 1.0 / 3.0;
            let centroid = a * third + b * third + c * third;
            let error = barycentric_error(a, b, c, third, third, third);
            let v = (eye - centroid).normalize();
            shade_point(
                world,
                m,
                centroid,
                error,
                sp.ng,
                SpawnSide::TowardRay,
                sp.ng,
                v,
                sampler,
                rays,
            )
        }
        (Shading::Gouraud, Some((mesh, tri))) => {
            let corners = mesh.corners(tri);
            let [i, j, k] = mesh.indices[tri];
            let weights = [1.0 - sp.b1 - sp.b2, sp.b1, sp.b2];
            let mut sum = Rgb::ZERO;
            for ((corner, vertex), w) in corners.into_iter().zip([i, j, k]).zip(weights) {
                let ns = mesh.normals.as_ref().map_or(sp.ng, |n| n[vertex as usize]);
                let v = (eye - corner).normalize();
                // A vertex is exact: no rounding error to step over.
                let viewer_side = facing(sp.ng, v);
                sum += w * shade_point(
                    world,
                    m,
                    corner,
                    Vec3::ZERO,
                    sp.ng,
                    SpawnSide::Fixed(viewer_side),
                    ns,
                    v,
                    sampler,
                    rays,
                );
            }
            sum
        }
        _ => shade_point(
            world,
            m,
            sp.p,
            sp.p_error,
            sp.ng,
            SpawnSide::TowardRay,
            sp.ns,
            -ray.dir,
            sampler,
            rays,
        ),
    };
    emitted + reflected
}

/// Shading normals against geometric normals (MODEL.md leaves it to
/// Mitsuba 3, and this is what Mitsuba 3 does; the path tracer follows the
/// same rule): the BRDF sees only the shading normal `ns`, flipped to the
/// side of v (Mitsuba's `twosided` flips by the sign of the shading-frame
/// cos θ of wi), and zero wherever l·n ≤ 0 in that frame. There is no test
/// against the geometric normal `ng` in the BRDF. `ng` only chooses the side a
/// shadow ray leaves from (the side facing the light, as Mitsuba's
/// `offset_p`), so a light below a facet's plane is seen only if nothing
/// blocks it: on a closed mesh the mesh itself does, and the terminator of a
/// low-poly sphere follows its facets. `tests/hard_cases.rs`
/// (`shading_normals_follow_mitsubas_rule_on_a_low_poly_sphere`) checks this
/// sample by sample.
///
/// The local model at one point: ka·Ia plus every light's shadow-tested term.
/// `p_error` bounds the rounding error of `p`'s coordinates, `ng` is the
/// geometric normal and `side` the side shadow rays start on (`SpawnSide`;
/// all three for shadow-ray origins), `ns` the shading
/// normal, flipped here to the side of `v` (every surface reflects on both
/// sides, MODEL.md, Notation).
#[allow(clippy::too_many_arguments)]
pub fn shade_point(
    world: &World,
    m: &SurfaceMaterial,
    p: Vec3,
    p_error: Vec3,
    ng: Vec3,
    side: SpawnSide,
    ns: Vec3,
    v: Vec3,
    sampler: &mut Sampler,
    rays: &mut u64,
) -> Rgb {
    let n = facing(ns, v);
    let classic = world.model == Model::Classic;
    let shadows = world.settings.shadows;
    let mut radiance = m.ka * world.ambient;

    for light in &world.lights {
        let Some(ls) = sample_light(light, p) else {
            continue;
        };
        let term = brdf::reflected(classic, m, n, ls.dir, v, ls.diffuse, ls.specular);
        if term == Rgb::ZERO || !term.is_finite() {
            continue;
        }
        if !shadows || world.shadow_ray_visibility(p, p_error, ng, side, ls.dir, ls.distance, rays)
        {
            radiance += term;
        }
    }

    // Area lights: Le·cos θ_light/d² per unit area, estimated with
    // `light_samples` uniformly placed points: E = Le·cos θ_light/(d²·pdf_A).
    let samples = world.settings.light_samples.max(1);
    for light in &world.area_lights {
        for _ in 0..samples {
            let u0 = sampler.next_1d();
            let (u1, u2) = sampler.next_2d();
            let Some(lp) = light.sample_from(p, u0, u1, u2) else {
                continue;
            };
            let s = lp.sample;
            let e = light.emission
                * (lp.cos_light / (lp.distance_squared * s.pdf_area * samples as f32));
            let term = brdf::reflected(classic, m, n, lp.dir, v, e, e);
            if term == Rgb::ZERO || !term.is_finite() {
                continue;
            }
            if !shadows || world.mutual_visibility(p, p_error, ng, side, s.p, s.p_error, s.n, rays)
            {
                radiance += term;
            }
        }
    }
    radiance
}
