//! `illum view`: a local web page that shows the local and the global image
//! of one camera side by side, with controls built from the scene file.
//!
//! Threads: a tokio runtime (two workers) runs the axum server; one render
//! thread (`renderer.rs`) renders on rayon's pool. Handlers only read what
//! the render thread publishes (PNG encoding runs on tokio's blocking pool),
//! so no request waits for a render.
//!
//! Routes (every error is JSON `{"error": "...", "field": "..."}` where a
//! field is to blame):
//! - `GET /`: the page (`view/page.html`, compiled in: no CDN, no build step);
//! - `GET /api/scene`: the controls' current values (`edit::Controls`: each
//!   light's position, direction, intensity or Ia, attenuation, spot cutoff,
//!   exponent and beam width, the classic model's separate I_d and I_s,
//!   where its type has them; each material's preset, ka, kd, ks,
//!   shininess, emission; the model; the render settings; the preset
//!   names);
//! - `GET /api/state`: the latest edit's generation, the local and global
//!   frames' ids, generations, spp and whether complete (the local: not the
//!   1-spp preview; the global: refinement over), the direct image's (`null`
//!   until rendered), the figures, a render error,
//!   and `geometry_builds`, how many times a BVH was built (once, unless an
//!   edit's objects differ: `renderer.rs`);
//! - `GET /api/events`: a WebSocket that pushes `/api/state`'s JSON (a text
//!   message) at once and again whenever it changes: a new frame, new
//!   figures, an error, an accepted edit (`events.rs`: messages from the
//!   client over `events::MESSAGE_LIMIT` bytes close it; a closed socket
//!   ends its task). The page listens to it, and polls `/api/state` where
//!   the socket fails or closes;
//! - `GET /local.png`, `GET /global.png` (`?exposure=STOPS&tonemap=clamp|reinhard|aces`,
//!   default 0 and clamp, as `illum render`): the current frame as the PNG
//!   `illum render` writes of that image; 503 before the first frame;
//! - `GET /term.png?name=NAME` (and the same `exposure`, `tonemap`): the
//!   local frame's term NAME (`emission`, `ambient`, `diffuse`, `specular`,
//!   `visibility`; `aov.rs`) as a PNG; the first request asks the render
//!   thread for the terms (503 until they are rendered);
//! - `GET /indirect.png` (and the same `exposure`, `tonemap`): the indirect
//!   light of the current global frame, global − direct per channel
//!   (`illum compare`'s `indirect.exr`), as a PNG; 503 while the direct
//!   image of the global frame's edit is still rendering (after the first
//!   global round and the complete local image). Noise in either estimate
//!   makes some values negative: the PNG shows them as 0 (black), the
//!   image pipeline's rule for x ≤ 0; `/api/pixel` gives them signed.
//!   Header `x-illum-frame: GLOBAL_ID GENERATION GLOBAL_SPP DIRECT_ID`;
//! - `GET /error.png`: the relative-error map of the current local frame
//!   against the global frame of the same edit (503 until there is one):
//!   per pixel ‖global − local‖₁/‖global‖₁ (`compare::relative_error_map`)
//!   through viridis on [0, 1], values ≥ 1 at the top colour: the map
//!   `illum compare` writes as `error.png`, without its colour bar;
//!   header `x-illum-frame: GLOBAL_ID GENERATION GLOBAL_SPP LOCAL_ID`;
//! - `GET /colour-bar.png`: that map's colour bar, [`COLOUR_BAR_WIDTH`]
//!   columns, column x the colour of the relative error x/(width − 1)
//!   (`Canvas::colour_bar`'s gradient): the page labels it 0, 50 %, ≥ 100 %;
//! - `GET /api/pixel?x=X&y=Y`: the pixel inspector: at pixel (X, Y) of the
//!   current frames, the local and the global radiance, the direct and the
//!   indirect radiance (global − direct, signed: `null` until the direct
//!   image is rendered), each term (`null` until rendered; the first
//!   request asks for them), and the relative error ‖global − local‖₁/‖global‖₁
//!   (`compare::relative_error_map`'s);
//!   400 naming `x` or `y` outside the image;
//! - `POST /api/edit` (JSON `edit::Edit`; the string "none" takes an
//!   optional field away: a spot's beam width, a light's I_d or I_s, a
//!   material's preset, which gives back the file's coefficients): checked
//!   by the scene file's rules;
//!   200 `{"generation": N}`, or 400 naming the field (the scene is kept);
//! - `POST /api/save`: writes the latest accepted edit as
//!   `SAVE_DIR/<scene name>-view.toml` (a fixed name: nothing from a request
//!   reaches the file system), which `illum render` renders to the local PNG
//!   shown, bit for bit; meshes that use edited MTL materials are copied
//!   beside it (`edit::SceneDocument::saved`);
//! - `POST /api/save-comparison?exposure=E&tonemap=T`: writes the current
//!   comparison as `illum compare` writes it into
//!   `SAVE_DIR/<scene name>-view-compare/` ([`save_comparison`]);
//!   200 `{"path", "generation", "global_spp"}`, 409 while the edit has no
//!   global frame or another comparison is being written (one at a time);
//! - anything else: 404. Bodies over [`BODY_LIMIT`] bytes get 413; a body
//!   that is not JSON of the edit's shape gets 400 with serde's message.

