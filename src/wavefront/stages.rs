//! The wavefront's batch of paths (structure of arrays) and its stages, each
//! run over every path still alive. Each stage does, per path, exactly the
//! f32 operations of the matching lines of `path.rs`, in the same order, and
//! draws from the path's sampler in the same order, so a path's radiance is
//! `path.rs`'s bit for bit (see `wavefront.rs`).
//!
//! Next-event estimation is `path.rs`'s: one light per vertex chosen by
//! `World::light_sampler` ([`one_light_stage`]), or, under the benchmark
//! switch `ILLUM_LIGHT_SAMPLER=all`, every light ([`every_delta_light_stage`],
//! [`every_area_light_stage`]).

use super::TraceSettings;
use super::diffuse::Scratch;
use crate::area_light::AreaLight;
use crate::brdf;
use crate::brdf::SurfaceMaterial;
use crate::float_error::spawn_origin;
use crate::geometry::facing;
use crate::intersect::{Hit, Ray};
use crate::light_sampler::{LightRef, ShadingPoint};
use crate::lights::{DeltaLight, sample_light};
use crate::path::{add, power_heuristic};
use crate::sampler::Sampler;
use crate::scene::Rgb;
use crate::world::{NO_LIGHT, SpawnSide, World, mutual_ray, shadow_ray};
use glam::Vec3;
use std::ops::Range;

/// The paths of a batch, one entry per path in every vector (the vertex
/// fields are those of the path's current vertex, written by
/// [`surface_stage`] and read until [`brdf_stage`]). A path that ends is
/// marked `ended`, skipped by the later stages of its bounce, and removed
/// at the bounce's end ([`Paths::compact`]).
#[derive(Default)]
pub struct Paths {
    /// The path's pixel, as an offset in the batch's span of the row.
    pixel: Vec<u32>,
    sampler: Vec<Sampler>,
    /// The path's current segment, and what it hit.
    ray: Vec<Ray>,
    hit: Vec<Option<Hit>>,
    throughput: Vec<Rgb>,
    radiance: Vec<Rgb>,
    /// Density (solid angle) of the BRDF sample that made `ray`; 0 for the
    /// camera ray (a BRDF sample's density is > 0, `brdf::sample_toward`).
    prev_brdf_pdf: Vec<f32>,
    /// The vertex `ray` left from (position, shading normal), for the light
    /// sampler's pmf there in the emission's MIS weight (`path.rs`'s
    /// `prev_vertex`); unread for the camera ray.
    prev_vertex: Vec<ShadingPoint>,
    // The current vertex.
    p: Vec<Vec3>,
    p_error: Vec<Vec3>,
    ng: Vec<Vec3>,
    /// The shading normal flipped to the side of v.
    n: Vec<Vec3>,
    /// −ray.dir, toward the previous vertex.
    v: Vec<Vec3>,
    material: Vec<u32>,
    /// Set by a stage where the path ends; [`Paths::compact`] removes it.
    ended: Vec<bool>,
    /// Segments so far: the same for every path of the batch (they bounce
    /// in lockstep).
    depth: u32,
}

/// A shadow ray queued by next-event estimation: if `ray` is unoccluded,
/// `contribution` (throughput · the light's term) is added to path `path`.
struct ShadowRay {
    path: u32,
    ray: Ray,
    contribution: Rgb,
}

impl Paths {
    pub fn with_capacity(n: usize) -> Paths {
        let mut paths = Paths::default();
        paths.reserve(n);
        paths
    }

    fn reserve(&mut self, n: usize) {
        self.pixel.reserve(n);
        self.sampler.reserve(n);
        self.ray.reserve(n);
        self.hit.reserve(n);
        self.throughput.reserve(n);
        self.radiance.reserve(n);
        self.prev_brdf_pdf.reserve(n);
        self.prev_vertex.reserve(n);
        self.ended.reserve(n);
    }

    pub fn len(&self) -> usize {
        self.pixel.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pixel.is_empty()
    }

