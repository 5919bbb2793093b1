//! The image loop: every pixel, every sample, in parallel over rows.
//!
//! Determinism: sample s of pixel (x, y) draws its random numbers from
//! `Sampler::new(kind, seed, y·width + x, s)` alone and the samples of a pixel are summed
//! exactly, in fixed point (`sample_sum`), so the image is bit-identical for
//! any number of threads, and for any split of the samples into parts
//! ([`render_sums`], `parts`) merged afterwards. The pixel is the mean over its square (1-pixel box filter): each
//! sample jitters the film position uniformly within the pixel.
//!
//! The local model is handed the camera rays of up to [`PACKET_SIZE`]
//! neighbouring pixels of a row at once (one sample index), so that it can
//! trace them, and their shadow rays, as packets (`bvh::packet`); the global
//! mode's path tracer is handed whole rows, which it cuts into batches of
//! paths run a stage at a time (`wavefront.rs`).

use crate::bvh::PACKET_SIZE;
use crate::image::Image;
use crate::intersect::Ray;
use crate::sample_sum::{RUN_LENGTH, SampleRun, SampleSum, one_sample_mean};
use crate::sampler::Sampler;
use crate::sampler::SamplerKind;
use crate::scene::{RenderSettings, Rgb, Shading};
use crate::wavefront::Wavefront;
use crate::world::World;
use glam::Vec3;
use rayon::prelude::*;
use std::mem::MaybeUninit;
use std::ops::Range;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Which integrator renders the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    Local,
    Global,
}

impl Mode {
    /// "local" or "global", as the reports and the command line write it.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Local => "local",
            Mode::Global => "global",
        }
    }
}

/// What may differ between two renders of one built [`World`]: the samples
/// (how many, which sequence, which seed), how deep paths go, and how the
/// local model shades. Every render takes it as a value, so no render can
/// leave a setting changed for the next; what changes the world itself
/// (geometry, materials, lights, the image's size) needs a new `World::build`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Samples per pixel (at least 1 is taken).
    pub spp: u32,
    /// Mitsuba's convention: 1 = emitters only, 2 = direct light, −1 = no limit.
    pub max_depth: i32,
    /// The depth from which Russian roulette may end a path.
    pub rr_depth: u32,
    /// The local model's shading across a triangle.
    pub shading: Shading,
    /// Whether the local model traces shadow rays (false: every light is seen).
    pub shadows: bool,
    /// Shadow rays per area light per sample (local mode).
    pub light_samples: u32,
    pub seed: u64,
    /// Where the samples' random numbers come from.
    pub sampler: SamplerKind,
    /// Whether the local model adds the ambient term ka·Ia (`compare`'s
    /// "direct" image leaves it out). The global mode never does.
    pub ambient: bool,
}

impl Settings {
    /// The settings of a scene's `[render]` table (with the ambient term).
    pub fn of(render: &RenderSettings) -> Settings {
        Settings {
            spp: render.spp,
            max_depth: render.max_depth,
            rr_depth: render.rr_depth,
            shading: render.shading,
            shadows: render.shadows,
            light_samples: render.light_samples,
            seed: render.seed,
            sampler: render.sampler,
            ambient: true,
        }
    }

    /// The ambient light the local model adds: the world's Ia, or black
    /// where these settings leave the ambient term out.
    #[inline]
    pub fn ambient_of(&self, world: &World) -> Rgb {
        if self.ambient {
            world.ambient()
        } else {
            Rgb::ZERO
        }
    }
}

/// A render's image with its per-pixel statistics.
#[derive(Clone, Debug)]
pub struct Rendered {
    /// Mean radiance per pixel.
    pub image: Image,
    /// Unbiased sample variance of the radiance per pixel (0 for spp = 1):
    /// the pixel mean's standard error is sqrt(variance / spp).
    pub variance: Image,
    pub stats: RenderStats,
}

