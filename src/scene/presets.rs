//! Built-in materials, used by `preset = "NAME"` in a `[materials.*]` table
//! (`../shared/SCENE_FORMAT.md`; MODEL.md, Materials: "Built-in presets include
//! the lecture's table (black plastic, brass, polished silver) and the other
//! classic OpenGL materials ... as published with the same units").
//!
//! Two tables:
//!
//! * the lecture's ("Một số hệ số cho chất liệu thực tế", the last slide of
//!   `../shared/seed/chuong-4-chieu-sang.md`): black plastic, brass and
//!   polished silver, with the exponent α as the lecture gives it;
//! * the classic OpenGL material set as published in "OpenGL/VRML Materials"
//!   (F. Devernay, numbers from SGI's `teapots.c` demo by Mark J. Kilgard,
//!   1994). That table gives the shininess as a fraction of 128 ("Multiply the
//!   shininess by 128!"); here it is multiplied by 128 so that every preset is
//!   in the lecture's unit, the exponent α (brass: 0.21794872 × 128 = 27.8974,
//!   which is the lecture's value).
//!
//! Where both tables define a name (brass, black plastic) the lecture's numbers
//! win. Every preset has ka, kd, ks and α; the emission is 0.
//!
//! Names are snake_case (`black_plastic`); [`preset`] also accepts spaces and
//! hyphens in place of underscores and any letter case ("Black Plastic",
//! "polished-silver").

use super::Material;
use glam::Vec3;

/// Every name [`preset`] knows, in snake_case.
pub const PRESET_NAMES: &[&str] = &[
    "emerald",
    "jade",
    "obsidian",
    "pearl",
    "ruby",
    "turquoise",
    "brass",
    "bronze",
    "chrome",
    "copper",
    "gold",
    "silver",
    "polished_silver",
    "black_plastic",
    "cyan_plastic",
    "green_plastic",
    "red_plastic",
    "white_plastic",
    "yellow_plastic",
    "black_rubber",
    "cyan_rubber",
    "green_rubber",
    "red_rubber",
    "white_rubber",
    "yellow_rubber",
];

/// One row of a published table: ka, kd, ks and a shininess in the table's
/// own unit.
struct Row {
    name: &'static str,
    ka: [f32; 3],
    kd: [f32; 3],
    ks: [f32; 3],
    shininess: f32,
}

const fn row(name: &'static str, ka: [f32; 3], kd: [f32; 3], ks: [f32; 3], shininess: f32) -> Row {
    Row {
        name,
        ka,
        kd,
        ks,
        shininess,
    }
}

/// The lecture's table, shininess = the exponent α.
const LECTURE: &[Row] = &[
    row("black_plastic", [0.0; 3], [0.01; 3], [0.5; 3], 32.0),
    row(
        "brass",
        [0.329412, 0.223529, 0.027451],
        [0.780392, 0.568627, 0.113725],
        [0.992157, 0.941176, 0.807843],
        27.8974,
    ),
    row(
        "polished_silver",
        [0.23125; 3],
        [0.2775; 3],
        [0.773911; 3],
        89.6,
    ),
];