    /// The camera stage: the paths of sample indices `samples` of the `n`
    /// pixels from (`x0`, `y`), sample-major (neighbouring paths are
    /// neighbouring pixels: coherent camera rays), each with its pixel's
    /// sampler, from which its jitter within the pixel is drawn first
    /// (`render.rs`'s `CameraPacket::start_sample`, lane for lane), and the
    /// camera rays traced as packets. Counts the camera rays in `rays`.
    #[allow(clippy::too_many_arguments)]
    #[inline(never)] // a stage: one call a bounce, and its own line in a profile
    pub fn start(
        &mut self,
        world: &World,
        settings: &TraceSettings,
        x0: u32,
        y: u32,
        n: u32,
        samples: Range<u32>,
        rays: &mut u64,
    ) {
        let pixel0 = y as u64 * settings.width as u64 + x0 as u64;
        let count = n as usize * samples.len();
        self.pixel.clear();
        self.sampler.clear();
        self.ray.clear();
        self.throughput.clear();
        self.radiance.clear();
        self.prev_brdf_pdf.clear();
        self.prev_vertex.clear();
        self.depth = 0;
        let (mut fx, mut fy) = (Vec::with_capacity(count), Vec::with_capacity(count));
        for s in samples {
            for i in 0..n {
                let mut sampler =
                    Sampler::new(settings.sampler, settings.seed, pixel0 + i as u64, s as u64);
                let (jx, jy) = sampler.next_2d();
                fx.push((x0 + i) as f32 + jx);
                fy.push(y as f32 + jy);
                self.pixel.push(i);
                self.sampler.push(sampler);
            }
        }
        let eye = world.camera().eye;
        for (fx, fy) in fx.chunks(8).zip(fy.chunks(8)) {
            let mut lanes_x = [x0 as f32; 8];
            let mut lanes_y = [y as f32; 8];
            lanes_x[..fx.len()].copy_from_slice(fx);
            lanes_y[..fy.len()].copy_from_slice(fy);
            let [dx, dy, dz] = world.camera().directions(lanes_x, lanes_y);
            for k in 0..fx.len() {
                self.ray
                    .push(Ray::infinite(eye, Vec3::new(dx[k], dy[k], dz[k])));
            }
        }
        self.hit.clear();
        self.hit.resize(count, None);
        world.bvh().closest_hits(&self.ray, &mut self.hit);
        *rays += count as u64;
        self.throughput.resize(count, Rgb::ONE);
        self.radiance.resize(count, Rgb::ZERO);
        self.prev_brdf_pdf.resize(count, 0.0);
        self.prev_vertex.resize(
            count,
            ShadingPoint {
                p: eye,
                n: Vec3::ZERO,
            },
        );
        for field in [
            &mut self.p,
            &mut self.p_error,
            &mut self.ng,
            &mut self.n,
            &mut self.v,
        ] {
            field.clear();
            field.resize(count, Vec3::ZERO);
        }
        self.material.clear();
        self.material.resize(count, 0);
        self.ended.clear();
        self.ended.resize(count, false);
    }

    /// Removes the ended paths, keeping the others in order, and hands each
    /// ended path's pixel and radiance to `emit`. Runs once a bounce, after
    /// the BRDF stage: the vertex fields are dead then, and are not moved.
    #[inline(never)] // a stage: one call a bounce, and its own line in a profile
    fn compact(&mut self, emit: &mut impl FnMut(u32, Rgb)) {
        let count = self.len();
        if !self.ended.contains(&true) {
            return;
        }
        let Paths {
            pixel,
            sampler,
            ray,
            throughput,
            radiance,
            prev_brdf_pdf,
            prev_vertex,
            ended,
            ..
        } = self;
        let (pixel, sampler, ray) = (
            &mut pixel[..count],
            &mut sampler[..count],
            &mut ray[..count],
        );
        let (throughput, radiance) = (&mut throughput[..count], &mut radiance[..count]);
        let prev_brdf_pdf = &mut prev_brdf_pdf[..count];
        let prev_vertex = &mut prev_vertex[..count];
        let mut kept = 0;
        for i in 0..count {
            if ended[i] {
                emit(pixel[i], radiance[i]);
                continue;
            }
            if kept != i {
                pixel[kept] = pixel[i];
                sampler.swap(kept, i);
                ray[kept] = ray[i];
                throughput[kept] = throughput[i];
                radiance[kept] = radiance[i];
                prev_brdf_pdf[kept] = prev_brdf_pdf[i];
                prev_vertex[kept] = prev_vertex[i];
            }
            kept += 1;
        }
        self.pixel.truncate(kept);
        self.sampler.truncate(kept);
        self.ray.truncate(kept);
        self.throughput.truncate(kept);
        self.radiance.truncate(kept);
        self.prev_brdf_pdf.truncate(kept);
        self.prev_vertex.truncate(kept);
        self.hit.truncate(kept);
        self.ended.clear();
        self.ended.resize(kept, false);
    }
}

