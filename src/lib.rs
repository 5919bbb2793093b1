//! illum renders one scene two ways and shows the difference: the Phong local
//! illumination model with shadow rays, as a graphics course teaches it, and
//! global illumination by path tracing over the same Phong reflectance.
//! The contract is `../shared/MODEL.md`; the scene format `../shared/SCENE_FORMAT.md`.
//!
//! Layout, one concept per file:
//! - `scene/`: the scene file parsed into plain data (`file.rs`), built-in materials (`presets.rs`);
//! - `geometry.rs`, `shapes.rs`, `mesh.rs`: world-space geometry, Mitsuba's canonical shapes, OBJ files;
//! - `cpu.rs`: which SIMD width runs (AVX-512, AVX2, scalar), chosen at run time;
//!   `lanes.rs`: the lane type the kernels are written over, generic in its width;
//! - `float_error.rs`: floating-point error bounds (γ(n), points' error
//!   boxes) and the spawned rays' origins, a leaf module;
//! - `bvh.rs`, `intersect.rs`: the ray-casting core (one BVH over every primitive);
//!   `ray_sets.rs`: the benchmarks' rays and obvhs's traversal as their baseline;
//! - `world.rs`: a scene built for rendering; shadow rays;
//! - `camera.rs`, `rng.rs`, `sampler.rs`: the pinhole camera, the counter-based random
//!   numbers, the independent and Owen-scrambled Sobol samplers;
//! - `brdf.rs`, `lights.rs`, `area_light.rs`: reflectance and light, as MODEL.md writes them;
//!   `light_sampler.rs`: the global mode's choice of one light per path vertex;
//! - `local.rs`, `wavefront.rs`: the local model, and the path tracer, run a stage at
//!   a time over batches of paths;
//!   `aov.rs`: the local image's terms (ambient, diffuse, specular, visibility) as images;
//! - `render.rs`, `image.rs`: the image loop and image files;
//! - `compare.rs`, `sweep.rs`, `metrics.rs`, `plot.rs`: local against global, speed against
//!   error, the error metrics, the sweep's chart;
//! - `canvas.rs`, `font.rs`: the pictures' RGB canvas and the bundled font that labels them;
//! - `view.rs`, `view/`: `illum view`, the live page of local against global;
//! - `export_mitsuba.rs`, `crosscheck.rs`: the scene as a Mitsuba 3 scene, and the
//!   noise-aware comparison of an illum render with a Mitsuba render of it.

// `!(x > 0.0)` is written on purpose throughout: unlike `x <= 0.0` it is also
// true for NaN, which must never pass a test of validity.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod aov;
pub mod area_light;
pub mod brdf;
pub mod bvh;
pub mod camera;
pub mod canvas;
pub mod compare;
pub mod cpu;
pub mod crosscheck;
pub mod export_mitsuba;
pub mod float_error;
pub mod font;
pub mod geometry;
pub mod image;
pub mod intersect;
pub mod lanes;
pub mod light_sampler;
pub mod lights;
pub mod local;
pub mod mesh;
pub mod metrics;
pub mod npz;
pub mod parts;
pub mod plot;
pub mod ray_sets;
pub mod render;
pub mod rng;
pub mod sample_sum;
pub mod sampler;
pub mod scene;
pub mod shapes;
pub mod stats;
pub mod sweep;
pub mod view;
pub mod wavefront;
pub mod world;
