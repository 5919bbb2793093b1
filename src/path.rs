//! The global mode: a path tracer over the physical Phong BRDF (MODEL.md,
//! "Local and global modes"), structured as Mitsuba 3's `path` integrator so
//! that the two agree bounce by bounce:
//!
//! - `max_depth` counts path segments: 1 = emitters seen directly, 2 = direct
//!   light, 3 = one indirect bounce, −1 = no limit;
//! - next-event estimation at every vertex: every point, spot and directional
//!   light (delta lights, no MIS), and one point on every area light,
//!   combined with BRDF sampling by multiple importance sampling (power
//!   heuristic), the BRDF-sampled ray that hits a light getting the other weight;
//! - Russian roulette from `rr_depth` by Mitsuba's rule: at depth ≥ rr_depth
//!   the path continues with probability q = min(max channel of the
//!   throughput, 0.95), and the throughput is divided by q.
//!
//! Mitsuba samples one emitter per vertex, chosen uniformly; illum samples
//! every light at every vertex. Both estimate the same integral; illum's has
//! less variance per sample and costs a shadow ray per light.
//!
//! The ambient light is dropped: it stands in for the indirect light that
//! this mode computes.
//!
//! Shading normals follow Mitsuba 3's rule, as in the local mode (see
//! `local::shade_point`): the BRDF, its sampling and its pdf see only the
//! shading normal flipped to the side of v; the geometric normal only picks
//! the side a spawned ray leaves from (`world::spawn_origin`).

use crate::brdf;
use crate::brdf::SurfaceMaterial;
use crate::bvh::PACKET_SIZE;
use crate::geometry::facing;
use crate::intersect::{Hit, Ray};
use crate::lights::sample_light;
use crate::sampler::Sampler;
use crate::scene::Rgb;
use crate::world::{NO_LIGHT, SpawnSide, SurfacePoint, World, spawn_origin};
use glam::Vec3;

/// Adds a path's contribution unless it overflowed f32 (NaN or ∞). Only a
/// material with kd + ks ≫ 1 gets there (the throughput grows by ~kd + ks a
/// bounce; Russian roulette keeps such a path going with q = 0.95): the path
/// is ended when its throughput overflows and a non-finite term is dropped,
/// so the image stays finite (an underestimate of an estimate that f32 cannot
/// hold). MODEL.md: the physical reading scales such materials down to
/// kd + ks ≤ 1 (`Material::physical_reading`) unless `--keep-coefficients`
/// asks for the file's numbers, and warns about each.
#[inline]
pub(crate) fn add(radiance: &mut Rgb, contribution: Rgb) {
    let sum = *radiance + contribution;
    if sum.is_finite() {
        *radiance = sum;
    }
}

/// Power heuristic with β = 2 (Veach 1997), for two one-sample techniques.
#[inline]
pub(crate) fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 { a2 / (a2 + b2) } else { 0.0 }
}

/// Next-event estimation from the delta lights (point, spot, directional) at
/// the path vertex `sp`, adding throughput·L to `radiance`; the loop calls
/// it only where the scene has such lights. (Kept inline: out of line, the
/// call costs the scenes that have them more than it saves those without.)
#[allow(clippy::too_many_arguments)]
#[inline]
fn delta_lights(
    world: &World,
    sp: &SurfacePoint,
    m: &SurfaceMaterial,
    n: Vec3,
    v: Vec3,
    throughput: Rgb,
    radiance: &mut Rgb,
    rays: &mut u64,
) {
    for light in &world.lights {
        let Some(ls) = sample_light(light, sp.p) else {
            continue;
        };
        let term = brdf::reflected(false, m, n, ls.dir, v, ls.intensity, ls.intensity);
        if term == Rgb::ZERO || !term.is_finite() {
            continue;
        }
        if world.shadow_ray_visibility(
            sp.p,
            sp.p_error,
            sp.ng,
            SpawnSide::TowardRay,
            ls.dir,
            ls.distance,
            rays,
        ) {
            add(radiance, throughput * term);
        }
    }
}

/// The radiance arriving along `ray` by paths of at most `max_depth`
/// segments; `rays` counts every ray cast.
pub fn path_radiance(
    world: &World,
    camera_ray: &Ray,
    sampler: &mut Sampler,
    rays: &mut u64,
) -> Rgb {
    *rays += 1;
    let hit = world.bvh.closest_hit(camera_ray);
    path_from_camera_hit(world, camera_ray, hit, sampler, rays)
}

