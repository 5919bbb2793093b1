//! The wavefront's batch of paths (structure of arrays) and its stages, each
//! run over every path still alive. A stage does, per path, the same f32
//! operations in the same order whatever the batch, and draws from the
//! path's sampler in the order `wavefront.rs` states, so a path's radiance
//! depends on its pixel and sample index alone (see `wavefront.rs`).
//!
//! Next-event estimation: one light per vertex chosen by
//! `World::light_sampler` ([`one_light_stage`]), or, under the benchmark
//! switch `ILLUM_LIGHT_SAMPLER=all`, every light ([`every_delta_light_stage`],
//! [`every_area_light_stage`]); the light terms are `estimator.rs`'s.

use super::TraceSettings;
use super::area::AreaBlock;
use super::diffuse::Scratch;
use super::estimator::{
    Vertex, add, area_light_ray, delta_light_ray, light_pdf_of_hit, power_heuristic,
};
use crate::area_light::AreaLight;
use crate::brdf;
use crate::float_error::spawn_origin;
use crate::geometry::facing;
use crate::intersect::{Hit, Ray};
use crate::light_sampler::{LightRef, ShadingPoint};
use crate::sampler::Sampler;
use crate::scene::Rgb;
use crate::world::{NO_LIGHT, World};
use glam::Vec3;
use std::ops::Range;

/// The paths of a batch, one entry per path in every vector (`vertex` and
/// `material` are the path's current vertex, written by [`surface_stage`]
/// and read until [`brdf_stage`]; they may be longer than the batch, and
/// their entries are dead outside a bounce). A path that ends is marked
/// `ended`, skipped by the later stages of its bounce, and removed at the
/// bounce's end, in the BRDF stage's loop ([`keep_path`]).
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
    /// sampler's pmf there in the emission's MIS weight; unread for the
    /// camera ray.
    prev_vertex: Vec<ShadingPoint>,
    /// The current vertex, one struct a path: every stage that reads it
    /// reads most of its fields together.
    vertex: Vec<Vertex>,
    material: Vec<u32>,
    /// Set by a stage where the path ends; the BRDF stage removes it.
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
        // The vertex fields are written before they are read, each bounce:
        // only their length matters here.
        if self.vertex.len() < count {
            self.vertex.resize(count, Vertex::default());
            self.material.resize(count, 0);
        }
        self.ended.clear();
        self.ended.resize(count, false);
    }

    /// Keeps the first `kept` paths, those the BRDF stage compacted to the
    /// front of the batch (`keep_path`), all alive.
    fn truncate(&mut self, kept: usize) {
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
    let mut area = Box::<AreaBlock>::default();
    loop {
        surface_stage(world, settings, paths);
        queue.clear();
        let lights = world.light_sampler();
        if lights.samples_every_light() {
            if !world.lights().is_empty() {
                every_delta_light_stage(world, paths, &mut queue, rays);
            }
            if !world.area_lights().is_empty() {
                every_area_light_stage(world, settings, paths, &mut area, &mut queue, rays);
            }
        } else if !lights.is_empty() {
            one_light_stage(world, settings, paths, &mut area, &mut queue, rays);
        }
        shadow_stage(world, paths, &queue);
        let diffuse_only = (0..paths.len()).all(|i| {
            paths.ended[i] || world.materials()[paths.material[i] as usize].is_diffuse_only()
        });
        if diffuse_only {
            diffuse_brdf_stage(world, settings, paths, &mut scratch, emit);
        } else {
            brdf_stage(world, settings, paths, emit);
        }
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
        vertex,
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
    let vertex = &mut vertex[..count];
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
                // solid angle (MODEL.md "Local and global modes").
                let cos_light = -sp.ng.dot(ray.dir);
                let pmf = world
                    .light_sampler()
                    .pmf(&prev_vertex[i], LightRef::Area(light));
                let light_pdf =
                    light_pdf_of_hit(&world.area_lights()[light as usize], pmf, hit.t, cos_light);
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
        vertex[i] = Vertex {
            p: sp.p,
            p_error: sp.p_error,
            ng: sp.ng,
            n: normal,
            v: to_eye,
        };
        material[i] = sp.material;
    }
}

/// Queues the shadow ray of path `path` with its contribution, and counts
/// it in `rays`: also where `ray` is `None`, the two ends coinciding and no
/// ray cast, as `World::mutual_visibility` counts one.
#[inline(always)]
fn queue_shadow_ray(
    queue: &mut Vec<ShadowRay>,
    rays: &mut u64,
    path: usize,
    ray: Option<Ray>,
    contribution: Rgb,
) {
    *rays += 1;
    if let Some(ray) = ray {
        queue.push(ShadowRay {
            path: path as u32,
            ray,
            contribution,
        });
    }
}

