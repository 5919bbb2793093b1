//! An 8-bit RGB canvas for the pictures illum composes: labelled strips of
//! renders, false-colour error maps with their colour bar. Text is drawn in
//! the bundled DejaVu Sans (`font.rs`) through `ab_glyph`: each glyph's
//! anti-aliased coverage blends the text colour over what is below, so the
//! pictures need no system fonts and any character the font has (σ, ², –, …)
//! is drawn as itself.

use crate::font::dejavu_sans;
use crate::image::{Image, Tonemap};
use ab_glyph::{Font, GlyphId, PxScale, ScaleFont, point};

#[derive(Clone, Debug)]
pub struct Canvas {
    pub width: u32,
    pub height: u32,
    /// Row-major RGB bytes.
    pub rgb: Vec<u8>,
}

pub const WHITE: [u8; 3] = [255, 255, 255];
pub const BLACK: [u8; 3] = [0, 0, 0];
pub const GREY: [u8; 3] = [40, 40, 40];

/// Pixels of line height (ascent to descent) per unit of text scale.
/// DejaVu's capitals are 0.63 of that: 7 px at scale 1, the 8×8 bitmap
/// font's capitals' height that the pictures' layout was made for.
pub const LINE_HEIGHT: u32 = 11;

/// The smallest line height labels shrink to (capitals of 5 px).
const MIN_LINE_HEIGHT: f32 = 8.0;

/// `text` laid out on a line `px` pixels high with the bundled font's
/// advances and kerning: each glyph with its pen position, and the width of
/// the box that holds both the pen's advance and all the ink. A glyph whose
/// ink starts left of its pen ('j''s hook) moves the whole string right by
/// that much, one whose ink ends past the advance widens the box, so that
/// nothing drawn falls outside `0 … width`. A character the font lacks is
/// its .notdef box.
struct Layout {
    glyphs: Vec<(GlyphId, f32)>,
    width: f32,
}

fn layout(text: &str, px: f32) -> Layout {
    let font = dejavu_sans();
    let scale = PxScale::from(px);
    let scaled = font.as_scaled(scale);
    let mut pen = 0.0f32;
    let (mut ink_left, mut ink_right) = (0.0f32, 0.0f32);
    let mut previous: Option<GlyphId> = None;
    let mut glyphs = Vec::with_capacity(text.len());
    for ch in text.chars() {
        let id = scaled.glyph_id(ch);
        if let Some(p) = previous {
            pen += scaled.kern(p, id);
        }
        if let Some(outlined) =
            font.outline_glyph(id.with_scale_and_position(scale, point(pen, 0.0)))
        {
            // Whole pixels, as drawn: px_bounds rounds outwards.
            let bounds = outlined.px_bounds();
            ink_left = ink_left.min(bounds.min.x);
            ink_right = ink_right.max(bounds.max.x);
        }
        glyphs.push((id, pen));
        pen += scaled.h_advance(id);
        previous = Some(id);
    }
    // ink_left is a whole number of pixels: the shift keeps every glyph's coverage as measured.
    let shift = -ink_left;
    for g in &mut glyphs {
        g.1 += shift;
    }
    Layout {
        glyphs,
        width: pen.max(ink_right) + shift,
    }
}

/// The line height, `line` pixels or less, at which `text` fits in `room`
/// pixels; no less than `MIN_LINE_HEIGHT`, below which it would not be read
/// (so a text too long even then is cut off at the canvas' edge).
fn fitting_px(text: &str, room: u32, line: u32) -> f32 {
    let full = text_advance(text, line as f32);
    if full <= room as f32 {
        line as f32
    } else {
        // Widths scale with the line height, to a pixel of rounding: one less to be sure.
        (line as f32 * room.saturating_sub(1) as f32 / full).max(MIN_LINE_HEIGHT)
    }
}

/// The width of the box `text` is drawn in on a line `px` pixels high.
fn text_advance(text: &str, px: f32) -> f32 {
    layout(text, px).width
}

/// Viridis (van der Walt and Smith 2015) at nine evenly spaced stops;
/// perceptually uniform and readable in grey and by colour-blind readers.
const VIRIDIS: [[f32; 3]; 9] = [
    [68.0, 1.0, 84.0],
    [71.0, 44.0, 122.0],
    [59.0, 81.0, 139.0],
    [44.0, 113.0, 142.0],
    [33.0, 144.0, 141.0],
    [39.0, 173.0, 129.0],
    [92.0, 200.0, 99.0],
    [170.0, 220.0, 50.0],
    [253.0, 231.0, 37.0],
];

