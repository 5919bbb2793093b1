//! `illum export-mitsuba` from the command line: what it writes, and the
//! message and exit code when a scene has a feature Mitsuba cannot express.

use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn out_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("illum-export-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn export(scene: &str, dir: &PathBuf, global_mode: bool) -> std::process::Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_illum"));
    cmd.arg("export-mitsuba")
        .arg(root().join(scene))
        .arg("-o")
        .arg(dir);
    if global_mode {
        cmd.arg("--global-mode");
    }
    cmd.output().expect("illum runs")
}

#[test]
fn cornell_exports_with_its_settings() {
    let dir = out_dir("cornell");
    let out = export("scenes/cornell.toml", &dir, false);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("scene.xml"));
    let xml = std::fs::read_to_string(dir.join("scene.xml")).unwrap();
    for needle in [
        r#"<default name="max_depth" value="8"/>"#,
        r#"<default name="spp" value="64"/>"#,
        r#"<float name="fov" value="39.3077"/>"#,
        r#"<string name="fov_axis" value="smaller"/>"#,
        r#"<emitter type="area"><rgb name="radiance" value="18.387, 13.9873, 6.75357"/></emitter>"#,
    ] {
        assert!(xml.contains(needle), "`{needle}` not in:\n{xml}");
    }
    assert_eq!(xml.matches(r#"<shape type="rectangle">"#).count(), 6);
    assert_eq!(xml.matches(r#"<shape type="cube">"#).count(), 2);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_classic_scene_with_ambient_light_is_refused_by_name_unless_global_mode() {
    let dir = out_dir("lecture");
    let out = export("scenes/lecture.toml", &dir, false);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    for needle in [
        "cannot export to Mitsuba 3",
        "model = \"classic\"",
        "lights[0]: ambient light",
        "--global-mode",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    assert!(!dir.join("scene.xml").exists());
    let out = export("scenes/lecture.toml", &dir, true);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let xml = std::fs::read_to_string(dir.join("scene.xml")).unwrap();
    assert!(
        xml.contains("illum_phong") && xml.contains("illum_spot"),
        "{xml}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn attenuation_is_refused_even_in_global_mode() {
    let dir = out_dir("attenuation");
    let out = export("scenes/attenuation.toml", &dir, true);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("attenuation [1.0, 0.0, 0.0]") && err.contains("1/d²"),
        "{err}"
    );
}