pub mod edit;
mod events;
pub mod renderer;

use crate::canvas::viridis;
use crate::image::{Image, Tonemap};
use crate::world::World;
use axum::Router;
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use edit::{Controls, Edit, EditError, SceneDocument};
use renderer::{Frame, Shared, lock};
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// The largest request body accepted, in bytes.
pub const BODY_LIMIT: usize = 64 * 1024;

/// The width of `/colour-bar.png` in pixels (the page stretches it).
pub const COLOUR_BAR_WIDTH: u32 = 256;

/// The height of `/colour-bar.png` in pixels.
const COLOUR_BAR_HEIGHT: u32 = 12;

/// The page, compiled into the binary.
const PAGE: &str = include_str!("view/page.html");

/// What `illum view` takes besides the scene and the address.
#[derive(Clone, Debug)]
pub struct ViewOptions {
    /// Where "save" writes the edited scene (created if absent).
    pub save_dir: PathBuf,
    /// `[render]` fields set over the file's (`width`, `height`, `spp`), kept in a saved scene.
    pub render: Vec<(&'static str, u32)>,
}

/// A running view: the server and the render thread. Dropping it stops both.
pub struct ViewServer {
    addr: SocketAddr,
    shared: Arc<Shared>,
    event_sockets: Arc<AtomicUsize>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    server: Option<JoinHandle<()>>,
    render: Option<JoinHandle<()>>,
}

impl ViewServer {
    /// The address the server listens on (the port chosen where 0 was asked).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// `http://ADDR/`.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }

    /// How many `/api/events` sockets are open now (each has its task
    /// until its client closes it or goes).
    pub fn event_sockets(&self) -> usize {
        self.event_sockets.load(Ordering::SeqCst)
    }