/// Queues the shadow rays of the area block's terms (`AreaBlock::flush`),
/// each with its path's throughput times the term, counting them, as
/// [`queue_shadow_ray`] does for the scalar terms.
#[inline(always)]
fn flush_area_block(
    area: &mut AreaBlock,
    settings: &TraceSettings,
    queue: &mut Vec<ShadowRay>,
    rays: &mut u64,
    throughput: &[Rgb],
) {
    area.flush(settings.simd, |i, ray, term| {
        queue_shadow_ray(queue, rays, i, ray, throughput[i] * term)
    });
}

/// Next-event estimation from ONE light per path, chosen by
/// `World::light_sampler` at the vertex (its position and shading normal)
/// with probability p: four numbers drawn from the path's sampler whichever
/// light is chosen (the choice, then u0, (u1, u2) for a point on an area
/// light), so that the later draws do not depend on the choice; a delta
/// light's term is divided by p, an area light's MIS-weighted with p in its
/// density. Each term that reaches a shadow ray queues it. Run only where
/// the world has lights.
///
/// The area-light terms of the paths whose material is diffuse-only and
/// whose light is made of triangles run in lanes of the chosen width, in
/// blocks of 64 (`area::AreaBlock`: the same terms bit for bit), and queue
/// their rays as each block is full and at the end, after the scalar
/// terms taken meanwhile (a path queues one ray at most, so the order
/// changes no sum).
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn one_light_stage(
    world: &World,
    settings: &TraceSettings,
    paths: &mut Paths,
    area: &mut AreaBlock,
    queue: &mut Vec<ShadowRay>,
    rays: &mut u64,
) {
    let count = paths.len();
    let Paths {
        ended,
        sampler,
        material,
        vertex,
        throughput,
        ..
    } = paths;
    let ended = &ended[..count];
    let sampler = &mut sampler[..count];
    let material = &material[..count];
    let vertex = &vertex[..count];
    let throughput = &throughput[..count];
    let lights = world.light_sampler();
    // With one light the choice does not read its number.
    let choice = lights.len() > 1;
    for i in 0..count {
        if ended[i] {
            continue;
        }
        let m = &world.materials()[material[i] as usize];
        let at = &vertex[i];
        let sampler = &mut sampler[i];
        // The four numbers are drawn in order whichever light is chosen,
        // but only those read are computed: the choice where there is one
        // to make, the point's three for an area light.
        let u_choice = if choice {
            sampler.next_1d()
        } else {
            sampler.skip_1d();
            0.0
        };
        let shading = ShadingPoint { p: at.p, n: at.n };
        match lights.sample(&shading, u_choice) {
            Some((LightRef::Area(l), pmf)) => {
                let u0 = sampler.next_1d();
                let (u1, u2) = sampler.next_2d();
                let light = &world.area_lights()[l as usize];
                if area.take(i, light, pmf, m, at, (u0, u1, u2)) {
                    if area.is_full() {
                        flush_area_block(area, settings, queue, rays, throughput);
                    }
                    continue;
                }
                if let Some((ray, term)) = area_light_ray(light, pmf, m, at, (u0, u1, u2)) {
                    queue_shadow_ray(queue, rays, i, ray, throughput[i] * term);
                }
            }
            chosen => {
                sampler.skip_1d();
                sampler.skip_2d();
                if let Some((LightRef::Delta(l), pmf)) = chosen {
                    let light = &world.lights()[l as usize];
                    if let Some((ray, term)) = delta_light_ray(light, m, at) {
                        queue_shadow_ray(queue, rays, i, Some(ray), throughput[i] * (term / pmf));
                    }
                }
            }
        }
    }
    flush_area_block(area, settings, queue, rays, throughput);
}

/// Next-event estimation from every delta light (point, spot, directional;
/// no MIS), under `ILLUM_LIGHT_SAMPLER=all`: each light that reflects
/// something toward v queues its shadow ray. Draws nothing from the samplers.
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn every_delta_light_stage(
    world: &World,
    paths: &Paths,
    queue: &mut Vec<ShadowRay>,
    rays: &mut u64,
) {
    let count = paths.len();
    let ended = &paths.ended[..count];
    let material = &paths.material[..count];
    let vertex = &paths.vertex[..count];
    let throughput = &paths.throughput[..count];
    for i in 0..count {
        if ended[i] {
            continue;
        }
        let m = &world.materials()[material[i] as usize];
        for light in world.lights() {
            if let Some((ray, term)) = delta_light_ray(light, m, &vertex[i]) {
                queue_shadow_ray(queue, rays, i, Some(ray), throughput[i] * term);
            }
        }
    }
}