/// "OpenGL/VRML Materials" (Devernay), shininess as published: a fraction of 128.
// The published digits, even where f32 holds fewer.
#[allow(clippy::excessive_precision)]
const OPENGL: &[Row] = &[
    row(
        "emerald",
        [0.0215, 0.1745, 0.0215],
        [0.07568, 0.61424, 0.07568],
        [0.633, 0.727811, 0.633],
        0.6,
    ),
    row(
        "jade",
        [0.135, 0.2225, 0.1575],
        [0.54, 0.89, 0.63],
        [0.316228, 0.316228, 0.316228],
        0.1,
    ),
    row(
        "obsidian",
        [0.05375, 0.05, 0.06625],
        [0.18275, 0.17, 0.22525],
        [0.332741, 0.328634, 0.346435],
        0.3,
    ),
    row(
        "pearl",
        [0.25, 0.20725, 0.20725],
        [1.0, 0.829, 0.829],
        [0.296648, 0.296648, 0.296648],
        0.088,
    ),
    row(
        "ruby",
        [0.1745, 0.01175, 0.01175],
        [0.61424, 0.04136, 0.04136],
        [0.727811, 0.626959, 0.626959],
        0.6,
    ),
    row(
        "turquoise",
        [0.1, 0.18725, 0.1745],
        [0.396, 0.74151, 0.69102],
        [0.297254, 0.30829, 0.306678],
        0.1,
    ),
    row(
        "brass",
        [0.329412, 0.223529, 0.027451],
        [0.780392, 0.568627, 0.113725],
        [0.992157, 0.941176, 0.807843],
        0.21794872,
    ),
    row(
        "bronze",
        [0.2125, 0.1275, 0.054],
        [0.714, 0.4284, 0.18144],
        [0.393548, 0.271906, 0.166721],
        0.2,
    ),
    row(
        "chrome",
        [0.25, 0.25, 0.25],
        [0.4, 0.4, 0.4],
        [0.774597, 0.774597, 0.774597],
        0.6,
    ),
    row(
        "copper",
        [0.19125, 0.0735, 0.0225],
        [0.7038, 0.27048, 0.0828],
        [0.256777, 0.137622, 0.086014],
        0.1,
    ),
    row(
        "gold",
        [0.24725, 0.1995, 0.0745],
        [0.75164, 0.60648, 0.22648],
        [0.628281, 0.555802, 0.366065],
        0.4,
    ),
    row(
        "silver",
        [0.19225, 0.19225, 0.19225],
        [0.50754, 0.50754, 0.50754],
        [0.508273, 0.508273, 0.508273],
        0.4,
    ),
    row(
        "black_plastic",
        [0.0, 0.0, 0.0],
        [0.01, 0.01, 0.01],
        [0.50, 0.50, 0.50],
        0.25,
    ),
    row(
        "cyan_plastic",
        [0.0, 0.1, 0.06],
        [0.0, 0.50980392, 0.50980392],
        [0.50196078, 0.50196078, 0.50196078],
        0.25,
    ),
    row(
        "green_plastic",
        [0.0, 0.0, 0.0],
        [0.1, 0.35, 0.1],
        [0.45, 0.55, 0.45],
        0.25,
    ),
    row(
        "red_plastic",
        [0.0, 0.0, 0.0],
        [0.5, 0.0, 0.0],
        [0.7, 0.6, 0.6],
        0.25,
    ),
    row(
        "white_plastic",
        [0.0, 0.0, 0.0],
        [0.55, 0.55, 0.55],
        [0.70, 0.70, 0.70],
        0.25,
    ),
    row(
        "yellow_plastic",
        [0.0, 0.0, 0.0],
        [0.5, 0.5, 0.0],
        [0.60, 0.60, 0.50],
        0.25,
    ),
    row(
        "black_rubber",
        [0.02, 0.02, 0.02],
        [0.01, 0.01, 0.01],
        [0.4, 0.4, 0.4],
        0.078125,
    ),
    row(
        "cyan_rubber",
        [0.0, 0.05, 0.05],
        [0.4, 0.5, 0.5],
        [0.04, 0.7, 0.7],
        0.078125,
    ),
    row(
        "green_rubber",
        [0.0, 0.05, 0.0],
        [0.4, 0.5, 0.4],
        [0.04, 0.7, 0.04],
        0.078125,
    ),
    row(
        "red_rubber",
        [0.05, 0.0, 0.0],
        [0.5, 0.4, 0.4],
        [0.7, 0.04, 0.04],
        0.078125,
    ),
    row(
        "white_rubber",
        [0.05, 0.05, 0.05],
        [0.5, 0.5, 0.5],
        [0.7, 0.7, 0.7],
        0.078125,
    ),
    row(
        "yellow_rubber",
        [0.05, 0.05, 0.0],
        [0.5, 0.5, 0.4],
        [0.7, 0.7, 0.04],
        0.078125,
    ),
];

/// The OpenGL table's shininess unit: GL_SHININESS = fraction × 128.
const OPENGL_SHININESS_SCALE: f32 = 128.0;

/// `name` in snake_case: trimmed, lower case, spaces and hyphens as underscores.
pub fn normalise_name(name: &str) -> String {
    name.trim()
        .chars()
        .map(|c| match c {
            ' ' | '-' => '_',
            c => c.to_ascii_lowercase(),
        })
        .collect()
}

