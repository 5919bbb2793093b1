//! The global mode as a wavefront (stream) path tracer: the same estimator as
//! `path.rs` (Mitsuba 3's `path` integrator over the physical Phong BRDF,
//! MODEL.md "Local and global modes"), but run a stage at a time over a
//! whole batch of paths held as structure-of-arrays ([`stages::Paths`]),
//! instead of one path at a time.
//!
//! A batch is a span of a row's pixels times a run of sample indices (a few
//! thousand paths, [`DEFAULT_BATCH_PATHS`]). Each bounce runs, over the
//! paths still alive:
//!
//! 1. closest hit (the camera rays as 8-ray packets, `Bvh::closest_hits`;
//!    the bounce rays one at a time, fed from the stream);
//! 2. surface point, emission seen (MIS-weighted against light sampling:
//!    the light sampler's pmf at the path's previous vertex, kept in the
//!    batch, times the light's pdf_li), the depth limit, and the vertex's
//!    frame (v, the shading normal n);
//! 3. next-event estimation, as `path.rs`: ONE light per path chosen by
//!    `World::light_sampler` at the vertex, its shadow ray queued with its
//!    contribution (under `ILLUM_LIGHT_SAMPLER=all`, every delta light and
//!    one point on every area light);
//! 4. the shadow rays of the queue, then their contributions added in queue
//!    order (per path, the order `path.rs` adds them in);
//! 5. BRDF sampling and Russian roulette (Mitsuba's rule);
//! 6. compaction: ended paths hand their radiance to their pixel's sums and
//!    leave the batch.
//!
//! Stages a scene does not need are skipped for the whole batch (no lights:
//! no light stage; under `all`, no delta lights: no delta stage, no area
//! lights: no area stage).
//!
//! Determinism: path i of the batch draws from its own `Sampler` (pixel,
//! sample index; `render.rs`), in the order `path.rs` draws (the jitter;
//! per vertex of a scene with lights, the light's choice and the three
//! numbers of a point on it whichever light is chosen — under `all`, each
//! area light's three numbers —; the BRDF's three; the roulette's one), and does the same f32 operations in the same order, so
//! its radiance is `path.rs`'s bit for bit; the pixel sums are exact
//! (`sample_sum`), so the image depends neither on the batch size nor on
//! the thread count (`tests/global_mode.rs` checks both, and checks it
//! against `path.rs`).

mod diffuse;
mod stages;

use crate::cpu::Width;
use crate::render::RowStats;
use crate::render::Settings;
use crate::sample_sum::{RUN_LENGTH, SampleRun, SampleSum};
use crate::sampler::SamplerKind;
use crate::world::World;
use stages::Paths;
use std::ops::Range;
use std::sync::OnceLock;

/// Paths per batch by default: large enough that each stage's loop runs
/// long, small enough that the batch's state (about 200 bytes a path) stays
/// in the L2 cache.
pub const DEFAULT_BATCH_PATHS: usize = 2048;

/// Which global-mode integrator renders: `ILLUM_INTEGRATOR=wavefront|path`
/// (read once per process; `path` is the default until the wavefront is as
/// fast as `path.rs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Integrator {
    /// `path.rs`: one path at a time.
    Path,
    /// This module, with the given batch size (paths) and SIMD width (one
    /// the CPU lacks runs as the widest it has below it).
    Wavefront { batch_paths: usize, width: Width },
}

impl Integrator {
    /// The integrator `ILLUM_INTEGRATOR` asks for (`wavefront` or `path`;
    /// unset: `path`; anything else: `path` with a warning on stderr, once).
    pub fn chosen() -> Integrator {
        static CHOSEN: OnceLock<Integrator> = OnceLock::new();
        *CHOSEN.get_or_init(|| match std::env::var("ILLUM_INTEGRATOR") {
            Err(_) => Integrator::Path,
            Ok(v) => match v.trim().to_ascii_lowercase().as_str() {
                "wavefront" => Integrator::Wavefront {
                    batch_paths: DEFAULT_BATCH_PATHS,
                    width: Width::chosen(),
                },
                "path" => Integrator::Path,
                _ => {
                    eprintln!(
                        "warning: ILLUM_INTEGRATOR={v:?} is not one of wavefront, path; using path"
                    );
                    Integrator::Path
                }
            },
        })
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

/// Sums sample indices `samples` of every pixel of row `y` at `settings` into `sums`
/// (one per pixel of the row, added to), counting rays and dropped samples
/// in `stats`: the wavefront's row, for `render.rs`'s image loop.
#[allow(clippy::too_many_arguments)]
pub fn sum_row(
    world: &World,
    settings: &Settings,
    y: u32,
    samples: Range<u32>,
    batch_paths: usize,
    width: Width,
    sums: &mut [SampleSum],
    stats: &mut RowStats,
) {
    let settings = TraceSettings::of(world, settings, width);
    let width = settings.width;
    debug_assert_eq!(sums.len(), width as usize);
    let (span, chunk) = batch_shape(width, samples.len() as u32, batch_paths);
    let mut paths = Paths::with_capacity(span as usize * chunk as usize);
    let mut runs = vec![SampleRun::default(); span as usize];
    for x0 in (0..width).step_by(span as usize) {
        let n = (width - x0).min(span);
        let pixel0 = y as u64 * width as u64 + x0 as u64;
        for s0 in samples.clone().step_by(chunk as usize) {
            let s1 = (s0 + chunk).min(samples.end);
            paths.start(world, &settings, x0, y, n, s0..s1, &mut stats.rays);
            let mut rays = 0;
            stages::trace(
                world,
                &settings,
                &mut paths,
                &mut |i, radiance| {
                    if !runs[i as usize].add_sample(radiance) {
                        stats.add_dropped(pixel0 + i as u64);
                    }
                },
                &mut rays,
            );
            stats.rays += rays;
            // Each run held at most `chunk` ≤ RUN_LENGTH samples.
            for (run, sum) in runs[..n as usize].iter_mut().zip(&mut sums[x0 as usize..]) {
                run.fold_into(sum);
            }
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
}
