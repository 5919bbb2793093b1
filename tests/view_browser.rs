//! `illum view` in a real browser: headless Chromium driven over WebDriver
//! (chromedriver, started here on a free port) with the `fantoccini` crate.
//!
//! These tests need Debian's `chromium` and `chromium-driver`; `.ci/run`
//! installs them and runs `cargo test --release --test view_browser -- --ignored`.
//! Without `--ignored` they show as ignored; with it, a missing chromedriver
//! is a failure, not a skip.
//!
//! The server runs in-process on `scenes/cornell.toml` at a small size
//! (every wait is bounded). With `ILLUM_VIEW_SCREENSHOTS=DIR` the page is
//! rendered at the scene's size with `--width 512 --height 512` and the
//! screenshots README shows are written into DIR (`view.png`, ...).

mod common;

use fantoccini::{Client, ClientBuilder, Locator};
use illum::view::{ViewOptions, ViewServer, serve};
use serde_json::{Value, json};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The scene of these tests, relative to the package's folder.
const CORNELL: &str = "scenes/cornell.toml";

const NEEDS: &str = "needs chromium and chromium-driver: .ci/run installs them";

/// How long any one wait may take (the machine may be loaded).
const WAIT: Duration = Duration::from_secs(180);

/// The flags headless Chromium needs as root on a closed network (without
/// the background-networking ones its start-up connections are refused and
/// it stalls).
const CHROMIUM_ARGS: &[&str] = &[
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
];

fn find_on_path(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join(name))
            .find(|p| p.is_file())
    })
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// chromedriver, ended when dropped.
struct Driver(Child);

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A chromedriver on a free port and a WebDriver session of a fresh headless
/// Chromium (its own `--user-data-dir` inside `dir`).
async fn browser(dir: &Path) -> (Driver, Client) {
    let chromedriver = find_on_path("chromedriver").unwrap_or_else(|| {
        panic!("chromedriver is not on PATH: these tests {NEEDS} (apt-get install chromium chromium-driver)")
    });
    let port = free_port();
    let child = Command::new(&chromedriver)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", chromedriver.display()));
    let driver = Driver(child);
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "chromedriver did not listen on port {port} within 30 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let profile = dir.join("chromium-profile");
    std::fs::create_dir_all(&profile).unwrap();
    let mut args: Vec<String> = CHROMIUM_ARGS.iter().map(|s| s.to_string()).collect();
    args.push(format!("--user-data-dir={}", profile.display()));
    // Room for three 512² panels and the controls in the screenshots.
    let window = if screenshot_dir().is_some() {
        "2000,1250"
    } else {
        "1500,1000"
    };
    args.push(format!("--window-size={window}"));
    let mut options = json!({ "args": args });
    if let Some(chromium) = find_on_path("chromium") {
        options["binary"] = json!(chromium);
    }
    let mut caps = serde_json::Map::new();
    caps.insert("goog:chromeOptions".into(), options);
    let connector = hyper_util::client::legacy::connect::HttpConnector::new();
    let client = ClientBuilder::new(connector)
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{port}"))
        .await
        .unwrap_or_else(|e| panic!("cannot open a Chromium session through chromedriver: {e}"));
    (driver, client)
}

/// Where screenshots for README go, if asked for.
fn screenshot_dir() -> Option<PathBuf> {
    std::env::var_os("ILLUM_VIEW_SCREENSHOTS").map(PathBuf::from)
}

/// `illum view scenes/cornell.toml --width N --height N [--spp S]` in-process:
/// small for the tests, 512² at the file's spp for screenshots.
///
/// The scene's path is relative, as a user types it (cargo runs the tests
/// in the package's folder): the page's header shows it so.
fn start_view(dir: &Path) -> ViewServer {
    let scene = Path::new(CORNELL);
    let render = if screenshot_dir().is_some() {
        vec![("width", 512), ("height", 512)]
    } else {
        vec![("width", 64), ("height", 64), ("spp", 4)]
    };
    let options = ViewOptions {
        save_dir: dir.join("saved"),
        render,
    };
    serve(scene, "127.0.0.1:0".parse().unwrap(), options).unwrap()
}