    /// Blocks until the server ends (it does not by itself).
    pub fn wait(mut self) {
        if let Some(server) = self.server.take() {
            let _ = server.join();
        }
    }
}

impl Drop for ViewServer {
    fn drop(&mut self) {
        self.shared.stop();
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        for t in [self.server.take(), self.render.take()]
            .into_iter()
            .flatten()
        {
            let _ = t.join();
        }
    }
}

/// Loads the scene file `scene`, binds `addr` and serves the view; the
/// first local and global renders start at once.
pub fn serve(scene: &Path, addr: SocketAddr, options: ViewOptions) -> Result<ViewServer, String> {
    let (mut document, mut parsed) = SceneDocument::load(scene)?;
    if !options.render.is_empty() {
        parsed = document
            .override_render(&options.render)
            .map_err(|e| format!("{}: {e}", scene.display()))?;
    }
    // The geometry is built here, once: the MTL materials its meshes bring
    // are among the page's controls, and the render thread builds its worlds
    // over it. A scene that does not build is left to the render thread,
    // which shows why on the page.
    let geometry = World::build(&parsed).ok().map(|world| {
        let mtl = world.geometry().mtl_materials().cloned().collect();
        document.set_mtl_materials(mtl);
        world.geometry().clone()
    });
    let listener =
        std::net::TcpListener::bind(addr).map_err(|e| format!("cannot listen on {addr}: {e}"))?;
    listener
        .set_nonblocking(true)
        .map_err(|e| format!("cannot listen on {addr}: {e}"))?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    let shared = Shared::over(document, parsed, geometry);
    let event_sockets = Arc::new(AtomicUsize::new(0));
    let app_state = AppState {
        shared: shared.clone(),
        save_dir: options.save_dir,
        event_sockets: event_sockets.clone(),
        writing_comparison: Arc::new(AtomicBool::new(false)),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the server: {e}"))?;
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let server = std::thread::Builder::new()
        .name("illum-view-server".into())
        .spawn(move || {
            runtime.block_on(async move {
                let listener = match tokio::net::TcpListener::from_std(listener) {
                    Ok(l) => l,
                    Err(e) => {
                        eprintln!("error: cannot listen: {e}");
                        return;
                    }
                };
                let served = axum::serve(listener, router(app_state))
                    .with_graceful_shutdown(async {
                        let _ = rx.await;
                    })
                    .await;
                if let Err(e) = served {
                    eprintln!("error: the server stopped: {e}");
                }
            })
        })
        .map_err(|e| e.to_string())?;
    let render_shared = shared.clone();
    let render = std::thread::Builder::new()
        .name("illum-view-render".into())
        .spawn(move || renderer::run(&render_shared))
        .map_err(|e| e.to_string())?;
    Ok(ViewServer {
        addr,
        shared,
        event_sockets,
        shutdown: Some(tx),
        server: Some(server),
        render: Some(render),
    })
}

#[derive(Clone)]
struct AppState {
    shared: Arc<Shared>,
    save_dir: PathBuf,
    /// How many `/api/events` sockets are open.
    event_sockets: Arc<AtomicUsize>,
    /// A comparison is being written: a second request is refused (409)
    /// rather than queued behind it.
    writing_comparison: Arc<AtomicBool>,
}

/// What an encoded PNG shows: [`Shown::key`], the exposure's bits, the tone curve.
type PngKey = ((u64, Option<u64>), u32, Tonemap);

/// The last PNGs encoded, oldest first (the image routes', and each local
/// frame's, encoded by the render thread as it publishes it at the look
/// `/local.png` was last asked for: [`pre_encode_local`]).
#[derive(Default)]
pub struct PngCache {
    entries: Vec<(PngKey, Bytes)>,
    /// The exposure and tone curve of the last `/local.png` asked for.
    local_look: (f32, Tonemap),
}

impl PngCache {
    fn get(&self, key: &PngKey) -> Option<Bytes> {
        self.entries
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, b)| b.clone())
    }

    /// Keeps `bytes` as the PNG of `key`, the oldest entry going where
    /// [`PNG_CACHE_LEN`] are kept.
    fn insert(&mut self, key: PngKey, bytes: Bytes) {
        if self.entries.len() >= PNG_CACHE_LEN {
            self.entries.remove(0);
        }
        self.entries.push((key, bytes));
    }
}

/// How many encoded PNGs are kept (a few exposures of the two current frames).
const PNG_CACHE_LEN: usize = 6;

/// The local frame `frame` encoded at the look `/local.png` was last asked
/// for, kept in `cache`: the render thread calls it as it publishes a local
/// frame, so that the page's request finds the PNG made, and the encoding
/// does not share the cores with the next render.
fn pre_encode_local(cache: &Mutex<PngCache>, frame: &Frame) {
    let (exposure, tonemap) = lock(cache).local_look;
    let key = ((frame.id, None), exposure.to_bits(), tonemap);
    if lock(cache).get(&key).is_some() {
        return;
    }
    if let Ok(bytes) = encode_png(&frame.image, exposure, tonemap) {
        lock(cache).insert(key, Bytes::from(bytes));
    }
}

fn router(state: AppState) -> Router {
    Router::new()
        .route("/", get(|| async { Html(PAGE) }))
        .route("/api/scene", get(controls))
        .route("/api/state", get(current_state))
        .route("/api/events", get(events::events))
        .route("/api/edit", post(apply_edit))
        .route("/api/save", post(save))
        .route("/api/save-comparison", post(save_comparison))
        .route("/local.png", get(local_png))
        .route("/global.png", get(global_png))
        .route("/term.png", get(term_png))
        .route("/indirect.png", get(indirect_png))
        .route("/error.png", get(error_png))
        .route("/colour-bar.png", get(colour_bar_png))
        .route("/api/pixel", get(pixel))
        .fallback(|| async { error(StatusCode::NOT_FOUND, None, "no such page".into()) })
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .with_state(state)
}

