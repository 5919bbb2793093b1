//! The global mode: a path tracer over the physical Phong BRDF (MODEL.md,
//! "Local and global modes"), run as a wavefront (stream) path tracer. The
//! estimator is Mitsuba 3's `path` integrator, so that the two agree bounce
//! by bounce:
//!
//! - `max_depth` counts path segments: 1 = emitters seen directly, 2 = direct
//!   light, 3 = one indirect bounce, −1 = no limit;
//! - next-event estimation at every vertex from ONE light, delta (point,
//!   spot, directional: no MIS) or area, chosen by `World::light_sampler`
//!   (`light_sampler.rs`; by default pbrt-v4's BVH light sampler, which
//!   favours near lights that face the vertex) with probability p and
//!   divided by p; an area light's point is combined with BRDF sampling by
//!   multiple importance sampling (power heuristic), its density
//!   p·pdf_area·d²/cos θ_light, and the BRDF-sampled ray that hits a light
//!   gets the other weight;
//! - Russian roulette from `rr_depth` by Mitsuba's rule: at depth ≥ rr_depth
//!   the path continues with probability q = min(max channel of the
//!   throughput, 0.95), and the throughput is divided by q.
//!
//! Mitsuba samples one emitter per vertex, chosen uniformly; illum chooses
//! one too, spatially (BVH) unless `ILLUM_LIGHT_SAMPLER` says otherwise. Both
//! estimate the same integral, and a vertex costs one shadow ray however
//! many lights the scene has. (`ILLUM_LIGHT_SAMPLER=all`, a benchmark
//! switch, restores the estimator that sampled every light at every vertex.)
//!
//! The ambient light is dropped: it stands in for the indirect light that
//! this mode computes.
//!
//! Shading normals follow Mitsuba 3's rule, as in the local mode (see
//! `local::shade_point`): the BRDF, its sampling and its pdf see only the
//! shading normal flipped to the side of v; the geometric normal only picks
//! the side a spawned ray leaves from (`float_error::spawn_origin`).
//!
//! # The wavefront
//!
//! The paths run a stage at a time over a whole batch held as
//! structure-of-arrays ([`stages::Paths`]), not one path at a time. A batch
//! is a span of a row's pixels times a run of sample indices (a few
//! thousand paths, [`DEFAULT_BATCH_PATHS`]). Each bounce runs, over the
//! paths still alive:
//!
//! 1. closest hit (the camera rays as 8-ray packets, `Bvh::closest_hits`;
//!    the bounce rays one at a time, fed from the stream);
//! 2. surface point, emission seen (MIS-weighted against light sampling:
//!    the light sampler's pmf at the path's previous vertex, kept in the
//!    batch, times the light's pdf_li), the depth limit, and the vertex's
//!    frame (v, the shading normal n);
//! 3. next-event estimation: ONE light per path chosen by
//!    `World::light_sampler` at the vertex, its shadow ray queued with its
//!    contribution (under `ILLUM_LIGHT_SAMPLER=all`, every delta light, then
//!    one point on every area light); the light terms are `estimator.rs`'s;
//! 4. the shadow rays of the queue, then their contributions added in queue
//!    order (per path, the order of its lights);
//! 5. BRDF sampling and Russian roulette, and in the same loop compaction:
//!    ended paths hand their radiance to their pixel's sums and leave the
//!    batch, the others move up, in order, writing their next segment's
//!    state straight into their new slot.
//!
//! Stages a scene does not need are skipped for the whole batch (no lights:
//! no light stage; under `all`, no delta lights: no delta stage, no area
//! lights: no area stage).
//!
//! Determinism: path i of the batch draws from its own `Sampler` (pixel,
//! sample index), in a fixed order (the jitter; per vertex of a scene with
//! lights, the light's choice and the three numbers of a point on it
//! whichever light is chosen — under `all`, each area light's three
//! numbers —; the BRDF's three; the roulette's one), so that the draws of a
//! vertex do not depend on the choices before it, and its f32 operations do
//! not depend on the batch it is in nor on the SIMD width of the lanes
//! (`diffuse.rs` computes lane for lane what `brdf::sample_toward` does,
//! `area.rs` what `estimator::area_light_ray` does); the
//! pixel sums are exact (`sample_sum`). So the image depends neither on the
//! batch size, nor on the width, nor on the thread count
//! (`tests/global_mode.rs` checks all three, under every light sampler).

mod area;
mod diffuse;
mod estimator;
mod stages;

use crate::cpu::Width;
use crate::render::RowStats;
use crate::render::Settings;
use crate::sample_sum::{RUN_LENGTH, SampleRun, SampleSum};
use crate::sampler::SamplerKind;
use crate::scene::Rgb;
use crate::world::World;
use stages::Paths;
use std::ops::Range;
use std::sync::OnceLock;