/// The viridis colour of `t` in [0, 1] (clamped; NaN is 0).
pub fn viridis(t: f32) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) } * 8.0;
    let i = (t.floor() as usize).min(7);
    let f = t - i as f32;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    [0, 1, 2].map(|c| (a[c] + (b[c] - a[c]) * f).round() as u8)
}

impl Canvas {
    pub fn new(width: u32, height: u32, fill: [u8; 3]) -> Canvas {
        let rgb = fill
            .iter()
            .copied()
            .cycle()
            .take(width as usize * height as usize * 3)
            .collect();
        Canvas { width, height, rgb }
    }

    /// A render shown through exposure, tone curve and sRGB (`image.rs`).
    pub fn from_image(img: &Image, exposure: f32, tonemap: Tonemap) -> Canvas {
        Canvas {
            width: img.width,
            height: img.height,
            rgb: img.to_srgb8(exposure, tonemap),
        }
    }

    pub fn put(&mut self, x: u32, y: u32, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = (y as usize * self.width as usize + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    pub fn fill_rect(&mut self, x0: u32, y0: u32, w: u32, h: u32, c: [u8; 3]) {
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                self.put(x, y, c);
            }
        }
    }

    /// Copies `other` with its top-left corner at (x0, y0); what falls outside is cut.
    pub fn blit(&mut self, other: &Canvas, x0: u32, y0: u32) {
        for y in 0..other.height {
            for x in 0..other.width {
                let i = (y as usize * other.width as usize + x as usize) * 3;
                self.put(
                    x0 + x,
                    y0 + y,
                    [other.rgb[i], other.rgb[i + 1], other.rgb[i + 2]],
                );
            }
        }
    }