/// Runs the batch `paths` (just started, [`Paths::start`]) to the end of
/// every path; `emit(pixel, radiance)` receives each path's radiance as it
/// ends, in no particular order.
pub fn trace(
    world: &World,
    settings: &TraceSettings,
    paths: &mut Paths,
    emit: &mut impl FnMut(u32, Rgb),
    rays: &mut u64,
) {
    let mut queue = Vec::new();
    let mut scratch = Scratch::default();
    loop {
        surface_stage(world, settings, paths);
        queue.clear();
        let lights = world.light_sampler();
        if lights.samples_every_light() {
            if !world.lights().is_empty() {
                every_delta_light_stage(world, paths, &mut queue, rays);
            }
            if !world.area_lights().is_empty() {
                every_area_light_stage(world, paths, &mut queue, rays);
            }
        } else if !lights.is_empty() {
            one_light_stage(world, paths, &mut queue, rays);
        }
        shadow_stage(world, paths, &queue);
        let diffuse_only = (0..paths.len()).all(|i| {
            paths.ended[i] || world.materials()[paths.material[i] as usize].is_diffuse_only()
        });
        if diffuse_only {
            diffuse_brdf_stage(world, settings, paths, &mut scratch);
        } else {
            brdf_stage(world, settings, paths);
        }
        paths.compact(emit);
        if paths.is_empty() {
            break;
        }
        closest_hit_stage(world, paths, rays);
    }
}

/// The surface point of each path's hit, the emission it sees there
/// (front side only, MIS-weighted against the light sampling that could
/// have found the same point), and the vertex's frame; ends the paths that
/// missed, reached max_depth, or can reflect nothing (a black material, or v
/// in the shading plane).
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn surface_stage(world: &World, settings: &TraceSettings, paths: &mut Paths) {
    let within = settings.within_depth(paths.depth + 1);
    let count = paths.len();
    let Paths {
        ended,
        radiance,
        p,
        p_error,
        ng,
        n,
        v,
        material,
        hit,
        ray,
        prev_brdf_pdf,
        prev_vertex,
        throughput,
        ..
    } = paths;
    let ended = &mut ended[..count];
    let radiance = &mut radiance[..count];
    let p = &mut p[..count];
    let p_error = &mut p_error[..count];
    let ng = &mut ng[..count];
    let n = &mut n[..count];
    let v = &mut v[..count];
    let material = &mut material[..count];
    let hit = &hit[..count];
    let ray = &ray[..count];
    let prev_brdf_pdf = &prev_brdf_pdf[..count];
    let prev_vertex = &prev_vertex[..count];
    let throughput = &throughput[..count];
    for i in 0..count {
        let Some(hit) = hit[i] else {
            ended[i] = true;
            continue;
        };
        let ray = &ray[i];
        let sp = world.surface_point(ray, &hit);
        let m = &world.materials()[sp.material as usize];
        if m.is_emissive() && sp.ng.dot(ray.dir) < 0.0 {
            let brdf_pdf = prev_brdf_pdf[i];
            let light = world.light_of_prim()[hit.prim as usize];
            let weight = if brdf_pdf == 0.0 || light == NO_LIGHT {
                1.0
            } else {
                // The light-sampling density of this point: the choice of
                // its light at the previous vertex times its own density in
                // solid angle (`path.rs`, MODEL.md "Local and global modes").
                let cos_light = -sp.ng.dot(ray.dir);
                let pmf = world
                    .light_sampler()
                    .pmf(&prev_vertex[i], LightRef::Area(light));
                let light_pdf =
                    pmf * world.area_lights()[light as usize].pdf_li(hit.t * hit.t, cos_light);
                power_heuristic(brdf_pdf, light_pdf)
            };
            add(&mut radiance[i], throughput[i] * m.emission * weight);
        }
        if !within {
            ended[i] = true;
            continue;
        }
        let to_eye = -ray.dir;
        let normal = facing(sp.ns, to_eye);
        if m.is_black() || !(to_eye.dot(normal) > 0.0) {
            ended[i] = true;
            continue;
        }
        p[i] = sp.p;
        p_error[i] = sp.p_error;
        ng[i] = sp.ng;
        n[i] = normal;
        v[i] = to_eye;
        material[i] = sp.material;
    }
}

