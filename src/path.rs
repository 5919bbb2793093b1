//! The global mode: a path tracer over the physical Phong BRDF (MODEL.md,
//! "Local and global modes"), structured as Mitsuba 3's `path` integrator so
//! that the two agree bounce by bounce:
//!
//! - `max_depth` counts path segments: 1 = emitters seen directly, 2 = direct
//!   light, 3 = one indirect bounce, −1 = no limit;
//! - next-event estimation at every vertex from ONE light, delta (point,
//!   spot, directional: no MIS) or area, chosen by `World::light_sampler`
//!   (`light_sampler.rs`; by default pbrt-v4's BVH light sampler, which
//!   favours near lights that face the vertex) with probability p and
//!   divided by p; an
//!   area light's point is combined with BRDF sampling by multiple importance
//!   sampling (power heuristic), its density p·pdf_area·d²/cos θ_light, and the
//!   BRDF-sampled ray that hits a light gets the other weight;
//! - Russian roulette from `rr_depth` by Mitsuba's rule: at depth ≥ rr_depth
//!   the path continues with probability q = min(max channel of the
//!   throughput, 0.95), and the throughput is divided by q.
//!
//! Mitsuba samples one emitter per vertex, chosen uniformly; illum chooses
//! one too, spatially (BVH) unless `ILLUM_LIGHT_SAMPLER` says otherwise. Both
//! estimate the same integral, and a vertex costs one shadow ray however
//! many lights the scene has. (`ILLUM_LIGHT_SAMPLER=all`, a benchmark
//! switch, restores the estimator that sampled every light at every vertex.)
//!
//! The ambient light is dropped: it stands in for the indirect light that
//! this mode computes.
//!
//! Shading normals follow Mitsuba 3's rule, as in the local mode (see
//! `local::shade_point`): the BRDF, its sampling and its pdf see only the
//! shading normal flipped to the side of v; the geometric normal only picks
//! the side a spawned ray leaves from (`float_error::spawn_origin`).

use crate::area_light::AreaLight;
use crate::brdf;
use crate::brdf::SurfaceMaterial;
use crate::bvh::PACKET_SIZE;
use crate::float_error::spawn_origin;
use crate::geometry::facing;
use crate::intersect::{Hit, Ray};
use crate::light_sampler::{LightRef, ShadingPoint};
use crate::lights::{DeltaLight, sample_light};
use crate::render::Settings;
use crate::sampler::Sampler;
use crate::scene::Rgb;
use crate::world::{NO_LIGHT, SpawnSide, SurfacePoint, World};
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

/// What the delta light `light` sends through the BRDF toward `v` at the
/// vertex `sp`, f·I·A·S·cos θ (MODEL.md, physical reading), if it reaches
/// `sp` (one shadow ray); `None` where it sends nothing or is blocked.
#[allow(clippy::too_many_arguments)]
#[inline]
fn delta_light_term(
    world: &World,
    light: &DeltaLight,
    sp: &SurfacePoint,
    m: &SurfaceMaterial,
    n: Vec3,
    v: Vec3,
    rays: &mut u64,
) -> Option<Rgb> {
    let ls = sample_light(light, sp.p)?;
    let term = brdf::reflected(false, m, n, ls.dir, v, ls.intensity, ls.intensity);
    if term == Rgb::ZERO || !term.is_finite() {
        return None;
    }
    world
        .shadow_ray_visibility(
            sp.p,
            sp.p_error,
            sp.ng,
            SpawnSide::TowardRay,
            ls.dir,
            ls.distance,
            rays,
        )
        .then_some(term)
}

