//! The view's render thread: the local image of the latest edit at once,
//! then the global image refined round by round, and the live figures.
//!
//! Rules:
//! - One thread renders (on rayon's pool); the web server only reads what it
//!   publishes, so a request never waits for a render.
//! - Each accepted edit gets the next generation number and replaces the one
//!   pending slot: a flood of edits leaves one render to do, the latest.
//! - A render in flight is abandoned as soon as the generation moves on: its
//!   integrator returns black for every packet once the counter has changed
//!   (checked per packet of up to 8 pixels), and the image is thrown away.
//!   Uncancelled, the integrator is the one `render::render` uses, so the
//!   local image is `illum render`'s bit for bit.
//! - The local image: the scene as edited, local mode, the scene's shading,
//!   shadows, spp and seed (exactly `illum render SCENE`); where spp > 1 a
//!   1-spp preview (same seed) is published first, marked not complete.
//! - The order of an edit's renders: the local preview, the first global
//!   round (1 spp), then the complete local image and the direct image in
//!   slices of samples between the global rounds: before a round of s spp,
//!   the next [`SLICE_SPP_PER_ROUND_SPP`]·s samples of the local image (a
//!   step of its own) or, once it is complete, of the direct image (in the
//!   same step as the round). A slice holds the exact sums of its samples
//!   (`render::render_sums_while`), and the image of the slices covering
//!   0..spp is `illum render`'s bit for bit (`render.rs`' determinism: any
//!   split of the samples). So the global side refines while the local
//!   image completes: at 512² on the Cornell box (64 spp) it reaches 8 spp
//!   5 s after an edit (`benches/view_latency.py`), where it reached 1
//!   while it waited for the complete local and the direct image.
//! - The global image: the scene in the physical reading (as `illum render
//!   --mode global`), in rounds of 1, 1, 2, 4, … spp (at most
//!   [`MAX_ROUND_SPP`] a round) until [`MAX_GLOBAL_SPP`] in all. Round k
//!   (k ≥ 1) uses the seed `seed ^ k·0x9E3779B97F4A7C15` (round 0 the
//!   scene's own), so the rounds are independent; the frame is their running
//!   mean weighted by spp, accumulated in f64. Same scene, same frames.
//! - The terms (`aov.rs`: emission, ambient, diffuse, specular, visibility
//!   of the complete local image), only once a page has asked for them
//!   ([`Shared::request_terms`]: the terms view, the pixel inspector), then
//!   for every edit, next after the complete local image. Five scalar passes
//!   of the local model: not rendered unless wanted.
//! - One geometry and BVH for every world of an edit and across edits
//!   (`World::build_reusing`): the local, global and direct images' worlds
//!   differ only in the reading of the materials (classic or physical) and
//!   in render settings, and an edit changes only lights, material values
//!   and settings, so the BVH is built once, for the first scene, and again
//!   only for a scene whose objects differ (`Geometry::is_of`).
//!   [`Shared::geometry_builds`] counts the builds.
//! - The direct image (`illum compare`'s: the local model without ambient
//!   on `compare::comparable`'s scene, at the scene's spp and seed; equal to
//!   the global image at max_depth 2 in expectation, MODEL.md identity 1)
//!   is published once rendered ([`Published::direct`]), so that the server
//!   can show the indirect light, global − direct, of every later global
//!   frame of the edit.
//! - Each change of what the server shows (a publication, an accepted edit,
//!   the stop) is told to the receivers of [`Shared::changes`]: the
//!   `/api/events` sockets (`events.rs`).
//! - The figures, after each global round once the local image is complete: mean radiance of the local and
//!   the global frame; the indirect share Σ(global − direct)/Σ global, with
//!   direct the local model without ambient on `compare::comparable`'s scene
//!   (as `illum compare` takes it); RMSE and relMSE of the local frame shown
//!   against the global frame (`metrics::error_figures`).

use super::edit::SceneDocument;
use crate::aov::{TERM_NAMES, render_terms};
use crate::compare::{self, comparable};
use crate::image::Image;
use crate::metrics::{ErrorFigures, error_figures};
use crate::render::{Mode, Rendered, Settings, render_sums_while, render_while};
use crate::sample_sum::SampleSum;
use crate::scene::{Model, Rgb, Scene};
use crate::world::{Geometry, World};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};

/// The most samples per pixel one global round renders.
pub const MAX_ROUND_SPP: u32 = 64;
/// The global refinement stops at this many samples per pixel.
pub const MAX_GLOBAL_SPP: u32 = 4096;
/// Local samples per pixel of a slice of the complete local (or direct)
/// image per sample of the global round that follows it: global samples
/// cost several local ones (about 4 on the Cornell box), so that the two
/// sides share the cores, the local one ahead.
pub const SLICE_SPP_PER_ROUND_SPP: u32 = 8;

/// A published image.
#[derive(Clone)]
pub struct Frame {
    /// Unique per published frame (local and global share the counter).
    pub id: u64,
    /// The edit it shows.
    pub generation: u64,
    pub spp: u32,
    /// The local frame: rendered at the scene's spp (not the 1-spp preview).
    /// The global frame: at [`MAX_GLOBAL_SPP`], refinement over.
    pub complete: bool,
    pub image: Arc<Image>,
}

