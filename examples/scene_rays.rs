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
//! `--cpu-time` (with `--threads 1`) casts the rays on the main thread and
//! times them by that thread's CPU time (`/proc/thread-self/schedstat`, Linux)
//! rather than by the wall clock, which other processes on a shared machine
//! disturb more (it is still slowed by their use of the shared caches), and
//! reports the fastest of the runs, with two decimals.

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
    let mut cpu_time = false;
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--rays" => n = value().parse().expect("--rays N"),
            "--threads" => threads = value().parse().expect("--threads T"),
            "--reps" => reps = value().parse().expect("--reps R"),
            "--cpu-time" => cpu_time = true,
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
    assert!(!cpu_time || threads == 1, "--cpu-time needs --threads 1");
    let run = |f: &(dyn Fn(&Ray) -> usize + Sync)| {
        let mut times = Vec::new();
        let mut count = 0;
        for _ in 0..reps {
            if cpu_time {
                let t = thread_cpu_seconds();
                count = rays.iter().map(f).sum();
                times.push(thread_cpu_seconds() - t);
            } else {
                let t = Instant::now();
                count = trace_all(&rays, threads, f);
                times.push(t.elapsed().as_secs_f64());
            }
        }
        // With --cpu-time the fastest run: interference only adds time.
        let time = if cpu_time {
            times.iter().copied().fold(f64::INFINITY, f64::min)
        } else {
            median(times)
        };
        (n as f64 / time / 1e6, count as f64 / n as f64)
    };
    let (closest, hit_fraction) = run(&|r| bvh.closest_hit(r).is_some() as usize);
    let (occluded, _) = run(&|r| bvh.occluded(r) as usize);
    let prec = if cpu_time { 2 } else { 1 };
    println!(
        "illum {scene}: {n} rays from [{lo}, {hi}]^3, {threads} threads: closest {closest:.prec$} Mrays/s, any hit {occluded:.prec$} Mrays/s, {:.1} % hit",
        100.0 * hit_fraction
    );
}

/// The CPU time this thread has run, in seconds (the first field of
/// `/proc/thread-self/schedstat`, in nanoseconds).
fn thread_cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat")
        .expect("--cpu-time reads /proc/thread-self/schedstat (Linux)");
    let ns: u64 = s
        .split_whitespace()
        .next()
        .and_then(|f| f.parse().ok())
        .expect("schedstat's first field");
    ns as f64 * 1e-9
}
