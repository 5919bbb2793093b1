//! The wavefront's batch of paths (structure of arrays) and its stages, each
//! run over every path still alive. Each stage does, per path, exactly the
//! f32 operations of the matching lines of `path.rs`, in the same order, and
//! draws from the path's sampler in the same order, so a path's radiance is
//! `path.rs`'s bit for bit (see `wavefront.rs`).

use super::Settings;
use crate::brdf;
use crate::geometry::facing;
use crate::intersect::{Hit, Ray};
use crate::lights::sample_light;
use crate::path::{add, power_heuristic};
use crate::sampler::Sampler;
use crate::scene::Rgb;
use crate::world::{NO_LIGHT, SpawnSide, World, mutual_ray, shadow_ray, spawn_origin};
use glam::Vec3;
use std::ops::Range;

/// The paths of a batch, one entry per path in every vector (the vertex
/// fields are those of the path's current vertex, written by
/// [`surface_stage`] and read until [`brdf_stage`]).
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
    pub fn start(
        &mut self,
        world: &World,
        settings: &Settings,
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
        let eye = world.camera.eye;
        for (fx, fy) in fx.chunks(8).zip(fy.chunks(8)) {
            let mut lanes_x = [x0 as f32; 8];
            let mut lanes_y = [y as f32; 8];
            lanes_x[..fx.len()].copy_from_slice(fx);
            lanes_y[..fy.len()].copy_from_slice(fy);
            let [dx, dy, dz] = world.camera.directions(lanes_x, lanes_y);
            for k in 0..fx.len() {
                self.ray
                    .push(Ray::infinite(eye, Vec3::new(dx[k], dy[k], dz[k])));
            }
        }
        self.hit.clear();
        self.hit.resize(count, None);
        world.bvh.closest_hits(&self.ray, &mut self.hit);
        *rays += count as u64;
        self.throughput.resize(count, Rgb::ONE);
        self.radiance.resize(count, Rgb::ZERO);
        self.prev_brdf_pdf.resize(count, 0.0);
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
    /// ended path's pixel and radiance to `emit`. `vertex`: the vertex
    /// fields are live (between the surface and the BRDF stages) and move
    /// with their paths.
    fn compact(&mut self, vertex: bool, emit: &mut impl FnMut(u32, Rgb)) {
        let mut kept = 0;
        for i in 0..self.len() {
            if self.ended[i] {
                emit(self.pixel[i], self.radiance[i]);
                continue;
            }
            if kept != i {
                self.pixel[kept] = self.pixel[i];
                self.sampler.swap(kept, i);
                self.ray[kept] = self.ray[i];
                self.hit[kept] = self.hit[i];
                self.throughput[kept] = self.throughput[i];
                self.radiance[kept] = self.radiance[i];
                self.prev_brdf_pdf[kept] = self.prev_brdf_pdf[i];
                if vertex {
                    self.p[kept] = self.p[i];
                    self.p_error[kept] = self.p_error[i];
                    self.ng[kept] = self.ng[i];
                    self.n[kept] = self.n[i];
                    self.v[kept] = self.v[i];
                    self.material[kept] = self.material[i];
                }
            }
            kept += 1;
        }
        self.pixel.truncate(kept);
        self.sampler.truncate(kept);
        self.ray.truncate(kept);
        self.hit.truncate(kept);
        self.throughput.truncate(kept);
        self.radiance.truncate(kept);
        self.prev_brdf_pdf.truncate(kept);
        self.ended.truncate(kept);
        self.ended.fill(false);
        if vertex {
            self.p.truncate(kept);
            self.p_error.truncate(kept);
            self.ng.truncate(kept);
            self.n.truncate(kept);
            self.v.truncate(kept);
            self.material.truncate(kept);
        }
    }
}

