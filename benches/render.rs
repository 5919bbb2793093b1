//! Benchmarks of issues #2 and #5: the local-mode frame on the kitchen, the
//! global mode's samples per second on the Cornell box, and the scene build
//! (loading, normals, BVH) of the 871k-triangle dragon. Ray casting alone:
//! `benches/rays.rs`.
//!
//! Run: `cargo bench --bench render`. Mrays/s figures: `illum render
//! scenes/kitchen.toml -o out/kitchen.png` prints them.

use criterion::{Criterion, criterion_group, criterion_main};
use illum::render::{Mode, Settings, render};
use illum::scene::{load_scene, parse_scene};
use illum::world::World;
use std::path::Path;
use std::time::Duration;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn local_frame_kitchen(c: &mut Criterion) {
    let scene = load_scene(&root().join("scenes/kitchen.toml")).expect("kitchen.toml");
    let world = World::build(&scene).expect("kitchen builds");
    let settings = Settings::of(&scene.render);
    let mut group = c.benchmark_group("local");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20));
    group.bench_function("kitchen_1920x1080_1spp", |b| {
        b.iter(|| render(&world, &settings, Mode::Local, &|| {}))
    });
    group.finish();
}

fn global_cornell(c: &mut Criterion) {
    let mut scene = load_scene(&root().join("scenes/cornell.toml")).expect("cornell.toml");
    scene.render.width = 256;
    scene.render.height = 256;
    scene.render.spp = 16;
    scene.render.max_depth = 8;
    let world = World::build(&scene).expect("cornell builds");
    let settings = Settings::of(&scene.render);
    let mut group = c.benchmark_group("global");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20));
    // Throughput: camera samples (pixels × spp) per second.
    group.throughput(criterion::Throughput::Elements(256 * 256 * 16));
    group.bench_function("cornell_256x256_16spp_depth8", |b| {
        b.iter(|| render(&world, &settings, Mode::Global, &|| {}))
    });
    group.finish();
}

fn build_dragon(c: &mut Criterion) {
    let assets = root().join("../shared/assets");
    let toml = format!(
        "[camera]\neye = [0, 0.1, 0.5]\ntarget = [0, 0.1, 0]\n[[objects]]\nshape = \"mesh\"\nfile = \"{}\"\n",
        assets.join("dragon.obj").display()
    );
    let scene = parse_scene(&toml, &root().join("bench.toml")).expect("dragon scene");
    let mut group = c.benchmark_group("build");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20));
    group.bench_function("dragon_871k_scene", |b| {
        b.iter(|| World::build(&scene).expect("dragon builds"))
    });
    group.finish();
}

// No plots: plotters is built with its `ab_glyph` font backend (for
// sweep.png), under which criterion's charts find no system font.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = local_frame_kitchen, global_cornell, build_dragon
}
criterion_main!(benches);