/// The compare report's figures for the current frames.
#[derive(Clone, Debug, Serialize)]
pub struct Figures {
    pub generation: u64,
    pub global_spp: u32,
    /// The global frame's own noise: sqrt of the mean over pixels and
    /// channels of its variance / spp (`None` at 1 spp), which the error
    /// figures against it include.
    pub global_noise_rmse: Option<f64>,
    pub local_mean_radiance: [f64; 3],
    pub global_mean_radiance: [f64; 3],
    /// Σ (global − direct) / Σ global over all pixels and channels; `None`
    /// until the direct image is rendered (after the first global round).
    pub indirect_share: Option<f64>,
    /// Ia*: the ambient that best imitates the indirect light (the
    /// least-squares fit of direct + K·Ia to global, `illum compare`'s) and
    /// its standard error; `None` until the direct image is rendered.
    pub best_fit_ambient: Option<[f64; 3]>,
    pub best_fit_ambient_standard_error: Option<[f64; 3]>,
    pub local_vs_global: ErrorFigures,
}

/// The terms of one complete local frame, each a frame of its own (for the
/// image routes), in [`TERM_NAMES`]' order.
#[derive(Clone)]
pub struct TermFrames {
    pub generation: u64,
    /// The id of the local frame they split.
    pub local_id: u64,
    pub frames: Vec<(&'static str, Frame)>,
}

impl TermFrames {
    /// The term called `name`.
    pub fn get(&self, name: &str) -> Option<&Frame> {
        self.frames.iter().find(|(n, _)| *n == name).map(|(_, f)| f)
    }
}

/// What the render thread publishes and the server reads.
#[derive(Default)]
pub struct Published {
    pub local: Option<Frame>,
    pub global: Option<Frame>,
    /// The terms of the local frame, where asked for and rendered.
    pub terms: Option<TermFrames>,
    /// The direct image of the global frame's edit, once rendered (after
    /// the first global round and the complete local image).
    pub direct: Option<Frame>,
    pub figures: Option<Figures>,
    /// The per-pixel sample variance of the global frame's samples, pooled
    /// over its rounds (published with it): what `illum compare`'s report
    /// takes of a global image, for the comparison that Save writes.
    pub global_variance: Option<Arc<Image>>,
    /// Why the latest edit could not be rendered (the scene failed to build).
    pub error: Option<String>,
}

/// The latest accepted edit, not yet picked up by the render thread.
struct Pending {
    generation: u64,
    scene: Scene,
}

/// State shared by the server and the render thread.
pub struct Shared {
    /// The generation of the latest accepted edit.
    pub generation: AtomicU64,
    /// The document of the latest accepted edit (held while an edit is checked).
    pub document: Mutex<SceneDocument>,
    pub published: Mutex<Published>,
    pending: Mutex<Option<Pending>>,
    wake: Condvar,
    stop: AtomicBool,
    next_frame_id: AtomicU64,
    /// A page asked for the terms: render them for every edit from now on.
    want_terms: AtomicBool,
    /// How many times the render thread built a geometry and its BVH (the
    /// first scene's, then only where an edit's objects differ).
    pub geometry_builds: AtomicU64,
    /// The geometry built before the render thread started, if any
    /// ([`Shared::over`]): its first world is built over it.
    first_geometry: Mutex<Option<Arc<Geometry>>>,
    /// Counts the changes of what `/api/state` shows (a publication, an
    /// accepted edit, the stop); the events sockets wait on it.
    changes: tokio::sync::watch::Sender<u64>,
    /// The PNGs encoded last (the image routes', and each local frame's
    /// at the page's look, encoded here as it is published).
    pub png_cache: Mutex<super::PngCache>,
}

impl Shared {
    pub fn new(document: SceneDocument, scene: Scene) -> Arc<Shared> {
        Shared::over(document, scene, None)
    }

    /// [`Shared::new`], the render thread to build its first world over
    /// `geometry` (already built, and counted in
    /// [`Shared::geometry_builds`]) where that is `scene`'s.
    pub fn over(
        document: SceneDocument,
        scene: Scene,
        geometry: Option<Arc<Geometry>>,
    ) -> Arc<Shared> {
        Arc::new(Shared {
            generation: AtomicU64::new(0),
            document: Mutex::new(document),
            published: Mutex::new(Published::default()),
            pending: Mutex::new(Some(Pending {
                generation: 0,
                scene,
            })),
            wake: Condvar::new(),
            stop: AtomicBool::new(false),
            next_frame_id: AtomicU64::new(0),
            want_terms: AtomicBool::new(false),
            geometry_builds: AtomicU64::new(u64::from(geometry.is_some())),
            first_geometry: Mutex::new(geometry),
            changes: tokio::sync::watch::Sender::new(0),
            png_cache: Mutex::new(super::PngCache::default()),
        })
    }

    /// Hands the render thread `scene` as the edit `generation` (called with
    /// the document's lock held, so generations arrive in order), replacing
    /// any edit it has not started on.
    pub fn submit(&self, generation: u64, scene: Scene) {
        self.generation.store(generation, Ordering::SeqCst);
        *lock(&self.pending) = Some(Pending { generation, scene });
        self.wake.notify_all();
        self.changed();
    }

    /// A receiver that sees every change of what `/api/state` shows from
    /// now on (changes in a burst may be seen as one).
    pub fn changes(&self) -> tokio::sync::watch::Receiver<u64> {
        self.changes.subscribe()
    }

    /// Tells the receivers of [`Shared::changes`] that the state changed.
    fn changed(&self) {
        self.changes.send_modify(|n| *n = n.wrapping_add(1));
    }

