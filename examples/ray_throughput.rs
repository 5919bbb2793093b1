//! Build time and ray throughput: our traversal vs obvhs's own over the same CWBVH.
//!
//! `cargo run --release --example ray_throughput -- [OBJ ...] [--size N] [--reps R]`
//! (default: kitchen and dragon from ../../shared/assets or /work/shared/assets).
//!
//! Camera rays: N×N pinhole rays from a camera placed to see the whole model.
//! Shadow rays: from each primary hit (point from barycentrics, origin offset
//! along the geometric normal facing the camera) towards a point light above
//! the model, for hits facing the light. Both ray sets are generated once and
//! traced by: ours (`Bvh::closest_hit` / `Bvh::occluded`, with the AVX2 node
//! test where the CPU has it and with the SSE2 one) and obvhs's
//! `CwBvh::ray_traverse` / `ray_traverse_miss` with our watertight triangle test
//! (`intersect_triangle`, on the triangles copied into slot order) as the
//! intersection closure, over the same CWBVH.
//! 1 and 2 threads (`std::thread::scope`, rows handed out in blocks of 8 from an
//! atomic counter). Each figure is the best of `--reps` runs.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use glam::{Vec3, Vec3A};
use illum::bvh::Bvh;
use illum::intersect::{PreparedRay, Primitive, Ray, intersect_triangle, offset_ray_origin};

fn load(path: &str) -> Vec<Primitive> {
    let (models, _) = tobj::load_obj(
        path,
        &tobj::LoadOptions {
            triangulate: true,
            ..Default::default()
        },
    )
    .unwrap_or_else(|e| panic!("{path}: {e}"));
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
    prims
}

fn bounds(prims: &[Primitive]) -> (Vec3, Vec3) {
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

/// Run `f(row)` for all rows on `threads` threads; returns seconds.
fn par_rows(rows: usize, threads: usize, f: impl Fn(usize) + Sync) -> f64 {
    let next = AtomicUsize::new(0);
    let start = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let r0 = next.fetch_add(8, Ordering::Relaxed);
                    if r0 >= rows {
                        break;
                    }
                    for r in r0..(r0 + 8).min(rows) {
                        f(r);
                    }
                }
            });
        }
    });
    start.elapsed().as_secs_f64()
}