fn error(status: StatusCode, field: Option<&str>, message: String) -> Response {
    let body = match field {
        Some(f) => json!({ "error": format!("{f}: {message}"), "field": f, "message": message }),
        None => json!({ "error": message }),
    };
    (status, axum::Json(body)).into_response()
}

async fn controls(State(s): State<AppState>) -> Response {
    let doc = lock(&s.shared.document).clone();
    match doc.parse() {
        Ok(scene) => axum::Json(Controls::of(&scene, &doc)).into_response(),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, Some(&e.field), e.message),
    }
}

#[derive(Serialize)]
struct FrameState {
    id: u64,
    generation: u64,
    spp: u32,
    complete: bool,
}

fn frame_state(f: &Option<Frame>) -> Option<FrameState> {
    f.as_ref().map(|f| FrameState {
        id: f.id,
        generation: f.generation,
        spp: f.spp,
        complete: f.complete,
    })
}

async fn current_state(State(s): State<AppState>) -> Response {
    axum::Json(state_json(&s.shared)).into_response()
}

/// What `/api/state` answers and `/api/events` pushes (see the routes).
fn state_json(shared: &Shared) -> serde_json::Value {
    let generation = shared.generation.load(Ordering::SeqCst);
    let p = lock(&shared.published);
    json!({
        "generation": generation,
        "local": frame_state(&p.local),
        "global": frame_state(&p.global),
        "direct": frame_state(&p.direct),
        "figures": p.figures,
        "terms": p.terms.as_ref().map(|t| json!({ "generation": t.generation, "local_id": t.local_id })),
        "error": p.error,
        "max_global_spp": renderer::MAX_GLOBAL_SPP,
        "geometry_builds": shared.geometry_builds.load(Ordering::SeqCst),
    })
}

async fn apply_edit(State(s): State<AppState>, body: Bytes) -> Response {
    let edit: Edit = match serde_json::from_slice(&body) {
        Ok(e) => e,
        Err(e) => {
            return error(
                StatusCode::BAD_REQUEST,
                None,
                format!("the edit is not valid JSON of the edit's shape: {e}"),
            );
        }
    };
    let shared = s.shared.clone();
    // parse_scene checks that mesh files exist: file system work, off the async workers.
    let result = tokio::task::spawn_blocking(move || -> Result<u64, EditError> {
        let mut doc = lock(&shared.document);
        let (edited, scene) = doc.edited(&edit)?;
        *doc = edited;
        let generation = shared.generation.load(Ordering::SeqCst) + 1;
        shared.submit(generation, scene);
        Ok(generation)
    })
    .await;
    match result {
        Ok(Ok(generation)) => axum::Json(json!({ "generation": generation })).into_response(),
        Ok(Err(e)) => error(StatusCode::BAD_REQUEST, Some(&e.field), e.message),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, None, e.to_string()),
    }
}

/// The saved scene's file name: [`saved_stem`], then `.toml`.
pub fn saved_file_name(scene: &Path) -> String {
    format!("{}.toml", saved_stem(scene))
}

/// What Save's files and folders are named after: the scene file's stem,
/// letters, digits, `-` and `_` only (nothing from a request), then `-view`;
/// the scene is `<stem>.toml`, the meshes' copies `<stem>-meshes/`, the
/// comparison `<stem>-compare/`.
fn saved_stem(scene: &Path) -> String {
    let stem: String = scene
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
        .collect();
    let stem = if stem.is_empty() {
        "scene".into()
    } else {
        stem
    };
    format!("{stem}-view")
}