#[derive(Clone, Copy, Debug, Default)]
pub struct RenderStats {
    pub wall: Duration,
    /// Rays cast: camera, shadow and bounce rays.
    pub rays: u64,
    /// Samples that came out NaN, infinite or beyond the sums' range
    /// (`sample_sum::CHANNEL_LIMIT`), dropped (counted as zero).
    pub non_finite_samples: u64,
    /// The first pixel (x, y) that had one.
    pub first_non_finite: Option<(u32, u32)>,
}

impl RenderStats {
    pub fn mrays_per_second(&self) -> f64 {
        self.rays as f64 / self.wall.as_secs_f64().max(1e-9) / 1e6
    }
}

/// Renders `world` at `settings` with `radiance` as the integrator, one
/// camera ray at a time; `on_row` is called after each finished row (for a
/// progress bar), from any thread.
pub fn render_with<F>(
    world: &World,
    settings: &Settings,
    radiance: F,
    on_row: &(dyn Fn() + Sync),
) -> Rendered
where
    F: Fn(&World, &Settings, &Ray, &mut Sampler, &mut u64) -> Rgb + Sync,
{
    render_packets_with(
        world,
        settings,
        |world, settings, rays, samplers, count, out| {
            for ((ray, sampler), out) in rays.iter().zip(samplers).zip(out) {
                *out = radiance(world, settings, ray, sampler, count);
            }
        },
        on_row,
    )
}

/// [`render_with`], rendering each row only while `keep_going()`; `None`
/// where it was stopped (as [`render_while`]).
pub fn render_with_while<F>(
    world: &World,
    settings: &Settings,
    radiance: F,
    keep_going: &(dyn Fn() -> bool + Sync),
) -> Option<Rendered>
where
    F: Fn(&World, &Settings, &Ray, &mut Sampler, &mut u64) -> Rgb + Sync,
{
    let rendered = render_packets_while(
        world,
        settings,
        |world, settings, rays, samplers, count, out| {
            for ((ray, sampler), out) in rays.iter().zip(samplers).zip(out) {
                *out = radiance(world, settings, ray, sampler, count);
            }
        },
        &|| {},
        keep_going,
    );
    keep_going().then_some(rendered)
}

/// Renders `world` at `settings` with an integrator that takes the camera
/// rays of up to [`PACKET_SIZE`] neighbouring pixels of a row at once (same
/// sample index), each with its pixel's sampler, and writes their radiance
/// to `out`; `count` counts the rays cast. The pixels' sums are exact
/// ([`SampleSum`]): the image does not depend on the packets, nor on the
/// order of the samples.
pub fn render_packets_with<F>(
    world: &World,
    settings: &Settings,
    radiance: F,
    on_row: &(dyn Fn() + Sync),
) -> Rendered
where
    F: Fn(&World, &Settings, &[Ray], &mut [Sampler], &mut u64, &mut [Rgb]) + Sync,
{
    render_packets_while(world, settings, radiance, on_row, &|| true)
}

/// [`render_packets_with`], rendering each row only while `keep_going()`
/// says so (asked once a row, before it starts): a row begun after it says
/// no is left black at no cost, so that a render whose result is no longer
/// wanted ends within about one row's time ([`render_while`]).
fn render_packets_while<F>(
    world: &World,
    settings: &Settings,
    radiance: F,
    on_row: &(dyn Fn() + Sync),
    keep_going: &(dyn Fn() -> bool + Sync),
) -> Rendered
where
    F: Fn(&World, &Settings, &[Ray], &mut [Sampler], &mut u64, &mut [Rgb]) + Sync,
{
    if image_size(world, settings).2 == 1 {
        // One sample a pixel: its mean without the exact sums (the same
        // image bit for bit, `sample_sum::one_sample_mean`).
        return render_rows_with(
            world,
            settings,
            |world, settings, y, _, means, stats| {
                if keep_going() {
                    one_sample_row(world, settings, &radiance, y, means, stats)
                }
            },
            |mean: &Rgb, _| (*mean, Rgb::ZERO),
            on_row,
        );
    }
    render_rows_with(
        world,
        settings,
        |world, settings, y, samples, sums, stats| {
            if keep_going() {
                packet_row(world, settings, &radiance, y, samples, sums, stats)
            }
        },
        sum_moments,
        on_row,
    )
}