/// Runs the batch `paths` (just started, [`Paths::start`]) to the end of
/// every path; `emit(pixel, radiance)` receives each path's radiance as it
/// ends, in no particular order.
pub fn trace(
    world: &World,
    settings: &Settings,
    paths: &mut Paths,
    emit: &mut impl FnMut(u32, Rgb),
    rays: &mut u64,
) {
    let mut queue = Vec::new();
    loop {
        surface_stage(world, settings, paths);
        paths.compact(true, emit);
        if paths.is_empty() {
            break;
        }
        queue.clear();
        if !world.lights.is_empty() {
            delta_light_stage(world, paths, &mut queue, rays);
        }
        if !world.area_lights.is_empty() {
            area_light_stage(world, paths, &mut queue, rays);
        }
        shadow_stage(world, paths, &queue);
        brdf_stage(world, settings, paths);
        paths.compact(false, emit);
        if paths.is_empty() {
            break;
        }
        closest_hit_stage(world, paths, rays);
    }
}

/// The light pdf (solid angle, at the shading point) of the area light
/// point a ray reached at distance `t` with cosine `cos_light` there:
/// t²/(cos·area), uniform sampling by area (MODEL.md, "Area lights").
#[inline(always)]
fn area_light_pdf(t: f32, cos_light: f32, area: f32) -> f32 {
    t * t / (cos_light * area)
}

/// The surface point of each path's hit, the emission it sees there
/// (front side only, MIS-weighted against the light sampling that could
/// have found the same point), and the vertex's frame; ends the paths that
/// missed, reached max_depth, or can reflect nothing (a black material, or v
/// in the shading plane).
fn surface_stage(world: &World, settings: &Settings, paths: &mut Paths) {
    let within = settings.within_depth(paths.depth + 1);
    for i in 0..paths.len() {
        let Some(hit) = paths.hit[i] else {
            paths.ended[i] = true;
            continue;
        };
        let ray = &paths.ray[i];
        let sp = world.surface_point(ray, &hit);
        let m = &world.materials[sp.material as usize];
        if m.is_emissive() && sp.ng.dot(ray.dir) < 0.0 {
            let brdf_pdf = paths.prev_brdf_pdf[i];
            let light = world.light_of_prim[hit.prim as usize];
            let weight = if brdf_pdf == 0.0 || light == NO_LIGHT {
                1.0
            } else {
                let cos_light = -sp.ng.dot(ray.dir);
                let light_pdf =
                    area_light_pdf(hit.t, cos_light, world.area_lights[light as usize].area);
                power_heuristic(brdf_pdf, light_pdf)
            };
            add(
                &mut paths.radiance[i],
                paths.throughput[i] * m.emission * weight,
            );
        }
        if !within {
            paths.ended[i] = true;
            continue;
        }
        let v = -ray.dir;
        let n = facing(sp.ns, v);
        if m.is_black() || !(v.dot(n) > 0.0) {
            paths.ended[i] = true;
            continue;
        }
        paths.p[i] = sp.p;
        paths.p_error[i] = sp.p_error;
        paths.ng[i] = sp.ng;
        paths.n[i] = n;
        paths.v[i] = v;
        paths.material[i] = sp.material;
    }
}

/// Next-event estimation from every delta light (point, spot, directional;
/// no MIS): each light that reflects something toward v queues its shadow
/// ray (counted in `rays`). Draws nothing from the samplers.
fn delta_light_stage(world: &World, paths: &Paths, queue: &mut Vec<ShadowRay>, rays: &mut u64) {
    for i in 0..paths.len() {
        let m = &world.materials[paths.material[i] as usize];
        let (p, n, v) = (paths.p[i], paths.n[i], paths.v[i]);
        for light in &world.lights {
            let Some(ls) = sample_light(light, p) else {
                continue;
            };
            let term = brdf::reflected(false, m, n, ls.dir, v, ls.intensity, ls.intensity);
            if term == Rgb::ZERO || !term.is_finite() {
                continue;
            }
            let ray = shadow_ray(
                p,
                paths.p_error[i],
                paths.ng[i],
                SpawnSide::TowardRay,
                ls.dir,
                ls.distance,
            );
            *rays += 1;
            queue.push(ShadowRay {
                path: i as u32,
                ray,
                contribution: paths.throughput[i] * term,
            });
        }
    }
}