/// Runs `script` (a function body; `arguments` are `args`) until it returns
/// something other than `null` or `false`, and returns that.
async fn wait_for(c: &Client, what: &str, script: &str, args: Vec<Value>) -> Value {
    let start = Instant::now();
    loop {
        let v = c
            .execute(script, args.clone())
            .await
            .unwrap_or_else(|e| panic!("script for {what} failed: {e}"));
        if !(v.is_null() || v == Value::Bool(false)) {
            return v;
        }
        assert!(
            start.elapsed() < WAIT,
            "timed out after {WAIT:?} waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Waits until the `which` panel ("local" or "global") has loaded a frame
/// newer than `after` (a frame id; -1 for any) that satisfies `cond` (a JS
/// expression in `f`, the frame), and returns the frame.
async fn wait_frame(c: &Client, which: &str, after: i64, cond: &str) -> Value {
    let script = format!(
        "const f = window.loadedFrames && window.loadedFrames[arguments[0]];
         return f && f.id > arguments[1] && ({cond}) ? f : null;"
    );
    wait_for(
        c,
        &format!("the {which} image (newer than frame {after}, {cond})"),
        &script,
        vec![json!(which), json!(after)],
    )
    .await
}

/// The local panel's complete frame of the latest edit the server accepted.
async fn wait_local_of_latest_edit(c: &Client, after: i64) -> Value {
    let script = "return fetch('/api/state').then((r) => r.json()).then((s) => {
        const f = window.loadedFrames.local;
        return f && f.id > arguments[0] && f.complete && f.generation === s.generation
            && document.getElementById('error').textContent === '' ? f : null; });";
    wait_for(
        c,
        "the local image of the latest edit",
        script,
        vec![json!(after)],
    )
    .await
}

/// The PNG bytes the `which` panel shows: its `src` fetched again by the page,
/// checked to be the frame `frame_id` (the server's `x-illum-frame` header).
async fn shown_png(c: &Client, which: &str, frame_id: i64) -> Vec<u8> {
    let script = "return fetch(document.getElementById(arguments[0]).src)
        .then((r) => r.arrayBuffer().then((b) => {
            const bytes = new Uint8Array(b); let s = '';
            for (let i = 0; i < bytes.length; i++) s += String.fromCharCode(bytes[i]);
            return [r.headers.get('x-illum-frame'), btoa(s)]; }));";
    let v = c.execute(script, vec![json!(which)]).await.unwrap();
    let header = v[0].as_str().unwrap();
    let id: i64 = header.split(' ').next().unwrap().parse().unwrap();
    assert_eq!(
        id, frame_id,
        "the server now serves another {which} frame than the panel shows"
    );
    use base64::Engine;
    base64::engine::general_purpose::STANDARD
        .decode(v[1].as_str().unwrap())
        .unwrap()
}

fn rgb8(png: &[u8]) -> image::RgbImage {
    image::load_from_memory(png).unwrap().to_rgb8()
}

/// `illum render SCENE -o DIR/NAME.png EXTRA...`, its pixels.
fn illum_render(scene: &Path, dir: &Path, name: &str, extra: &[&str]) -> image::RgbImage {
    let out = dir.join(format!("{name}.png"));
    let mut args = vec![
        "render",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let run = common::illum(&args);
    assert!(
        run.status.success(),
        "illum {args:?} failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    image::open(&out).unwrap().to_rgb8()
}

fn assert_same_pixels(shown: &image::RgbImage, rendered: &image::RgbImage, what: &str) {
    assert_eq!(shown.dimensions(), rendered.dimensions(), "{what}: size");
    let differing = shown
        .pixels()
        .zip(rendered.pixels())
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(differing, 0, "{what}: {differing} pixels differ");
}

/// How many geometries (and BVHs) the server has built (`/api/state`).
async fn geometry_builds(c: &Client) -> Value {
    c.execute(
        "return fetch('/api/state').then((r) => r.json()).then((s) => s.geometry_builds);",
        vec![],
    )
    .await
    .unwrap()
}

/// Clicks the page's Save and waits for its answer about the scene file
/// (the comparison is written after it): the answer's text.
async fn click_save(c: &Client) -> Value {
    c.find(Locator::Id("save"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_for(
        c,
        "the save's answer",
        "const t = document.getElementById('saved').textContent; return t.startsWith('saved ') ? t : null;",
        vec![],
    )
    .await
}

async fn text_of(c: &Client, id: &str) -> String {
    c.find(Locator::Id(id)).await.unwrap().text().await.unwrap()
}

async fn save_screenshot(c: &Client, dir: &Path, name: &str) {
    let png = c.screenshot().await.unwrap();
    let shot = rgb8(&png);
    assert!(
        shot.width() >= 800 && shot.height() >= 600,
        "a page-sized screenshot"
    );
    std::fs::write(dir.join(name), &png).unwrap();
    if let Some(out) = screenshot_dir() {
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join(name), &png).unwrap();
    }
}

/// The page for `scenes/cornell.toml`: both images arrive; moving the
/// light's slider re-renders the local image, which then equals, pixel for
/// pixel, `illum render` of the scene saved by the page's Save; flat and
/// Gouraud shading chosen on the page equal `illum render --shading flat`
/// and `--shading gouraud` of that scene; the global spp counter rises and
/// the report's numbers appear.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs chromium and chromium-driver: .ci/run installs them"]
async fn the_page_renders_what_illum_render_renders() {
    let dir = common::temp_dir("view-browser", "renders");
    let view = start_view(&dir);
    let (_driver, c) = browser(&dir).await;
    c.goto(&view.url()).await.unwrap();

    let first_local = wait_frame(&c, "local", -1, "f.complete").await;
    let first_global = wait_frame(&c, "global", -1, "true").await;
    let before = rgb8(&shown_png(&c, "local", first_local["id"].as_i64().unwrap()).await);

    // The global side refines: its counter on the page rises.
    let spp_shown = |text: String| -> u32 {
        text.split(' ')
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("the global caption gives its spp first, got {text:?}"))
    };
    let spp0 = first_global["spp"].as_u64().unwrap() as u32;
    wait_frame(
        &c,
        "global",
        first_global["id"].as_i64().unwrap(),
        "f.spp >= 4",
    )
    .await;
    let spp1 = spp_shown(text_of(&c, "global-info").await);
    assert!(spp1 > spp0, "the global spp rose: {spp0} then {spp1}");
    // The report's numbers, with the indirect share once the direct image is in.
    let figures = wait_for(
        &c,
        "the report's numbers",
        "const t = document.getElementById('figures').textContent;
         return t.includes('mean radiance, global') && /\\d+\\.\\d %/.test(t) ? t : null;",
        vec![],
    )
    .await;
    let figures = figures.as_str().unwrap();
    assert!(
        figures.contains(" ± "),
        "Ia* with its standard error: {figures}"
    );
    for row in [
        "mean radiance, local",
        "mean radiance, global",
        "indirect share of global energy",
        "best-fit ambient Ia* ± standard error",
        "global noise (RMSE, from its variance)",
        "local vs global RMSE",
        "local vs global relMSE",
    ] {
        assert!(figures.contains(row), "the report shows {row:?}: {figures}");
    }

    if screenshot_dir().is_some() {
        wait_frame(&c, "global", -1, "f.spp >= 64").await;
        save_screenshot(&c, &dir, "view.png").await;
    }

    // Move the light's slider (a click on the range input moves its thumb there).
    let slider = c
        .find(Locator::Css(
            r#"input[data-field="materials.light.emission (scale)"]"#,
        ))
        .await
        .unwrap();
    slider.click().await.unwrap();
    let scale: f64 = slider
        .prop("value")
        .await
        .unwrap()
        .unwrap()
        .parse()
        .unwrap();
    assert!(scale != 1.0, "the click moved the slider from 1");
    let moved = wait_local_of_latest_edit(&c, first_local["id"].as_i64().unwrap()).await;
    assert!(moved["generation"].as_u64().unwrap() >= 1);
    let shown = rgb8(&shown_png(&c, "local", moved["id"].as_i64().unwrap()).await);
    assert!(shown != before, "the local image changed with the light");
    // The page sends every control's value, the lamp's place among them,
    // unchanged: the BVH is kept.
    let builds = geometry_builds(&c).await;
    assert_eq!(
        builds,
        json!(1),
        "an emission edit from the page keeps the BVH"
    );

    // Save, and render the saved scene as a user would.
    let saved = click_save(&c).await;
    let saved_scene = dir.join("saved").join("cornell-view.toml");
    assert!(
        saved.as_str().unwrap().contains("cornell-view.toml"),
        "the page names the saved file: {saved}"
    );
    let rendered = illum_render(&saved_scene, &dir, "saved", &[]);
    assert_same_pixels(&shown, &rendered, "the moved light's local image");
    // Then the comparison, as `illum compare` writes it (tests/view.rs checks its files).
    let answer = wait_for(
        &c,
        "the comparison's answer",
        "const t = document.getElementById('saved').textContent; return t.includes('; the comparison') ? t : null;",
        vec![],
    )
    .await;
    assert!(
        answer.as_str().unwrap().contains("cornell-view-compare"),
        "the page names the comparison's folder: {answer}"
    );
    assert!(dir.join("saved/cornell-view-compare/report.html").is_file());

    // The shading modes, chosen on the page, against `--shading` of the saved scene.
    let mut last = moved["id"].as_i64().unwrap();
    for shading in ["flat", "gouraud"] {
        let select = c.find(Locator::Id("shading")).await.unwrap();
        select.select_by_value(shading).await.unwrap();
        let frame = wait_local_of_latest_edit(&c, last).await;
        last = frame["id"].as_i64().unwrap();
        let shown = rgb8(&shown_png(&c, "local", last).await);
        let rendered = illum_render(&saved_scene, &dir, shading, &["--shading", shading]);
        assert_same_pixels(&shown, &rendered, &format!("{shading} shading"));
    }

    // The lamp (an area light) moved on the page: the BVH is rebuilt, and the
    // image is `illum render`'s of the saved scene.
    c.execute(
        r#"const x = document.querySelector('input[data-field="objects[0].position[0]"]');
           x.value = "0.4"; x.dispatchEvent(new Event('input', { bubbles: true }));"#,
        vec![],
    )
    .await
    .unwrap();
    let frame = wait_local_of_latest_edit(&c, last).await;
    let shown = rgb8(&shown_png(&c, "local", frame["id"].as_i64().unwrap()).await);
    let builds = geometry_builds(&c).await;
    assert_eq!(builds, json!(2), "the move rebuilt the BVH");
    click_save(&c).await;
    let rendered = illum_render(&saved_scene, &dir, "lamp-moved", &[]);
    assert_same_pixels(&shown, &rendered, "the moved lamp's local image");
    c.close().await.unwrap();
}

/// A value the scene file refuses, typed on the page, gets the scene file's
/// message on the page; the server keeps serving, and a good value clears it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs chromium and chromium-driver: .ci/run installs them"]
async fn an_invalid_value_shows_the_scene_files_message() {
    let dir = common::temp_dir("view-browser", "invalid");
    let view = start_view(&dir);
    let (_driver, c) = browser(&dir).await;
    c.goto(&view.url()).await.unwrap();
    let first = wait_frame(&c, "local", -1, "f.complete").await;

    let shininess = c
        .find(Locator::Css(
            r#"input[data-field="materials.white.shininess"]"#,
        ))
        .await
        .unwrap();
    shininess.clear().await.unwrap();
    shininess.send_keys("-1").await.unwrap();
    let message = "materials.white.shininess: must be ≥ 0, got -1";
    wait_for(
        &c,
        "the error message",
        "return document.getElementById('error').textContent === arguments[0];",
        vec![json!(message)],
    )
    .await;
    // Refused: the scene is unchanged (no new edit), and the server still answers.
    let state = c
        .execute("return fetch('/api/state').then((r) => r.json());", vec![])
        .await
        .unwrap();
    assert_eq!(
        state["generation"],
        json!(0),
        "the refused edit is not applied"
    );

    shininess.clear().await.unwrap();
    shininess.send_keys("12").await.unwrap();
    let frame = wait_local_of_latest_edit(&c, first["id"].as_i64().unwrap()).await;
    assert!(frame["generation"].as_u64().unwrap() >= 1);
    assert_eq!(text_of(&c, "error").await, "");
    c.close().await.unwrap();
}

/// The terms view shows the term chosen, which is the PNG of the term
/// `illum render --aov` writes (pixel for pixel, at the page's exposure 0);
/// the split view shows local | global; moving the cursor over the local
/// image fills the inspector with `/api/pixel`'s values at the pixel under
/// it. Screenshots of the three for README where asked for.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs chromium and chromium-driver: .ci/run installs them"]
async fn the_terms_view_and_the_inspector() {
    use fantoccini::actions::{InputSource, MouseActions, PointerAction};
    let dir = common::temp_dir("view-browser", "terms");
    let view = start_view(&dir);
    let (_driver, c) = browser(&dir).await;
    c.goto(&view.url()).await.unwrap();
    wait_frame(&c, "local", -1, "f.complete").await;
    let shots = screenshot_dir().is_some();
    if shots {
        wait_frame(&c, "global", -1, "f.spp >= 64").await;
        c.find(Locator::Id("split-toggle"))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        save_screenshot(&c, &dir, "view_split.png").await;
        c.find(Locator::Id("split-toggle"))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
    }

    // The terms, as `illum render --aov` writes them for the same scene and size.
    let cornell = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell.toml");
    let size: Vec<String> = if shots {
        vec![
            "--width".into(),
            "512".into(),
            "--height".into(),
            "512".into(),
        ]
    } else {
        ["--width", "64", "--height", "64", "--spp", "4"]
            .map(String::from)
            .to_vec()
    };
    let aov = dir.join("aov");
    let mut args = vec!["--aov".to_string(), aov.to_str().unwrap().to_string()];
    args.extend(size);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    illum_render(&cornell, &dir, "local", &args);

    let select = c.find(Locator::Id("term-select")).await.unwrap();
    for term in ["diffuse", "specular", "visibility"] {
        select.select_by_value(term).await.unwrap();
        wait_for(
            &c,
            &format!("the {term} term"),
            "const f = window.loadedFrames.term; return f && f.name === arguments[0];",
            vec![json!(term)],
        )
        .await;
        let png = c
            .execute(
                "return fetch(document.getElementById('term').src).then((r) => r.arrayBuffer())
                   .then((b) => { const u = new Uint8Array(b); let s = '';
                     for (let i = 0; i < u.length; i++) s += String.fromCharCode(u[i]); return btoa(s); });",
                vec![],
            )
            .await
            .unwrap();
        use base64::Engine;
        let shown = base64::engine::general_purpose::STANDARD
            .decode(png.as_str().unwrap())
            .unwrap();
        let exr = illum::image::read_exr(&aov.join(format!("{term}.exr"))).unwrap();
        let want = illum::view::encode_png(&exr, 0.0, illum::image::Tonemap::Clamp).unwrap();
        assert_same_pixels(&rgb8(&shown), &rgb8(&want), &format!("the {term} term"));
    }
    select.select_by_value("visibility").await.unwrap();

    // The cursor 10 px right of and 5 px below the local image's centre.
    let local = c.find(Locator::Id("local")).await.unwrap();
    let mouse = MouseActions::new("mouse".into()).then(PointerAction::MoveToElement {
        element: local.clone(),
        duration: None,
        x: 10.0,
        y: 5.0,
    });
    c.perform_actions(mouse).await.unwrap();
    let inspected = wait_for(
        &c,
        "the inspector's values with the terms",
        "const j = window.lastInspected;
         return j && j.terms && j.global && document.getElementById('inspector').textContent.includes('visibility V') ? j : null;",
        vec![],
    )
    .await;
    let half = if shots { 256 } else { 32 };
    let (x, y) = (
        inspected["x"].as_i64().unwrap(),
        inspected["y"].as_i64().unwrap(),
    );
    assert!(
        (x - (half + 10)).abs() <= 1 && (y - (half + 5)).abs() <= 1,
        "the pixel under the cursor: ({x}, {y})"
    );
    let again = c
        .execute(
            "return fetch('/api/pixel?x=' + arguments[0] + '&y=' + arguments[1]).then((r) => r.json());",
            vec![json!(x), json!(y)],
        )
        .await
        .unwrap();
    assert_eq!(inspected["local"], again["local"]);
    assert_eq!(inspected["terms"], again["terms"]);
    let table = text_of(&c, "inspector").await;
    for row in [
        "local radiance",
        "global radiance",
        "relative error",
        "diffuse",
        "specular",
        "visibility V",
    ] {
        assert!(table.contains(row), "the inspector shows {row:?}: {table}");
    }
    save_screenshot(&c, &dir, "view_terms.png").await;
    c.close().await.unwrap();
}

/// Sets the range input `id` to `value` as a drag would (its `input` event).
async fn slide(c: &Client, id: &str, value: &str) {
    c.execute(
        "const s = document.getElementById(arguments[0]); s.value = arguments[1];
         s.dispatchEvent(new Event('input', { bubbles: true })); return s.value;",
        vec![json!(id), json!(value)],
    )
    .await
    .unwrap();
}

/// The global panel's frame of the latest edit, once the server's scene
/// has max_depth `depth` (the page sends its edit after a pause).
async fn wait_global_at_depth(c: &Client, depth: i64) -> Value {
    wait_for(
        c,
        &format!("the scene at max_depth {depth}"),
        "return fetch('/api/scene').then((r) => r.json()).then((s) => s.max_depth === arguments[0]);",
        vec![json!(depth)],
    )
    .await;
    let script = "return fetch('/api/state').then((r) => r.json()).then((s) => {
        const f = window.loadedFrames.global;
        return f && f.generation === s.generation
            && document.getElementById('error').textContent === '' ? f : null; });";
    wait_for(c, "the global image of the latest edit", script, vec![]).await
}

/// The new controls: the tone curve chosen on the page gives the local PNG
/// `illum render --tonemap` makes, pixel for pixel; the relative-error map
/// shows with its colour bar (the server's gradient, as wide as the map)
/// labelled 0, 50 %, ≥ 100 %; the max_depth slider walks the bounce ladder:
/// at 2 the page says "direct light", the scene holds max_depth 2 and the
/// global side restarts for that edit; at its last position it is ∞ (-1).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs chromium and chromium-driver: .ci/run installs them"]
async fn the_tone_curve_the_error_map_and_the_bounce_ladder() {
    let dir = common::temp_dir("view-browser", "ladder");
    let view = start_view(&dir);
    let (_driver, c) = browser(&dir).await;
    c.goto(&view.url()).await.unwrap();
    let local = wait_frame(&c, "local", -1, "f.complete").await;
    wait_frame(&c, "global", -1, "true").await;
    let shots = screenshot_dir().is_some();
    let cornell = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell.toml");
    let size: Vec<&str> = if shots {
        vec!["--width", "512", "--height", "512"]
    } else {
        vec!["--width", "64", "--height", "64", "--spp", "4"]
    };

    // The tone curve.
    let select = c.find(Locator::Id("tonemap")).await.unwrap();
    select.select_by_value("aces").await.unwrap();
    wait_for(
        &c,
        "the local image through ACES",
        "const i = document.getElementById('local');
         return i.src.includes('tonemap=aces') && i.complete && i.naturalWidth > 0;",
        vec![],
    )
    .await;
    let shown = rgb8(&shown_png(&c, "local", local["id"].as_i64().unwrap()).await);
    let mut args = size.clone();
    args.extend(["--tonemap", "aces"]);
    let rendered = illum_render(&cornell, &dir, "aces", &args);
    assert_same_pixels(&shown, &rendered, "the local image through ACES");
    let clamp = illum_render(&cornell, &dir, "clamp", &size);
    assert!(clamp != rendered, "ACES is not the clamp");

    // The relative-error map and its colour bar.
    c.find(Locator::Id("error-toggle"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_for(
        &c,
        "the error map",
        "return window.loadedFrames.error;",
        vec![],
    )
    .await;
    let legend = wait_for(
        &c,
        "the colour bar",
        "const b = document.getElementById('colour-bar'), m = document.getElementById('error-map');
         if (!(b.complete && b.naturalWidth > 0)) return null;
         const br = b.getBoundingClientRect(), mr = m.getBoundingClientRect();
         return [b.naturalWidth, br.width, mr.width, br.top - mr.bottom,
                 document.getElementById('colour-bar-labels').textContent];",
        vec![],
    )
    .await;
    assert_eq!(legend[0], json!(illum::view::COLOUR_BAR_WIDTH));
    assert_eq!(legend[1], legend[2], "the bar is as wide as the map");
    let gap = legend[3].as_f64().unwrap();
    assert!(
        (0.0..20.0).contains(&gap),
        "the bar is right below the map: {gap}"
    );
    let labels = legend[4].as_str().unwrap();
    for label in ["0", "50 %", "≥ 100 %"] {
        assert!(labels.contains(label), "the bar's labels: {labels}");
    }
    if shots {
        wait_frame(&c, "global", -1, "f.spp >= 64").await;
        wait_for(
            &c,
            "the error map at 64 spp",
            "const f = window.loadedFrames.error; return f && f.spp >= 64;",
            vec![],
        )
        .await;
        save_screenshot(&c, &dir, "view_controls.png").await;
    }

    // The bounce ladder.
    slide(&c, "max-depth-slider", "2").await;
    let frame = wait_global_at_depth(&c, 2).await;
    assert!(frame["generation"].as_u64().unwrap() >= 1);
    assert_eq!(text_of(&c, "max-depth-label").await, "direct light");
    let depth = c
        .find(Locator::Css(r#"input[data-field="render.max_depth"]"#))
        .await
        .unwrap();
    assert_eq!(depth.prop("value").await.unwrap().as_deref(), Some("2"));
    let top = c
        .execute(
            "return document.getElementById('max-depth-slider').max;",
            vec![],
        )
        .await
        .unwrap();
    slide(&c, "max-depth-slider", top.as_str().unwrap()).await;
    wait_global_at_depth(&c, -1).await;
    assert_eq!(text_of(&c, "max-depth-label").await, "∞: no limit");
    assert_eq!(depth.prop("value").await.unwrap().as_deref(), Some("-1"));
    c.close().await.unwrap();
}

/// The indirect tab: ticked, it shows the indirect light, global − direct,
/// of the global frame (the PNG the server serves for that frame and the
/// edit's direct image, as its `x-illum-frame` header says), a new one as
/// the global frames come; it is darker than the global image (the Cornell
/// box's indirect share is about a quarter) but not black; the inspector
/// over it gives the indirect radiance, `/api/pixel`'s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs chromium and chromium-driver: .ci/run installs them"]
async fn the_indirect_tab_shows_global_less_direct_as_the_global_frames_come() {
    use fantoccini::actions::{InputSource, MouseActions, PointerAction};
    let dir = common::temp_dir("view-browser", "indirect");
    let view = start_view(&dir);
    let (_driver, c) = browser(&dir).await;
    c.goto(&view.url()).await.unwrap();
    wait_frame(&c, "local", -1, "f.complete").await;
    c.find(Locator::Id("indirect-toggle"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    let first = wait_for(
        &c,
        "the indirect image",
        "return window.loadedFrames.indirect;",
        vec![],
    )
    .await;
    let later = wait_for(
        &c,
        "a later global frame's indirect image",
        "const f = window.loadedFrames.indirect, i = document.getElementById('indirect');
         return f && f.global_id > arguments[0] && f.spp >= 8 && i.complete && i.naturalWidth > 0
           ? Object.assign({ natural_width: i.naturalWidth }, f) : null;",
        vec![first["global_id"].clone()],
    )
    .await;
    assert_eq!(
        later["direct_id"], first["direct_id"],
        "one direct image per edit"
    );
    let info = text_of(&c, "indirect-info").await;
    assert!(info.contains(" spp"), "the caption gives the spp: {info}");

    // Read in the same script as the frame: a later frame's PNG may be
    // loading by now, its width 0 until it has.
    assert_eq!(
        later["natural_width"],
        json!(if screenshot_dir().is_some() { 512 } else { 64 })
    );

    // The indirect and the global PNG of one global frame (fetched together
    // until no frame came between them), at the page's exposure 0 and clamp.
    let script = "const get = (u) => fetch(u).then((r) => r.arrayBuffer().then((b) => {
            const bytes = new Uint8Array(b); let s = '';
            for (let i = 0; i < bytes.length; i++) s += String.fromCharCode(bytes[i]);
            return [r.headers.get('x-illum-frame'), btoa(s)]; }));
        return Promise.all([get('/indirect.png'), get('/global.png')]).then(([i, g]) =>
            i[0] && g[0] && i[0].split(' ')[0] === g[0].split(' ')[0] ? [i, g] : null);";
    let pair = wait_for(
        &c,
        "the indirect and the global PNG of one frame",
        script,
        vec![],
    )
    .await;
    let header: Vec<i64> = pair[0][0]
        .as_str()
        .unwrap()
        .split(' ')
        .map(|n| n.parse().unwrap())
        .collect();
    assert_eq!(header.len(), 4, "GLOBAL_ID GENERATION GLOBAL_SPP DIRECT_ID");
    assert_eq!(header[3], later["direct_id"].as_i64().unwrap());
    use base64::Engine;
    let decode = |v: &Value| {
        rgb8(
            &base64::engine::general_purpose::STANDARD
                .decode(v.as_str().unwrap())
                .unwrap(),
        )
    };
    let (shown, global) = (decode(&pair[0][1]), decode(&pair[1][1]));
    assert_eq!(shown.dimensions(), global.dimensions());
    let total = |img: &image::RgbImage| -> u64 { img.as_raw().iter().map(|&b| u64::from(b)).sum() };
    let (indirect_sum, global_sum) = (total(&shown), total(&global));
    assert!(
        indirect_sum > 0 && indirect_sum < global_sum * 3 / 4,
        "the indirect light is a part of the global: {indirect_sum} of {global_sum}"
    );
    assert!(
        shown
            .pixels()
            .zip(global.pixels())
            .all(|(i, g)| (0..3).all(|k| i[k] <= g[k])),
        "global − direct ≤ global, the direct light being ≥ 0, through a monotone encoding"
    );

    // In view first: at the screenshots' 512² the panel may sit below the fold.
    c.execute(
        "document.getElementById('indirect').scrollIntoView({ block: 'center' });",
        vec![],
    )
    .await
    .unwrap();
    let img = c.find(Locator::Id("indirect")).await.unwrap();
    let mouse = MouseActions::new("mouse".into()).then(PointerAction::MoveToElement {
        element: img,
        duration: None,
        x: 0.0,
        y: 20.0,
    });
    c.perform_actions(mouse).await.unwrap();
    let inspected = wait_for(
        &c,
        "the inspector's indirect radiance",
        "const j = window.lastInspected;
         return j && j.indirect && document.getElementById('inspector').textContent.includes('indirect radiance') ? j : null;",
        vec![],
    )
    .await;
    let g = &inspected["global"]["radiance"];
    let d = &inspected["direct"]["radiance"];
    for k in 0..3 {
        let want = (g[k].as_f64().unwrap() as f32) - (d[k].as_f64().unwrap() as f32);
        assert_eq!(
            inspected["indirect"]["radiance"][k].as_f64().unwrap() as f32,
            want
        );
    }
    if let Some(dir) = screenshot_dir() {
        save_screenshot(&c, &dir, "view_indirect.png").await;
    }
    c.close().await.unwrap();
}

/// The page takes its states from the `/api/events` WebSocket: an edit's
/// local frame arrives with no polling; once the socket is closed, the page
/// falls back to polling `/api/state` and the next edit's frame arrives all
/// the same. The header names the scene as it was given (relative).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs chromium and chromium-driver: .ci/run installs them"]
async fn the_page_listens_to_the_events_socket_and_falls_back_to_polling() {
    let dir = common::temp_dir("view-browser", "events");
    let view = start_view(&dir);
    let (_driver, c) = browser(&dir).await;
    c.goto(&view.url()).await.unwrap();
    let first = wait_frame(&c, "local", -1, "f.complete").await;
    wait_for(
        &c,
        "the events socket",
        "return window.stateSource === 'events';",
        vec![],
    )
    .await;
    let size = if screenshot_dir().is_some() { 512 } else { 64 };
    assert_eq!(
        text_of(&c, "scene-name").await,
        format!("{CORNELL} ({size}×{size})")
    );

    let edit = "return fetch('/api/edit', { method: 'POST', headers: { 'Content-Type': 'application/json' },
        body: JSON.stringify({ shading: arguments[0] }) }).then((r) => r.status);";
    let status = c.execute(edit, vec![json!("flat")]).await.unwrap();
    assert_eq!(status, 200);
    let pushed = wait_local_of_latest_edit(&c, first["id"].as_i64().unwrap()).await;
    let source = c
        .execute("return window.stateSource;", vec![])
        .await
        .unwrap();
    assert_eq!(source, "events", "the edit's frame came over the socket");

    c.execute("window.eventSocket.close(); return true;", vec![])
        .await
        .unwrap();
    wait_for(
        &c,
        "the fallback to polling",
        "return window.stateSource === 'polling';",
        vec![],
    )
    .await;
    let status = c.execute(edit, vec![json!("gouraud")]).await.unwrap();
    assert_eq!(status, 200);
    let polled = wait_local_of_latest_edit(&c, pushed["id"].as_i64().unwrap()).await;
    assert!(polled["generation"].as_u64() > pushed["generation"].as_u64());
    c.close().await.unwrap();
}

/// The lecture's scene (`scenes/lecture.toml`: ambient, point, spot and
/// directional lights, preset materials) at 48×36, 1 spp.
fn start_lecture(dir: &Path) -> ViewServer {
    let options = ViewOptions {
        save_dir: dir.join("saved"),
        render: vec![("width", 48), ("height", 36), ("spp", 1)],
    };
    serve(
        Path::new("scenes/lecture.toml"),
        "127.0.0.1:0".parse().unwrap(),
        options,
    )
    .unwrap()
}

/// The controls the scene file's lights and materials call for: the ambient
/// light says it is Ia; moving the spot's cutoff slider re-renders the local
/// image, which is then `illum render` of the saved scene, pixel for pixel;
/// choosing a preset sets the material's kd to the preset's, and "(none)"
/// gives back the file's; the spot's beam width typed in reaches the scene.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs chromium and chromium-driver: .ci/run installs them"]
async fn the_spot_cutoff_slider_and_the_preset_select() {
    let dir = common::temp_dir("view-browser", "cutoff");
    let view = start_lecture(&dir);
    let (_driver, c) = browser(&dir).await;
    c.goto(&view.url()).await.unwrap();
    let first = wait_frame(&c, "local", -1, "f.complete").await;
    let before = rgb8(&shown_png(&c, "local", first["id"].as_i64().unwrap()).await);
    let legends = text_of(&c, "controls").await;
    assert!(
        legends.contains("light 0: ambient Ia"),
        "the ambient light is labelled Ia: {legends}"
    );

    let value = c
        .execute(
            r#"const s = document.querySelector('input[data-field="lights[2].cutoff (slider)"]');
               s.value = "40"; s.dispatchEvent(new Event('input', { bubbles: true }));
               return document.querySelector('input[data-field="lights[2].cutoff"]').value;"#,
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(value, json!("40"), "the slider sets the cutoff's number");
    let moved = wait_local_of_latest_edit(&c, first["id"].as_i64().unwrap()).await;
    let scene = c
        .execute("return fetch('/api/scene').then((r) => r.json());", vec![])
        .await
        .unwrap();
    assert_eq!(scene["lights"][2]["cutoff"].as_f64(), Some(40.0));
    let shown = rgb8(&shown_png(&c, "local", moved["id"].as_i64().unwrap()).await);
    assert!(shown != before, "the local image changed with the cutoff");
    click_save(&c).await;
    let saved_scene = dir.join("saved").join("lecture-view.toml");
    let rendered = illum_render(&saved_scene, &dir, "cutoff", &[]);
    assert_same_pixels(&shown, &rendered, "the local image at cutoff 40");

    let preset = c
        .find(Locator::Css(
            r#"select[data-field="materials.brass.preset"]"#,
        ))
        .await
        .unwrap();
    preset.select_by_value("jade").await.unwrap();
    // As /api/scene writes it (the f32's shortest decimal), read as the page reads it.
    let jade: f64 = illum::scene::presets::preset("jade")
        .unwrap()
        .kd
        .x
        .to_string()
        .parse()
        .unwrap();
    wait_for(
        &c,
        "the controls of the jade preset",
        r#"const kd = document.querySelector('input[data-field="materials.brass.kd[0]"]');
           return kd && parseFloat(kd.value) === arguments[0];"#,
        vec![json!(jade)],
    )
    .await;

    // A preset on the floor, then "(none)": the file's own kd (0.35) back.
    for (choice, preset, kd) in [
        ("gold", json!("gold"), None),
        ("(none)", json!(null), Some(0.35)),
    ] {
        let select = c
            .find(Locator::Css(
                r#"select[data-field="materials.floor.preset"]"#,
            ))
            .await
            .unwrap();
        select.select_by_value(choice).await.unwrap();
        let floor = wait_for(
            &c,
            &format!("the floor's preset after {choice}"),
            r#"return fetch('/api/scene').then((r) => r.json()).then((s) => {
                 const m = s.materials.find((m) => m.name === 'floor');
                 return m.preset === arguments[0] ? m : null; });"#,
            vec![preset],
        )
        .await;
        if let Some(kd) = kd {
            assert_eq!(floor["kd"][0].as_f64(), Some(kd), "{floor}");
        }
    }

    // The spot's beam width, typed in.
    c.execute(
        r#"const b = document.querySelector('input[data-field="lights[2].beam_width"]');
           b.value = "8"; b.dispatchEvent(new Event('input', { bubbles: true }));"#,
        vec![],
    )
    .await
    .unwrap();
    wait_for(
        &c,
        "the beam width in the scene",
        "return fetch('/api/scene').then((r) => r.json()).then((s) => s.lights[2].beam_width === 8 || null);",
        vec![],
    )
    .await;
    c.close().await.unwrap();
}

/// The meshes' MTL materials on the page (`tests/scenes/room.toml`: a mesh
/// without `material`, its MTL's Tile and Wood): listed under "MTL
/// materials", a kd typed in re-renders the local image, which is then
/// `illum render` of the scene the page's Save writes (its mesh copied with
/// the edited MTL), pixel for pixel.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs chromium and chromium-driver: .ci/run installs them"]
async fn an_mtl_material_typed_in_renders_what_illum_render_renders() {
    let dir = common::temp_dir("view-browser", "mtl");
    let options = ViewOptions {
        save_dir: dir.join("saved"),
        render: Vec::new(),
    };
    let view = serve(
        Path::new("tests/scenes/room.toml"),
        "127.0.0.1:0".parse().unwrap(),
        options,
    )
    .unwrap();
    let (_driver, c) = browser(&dir).await;
    c.goto(&view.url()).await.unwrap();
    let first = wait_frame(&c, "local", -1, "f.complete").await;
    let before = rgb8(&shown_png(&c, "local", first["id"].as_i64().unwrap()).await);
    let summary = c
        .execute(
            "return document.querySelector('#mtl-materials summary').textContent;",
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(summary, json!("MTL materials (2, from the meshes' files)"));
    c.execute(
        r#"document.getElementById('mtl-materials').open = true;
           const kd = document.querySelector('input[data-field="mtl_materials.room.mtl:Wood.kd[1]"]');
           kd.value = "0.9"; kd.dispatchEvent(new Event('input', { bubbles: true }));"#,
        vec![],
    )
    .await
    .unwrap();
    let moved = wait_local_of_latest_edit(&c, first["id"].as_i64().unwrap()).await;
    let scene = c
        .execute("return fetch('/api/scene').then((r) => r.json());", vec![])
        .await
        .unwrap();
    assert_eq!(scene["mtl_materials"][1]["kd"], json!([0.5, 0.9, 0.1]));
    let shown = rgb8(&shown_png(&c, "local", moved["id"].as_i64().unwrap()).await);
    assert!(shown != before, "the local image changed with Wood's kd");
    click_save(&c).await;
    let rendered = illum_render(&dir.join("saved").join("room-view.toml"), &dir, "mtl", &[]);
    assert_same_pixels(&shown, &rendered, "the local image with Wood's kd typed in");
    c.close().await.unwrap();
}
