//! The README's ray-casting table: BVH build time and Mrays/s of our traversal
//! against obvhs's own over the same CWBVH, on the rays of `illum::ray_sets`
//! (camera, diffuse bounce, shadow), at 1 and 2 threads.
//!
//! `cargo run --release --example ray_throughput -- [OBJ ...] [--size N] [--reps R]`
//! (default: kitchen and dragon from ../shared/assets, 1024² camera rays, 5 runs).
//!
//! Columns: ours one ray at a time with the AVX2 node test (where the CPU has
//! it), ours in packets of 8 consecutive rays (`Bvh::closest_hits`,
//! `Bvh::occluded_each`; the sets are in pixel order, so a packet is 8
//! neighbouring pixels' rays), ours one ray at a time with the SSE2 node
//! test, obvhs's `ray_traverse` / `ray_traverse_miss` with our watertight
//! triangle test as its closure. The four are interleaved run by run, so a
//! change in the machine's load hits all alike; each figure is the median of
//! `--reps` runs. Threads: `ray_sets::trace_blocks` (`std::thread::scope`,
//! blocks of `ray_sets::BLOCK` rays from an atomic counter). `cargo bench
//! --bench rays` measures the same queries with criterion, on 512² camera
//! rays.

use illum::bvh::Bvh;
use illum::intersect::Ray;
use illum::ray_sets::{
    ObvhsBaseline, closest_hits_packets, load_triangles, median, occluded_packets, ray_sets,
    trace_blocks,
};
use std::path::Path;
use std::time::Instant;

/// Seconds to run `f` on every block of rays on `threads` threads.
fn seconds_to_trace(rays: &[Ray], threads: usize, f: &(dyn Fn(&[Ray]) -> usize + Sync)) -> f64 {
    let start = Instant::now();
    std::hint::black_box(trace_blocks(rays, threads, f));
    start.elapsed().as_secs_f64()
}

/// A single-ray query, block by block.
fn each(f: impl Fn(&Ray) -> usize + Sync) -> impl Fn(&[Ray]) -> usize + Sync {
    move |rays| rays.iter().map(&f).sum()
}

fn closest(b: &Bvh) -> impl Fn(&Ray) -> usize + Sync + '_ {
    move |r| b.closest_hit(r).map_or(0, |h| h.prim as usize & 1)
}

fn occluded(b: &Bvh) -> impl Fn(&Ray) -> usize + Sync + '_ {
    move |r| b.occluded(r) as usize
}

fn main() {
    let mut paths = Vec::new();
    let (mut size, mut reps) = (1024usize, 5usize);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--size" => size = args.next().and_then(|s| s.parse().ok()).expect("--size N"),
            "--reps" => reps = args.next().and_then(|s| s.parse().ok()).expect("--reps R"),
            _ => paths.push(a),
        }
    }
    if paths.is_empty() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/assets");
        paths = vec![
            dir.join("kitchen.obj").display().to_string(),
            dir.join("dragon.obj").display().to_string(),
        ];
    }
    println!(
        "| model | triangles | build s | rays | threads | ours AVX2 Mrays/s | ours packets of 8 | ours SSE2 | obvhs | best ours / obvhs |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for path in &paths {
        let prims = load_triangles(Path::new(path)).unwrap_or_else(|e| panic!("{e}"));
        let name = Path::new(path)
            .file_name()
            .unwrap()
            .to_string_lossy()
            .to_string();
        let mut builds = Vec::new();
        let mut bvh = None;
        for _ in 0..reps.max(3) {
            let t = Instant::now();
            bvh = Some(Bvh::build(&prims));
            builds.push(t.elapsed().as_secs_f64());
        }
        let bvh = bvh.unwrap();
        let build = median(builds);
        let mut bvh_sse = bvh.clone();
        bvh_sse.set_width(illum::cpu::Width::Scalar);
        let has_avx2 = bvh.clone().set_width(illum::cpu::Width::Avx2) == illum::cpu::Width::Avx2;
        let obvhs = ObvhsBaseline::new(&bvh, &prims);
        let sets = ray_sets(&prims, &bvh, size);

        let (ours_c, sse_c) = (each(closest(&bvh)), each(closest(&bvh_sse)));
        let (ours_o, sse_o) = (each(occluded(&bvh)), each(occluded(&bvh_sse)));
        let packets_c = |rays: &[Ray]| closest_hits_packets(&bvh, rays);
        let packets_o = |rays: &[Ray]| occluded_packets(&bvh, rays);
        let obvhs_c = each(|r: &Ray| obvhs.closest_hit(r).map_or(0, |h| h.0 as usize & 1));
        let obvhs_o = each(|r: &Ray| obvhs.occluded(r) as usize);
        type Query<'a> = &'a (dyn Fn(&[Ray]) -> usize + Sync);
        let kinds: [(&str, &[Ray], [Query; 4]); 3] = [
            (
                "camera",
                &sets.camera,
                [&ours_c, &packets_c, &sse_c, &obvhs_c],
            ),
            (
                "diffuse",
                &sets.diffuse,
                [&ours_c, &packets_c, &sse_c, &obvhs_c],
            ),
            (
                "shadow",
                &sets.shadow,
                [&ours_o, &packets_o, &sse_o, &obvhs_o],
            ),
        ];
        for (kind, rays, queries) in kinds {
            for threads in [1, 2] {
                let mut times = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
                for _ in 0..reps {
                    for (q, t) in queries.iter().zip(&mut times) {
                        t.push(seconds_to_trace(rays, threads, *q));
                    }
                }
                let mrays = times.map(|t| rays.len() as f64 / median(t) / 1e6);
                let (avx, packets) = if has_avx2 {
                    (format!("{:.1}", mrays[0]), format!("{:.1}", mrays[1]))
                } else {
                    ("-".into(), "-".into())
                };
                println!(
                    "| {name} | {} | {build:.3} | {kind} {} | {threads} | {avx} | {packets} | {:.1} | {:.1} | {:.2} |",
                    prims.len(),
                    rays.len(),
                    mrays[2],
                    mrays[3],
                    mrays[0].max(mrays[1]).max(mrays[2]) / mrays[3]
                );
            }
        }
    }
}