/// One point on the area light `light`, chosen with probability `pmf`, from
/// the uniforms (u0, u1, u2), MIS-weighted against BRDF sampling (power
/// heuristic): f·Le·cos θ·w / p_light, where p_light = pmf · pdf_area·d²/cos θ_light
/// is the density in solid angle of the whole light-sampling technique,
/// selection included (MODEL.md, "Local and global modes"); `None` where the
/// point sends nothing to `sp` or is blocked (one shadow ray).
#[allow(clippy::too_many_arguments)]
#[inline]
fn area_light_term(
    world: &World,
    light: &AreaLight,
    pmf: f32,
    sp: &SurfacePoint,
    m: &SurfaceMaterial,
    n: Vec3,
    v: Vec3,
    (u0, u1, u2): (f32, f32, f32),
    rays: &mut u64,
) -> Option<Rgb> {
    let lp = light.sample_from(sp.p, u0, u1, u2)?;
    let (f, cos_theta, brdf_pdf) = brdf::eval_toward(m, n, v, lp.dir)?;
    let s = lp.sample;
    let light_pdf = pmf * light.pdf_li(lp.distance_squared, lp.cos_light);
    let weight = power_heuristic(light_pdf, brdf_pdf);
    let contribution = f * light.emission * (cos_theta * weight / light_pdf);
    (contribution.is_finite()
        && world.mutual_visibility(
            sp.p,
            sp.p_error,
            sp.ng,
            SpawnSide::TowardRay,
            s.p,
            s.p_error,
            s.n,
            rays,
        ))
    .then_some(contribution)
}

/// Next-event estimation at the vertex `sp`: ONE light chosen by
/// `World::light_sampler` (delta and area lights together) with probability
/// p, its contribution divided by p, adding throughput·L/p to `radiance`.
/// A vertex of a scene with lights draws four numbers (the choice, then the
/// point on an area light) whichever light is chosen, so the draws of later
/// vertices do not depend on the choice; a scene without lights draws none.
#[allow(clippy::too_many_arguments)]
#[inline]
fn sample_one_light(
    world: &World,
    sp: &SurfacePoint,
    m: &SurfaceMaterial,
    n: Vec3,
    v: Vec3,
    throughput: Rgb,
    sampler: &mut Sampler,
    radiance: &mut Rgb,
    rays: &mut u64,
) {
    if world.light_sampler().is_empty() {
        return;
    }
    let u_choice = sampler.next_1d();
    let u0 = sampler.next_1d();
    let (u1, u2) = sampler.next_2d();
    let at = ShadingPoint { p: sp.p, n };
    let Some((light, pmf)) = world.light_sampler().sample(&at, u_choice) else {
        return;
    };
    let term = match light {
        LightRef::Delta(i) => {
            delta_light_term(world, &world.lights()[i as usize], sp, m, n, v, rays).map(|t| t / pmf)
        }
        LightRef::Area(i) => area_light_term(
            world,
            &world.area_lights()[i as usize],
            pmf,
            sp,
            m,
            n,
            v,
            (u0, u1, u2),
            rays,
        ),
    };
    if let Some(term) = term {
        add(radiance, throughput * term);
    }
}

/// The estimator illum had before light selection: every delta light, then
/// one point on every area light, each with p = 1 (three numbers drawn per
/// area light). Reached only through the benchmark switch
/// `ILLUM_LIGHT_SAMPLER=all` (`light_sampler.rs`), for `benches/many_lights.sh`.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn sample_every_light(
    world: &World,
    sp: &SurfacePoint,
    m: &SurfaceMaterial,
    n: Vec3,
    v: Vec3,
    throughput: Rgb,
    sampler: &mut Sampler,
    radiance: &mut Rgb,
    rays: &mut u64,
) {
    for light in world.lights() {
        if let Some(term) = delta_light_term(world, light, sp, m, n, v, rays) {
            add(radiance, throughput * term);
        }
    }
    for light in world.area_lights() {
        let u0 = sampler.next_1d();
        let (u1, u2) = sampler.next_2d();
        if let Some(term) = area_light_term(world, light, 1.0, sp, m, n, v, (u0, u1, u2), rays) {
            add(radiance, throughput * term);
        }
    }
}

