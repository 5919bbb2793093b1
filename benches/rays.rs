//! Ray casting (issue #5): BVH build times, and Mrays/s for camera,
//! diffuse-bounce and shadow rays (`illum::ray_sets`) on the kitchen and the
//! full dragon, at 1 and 2 threads, for our traversal one ray at a time
//! (`Bvh::closest_hit`, `Bvh::occluded`), for our packets of 8 consecutive
//! rays (`Bvh::closest_hits`, `Bvh::occluded_each`: the sets are in pixel
//! order, so a packet is 8 neighbouring pixels' rays), and for obvhs's own
//! traversal over the same CWBVH (the baseline).
//!
//! Run: `cargo bench --bench rays`; criterion's "thrpt" is rays per second.
//! Threads: `ray_sets::trace_all` and, for the packets, `trace_blocks` (no
//! rayon, so the thread count is exact).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use illum::bvh::Bvh;
use illum::intersect::{Primitive, Ray};
use illum::ray_sets::{
    ObvhsBaseline, closest_hits_packets, load_triangles, occluded_packets, ray_sets, trace_all,
    trace_blocks,
};
use std::path::{Path, PathBuf};
use std::time::Duration;

fn asset(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/assets")
        .join(name)
}

fn load(name: &str) -> Vec<Primitive> {
    load_triangles(&asset(name)).unwrap_or_else(|e| panic!("{e}"))
}

/// One query on one ray, returning something to sum (so it is not optimised away).
type Trace<'a> = &'a (dyn Fn(&Ray) -> usize + Sync);

/// One query on a block of rays (as packets).
type Packets<'a> = &'a (dyn Fn(&[Ray]) -> usize + Sync);

fn bvh_build(c: &mut Criterion) {
    let mut group = c.benchmark_group("bvh_build");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(8));
    for name in ["bunny.obj", "dragon_res2.obj", "dragon.obj", "kitchen.obj"] {
        let prims = load(name);
        group.bench_function(format!("{name} ({} triangles)", prims.len()), |b| {
            b.iter(|| Bvh::build(&prims))
        });
    }
    group.finish();
}

fn ray_throughput(c: &mut Criterion) {
    for name in ["kitchen.obj", "dragon.obj"] {
        let prims = load(name);
        let bvh = Bvh::build(&prims);
        let obvhs = ObvhsBaseline::new(&bvh, &prims);
        let sets = ray_sets(&prims, &bvh, 512);
        let ours_closest = |r: &Ray| bvh.closest_hit(r).map_or(0, |h| h.prim as usize & 1);
        let ours_occluded = |r: &Ray| bvh.occluded(r) as usize;
        let obvhs_closest = |r: &Ray| obvhs.closest_hit(r).map_or(0, |h| h.0 as usize & 1);
        let obvhs_occluded = |r: &Ray| obvhs.occluded(r) as usize;
        let packets_closest = |rays: &[Ray]| closest_hits_packets(&bvh, rays);
        let packets_occluded = |rays: &[Ray]| occluded_packets(&bvh, rays);
        let kinds: [(&str, &[Ray], Trace, Packets, Trace); 3] = [
            (
                "camera",
                &sets.camera,
                &ours_closest,
                &packets_closest,
                &obvhs_closest,
            ),
            (
                "diffuse",
                &sets.diffuse,
                &ours_closest,
                &packets_closest,
                &obvhs_closest,
            ),
            (
                "shadow",
                &sets.shadow,
                &ours_occluded,
                &packets_occluded,
                &obvhs_occluded,
            ),
        ];
        for (kind, rays, ours, packets, theirs) in kinds {
            let mut group =
                c.benchmark_group(format!("rays/{}/{kind}", name.trim_end_matches(".obj")));
            group
                .sample_size(10)
                .measurement_time(Duration::from_secs(3))
                .warm_up_time(Duration::from_secs(1));
            group.throughput(Throughput::Elements(rays.len() as u64));
            for threads in [1, 2] {
                group.bench_with_input(
                    BenchmarkId::new("ours", format!("{threads} threads")),
                    &threads,
                    |b, &t| b.iter(|| trace_all(rays, t, ours)),
                );
                group.bench_with_input(
                    BenchmarkId::new("ours_packets", format!("{threads} threads")),
                    &threads,
                    |b, &t| b.iter(|| trace_blocks(rays, t, packets)),
                );
                group.bench_with_input(
                    BenchmarkId::new("obvhs", format!("{threads} threads")),
                    &threads,
                    |b, &t| b.iter(|| trace_all(rays, t, theirs)),
                );
            }
            group.finish();
        }
    }
}

// No plots: plotters is built with its `ab_glyph` font backend (for
// sweep.png), under which criterion's charts find no system font.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bvh_build, ray_throughput
}
criterion_main!(benches);