/// Renders `world` at `settings` with a row integrator (see [`sum_rows_with`])
/// that leaves a `T` per pixel (its exact sums, or for one sample a pixel
/// its mean), from which `pixel(t, spp)` makes the pixel's mean and variance.
fn render_rows_with<R, T, P>(
    world: &World,
    settings: &Settings,
    row_sums: R,
    pixel: P,
    on_row: &(dyn Fn() + Sync),
) -> Rendered
where
    R: Fn(&World, &Settings, u32, Range<u32>, &mut [T], &mut RowStats) + Sync,
    T: Clone + Default,
    P: Fn(&T, u32) -> (Rgb, Rgb) + Sync,
{
    let start = Instant::now();
    let (width, height, spp) = image_size(world, settings);

    // Each row is written in place, by whichever thread renders it, into
    // buffers that are not zeroed first: every pixel of every row is written
    // once (at 1080p, zeroing would be 2 × 25 MB of stores, all overwritten).
    let pixel_count = width as usize * height as usize;
    let mut means: Vec<Rgb> = Vec::with_capacity(pixel_count);
    let mut variances: Vec<Rgb> = Vec::with_capacity(pixel_count);
    let rows = means.spare_capacity_mut()[..pixel_count]
        .par_chunks_mut(width as usize)
        .zip(variances.spare_capacity_mut()[..pixel_count].par_chunks_mut(width as usize));
    let mut stats = sum_rows_with(
        world,
        settings,
        row_sums,
        0..spp,
        rows,
        |(mean_row, var_row), x, sum| {
            let (mean, variance) = pixel(sum, spp);
            mean_row[x].write(mean);
            var_row[x].write(variance);
        },
        on_row,
    );
    // SAFETY: `sum_rows_with` wrote all `pixel_count` pixels of both
    // buffers (the packets of a row cover x = 0..width; a panic in a row
    // would have propagated before this point).
    unsafe {
        means.set_len(pixel_count);
        variances.set_len(pixel_count);
    }
    stats.wall = start.elapsed();
    Rendered {
        image: Image::from_pixels(width, height, means),
        variance: Image::from_pixels(width, height, variances),
        stats,
    }
}

/// Width, height and spp (at least 1) of the render of `world` at `settings`.
fn image_size(world: &World, settings: &Settings) -> (u32, u32, u32) {
    (world.width(), world.height(), settings.spp.max(1))
}

/// The exact sums of sample indices `samples` of every pixel of `world` in
/// `mode` at `settings`, row-major: what a part of a render holds (`crate::parts`). Sample s
/// of a pixel is the very sample s of the whole render (the same sampler
/// stream), so the sums of parts that cover 0..spp add up to the whole
/// render's sums. `samples` must lie within 0..spp.
pub fn render_sums(
    world: &World,
    settings: &Settings,
    mode: Mode,
    samples: Range<u32>,
    on_row: &(dyn Fn() + Sync),
) -> (Vec<SampleSum>, RenderStats) {
    let start = Instant::now();
    let (sums, mut stats) = sums_while(world, settings, mode, samples, on_row, &|| true);
    stats.wall = start.elapsed();
    (sums, stats)
}

/// [`render_sums`] that can be abandoned, as [`render_while`]: `keep_going`
/// is asked before each row and, in the local mode, before each packet;
/// once it says false the rest is skipped and `None` is returned. Where it
/// never does, the sums are [`render_sums`]'s exactly (`illum view` renders
/// its complete local image in such slices of samples between global rounds).
pub fn render_sums_while(
    world: &World,
    settings: &Settings,
    mode: Mode,
    samples: Range<u32>,
    keep_going: &(dyn Fn() -> bool + Sync),
) -> Option<Vec<SampleSum>> {
    let (sums, _) = sums_while(world, settings, mode, samples, &|| {}, keep_going);
    keep_going().then_some(sums)
}