/// The shadow ray from the vertex (`point`, error bound `p_error`,
/// geometric normal `ng`) toward the delta light `light`, with what the light
/// sends through the BRDF toward `to_eye` if it reaches the vertex,
/// f·I·A·S·cos θ (MODEL.md, physical reading; `path.rs`'s
/// `delta_light_term`); `None` where it sends nothing.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn delta_light_ray(
    light: &DeltaLight,
    m: &SurfaceMaterial,
    point: Vec3,
    p_error: Vec3,
    ng: Vec3,
    normal: Vec3,
    to_eye: Vec3,
) -> Option<(Ray, Rgb)> {
    let ls = sample_light(light, point)?;
    let term = brdf::reflected(false, m, normal, ls.dir, to_eye, ls.intensity, ls.intensity);
    if term == Rgb::ZERO || !term.is_finite() {
        return None;
    }
    let ray = shadow_ray(
        point,
        p_error,
        ng,
        SpawnSide::TowardRay,
        ls.dir,
        ls.distance,
    );
    Some((ray, term))
}

/// One point on the area light `light`, chosen with probability `pmf`, from
/// the uniforms (u0, u1, u2), MIS-weighted against BRDF sampling (power
/// heuristic): f·Le·cos θ·w / p_light with p_light = pmf·pdf_li (MODEL.md,
/// "Local and global modes"; `path.rs`'s `area_light_term`, operation for
/// operation). `None` where the point sends nothing finite; otherwise the
/// contribution with the shadow ray to the point, `None` where the two ends
/// coincide and no ray is cast (`World::mutual_visibility` counts a ray
/// either way, and so do the callers).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn area_light_ray(
    light: &AreaLight,
    pmf: f32,
    m: &SurfaceMaterial,
    point: Vec3,
    p_error: Vec3,
    ng: Vec3,
    normal: Vec3,
    to_eye: Vec3,
    (u0, u1, u2): (f32, f32, f32),
) -> Option<(Option<Ray>, Rgb)> {
    let lp = light.sample_from(point, u0, u1, u2)?;
    let (f, cos_theta, brdf_pdf) = brdf::eval_toward(m, normal, to_eye, lp.dir)?;
    let s = lp.sample;
    let light_pdf = pmf * light.pdf_li(lp.distance_squared, lp.cos_light);
    let weight = power_heuristic(light_pdf, brdf_pdf);
    let contribution = f * light.emission * (cos_theta * weight / light_pdf);
    if !contribution.is_finite() {
        return None;
    }
    let ray = mutual_ray(
        point,
        p_error,
        ng,
        SpawnSide::TowardRay,
        s.p,
        s.p_error,
        s.n,
    );
    Some((ray, contribution))
}