    /// Applies `write` to what is published, then tells the receivers.
    fn publish(&self, write: impl FnOnce(&mut Published)) {
        write(&mut lock(&self.published));
        self.changed();
    }

    /// Whether [`Shared::stop`] was called.
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }

    /// Asks for the terms of every complete local image from now on (the
    /// first call wakes the render thread).
    pub fn request_terms(&self) {
        if !self.want_terms.swap(true, Ordering::SeqCst) {
            let _guard = lock(&self.pending);
            self.wake.notify_all();
        }
    }

    fn wants_terms(&self) -> bool {
        self.want_terms.load(Ordering::SeqCst)
    }

    /// Asks the render thread to end (it does after the packet in flight).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
        self.generation.fetch_add(1, Ordering::SeqCst);
        {
            let _guard = lock(&self.pending);
            self.wake.notify_all();
        }
        self.changed();
    }

    fn frame(&self, generation: u64, spp: u32, complete: bool, image: Image) -> Frame {
        Frame {
            id: self.next_frame_id.fetch_add(1, Ordering::SeqCst),
            generation,
            spp,
            complete,
            image: Arc::new(image),
        }
    }

    /// Publishes a local frame of the latest edit (the global frame and the
    /// figures of an earlier one go), its PNG encoded first at the look the
    /// page last asked for, before the next render takes the cores.
    fn publish_local(&self, frame: Frame) {
        if self.current(frame.generation) {
            super::pre_encode_local(&self.png_cache, &frame);
        }
        self.publish(|published| {
            if !self.current(frame.generation) {
                return;
            }
            if published
                .global
                .as_ref()
                .is_some_and(|g| g.generation != frame.generation)
            {
                published.global = None;
                published.global_variance = None;
                published.figures = None;
            }
            if published
                .direct
                .as_ref()
                .is_some_and(|d| d.generation != frame.generation)
            {
                published.direct = None;
            }
            published.terms = None;
            published.local = Some(frame);
            published.error = None;
        });
    }

    fn current(&self, generation: u64) -> bool {
        self.generation.load(Ordering::SeqCst) == generation && !self.stop.load(Ordering::SeqCst)
    }
}

/// A poisoned lock (a panic elsewhere) still holds consistent data here:
/// every write under these locks is a single assignment.
pub fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The render thread's loop; returns when [`Shared::stop`] is called.
pub fn run(shared: &Shared) {
    let mut job: Option<Job> = None;
    // The last geometry built: the next edit's worlds are built over it.
    let mut geometry: Option<Arc<Geometry>> = lock(&shared.first_geometry).take();
    loop {
        let pending = {
            let mut slot = lock(&shared.pending);
            loop {
                if shared.stop.load(Ordering::SeqCst) {
                    return;
                }
                if slot.is_some() || job.as_ref().is_some_and(|j| j.has_work(shared)) {
                    break slot.take();
                }
                slot = shared.wake.wait(slot).unwrap_or_else(|e| e.into_inner());
            }
        };
        if let Some(p) = pending {
            drop(job.take()); // its worlds go before the next ones are built
            job = Job::start(shared, p, &mut geometry);
        } else if let Some(j) = job.as_mut() {
            j.refine(shared);
        }
    }
}

/// The renders of one edit.
struct Job {
    generation: u64,
    global_scene: Scene,
    global_world: World,
    /// The local mode's world where it is not `global_world` (a classic
    /// scene), until the complete local image is rendered.
    local_world: Option<World>,
    /// The scene's settings: the complete local image's.
    local_settings: Settings,
    /// The local frame published last: the 1-spp preview, then the complete one.
    local: Frame,
    /// The complete local image's slices so far.
    local_slices: Slices,
    /// The direct image's slices so far.
    direct_slices: Slices,
    /// A global round was rendered since the last slice: a slice is next.
    slice_due: bool,
    /// The direct image's settings: `compare::comparable`'s scene (Phong
    /// shading, shadow rays), its spp, no ambient term. It renders on
    /// `global_world`: `comparable` changes the model to the physical
    /// reading, which `global_scene` has already, and render settings, which
    /// are not in a world.
    direct_settings: Settings,
    /// The direct image, once rendered (also published).
    direct: Option<Frame>,
    /// What the live Ia* takes besides the direct and the global image,
    /// rendered with the direct image.
    direct_fit: Option<DirectFit>,
    /// Σ spp_k · image_k over the rounds so far, per channel.
    sum: Vec<[f64; 3]>,
    /// Σ over the rounds of each round's Σ x² per pixel and channel, from
    /// its mean and sample variance: (n_k − 1)·var_k + n_k·mean_k².
    sum_sq: Vec<[f64; 3]>,
    spp: u32,
    round: u64,
    /// Superseded or failed: nothing more to render.
    abandoned: bool,
    /// The terms of the complete local image are published.
    terms_done: bool,
}

