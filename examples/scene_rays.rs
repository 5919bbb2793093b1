//! Ray casting on a scene file's own BVH (the one `illum render` builds), on
//! incoherent rays: from points uniform in a box, in directions uniform on
//! the sphere, unbounded — the kind of rays a path tracer casts inside a
//! closed room. `benches/mitsuba_rays.sh` runs it beside Mitsuba 3's
//! `ray_intersect_preliminary` / `ray_test` (Embree under `llvm_ad_rgb`) on
//! the same scene and the same distribution of rays.
//!
//! `cargo run --release --example scene_rays -- SCENE.toml [--rays N] [--box LO,HI] [--threads T] [--reps R]`
//! (default 4M rays from [-0.8, 0.8]³, 2 threads, the median of 5 runs).
//! Prints closest-hit and any-hit Mrays/s and the fraction of rays that hit.

use glam::Vec3;
use illum::intersect::Ray;
use illum::ray_sets::{median, trace_all};
use illum::rng::Rng;
use illum::scene::load_scene;
use illum::world::World;
use std::path::Path;
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let mut scene = None;
    let (mut n, mut lo, mut hi, mut threads, mut reps) = (4_000_000usize, -0.8f32, 0.8f32, 2, 5);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--rays" => n = value().parse().expect("--rays N"),
            "--threads" => threads = value().parse().expect("--threads T"),
            "--reps" => reps = value().parse().expect("--reps R"),
            "--box" => {
                let v = value();
                let (a, b) = v.split_once(',').expect("--box LO,HI");
                (lo, hi) = (a.parse().expect("LO"), b.parse().expect("HI"));
            }
            _ => scene = Some(a),
        }
    }
    let scene = scene.expect("usage: scene_rays SCENE.toml [--rays N] [--box LO,HI]");
    let world = World::build(&load_scene(Path::new(&scene)).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"));
    let mut rng = Rng::new(1, 2, 3);
    let mut uniform = |a: f32, b: f32| a + (b - a) * rng.next_f32();
    let rays: Vec<Ray> = (0..n)
        .map(|_| {
            let origin = Vec3::new(uniform(lo, hi), uniform(lo, hi), uniform(lo, hi));
            // Uniform on the sphere: z uniform in [-1, 1], azimuth uniform.
            let z = uniform(-1.0, 1.0);
            let phi = uniform(0.0, std::f32::consts::TAU);
            let r = (1.0 - z * z).max(0.0).sqrt();
            Ray::infinite(origin, Vec3::new(r * phi.cos(), r * phi.sin(), z))
        })
        .collect();
    let bvh = &world.bvh();
    let run = |f: &(dyn Fn(&Ray) -> usize + Sync)| {
        let mut times = Vec::new();
        let mut count = 0;
        for _ in 0..reps {
            let t = Instant::now();
            count = trace_all(&rays, threads, f);
            times.push(t.elapsed().as_secs_f64());
        }
        (n as f64 / median(times) / 1e6, count as f64 / n as f64)
    };
    let (closest, hit_fraction) = run(&|r| bvh.closest_hit(r).is_some() as usize);
    let (occluded, _) = run(&|r| bvh.occluded(r) as usize);
    println!(
        "illum {scene}: {n} rays from [{lo}, {hi}]^3, {threads} threads: closest {closest:.1} Mrays/s, any hit {occluded:.1} Mrays/s, {:.1} % hit",
        100.0 * hit_fraction
    );
}
