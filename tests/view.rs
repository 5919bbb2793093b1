//! `illum view`: the server in-process on an ephemeral port, spoken to with
//! plain HTTP/1.1 over `TcpStream` (every wait bounded).

mod common;

use illum::view::{ViewOptions, ViewServer, serve};
use serde_json::Value;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// A small scene: a floor and a shiny sphere under a point light, an
/// emitting rectangle, ambient light; 48×36 so that the global mode is quick.
const SCENE: &str = r#"
[render]
width = 48
height = 36
spp = 2
max_depth = 4

[camera]
eye = [0, 1.5, 5]
target = [0, 0, 0]

[materials.shiny]
kd = [0.3, 0.5, 0.2]
ks = [0.5, 0.4, 0.4]
shininess = 40

[materials.lamp]
kd = [0, 0, 0]
emission = [3, 3, 3]

[[objects]]
shape = "rectangle"
transform = { scale = 3, rotate = { axis = [1, 0, 0], angle = -90 }, translate = [0, -1, 0] }

[[objects]]
shape = "sphere"
material = "shiny"

[[objects]]
shape = "rectangle"
material = "lamp"
transform = { scale = 0.4, rotate = { axis = [1, 0, 0], angle = 90 }, translate = [-1, 2, 0] }

[[lights]]
type = "point"
position = [1, 3, 2]
intensity = [8, 8, 8]

[[lights]]
type = "ambient"
intensity = 0.05
"#;

/// A fresh folder for one test, with the scene file in it.
fn setup(name: &str) -> (PathBuf, PathBuf) {
    let dir = common::temp_dir("view", name);
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, SCENE).unwrap();
    (dir, scene)
}

fn start(name: &str) -> (ViewServer, PathBuf) {
    let (dir, scene) = setup(name);
    let options = ViewOptions {
        save_dir: dir.join("saved"),
        render: Vec::new(),
    };
    let server = serve(&scene, "127.0.0.1:0".parse().unwrap(), options).unwrap();
    (server, dir)
}

struct Reply {
    status: u16,
    headers: String,
    body: Vec<u8>,
}

impl Reply {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&self.body)))
    }
}

/// One request on its own connection (`Connection: close`: the body runs to EOF).
fn request(addr: SocketAddr, method: &str, path: &str, body: &[u8]) -> Reply {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).unwrap();
    // The server may answer (413) before it has read all of a large body.
    let _ = s.write_all(body);
    let mut reply = Vec::new();
    let _ = s.read_to_end(&mut reply);
    let split = reply
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("an HTTP reply");
    let headers = String::from_utf8_lossy(&reply[..split]).into_owned();
    let status = headers[9..12].parse().unwrap();
    Reply {
        status,
        headers,
        body: reply[split + 4..].to_vec(),
    }
}

fn get(addr: SocketAddr, path: &str) -> Reply {
    request(addr, "GET", path, b"")
}

fn post(addr: SocketAddr, path: &str, body: &str) -> Reply {
    request(addr, "POST", path, body.as_bytes())
}