    /// `c` over the pixel at (x, y) with coverage `coverage` (clamped to
    /// [0, 1]): each channel moves from what is there towards `c` by that
    /// fraction, in 8-bit sRGB as image viewers blend text; a pixel off the
    /// canvas is left out.
    pub fn blend(&mut self, x: i64, y: i64, c: [u8; 3], coverage: f32) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let a = if coverage.is_nan() {
            0.0
        } else {
            coverage.clamp(0.0, 1.0)
        };
        let i = (y as usize * self.width as usize + x as usize) * 3;
        for (k, target) in c.iter().enumerate() {
            let below = self.rgb[i + k] as f32;
            self.rgb[i + k] = (below + (*target as f32 - below) * a).round() as u8;
        }
    }

    /// The height in pixels of a line of text at `scale`: the font's ascent
    /// to its descent, `LINE_HEIGHT` per unit of scale.
    pub fn line_height(scale: u32) -> u32 {
        LINE_HEIGHT * scale
    }

    /// Text in the bundled font at `scale` (a line `line_height(scale)`
    /// pixels high) with the top of its line at `y0` and its pen starting at
    /// `x0`. Returns the width drawn, `text_width(text, scale)`.
    pub fn text(&mut self, x0: u32, y0: u32, text: &str, scale: u32, c: [u8; 3]) -> u32 {
        self.text_px(x0, y0, text, Canvas::line_height(scale) as f32, c);
        Canvas::text_width(text, scale)
    }

    /// Width of `text` in pixels at `scale`: its pen advance (with kerning)
    /// or its ink, whichever reaches further (see `layout`), rounded up.
    pub fn text_width(text: &str, scale: u32) -> u32 {
        text_advance(text, Canvas::line_height(scale) as f32).ceil() as u32
    }

    /// `text` with a line `px` pixels high (see `text`).
    fn text_px(&mut self, x0: u32, y0: u32, text: &str, px: f32, c: [u8; 3]) {
        let font = dejavu_sans();
        let scale = PxScale::from(px);
        // The baseline on a pixel boundary keeps the stems of every glyph
        // alike; rounded down, so that the descent ('|', 'g') stays inside
        // the line (the ascent has room to spare: it leaves space for accents).
        let baseline = (y0 as f32 + font.as_scaled(scale).ascent()).floor();
        for (id, pen) in layout(text, px).glyphs {
            let glyph = id.with_scale_and_position(scale, point(x0 as f32 + pen, baseline));
            if let Some(outlined) = font.outline_glyph(glyph) {
                let bounds = outlined.px_bounds();
                let (left, top) = (bounds.min.x as i64, bounds.min.y as i64);
                outlined.draw(|gx, gy, coverage| {
                    self.blend(left + gx as i64, top + gy as i64, c, coverage)
                });
            }
        }
    }

    /// Panels side by side, each under its label, on a dark background.
    pub fn labelled_strip(panels: &[(String, Canvas)]) -> Canvas {
        const LABEL: u32 = 28;
        const GAP: u32 = 4;
        let height = panels.iter().map(|(_, p)| p.height).max().unwrap_or(0) + LABEL;
        let width = panels.iter().map(|(_, p)| p.width).sum::<u32>()
            + GAP * panels.len().saturating_sub(1) as u32;
        let mut strip = Canvas::new(width, height, GREY);
        let mut x = 0;
        for (label, panel) in panels {
            // At scale 2, smaller where the label would not fit its panel.
            let px = fitting_px(label, panel.width.saturating_sub(8), Canvas::line_height(2));
            strip.text_px(
                x + 4,
                (LABEL as f32 - px).max(0.0) as u32 / 2,
                label,
                px,
                WHITE,
            );
            strip.blit(panel, x, LABEL);
            x += panel.width + GAP;
        }
        strip
    }

    /// A horizontal colour bar for values 0 … `max_label`, `width` wide, with
    /// its ends and middle labelled and its title below; the title shrinks
    /// (see `fitting_px`) to fit the width.
    pub fn colour_bar(width: u32, title: &str, labels: [&str; 3]) -> Canvas {
        let line = Canvas::line_height(1);
        let mut bar = Canvas::new(width, 20 + 2 * line + 2, GREY);
        for x in 0..width {
            let c = viridis(x as f32 / (width.max(2) - 1) as f32);
            bar.fill_rect(x, 4, 1, 14, c);
        }
        let labels_y = 20;
        bar.text(2, labels_y, labels[0], 1, WHITE);
        let mid = Canvas::text_width(labels[1], 1);
        bar.text(
            (width / 2).saturating_sub(mid / 2),
            labels_y,
            labels[1],
            1,
            WHITE,
        );
        let end = Canvas::text_width(labels[2], 1);
        bar.text(width.saturating_sub(end + 2), labels_y, labels[2], 1, WHITE);
        let px = fitting_px(title, width.saturating_sub(4), line);
        let t = text_advance(title, px).ceil() as u32;
        let title_y = labels_y + line + (line as f32 - px).round() as u32;
        bar.text_px((width / 2).saturating_sub(t / 2), title_y, title, px, WHITE);
        bar
    }

    /// This canvas with `other` below it (left-aligned; the wider sets the width).
    pub fn above(&self, other: &Canvas) -> Canvas {
        let mut out = Canvas::new(
            self.width.max(other.width),
            self.height + other.height,
            GREY,
        );
        out.blit(self, 0, 0);
        out.blit(other, 0, self.height);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viridis_ends_and_clamping() {
        assert_eq!(viridis(0.0), [68, 1, 84]);
        assert_eq!(viridis(1.0), [253, 231, 37]);
        assert_eq!(viridis(2.0), [253, 231, 37]);
        assert_eq!(viridis(f32::NAN), [68, 1, 84]);
        assert_eq!(viridis(0.5), [33, 144, 141]);
    }

    /// The pixels of `c` that differ from `fill`, as (x, y).
    fn inked(c: &Canvas, fill: [u8; 3]) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        for y in 0..c.height {
            for x in 0..c.width {
                let i = (y * c.width + x) as usize * 3;
                if c.rgb[i..i + 3] != fill {
                    out.push((x, y));
                }
            }
        }
        out
    }

    #[test]
    fn glyphs_ink_inside_their_box_only() {
        // Each label character, ASCII or not, on a canvas with a 10 px margin:
        // ink lands in the box text() claims (x0 … x0 + width, y0 … y0 +
        // line height) and nowhere else. 'g' and 'j' reach the descent ('j'
        // also left of its pen), '|' the ascent.
        for (ch, scale) in ["I", "a", "*", "σ", "²", "–", "≥", "g", "j", "|", "%", "W"]
            .into_iter()
            .flat_map(|ch| [(ch, 1), (ch, 2)])
        {
            let mut c = Canvas::new(60, 50, BLACK);
            let w = c.text(10, 10, ch, scale, WHITE);
            let h = Canvas::line_height(scale);
            let ink = inked(&c, BLACK);
            assert!(!ink.is_empty(), "{ch:?} drew nothing");
            for (x, y) in ink {
                assert!(
                    (10..10 + w).contains(&x) && (10..10 + h).contains(&y),
                    "{ch:?} at scale {scale}: ink at ({x}, {y}) outside {w}×{h} at (10, 10)"
                );
            }
        }
    }

    #[test]
    fn text_width_is_what_text_advances() {
        for (s, scale) in [("local", 2), ("depth ∞", 1), ("Ia*σ² – ok", 1), ("", 2)] {
            let mut c = Canvas::new(200, 30, BLACK);
            assert_eq!(c.text(0, 0, s, scale, WHITE), Canvas::text_width(s, scale));
        }
        // A string is as wide as its parts end to end, to a pixel of ink
        // overhang and kerning.
        let px = Canvas::line_height(2) as f32;
        let (a, ab) = (text_advance("a", px), text_advance("ab", px));
        let b = text_advance("b", px);
        assert!((ab - (a + b)).abs() < 1.0, "{a} + {b} vs {ab}");
        assert_eq!(Canvas::text_width("", 1), 0);
        // The pen moves on by each glyph's advance: "WWW"'s three W's (no
        // kerning between them) one advance apart.
        let w = dejavu_sans()
            .as_scaled(PxScale::from(px))
            .h_advance(dejavu_sans().glyph_id('W'));
        let pens: Vec<f32> = layout("WWW", px).glyphs.iter().map(|g| g.1).collect();
        assert!((pens[1] - pens[0] - w).abs() < 1e-4 && (pens[2] - pens[1] - w).abs() < 1e-4);
    }

    #[test]
    fn a_string_changes_the_canvas_and_an_empty_one_does_not() {
        let blank = Canvas::new(80, 20, GREY);
        let mut c = blank.clone();
        c.text(2, 2, "0 50% ≥100%", 1, WHITE);
        assert!(inked(&c, GREY).len() > 20);
        let mut empty = blank.clone();
        assert_eq!(empty.text(2, 2, "", 1, WHITE), 0);
        assert_eq!(empty.rgb, blank.rgb);
    }

    #[test]
    fn blending_at_full_half_and_no_coverage() {
        let mut c = Canvas::new(3, 1, [40, 100, 200]);
        c.blend(0, 0, [250, 0, 10], 1.0);
        c.blend(1, 0, [250, 0, 10], 0.5);
        c.blend(2, 0, [250, 0, 10], 0.0);
        assert_eq!(&c.rgb[0..3], &[250, 0, 10]);
        // (40 + 250) / 2 = 145, (100 + 0) / 2 = 50, (200 + 10) / 2 = 105.
        assert_eq!(&c.rgb[3..6], &[145, 50, 105]);
        assert_eq!(&c.rgb[6..9], &[40, 100, 200]);
        // Coverage beyond [0, 1] or NaN is clamped; off-canvas pixels are ignored.
        c.blend(2, 0, [250, 0, 10], 1.3);
        assert_eq!(&c.rgb[6..9], &[250, 0, 10]);
        c.blend(0, 0, [0, 0, 0], f32::NAN);
        assert_eq!(&c.rgb[0..3], &[250, 0, 10]);
        c.blend(-1, 0, BLACK, 1.0);
        c.blend(3, 0, BLACK, 1.0);
        c.blend(0, 1, BLACK, 1.0);
        assert_eq!(&c.rgb[..], &[250, 0, 10, 145, 50, 105, 250, 0, 10]);
    }

    #[test]
    fn a_label_too_wide_shrinks_to_fit_down_to_the_smallest_size() {
        let label = "|global - local| / global";
        let full = text_advance(label, 22.0);
        assert_eq!(fitting_px(label, full.ceil() as u32, 22), 22.0);
        for room in [100, 128, 150] {
            let px = fitting_px(label, room, 22);
            assert!((MIN_LINE_HEIGHT..22.0).contains(&px));
            if px > MIN_LINE_HEIGHT {
                assert!(
                    text_advance(label, px) <= room as f32,
                    "room {room}: px {px}"
                );
            }
        }
        assert_eq!(fitting_px(label, 10, 22), MIN_LINE_HEIGHT);
    }

    #[test]
    fn strip_lays_panels_side_by_side() {
        let a = Canvas::new(10, 6, WHITE);
        let b = Canvas::new(12, 8, BLACK);
        let s = Canvas::labelled_strip(&[("a".into(), a), ("b".into(), b)]);
        assert_eq!((s.width, s.height), (10 + 4 + 12, 8 + 28));
    }
}