/// Next-event estimation from one point on each area light (three numbers
/// from the path's sampler per light, p = 1), MIS-weighted (power heuristic)
/// against BRDF sampling, under `ILLUM_LIGHT_SAMPLER=all` (and in a scene
/// of one light): a finite contribution queues its shadow ray.
///
/// Where every area light is made of triangles, the terms of the paths
/// whose material is diffuse-only run in lanes of the chosen width, in
/// blocks of 64 (`area::AreaBlock`: the same terms bit for bit), and queue
/// their rays as each block is full and at the end, each path's in light
/// order (so each path's sum is added in the same order; other paths' rays
/// between change none).
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn every_area_light_stage(
    world: &World,
    settings: &TraceSettings,
    paths: &mut Paths,
    area: &mut AreaBlock,
    queue: &mut Vec<ShadowRay>,
    rays: &mut u64,
) {
    let count = paths.len();
    let Paths {
        ended,
        sampler,
        material,
        vertex,
        throughput,
        ..
    } = paths;
    let ended = &ended[..count];
    let sampler = &mut sampler[..count];
    let material = &material[..count];
    let vertex = &vertex[..count];
    let throughput = &throughput[..count];
    let lights = world.area_lights();
    let meshes_only = lights.iter().all(AreaLight::is_made_of_triangles);
    for i in 0..count {
        if ended[i] {
            continue;
        }
        let m = &world.materials()[material[i] as usize];
        // All of the path's lights in lanes, or none.
        let in_lanes = meshes_only && m.is_diffuse_only();
        let sampler = &mut sampler[i];
        for light in lights {
            let u0 = sampler.next_1d();
            let (u1, u2) = sampler.next_2d();
            let u = (u0, u1, u2);
            if in_lanes && area.take(i, light, 1.0, m, &vertex[i], u) {
                if area.is_full() {
                    flush_area_block(area, settings, queue, rays, throughput);
                }
                continue;
            }
            if let Some((ray, term)) = area_light_ray(light, 1.0, m, &vertex[i], u) {
                queue_shadow_ray(queue, rays, i, ray, throughput[i] * term);
            }
        }
    }
    flush_area_block(area, settings, queue, rays, throughput);
}