/// The loop of [`render_sums`] and [`render_sums_while`]: the sums of
/// `samples` of every pixel, `keep_going` asked before each row and each
/// packet of the local mode (a skipped row's sums stay zero), `on_row`
/// called after each row.
fn sums_while(
    world: &World,
    settings: &Settings,
    mode: Mode,
    samples: Range<u32>,
    on_row: &(dyn Fn() + Sync),
    keep_going: &(dyn Fn() -> bool + Sync),
) -> (Vec<SampleSum>, RenderStats) {
    let (width, height, spp) = image_size(world, settings);
    assert!(
        samples.start < samples.end && samples.end <= spp,
        "samples {samples:?} outside 0..{spp}"
    );
    let pixel_count = width as usize * height as usize;
    let mut sums: Vec<SampleSum> = Vec::with_capacity(pixel_count);
    let rows = sums.spare_capacity_mut()[..pixel_count].par_chunks_mut(width as usize);
    let write = |row: &mut &mut [MaybeUninit<SampleSum>], x: usize, sum: &SampleSum| {
        row[x].write(*sum);
    };
    // Each integrator monomorphised into the loop (as `render` does), not
    // called through a pointer.
    let stats = match mode {
        Mode::Local => {
            let radiance = |w: &World,
                            s: &Settings,
                            rays: &[Ray],
                            samplers: &mut [Sampler],
                            count: &mut u64,
                            out: &mut [Rgb]| {
                if keep_going() {
                    crate::local::local_radiance_packet(w, s, rays, samplers, count, out);
                } else {
                    out.fill(Rgb::ZERO);
                }
            };
            sum_rows_with(
                world,
                settings,
                |w, s, y, samples, sums, stats| {
                    if keep_going() {
                        packet_row(w, s, &radiance, y, samples, sums, stats);
                    }
                },
                samples,
                rows,
                write,
                on_row,
            )
        }
        Mode::Global => sum_rows_with(
            world,
            settings,
            global_rows_while(Wavefront::chosen(), keep_going),
            samples,
            rows,
            write,
            on_row,
        ),
    };
    // SAFETY: as in `render_packets_with`, every pixel was written (a
    // skipped row's sums stay zero, `sum_rows_with`'s start).
    unsafe { sums.set_len(pixel_count) };
    (sums, stats)
}

/// What a row's integrator counts: the rays cast, and the samples dropped
/// (NaN, infinite or beyond the sums' range) with the first pixel (row-major
/// index) that had one.
#[derive(Clone, Copy, Debug)]
pub struct RowStats {
    pub rays: u64,
    pub dropped: u64,
    /// `u64::MAX` while none was dropped.
    pub first_dropped: u64,
}

impl Default for RowStats {
    fn default() -> RowStats {
        RowStats {
            rays: 0,
            dropped: 0,
            first_dropped: u64::MAX,
        }
    }
}

impl RowStats {
    /// Counts a dropped sample of pixel `pixel` (row-major index).
    #[inline]
    pub fn add_dropped(&mut self, pixel: u64) {
        self.dropped += 1;
        self.first_dropped = self.first_dropped.min(pixel);
    }
}