async fn save(State(s): State<AppState>) -> Response {
    let shared = s.shared.clone();
    let dir = s.save_dir.clone();
    let result = tokio::task::spawn_blocking(move || -> Result<(PathBuf, u64), String> {
        let doc = lock(&shared.document);
        let generation = shared.generation.load(Ordering::SeqCst);
        std::fs::create_dir_all(&dir)
            .map_err(|e| format!("cannot create folder {}: {e}", dir.display()))?;
        let path = dir.join(saved_file_name(&doc.path));
        let meshes = format!("{}-meshes", saved_stem(&doc.path));
        let saved = doc.saved(&dir, &meshes)?;
        // The meshes' copies first, so that the scene file, written last,
        // never names a file not yet whole.
        for (file, bytes) in &saved.mesh_files {
            if let Some(parent) = file.parent() {
                std::fs::create_dir_all(parent)
                    .map_err(|e| format!("cannot create folder {}: {e}", parent.display()))?;
            }
            crate::image::write_bytes_atomically(file, bytes).map_err(|e| e.to_string())?;
        }
        let text = format!(
            "# Saved by `illum view` from {} (edit {generation}).\n{}",
            doc.path.display(),
            saved.text
        );
        crate::image::write_bytes_atomically(&path, text.as_bytes()).map_err(|e| e.to_string())?;
        Ok((path, generation))
    })
    .await;
    match result {
        Ok(Ok((path, generation))) => {
            axum::Json(json!({ "path": path.display().to_string(), "generation": generation }))
                .into_response()
        }
        Ok(Err(e)) => error(StatusCode::INTERNAL_SERVER_ERROR, None, e),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, None, e.to_string()),
    }
}

/// Writes the current comparison as `illum compare` writes it into
/// `--save-dir`/`<stem>-compare/` ([`saved_stem`]; `compare::compare`, no ladder,
/// at the page's exposure and tone curve): the local, direct, ambient and
/// terms images rendered as `illum compare` renders them of the current
/// edit (so, of the saved scene), the global image the page's current
/// frame (its spp and its rounds' seeds, said in the report's notes, its
/// variance pooled over the rounds). Refused (409) until the current edit
/// has a global frame.
async fn save_comparison(State(s): State<AppState>, Query(q): Query<PngQuery>) -> Response {
    let (exposure, tonemap) = match look(&q) {
        Ok(l) => l,
        Err(r) => return r,
    };
    if s.writing_comparison.swap(true, Ordering::SeqCst) {
        return error(
            StatusCode::CONFLICT,
            None,
            "a comparison is being written: wait for it".into(),
        );
    }
    let shared = s.shared.clone();
    let dir = s.save_dir.clone();
    let writing = s.writing_comparison.clone();
    let result = tokio::task::spawn_blocking(move || -> Result<_, (StatusCode, String)> {
        // Cleared when this task ends, however it ends.
        struct Done(Arc<AtomicBool>);
        impl Drop for Done {
            fn drop(&mut self) {
                self.0.store(false, Ordering::SeqCst);
            }
        }
        let _done = Done(writing);
        let internal = |e: String| (StatusCode::INTERNAL_SERVER_ERROR, e);
        let (doc, generation) = {
            let doc = lock(&shared.document);
            (doc.clone(), shared.generation.load(Ordering::SeqCst))
        };
        let (global, variance) = {
            let p = lock(&shared.published);
            (p.global.clone(), p.global_variance.clone())
        };
        let (Some(global), Some(variance)) = (global, variance) else {
            return Err((StatusCode::CONFLICT, NO_GLOBAL_FRAME.into()));
        };
        if global.generation != generation {
            return Err((StatusCode::CONFLICT, NO_GLOBAL_FRAME.into()));
        }
        let scene = doc.parse().map_err(|e| internal(e.to_string()))?;
        let folder = dir.join(format!("{}-compare", saved_stem(&doc.path)));
        let given = crate::compare::GivenGlobal {
            rendered: crate::render::Rendered {
                image: (*global.image).clone(),
                variance: (*variance).clone(),
                stats: crate::render::RenderStats::default(),
            },
            spp: global.spp,
            sampler: scene.render.sampler,
            note: format!(
                "the global image is illum view's frame of edit {generation}: {} spp in rounds of \
                 1, 1, 2, 4, … spp, round k at seed ^ k·0x9E3779B97F4A7C15, not rendered here",
                global.spp
            ),
        };
        let options = crate::compare::CompareOptions {
            ladder: Vec::new(),
            exposure: Some(exposure),
            tonemap,
            reference: None,
            global: Some(given),
        };
        let mut renderer = |world: &World, settings: &crate::render::Settings, mode, _: &str| {
            crate::render::render(world, settings, mode, &|| {})
        };
        crate::compare::compare(&scene, &options, &folder, &mut renderer)
            .map_err(|e| internal(e.to_string()))?;
        Ok((folder, generation, global.spp))
    })
    .await;
    match result {
        Ok(Ok((folder, generation, spp))) => axum::Json(json!({
            "path": folder.display().to_string(),
            "generation": generation,
            "global_spp": spp,
        }))
        .into_response(),
        Ok(Err((status, e))) => error(status, None, e),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, None, e.to_string()),
    }
}