/// Next-event estimation from ONE light per path, chosen by
/// `World::light_sampler` at the vertex (its position and shading normal)
/// with probability p, as `path.rs`'s `sample_one_light`: four numbers drawn
/// from the path's sampler whichever light is chosen (the choice, then u0,
/// (u1, u2) for a point on an area light); a delta light's term is divided
/// by p, an area light's MIS-weighted with p in its density. Each term that
/// reaches a shadow ray queues it (counted in `rays`). Run only where the
/// world has lights.
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn one_light_stage(world: &World, paths: &mut Paths, queue: &mut Vec<ShadowRay>, rays: &mut u64) {
    let count = paths.len();
    let Paths {
        ended,
        sampler,
        material,
        p,
        n,
        v,
        p_error,
        ng,
        throughput,
        ..
    } = paths;
    let ended = &ended[..count];
    let sampler = &mut sampler[..count];
    let material = &material[..count];
    let p = &p[..count];
    let n = &n[..count];
    let v = &v[..count];
    let p_error = &p_error[..count];
    let ng = &ng[..count];
    let throughput = &throughput[..count];
    let lights = world.light_sampler();
    for i in 0..count {
        if ended[i] {
            continue;
        }
        let m = &world.materials()[material[i] as usize];
        let (point, normal, to_eye) = (p[i], n[i], v[i]);
        let sampler = &mut sampler[i];
        let u_choice = sampler.next_1d();
        let u0 = sampler.next_1d();
        let (u1, u2) = sampler.next_2d();
        let at = ShadingPoint {
            p: point,
            n: normal,
        };
        let Some((light, pmf)) = lights.sample(&at, u_choice) else {
            continue;
        };
        match light {
            LightRef::Delta(l) => {
                let light = &world.lights()[l as usize];
                let Some((ray, term)) =
                    delta_light_ray(light, m, point, p_error[i], ng[i], normal, to_eye)
                else {
                    continue;
                };
                *rays += 1;
                queue.push(ShadowRay {
                    path: i as u32,
                    ray,
                    contribution: throughput[i] * (term / pmf),
                });
            }
            LightRef::Area(l) => {
                let light = &world.area_lights()[l as usize];
                let Some((ray, contribution)) = area_light_ray(
                    light,
                    pmf,
                    m,
                    point,
                    p_error[i],
                    ng[i],
                    normal,
                    to_eye,
                    (u0, u1, u2),
                ) else {
                    continue;
                };
                *rays += 1;
                if let Some(ray) = ray {
                    queue.push(ShadowRay {
                        path: i as u32,
                        ray,
                        contribution: throughput[i] * contribution,
                    });
                }
            }
        }
    }
}

/// Next-event estimation from every delta light (point, spot, directional;
/// no MIS), under `ILLUM_LIGHT_SAMPLER=all` (`path.rs`'s
/// `sample_every_light`): each light that reflects something toward v
/// queues its shadow ray (counted in `rays`). Draws nothing from the samplers.
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn every_delta_light_stage(
    world: &World,
    paths: &Paths,
    queue: &mut Vec<ShadowRay>,
    rays: &mut u64,
) {
    let count = paths.len();
    let Paths {
        ended,
        material,
        p,
        n,
        v,
        p_error,
        ng,
        throughput,
        ..
    } = paths;
    let ended = &ended[..count];
    let material = &material[..count];
    let p = &p[..count];
    let n = &n[..count];
    let v = &v[..count];
    let p_error = &p_error[..count];
    let ng = &ng[..count];
    let throughput = &throughput[..count];
    for i in 0..count {
        if ended[i] {
            continue;
        }
        let m = &world.materials()[material[i] as usize];
        for light in world.lights() {
            let Some((ray, term)) = delta_light_ray(light, m, p[i], p_error[i], ng[i], n[i], v[i])
            else {
                continue;
            };
            *rays += 1;
            queue.push(ShadowRay {
                path: i as u32,
                ray,
                contribution: throughput[i] * term,
            });
        }
    }
}