/// The image loop: for each row of `rows` (in parallel, one row per task),
/// `row_sums(world, settings, y, samples, sums, stats)` adds sample indices
/// `samples` of each pixel x of row y to `sums[x]` (zero at first);
/// `write(row, x, sum)` then stores pixel x's sums. Returns the statistics
/// (but for the wall time, which the callers measure).
fn sum_rows_with<R, Row, W, T>(
    world: &World,
    settings: &Settings,
    row_sums: R,
    samples: Range<u32>,
    rows: impl IndexedParallelIterator<Item = Row>,
    write: W,
    on_row: &(dyn Fn() + Sync),
) -> RenderStats
where
    R: Fn(&World, &Settings, u32, Range<u32>, &mut [T], &mut RowStats) + Sync,
    Row: Send,
    W: Fn(&mut Row, usize, &T) + Sync,
    T: Clone + Default,
{
    let (width, _, _) = image_size(world, settings);
    let total_rays = AtomicU64::new(0);
    let first_bad = AtomicU64::new(u64::MAX);
    let bad_count = AtomicU64::new(0);
    rows.enumerate().for_each(|(y, mut row)| {
        let mut stats = RowStats::default();
        let mut sums = vec![T::default(); width as usize];
        row_sums(
            world,
            settings,
            y as u32,
            samples.clone(),
            &mut sums,
            &mut stats,
        );
        for (x, sum) in sums.iter().enumerate() {
            write(&mut row, x, sum);
        }
        total_rays.fetch_add(stats.rays, Ordering::Relaxed);
        bad_count.fetch_add(stats.dropped, Ordering::Relaxed);
        first_bad.fetch_min(stats.first_dropped, Ordering::Relaxed);
        on_row();
    });
    let first = first_bad.load(Ordering::Relaxed);
    RenderStats {
        wall: Duration::ZERO,
        rays: total_rays.load(Ordering::Relaxed),
        non_finite_samples: bad_count.load(Ordering::Relaxed),
        first_non_finite: (first != u64::MAX)
            .then(|| ((first % width as u64) as u32, (first / width as u64) as u32)),
    }
}

/// Row `y` by a packet integrator: the packets of the row, each summing
/// sample indices `samples` in order into `sums`.
fn packet_row<F>(
    world: &World,
    settings: &Settings,
    radiance: &F,
    y: u32,
    samples: Range<u32>,
    sums: &mut [SampleSum],
    stats: &mut RowStats,
) where
    F: Fn(&World, &Settings, &[Ray], &mut [Sampler], &mut u64, &mut [Rgb]),
{
    let (width, _, _) = image_size(world, settings);
    let mut packet = CameraPacket::new(world, settings);
    let mut radiances = [Rgb::ZERO; PACKET_SIZE];
    for x0 in (0..width).step_by(PACKET_SIZE) {
        let n = (width - x0).min(PACKET_SIZE as u32) as usize;
        let pixel0 = y as u64 * width as u64 + x0 as u64;
        let mut runs = [SampleRun::default(); PACKET_SIZE];
        for s in samples.clone() {
            packet.trace(
                world,
                settings,
                radiance,
                (pixel0, x0, y, n, s),
                &mut stats.rays,
                &mut radiances,
            );
            for i in 0..n {
                if !runs[i].add_sample(radiances[i]) {
                    stats.add_dropped(pixel0 + i as u64);
                }
            }
            // A run holds at most RUN_LENGTH samples.
            if (s - samples.start) % RUN_LENGTH == RUN_LENGTH - 1 {
                for i in 0..n {
                    runs[i].fold_into(&mut sums[x0 as usize + i]);
                }
            }
        }
        for i in 0..n {
            runs[i].fold_into(&mut sums[x0 as usize + i]);
        }
    }
}