/// The radiance arriving along `ray` by paths of at most `max_depth`
/// segments; `rays` counts every ray cast.
pub fn path_radiance(
    world: &World,
    settings: &Settings,
    camera_ray: &Ray,
    sampler: &mut Sampler,
    rays: &mut u64,
) -> Rgb {
    *rays += 1;
    let hit = world.bvh().closest_hit(camera_ray);
    path_from_camera_hit(world, settings, camera_ray, hit, sampler, rays)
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
    settings: &Settings,
    rays: &[Ray],
    samplers: &mut [Sampler],
    count: &mut u64,
    out: &mut [Rgb],
) {
    let n = rays.len();
    let mut hits = [None; PACKET_SIZE];
    world.bvh().closest_hits(rays, &mut hits[..n]);
    *count += n as u64;
    for i in 0..n {
        out[i] = path_from_camera_hit(world, settings, &rays[i], hits[i], &mut samplers[i], count);
    }
}

/// The path from the camera ray `camera_ray` (counted by the caller), which
/// hit `first_hit`.
fn path_from_camera_hit(
    world: &World,
    settings: &Settings,
    camera_ray: &Ray,
    first_hit: Option<Hit>,
    sampler: &mut Sampler,
    rays: &mut u64,
) -> Rgb {
    let max_depth = settings.max_depth;
    let rr_depth = settings.rr_depth;
    let within_depth = |segments: u32| max_depth < 0 || (segments as i64) < max_depth as i64;

    let mut radiance = Rgb::ZERO;
    let mut throughput = Rgb::ONE;
    let mut ray = *camera_ray;
    // Density (solid angle) of the BRDF sample that made `ray`; None for the camera ray.
    let mut prev_brdf_pdf: Option<f32> = None;
    // The vertex that ray left from (for the light sampler's pmf there).
    let mut prev_vertex = ShadingPoint {
        p: ray.origin,
        n: Vec3::ZERO,
    };
    let mut depth = 0u32;
    let mut next_hit = first_hit;

    while let Some(hit) = next_hit {
        let sp = world.surface_point(&ray, &hit);
        let m = &world.materials()[sp.material as usize];

        // Emission seen by this ray (front side only), weighted against the
        // light sampling that could have found the same point.
        if m.is_emissive() && sp.ng.dot(ray.dir) < 0.0 {
            let weight = match prev_brdf_pdf {
                None => 1.0,
                Some(brdf_pdf) => {
                    let light = world.light_of_prim()[hit.prim as usize];
                    if light == NO_LIGHT {
                        1.0
                    } else {
                        // The light-sampling density of this point: the
                        // choice of its light times its own density in
                        // solid angle (as `area_light_term`).
                        let cos_light = -sp.ng.dot(ray.dir);
                        let pmf = world
                            .light_sampler()
                            .pmf(&prev_vertex, LightRef::Area(light));
                        let light_pdf = pmf
                            * world.area_lights()[light as usize].pdf_li(hit.t * hit.t, cos_light);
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

        // Next-event estimation: one light (`light_sampler.rs`), MIS-weighted
        // for area lights.
        if world.light_sampler().samples_every_light() {
            sample_every_light(
                world,
                &sp,
                m,
                n,
                v,
                throughput,
                sampler,
                &mut radiance,
                rays,
            );
        } else {
            sample_one_light(
                world,
                &sp,
                m,
                n,
                v,
                throughput,
                sampler,
                &mut radiance,
                rays,
            );
        }

        // BRDF sampling: the next segment of the path.
        let u0 = sampler.next_1d();
        let (u1, u2) = sampler.next_2d();
        let Some(bs) = brdf::sample_toward(m, n, v, u0, u1, u2) else {
            break;
        };
        throughput *= bs.weight;
        prev_brdf_pdf = Some(bs.pdf);
        prev_vertex = ShadingPoint { p: sp.p, n };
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
        next_hit = world.bvh().closest_hit(&ray);
    }
    radiance
}