/// The built-in material `name` (see [`PRESET_NAMES`]), or `None`.
/// `Material::name` is the preset's snake_case name; emission is 0.
pub fn preset(name: &str) -> Option<Material> {
    let key = normalise_name(name);
    let (row, scale) = LECTURE
        .iter()
        .find(|r| r.name == key)
        .map(|r| (r, 1.0))
        .or_else(|| {
            OPENGL
                .iter()
                .find(|r| r.name == key)
                .map(|r| (r, OPENGL_SHININESS_SCALE))
        })?;
    Some(Material {
        name: row.name.to_owned(),
        ka: Vec3::from_array(row.ka),
        kd: Vec3::from_array(row.kd),
        ks: Vec3::from_array(row.ks),
        shininess: row.shininess * scale,
        emission: Vec3::ZERO,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() <= 1e-6 * b.abs().max(1.0)
    }

    fn close3(a: Vec3, b: [f32; 3]) -> bool {
        (0..3).all(|i| close(a[i], b[i]))
    }

    #[test]
    fn lecture_table() {
        let bp = preset("black_plastic").unwrap();
        assert!(close3(bp.ka, [0.0; 3]));
        assert!(close3(bp.kd, [0.01; 3]));
        assert!(close3(bp.ks, [0.5; 3]));
        assert_eq!(bp.shininess, 32.0);

        let brass = preset("brass").unwrap();
        assert!(close3(brass.ka, [0.329412, 0.223529, 0.027451]));
        assert!(close3(brass.kd, [0.780392, 0.568627, 0.113725]));
        assert!(close3(brass.ks, [0.992157, 0.941176, 0.807843]));
        // The lecture's 27.8974 wins over the OpenGL table's 0.21794872 × 128 = 27.89743616.
        assert_eq!(brass.shininess, 27.8974);

        let ps = preset("polished_silver").unwrap();
        assert!(close3(ps.ka, [0.23125; 3]));
        assert!(close3(ps.kd, [0.2775; 3]));
        assert!(close3(ps.ks, [0.773911; 3]));
        assert_eq!(ps.shininess, 89.6);
        assert_eq!(ps.emission, Vec3::ZERO);
    }

    #[test]
    fn opengl_table() {
        let emerald = preset("emerald").unwrap();
        assert!(close3(emerald.ka, [0.0215, 0.1745, 0.0215]));
        assert!(close3(emerald.kd, [0.07568, 0.61424, 0.07568]));
        assert!(close3(emerald.ks, [0.633, 0.727811, 0.633]));
        assert!(close(emerald.shininess, 76.8)); // 0.6 × 128

        let gold = preset("gold").unwrap();
        assert!(close3(gold.ks, [0.628281, 0.555802, 0.366065]));
        assert!(close(gold.shininess, 51.2)); // 0.4 × 128

        let pearl = preset("pearl").unwrap();
        assert!(close3(pearl.kd, [1.0, 0.829, 0.829]));
        assert!(close(pearl.shininess, 11.264)); // 0.088 × 128

        let cyan = preset("cyan_plastic").unwrap();
        assert!(close3(cyan.ka, [0.0, 0.1, 0.06])); // as published
        assert!(close(cyan.shininess, 32.0)); // .25 × 128

        let rubber = preset("yellow_rubber").unwrap();
        assert!(close3(rubber.ks, [0.7, 0.7, 0.04]));
        assert!(close(rubber.shininess, 10.0)); // .078125 × 128

        assert!(close(preset("bronze").unwrap().shininess, 25.6));
        assert!(close(preset("copper").unwrap().shininess, 12.8));
        assert!(close3(preset("chrome").unwrap().ks, [0.774597; 3]));
        assert!(close3(
            preset("obsidian").unwrap().ks,
            [0.332741, 0.328634, 0.346435]
        ));
    }

    #[test]
    fn every_name_resolves_and_every_row_is_named() {
        for name in PRESET_NAMES {
            let m = preset(name).unwrap_or_else(|| panic!("{name}"));
            assert_eq!(m.name, *name);
            assert!(
                m.ka.min_element() >= 0.0 && m.kd.min_element() >= 0.0 && m.ks.min_element() >= 0.0
            );
            assert!(m.shininess > 0.0);
        }
        for r in LECTURE.iter().chain(OPENGL) {
            assert!(PRESET_NAMES.contains(&r.name), "{}", r.name);
        }
        assert_eq!(PRESET_NAMES.len(), 25);
    }

    #[test]
    fn names_are_normalised() {
        assert_eq!(preset("black plastic"), preset("black_plastic"));
        assert_eq!(preset("Polished-Silver"), preset("polished_silver"));
        assert_eq!(preset("  GOLD "), preset("gold"));
        assert_eq!(preset("Polished-Silver").unwrap().name, "polished_silver");
        assert!(preset("brasss").is_none());
        assert!(preset("").is_none());
    }
}