/// Next-event estimation from one point on each area light (three numbers
/// from the path's sampler per light), MIS-weighted (power heuristic)
/// against BRDF sampling; a finite contribution queues its shadow ray (and
/// counts it in `rays`, also where the two ends coincide and no ray is cast,
/// as `World::mutual_visibility` does).
fn area_light_stage(world: &World, paths: &mut Paths, queue: &mut Vec<ShadowRay>, rays: &mut u64) {
    for i in 0..paths.len() {
        let m = &world.materials[paths.material[i] as usize];
        let (p, n, v) = (paths.p[i], paths.n[i], paths.v[i]);
        let sampler = &mut paths.sampler[i];
        for light in &world.area_lights {
            let u0 = sampler.next_1d();
            let (u1, u2) = sampler.next_2d();
            let Some(lp) = light.sample_from(p, u0, u1, u2) else {
                continue;
            };
            let Some((f, cos_theta, brdf_pdf)) = brdf::eval_toward(m, n, v, lp.dir) else {
                continue;
            };
            let s = lp.sample;
            let light_pdf = s.pdf_area * lp.distance_squared / lp.cos_light;
            let weight = power_heuristic(light_pdf, brdf_pdf);
            let contribution = f * light.emission * (cos_theta * weight / light_pdf);
            if !contribution.is_finite() {
                continue;
            }
            *rays += 1;
            let Some(ray) = mutual_ray(
                p,
                paths.p_error[i],
                paths.ng[i],
                SpawnSide::TowardRay,
                s.p,
                s.p_error,
                s.n,
            ) else {
                continue;
            };
            queue.push(ShadowRay {
                path: i as u32,
                ray,
                contribution: paths.throughput[i] * contribution,
            });
        }
    }
}

/// Traces the queued shadow rays, in queue order, adding each unoccluded
/// one's contribution to its path (per path, the queue holds the delta
/// lights' rays in light order, then the area lights': `path.rs`'s order of
/// additions). The stages that queued them counted them.
fn shadow_stage(world: &World, paths: &mut Paths, queue: &[ShadowRay]) {
    for shadow in queue {
        if !world.bvh.occluded(&shadow.ray) {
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
fn brdf_stage(world: &World, settings: &Settings, paths: &mut Paths) {
    paths.depth += 1;
    let roulette = paths.depth >= settings.rr_depth;
    for i in 0..paths.len() {
        let m = &world.materials[paths.material[i] as usize];
        let sampler = &mut paths.sampler[i];
        let u0 = sampler.next_1d();
        let (u1, u2) = sampler.next_2d();
        let Some(bs) = brdf::sample_toward(m, paths.n[i], paths.v[i], u0, u1, u2) else {
            paths.ended[i] = true;
            continue;
        };
        let mut throughput = paths.throughput[i] * bs.weight;
        paths.prev_brdf_pdf[i] = bs.pdf;
        paths.ray[i] = Ray {
            origin: spawn_origin(paths.p[i], paths.p_error[i], facing(paths.ng[i], bs.l)),
            dir: bs.l,
            tmax: f32::INFINITY,
        };
        let throughput_max = throughput.max_element();
        if !(throughput_max > 0.0) || !throughput.is_finite() {
            paths.ended[i] = true;
            continue;
        }
        if roulette {
            let q = throughput_max.min(0.95);
            if sampler.next_1d() >= q {
                paths.ended[i] = true;
                continue;
            }
            throughput /= q;
        }
        paths.throughput[i] = throughput;
    }
}

/// The closest hit of each path's new segment, one ray at a time from the
/// stream; counts them in `rays`.
fn closest_hit_stage(world: &World, paths: &mut Paths, rays: &mut u64) {
    *rays += paths.len() as u64;
    for (ray, hit) in paths.ray.iter().zip(&mut paths.hit) {
        *hit = world.bvh.closest_hit(ray);
    }
}