/// Next-event estimation from one point on each area light (three numbers
/// from the path's sampler per light, p = 1), MIS-weighted (power heuristic)
/// against BRDF sampling, under `ILLUM_LIGHT_SAMPLER=all` (`path.rs`'s
/// `sample_every_light`); a finite contribution queues its shadow ray (and
/// counts it in `rays`, also where the two ends coincide and no ray is cast,
/// as `World::mutual_visibility` does).
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn every_area_light_stage(
    world: &World,
    paths: &mut Paths,
    queue: &mut Vec<ShadowRay>,
    rays: &mut u64,
) {
    let count = paths.len();
    let Paths {
        ended,
        sampler,
        material,
        p,
        n,
        v,
        p_error,
        ng,
        throughput,
        ..
    } = paths;
    let ended = &ended[..count];
    let sampler = &mut sampler[..count];
    let material = &material[..count];
    let p = &p[..count];
    let n = &n[..count];
    let v = &v[..count];
    let p_error = &p_error[..count];
    let ng = &ng[..count];
    let throughput = &throughput[..count];
    for i in 0..count {
        if ended[i] {
            continue;
        }
        let m = &world.materials()[material[i] as usize];
        let sampler = &mut sampler[i];
        for light in world.area_lights() {
            let u0 = sampler.next_1d();
            let (u1, u2) = sampler.next_2d();
            let Some((ray, contribution)) = area_light_ray(
                light,
                1.0,
                m,
                p[i],
                p_error[i],
                ng[i],
                n[i],
                v[i],
                (u0, u1, u2),
            ) else {
                continue;
            };
            *rays += 1;
            if let Some(ray) = ray {
                queue.push(ShadowRay {
                    path: i as u32,
                    ray,
                    contribution: throughput[i] * contribution,
                });
            }
        }
    }
}

/// Traces the queued shadow rays, in queue order, adding each unoccluded
/// one's contribution to its path (per path, the queue holds the one
/// light's ray, or under `ILLUM_LIGHT_SAMPLER=all` the delta lights' rays in
/// light order, then the area lights': `path.rs`'s order of additions). The stages that queued them counted them.
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn shadow_stage(world: &World, paths: &mut Paths, queue: &[ShadowRay]) {
    for shadow in queue {
        if !world.bvh().occluded(&shadow.ray) {
            add(
                &mut paths.radiance[shadow.path as usize],
                shadow.contribution,
            );
        }
    }
}

/// BRDF sampling (three numbers from the path's sampler) for each path's
/// next segment, the throughput's update, and Russian roulette by Mitsuba's
/// rule from rr_depth (one more number); ends the paths whose sample is
/// rejected, whose throughput is zero or overflowed, or that the roulette
/// stops.
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn brdf_stage(world: &World, settings: &TraceSettings, paths: &mut Paths) {
    paths.depth += 1;
    let roulette = paths.depth >= settings.rr_depth;
    let count = paths.len();
    let Paths {
        ended,
        sampler,
        throughput,
        prev_brdf_pdf,
        prev_vertex,
        ray,
        material,
        n,
        v,
        p,
        p_error,
        ng,
        ..
    } = paths;
    let ended = &mut ended[..count];
    let sampler = &mut sampler[..count];
    let throughput = &mut throughput[..count];
    let prev_brdf_pdf = &mut prev_brdf_pdf[..count];
    let prev_vertex = &mut prev_vertex[..count];
    let ray = &mut ray[..count];
    let material = &material[..count];
    let n = &n[..count];
    let v = &v[..count];
    let p = &p[..count];
    let p_error = &p_error[..count];
    let ng = &ng[..count];
    for i in 0..count {
        if ended[i] {
            continue;
        }
        let m = &world.materials()[material[i] as usize];
        let sampler = &mut sampler[i];
        let u0 = sampler.next_1d();
        let (u1, u2) = sampler.next_2d();
        let Some(bs) = brdf::sample_toward(m, n[i], v[i], u0, u1, u2) else {
            ended[i] = true;
            continue;
        };
        let mut beta = throughput[i] * bs.weight;
        prev_brdf_pdf[i] = bs.pdf;
        prev_vertex[i] = ShadingPoint { p: p[i], n: n[i] };
        ray[i] = Ray {
            origin: spawn_origin(p[i], p_error[i], facing(ng[i], bs.l)),
            dir: bs.l,
            tmax: f32::INFINITY,
        };
        let throughput_max = beta.max_element();
        if !(throughput_max > 0.0) || !beta.is_finite() {
            ended[i] = true;
            continue;
        }
        if roulette {
            let q = throughput_max.min(0.95);
            if sampler.next_1d() >= q {
                ended[i] = true;
                continue;
            }
            beta /= q;
        }
        throughput[i] = beta;
    }
}