impl Job {
    /// Renders the first local image of `p` (published at once): the 1-spp
    /// preview where the scene's spp > 1, else the complete image. `None` if
    /// the edit was superseded meanwhile or the scene failed to build (the
    /// error is published). The worlds are built over `geometry` where it
    /// is the scene's, and `geometry` becomes theirs.
    fn start(shared: &Shared, p: Pending, geometry: &mut Option<Arc<Geometry>>) -> Option<Job> {
        let g = p.generation;
        let mut global_scene = p.scene.clone();
        global_scene.model = Model::Physical;
        let (direct_scene, _) = comparable(&p.scene, "the view");
        let direct_settings = Settings {
            spp: global_scene.render.spp,
            ambient: false,
            ..Settings::of(&direct_scene.render)
        };
        let local_world = build(shared, &p.scene, geometry)?;
        let local_settings = Settings::of(&p.scene.render);
        let preview = Settings {
            spp: 1,
            ..local_settings
        };
        let first = cancellable(shared, g, &local_world, &preview, Mode::Local)?;
        let local = shared.frame(g, 1, local_settings.spp == 1, first.image);
        shared.publish_local(local.clone());
        // The scene of a physical model is the global mode's: one world for both.
        let (global_world, local_world) = if global_scene == p.scene {
            (local_world, None)
        } else {
            (build(shared, &global_scene, geometry)?, Some(local_world))
        };
        let pixels = global_world.width() as usize * global_world.height() as usize;
        Some(Job {
            generation: g,
            direct_settings,
            global_scene,
            global_world,
            local_world,
            local_settings,
            local,
            local_slices: Slices::default(),
            direct_slices: Slices::default(),
            slice_due: false,
            direct: None,
            direct_fit: None,
            sum: vec![[0.0; 3]; pixels],
            sum_sq: vec![[0.0; 3]; pixels],
            spp: 0,
            round: 0,
            abandoned: false,
            terms_done: false,
        })
    }

    /// The next slice of the complete local image (the scene's spp), which
    /// is published once complete; false if superseded.
    fn render_local_slice(&mut self, shared: &Shared) -> bool {
        let world = self.local_world.as_ref().unwrap_or(&self.global_world);
        let count = self.slice_spp();
        let g = self.generation;
        let settings = &self.local_settings;
        if !self
            .local_slices
            .render_next(world, settings, count, &|| shared.current(g))
        {
            return false;
        }
        if let Some(sums) = self.local_slices.finish(settings) {
            let spp = settings.spp.max(1);
            let image = image_of_sums(world, &sums, |s| s.mean(spp));
            self.local = shared.frame(g, settings.spp, true, image);
            shared.publish_local(self.local.clone());
        }
        true
    }

    /// The next slice of the direct image (the local model without ambient
    /// on the direct scene), published once complete; false if superseded.
    fn render_direct_slice(&mut self, shared: &Shared) -> bool {
        let count = self.slice_spp();
        let g = self.generation;
        let (world, settings) = (&self.global_world, &self.direct_settings);
        if !self
            .direct_slices
            .render_next(world, settings, count, &|| shared.current(g))
        {
            return false;
        }
        if let Some(sums) = self.direct_slices.finish(settings) {
            let spp = settings.spp.max(1);
            let image = image_of_sums(world, &sums, |s| s.mean(spp));
            let variance = image_of_sums(world, &sums, |s| s.variance(spp));
            drop(sums);
            // K, the ambient coefficient image of the live Ia*, as `illum
            // compare` renders it (the scene's spp and seed).
            let Some(ka) =
                compare::ambient_coefficient_image(world, settings, &|| shared.current(g))
            else {
                return false;
            };
            self.direct_fit = Some(DirectFit {
                variance,
                ka: ka.image,
            });
            let frame = shared.frame(g, settings.spp, true, image);
            shared.publish(|published| {
                if shared.current(g) {
                    published.direct = Some(frame.clone());
                }
            });
            self.direct = Some(frame);
        }
        true
    }

    /// The samples of the next slice: [`SLICE_SPP_PER_ROUND_SPP`] times
    /// the next global round's.
    fn slice_spp(&self) -> u32 {
        SLICE_SPP_PER_ROUND_SPP.saturating_mul(self.next_round_spp())
    }

    /// The spp of the next global round: 1, 1, 2, 4, … (the spp so far),
    /// at most [`MAX_ROUND_SPP`].
    fn next_round_spp(&self) -> u32 {
        if self.spp == 0 {
            1
        } else {
            self.spp.min(MAX_ROUND_SPP)
        }
    }

    /// The terms of the complete local image, published; false if superseded.
    fn render_terms(&mut self, shared: &Shared) -> bool {
        let world = self.local_world.as_ref().unwrap_or(&self.global_world);
        let g = self.generation;
        let terms = render_terms(world, &self.local_settings, &|| shared.current(g));
        let Some(terms) = terms else {
            return false;
        };
        let images = terms.named().map(|(_, image)| image.clone());
        let frames = TERM_NAMES
            .into_iter()
            .zip(images)
            .map(|(name, image)| (name, shared.frame(g, self.local_settings.spp, true, image)))
            .collect();
        shared.publish(|published| {
            if shared.current(g) {
                published.terms = Some(TermFrames {
                    generation: g,
                    local_id: self.local.id,
                    frames,
                });
            }
        });
        self.terms_done = true;
        true
    }

    fn converged(&self) -> bool {
        self.abandoned
            || (self.local.complete && self.direct.is_some() && self.spp >= MAX_GLOBAL_SPP)
    }

    /// Whether [`Job::refine`] has something to render: global rounds, or
    /// terms a page asked for.
    fn has_work(&self, shared: &Shared) -> bool {
        !self.converged() || (!self.abandoned && !self.terms_done && shared.wants_terms())
    }