/// Why Save cannot write the comparison yet.
const NO_GLOBAL_FRAME: &str =
    "the current edit has no global frame yet: save the comparison once the global image shows";

/// `?exposure=STOPS&tonemap=NAME` of the image routes (`frame` is the
/// page's cache-buster, any text: a frame id, or `GLOBAL-DIRECT` ids of the
/// indirect light; `name` the term of `/term.png`).
#[derive(Deserialize)]
struct PngQuery {
    exposure: Option<f32>,
    tonemap: Option<String>,
    name: Option<String>,
    #[allow(dead_code)]
    frame: Option<String>,
}

/// What an image route shows.
#[derive(Clone)]
enum Shown {
    /// A published frame as it is.
    Frame(Frame),
    /// The indirect light of a global frame: global − direct per channel
    /// (`Image::sub`, as `illum compare` computes `indirect.exr`), the
    /// direct image of the same edit.
    Indirect { global: Frame, direct: Frame },
}

impl Shown {
    /// What the PNG cache knows it by: the frame's id, and the direct
    /// image's for the indirect light (ids are unique across frames).
    fn key(&self) -> (u64, Option<u64>) {
        match self {
            Shown::Frame(f) => (f.id, None),
            Shown::Indirect { global, direct } => (global.id, Some(direct.id)),
        }
    }

    /// The `x-illum-frame` header: `ID GENERATION SPP` of the frame;
    /// `GLOBAL_ID GENERATION GLOBAL_SPP DIRECT_ID` of the indirect light.
    fn header(&self) -> String {
        match self {
            Shown::Frame(f) => format!("{} {} {}", f.id, f.generation, f.spp),
            Shown::Indirect { global, direct } => format!(
                "{} {} {} {}",
                global.id, global.generation, global.spp, direct.id
            ),
        }
    }

    /// The image (the indirect light is computed here: call it off the async workers).
    fn image(&self) -> Arc<Image> {
        match self {
            Shown::Frame(f) => f.image.clone(),
            Shown::Indirect { global, direct } => Arc::new(global.image.sub(&direct.image)),
        }
    }
}

/// The frame `frame` as shown, or the 503 message while there is none.
fn published(frame: &Option<Frame>) -> Result<Shown, &'static str> {
    frame.clone().map(Shown::Frame).ok_or("not rendered yet")
}

async fn local_png(s: State<AppState>, q: Query<PngQuery>) -> Response {
    if let Ok(look) = look(&q) {
        lock(&s.shared.png_cache).local_look = look;
    }
    png(s, q, |p| published(&p.local)).await
}

async fn global_png(s: State<AppState>, q: Query<PngQuery>) -> Response {
    png(s, q, |p| published(&p.global)).await
}

/// The indirect light of the current global frame (see the module's routes).
async fn indirect_png(s: State<AppState>, q: Query<PngQuery>) -> Response {
    png(s, q, |p| match (&p.global, &p.direct) {
        (Some(global), Some(direct)) if global.generation == direct.generation => {
            Ok(Shown::Indirect {
                global: global.clone(),
                direct: direct.clone(),
            })
        }
        (Some(_), _) => Err("the direct image of this edit is still rendering"),
        (None, _) => Err("not rendered yet"),
    })
    .await
}

async fn term_png(s: State<AppState>, q: Query<PngQuery>) -> Response {
    let name = q.name.clone().unwrap_or_default();
    if !crate::aov::TERM_NAMES.contains(&name.as_str()) {
        return error(
            StatusCode::BAD_REQUEST,
            Some("name"),
            format!(
                "must be one of {}, got {name:?}",
                crate::aov::TERM_NAMES.join(", ")
            ),
        );
    }
    s.shared.request_terms();
    png(s, q, move |p| {
        let term = p.terms.as_ref().and_then(|t| t.get(&name));
        published(&term.cloned())
    })
    .await
}