/// Polls `/api/state` until `done` holds (at most 120 s, every 20 ms).
fn wait_for(addr: SocketAddr, what: &str, done: impl Fn(&Value) -> bool) -> Value {
    let start = Instant::now();
    loop {
        let state = get(addr, "/api/state").json();
        if done(&state) {
            return state;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "timed out waiting for {what}: {state}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The generation of the local frame, once complete (not the 1-spp preview).
fn local_generation(state: &Value) -> Option<u64> {
    (state["local"]["complete"] == true)
        .then(|| state["local"]["generation"].as_u64())
        .flatten()
}

/// The control of material `name` in `/api/scene`'s answer.
fn material<'a>(controls: &'a Value, name: &str) -> &'a Value {
    controls["materials"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == name)
        .unwrap_or_else(|| panic!("no material {name} in {controls}"))
}

const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";

#[test]
fn the_page_is_served_and_unknown_routes_are_404() {
    let (server, _dir) = start("page");
    let page = get(server.addr(), "/");
    assert_eq!(page.status, 200);
    assert!(
        page.headers
            .to_ascii_lowercase()
            .contains("content-type: text/html")
    );
    let text = String::from_utf8(page.body).unwrap();
    assert!(text.contains("<title>illum view</title>"));
    // Plain HTML and JS, nothing fetched from elsewhere.
    assert!(!text.contains("http://") && !text.contains("https://"));
    for route in [
        "/api/scene",
        "/api/state",
        "/api/events",
        "/api/edit",
        "/api/save",
        "/api/pixel",
        "/term.png",
        "/indirect.png",
        "/error.png",
        "/colour-bar.png",
        ".png?exposure=",
        "&tonemap=",
        "max-depth-slider",
    ] {
        assert!(text.contains(route), "the page uses {route}");
    }
    let missing = get(server.addr(), "/etc/passwd");
    assert_eq!(missing.status, 404);
    assert_eq!(missing.json()["error"], "no such page");

    // The controls come from the scene file.
    let c = get(server.addr(), "/api/scene").json();
    assert_eq!(c["lights"][0]["kind"], "point");
    assert_eq!(
        c["lights"][0]["position"],
        serde_json::json!([1.0, 3.0, 2.0])
    );
    assert_eq!(c["lights"][1]["kind"], "ambient");
    assert_eq!(material(&c, "shiny")["shininess"], 40.0);
    assert_eq!(
        material(&c, "lamp")["emission"],
        serde_json::json!([3.0, 3.0, 3.0])
    );
    assert_eq!(
        (c["shading"].as_str(), c["max_depth"].as_i64()),
        (Some("phong"), Some(4))
    );
}

/// The central promise: the page's local image is what `illum render` makes
/// of the saved scene, byte for byte, after an edit.
#[test]
fn after_a_light_edit_the_local_png_is_what_illum_render_makes_of_the_saved_scene() {
    let (server, dir) = start("save");
    let addr = server.addr();
    wait_for(addr, "the first local image", |s| {
        local_generation(s) == Some(0)
    });
    let before = get(addr, "/local.png?exposure=0.5");
    assert_eq!(before.status, 200);
    assert!(
        before
            .headers
            .to_ascii_lowercase()
            .contains("content-type: image/png")
    );
    assert!(before.body.starts_with(PNG_MAGIC));

    let edit = post(
        addr,
        "/api/edit",
        r#"{"lights": [{"index": 0, "position": [-1.5, 2.5, 1], "intensity": [3, 9, 6]}],
            "materials": [{"name": "shiny", "shininess": 12.5}]}"#,
    );
    assert_eq!(edit.status, 200, "{}", String::from_utf8_lossy(&edit.body));
    let generation = edit.json()["generation"].as_u64().unwrap();
    assert_eq!(generation, 1);
    wait_for(addr, "the edited local image", |s| {
        local_generation(s) == Some(generation)
    });
    let after = get(addr, "/local.png?exposure=0.5");
    assert_eq!(after.status, 200);
    assert!(after.body.starts_with(PNG_MAGIC));
    assert_ne!(after.body, before.body, "the edit changes the image");

    let saved = post(addr, "/api/save", "");
    assert_eq!(
        saved.status,
        200,
        "{}",
        String::from_utf8_lossy(&saved.body)
    );
    let saved = saved.json();
    assert_eq!(saved["generation"], generation);
    let path = PathBuf::from(saved["path"].as_str().unwrap());
    assert_eq!(path, dir.join("saved").join("scene-view.toml"));

    let out = dir.join("rendered.png");
    let run = common::illum(&[
        "render",
        path.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--exposure",
        "0.5",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let rendered = std::fs::read(&out).unwrap();
    assert!(
        rendered == after.body,
        "illum render of the saved scene differs from the page's local PNG"
    );
    // And the unedited scene renders to the first image: the edit, not the
    // saving, made the difference.
    let out0 = dir.join("original.png");
    let run = common::illum(&[
        "render",
        dir.join("scene.toml").to_str().unwrap(),
        "-o",
        out0.to_str().unwrap(),
        "--exposure",
        "0.5",
    ]);
    assert!(run.status.success());
    assert!(std::fs::read(&out0).unwrap() == before.body);
}

/// What `parse_scene` says of the scene file with `line` added under
/// `[materials.shiny]`: field and message.
fn file_error(line: &str) -> (String, String) {
    let text = SCENE.replace("shininess = 40", line);
    let e = illum::scene::parse_scene(&text, Path::new("x.toml")).unwrap_err();
    (e.field, e.message)
}

#[test]
fn out_of_range_values_get_the_scene_files_message_and_the_server_goes_on() {
    let (server, _dir) = start("invalid");
    let addr = server.addr();
    wait_for(addr, "the first local image", |s| {
        local_generation(s) == Some(0)
    });
    for (value, line) in [("-1", "shininess = -1"), ("\"nan\"", "shininess = nan")] {
        let r = post(
            addr,
            "/api/edit",
            &format!(r#"{{"materials": [{{"name": "shiny", "shininess": {value}}}]}}"#),
        );
        assert_eq!(r.status, 400);
        let j = r.json();
        let (field, message) = file_error(line);
        assert_eq!(field, "materials.shiny.shininess");
        assert_eq!(j["field"], field.as_str());
        assert_eq!(j["message"], message.as_str());
        assert_eq!(j["error"], format!("{field}: {message}").as_str());
    }
    let r = post(
        addr,
        "/api/edit",
        r#"{"lights": [{"index": 9, "intensity": 1}]}"#,
    );
    assert_eq!(r.status, 400);
    assert_eq!(
        r.json()["error"],
        "lights[9]: no such light (the scene has 2)"
    );
    let r = post(addr, "/api/edit", r#"{"max_depth": 0}"#);
    assert_eq!(r.status, 400);
    assert_eq!(r.json()["field"], "render.max_depth");
    // Nothing was accepted: the scene and the generation are as they were.
    let state = get(addr, "/api/state").json();
    assert_eq!(state["generation"], 0);
    assert_eq!(
        material(&get(addr, "/api/scene").json(), "shiny")["shininess"],
        40.0
    );
    assert_eq!(get(addr, "/local.png").status, 200);
    let r = get(addr, "/local.png?exposure=nan");
    assert_eq!(r.status, 400);
    assert_eq!(r.json()["field"], "exposure");
}

#[test]
fn bad_bodies_get_413_and_400() {
    let (server, _dir) = start("bodies");
    let addr = server.addr();
    let big = format!(
        r#"{{"materials": [{{"name": "{}"}}]}}"#,
        "x".repeat(illum::view::BODY_LIMIT)
    );
    assert_eq!(post(addr, "/api/edit", &big).status, 413);
    let r = post(addr, "/api/edit", "{\"lights\": [");
    assert_eq!(r.status, 400);
    let message = r.json()["error"].as_str().unwrap().to_string();
    assert!(
        message.starts_with("the edit is not valid JSON"),
        "{message}"
    );
    let r = post(addr, "/api/edit", r#"{"colour": 1}"#);
    assert_eq!(r.status, 400);
    assert!(
        r.json()["error"]
            .as_str()
            .unwrap()
            .contains("unknown field `colour`")
    );
    // Still serving.
    assert_eq!(get(addr, "/api/state").status, 200);
}

#[test]
fn the_global_spp_rises_and_an_edit_restarts_it() {
    // At 16 spp, not the scene's 2: the indirect share checked at max_depth 2
    // below is the noise of the direct image (rendered at the scene's spp)
    // around 0, which at 2 spp came within reach of the 2 % bound (−0.024 with
    // Sobol, the default; `illum compare --spp 2 --max-depth 2` of this scene
    // gives −0.011, 0.014 and 0.025 for seeds 0–2 with the independent sampler).
    let (dir, scene) = setup("global");
    let options = ViewOptions {
        save_dir: dir.join("saved"),
        render: vec![("spp", 16)],
    };
    let server = serve(&scene, "127.0.0.1:0".parse().unwrap(), options).unwrap();
    let addr = server.addr();
    let first = wait_for(addr, "a global frame", |s| {
        s["global"]["spp"].as_u64() >= Some(1)
    });
    let spp = first["global"]["spp"].as_u64().unwrap();
    let later = wait_for(addr, "more global samples", |s| {
        s["global"]["spp"].as_u64() >= Some(spp * 4)
    });
    assert!(later["global"]["id"].as_u64() > first["global"]["id"].as_u64());
    let f = &later["figures"];
    assert_eq!(f["global_spp"], later["global"]["spp"]);
    assert!(f["local_vs_global"]["rmse"].as_f64().unwrap() > 0.0);
    // Light that arrives after two or more bounces, at max_depth 4.
    let converged = wait_for(addr, "64 spp", |s| s["global"]["spp"].as_u64() >= Some(64));
    let share = converged["figures"]["indirect_share"].as_f64().unwrap();
    assert!((0.03..1.0).contains(&share), "{share}");
    let global = get(addr, "/global.png");
    assert_eq!(global.status, 200);
    assert!(global.body.starts_with(PNG_MAGIC));

    // An edit: the global image starts again from 1 spp, for the new generation.
    let r = post(addr, "/api/edit", r#"{"max_depth": 2}"#);
    assert_eq!(r.status, 200);
    // The edit's first global frame (1 spp) comes before its complete local
    // image, and the figures only once that is there: wait for both.
    let restarted = wait_for(addr, "the edit's global frame and figures", |s| {
        s["global"]["generation"] == 1 && s["figures"]["generation"] == 1
    });
    assert_eq!(restarted["local"]["generation"], 1);
    assert_eq!(
        restarted["figures"]["global_spp"],
        restarted["global"]["spp"]
    );
    // At max_depth 2 the global image is direct light only (MODEL.md,
    // identity 1): the indirect share is noise around 0.
    let converged = wait_for(addr, "64 spp of the edit", |s| {
        s["global"]["generation"] == 1 && s["global"]["spp"].as_u64() >= Some(64)
    });
    let share = converged["figures"]["indirect_share"].as_f64().unwrap();
    assert!(share.abs() < 0.02, "{share}");
}

/// A flood of edits leaves one render to do: the last edit is what the
/// page ends up showing, and the generations count every accepted edit.
#[test]
fn a_flood_of_edits_ends_on_the_last_one() {
    let (server, _dir) = start("flood");
    let addr = server.addr();
    for i in 0..30 {
        let body = format!(r#"{{"lights": [{{"index": 0, "intensity": [{i}, 1, 1]}}]}}"#);
        assert_eq!(post(addr, "/api/edit", &body).status, 200);
    }
    let state = wait_for(addr, "the last edit's local image", |s| {
        local_generation(s) == Some(30)
    });
    assert_eq!(state["generation"], 30);
    let c = get(addr, "/api/scene").json();
    assert_eq!(
        c["lights"][0]["intensity"],
        serde_json::json!([29.0, 1.0, 1.0])
    );
}

/// The command: `illum view SCENE --port 0` prints the URL it serves; with
/// a host other than the loopback it warns first that anyone on that
/// network can use the page.
#[test]
fn illum_view_prints_its_url_and_warns_off_the_loopback() {
    use std::io::BufRead;
    let (dir, scene) = setup("cli");
    for (host, warns) in [("127.0.0.1", false), ("0.0.0.0", true)] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_illum"))
            .args([
                "view",
                scene.to_str().unwrap(),
                "--port",
                "0",
                "--host",
                host,
            ])
            .args(["--save-dir", dir.join("saved").to_str().unwrap()])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        // Ends at the URL's line, or at EOF if the command failed.
        std::io::BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let url = line.trim().strip_prefix("illum view: ").map(str::to_string);
        let addr: Option<SocketAddr> = url.as_deref().and_then(|u| {
            u.strip_prefix("http://")?
                .trim_end_matches('/')
                .replace("0.0.0.0", "127.0.0.1")
                .parse()
                .ok()
        });
        let page = addr.map(|a| get(a, "/").status);
        child.kill().unwrap();
        let _ = child.wait();
        let mut stderr = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut stderr)
            .unwrap();
        assert_eq!(page, Some(200), "{line} {stderr}");
        assert_eq!(
            stderr.contains("warning: listening on 0.0.0.0:")
                && stderr
                    .contains("anyone who can reach this machine on that network can use the page"),
            warns,
            "{stderr}"
        );
    }
}

/// The page's header names the scene as the command line gave it (here
/// `scenes/lamp.toml`, relative to the folder the command runs in), not as
/// an absolute path; an edit keeps it so.
#[test]
fn the_scene_is_named_as_given_on_the_command_line() {
    use std::io::BufRead;
    let (dir, _) = setup("given");
    std::fs::create_dir_all(dir.join("scenes")).unwrap();
    std::fs::write(dir.join("scenes/lamp.toml"), SCENE).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_illum"))
        .current_dir(&dir)
        .args(["view", "scenes/lamp.toml", "--port", "0"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr: Option<SocketAddr> = line
        .trim()
        .strip_prefix("illum view: http://")
        .and_then(|a| a.trim_end_matches('/').parse().ok());
    let named = addr.map(|a| {
        let before = get(a, "/api/scene").json()["scene"].clone();
        let edit = post(a, "/api/edit", r#"{"shading": "flat"}"#).status;
        let after = get(a, "/api/scene").json()["scene"].clone();
        (before, edit, after)
    });
    child.kill().unwrap();
    let _ = child.wait();
    let (before, edit, after) = named.unwrap_or_else(|| panic!("no URL: {line}"));
    assert_eq!(before, "scenes/lamp.toml");
    assert_eq!(edit, 200);
    assert_eq!(after, "scenes/lamp.toml");
}

/// Pixel (x, y) of an image written by `illum render`, its channels' bits.
fn exr_pixel(path: &Path, x: u32, y: u32) -> Vec<u32> {
    let img = illum::image::read_exr(path).unwrap();
    img.get(x, y).to_array().map(f32::to_bits).to_vec()
}

/// The bits of the f32 values a JSON number or array of numbers gives (the
/// f64 read back from the text rounds to the f32 written: f32 → shortest
/// f64 text → f64 → f32 is exact).
fn f32_bits(v: &Value) -> Vec<u32> {
    let one = |n: &Value| (n.as_f64().unwrap() as f32).to_bits();
    match v.as_array() {
        Some(a) => a.iter().map(one).collect(),
        None => vec![one(v)],
    }
}

/// The pixel inspector gives, at (x, y), the local radiance `illum render`
/// computes there, the global frame's, the relative error of the two, and
/// (once asked for and rendered) the terms `illum render --aov` writes, bit
/// for bit (f32 → JSON → f32 is exact); the terms' images are served, and
/// a coordinate outside the image or a wrong term name gets 400 naming it.
#[test]
fn the_inspector_gives_the_radiances_the_terms_and_the_error_at_a_pixel() {
    let (server, dir) = start("inspector");
    let addr = server.addr();
    wait_for(addr, "the local image", |s| local_generation(s).is_some());
    let (x, y): (u32, u32) = (30, 25);
    let at = format!("/api/pixel?x={x}&y={y}");
    let first = get(addr, &at);
    assert_eq!(first.status, 200);
    let out = dir.join("render");
    let local = out.join("local.exr");
    let run = common::illum(&[
        "render",
        dir.join("scene.toml").to_str().unwrap(),
        "-o",
        local.to_str().unwrap(),
        "--aov",
        out.to_str().unwrap(),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    // The terms were asked for by the first request: they come.
    let start = Instant::now();
    let p = loop {
        let p = get(addr, &at).json();
        if p["terms"].is_object() && p["global"].is_object() {
            break p;
        }
        assert!(start.elapsed() < Duration::from_secs(120), "no terms: {p}");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(
        (p["x"].as_u64(), p["y"].as_u64()),
        (Some(x.into()), Some(y.into()))
    );
    assert_eq!(f32_bits(&p["local"]["radiance"]), exr_pixel(&local, x, y));
    for term in ["emission", "ambient", "diffuse", "specular"] {
        let file = out.join(format!("{term}.exr"));
        assert_eq!(
            f32_bits(&p["terms"][term]),
            exr_pixel(&file, x, y),
            "{term}"
        );
    }
    assert_eq!(
        f32_bits(&p["terms"]["visibility"]),
        exr_pixel(&out.join("visibility.exr"), x, y)[..1]
    );
    // ‖g − l‖₁ / ‖g‖₁ from the two radiances given.
    let v = |k: &str| -> Vec<f64> {
        p[k]["radiance"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_f64().unwrap())
            .collect()
    };
    let (l, g) = (v("local"), v("global"));
    let diff: f64 = l.iter().zip(&g).map(|(a, b)| (a - b).abs()).sum();
    let want = diff / g.iter().sum::<f64>();
    let got = p["relative_error"].as_f64().unwrap();
    assert!(
        (got - want).abs() <= 1e-6 * want.max(1e-3),
        "{got} vs {want}"
    );

    let term = get(addr, "/term.png?name=specular");
    assert_eq!(term.status, 200);
    assert!(term.body.starts_with(PNG_MAGIC));
    let bad = get(addr, "/term.png?name=shadow");
    assert_eq!(bad.status, 400);
    assert_eq!(
        bad.json()["error"],
        "name: must be one of emission, ambient, diffuse, specular, visibility, got \"shadow\""
    );
    for (query, message) in [
        ("x=48&y=0", "x: must be below the image's 48, got 48"),
        ("x=0&y=36", "y: must be below the image's 36, got 36"),
        ("x=-1&y=0", "x: must be a whole number, got \"-1\""),
        ("y=0", "x: missing"),
    ] {
        let r = get(addr, &format!("/api/pixel?{query}"));
        assert_eq!(r.status, 400, "{query}");
        assert_eq!(r.json()["error"], message, "{query}");
    }
    assert_eq!(get(addr, &at).status, 200, "the server goes on");
}

/// The x-illum-frame header of an image reply: its numbers (frame id,
/// generation, spp, and the local frame's id for `/error.png`).
fn frame_header(r: &Reply) -> Vec<u64> {
    let line = r
        .headers
        .lines()
        .find_map(|l| {
            l.to_ascii_lowercase()
                .strip_prefix("x-illum-frame:")
                .map(str::to_string)
        })
        .unwrap_or_else(|| panic!("no x-illum-frame header: {}", r.headers));
    line.split_whitespace()
        .map(|n| n.parse().unwrap())
        .collect()
}

/// The global frame at `spp` samples per pixel of `scene` as the view's rule
/// (`view/renderer.rs`) makes it from `illum render --mode global` runs:
/// rounds of 1, 1, 2, 4, … spp (at most 64 a round), round k at the seed
/// `seed ^ k·0x9E3779B97F4A7C15` (round 0 the scene's own), their mean
/// weighted by spp, summed in f64.
fn global_frame_from_illum_renders(scene: &Path, dir: &Path, spp: u32) -> illum::image::Image {
    let seed = illum::scene::load_scene(scene).unwrap().render.seed;
    let (mut done, mut round) = (0u32, 0u64);
    let mut sum: Vec<[f64; 3]> = Vec::new();
    let (mut width, mut height) = (0, 0);
    while done < spp {
        let round_spp = if done == 0 { 1 } else { done.min(64) };
        let round_seed = seed ^ round.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let out = dir.join(format!("round-{round}.exr"));
        let (spp_arg, seed_arg) = (round_spp.to_string(), round_seed.to_string());
        let run = common::illum(&[
            "render",
            scene.to_str().unwrap(),
            "--mode",
            "global",
            "--spp",
            &spp_arg,
            "--seed",
            &seed_arg,
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let image = illum::image::read_exr(&out).unwrap();
        (width, height) = (image.width, image.height);
        sum.resize(image.pixels.len(), [0.0; 3]);
        for (s, p) in sum.iter_mut().zip(&image.pixels) {
            for c in 0..3 {
                s[c] += f64::from(round_spp) * f64::from(p[c]);
            }
        }
        done += round_spp;
        round += 1;
    }
    assert_eq!(done, spp, "a frame's spp is a sum of whole rounds");
    let n = f64::from(spp);
    let pixels = sum
        .iter()
        .map(|s| illum::scene::Rgb::new((s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32))
        .collect();
    illum::image::Image::from_pixels(width, height, pixels)
}

/// The indirect tab's image: `/indirect.png` is 503, saying so, while the
/// direct image of the edit renders (after the first global frame: at 256
/// spp the complete local image and the direct one take a while), then the
/// PNG of global − direct byte for byte, the global frame made of `illum
/// render`'s rounds at the spp its header names, the direct image `illum
/// compare`'s `direct.exr` (the scene's spp and seed); the inspector's
/// direct radiance is that file's, and its indirect radiance is its global
/// less its direct radiance, in f32.
#[test]
fn the_indirect_image_is_the_global_frame_less_illum_compares_direct_image() {
    let dir = common::temp_dir("view", "indirect");
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, SCENE.replace("spp = 2", "spp = 256")).unwrap();
    let options = ViewOptions {
        save_dir: dir.join("saved"),
        render: Vec::new(),
    };
    let server = serve(&scene, "127.0.0.1:0".parse().unwrap(), options).unwrap();
    let addr = server.addr();
    let still_rendering = "the direct image of this edit is still rendering";
    let (mut saw_still_rendering, start) = (false, Instant::now());
    let shown = loop {
        let r = get(addr, "/indirect.png");
        if r.status == 200 {
            break r;
        }
        assert_eq!(r.status, 503, "{}", String::from_utf8_lossy(&r.body));
        let message = r.json()["error"].as_str().unwrap().to_string();
        assert!(
            message == still_rendering || message == "not rendered yet",
            "{message}"
        );
        saw_still_rendering |= message == still_rendering;
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no indirect image"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    assert!(
        saw_still_rendering,
        "503 while the direct image renders, after the first global frame"
    );
    assert!(shown.body.starts_with(PNG_MAGIC));
    let header = frame_header(&shown);
    assert_eq!(header.len(), 4, "GLOBAL_ID GENERATION GLOBAL_SPP DIRECT_ID");
    assert_eq!(header[1], 0, "the first edit's");
    let state = get(addr, "/api/state").json();
    assert_eq!(state["direct"]["id"].as_u64(), Some(header[3]));
    assert_eq!(state["direct"]["spp"], 256);

    let compared = dir.join("compare");
    let run = common::illum(&[
        "compare",
        scene.to_str().unwrap(),
        "-o",
        compared.to_str().unwrap(),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let direct = illum::image::read_exr(&compared.join("direct.exr")).unwrap();
    let spp = header[2] as u32;
    let global = global_frame_from_illum_renders(&scene, &dir, spp);
    let indirect = global.sub(&direct);
    assert!(
        indirect.pixels.iter().any(|p| p.element_sum() > 0.05),
        "light between surfaces: the floor under the sphere"
    );
    let want = illum::view::encode_png(&indirect, 0.0, illum::image::Tonemap::Clamp).unwrap();
    assert!(
        shown.body == want,
        "the indirect image at {spp} spp differs from illum render's rounds less illum compare's direct.exr"
    );

    let (x, y) = (24, 30);
    let p = get(addr, &format!("/api/pixel?x={x}&y={y}")).json();
    assert_eq!(
        f32_bits(&p["direct"]["radiance"]),
        exr_pixel(&compared.join("direct.exr"), x, y)
    );
    let channels = |v: &Value| -> Vec<f32> {
        v["radiance"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_f64().unwrap() as f32)
            .collect()
    };
    let (g, d) = (channels(&p["global"]), channels(&p["direct"]));
    let want: Vec<u32> = g.iter().zip(&d).map(|(g, d)| (g - d).to_bits()).collect();
    assert_eq!(f32_bits(&p["indirect"]["radiance"]), want);
    assert_eq!(p["indirect"]["spp"], p["global"]["spp"]);
}

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The next state `/api/events` pushes (at most 60 s away).
async fn next_state(ws: &mut Socket) -> Value {
    use futures_util::StreamExt;
    use tokio_tungstenite::tungstenite::Message;
    loop {
        let message = tokio::time::timeout(Duration::from_secs(60), ws.next())
            .await
            .expect("a state within 60 s")
            .expect("the socket open")
            .expect("a message");
        if let Message::Text(text) = message {
            return serde_json::from_str(text.as_str()).unwrap();
        }
    }
}

/// Waits (at most 10 s) until the server has `n` events sockets open.
async fn wait_sockets(server: &ViewServer, n: usize, what: &str) {
    let start = Instant::now();
    while server.event_sockets() != n {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "{what}: {} sockets open, not {n}",
            server.event_sockets()
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// `GET /api/events` is a WebSocket that sends `/api/state`'s JSON at once,
/// then each new state: after an edit, states of the new generation, up to
/// its complete local frame, within a bounded wait, the generations never
/// going back. A socket its client closes, or drops, frees its task (the
/// server counts the open ones); a client sending a message over the limit
/// is closed; a plain GET of the route gets a 4xx; the server goes on.
#[test]
fn the_events_socket_pushes_each_new_state_and_ends_with_its_client() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let (server, _dir) = start("events");
    let addr = server.addr();
    let url = format!("ws://{addr}/api/events");
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        let first = next_state(&mut ws).await;
        let keys = |v: &Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
        assert_eq!(keys(&first), keys(&get(addr, "/api/state").json()));
        assert_eq!(first["generation"], 0);
        assert_eq!(server.event_sockets(), 1);

        let r = post(
            addr,
            "/api/edit",
            r#"{"lights": [{"index": 0, "intensity": [2, 9, 2]}]}"#,
        );
        assert_eq!(r.status, 200);
        let start = Instant::now();
        let mut generation = 0;
        loop {
            let state = next_state(&mut ws).await;
            let g = state["generation"].as_u64().unwrap();
            assert!(
                g >= generation,
                "the generation went back: {g} after {generation}"
            );
            generation = g;
            if local_generation(&state) == Some(1) {
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "no complete local frame of the edit pushed: {state}"
            );
        }

        // Closed by its client: the task ends.
        ws.close(None).await.unwrap();
        while let Ok(Some(Ok(_))) = tokio::time::timeout(Duration::from_secs(10), ws.next()).await {
        }
        wait_sockets(&server, 0, "after the client closed its socket").await;
        // Dropped without a close.
        let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        next_state(&mut ws).await;
        wait_sockets(&server, 1, "a second socket").await;
        drop(ws);
        wait_sockets(&server, 0, "after the client went").await;

        // A message over the limit closes the socket.
        let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        next_state(&mut ws).await;
        let big = "x".repeat(64 * 1024);
        let _ = ws.send(Message::text(big)).await;
        let start = Instant::now();
        loop {
            let next = tokio::time::timeout(Duration::from_secs(10), ws.next())
                .await
                .expect("the server closes the socket within 10 s");
            match next {
                Some(Ok(Message::Close(_))) | Some(Err(_)) | None => break,
                Some(Ok(_)) => {} // a state pushed meanwhile
            }
            assert!(start.elapsed() < Duration::from_secs(10), "still open");
        }
        wait_sockets(&server, 0, "after the oversized message").await;
    });

    let plain = get(addr, "/api/events");
    assert!(
        (400..500).contains(&plain.status),
        "a GET that is not a WebSocket upgrade: {}",
        plain.status
    );
    assert_eq!(get(addr, "/api/state").status, 200, "the server goes on");
}

/// The bounce ladder: max_depth 2 set on the page restarts the global side,
/// whose frame is then (PNG byte for byte) what `illum render --mode global`
/// makes of the saved scene at the frame's spp and the rounds' seeds; the
/// saved scene holds max_depth 2, and the first round alone is `illum render
/// --mode global --spp 1` of it.
#[test]
fn the_global_frame_at_max_depth_2_is_illum_renders_of_the_saved_scene() {
    let (server, dir) = start("ladder");
    let addr = server.addr();
    wait_for(addr, "the first global frame", |s| {
        s["global"]["generation"] == 0
    });
    let r = post(addr, "/api/edit", r#"{"max_depth": 2}"#);
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    wait_for(addr, "4 spp of the edit", |s| {
        s["global"]["generation"] == 1 && s["global"]["spp"].as_u64() >= Some(4)
    });
    assert_eq!(get(addr, "/api/scene").json()["max_depth"], 2);
    let saved = post(addr, "/api/save", "").json();
    let saved = PathBuf::from(saved["path"].as_str().unwrap());
    assert_eq!(
        illum::scene::load_scene(&saved).unwrap().render.max_depth,
        2
    );

    let shown = get(addr, "/global.png");
    assert_eq!(shown.status, 200);
    let header = frame_header(&shown);
    assert_eq!(header[1], 1, "the edit's frame");
    let spp = header[2] as u32;
    let want = global_frame_from_illum_renders(&saved, &dir, spp);
    let want = illum::view::encode_png(&want, 0.0, illum::image::Tonemap::Clamp).unwrap();
    assert!(
        shown.body == want,
        "the global frame at {spp} spp differs from illum render's rounds"
    );
    // Round 0 is `illum render --mode global --max-depth 2 --spp 1` itself.
    let one = dir.join("one.exr");
    let run = common::illum(&[
        "render",
        saved.to_str().unwrap(),
        "--mode",
        "global",
        "--max-depth",
        "2",
        "--spp",
        "1",
        "-o",
        one.to_str().unwrap(),
    ]);
    assert!(run.status.success());
    assert_eq!(
        common::image_bits(&illum::image::read_exr(&one).unwrap()),
        common::image_bits(&illum::image::read_exr(&dir.join("round-0.exr")).unwrap())
    );
    // The scene file's rule for max_depth: -1 is accepted (no limit), -2 not.
    let r = post(addr, "/api/edit", r#"{"max_depth": -2}"#);
    assert_eq!(r.status, 400);
    assert_eq!(
        r.json()["error"],
        "render.max_depth: must be -1 (no limit) or ≥ 1, got -2"
    );
    assert_eq!(post(addr, "/api/edit", r#"{"max_depth": -1}"#).status, 200);
    assert_eq!(get(addr, "/api/scene").json()["max_depth"], -1);
}

/// The tone curve of the image routes is `illum render --tonemap`'s: the
/// local PNG at each curve and an exposure is `illum render`'s byte for
/// byte; an unknown curve gets 400 naming `tonemap`.
#[test]
fn the_tone_curves_are_illum_renders() {
    let (server, dir) = start("tonemap");
    let addr = server.addr();
    wait_for(addr, "the local image", |s| local_generation(s) == Some(0));
    let mut shown = Vec::new();
    for curve in ["clamp", "reinhard", "aces"] {
        let r = get(addr, &format!("/local.png?exposure=1.5&tonemap={curve}"));
        assert_eq!(r.status, 200);
        let out = dir.join(format!("{curve}.png"));
        let run = common::illum(&[
            "render",
            dir.join("scene.toml").to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--exposure",
            "1.5",
            "--tonemap",
            curve,
        ]);
        assert!(run.status.success());
        assert!(
            std::fs::read(&out).unwrap() == r.body,
            "{curve}: the page's PNG differs from illum render's"
        );
        shown.push(r.body);
    }
    assert!(
        shown[0] != shown[1] && shown[1] != shown[2],
        "the curves differ"
    );
    let r = get(addr, "/local.png?tonemap=filmic");
    assert_eq!(r.status, 400);
    assert_eq!(r.json()["field"], "tonemap");
    assert_eq!(
        r.json()["error"],
        "tonemap: unknown tone curve \"filmic\"; expected clamp, reinhard or aces"
    );
}

/// The relative-error map is, pixel by pixel, viridis of the error the
/// inspector gives there (the same local and global frames: their ids and
/// spp in the answers), on [0, 1]; the colour bar runs the same map over
/// the same range, 0 at the left, 100 % at the right.
#[test]
fn the_error_map_and_its_colour_bar_share_the_colour_map_and_range() {
    let (server, _dir) = start("error-map");
    let addr = server.addr();
    wait_for(addr, "the complete local image and a global frame", |s| {
        local_generation(s) == Some(0) && s["global"]["generation"] == 0
    });
    let pixels = [(0u32, 0u32), (30, 25), (24, 10), (47, 35), (5, 30)];
    let start = Instant::now();
    let checked = loop {
        let map = get(addr, "/error.png");
        assert_eq!(map.status, 200);
        let header = frame_header(&map);
        let state = get(addr, "/api/state").json();
        let answers: Vec<Value> = pixels
            .iter()
            .map(|(x, y)| get(addr, &format!("/api/pixel?x={x}&y={y}")).json())
            .collect();
        let after = get(addr, "/api/state").json();
        // The same frames throughout: retry if the global side moved on.
        let same = state["global"]["id"].as_u64() == Some(header[0])
            && after["global"]["id"] == state["global"]["id"]
            && state["local"]["id"].as_u64() == Some(header[3])
            && after["local"]["id"] == state["local"]["id"];
        if same {
            break (map, answers);
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the frames never held still"
        );
    };
    let (map, answers) = checked;
    let map = image::load_from_memory(&map.body).unwrap().to_rgb8();
    assert_eq!(map.dimensions(), (48, 36));
    let mut seen = Vec::new();
    for ((x, y), a) in pixels.iter().zip(&answers) {
        let e = a["relative_error"].as_f64().unwrap() as f32;
        assert_eq!(
            map.get_pixel(*x, *y).0,
            illum::canvas::viridis(e),
            "at ({x}, {y}), error {e}"
        );
        seen.push(e);
    }
    assert!(
        seen.iter().any(|e| *e > 0.0 && *e < 1.0),
        "some pixel between the ends: {seen:?}"
    );

    let bar = get(addr, "/colour-bar.png");
    assert_eq!(bar.status, 200);
    let bar = image::load_from_memory(&bar.body).unwrap().to_rgb8();
    assert_eq!(bar.width(), illum::view::COLOUR_BAR_WIDTH);
    let last = bar.width() - 1;
    for x in 0..bar.width() {
        let e = x as f32 / last as f32;
        assert_eq!(
            bar.get_pixel(x, bar.height() / 2).0,
            illum::canvas::viridis(e),
            "column {x}"
        );
    }
    // Its ends are the map's 0 and its ≥ 100 %.
    assert_eq!(bar.get_pixel(0, 0).0, illum::canvas::viridis(0.0));
    assert_eq!(bar.get_pixel(last, 0).0, illum::canvas::viridis(1.0));
    assert_eq!(illum::canvas::viridis(1.0), illum::canvas::viridis(3.0));
}

/// Edits of lights, materials (an emitter's emission included) and render
/// settings reuse the BVH built for the first scene: after each edit's
/// renders, the view has built one.
#[test]
fn edits_of_lights_materials_and_settings_reuse_the_bvh() {
    let (server, _dir) = start("bvh");
    let addr = server.addr();
    let done = |generation: u64| {
        move |s: &Value| {
            local_generation(s) == Some(generation) && s["figures"]["generation"] == generation
        }
    };
    wait_for(addr, "the first scene's figures", done(0));
    for (generation, edit) in [
        (
            1,
            r#"{"lights": [{"index": 0, "position": [-1, 2, 1], "intensity": [2, 4, 8]}]}"#,
        ),
        (
            2,
            r#"{"materials": [{"name": "lamp", "emission": [9, 1, 1]}, {"name": "shiny", "kd": [0.1, 0.1, 0.6]}]}"#,
        ),
        (
            3,
            r#"{"shading": "flat", "shadows": false, "max_depth": 3}"#,
        ),
    ] {
        let r = post(addr, "/api/edit", edit);
        assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
        let state = wait_for(addr, "the edit's figures", done(generation));
        assert_eq!(state["geometry_builds"], 1, "after edit {generation}");
    }
}

/// The lecture's scene (an ambient, a point, a spot and a directional light;
/// three preset materials and one plain; model "classic"), copied into a
/// fresh folder and served at 48×36, 1 spp.
fn start_lecture(name: &str) -> (ViewServer, PathBuf) {
    let dir = common::temp_dir("view", name);
    let scene = dir.join("lecture.toml");
    std::fs::write(&scene, lecture_text()).unwrap();
    let options = ViewOptions {
        save_dir: dir.join("saved"),
        render: vec![("width", 48), ("height", 36), ("spp", 1)],
    };
    let server = serve(&scene, "127.0.0.1:0".parse().unwrap(), options).unwrap();
    (server, dir)
}

fn lecture_text() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/lecture.toml"))
        .unwrap()
}

/// Saves the scene and renders the saved file with `illum render`: its PNG.
fn render_saved(addr: SocketAddr, dir: &Path, generation: u64) -> Vec<u8> {
    let saved = post(addr, "/api/save", "");
    assert_eq!(
        saved.status,
        200,
        "{}",
        String::from_utf8_lossy(&saved.body)
    );
    let saved = saved.json();
    assert_eq!(saved["generation"], generation);
    let out = dir.join(format!("rendered-{generation}.png"));
    let run = common::illum(&[
        "render",
        saved["path"].as_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    std::fs::read(&out).unwrap()
}

/// Each new control (a spot's cutoff and exponent, the attenuation of a
/// point and of a spot light, the ambient Ia, a material's ka and preset,
/// the model) changes the local image, and the image is what `illum render`
/// makes of the saved scene, byte for byte.
#[test]
fn each_new_control_renders_what_illum_render_makes_of_the_saved_scene() {
    let (server, dir) = start_lecture("new-controls");
    let addr = server.addr();
    let c = get(addr, "/api/scene").json();
    assert_eq!(c["model"], "classic");
    assert_eq!(
        (&c["lights"][0]["kind"], &c["lights"][0]["intensity"]),
        (&Value::from("ambient"), &serde_json::json!([0.2, 0.2, 0.2]))
    );
    assert_eq!(c["lights"][0]["cutoff"], Value::Null);
    assert_eq!(
        c["lights"][1]["attenuation"],
        serde_json::json!([0.0, 0.0, 1.0])
    );
    assert_eq!(c["lights"][1]["cutoff"], Value::Null);
    assert_eq!(
        (
            c["lights"][2]["cutoff"].as_f64(),
            c["lights"][2]["exponent"].as_f64()
        ),
        (Some(18.0), Some(5.0))
    );
    assert_eq!(material(&c, "brass")["preset"], "brass");
    assert_eq!(material(&c, "brass")["ka_is_kd"], false);
    assert_eq!(material(&c, "floor")["preset"], Value::Null);
    assert_eq!(material(&c, "floor")["ka_is_kd"], true);
    assert!(
        c["presets"]
            .as_array()
            .unwrap()
            .contains(&Value::from("gold"))
    );

    let mut generation = 0;
    wait_for(addr, "the first local image", |s| {
        local_generation(s) == Some(0)
    });
    let mut previous = get(addr, "/local.png").body;
    for edit in [
        r#"{"lights": [{"index": 2, "cutoff": 30}]}"#,
        r#"{"lights": [{"index": 2, "exponent": 40}]}"#,
        r#"{"lights": [{"index": 2, "attenuation": [0.2, 0, 0.5]}]}"#,
        r#"{"lights": [{"index": 1, "attenuation": [1, 0.5, 0]}]}"#,
        r#"{"lights": [{"index": 0, "intensity": [0.6, 0.1, 0.1]}]}"#,
        r#"{"materials": [{"name": "floor", "ka": [0, 0.8, 0]}]}"#,
        r#"{"materials": [{"name": "brass", "preset": "jade"}]}"#,
        r#"{"model": "physical"}"#,
    ] {
        let r = post(addr, "/api/edit", edit);
        assert_eq!(
            r.status,
            200,
            "{edit}: {}",
            String::from_utf8_lossy(&r.body)
        );
        generation = r.json()["generation"].as_u64().unwrap();
        wait_for(addr, "the edited local image", |s| {
            local_generation(s) == Some(generation)
        });
        let local = get(addr, "/local.png").body;
        assert!(local.starts_with(PNG_MAGIC));
        assert_ne!(local, previous, "{edit} changes the image");
        assert!(
            render_saved(addr, &dir, generation) == local,
            "after {edit}, illum render of the saved scene differs from the page's local PNG"
        );
        previous = local;
    }
    assert_eq!(generation, 8);
    let c = get(addr, "/api/scene").json();
    assert_eq!(c["model"], "physical");
    assert_eq!(c["lights"][2]["cutoff"], 30.0);
    assert_eq!(material(&c, "brass")["preset"], "jade");
}

/// An out-of-range cone, attenuation, preset or model gets the message the
/// scene file with that value gets, naming the field; the scene is kept.
#[test]
fn a_bad_cone_attenuation_preset_or_model_gets_the_scene_files_message() {
    let (server, _dir) = start_lecture("new-controls-invalid");
    let addr = server.addr();
    let text = lecture_text();
    for (edit, from, to, field) in [
        (
            r#"{"lights": [{"index": 2, "cutoff": 181}]}"#,
            "cutoff = 18\n",
            "cutoff = 181\n",
            "lights[2].cutoff",
        ),
        (
            r#"{"lights": [{"index": 2, "exponent": -1}]}"#,
            "exponent = 5\n",
            "exponent = -1\n",
            "lights[2].exponent",
        ),
        (
            r#"{"lights": [{"index": 1, "attenuation": [0, 0, 0]}]}"#,
            "intensity = [12, 12, 12]\n",
            "intensity = [12, 12, 12]\nattenuation = [0, 0, 0]\n",
            "lights[1].attenuation",
        ),
        (
            r#"{"lights": [{"index": 1, "cutoff": 30}]}"#,
            "intensity = [12, 12, 12]\n",
            "intensity = [12, 12, 12]\ncutoff = 30\n",
            "lights[1].cutoff",
        ),
        (
            r#"{"materials": [{"name": "brass", "preset": "unobtainium"}]}"#,
            "preset = \"brass\"",
            "preset = \"unobtainium\"",
            "materials.brass.preset",
        ),
        (
            r#"{"model": "foo"}"#,
            "model = \"classic\"",
            "model = \"foo\"",
            "model",
        ),
    ] {
        assert!(text.contains(from));
        let file = illum::scene::parse_scene(&text.replacen(from, to, 1), Path::new("x.toml"))
            .unwrap_err();
        let r = post(addr, "/api/edit", edit);
        assert_eq!(r.status, 400, "{edit}");
        let j = r.json();
        assert_eq!(file.field, field);
        assert_eq!(j["field"], field, "{edit}: {j}");
        assert_eq!(j["message"], file.message.as_str(), "{edit}");
    }
    assert_eq!(get(addr, "/api/state").json()["generation"], 0);
    let c = get(addr, "/api/scene").json();
    assert_eq!(
        (&c["model"], &c["lights"][2]["cutoff"]),
        (&Value::from("classic"), &Value::from(18.0))
    );
    assert_eq!(material(&c, "brass")["preset"], "brass");
}

/// The last controls: a spot's beam width (and "none", no ramp again), a
/// light's separate I_d and I_s (the classic model's), a preset chosen and
/// then "none" (the file's own coefficients back): each changes the local
/// image, which is what `illum render` makes of the saved scene, byte for
/// byte; /api/scene gives the values back.
#[test]
fn beam_width_light_colours_and_no_preset_render_what_illum_render_makes_of_the_saved_scene() {
    let (server, dir) = start_lecture("last-controls");
    let addr = server.addr();
    let c = get(addr, "/api/scene").json();
    assert_eq!(c["lights"][2]["beam_width"], Value::Null);
    assert_eq!(c["lights"][1]["diffuse"], Value::Null);
    wait_for(addr, "the first local image", |s| {
        local_generation(s) == Some(0)
    });
    let mut previous = get(addr, "/local.png").body;
    for edit in [
        r#"{"lights": [{"index": 2, "beam_width": 6}]}"#,
        r#"{"lights": [{"index": 2, "beam_width": "none"}]}"#,
        r#"{"lights": [{"index": 1, "diffuse": [12, 2, 2]}]}"#,
        r#"{"lights": [{"index": 1, "specular": [0, 0, 30]}]}"#,
        r#"{"materials": [{"name": "floor", "preset": "gold"}]}"#,
        r#"{"materials": [{"name": "floor", "preset": "none"}]}"#,
    ] {
        let r = post(addr, "/api/edit", edit);
        assert_eq!(
            r.status,
            200,
            "{edit}: {}",
            String::from_utf8_lossy(&r.body)
        );
        let generation = r.json()["generation"].as_u64().unwrap();
        wait_for(addr, "the edited local image", |s| {
            local_generation(s) == Some(generation)
        });
        let local = get(addr, "/local.png").body;
        assert_ne!(local, previous, "{edit} changes the image");
        assert!(
            render_saved(addr, &dir, generation) == local,
            "after {edit}, illum render of the saved scene differs from the page's local PNG"
        );
        previous = local;
    }
    let c = get(addr, "/api/scene").json();
    assert_eq!(c["lights"][2]["beam_width"], Value::Null);
    assert_eq!(
        c["lights"][1]["diffuse"],
        serde_json::json!([12.0, 2.0, 2.0])
    );
    assert_eq!(
        c["lights"][1]["specular"],
        serde_json::json!([0.0, 0.0, 30.0])
    );
    let floor = material(&c, "floor");
    assert_eq!(floor["preset"], Value::Null);
    assert_eq!(floor["kd"], serde_json::json!([0.35, 0.35, 0.35]));
    assert_eq!(floor["ka_is_kd"], true, "the file's floor has no ka");
}

/// A beam width beyond the cutoff, a negative I_d, a beam width on a point
/// light: the scene file's message, naming the field; the scene is kept.
#[test]
fn a_bad_beam_width_or_light_colour_gets_the_scene_files_message() {
    let (server, _dir) = start_lecture("last-controls-invalid");
    let addr = server.addr();
    let text = lecture_text();
    for (edit, from, to, field) in [
        (
            r#"{"lights": [{"index": 2, "beam_width": 25}]}"#,
            "exponent = 5\n",
            "exponent = 5\nbeam_width = 25\n",
            "lights[2].beam_width",
        ),
        (
            r#"{"lights": [{"index": 1, "diffuse": [1, -1, 0]}]}"#,
            "intensity = [12, 12, 12]\n",
            "intensity = [12, 12, 12]\ndiffuse = [1, -1, 0]\n",
            "lights[1].diffuse",
        ),
        (
            r#"{"lights": [{"index": 1, "beam_width": 5}]}"#,
            "intensity = [12, 12, 12]\n",
            "intensity = [12, 12, 12]\nbeam_width = 5\n",
            "lights[1].beam_width",
        ),
    ] {
        assert!(text.contains(from));
        let file = illum::scene::parse_scene(&text.replacen(from, to, 1), Path::new("x.toml"))
            .unwrap_err();
        let r = post(addr, "/api/edit", edit);
        assert_eq!(r.status, 400, "{edit}");
        let j = r.json();
        assert_eq!(file.field, field);
        assert_eq!(j["field"], field, "{edit}: {j}");
        assert_eq!(j["message"], file.message.as_str(), "{edit}");
    }
    assert_eq!(get(addr, "/api/state").json()["generation"], 0);
    let c = get(addr, "/api/scene").json();
    assert_eq!(c["lights"][2]["beam_width"], Value::Null);
    assert_eq!(c["lights"][1]["diffuse"], Value::Null);
}

/// A room of two MTL materials (a floor of `Tile`, a back wall of `Wood`),
/// with no `material` on the mesh, so that the page edits its MTL
/// materials.
const ROOM: &str = "tests/scenes/room.toml";

/// An edit of a mesh's MTL material changes the local image, which is what
/// `illum render` makes of the saved scene byte for byte: the saved scene
/// points at a copy of the OBJ in the save folder, beside it the MTL with
/// the edited material's values; the original MTL is untouched, and the
/// controls list the MTL materials with their values.
#[test]
fn an_mtl_material_edit_renders_what_illum_render_makes_of_the_saved_scene() {
    let dir = common::temp_dir("view", "mtl");
    let read = |p: &str| std::fs::read_to_string(p).unwrap();
    let (room_obj, room_mtl) = (read("tests/scenes/room.obj"), read("tests/scenes/room.mtl"));
    let options = ViewOptions {
        save_dir: dir.join("saved"),
        render: Vec::new(),
    };
    let server = serve(Path::new(ROOM), "127.0.0.1:0".parse().unwrap(), options).unwrap();
    let addr = server.addr();
    let controls = get(addr, "/api/scene").json();
    let mtl = controls["mtl_materials"].as_array().unwrap();
    let names: Vec<&str> = mtl.iter().map(|m| m["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["room.mtl:Tile", "room.mtl:Wood"]);
    assert_eq!(mtl[0]["kd"], serde_json::json!([0.3, 0.3, 0.3]));
    assert_eq!(mtl[0]["shininess"], 20.0);
    assert_eq!(mtl[1]["ka"], serde_json::json!([0.5, 0.3, 0.1]));
    wait_for(addr, "the first local image", |s| {
        local_generation(s) == Some(0)
    });
    let before = get(addr, "/local.png").body;

    let edit = post(
        addr,
        "/api/edit",
        r#"{"mtl_materials": [{"name": "room.mtl:Wood", "kd": [0.1, 0.6, 0.2], "ks": 0.3, "shininess": 7}]}"#,
    );
    assert_eq!(edit.status, 200, "{}", String::from_utf8_lossy(&edit.body));
    let generation = edit.json()["generation"].as_u64().unwrap();
    wait_for(addr, "the edited local image", |s| {
        local_generation(s) == Some(generation)
    });
    let after = get(addr, "/local.png").body;
    assert!(after.starts_with(PNG_MAGIC));
    assert_ne!(after, before, "the edit changes the image");
    let wood = &get(addr, "/api/scene").json()["mtl_materials"][1];
    assert_eq!(wood["kd"], serde_json::json!([0.1, 0.6, 0.2]));
    assert_eq!(wood["ka"], serde_json::json!([0.5, 0.3, 0.1]));

    let rendered = render_saved(addr, &dir, generation);
    assert!(
        rendered == after,
        "illum render of the saved scene differs from the page's local PNG"
    );
    let copy = dir.join("saved/room-view-meshes/0");
    let saved = std::fs::read_to_string(dir.join("saved/room-view.toml")).unwrap();
    assert!(
        saved.contains(&*copy.join("room.obj").to_string_lossy()),
        "{saved}"
    );
    assert_eq!(
        std::fs::read_to_string(copy.join("room.obj")).unwrap(),
        room_obj
    );
    let mtl = std::fs::read_to_string(copy.join("room.mtl")).unwrap();
    assert!(
        mtl.contains(
            "newmtl Wood\nKa 0.5 0.3 0.1\nKd 0.1 0.6 0.2\nKs 0.3 0.3 0.3\nKe 0 0 0\nNs 7\n"
        ),
        "{mtl}"
    );
    assert_eq!(
        read("tests/scenes/room.mtl"),
        room_mtl,
        "the original MTL is untouched"
    );

    // A value the MTL rule refuses gets its message, and the server goes on.
    let bad = post(
        addr,
        "/api/edit",
        r#"{"mtl_materials": [{"name": "room.mtl:Tile", "emission": [0, "nan", 0]}]}"#,
    );
    assert_eq!(bad.status, 400);
    assert_eq!(
        bad.json()["error"],
        "mtl_materials.room.mtl:Tile.emission: must be finite and ≥ 0 (the MTL file's rule for Ke)"
    );
    assert_eq!(get(addr, "/api/state").status, 200);
}

/// Save writes the comparison as `illum compare` does, into the save
/// folder: every file `illum compare` writes but the ladder's; its local
/// side (local, direct and the terms) byte for byte `illum compare`'s of the
/// saved scene at the page's exposure; its global image the page's frame,
/// `illum render`'s rounds at the spp the answer names, said in the
/// report's notes.
#[test]
fn save_writes_the_comparison_as_illum_compare_does() {
    let (server, dir) = start("comparison");
    let addr = server.addr();
    wait_for(addr, "a global frame and the complete local image", |s| {
        local_generation(s) == Some(0) && s["global"]["generation"] == 0
    });
    let saved = post(addr, "/api/save", "").json();
    let scene = PathBuf::from(saved["path"].as_str().unwrap());
    let reply = post(
        addr,
        "/api/save-comparison?exposure=0.5&tonemap=reinhard",
        "",
    );
    assert_eq!(
        reply.status,
        200,
        "{}",
        String::from_utf8_lossy(&reply.body)
    );
    let reply = reply.json();
    let folder = PathBuf::from(reply["path"].as_str().unwrap());
    assert_eq!(folder, dir.join("saved").join("scene-view-compare"));
    let spp = reply["global_spp"].as_u64().unwrap() as u32;
    assert!(spp >= 1);

    let theirs = dir.join("illum-compare");
    let run = common::illum(&[
        "compare",
        scene.to_str().unwrap(),
        "-o",
        theirs.to_str().unwrap(),
        "--exposure",
        "0.5",
        "--tonemap",
        "reinhard",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    for file in [
        "local.exr",
        "local.png",
        "direct.exr",
        "emission.exr",
        "ambient.exr",
        "diffuse.exr",
        "specular.exr",
        "visibility.exr",
    ] {
        let ours = std::fs::read(folder.join(file)).unwrap();
        assert!(
            ours == std::fs::read(theirs.join(file)).unwrap(),
            "{file} differs from illum compare's"
        );
    }
    for file in [
        "global.png",
        "indirect.exr",
        "error.png",
        "compare.png",
        "report.html",
    ] {
        assert!(folder.join(file).is_file(), "{file} is written");
    }
    let global = illum::image::read_exr(&folder.join("global.exr")).unwrap();
    let want = global_frame_from_illum_renders(&scene, &dir, spp);
    assert!(
        global.pixels == want.pixels,
        "global.exr is the page's frame at {spp} spp"
    );
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("report.json")).unwrap())
            .unwrap();
    assert_eq!(report["exposure"], 0.5);
    let notes = report["notes"].to_string();
    assert!(
        notes.contains(&format!("illum view's frame of edit 0: {spp} spp")),
        "{notes}"
    );

    // Requests at once: one comparison at a time, the others refused, not
    // queued; the next one after them is written.
    let answers: Vec<Reply> = std::thread::scope(|scope| {
        let asks: Vec<_> = (0..4)
            .map(|_| scope.spawn(|| post(addr, "/api/save-comparison", "")))
            .collect();
        asks.into_iter().map(|a| a.join().unwrap()).collect()
    });
    assert!(answers.iter().any(|a| a.status == 200));
    for a in answers.iter().filter(|a| a.status != 200) {
        assert_eq!(a.status, 409);
        assert_eq!(
            a.json()["error"],
            "a comparison is being written: wait for it"
        );
    }
    assert_eq!(post(addr, "/api/save-comparison", "").status, 200);
}

/// The live numbers are `illum compare`'s of the frames shown: once the
/// global side is done (its frame stays), Ia* and its standard error in
/// `/api/state`'s figures equal, to the last bit, those of the report that
/// Save's comparison of the same frame writes; the global noise is the
/// frame's RMSE from its variance, small beside its mean radiance.
#[test]
fn the_live_ia_star_is_the_saved_comparisons() {
    let (server, _dir) = start("figures");
    let addr = server.addr();
    let state = wait_for(
        addr,
        "the global side done, with the direct image's figures",
        |s| {
            s["global"]["complete"] == true
                && local_generation(s) == Some(0)
                && !s["figures"]["best_fit_ambient"].is_null()
        },
    );
    let figures = &state["figures"];
    let reply = post(addr, "/api/save-comparison", "");
    assert_eq!(
        reply.status,
        200,
        "{}",
        String::from_utf8_lossy(&reply.body)
    );
    let reply = reply.json();
    assert_eq!(reply["global_spp"], figures["global_spp"]);
    let folder = PathBuf::from(reply["path"].as_str().unwrap());
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("report.json")).unwrap())
            .unwrap();
    for key in ["best_fit_ambient", "best_fit_ambient_standard_error"] {
        assert_eq!(figures[key], report[key], "{key}");
    }
    let se = figures["best_fit_ambient_standard_error"][0]
        .as_f64()
        .unwrap();
    assert!(se > 0.0 && se.is_finite(), "{figures}");
    let noise = figures["global_noise_rmse"].as_f64().unwrap();
    let mean = figures["global_mean_radiance"][0].as_f64().unwrap();
    assert!(
        noise > 0.0 && noise < 0.1 * mean,
        "noise {noise} at mean {mean}"
    );
}

/// Moving an area light: the controls list the emitting objects with their
/// place; an edit of one moves it (a `translate` in the test scene, the
/// `matrix`'s last column in the Cornell box), rebuilds the BVH (and only
/// then), and the local PNG is `illum render`'s of the saved scene byte for
/// byte; a bad place gets the scene file's message.
#[test]
fn moving_an_area_light_rebuilds_the_bvh_and_renders_what_illum_render_makes() {
    let (server, dir) = start("move");
    let addr = server.addr();
    let controls = get(addr, "/api/scene").json();
    assert_eq!(
        controls["area_lights"],
        serde_json::json!([{"index": 2, "name": "objects[2]", "field": "position", "position": [-1.0, 2.0, 0.0]}])
    );
    wait_for(addr, "the first local image", |s| {
        local_generation(s) == Some(0)
    });
    let before = get(addr, "/local.png").body;
    let r = post(
        addr,
        "/api/edit",
        r#"{"objects": [{"index": 2, "position": [0.5, 1.8, 0.5]}]}"#,
    );
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let generation = r.json()["generation"].as_u64().unwrap();
    let state = wait_for(addr, "the moved light's image", |s| {
        local_generation(s) == Some(generation)
    });
    assert_eq!(state["geometry_builds"], 2, "the move rebuilt the BVH once");
    let after = get(addr, "/local.png").body;
    assert_ne!(after, before, "the move changes the image");
    let moved = &get(addr, "/api/scene").json()["area_lights"][0];
    assert_eq!(moved["position"], serde_json::json!([0.5, 1.8, 0.5]));
    assert!(render_saved(addr, &dir, generation) == after);

    let refused = |body: &str| {
        let r = post(addr, "/api/edit", body);
        assert_eq!(r.status, 400);
        r.json()["error"].as_str().unwrap().to_string()
    };
    assert_eq!(
        refused(r#"{"objects": [{"index": 9, "position": [0, 0, 0]}]}"#),
        "objects[9]: no such object (the scene has 3)"
    );
    let bad = refused(r#"{"objects": [{"index": 2, "position": [0, "nan", 0]}]}"#);
    assert!(bad.starts_with("objects[2].transform.translate"), "{bad}");
    assert_eq!(get(addr, "/api/state").json()["generation"], generation);
}

/// The Cornell box's lamp, placed by a `matrix`: moving it sets the matrix's
/// last column, and the saved scene renders the page's image.
#[test]
fn moving_the_cornell_lamp_sets_its_matrix() {
    let dir = common::temp_dir("view", "cornell-lamp");
    let options = ViewOptions {
        save_dir: dir.join("saved"),
        render: vec![("width", 32), ("height", 32), ("spp", 1)],
    };
    let server = serve(
        Path::new("scenes/cornell.toml"),
        "127.0.0.1:0".parse().unwrap(),
        options,
    )
    .unwrap();
    let addr = server.addr();
    let lamp = get(addr, "/api/scene").json()["area_lights"][0].clone();
    assert_eq!(lamp["name"], "light");
    assert_eq!(lamp["position"], serde_json::json!([0.0, 0.99, 0.01]));
    let index = lamp["index"].as_u64().unwrap();
    wait_for(addr, "the first local image", |s| {
        local_generation(s) == Some(0)
    });
    let body = format!(r#"{{"objects": [{{"index": {index}, "position": [0.3, 0.95, -0.2]}}]}}"#);
    let generation = post(addr, "/api/edit", &body).json()["generation"]
        .as_u64()
        .unwrap();
    wait_for(addr, "the moved lamp", |s| {
        local_generation(s) == Some(generation)
    });
    let local = get(addr, "/local.png").body;
    assert!(render_saved(addr, &dir, generation) == local);
    let saved = illum::scene::load_scene(&dir.join("saved/cornell-view.toml")).unwrap();
    let moved = &saved.objects[index as usize];
    assert_eq!(moved.to_world.w_axis.to_array(), [0.3, 0.95, -0.2, 1.0]);
    assert_eq!(
        moved.to_world.x_axis.to_array(),
        [0.23, 0.0, 0.0, 0.0],
        "the rest kept"
    );
}
