//! An 8-bit RGB canvas for the pictures illum composes: labelled strips of
//! renders, false-colour error maps with their colour bar. Text is drawn
//! with the public-domain 8×8 bitmap font of the `font8x8` crate, so the
//! pictures need no system fonts.

use crate::image::{Image, Tonemap};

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

    /// Text in the 8×8 font at `scale` pixels per font pixel; characters
    /// outside ASCII are drawn as '?'. Returns the width drawn.
    pub fn text(&mut self, x0: u32, y0: u32, text: &str, scale: u32, c: [u8; 3]) -> u32 {
        let mut x = x0;
        for ch in text.chars() {
            let glyph = font8x8::legacy::BASIC_LEGACY[if ch.is_ascii() {
                ch as usize
            } else {
                '?' as usize
            }];
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        self.fill_rect(x + col * scale, y0 + row as u32 * scale, scale, scale, c);
                    }
                }
            }
            x += 8 * scale;
        }
        x - x0
    }

    /// Width of `text` in pixels at `scale`.
    pub fn text_width(text: &str, scale: u32) -> u32 {
        text.chars().count() as u32 * 8 * scale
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
            // Scale the label down until it fits its panel.
            let scale = if Canvas::text_width(label, 2) + 8 <= panel.width {
                2
            } else {
                1
            };
            strip.text(x + 4, (LABEL - 8 * scale) / 2, label, scale, WHITE);
            strip.blit(panel, x, LABEL);
            x += panel.width + GAP;
        }
        strip
    }

    /// A horizontal colour bar for values 0 … `max_label`, `width` wide, with
    /// its ends and middle labelled.
    pub fn colour_bar(width: u32, title: &str, labels: [&str; 3]) -> Canvas {
        let mut bar = Canvas::new(width, 44, GREY);
        for x in 0..width {
            let c = viridis(x as f32 / (width.max(2) - 1) as f32);
            bar.fill_rect(x, 4, 1, 14, c);
        }
        bar.text(2, 22, labels[0], 1, WHITE);
        let mid = Canvas::text_width(labels[1], 1);
        bar.text((width / 2).saturating_sub(mid / 2), 22, labels[1], 1, WHITE);
        let end = Canvas::text_width(labels[2], 1);
        bar.text(width.saturating_sub(end + 2), 22, labels[2], 1, WHITE);
        let t = Canvas::text_width(title, 1);
        bar.text((width / 2).saturating_sub(t / 2), 33, title, 1, WHITE);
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

    #[test]
    fn text_draws_the_glyph() {
        let mut c = Canvas::new(16, 8, BLACK);
        // 'I' in font8x8 has its top row set.
        let w = c.text(0, 0, "I", 1, WHITE);
        assert_eq!(w, 8);
        assert!(c.rgb.chunks(3).any(|p| p == WHITE));
        assert!(
            c.rgb[8 * 3..].chunks(3).take(8).all(|p| p == BLACK),
            "second glyph cell untouched"
        );
    }

    #[test]
    fn strip_lays_panels_side_by_side() {
        let a = Canvas::new(10, 6, WHITE);
        let b = Canvas::new(12, 8, BLACK);
        let s = Canvas::labelled_strip(&[("a".into(), a), ("b".into(), b)]);
        assert_eq!((s.width, s.height), (10 + 4 + 12, 8 + 28));
    }
}