/// Paths per batch by default: large enough that each stage's loop runs
/// long, small enough that the batch's state (about 200 bytes a path) stays
/// in the L2 cache.
pub const DEFAULT_BATCH_PATHS: usize = 2048;

/// How the wavefront runs: the paths per batch and the SIMD width of its
/// lanes. Neither changes the image (see the module doc, "Determinism"):
/// they are knobs for speed, and for the tests that check exactly that.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Wavefront {
    /// Paths per batch (0 runs as 1).
    pub batch_paths: usize,
    /// The lanes' width (one the CPU lacks runs as the widest it has below it).
    pub width: Width,
}

impl Wavefront {
    /// The process's wavefront: `ILLUM_BATCH_PATHS` paths a batch (unset:
    /// [`DEFAULT_BATCH_PATHS`]; anything but a positive integer: the default,
    /// with a warning on stderr, once) at [`Width::chosen`] (`ILLUM_SIMD`).
    /// Read once per process.
    pub fn chosen() -> Wavefront {
        static CHOSEN: OnceLock<Wavefront> = OnceLock::new();
        *CHOSEN.get_or_init(|| Wavefront {
            batch_paths: batch_paths_of(std::env::var("ILLUM_BATCH_PATHS").ok().as_deref()),
            width: Width::chosen(),
        })
    }
}

/// The batch size `ILLUM_BATCH_PATHS` asks for (`None`: unset).
fn batch_paths_of(value: Option<&str>) -> usize {
    let Some(value) = value else {
        return DEFAULT_BATCH_PATHS;
    };
    match value.trim().parse::<usize>() {
        Ok(n) if n > 0 => n,
        _ => {
            eprintln!(
                "warning: ILLUM_BATCH_PATHS={value:?} is not a positive number of paths; \
                 using {DEFAULT_BATCH_PATHS}"
            );
            DEFAULT_BATCH_PATHS
        }
    }
}

/// What the stages read of a render: the image's width (the world's), the
/// render's settings that the path tracer reads (`render::Settings`), and
/// the SIMD width of the lanes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TraceSettings {
    pub width: u32,
    pub max_depth: i32,
    pub rr_depth: u32,
    pub sampler: SamplerKind,
    pub seed: u64,
    /// The SIMD width the lanes run at.
    pub simd: Width,
}

impl TraceSettings {
    pub(crate) fn of(world: &World, s: &Settings, width: Width) -> TraceSettings {
        TraceSettings {
            width: world.width(),
            max_depth: s.max_depth,
            rr_depth: s.rr_depth,
            sampler: s.sampler,
            seed: s.seed,
            simd: width,
        }
    }

    /// A path of `segments` segments is within `max_depth` (−1: no limit).
    #[inline]
    pub(crate) fn within_depth(&self, segments: u32) -> bool {
        self.max_depth < 0 || (segments as i64) < self.max_depth as i64
    }
}

/// How a row is cut into batches of about `batch_paths` paths: spans of
/// `span` pixels times runs of `chunk` sample indices (at most
/// [`RUN_LENGTH`], so that a pixel's [`SampleRun`] is folded after each run).
fn batch_shape(width: u32, samples: u32, batch_paths: usize) -> (u32, u32) {
    let batch_paths = batch_paths.max(1) as u64;
    let span = (width as u64).min(batch_paths) as u32;
    let chunk = (batch_paths / span as u64).clamp(1, RUN_LENGTH.min(samples.max(1)) as u64) as u32;
    (span, chunk)
}

/// Where [`trace_row`] hands a row's paths as they end.
pub trait PathSink {
    /// A path of pixel `pixels.start + offset` of the batch ended with
    /// `radiance`; the paths of a batch come in no particular order.
    fn path(&mut self, offset: u32, radiance: Rgb);

    /// The batch of the row's pixels `pixels` ended: each of its paths has
    /// been handed to [`PathSink::path`]. A pixel has at most [`RUN_LENGTH`]
    /// paths in one batch.
    fn batch_ended(&mut self, pixels: Range<u32>);
}