/// The closest hit of each path's new segment, one ray at a time from the
/// stream; counts them in `rays`.
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn closest_hit_stage(world: &World, paths: &mut Paths, rays: &mut u64) {
    *rays += paths.len() as u64;
    for (ray, hit) in paths.ray.iter().zip(&mut paths.hit) {
        *hit = world.bvh().closest_hit(ray);
    }
}

/// [`brdf_stage`] for a batch whose live paths' materials are all diffuse
/// (`SurfaceMaterial::is_diffuse_only`): the numbers drawn in the same
/// order, the sampling itself in lanes of the chosen width
/// (`diffuse::Scratch::run`), then the segment and Russian roulette per path.
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn diffuse_brdf_stage(
    world: &World,
    settings: &TraceSettings,
    paths: &mut Paths,
    scratch: &mut Scratch,
) {
    paths.depth += 1;
    let roulette = paths.depth >= settings.rr_depth;
    let count = paths.len();
    scratch.resize(count);
    {
        let Paths {
            ended,
            sampler,
            material,
            n,
            throughput,
            ..
        } = &mut *paths;
        let (ended, sampler, material) =
            (&ended[..count], &mut sampler[..count], &material[..count]);
        let (n, throughput) = (&n[..count], &throughput[..count]);
        let Scratch {
            n: sn,
            u1: su1,
            u2: su2,
            pdf_scale,
            diffuse,
            throughput: st,
            ..
        } = &mut *scratch;
        let [nx, ny, nz] = sn;
        let (nx, ny, nz) = (&mut nx[..count], &mut ny[..count], &mut nz[..count]);
        let [dr, dg, db] = diffuse;
        let (dr, dg, db) = (&mut dr[..count], &mut dg[..count], &mut db[..count]);
        let [tr, tg, tb] = st;
        let (tr, tg, tb) = (&mut tr[..count], &mut tg[..count], &mut tb[..count]);
        let (su1, su2, pdf_scale) = (
            &mut su1[..count],
            &mut su2[..count],
            &mut pdf_scale[..count],
        );
        for i in 0..count {
            if ended[i] {
                continue;
            }
            let m = &world.materials()[material[i] as usize];
            let sampler = &mut sampler[i];
            // u0 picks the lobe: always the diffuse one here, but drawn all the same.
            let _u0 = sampler.next_1d();
            let (u1, u2) = sampler.next_2d();
            (nx[i], ny[i], nz[i]) = (n[i].x, n[i].y, n[i].z);
            (dr[i], dg[i], db[i]) = (m.diffuse.x, m.diffuse.y, m.diffuse.z);
            let t = throughput[i];
            (tr[i], tg[i], tb[i]) = (t.x, t.y, t.z);
            su1[i] = u1;
            su2[i] = u2;
            pdf_scale[i] = m.diffuse_pdf_scale();
        }
    }
    scratch.run(settings.simd);
    for i in 0..count {
        if paths.ended[i] {
            continue;
        }
        if !scratch.valid[i] {
            paths.ended[i] = true;
            continue;
        }
        let l = Vec3::new(scratch.l[0][i], scratch.l[1][i], scratch.l[2][i]);
        let mut beta = Vec3::new(scratch.beta[0][i], scratch.beta[1][i], scratch.beta[2][i]);
        paths.prev_brdf_pdf[i] = scratch.pdf[i];
        paths.prev_vertex[i] = ShadingPoint {
            p: paths.p[i],
            n: paths.n[i],
        };
        paths.ray[i] = Ray {
            origin: spawn_origin(paths.p[i], paths.p_error[i], facing(paths.ng[i], l)),
            dir: l,
            tmax: f32::INFINITY,
        };
        let throughput_max = beta.max_element();
        if !(throughput_max > 0.0) || !beta.is_finite() {
            paths.ended[i] = true;
            continue;
        }
        if roulette {
            let q = throughput_max.min(0.95);
            if paths.sampler[i].next_1d() >= q {
                paths.ended[i] = true;
                continue;
            }
            beta /= q;
        }
        paths.throughput[i] = beta;
    }
}