/// Row `y` at one sample a pixel by a packet integrator: each pixel's mean
/// straight from its sample (`sample_sum::one_sample_mean`: what
/// [`packet_row`]'s exact sums give for it, bit for bit), its sample counted
/// as dropped where it is refused.
fn one_sample_row<F>(
    world: &World,
    settings: &Settings,
    radiance: &F,
    y: u32,
    means: &mut [Rgb],
    stats: &mut RowStats,
) where
    F: Fn(&World, &Settings, &[Ray], &mut [Sampler], &mut u64, &mut [Rgb]),
{
    let (width, _, _) = image_size(world, settings);
    let mut packet = CameraPacket::new(world, settings);
    let mut radiances = [Rgb::ZERO; PACKET_SIZE];
    for x0 in (0..width).step_by(PACKET_SIZE) {
        let n = (width - x0).min(PACKET_SIZE as u32) as usize;
        let pixel0 = y as u64 * width as u64 + x0 as u64;
        packet.trace(
            world,
            settings,
            radiance,
            (pixel0, x0, y, n, 0),
            &mut stats.rays,
            &mut radiances,
        );
        for (i, l) in radiances[..n].iter().enumerate() {
            means[x0 as usize + i] = one_sample_mean(*l).unwrap_or_else(|| {
                stats.add_dropped(pixel0 + i as u64);
                Rgb::ZERO
            });
        }
    }
}

/// The camera rays and samplers of up to [`PACKET_SIZE`] neighbouring pixels
/// of a row for one sample index, kept from packet to packet of the row: each
/// sample overwrites them in place (the rays keep their origin, the eye, and
/// their infinite end).
struct CameraPacket {
    rays: [Ray; PACKET_SIZE],
    samplers: [Sampler; PACKET_SIZE],
}

impl CameraPacket {
    fn new(world: &World, settings: &Settings) -> CameraPacket {
        CameraPacket {
            rays: [Ray::infinite(world.camera().eye, Vec3::Z); PACKET_SIZE],
            samplers: std::array::from_fn(|_| Sampler::new(settings.sampler, settings.seed, 0, 0)),
        }
    }

    /// The radiance of sample `s` of the `n` pixels from (`x0`, `y`) (see
    /// [`CameraPacket::start_sample`]) by the packet integrator `radiance`,
    /// into `out[..n]`, counting its rays in `rays`.
    #[inline]
    fn trace<F>(
        &mut self,
        world: &World,
        settings: &Settings,
        radiance: &F,
        (pixel0, x0, y, n, s): (u64, u32, u32, usize, u32),
        rays: &mut u64,
        out: &mut [Rgb; PACKET_SIZE],
    ) where
        F: Fn(&World, &Settings, &[Ray], &mut [Sampler], &mut u64, &mut [Rgb]),
    {
        self.start_sample(world, settings, pixel0, x0, y, n, s);
        radiance(
            world,
            settings,
            &self.rays[..n],
            &mut self.samplers[..n],
            rays,
            &mut out[..n],
        );
    }

    /// Sample `s` of the `n` pixels from (`x0`, `y`), the first of which is
    /// pixel `pixel0` (row-major): each pixel's sampler, from which its
    /// jitter within the pixel is drawn first, and its camera ray.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn start_sample(
        &mut self,
        world: &World,
        settings: &Settings,
        pixel0: u64,
        x0: u32,
        y: u32,
        n: usize,
        s: u32,
    ) {
        // Film positions, then the directions of all the lanes at once
        // (unused lanes aim at the packet's first pixel's corner).
        let (mut fx, mut fy) = ([x0 as f32; PACKET_SIZE], [y as f32; PACKET_SIZE]);
        for (i, sampler) in self.samplers[..n].iter_mut().enumerate() {
            *sampler = Sampler::new(settings.sampler, settings.seed, pixel0 + i as u64, s as u64);
            let (jx, jy) = sampler.next_2d();
            fx[i] = (x0 + i as u32) as f32 + jx;
            fy[i] += jy;
        }
        let [dx, dy, dz] = world.camera().directions(fx, fy);
        for (i, ray) in self.rays[..n].iter_mut().enumerate() {
            ray.dir = Vec3::new(dx[i], dy[i], dz[i]);
        }
    }
}

/// Bytes per pixel a render may hold at its peak: the mean and variance images
/// (2 × 12 bytes) and an output buffer (≤ 12: EXR's f32 RGB) make 36; the
/// limit keeps 24 more as slack. It is the check for one render: `compare`,
/// which holds four renders and two more images at once (about 120 bytes a
/// pixel), is not covered by it. The scene limits (`check_render`: at most
/// 2^28 pixels) keep this under 16 GB.
pub const PEAK_BYTES_PER_PIXEL: u64 = 60;