/// Traces sample indices `samples` of every pixel of row `y` at `settings`
/// by `wavefront`, a batch at a time, handing each path's radiance to `sink`
/// as it ends; counts the rays cast in `rays`.
#[allow(clippy::too_many_arguments)]
pub fn trace_row(
    world: &World,
    settings: &Settings,
    y: u32,
    samples: Range<u32>,
    wavefront: Wavefront,
    sink: &mut impl PathSink,
    rays: &mut u64,
) {
    let settings = TraceSettings::of(world, settings, wavefront.width);
    let width = settings.width;
    let (span, chunk) = batch_shape(width, samples.len() as u32, wavefront.batch_paths);
    let mut paths = Paths::with_capacity(span as usize * chunk as usize);
    for x0 in (0..width).step_by(span as usize) {
        let n = (width - x0).min(span);
        for s0 in samples.clone().step_by(chunk as usize) {
            let s1 = (s0 + chunk).min(samples.end);
            paths.start(world, &settings, x0, y, n, s0..s1, rays);
            stages::trace(
                world,
                &settings,
                &mut paths,
                &mut |offset, radiance| sink.path(offset, radiance),
                rays,
            );
            sink.batch_ended(x0..x0 + n);
        }
    }
}

/// Sums sample indices `samples` of every pixel of row `y` at `settings`
/// into `sums` (one per pixel of the row, added to), by `wavefront`, counting
/// rays and dropped samples in `stats`: the global mode's row, for
/// `render.rs`'s image loop.
#[allow(clippy::too_many_arguments)]
pub fn sum_row(
    world: &World,
    settings: &Settings,
    y: u32,
    samples: Range<u32>,
    wavefront: Wavefront,
    sums: &mut [SampleSum],
    stats: &mut RowStats,
) {
    let width = world.width();
    debug_assert_eq!(sums.len(), width as usize);
    let (span, _) = batch_shape(width, samples.len() as u32, wavefront.batch_paths);
    let mut sink = RowSums {
        runs: vec![SampleRun::default(); span as usize],
        sums,
        row_start: y as u64 * width as u64,
        dropped: 0,
        first_dropped: u64::MAX,
        first_dropped_offset: u32::MAX,
    };
    let mut rays = 0;
    trace_row(world, settings, y, samples, wavefront, &mut sink, &mut rays);
    stats.rays += rays;
    stats.dropped += sink.dropped;
    stats.first_dropped = stats.first_dropped.min(sink.first_dropped);
}

/// [`sum_row`]'s sink: each batch's samples in one [`SampleRun`] per pixel
/// of the span, folded into the row's sums when the batch ends.
struct RowSums<'a> {
    runs: Vec<SampleRun>,
    sums: &'a mut [SampleSum],
    /// The row's first pixel (row-major index).
    row_start: u64,
    dropped: u64,
    /// The first pixel (row-major index) with a dropped sample; `u64::MAX`
    /// while none was dropped.
    first_dropped: u64,
    /// The batch's first offset with a dropped sample; `u32::MAX` while none.
    first_dropped_offset: u32,
}

impl PathSink for RowSums<'_> {
    #[inline]
    fn path(&mut self, offset: u32, radiance: Rgb) {
        if !self.runs[offset as usize].add_sample(radiance) {
            self.dropped += 1;
            self.first_dropped_offset = self.first_dropped_offset.min(offset);
        }
    }

    fn batch_ended(&mut self, pixels: Range<u32>) {
        if self.first_dropped_offset != u32::MAX {
            let pixel = self.row_start + pixels.start as u64 + self.first_dropped_offset as u64;
            self.first_dropped = self.first_dropped.min(pixel);
            self.first_dropped_offset = u32::MAX;
        }
        let sums = &mut self.sums[pixels.start as usize..pixels.end as usize];
        for (run, sum) in self.runs.iter_mut().zip(sums) {
            run.fold_into(sum);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_cover_the_row_and_keep_runs_short() {
        // Wider than the batch: spans of the batch's size, one sample each.
        assert_eq!(batch_shape(4000, 64, 2048), (2048, 1));
        // A 256-pixel row: 8 samples a batch.
        assert_eq!(batch_shape(256, 64, 2048), (256, 8));
        // Few samples: never more than asked for.
        assert_eq!(batch_shape(256, 3, 2048), (256, 3));
        // Many: at most RUN_LENGTH a run.
        assert_eq!(batch_shape(1, 100_000, 1 << 20), (1, RUN_LENGTH));
        // Degenerate sizes still make progress.
        assert_eq!(batch_shape(7, 5, 0), (1, 1));
    }

    #[test]
    fn the_batch_size_knob_takes_a_positive_integer_or_falls_back() {
        assert_eq!(batch_paths_of(None), DEFAULT_BATCH_PATHS);
        assert_eq!(batch_paths_of(Some("1")), 1);
        assert_eq!(batch_paths_of(Some(" 13 ")), 13);
        assert_eq!(batch_paths_of(Some("0")), DEFAULT_BATCH_PATHS);
        assert_eq!(batch_paths_of(Some("-5")), DEFAULT_BATCH_PATHS);
        assert_eq!(batch_paths_of(Some("lots")), DEFAULT_BATCH_PATHS);
    }
}
