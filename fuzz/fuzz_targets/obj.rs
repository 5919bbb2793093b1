//! The OBJ path (`mesh::load_obj` through `World::build`) on arbitrary bytes:
//! the input up to a line `#MTL` is the OBJ, the rest its MTL file `m.mtl`;
//! the mesh is loaded with its MTL materials, built and rendered 4×4.

#![no_main]

#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

fn folder() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("illum-fuzz-obj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    })
}

const SCENE: &str = r#"
[camera]
eye = [0.3, 0.4, 3]
target = [0, 0, 0]
[[objects]]
shape = "mesh"
file = "fuzz.obj"
[[lights]]
type = "point"
position = [1, 2, 3]
intensity = 10
"#;

fuzz_target!(|data: &[u8]| {
    let split = data.windows(6).position(|w| w == b"\n#MTL\n");
    let (obj, mtl) = match split {
        Some(i) => (&data[..i + 1], &data[i + 6..]),
        None => (data, &[][..]),
    };
    let dir = folder();
    std::fs::write(dir.join("fuzz.obj"), obj).unwrap();
    std::fs::write(dir.join("m.mtl"), mtl).unwrap();
    let scene = illum::scene::parse_scene(SCENE, &dir.join("fuzz.toml")).expect("the fixed scene parses");
    common::build_and_render(scene);
});