/// The machine's memory (MemTotal of /proc/meminfo), if known.
pub fn machine_memory() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Refuses, before anything is allocated, an image that would need more
/// memory than `available` bytes (the machine's, from [`machine_memory`]).
pub fn check_memory(width: u32, height: u32, available: Option<u64>) -> Result<(), String> {
    refuse_beyond_memory(
        u64::from(width) * u64::from(height) * PEAK_BYTES_PER_PIXEL,
        available,
        || format!("image too large for this machine: {width} × {height} pixels"),
    )
}

/// Refuses a job that needs `need` bytes where the machine has `available`:
/// "WHAT need about X GiB, it has Y GiB", WHAT from `what`.
pub(crate) fn refuse_beyond_memory(
    need: u64,
    available: Option<u64>,
    what: impl FnOnce() -> String,
) -> Result<(), String> {
    match available {
        Some(have) if need > have => Err(format!(
            "{} need about {:.1} GiB, it has {:.1} GiB",
            what(),
            need as f64 / (1u64 << 30) as f64,
            have as f64 / (1u64 << 30) as f64
        )),
        _ => Ok(()),
    }
}

/// Renders `world` at `settings` in `mode` (the global mode by
/// [`Wavefront::chosen`]).
pub fn render(
    world: &World,
    settings: &Settings,
    mode: Mode,
    on_row: &(dyn Fn() + Sync),
) -> Rendered {
    match mode {
        Mode::Local => {
            render_packets_with(world, settings, crate::local::local_radiance_packet, on_row)
        }
        Mode::Global => render_global(world, settings, Wavefront::chosen(), on_row),
    }
}

/// Renders `world` at `settings` in the global mode, by `wavefront` (its
/// batch size and SIMD width change the speed, not the image).
pub fn render_global(
    world: &World,
    settings: &Settings,
    wavefront: Wavefront,
    on_row: &(dyn Fn() + Sync),
) -> Rendered {
    render_rows_with(world, settings, global_rows(wavefront), sum_moments, on_row)
}

/// [`render`] that can be abandoned: `keep_going` is asked before each row
/// (both modes) and each packet of the local mode; once it says false the
/// rows not begun are skipped whole (each left black, at no cost), the rest
/// of the rows in flight packet by packet, and `None` is returned (`illum view` abandons a
/// render whose edit is no longer the latest).
pub fn render_while(
    world: &World,
    settings: &Settings,
    mode: Mode,
    keep_going: &(dyn Fn() -> bool + Sync),
) -> Option<Rendered> {
    let rendered = match mode {
        // Asked once a row and once a packet: a cancelled render skips the
        // rows it has not begun, and the packets left of the rows in flight.
        Mode::Local => render_packets_while(
            world,
            settings,
            |w: &World,
             s: &Settings,
             rays: &[Ray],
             samplers: &mut [Sampler],
             count: &mut u64,
             out: &mut [Rgb]| {
                if keep_going() {
                    crate::local::local_radiance_packet(w, s, rays, samplers, count, out);
                } else {
                    out.fill(Rgb::ZERO);
                }
            },
            &|| {},
            keep_going,
        ),
        Mode::Global => render_rows_with(
            world,
            settings,
            global_rows_while(Wavefront::chosen(), keep_going),
            sum_moments,
            &|| {},
        ),
    };
    keep_going().then_some(rendered)
}

/// A pixel's mean and variance over `spp` samples from its exact sums.
fn sum_moments(sum: &SampleSum, spp: u32) -> (Rgb, Rgb) {
    (sum.mean(spp), sum.variance(spp))
}

