//! Fixed sets of rays over a triangle mesh, for the ray-casting benchmarks
//! (`benches/rays.rs`) and the test that holds our traversal to obvhs's
//! (`tests/bvh_against_obvhs.rs`): issue #5's camera, diffuse-bounce and
//! shadow rays, and obvhs's own traversal of the same CWBVH as the baseline.
//!
//! - camera: n×n pinhole rays through pixel centres, from a camera that
//!   frames the whole model (40° field of view, from the front, right, above);
//! - diffuse: from every camera hit, one cosine-distributed direction about
//!   the geometric normal facing the camera (the rays of a path tracer's
//!   first bounce), unbounded;
//! - shadow: from every camera hit that faces it, towards a point light
//!   above the model, bounded by the light.
//!
//! Secondary origins are spawned as the renderer spawns its rays
//! (`float_error::spawn_origin`: off the surface by the hit point's
//! rounding-error bound, scale-independent).

use crate::bvh::Bvh;
use crate::float_error::{barycentric_error, spawn_origin};
use crate::intersect::{PreparedRay, Primitive, Ray, intersect_triangle};
use crate::rng::Rng;
use glam::{Vec3, Vec3A};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Rays a thread takes at a time from the shared counter (and the chunk the
/// packet queries below go through).
pub const BLOCK: usize = 1024;

/// Runs `f` on every ray on exactly `threads` threads (`std::thread::scope`;
/// blocks of [`BLOCK`] rays handed out by an atomic counter) and returns the sum of
/// what it returned, so that the work cannot be optimised away.
pub fn trace_all(rays: &[Ray], threads: usize, f: &(dyn Fn(&Ray) -> usize + Sync)) -> usize {
    trace_blocks(rays, threads, &|block| block.iter().map(f).sum())
}

/// [`trace_all`] with `f` taking a whole block of up to [`BLOCK`] consecutive
/// rays (for the packet queries, which take them 8 at a time).
pub fn trace_blocks(rays: &[Ray], threads: usize, f: &(dyn Fn(&[Ray]) -> usize + Sync)) -> usize {
    let next = AtomicUsize::new(0);
    let sum = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                let mut local = 0;
                loop {
                    let start = next.fetch_add(BLOCK, Ordering::Relaxed);
                    if start >= rays.len() {
                        break;
                    }
                    local += f(&rays[start..(start + BLOCK).min(rays.len())]);
                }
                sum.fetch_add(local, Ordering::Relaxed);
            });
        }
    });
    sum.load(Ordering::Relaxed)
}

/// The median of timings (the upper one of an even count).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Closest hits of a block of rays as packets (`Bvh::closest_hits`), summed
/// as the single-ray benchmarks sum them (bit 0 of each primitive hit).
pub fn closest_hits_packets(bvh: &Bvh, rays: &[Ray]) -> usize {
    let mut hits = [None; BLOCK];
    let mut sum = 0;
    for chunk in rays.chunks(BLOCK) {
        let out = &mut hits[..chunk.len()];
        bvh.closest_hits(chunk, out);
        sum += out
            .iter()
            .map(|h| h.map_or(0, |h| h.prim as usize & 1))
            .sum::<usize>();
    }
    sum
}

/// Occlusion of a block of rays as packets (`Bvh::occluded_each`), counted.
pub fn occluded_packets(bvh: &Bvh, rays: &[Ray]) -> usize {
    let mut blocked = [false; BLOCK];
    let mut sum = 0;
    for chunk in rays.chunks(BLOCK) {
        let out = &mut blocked[..chunk.len()];
        bvh.occluded_each(chunk, out);
        sum += out.iter().filter(|b| **b).count();
    }
    sum
}

/// An OBJ file's triangles (positions only), in file order.
pub fn load_triangles(path: &Path) -> Result<Vec<Primitive>, String> {
    let options = tobj::LoadOptions {
        triangulate: true,
        ..Default::default()
    };
    let (models, _) =
        tobj::load_obj(path, &options).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut prims = Vec::new();
    for m in &models {
        let p = &m.mesh.positions;
        let v = |i: u32| {
            Vec3::new(
                p[3 * i as usize],
                p[3 * i as usize + 1],
                p[3 * i as usize + 2],
            )
        };
        for t in m.mesh.indices.chunks_exact(3) {
            prims.push(Primitive::Triangle([v(t[0]), v(t[1]), v(t[2])]));
        }
    }
    Ok(prims)
}

/// The three ray sets of one model.
pub struct RaySets {
    pub camera: Vec<Ray>,
    pub diffuse: Vec<Ray>,
    pub shadow: Vec<Ray>,
}

fn triangle_bounds(prims: &[Primitive]) -> (Vec3, Vec3) {
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for p in prims {
        if let Primitive::Triangle(v) = p {
            for x in v {
                lo = lo.min(*x);
                hi = hi.max(*x);
            }
        }
    }
    (lo, hi)
}