    /// The next render of the edit: the first global round (1 spp, so that
    /// the first global frame comes right after the local preview); then,
    /// after each global round, a slice of the complete local image (a step
    /// of its own) until it is complete, its terms where asked for, then a
    /// slice of the direct image of the figures before the next round
    /// (the same step) until it is complete; the global rounds, each
    /// published with the figures (once the local image is complete).
    fn refine(&mut self, shared: &Shared) {
        // Once the global side is done, only slices are left.
        let slice_due = self.spp > 0 && (self.slice_due || self.spp >= MAX_GLOBAL_SPP);
        if slice_due && !self.local.complete {
            self.abandoned = !self.render_local_slice(shared);
            self.slice_due = false;
            return;
        }
        if self.spp > 0 && self.local.complete && !self.terms_done && shared.wants_terms() {
            self.abandoned = !self.render_terms(shared);
            return;
        }
        if slice_due && self.direct.is_none() {
            if !self.render_direct_slice(shared) {
                self.abandoned = true;
                return;
            }
            self.slice_due = false;
        }
        if self.spp >= MAX_GLOBAL_SPP || self.abandoned {
            return;
        }
        let round_spp = self.next_round_spp();
        let base = Settings::of(&self.global_scene.render);
        let settings = Settings {
            spp: round_spp,
            seed: base.seed ^ self.round.wrapping_mul(0x9E37_79B9_7F4A_7C15),
            ..base
        };
        let rendered = cancellable(
            shared,
            self.generation,
            &self.global_world,
            &settings,
            Mode::Global,
        );
        let Some(rendered) = rendered else {
            // Superseded: the next pending edit replaces this job.
            self.abandoned = true;
            return;
        };
        let weight = f64::from(round_spp);
        let moments = self.sum.iter_mut().zip(self.sum_sq.iter_mut());
        let rounds = rendered.image.pixels.iter().zip(&rendered.variance.pixels);
        for ((s, q), (p, v)) in moments.zip(rounds) {
            for c in 0..3 {
                (s[c], q[c]) = add_round((s[c], q[c]), weight, p[c], v[c]);
            }
        }
        self.spp += round_spp;
        self.round += 1;
        self.slice_due = true;
        let n = f64::from(self.spp);
        let (w, h) = (rendered.image.width, rendered.image.height);
        let mean = Image::from_pixels(
            w,
            h,
            self.sum
                .iter()
                .map(|s| Rgb::new((s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32))
                .collect(),
        );
        let variance = Image::from_pixels(
            w,
            h,
            self.sum
                .iter()
                .zip(&self.sum_sq)
                .map(|(s, q)| {
                    let v = |c: usize| pooled_variance(s[c], q[c], n) as f32;
                    Rgb::new(v(0), v(1), v(2))
                })
                .collect(),
        );
        let figures = self.local.complete.then(|| {
            let direct = self.direct.as_ref().zip(self.direct_fit.as_ref());
            figures(
                self.generation,
                self.spp,
                &self.local.image,
                &mean,
                &variance,
                direct.map(|(d, fit)| (&*d.image, fit, d.spp)),
            )
        });
        let frame = shared.frame(self.generation, self.spp, self.spp >= MAX_GLOBAL_SPP, mean);
        // Published only while current: a stale frame never replaces a newer one.
        shared.publish(|published| {
            if shared.current(self.generation) {
                published.global = Some(frame);
                published.global_variance = Some(Arc::new(variance));
                published.figures = figures;
            }
        });
    }
}

/// The running sums (Σx, Σx²) of a pixel's channel with a round of `n`
/// samples of mean `mean` and sample variance `variance` added: Σx grows by
/// n·mean, Σx² by (n − 1)·variance + n·mean² (the round's own Σx²).
fn add_round((sum, sum_sq): (f64, f64), n: f64, mean: f32, variance: f32) -> (f64, f64) {
    let mean = f64::from(mean);
    (
        sum + n * mean,
        sum_sq + (n - 1.0) * f64::from(variance) + n * mean * mean,
    )
}

/// The sample variance of `n` samples of sums (Σx, Σx²): (Σx² − (Σx)²/n) /
/// (n − 1), at least 0 (rounding); 0 for fewer than 2 samples.
fn pooled_variance(sum: f64, sum_sq: f64, n: f64) -> f64 {
    if n < 2.0 {
        return 0.0;
    }
    ((sum_sq - sum * sum / n) / (n - 1.0)).max(0.0)
}

/// An image of the local model rendered in slices of samples: the exact
/// sums of samples 0..done of each pixel (`sample_sum`), so that the image
/// of all the slices is the one render's bit for bit.
#[derive(Default)]
struct Slices {
    sums: Vec<SampleSum>,
    done: u32,
}

impl Slices {
    /// Renders the next `count` samples (at most those left of
    /// `settings.spp`) of `world` in the local mode, abandoned (false) once
    /// `keep_going` says no.
    fn render_next(
        &mut self,
        world: &World,
        settings: &Settings,
        count: u32,
        keep_going: &(dyn Fn() -> bool + Sync),
    ) -> bool {
        let spp = settings.spp.max(1);
        let end = self.done.saturating_add(count.max(1)).min(spp);
        if self.done >= end {
            return true;
        }
        let Some(sums) =
            render_sums_while(world, settings, Mode::Local, self.done..end, keep_going)
        else {
            return false;
        };
        if self.sums.is_empty() {
            self.sums = sums;
        } else {
            for (total, slice) in self.sums.iter_mut().zip(&sums) {
                *total = total
                    .checked_add(slice)
                    .expect("the sums of at most 2^32 − 1 samples in range do not overflow");
            }
        }
        self.done = end;
        true
    }