/// The global mode's row integrator, for the image loop ([`sum_rows_with`]):
/// `wavefront::sum_row` by `wavefront`.
fn global_rows(
    wavefront: Wavefront,
) -> impl Fn(&World, &Settings, u32, Range<u32>, &mut [SampleSum], &mut RowStats) + Sync {
    move |world, settings, y, samples, sums, stats| {
        crate::wavefront::sum_row(world, settings, y, samples, wavefront, sums, stats)
    }
}

/// [`global_rows`] that skips each row begun once `keep_going` says false
/// (its sums stay zero).
fn global_rows_while(
    wavefront: Wavefront,
    keep_going: &(dyn Fn() -> bool + Sync),
) -> impl Fn(&World, &Settings, u32, Range<u32>, &mut [SampleSum], &mut RowStats) + Sync + '_ {
    let rows = global_rows(wavefront);
    move |world, settings, y, samples, sums, stats| {
        if keep_going() {
            rows(world, settings, y, samples, sums, stats);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;
    use std::sync::atomic::AtomicUsize;

    const SCENE: &str = r#"
[render]
width = 40
height = 6
spp = 4
[camera]
eye = [0, 1, 4]
target = [0, 0, 0]
[[objects]]
shape = "sphere"
[[lights]]
type = "point"
position = [1, 2, 2]
intensity = 5
"#;

    fn world() -> (World, Settings) {
        let scene = crate::scene::parse_scene(SCENE, Path::new("render-test.toml")).unwrap();
        (World::build(&scene).unwrap(), Settings::of(&scene.render))
    }

    /// A render abandoned from the start asks `keep_going` once a row (and
    /// once more at the end), in both modes, not once a packet: its rows are
    /// skipped whole, so `illum view` can abandon a long local render within
    /// about a row's time. One that goes on is `render`'s image bit for bit.
    #[test]
    fn an_abandoned_render_skips_its_rows_and_a_kept_one_is_the_render() {
        let (world, settings) = world();
        for mode in [Mode::Local, Mode::Global] {
            let asked = AtomicUsize::new(0);
            let abandoned = render_while(&world, &settings, mode, &|| {
                asked.fetch_add(1, Ordering::Relaxed);
                false
            });
            assert!(abandoned.is_none());
            assert_eq!(
                asked.load(Ordering::Relaxed),
                6 + 1,
                "{mode:?}: once a row, then the answer"
            );

            let kept = render_while(&world, &settings, mode, &|| true).expect("kept");
            let want = render(&world, &settings, mode, &|| {});
            let bits = |i: &Image| -> Vec<u32> {
                i.pixels
                    .iter()
                    .flat_map(|p| p.to_array())
                    .map(f32::to_bits)
                    .collect()
            };
            assert_eq!(bits(&kept.image), bits(&want.image), "{mode:?}");
        }
    }

    /// Slices of the samples by `render_sums_while` add up to
    /// `render_sums`' sums of them all, exactly, in both modes; abandoned
    /// from the start, it asks once a row (then for the answer) and gives
    /// `None`.
    #[test]
    fn slices_of_samples_add_up_to_the_whole_and_can_be_abandoned() {
        let (world, settings) = world();
        for mode in [Mode::Local, Mode::Global] {
            let (whole, _) = render_sums(&world, &settings, mode, 0..4, &|| {});
            let first = render_sums_while(&world, &settings, mode, 0..1, &|| true).unwrap();
            let rest = render_sums_while(&world, &settings, mode, 1..4, &|| true).unwrap();
            let added: Vec<SampleSum> = first
                .iter()
                .zip(&rest)
                .map(|(a, b)| a.checked_add(b).unwrap())
                .collect();
            assert_eq!(added, whole, "{mode:?}");
            let asked = AtomicUsize::new(0);
            let abandoned = render_sums_while(&world, &settings, mode, 0..4, &|| {
                asked.fetch_add(1, Ordering::Relaxed);
                false
            });
            assert!(abandoned.is_none());
            assert_eq!(asked.load(Ordering::Relaxed), 6 + 1, "{mode:?}");
        }
    }
}