/// The camera, diffuse and shadow rays of a triangle model (see the module
/// comment), with `n`×`n` camera rays. Deterministic.
pub fn ray_sets(prims: &[Primitive], bvh: &Bvh, n: usize) -> RaySets {
    let (lo, hi) = triangle_bounds(prims);
    let center = 0.5 * (lo + hi);
    let radius = 0.5 * (hi - lo).length();
    let fov = 40f32.to_radians();
    let forward = -Vec3::new(0.6, 0.45, 1.0).normalize();
    let eye = center - forward * (radius / (0.5 * fov).sin()) * 1.05;
    let right = forward.cross(Vec3::Y).normalize();
    let up = right.cross(forward);
    let half = (0.5 * fov).tan();
    let camera: Vec<Ray> = (0..n * n)
        .map(|i| {
            let (x, y) = ((i % n) as f32, (i / n) as f32);
            let u = (2.0 * (x + 0.5) / n as f32 - 1.0) * half;
            let v = (1.0 - 2.0 * (y + 0.5) / n as f32) * half;
            Ray::infinite(eye, (forward + u * right + v * up).normalize())
        })
        .collect();
    let light = center + Vec3::Y * (1.5 * radius) + Vec3::X * (0.3 * radius);

    let (mut diffuse, mut shadow) = (Vec::new(), Vec::new());
    for (i, r) in camera.iter().enumerate() {
        let Some(h) = bvh.closest_hit(r) else {
            continue;
        };
        let Primitive::Triangle([a, b, c]) = prims[h.prim as usize] else {
            continue;
        };
        let p = (1.0 - h.b1 - h.b2) * a + h.b1 * b + h.b2 * c;
        let mut ng = (b - a).cross(c - a).normalize();
        if ng.dot(r.dir) > 0.0 {
            ng = -ng;
        }
        // Spawned as the renderer spawns its rays: off the surface by the
        // point's rounding-error bound (`float_error::spawn_origin`).
        let p_error = barycentric_error(a, b, c, 1.0 - h.b1 - h.b2, h.b1, h.b2);
        let o = spawn_origin(p, p_error, ng);
        // Cosine-distributed about ng, as the BRDF's diffuse lobe samples it.
        let mut rng = Rng::new(5, i as u64, 0);
        let (u0, u1) = rng.next_2d();
        let d = crate::brdf::direction_about(ng, (1.0 - u0).max(0.0).sqrt(), u1);
        diffuse.push(Ray::infinite(o, d));
        let to_light = light - o;
        if ng.dot(to_light) > 0.0 {
            shadow.push(Ray::new(o, to_light, 1.0));
        }
    }
    RaySets {
        camera,
        diffuse,
        shadow,
    }
}

/// obvhs 0.4's own traversal (`CwBvh::ray_traverse`, `ray_traverse_miss`) of
/// the same CWBVH, with our watertight triangle test on the triangles copied
/// into slot order (the best layout for its per-primitive closure).
pub struct ObvhsBaseline<'a> {
    bvh: &'a Bvh,
    slot_triangles: Vec<[[f32; 4]; 3]>,
}

impl<'a> ObvhsBaseline<'a> {
    /// `prims` must be the triangles `bvh` was built over (triangles only).
    pub fn new(bvh: &'a Bvh, prims: &[Primitive]) -> ObvhsBaseline<'a> {
        let slot_triangles = bvh
            .cwbvh()
            .primitive_indices
            .iter()
            .map(|&i| match prims[i as usize] {
                Primitive::Triangle(t) => t.map(|v| [v.x, v.y, v.z, 0.0]),
                _ => panic!("ObvhsBaseline: triangle meshes only"),
            })
            .collect();
        ObvhsBaseline {
            bvh,
            slot_triangles,
        }
    }

    fn triangle(&self, slot: usize, ray: &PreparedRay, tmax: f32) -> Option<(f32, f32, f32)> {
        let t = &self.slot_triangles[slot];
        intersect_triangle(ray, &t[0], &t[1], &t[2], tmax)
    }

    /// The closest hit: (our primitive index, t).
    pub fn closest_hit(&self, r: &Ray) -> Option<(u32, f32)> {
        let prepared = PreparedRay::new(r)?;
        let cw = self.bvh.cwbvh();
        let ray = obvhs::ray::Ray::new(Vec3A::from(r.origin), Vec3A::from(r.dir), 0.0, r.tmax);
        let mut hit = obvhs::ray::RayHit::none();
        cw.ray_traverse(ray, &mut hit, |ray, slot| {
            self.triangle(slot, &prepared, ray.tmax)
                .map_or(f32::INFINITY, |h| h.0)
        })
        .then(|| (cw.primitive_indices[hit.primitive_id as usize], hit.t))
    }

    /// Whether anything blocks the ray before its tmax.
    pub fn occluded(&self, r: &Ray) -> bool {
        let Some(prepared) = PreparedRay::new(r) else {
            return false;
        };
        let ray = obvhs::ray::Ray::new(Vec3A::from(r.origin), Vec3A::from(r.dir), 0.0, r.tmax);
        !self.bvh.cwbvh().ray_traverse_miss(ray, |ray, slot| {
            self.triangle(slot, &prepared, ray.tmax)
                .map_or(f32::INFINITY, |h| h.0)
        })
    }
}