/// `?x=X&y=Y` of `/api/pixel` (strings, so that a malformed number gets this
/// route's message naming the field).
#[derive(Deserialize)]
struct PixelQuery {
    x: Option<String>,
    y: Option<String>,
}

async fn pixel(State(s): State<AppState>, Query(q): Query<PixelQuery>) -> Response {
    s.shared.request_terms();
    let p = lock(&s.shared.published);
    let Some(local) = p.local.as_ref() else {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            None,
            "not rendered yet".into(),
        );
    };
    let (w, h) = (local.image.width, local.image.height);
    let coordinate = |field: &str, v: &Option<String>, size: u32| -> Result<u32, Response> {
        let bad = |m: String| error(StatusCode::BAD_REQUEST, Some(field), m);
        let v = v.as_deref().ok_or_else(|| bad("missing".into()))?;
        let n: u32 = v
            .trim()
            .parse()
            .map_err(|_| bad(format!("must be a whole number, got {v:?}")))?;
        if n >= size {
            return Err(bad(format!("must be below the image's {size}, got {n}")));
        }
        Ok(n)
    };
    let (x, y) = match (coordinate("x", &q.x, w), coordinate("y", &q.y, h)) {
        (Ok(x), Ok(y)) => (x, y),
        (Err(e), _) | (_, Err(e)) => return e,
    };
    let rgb = |i: &Image| i.get(x, y).to_array();
    let l = local.image.get(x, y);
    let global = p
        .global
        .as_ref()
        .filter(|g| g.generation == local.generation);
    let relative_error = global.map(|g| {
        let one = |c| Image::from_pixels(1, 1, vec![c]);
        crate::compare::relative_error_map(&one(l), &one(g.image.get(x, y)))[0]
    });
    // The direct image of the global frame's edit, and global − direct at
    // the pixel: the indirect light `/indirect.png` shows, signed.
    let direct = global
        .and(p.direct.as_ref())
        .filter(|d| d.generation == local.generation);
    let indirect = global.zip(direct).map(|(g, d)| {
        json!({ "radiance": (g.image.get(x, y) - d.image.get(x, y)).to_array(), "spp": g.spp })
    });
    let terms = p
        .terms
        .as_ref()
        .filter(|t| t.local_id == local.id)
        .map(|t| {
            let mut m = serde_json::Map::new();
            for (name, f) in &t.frames {
                let v = if *name == "visibility" {
                    json!(f.image.get(x, y).x)
                } else {
                    json!(rgb(&f.image))
                };
                m.insert((*name).to_string(), v);
            }
            serde_json::Value::Object(m)
        });
    axum::Json(json!({
        "x": x,
        "y": y,
        "local": { "radiance": rgb(&local.image), "spp": local.spp, "complete": local.complete, "generation": local.generation },
        "global": global.map(|g| json!({ "radiance": rgb(&g.image), "spp": g.spp })),
        "direct": direct.map(|d| json!({ "radiance": rgb(&d.image), "spp": d.spp })),
        "indirect": indirect,
        "terms": terms,
        "relative_error": relative_error,
    }))
    .into_response()
}

/// A PNG reply: `frame` names what it shows (`x-illum-frame`), never cached.
fn png_reply(frame: String, bytes: Bytes) -> Response {
    (
        [
            (header::CONTENT_TYPE, "image/png".to_string()),
            (header::CACHE_CONTROL, "no-store".to_string()),
            (header::HeaderName::from_static("x-illum-frame"), frame),
        ],
        bytes,
    )
        .into_response()
}

async fn error_png(State(s): State<AppState>) -> Response {
    let frames = {
        let p = lock(&s.shared.published);
        p.local.clone().zip(p.global.clone())
    };
    let Some((local, global)) = frames.filter(|(l, g)| l.generation == g.generation) else {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            None,
            "no global frame of this edit yet".into(),
        );
    };
    let name = format!(
        "{} {} {} {}",
        global.id, global.generation, global.spp, local.id
    );
    let encoded = tokio::task::spawn_blocking(move || {
        let map = crate::compare::relative_error_map(&local.image, &global.image);
        let rgb: Vec<u8> = map.iter().flat_map(|&e| viridis(e)).collect();
        encode_rgb8_png(&rgb, global.image.width, global.image.height)
    })
    .await;
    match encoded {
        Ok(Ok(b)) => png_reply(name, Bytes::from(b)),
        Ok(Err(e)) => error(StatusCode::INTERNAL_SERVER_ERROR, None, e),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, None, e.to_string()),
    }
}

