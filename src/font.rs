//! The one font of every picture illum writes: DejaVu Sans, bundled in
//! `assets/fonts/` (Bitstream Vera licence, `assets/fonts/LICENSE`), so the
//! labels are the same on a machine without fonts. The sweep chart
//! (`plot.rs`) hands its bytes to plotters; the canvas (`canvas.rs`) draws
//! with it through `ab_glyph`.

use ab_glyph::FontRef;
use std::sync::OnceLock;

/// The TrueType file, embedded in the binary.
pub const DEJAVU_SANS: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// The bundled font, parsed once.
pub fn dejavu_sans() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    FONT.get_or_init(|| {
        FontRef::try_from_slice(DEJAVU_SANS).unwrap_or_else(|_| {
            panic!("the bundled font assets/fonts/DejaVuSans.ttf is a valid TrueType font")
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ab_glyph::Font;

    #[test]
    fn the_bundled_font_parses_and_has_the_labels_characters() {
        let font = dejavu_sans();
        // GlyphId(0) is .notdef, the box a font draws for a character it lacks.
        for ch in "Ia*σ²–≥−|%0123456789".chars() {
            assert_ne!(font.glyph_id(ch).0, 0, "{ch:?} missing");
        }
    }
}