/// [`path_radiance`] for the camera rays of up to [`PACKET_SIZE`] pixels
/// (one sample each, `samplers[i]` for `rays[i]`): the camera rays, which
/// are coherent, are traced as one packet (`Bvh::closest_hits`), and each
/// path then goes on alone, drawing from its sampler in the same order, so
/// `out[i]` is `path_radiance` of `rays[i]` bit for bit (ties between two
/// primitives at exactly the same `t` aside, see `bvh::packet`). Bounce and
/// shadow rays are incoherent: packets would lose on them.
pub fn path_radiance_packet(
    world: &World,
    rays: &[Ray],
    samplers: &mut [Sampler],
    count: &mut u64,
    out: &mut [Rgb],
) {
    let n = rays.len();
    let mut hits = [None; PACKET_SIZE];
    world.bvh.closest_hits(rays, &mut hits[..n]);
    *count += n as u64;
    for i in 0..n {
        out[i] = path_from_camera_hit(world, &rays[i], hits[i], &mut samplers[i], count);
    }
}

/// The path from the camera ray `camera_ray` (counted by the caller), which
/// hit `first_hit`.
fn path_from_camera_hit(
    world: &World,
    camera_ray: &Ray,
    first_hit: Option<Hit>,
    sampler: &mut Sampler,
    rays: &mut u64,
) -> Rgb {
    let max_depth = world.settings.max_depth;
    let rr_depth = world.settings.rr_depth;
    let within_depth = |segments: u32| max_depth < 0 || (segments as i64) < max_depth as i64;

    let mut radiance = Rgb::ZERO;
    let mut throughput = Rgb::ONE;
    let mut ray = *camera_ray;
    // Density (solid angle) of the BRDF sample that made `ray`; None for the camera ray.
    let mut prev_brdf_pdf: Option<f32> = None;
    let mut depth = 0u32;
    let mut next_hit = first_hit;

    while let Some(hit) = next_hit {
        let sp = world.surface_point(&ray, &hit);
        let m = &world.materials[sp.material as usize];

        // Emission seen by this ray (front side only), weighted against the
        // light sampling that could have found the same point.
        if m.is_emissive() && sp.ng.dot(ray.dir) < 0.0 {
            let weight = match prev_brdf_pdf {
                None => 1.0,
                Some(brdf_pdf) => {
                    let light = world.light_of_prim[hit.prim as usize];
                    if light == NO_LIGHT {
                        1.0
                    } else {
                        let cos_light = -sp.ng.dot(ray.dir);
                        let light_pdf =
                            hit.t * hit.t / (cos_light * world.area_lights[light as usize].area);
                        power_heuristic(brdf_pdf, light_pdf)
                    }
                }
            };
            add(&mut radiance, throughput * m.emission * weight);
        }

        if !within_depth(depth + 1) {
            break;
        }

        let v = -ray.dir;
        let n = facing(sp.ns, v);
        // Black, or v in the shading plane (v·n = 0, or NaN): nothing more is
        // reflected, by any light or along any sampled direction.
        if m.is_black() || !(v.dot(n) > 0.0) {
            break;
        }

        if !world.lights.is_empty() {
            delta_lights(world, &sp, m, n, v, throughput, &mut radiance, rays);
        }
        // Next-event estimation: one point on each area light, MIS-weighted.
        for light in &world.area_lights {
            let u0 = sampler.next_1d();
            let (u1, u2) = sampler.next_2d();
            let Some(lp) = light.sample_from(sp.p, u0, u1, u2) else {
                continue;
            };
            let Some((f, cos_theta, brdf_pdf)) = brdf::eval_toward(m, n, v, lp.dir) else {
                continue;
            };
            let s = lp.sample;
            let light_pdf = s.pdf_area * lp.distance_squared / lp.cos_light;
            let weight = power_heuristic(light_pdf, brdf_pdf);
            let contribution = f * light.emission * (cos_theta * weight / light_pdf);
            if contribution.is_finite()
                && world.mutual_visibility(
                    sp.p,
                    sp.p_error,
                    sp.ng,
                    SpawnSide::TowardRay,
                    s.p,
                    s.p_error,
                    s.n,
                    rays,
                )
            {
                add(&mut radiance, throughput * contribution);
            }
        }

        // BRDF sampling: the next segment of the path.
        let u0 = sampler.next_1d();
        let (u1, u2) = sampler.next_2d();
        let Some(bs) = brdf::sample_toward(m, n, v, u0, u1, u2) else {
            break;
        };
        throughput *= bs.weight;
        prev_brdf_pdf = Some(bs.pdf);
        ray = Ray {
            origin: spawn_origin(sp.p, sp.p_error, facing(sp.ng, bs.l)),
            dir: bs.l,
            tmax: f32::INFINITY,
        };

        depth += 1;
        // Russian roulette (Mitsuba's rule).
        let throughput_max = throughput.max_element();
        if !(throughput_max > 0.0) || !throughput.is_finite() {
            break; // nothing left, or (kd + ks ≫ 1) more than f32 can hold
        }
        if depth >= rr_depth {
            let q = throughput_max.min(0.95);
            if sampler.next_1d() >= q {
                break;
            }
            throughput /= q;
        }
        *rays += 1;
        next_hit = world.bvh.closest_hit(&ray);
    }
    radiance
}