/// Traces the queued shadow rays, in queue order, adding each unoccluded
/// one's contribution to its path (per path, the queue holds the one
/// light's ray, or under `ILLUM_LIGHT_SAMPLER=all` the delta lights' rays in
/// light order, then the area lights'). The stages that queued them counted
/// them.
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
/// stops; and compaction, in the same loop: each path that ended (in this
/// bounce's earlier stages or here) goes to `emit(pixel, radiance)`, each
/// that goes on writes its next segment's state into the first free slot
/// ([`keep_path`]), so no pass moves it again.
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn brdf_stage(
    world: &World,
    settings: &TraceSettings,
    paths: &mut Paths,
    emit: &mut impl FnMut(u32, Rgb),
) {
    paths.depth += 1;
    let roulette = paths.depth >= settings.rr_depth;
    let count = paths.len();
    let mut kept = 0;
    {
        let Paths {
            pixel,
            ended,
            sampler,
            throughput,
            radiance,
            prev_brdf_pdf,
            prev_vertex,
            ray,
            material,
            vertex,
            ..
        } = &mut *paths;
        let (pixel, ended, sampler) = (&mut pixel[..count], &ended[..count], &mut sampler[..count]);
        let (throughput, radiance) = (&mut throughput[..count], &mut radiance[..count]);
        let prev_brdf_pdf = &mut prev_brdf_pdf[..count];
        let prev_vertex = &mut prev_vertex[..count];
        let ray = &mut ray[..count];
        let material = &material[..count];
        let vertex = &vertex[..count];
        for i in 0..count {
            if ended[i] {
                emit(pixel[i], radiance[i]);
                continue;
            }
            let m = &world.materials()[material[i] as usize];
            let at = &vertex[i];
            let path_sampler = &mut sampler[i];
            let u0 = path_sampler.next_1d();
            let (u1, u2) = path_sampler.next_2d();
            let Some(bs) = brdf::sample_toward(m, at.n, at.v, u0, u1, u2) else {
                emit(pixel[i], radiance[i]);
                continue;
            };
            let beta = throughput[i] * bs.weight;
            let Some(beta) = goes_on(beta, roulette, path_sampler) else {
                emit(pixel[i], radiance[i]);
                continue;
            };
            // The path goes on, from slot `kept` ≤ i.
            throughput[kept] = beta;
            prev_brdf_pdf[kept] = bs.pdf;
            prev_vertex[kept] = ShadingPoint { p: at.p, n: at.n };
            ray[kept] = next_segment(at, bs.l);
            keep_path(pixel, sampler, radiance, i, kept);
            kept += 1;
        }
    }
    paths.truncate(kept);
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
/// (`diffuse::Scratch::run`), then the segment, Russian roulette and
/// compaction per path.
#[inline(never)] // a stage: one call a bounce, and its own line in a profile
fn diffuse_brdf_stage(
    world: &World,
    settings: &TraceSettings,
    paths: &mut Paths,
    scratch: &mut Scratch,
    emit: &mut impl FnMut(u32, Rgb),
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
            vertex,
            throughput,
            ..
        } = &mut *paths;
        let (ended, sampler, material) =
            (&ended[..count], &mut sampler[..count], &material[..count]);
        let (vertex, throughput) = (&vertex[..count], &throughput[..count]);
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
            // u0 picks the lobe: always the diffuse one here, so it is
            // skipped (not computed), the later draws unchanged.
            sampler.skip_1d();
            let (u1, u2) = sampler.next_2d();
            let n = vertex[i].n;
            (nx[i], ny[i], nz[i]) = (n.x, n.y, n.z);
            (dr[i], dg[i], db[i]) = (m.diffuse.x, m.diffuse.y, m.diffuse.z);
            let t = throughput[i];
            (tr[i], tg[i], tb[i]) = (t.x, t.y, t.z);
            su1[i] = u1;
            su2[i] = u2;
            pdf_scale[i] = m.diffuse_pdf_scale();
        }
    }
    scratch.run(settings.simd);
    let mut kept = 0;
    {
        let Paths {
            pixel,
            ended,
            sampler,
            throughput,
            radiance,
            prev_brdf_pdf,
            prev_vertex,
            ray,
            vertex,
            ..
        } = &mut *paths;
        let (pixel, ended, sampler) = (&mut pixel[..count], &ended[..count], &mut sampler[..count]);
        let (throughput, radiance) = (&mut throughput[..count], &mut radiance[..count]);
        let prev_brdf_pdf = &mut prev_brdf_pdf[..count];
        let prev_vertex = &mut prev_vertex[..count];
        let ray = &mut ray[..count];
        let vertex = &vertex[..count];
        for i in 0..count {
            if ended[i] || !scratch.valid[i] {
                emit(pixel[i], radiance[i]);
                continue;
            }
            let l = Vec3::new(scratch.l[0][i], scratch.l[1][i], scratch.l[2][i]);
            let beta = Vec3::new(scratch.beta[0][i], scratch.beta[1][i], scratch.beta[2][i]);
            let Some(beta) = goes_on(beta, roulette, &mut sampler[i]) else {
                emit(pixel[i], radiance[i]);
                continue;
            };
            // The path goes on, from slot `kept` ≤ i.
            let at = &vertex[i];
            throughput[kept] = beta;
            prev_brdf_pdf[kept] = scratch.pdf[i];
            prev_vertex[kept] = ShadingPoint { p: at.p, n: at.n };
            ray[kept] = next_segment(at, l);
            keep_path(pixel, sampler, radiance, i, kept);
            kept += 1;
        }
    }
    paths.truncate(kept);
}

/// Whether a path whose throughput becomes `beta` at this bounce goes on,
/// and its throughput if it does, for both BRDF stages: it ends where `beta`
/// is zero or overflowed, or where Russian roulette (where `roulette`:
/// depth ≥ rr_depth) stops it, by Mitsuba's rule: it goes on with
/// probability q = min(max β, 0.95), one number from its sampler, and
/// β /= q.
#[inline(always)]
fn goes_on(mut beta: Rgb, roulette: bool, sampler: &mut Sampler) -> Option<Rgb> {
    let throughput_max = beta.max_element();
    if !(throughput_max > 0.0) || !beta.is_finite() {
        return None;
    }
    if roulette {
        let q = throughput_max.min(0.95);
        if sampler.next_1d() >= q {
            return None;
        }
        beta /= q;
    }
    Some(beta)
}

/// The path's next segment, from the vertex `at` toward the sampled
/// direction `l` (its origin offset off the surface to the side `l` leaves
/// by, `world::spawn_origin`).
#[inline(always)]
fn next_segment(at: &Vertex, l: Vec3) -> Ray {
    Ray {
        origin: spawn_origin(at.p, at.p_error, facing(at.ng, l)),
        dir: l,
        tmax: f32::INFINITY,
    }
}

/// Compaction, in the BRDF stages' loop: moves what a path that goes on
/// keeps but the BRDF stage does not write itself (its pixel, sampler and
/// radiance) from slot `i` to slot `kept` ≤ i, so that the paths still
/// alive stay in order at the front of the batch.
#[inline(always)]
fn keep_path(
    pixel: &mut [u32],
    sampler: &mut [Sampler],
    radiance: &mut [Rgb],
    i: usize,
    kept: usize,
) {
    if kept != i {
        pixel[kept] = pixel[i];
        sampler.swap(kept, i);
        radiance[kept] = radiance[i];
    }
}