fn main() {
    let mut paths = Vec::new();
    let mut size = 1024usize;
    let mut reps = 5usize;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--size" => size = args.next().unwrap().parse().unwrap(),
            "--reps" => reps = args.next().unwrap().parse().unwrap(),
            _ => paths.push(a),
        }
    }
    if paths.is_empty() {
        let dir = ["../../shared/assets", "/work/shared/assets"]
            .into_iter()
            .find(|d| std::path::Path::new(d).join("kitchen.obj").exists())
            .expect("assets not found");
        paths = vec![format!("{dir}/kitchen.obj"), format!("{dir}/dragon.obj")];
    }
    for path in &paths {
        let prims = load(path);
        let name = std::path::Path::new(path)
            .file_stem()
            .unwrap()
            .to_string_lossy()
            .to_string();
        let mut build_times = Vec::new();
        let mut bvh = None;
        for _ in 0..reps.max(3) {
            let t = Instant::now();
            let b = Bvh::build(&prims);
            build_times.push(t.elapsed().as_secs_f64());
            bvh = Some(b);
        }
        build_times.sort_by(f64::total_cmp);
        let bvh = bvh.unwrap();
        let mut bvh_sse = bvh.clone();
        bvh_sse.set_avx2(false);
        let has_avx2 = bvh.clone().set_avx2(true);
        let build = build_times[build_times.len() / 2];

        // Camera: looking at the box center from the front-right-above, fov 40°.
        let (lo, hi) = bounds(&prims);
        let center = 0.5 * (lo + hi);
        let radius = 0.5 * (hi - lo).length();
        let fov = 40f32.to_radians();
        let fwd = -Vec3::new(0.6, 0.45, 1.0).normalize();
        let eye = center - fwd * (radius / (0.5 * fov).sin()) * 1.05;
        let right = fwd.cross(Vec3::Y).normalize();
        let up = right.cross(fwd);
        let half = (0.5 * fov).tan();
        let n = size;
        let camera_rays: Vec<Ray> = (0..n * n)
            .map(|i| {
                let (x, y) = ((i % n) as f32, (i / n) as f32);
                let u = (2.0 * (x + 0.5) / n as f32 - 1.0) * half;
                let v = (1.0 - 2.0 * (y + 0.5) / n as f32) * half;
                Ray::infinite(eye, (fwd + u * right + v * up).normalize())
            })
            .collect();
        let light = center + Vec3::Y * (1.5 * radius) + Vec3::X * (0.3 * radius);

        // Reference hits (ours) to generate the shadow rays.
        let hits: Vec<_> = camera_rays.iter().map(|r| bvh.closest_hit(r)).collect();
        let mut shadow_rays = Vec::new();
        for (r, h) in camera_rays.iter().zip(&hits) {
            let Some(h) = h else { continue };
            let Primitive::Triangle([a, b, c]) = prims[h.prim as usize] else {
                continue;
            };
            let p = (1.0 - h.b1 - h.b2) * a + h.b1 * b + h.b2 * c;
            let mut ng = (b - a).cross(c - a).normalize();
            if ng.dot(r.dir) > 0.0 {
                ng = -ng;
            }
            let o = offset_ray_origin(p, ng);
            let l = light - o;
            if ng.dot(l) > 0.0 {
                shadow_rays.push(Ray::new(o, l, 1.0));
            }
        }
        let hit_count = hits.iter().filter(|h| h.is_some()).count();
        let shadow_unique = shadow_rays.len();
        // Time at least ~1M shadow rays per run (the set repeated), so that a
        // run is not over in a few milliseconds.
        let copies = (n * n).div_ceil(shadow_unique.max(1));
        let shadow_rays: Vec<Ray> = std::iter::repeat_n(&shadow_rays, copies)
            .flatten()
            .copied()
            .collect();

        // Sanity: obvhs closest agrees with ours on the primitive hit.
        let cw = bvh.cwbvh();
        // obvhs's baseline gets our watertight triangle test on the best layout
        // for a per-primitive closure: the triangles in slot order, contiguous.
        let slot_tris: Vec<[[f32; 4]; 3]> = cw
            .primitive_indices
            .iter()
            .map(|&i| match prims[i as usize] {
                Primitive::Triangle(t) => t.map(|v| [v.x, v.y, v.z, 0.0]),
                _ => unreachable!("triangle meshes only"),
            })
            .collect();
        let tri = |id: usize, pr: &PreparedRay, tmax: f32| {
            let t = &slot_tris[id];
            intersect_triangle(pr, &t[0], &t[1], &t[2], tmax)
        };
        let obvhs_closest = |r: &Ray| -> Option<(usize, f32, f32, f32)> {
            let pr = PreparedRay::new(r)?;
            let ray = obvhs::ray::Ray::new(Vec3A::from(r.origin), Vec3A::from(r.dir), 0.0, r.tmax);
            let mut hit = obvhs::ray::RayHit::none();
            let mut bary = (0.0, 0.0);
            if cw.ray_traverse(ray, &mut hit, |ray, id| match tri(id, &pr, ray.tmax) {
                Some((t, b1, b2)) => {
                    bary = (b1, b2);
                    t
                }
                None => f32::INFINITY,
            }) {
                Some((hit.primitive_id as usize, hit.t, bary.0, bary.1))
            } else {
                None
            }
        };
        let obvhs_occluded = |r: &Ray| -> bool {
            let Some(pr) = PreparedRay::new(r) else {
                return false;
            };
            let ray = obvhs::ray::Ray::new(Vec3A::from(r.origin), Vec3A::from(r.dir), 0.0, r.tmax);
            !cw.ray_traverse_miss(ray, |ray, id| {
                tri(id, &pr, ray.tmax).map_or(f32::INFINITY, |h| h.0)
            })
        };
        let mut disagree = 0;
        for (r, h) in camera_rays.iter().zip(&hits).step_by(7) {
            let o = obvhs_closest(r).map(|o| cw.primitive_indices[o.0]);
            if o != h.map(|h| h.prim) {
                disagree += 1;
            }
        }
        let shadow_blocked = shadow_rays[..shadow_unique]
            .iter()
            .filter(|r| bvh.occluded(r))
            .count();
        let obvhs_blocked = shadow_rays[..shadow_unique]
            .iter()
            .filter(|r| obvhs_occluded(r))
            .count();
        println!(
            "\n{name}: {} triangles, build median {build:.3} s (min {:.3}, max {:.3}), {} nodes, depth {}; \
             camera hits {hit_count}/{}; shadow rays {}, blocked: ours {shadow_blocked}, obvhs {obvhs_blocked}; \
             closest-hit primitive disagreements with obvhs (every 7th ray): {disagree}\n",
            prims.len(),
            build_times[0],
            build_times[build_times.len() - 1],
            bvh.node_count(),
            bvh.depth(),
            n * n,
            shadow_unique
        );

        println!(
            "| scene | rays | threads | ours AVX2 Mrays/s | ours SSE2 Mrays/s | obvhs Mrays/s |"
        );
        println!("|---|---|---|---|---|---|");
        let sink = AtomicUsize::new(0);
        let cam_rows = n;
        let sh_rows = shadow_rays.len().div_ceil(n);
        let camera = |b: &Bvh, row: usize| {
            let mut c = 0;
            for r in &camera_rays[row * n..(row + 1) * n] {
                c += b.closest_hit(r).map_or(0, |h| h.prim as usize & 1);
            }
            sink.fetch_add(c, Ordering::Relaxed);
        };
        let camera_obvhs = |row: usize| {
            let mut c = 0;
            for r in &camera_rays[row * n..(row + 1) * n] {
                c += obvhs_closest(r).map_or(0, |h| h.0 & 1);
            }
            sink.fetch_add(c, Ordering::Relaxed);
        };
        let shadow = |b: &Bvh, row: usize| {
            let mut c = 0;
            for r in &shadow_rays[row * n..((row + 1) * n).min(shadow_rays.len())] {
                c += b.occluded(r) as usize;
            }
            sink.fetch_add(c, Ordering::Relaxed);
        };
        let shadow_obvhs = |row: usize| {
            let mut c = 0;
            for r in &shadow_rays[row * n..((row + 1) * n).min(shadow_rays.len())] {
                c += obvhs_occluded(r) as usize;
            }
            sink.fetch_add(c, Ordering::Relaxed);
        };
        for threads in [1, 2] {
            // Interleave the three so that a change in machine load hits all alike.
            let (mut a, mut s2, mut o) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
            for _ in 0..reps {
                a = a.min(par_rows(cam_rows, threads, |row| camera(&bvh, row)));
                s2 = s2.min(par_rows(cam_rows, threads, |row| camera(&bvh_sse, row)));
                o = o.min(par_rows(cam_rows, threads, camera_obvhs));
            }
            let mr = (n * n) as f64 / 1e6;
            let avx = if has_avx2 {
                format!("{:.1}", mr / a)
            } else {
                "-".into()
            };
            println!(
                "| {name} | camera {n}² | {threads} | {avx} | {:.1} | {:.1} |",
                mr / s2,
                mr / o
            );
            let (mut a, mut s2, mut o) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
            for _ in 0..reps {
                a = a.min(par_rows(sh_rows, threads, |row| shadow(&bvh, row)));
                s2 = s2.min(par_rows(sh_rows, threads, |row| shadow(&bvh_sse, row)));
                o = o.min(par_rows(sh_rows, threads, shadow_obvhs));
            }
            let mr = shadow_rays.len() as f64 / 1e6;
            let avx = if has_avx2 {
                format!("{:.1}", mr / a)
            } else {
                "-".into()
            };
            println!(
                "| {name} | shadow {shadow_unique} (×{copies}) | {threads} | {avx} | {:.1} | {:.1} |",
                mr / s2,
                mr / o
            );
        }
        std::hint::black_box(sink.load(Ordering::Relaxed));
    }
}
