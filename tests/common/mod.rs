//! Scene pieces shared by the integration tests.

/// `[[objects]]` entries for the closed box [-1, 1]³ built of six
/// rectangles of material `wall`, each with its front (its local +z, where
/// an emitting rectangle emits) facing the box's centre.
pub fn inward_box_of_rectangles() -> String {
    let mut toml = String::new();
    for (axis, angle, translate) in [
        ("[1, 0, 0]", 0, "[0, 0, -1]"),
        ("[1, 0, 0]", 180, "[0, 0, 1]"),
        ("[1, 0, 0]", -90, "[0, -1, 0]"),
        ("[1, 0, 0]", 90, "[0, 1, 0]"),
        ("[0, 1, 0]", 90, "[-1, 0, 0]"),
        ("[0, 1, 0]", -90, "[1, 0, 0]"),
    ] {
        toml += &format!(
            "[[objects]]\nshape = \"rectangle\"\nmaterial = \"wall\"\ntransform = {{ rotate = {{ axis = {axis}, angle = {angle} }}, translate = {translate} }}\n"
        );
    }
    toml
}