    /// Each pixel's sums, once all of `settings.spp` samples are summed
    /// (taken from the slices: 128 bytes a pixel).
    fn finish(&mut self, settings: &Settings) -> Option<Vec<SampleSum>> {
        (self.done >= settings.spp.max(1)).then(|| std::mem::take(&mut self.sums))
    }
}

/// The image of `world`'s size of `pixel` of each pixel's sums: their mean
/// over the spp, as `render::render` takes it, or their variance.
fn image_of_sums(world: &World, sums: &[SampleSum], pixel: impl Fn(&SampleSum) -> Rgb) -> Image {
    Image::from_pixels(
        world.width(),
        world.height(),
        sums.iter().map(pixel).collect(),
    )
}

/// `World::build_reusing(scene, geometry)`, counted in
/// [`Shared::geometry_builds`] where it built a geometry, which `geometry`
/// then holds; `None` where it fails, the error published.
fn build(shared: &Shared, scene: &Scene, geometry: &mut Option<Arc<Geometry>>) -> Option<World> {
    let world = World::build_reusing(scene, geometry.as_ref())
        .map_err(|e| shared.publish(|p| p.error = Some(e.to_string())))
        .ok()?;
    if !geometry
        .as_ref()
        .is_some_and(|g| Arc::ptr_eq(g, world.geometry()))
    {
        shared.geometry_builds.fetch_add(1, Ordering::SeqCst);
        *geometry = Some(world.geometry().clone());
    }
    Some(world)
}

/// What the live Ia* takes of the direct image's render besides the image:
/// its per-pixel sample variance, and K, the ambient coefficient image.
struct DirectFit {
    variance: Image,
    ka: Image,
}

/// The report's figures of the current frames: the global frame `global`
/// at `spp` (with its per-pixel variance pooled over the rounds), the
/// complete local image, and, once rendered, the direct image with its fit
/// and spp (`illum compare`'s: Ia* and its standard error, `compare.rs`).
fn figures(
    generation: u64,
    spp: u32,
    local: &Image,
    global: &Image,
    global_variance: &Image,
    direct: Option<(&Image, &DirectFit, u32)>,
) -> Figures {
    let sum = |img: &Image| -> f64 { img.pixels.iter().map(|p| f64::from(p.element_sum())).sum() };
    let global_sum = sum(global);
    Figures {
        generation,
        global_spp: spp,
        global_noise_rmse: crate::parts::merged_reference::noise_rmse(global_variance, spp),
        local_mean_radiance: local.mean_f64(),
        global_mean_radiance: global.mean_f64(),
        indirect_share: direct.map(|(d, _, _)| {
            if global_sum > 0.0 {
                (global_sum - sum(d)) / global_sum
            } else {
                0.0
            }
        }),
        best_fit_ambient: direct.map(|(d, fit, _)| compare::best_fit_ambient(d, &fit.ka, global)),
        best_fit_ambient_standard_error: direct.map(|(_, fit, direct_spp)| {
            compare::best_fit_ambient_standard_error(
                &fit.variance,
                direct_spp,
                &fit.ka,
                global_variance,
                spp,
            )
        }),
        local_vs_global: error_figures(local, global),
    }
}

/// `render::render(world, settings, mode)`, abandoned (`None`) once the
/// edit `generation` is no longer the latest (asked before each row of the
/// global mode and each packet of the local mode, `render::render_while`).
fn cancellable(
    shared: &Shared,
    generation: u64,
    world: &World,
    settings: &Settings,
    mode: Mode,
) -> Option<Rendered> {
    render_while(world, settings, mode, &|| shared.current(generation))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::render;
    use std::path::PathBuf;

    /// Rounds {1, 2, 3} (mean 2, variance 1) and {4, 5} (mean 4.5, variance
    /// 0.5) pool to the five samples' variance, by hand: mean 3, squared
    /// deviations 4 + 1 + 0 + 1 + 4 = 10, over 4: 2.5.
    #[test]
    fn rounds_pool_to_the_variance_of_all_their_samples() {
        let sums = add_round(add_round((0.0, 0.0), 3.0, 2.0, 1.0), 2.0, 4.5, 0.5);
        assert_eq!(sums, (15.0, 55.0));
        assert_eq!(pooled_variance(sums.0, sums.1, 5.0), 2.5);
        // One sample: no spread to measure.
        let one = add_round((0.0, 0.0), 1.0, 0.7, 0.0);
        assert_eq!(pooled_variance(one.0, one.1, 1.0), 0.0);
    }

    const SCENE: &str = r#"
[render]
width = 12
height = 8
spp = 3
[camera]
eye = [0, 1, 4]
target = [0, 0, 0]
[materials.lamp]
kd = 0
emission = 4
[[objects]]
shape = "sphere"
[[objects]]
shape = "rectangle"
transform = { scale = 3, rotate = { axis = [1, 0, 0], angle = -90 }, translate = [0, -1, 0] }
[[objects]]
shape = "rectangle"
material = "lamp"
transform = { scale = 0.5, rotate = { axis = [1, 0, 0], angle = 90 }, translate = [0, 2, 0] }
[[lights]]
type = "point"
position = [1, 2, 2]
intensity = 5
"#;

    fn bits(img: &Image) -> Vec<u32> {
        img.pixels
            .iter()
            .flat_map(|p| p.to_array().map(f32::to_bits))
            .collect()
    }

    fn started() -> (Arc<Shared>, Job, Scene) {
        started_with(SCENE)
    }

    /// The job of `text`'s scene, its preview rendered.
    fn started_with(text: &str) -> (Arc<Shared>, Job, Scene) {
        let path = PathBuf::from("renderer-test.toml");
        let scene = crate::scene::parse_scene(text, &path).unwrap();
        let doc = SceneDocument::new(path, toml::from_str(text).unwrap());
        let shared = Shared::new(doc, scene.clone());
        let pending = lock(&shared.pending).take().unwrap();
        let job = Job::start(&shared, pending, &mut None).unwrap();
        (shared, job, scene)
    }

    /// The first local frame is `illum render --spp 1`'s image, the first
    /// global frame `illum render --mode global --spp 1`'s, the next local
    /// frame `illum render`'s (complete); then the global spp double, and
    /// two runs of the same scene give the same frames bit for bit.
    #[test]
    fn the_rounds_start_from_illum_renders_images_and_repeat_exactly() {
        let (shared, mut job, scene) = started();
        let mut one_spp = scene.clone();
        one_spp.render.spp = 1;
        let preview = render(
            &World::build(&one_spp).unwrap(),
            &Settings::of(&one_spp.render),
            Mode::Local,
            &|| {},
        );
        assert_eq!(bits(&job.local.image), bits(&preview.image));
        assert!(!job.local.complete && job.local.spp == 1);

        let global = render(
            &World::build(&one_spp).unwrap(),
            &Settings::of(&one_spp.render),
            Mode::Global,
            &|| {},
        );
        job.refine(&shared);
        let first = lock(&shared.published).global.clone().unwrap();
        assert_eq!((first.spp, first.generation), (1, 0));
        assert_eq!(bits(&first.image), bits(&global.image));
        assert!(
            lock(&shared.published).figures.is_none(),
            "no figures against the preview"
        );

        job.refine(&shared);
        let local = render(
            &World::build(&scene).unwrap(),
            &Settings::of(&scene.render),
            Mode::Local,
            &|| {},
        );
        let shown = lock(&shared.published).local.clone().unwrap();
        assert!(shown.complete && shown.spp == 3);
        assert_eq!(bits(&shown.image), bits(&local.image));
        assert_eq!(
            lock(&shared.published).global.as_ref().unwrap().id,
            first.id,
            "the global frame stays"
        );

        let mut spps = Vec::new();
        for _ in 0..4 {
            job.refine(&shared);
            spps.push(lock(&shared.published).global.as_ref().unwrap().spp);
        }
        assert_eq!(spps, [2, 4, 8, 16]);
        let figures = lock(&shared.published).figures.clone().unwrap();
        assert!(figures.indirect_share.is_some());
        let last = lock(&shared.published).global.clone().unwrap();
        assert!(!last.complete);

        let (again_shared, mut again, _) = started();
        for _ in 0..6 {
            again.refine(&again_shared);
        }
        let again = lock(&again_shared.published).global.clone().unwrap();
        assert_eq!(bits(&again.image), bits(&last.image));
    }

    /// Asked for, the terms come right after the complete local image (the
    /// global frame stays meanwhile) and are `aov::render_terms`'s of the
    /// scene bit for bit; unasked, none are rendered.
    #[test]
    fn the_terms_come_when_asked_for_after_the_local_image() {
        let (shared, mut job, scene) = started();
        job.refine(&shared); // the first global round
        job.refine(&shared); // the complete local image
        job.refine(&shared); // a global round: no terms unasked
        assert!(lock(&shared.published).terms.is_none());
        assert_eq!(lock(&shared.published).global.as_ref().unwrap().spp, 2);

        shared.request_terms();
        job.refine(&shared);
        let published = lock(&shared.published);
        let terms = published.terms.as_ref().expect("the terms, once asked for");
        assert_eq!(
            published.global.as_ref().unwrap().spp,
            2,
            "no round meanwhile"
        );
        assert_eq!(terms.local_id, published.local.as_ref().unwrap().id);
        let want = crate::aov::render_terms(
            &World::build(&scene).unwrap(),
            &Settings::of(&scene.render),
            &|| true,
        )
        .unwrap();
        for (name, image) in want.named() {
            assert_eq!(bits(&terms.get(name).unwrap().image), bits(image), "{name}");
        }
    }

    /// The direct image comes after the complete local image and the
    /// global round after it (a slice of its own samples before each
    /// round: here one), and is `illum compare`'s: the local model without
    /// ambient on `comparable`'s scene, bit for bit; the next edit's first
    /// local frame takes it away with the global frame.
    #[test]
    fn the_direct_image_is_illum_compares_and_goes_with_its_edit() {
        let (shared, mut job, scene) = started();
        job.refine(&shared); // the first global round
        job.refine(&shared); // the complete local image
        job.refine(&shared); // the second global round
        assert!(lock(&shared.published).direct.is_none());
        job.refine(&shared); // the direct image, then the third round
        let direct = lock(&shared.published).direct.clone();
        let direct = direct.expect("the direct image, before the third round");
        assert_eq!(lock(&shared.published).global.as_ref().unwrap().spp, 4);
        assert_eq!(bits(&direct.image), bits(&compares_direct_image(&scene)));
        assert_eq!((direct.generation, direct.spp), (0, scene.render.spp));

        shared.submit(1, scene);
        let pending = lock(&shared.pending).take().unwrap();
        let _next = Job::start(&shared, pending, &mut None).unwrap();
        let published = lock(&shared.published);
        assert!(published.direct.is_none() && published.global.is_none());
        assert_eq!(published.local.as_ref().unwrap().generation, 1);
    }

    /// The direct image `illum compare` makes of `scene`: the local mode
    /// without the ambient term, on the scene as compared.
    fn compares_direct_image(scene: &Scene) -> Image {
        let (compared, _) = comparable(scene, "the test");
        let without_ambient = Settings {
            ambient: false,
            ..Settings::of(&compared.render)
        };
        render(
            &World::build(&compared).unwrap(),
            &without_ambient,
            Mode::Local,
            &|| {},
        )
        .image
    }

    /// At 20 spp the complete local image takes two slices, 8 samples after
    /// the first global round and 16 after the second; the direct image two
    /// more, before the third and the fourth rounds. The global frame
    /// refines meanwhile, and the images of the slices are `illum render`'s
    /// and `illum compare`'s bit for bit.
    #[test]
    fn the_local_and_direct_images_render_in_slices_between_global_rounds() {
        let (shared, mut job, scene) = started_with(&SCENE.replace("spp = 3", "spp = 20"));
        let global_spp = || lock(&shared.published).global.as_ref().map(|g| g.spp);
        let local = || lock(&shared.published).local.clone().unwrap();
        job.refine(&shared);
        assert_eq!(global_spp(), Some(1));
        job.refine(&shared); // local samples 0..8
        assert!(!local().complete, "8 of 20 samples: the preview stays");
        assert_eq!(global_spp(), Some(1));
        job.refine(&shared);
        assert_eq!(global_spp(), Some(2));
        job.refine(&shared); // local samples 8..20
        let shown = local();
        assert!(shown.complete && shown.spp == 20);
        let want = render(
            &World::build(&scene).unwrap(),
            &Settings::of(&scene.render),
            Mode::Local,
            &|| {},
        );
        assert_eq!(bits(&shown.image), bits(&want.image));
        job.refine(&shared); // direct samples 0..16, then a round
        assert_eq!(global_spp(), Some(4));
        assert!(lock(&shared.published).direct.is_none());
        job.refine(&shared); // direct samples 16..20, then a round
        assert_eq!(global_spp(), Some(8));
        let direct = lock(&shared.published).direct.clone().unwrap();
        assert_eq!(bits(&direct.image), bits(&compares_direct_image(&scene)));
        assert!(
            lock(&shared.published)
                .figures
                .clone()
                .unwrap()
                .indirect_share
                .is_some()
        );
    }

    /// A newer edit abandons the render in flight: nothing of the older
    /// generation is published after it.
    #[test]
    fn a_newer_edit_abandons_the_older_render() {
        let (shared, mut job, scene) = started();
        shared.submit(1, scene);
        job.refine(&shared);
        assert!(lock(&shared.published).global.is_none());
        assert!(job.converged(), "the abandoned job asks for no more rounds");
        assert_eq!(lock(&shared.pending).as_ref().unwrap().generation, 1);
    }

    /// The scene of `text` (a variant of `SCENE`).
    fn parsed(text: &str) -> Scene {
        crate::scene::parse_scene(text, &PathBuf::from("renderer-test.toml")).unwrap()
    }

    /// The first edit builds the geometry once for the local and the global
    /// world (a classic scene: two readings of the materials); an edit of a
    /// light and a material reuses it; a moved object builds it again. Each
    /// job's first images are `illum render`'s of its scene all the same.
    #[test]
    fn an_edit_of_lights_or_materials_reuses_the_bvh_and_moved_geometry_rebuilds_it() {
        let classic = format!("model = \"classic\"\n{SCENE}");
        let doc = SceneDocument::new(
            PathBuf::from("renderer-test.toml"),
            toml::from_str(&classic).unwrap(),
        );
        let shared = Shared::new(doc, parsed(&classic));
        let mut geometry = None;
        let job = |generation: u64, scene: &Scene, geometry: &mut Option<Arc<Geometry>>| {
            shared.generation.store(generation, Ordering::SeqCst);
            let pending = Pending {
                generation,
                scene: scene.clone(),
            };
            Job::start(&shared, pending, geometry).unwrap()
        };
        let first = job(1, &parsed(&classic), &mut geometry);
        assert_eq!(shared.geometry_builds.load(Ordering::SeqCst), 1);
        let local_world = first
            .local_world
            .as_ref()
            .expect("a classic scene's own world");
        assert!(Arc::ptr_eq(
            local_world.geometry(),
            first.global_world.geometry()
        ));

        let edited = parsed(
            &classic
                .replace("intensity = 5", "intensity = [9, 2, 1]")
                .replace("emission = 4", "emission = 7"),
        );
        let second = job(2, &edited, &mut geometry);
        assert_eq!(
            shared.geometry_builds.load(Ordering::SeqCst),
            1,
            "a light and a material edit keep the BVH"
        );
        assert!(Arc::ptr_eq(
            second.global_world.geometry(),
            first.global_world.geometry()
        ));
        let mut one_spp = edited.clone();
        one_spp.render.spp = 1;
        let preview = render(
            &World::build(&one_spp).unwrap(),
            &Settings::of(&one_spp.render),
            Mode::Local,
            &|| {},
        );
        assert_eq!(bits(&second.local.image), bits(&preview.image));

        let moved = parsed(&classic.replace("translate = [0, 2, 0]", "translate = [0, 1.5, 0]"));
        let third = job(3, &moved, &mut geometry);
        assert_eq!(shared.geometry_builds.load(Ordering::SeqCst), 2);
        assert!(!Arc::ptr_eq(
            third.global_world.geometry(),
            first.global_world.geometry()
        ));
    }
}