async fn colour_bar_png() -> Response {
    let rgb: Vec<u8> = (0..COLOUR_BAR_HEIGHT)
        .flat_map(|_| (0..COLOUR_BAR_WIDTH).flat_map(|x| viridis(colour_bar_value(x))))
        .collect();
    match encode_rgb8_png(&rgb, COLOUR_BAR_WIDTH, COLOUR_BAR_HEIGHT) {
        Ok(b) => png_reply("colour-bar".into(), Bytes::from(b)),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, None, e),
    }
}

/// The relative error column `x` of the colour bar stands for: x/(width − 1),
/// 0 at the left end, 1 (100 %, and above) at the right, as in
/// `Canvas::colour_bar`.
pub fn colour_bar_value(x: u32) -> f32 {
    x as f32 / (COLOUR_BAR_WIDTH - 1) as f32
}

/// The image `which` picks from what is published (or its 503 message) as
/// a PNG at the query's exposure and tone curve, encoded once per frame,
/// exposure and curve (the last few are cached).
async fn png(
    State(s): State<AppState>,
    Query(q): Query<PngQuery>,
    which: impl Fn(&renderer::Published) -> Result<Shown, &'static str>,
) -> Response {
    let (exposure, tonemap) = match look(&q) {
        Ok(look) => look,
        Err(e) => return e,
    };
    let shown = match which(&lock(&s.shared.published)) {
        Ok(shown) => shown,
        Err(message) => return error(StatusCode::SERVICE_UNAVAILABLE, None, message.into()),
    };
    let key = (shown.key(), exposure.to_bits(), tonemap);
    let cached = lock(&s.shared.png_cache).get(&key);
    let bytes = match cached {
        Some(b) => b,
        None => {
            let image = shown.clone();
            match tokio::task::spawn_blocking(move || encode_png(&image.image(), exposure, tonemap))
                .await
            {
                Ok(Ok(b)) => {
                    let b = Bytes::from(b);
                    lock(&s.shared.png_cache).insert(key, b.clone());
                    b
                }
                Ok(Err(e)) => return error(StatusCode::INTERNAL_SERVER_ERROR, None, e),
                Err(e) => return error(StatusCode::INTERNAL_SERVER_ERROR, None, e.to_string()),
            }
        }
    };
    png_reply(shown.header(), bytes)
}

/// The query's exposure (default 0) and tone curve (default clamp), or the
/// 400 naming the field that is wrong.
fn look(q: &PngQuery) -> Result<(f32, Tonemap), Response> {
    let exposure = q.exposure.unwrap_or(0.0);
    if !exposure.is_finite() {
        return Err(error(
            StatusCode::BAD_REQUEST,
            Some("exposure"),
            format!("must be a finite number of stops, got {exposure}"),
        ));
    }
    match q.tonemap.as_deref().unwrap_or("clamp").parse::<Tonemap>() {
        Ok(t) => Ok((exposure, t)),
        Err(e) => Err(error(
            StatusCode::BAD_REQUEST,
            Some("tonemap"),
            e.to_string(),
        )),
    }
}

/// The PNG `illum render` writes of `image` (`image::write_image`: 8-bit
/// sRGB, the `image` crate's PNG encoder at its defaults), in memory. At
/// 512² the sRGB conversion is most of its cost (`Image::to_srgb8`, in
/// parallel), the deflate (`fdeflate`: the defaults are its fast path
/// already) about a seventh; the page's PNG stays the CLI's byte for byte.
pub fn encode_png(image: &Image, exposure: f32, tonemap: Tonemap) -> Result<Vec<u8>, String> {
    encode_rgb8_png(
        &image.to_srgb8(exposure, tonemap),
        image.width,
        image.height,
    )
}

/// 8-bit RGB pixels, row by row, as a PNG (the `image` crate's encoder at its defaults).
fn encode_rgb8_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, String> {
    use ::image::ImageEncoder;
    let mut bytes = Vec::new();
    ::image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(rgb, width, height, ::image::ExtendedColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    Ok(bytes)
}
