//! Images: linear RGB radiance in memory, written as EXR (float, linear) or
//! PNG (8-bit sRGB through exposure and a tone curve), and EXR read back (the
//! Mitsuba references).
//!
//! The crate also depends on the `image` crate, which is `::image` here.
//!
//! # From radiance to a PNG byte (`MODEL.md`, "Camera and image")
//! Per channel, for a linear value c:
//! 1. exposure in stops: x = c · 2^exposure;
//! 2. the tone curve ([`Tonemap`]): clamp = min(x, 1), reinhard = x/(1 + x),
//!    aces = Narkowicz's 2015 fit x(2.51x + 0.03)/(x(2.43x + 0.59) + 0.14),
//!    every result clamped to [0, 1];
//! 3. the sRGB transfer function (IEC 61966-2-1): 12.92·v below 0.0031308,
//!    else 1.055·v^(1/2.4) − 0.055;
//! 4. round(255 · v).
//!
//! Values that are not a finite non-negative number still give a defined byte:
//! NaN and every x ≤ 0 (negative values, −∞) give 0; +∞ gives 1 after the
//! curve (byte 255), whichever curve. The test is made on x, after exposure,
//! so `0 · 2^∞` (NaN) is 0 and a finite value pushed to +∞ by a huge exposure
//! is 255. The arithmetic is in f64, so no finite f32 input overflows.
//!
//! # Files
//! [`write_image`] picks the format from the extension (case-insensitive):
//! `.exr` is 32-bit float RGB, uncompressed, linear, exactly the pixels (NaN,
//! ±∞ and negative values included; exposure and tone curve are ignored);
//! `.png` is 8-bit sRGB RGB as above. Every writer goes through a temporary
//! file in the target's folder (`.NAME.tmp-PID-N`), synced and then renamed
//! over the target, so an interrupted run never leaves half an image, and a
//! failed write leaves the old target as it was and removes the temporary file.

use glam::Vec3;
use std::fmt;
use std::fs::{self, File};
use std::io::{self, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};

use ::image::codecs::openexr::{OpenExrDecoder, OpenExrEncoder};
use ::image::codecs::png::PngEncoder;
use ::image::{DynamicImage, ExtendedColorType, ImageEncoder};

/// Everything that can go wrong reading or writing an image; every variant
/// names the file.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// The extension names no format this module writes.
    #[error(
        "cannot write {}: unsupported image extension {ext:?}; supported: .png (8-bit sRGB), .exr (32-bit float, linear)",
        .path.display()
    )]
    UnsupportedExtension { path: PathBuf, ext: String },
    /// The target's folder does not exist (it is not created).
    #[error("cannot write {}: folder {} does not exist", .path.display(), .dir.display())]
    MissingFolder { path: PathBuf, dir: PathBuf },
    /// Creating, writing, syncing or renaming the file failed.
    #[error("cannot write {}: {source}", .path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The encoder refused the data.
    #[error("cannot encode {}: {source}", .path.display())]
    Encode {
        path: PathBuf,
        #[source]
        source: ::image::ImageError,
    },
    /// The file could not be opened.
    #[error("cannot read {}: {source}", .path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The file is not an RGB or RGBA EXR this module can decode.
    #[error("cannot read {} as an RGB(A) EXR image: {source}", .path.display())]
    Decode {
        path: PathBuf,
        #[source]
        source: ::image::ImageError,
    },
    /// The pixel data does not describe a writable image (zero size, or a
    /// buffer whose length does not match width and height).
    #[error("cannot write {}: {reason}", .path.display())]
    InvalidImage { path: PathBuf, reason: String },
}

/// A linear RGB radiance image, row-major, pixel (0, 0) at the top left.
/// `pixels.len() == width * height` is the invariant every method assumes.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<Vec3>,
}

impl Image {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Image {
        Image::filled(width, height, Vec3::ZERO)
    }

    /// An image of one colour.
    pub fn filled(width: u32, height: u32, colour: Vec3) -> Image {
        Image {
            width,
            height,
            pixels: vec![colour; pixel_count(width, height)],
        }
    }

    /// Wraps row-major pixels. Panics if `pixels.len() != width * height`.
    pub fn from_pixels(width: u32, height: u32, pixels: Vec<Vec3>) -> Image {
        assert_eq!(
            pixels.len(),
            pixel_count(width, height),
            "a {width}x{height} image needs {} pixels",
            pixel_count(width, height)
        );
        Image {
            width,
            height,
            pixels,
        }
    }

    /// `f(x, y)` for every pixel.
    pub fn from_fn(width: u32, height: u32, mut f: impl FnMut(u32, u32) -> Vec3) -> Image {
        let mut pixels = Vec::with_capacity(pixel_count(width, height));
        for y in 0..height {
            for x in 0..width {
                pixels.push(f(x, y));
            }
        }
        Image {
            width,
            height,
            pixels,
        }
    }

    /// Index of pixel (x, y) in `pixels`. Panics outside the image.
    pub fn index(&self, x: u32, y: u32) -> usize {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) outside a {}x{} image",
            self.width,
            self.height
        );
        y as usize * self.width as usize + x as usize
    }

    /// Pixel (x, y). Panics outside the image.
    pub fn get(&self, x: u32, y: u32) -> Vec3 {
        self.pixels[self.index(x, y)]
    }

    /// Sets pixel (x, y). Panics outside the image.
    pub fn set(&mut self, x: u32, y: u32, colour: Vec3) {
        let i = self.index(x, y);
        self.pixels[i] = colour;
    }

    /// Mean of all pixels per channel, accumulated and returned in f64; zero
    /// for an empty image.
    pub fn mean_f64(&self) -> [f64; 3] {
        if self.pixels.is_empty() {
            return [0.0; 3];
        }
        let mut sum = [0.0f64; 3];
        for p in &self.pixels {
            sum[0] += f64::from(p.x);
            sum[1] += f64::from(p.y);
            sum[2] += f64::from(p.z);
        }
        let n = self.pixels.len() as f64;
        sum.map(|c| c / n)
    }

    /// Mean of all pixels, accumulated in f64; zero for an empty image.
    pub fn mean(&self) -> Vec3 {
        let [r, g, b] = self.mean_f64();
        Vec3::new(r as f32, g as f32, b as f32)
    }

    /// `f` applied to every pixel.
    pub fn map(&self, f: impl FnMut(Vec3) -> Vec3) -> Image {
        Image {
            width: self.width,
            height: self.height,
            pixels: self.pixels.iter().copied().map(f).collect(),
        }
    }

    /// `f(a, b)` pixel by pixel. Panics if the sizes differ.
    pub fn zip_map(&self, other: &Image, mut f: impl FnMut(Vec3, Vec3) -> Vec3) -> Image {
        assert!(
            self.width == other.width && self.height == other.height,
            "image sizes differ: {}x{} and {}x{}",
            self.width,
            self.height,
            other.width,
            other.height
        );
        let pixels = self
            .pixels
            .iter()
            .zip(&other.pixels)
            .map(|(&a, &b)| f(a, b))
            .collect();
        Image {
            width: self.width,
            height: self.height,
            pixels,
        }
    }

    /// `self − other`, pixel by pixel. Panics if the sizes differ.
    pub fn sub(&self, other: &Image) -> Image {
        self.zip_map(other, |a, b| a - b)
    }

    /// `self + other`, pixel by pixel. Panics if the sizes differ.
    pub fn add(&self, other: &Image) -> Image {
        self.zip_map(other, |a, b| a + b)
    }

    /// Every pixel times `s`.
    pub fn scale(&self, s: f32) -> Image {
        self.map(|p| p * s)
    }

    /// Whether every channel of every pixel is finite.
    pub fn is_finite(&self) -> bool {
        self.pixels.iter().all(|p| p.is_finite())
    }

    /// The 8-bit sRGB bytes (RGB, row-major) a PNG of this image holds; see the
    /// module documentation for the pipeline and the NaN/∞/negative rules.
    ///
    /// Converted in parallel, [`SRGB_CHUNK`] pixels a task (each byte is a
    /// function of its channel alone: the bytes are the same on any number
    /// of threads). The sRGB power function is most of a PNG's cost: 104 M
    /// of the 121 M instructions of `illum view`'s 512² PNG (callgrind, AMD
    /// EPYC family 23 model 1), the deflate the rest.
    pub fn to_srgb8(&self, exposure: f32, tonemap: Tonemap) -> Vec<u8> {
        use rayon::prelude::*;
        let scale = exposure_scale(exposure);
        let mut bytes = vec![0u8; self.pixels.len() * 3];
        bytes
            .par_chunks_mut(SRGB_CHUNK * 3)
            .zip(self.pixels.par_chunks(SRGB_CHUNK))
            .for_each(|(out, pixels)| {
                for (rgb, p) in out.chunks_exact_mut(3).zip(pixels) {
                    for (byte, c) in rgb.iter_mut().zip(p.to_array()) {
                        *byte = encode_scaled(f64::from(c) * scale, tonemap);
                    }
                }
            });
        bytes
    }
}

/// Pixels per task of [`Image::to_srgb8`].
const SRGB_CHUNK: usize = 16 * 1024;

fn pixel_count(width: u32, height: u32) -> usize {
    width as usize * height as usize
}

/// The tone curve applied after exposure and before the sRGB transfer
/// function. Names: `clamp`, `reinhard`, `aces` ([`FromStr`] and [`fmt::Display`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Tonemap {
    /// min(x, 1): what Mitsuba does when it writes an 8-bit sRGB image. The default.
    #[default]
    Clamp,
    /// x/(1 + x) per channel.
    Reinhard,
    /// Narkowicz (2015), "ACES Filmic Tone Mapping Curve":
    /// x(2.51x + 0.03)/(x(2.43x + 0.59) + 0.14), clamped to [0, 1].
    Aces,
}

impl Tonemap {
    pub const ALL: [Tonemap; 3] = [Tonemap::Clamp, Tonemap::Reinhard, Tonemap::Aces];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Tonemap::Clamp => "clamp",
            Tonemap::Reinhard => "reinhard",
            Tonemap::Aces => "aces",
        }
    }

    /// The curve alone, for x ≥ 0 (after exposure); the result is in [0, 1].
    /// NaN gives 0 and +∞ gives 1, as in the full pipeline.
    pub fn curve(self, x: f64) -> f64 {
        if x.is_nan() || x <= 0.0 {
            return 0.0;
        }
        if x == f64::INFINITY {
            return 1.0;
        }
        let y = match self {
            Tonemap::Clamp => x,
            Tonemap::Reinhard => x / (1.0 + x),
            Tonemap::Aces => (x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14),
        };
        // A finite x < 1.8e308 keeps every term above finite except for
        // x > ~1e154 in ACES, where inf/inf is NaN: the limit there is > 1.
        if y.is_nan() { 1.0 } else { y.clamp(0.0, 1.0) }
    }
}

impl fmt::Display for Tonemap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown tone curve name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown tone curve {0:?}; expected clamp, reinhard or aces")]
pub struct ParseTonemapError(pub String);

impl FromStr for Tonemap {
    type Err = ParseTonemapError;

    /// `clamp`, `reinhard` or `aces`, ignoring ASCII case and surrounding blanks.
    fn from_str(s: &str) -> Result<Tonemap, ParseTonemapError> {
        let t = s.trim();
        Tonemap::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(t))
            .ok_or_else(|| ParseTonemapError(s.to_string()))
    }
}

/// The sRGB transfer function (IEC 61966-2-1) for a linear value v in [0, 1]:
/// 12.92·v below 0.0031308, else 1.055·v^(1/2.4) − 0.055.
pub fn srgb_encode(v: f64) -> f64 {
    if v < 0.0031308 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// Reinhard et al.'s key value (2002, "Photographic Tone Reproduction for
/// Digital Images", §3.1): the log-average luminance is mapped to 0.18, a
/// "normal-key" scene's middle grey.
pub const KEY_VALUE: f64 = 0.18;

/// The exposure in stops that maps `img`'s log-average luminance to
/// [`KEY_VALUE`]: log₂(0.18 / L̄), L̄ = exp(mean ln L) over the pixels with
/// finite L > 0, L the Rec. 709 luminance 0.2126 R + 0.7152 G + 0.0722 B.
/// Reinhard adds a small δ to L instead of skipping L = 0; here the pixels
/// no light reaches (a black background) are left out, so that they do not
/// drag the average down and blow out the lit part. 0 for an image with no
/// lit pixel.
pub fn key_exposure(img: &Image) -> f32 {
    let (mut sum, mut n) = (0.0f64, 0u64);
    for p in &img.pixels {
        let l = 0.2126 * f64::from(p.x) + 0.7152 * f64::from(p.y) + 0.0722 * f64::from(p.z);
        if l > 0.0 && l.is_finite() {
            sum += l.ln();
            n += 1;
        }
    }
    if n == 0 {
        return 0.0;
    }
    let log_average = (sum / n as f64).exp();
    (KEY_VALUE / log_average).log2() as f32
}

/// 2^exposure, the factor an exposure in stops applies.
pub fn exposure_scale(exposure: f32) -> f64 {
    f64::from(exposure).exp2()
}

/// The displayed value in [0, 1] of one linear channel c: exposure, curve,
/// sRGB (before rounding to 8 bits).
pub fn display_value(c: f32, exposure: f32, tonemap: Tonemap) -> f64 {
    srgb_encode(tonemap.curve(f64::from(c) * exposure_scale(exposure))).clamp(0.0, 1.0)
}

/// The 8-bit sRGB byte of one linear channel c.
pub fn encode_channel(c: f32, exposure: f32, tonemap: Tonemap) -> u8 {
    encode_scaled(f64::from(c) * exposure_scale(exposure), tonemap)
}

fn encode_scaled(x: f64, tonemap: Tonemap) -> u8 {
    let v = srgb_encode(tonemap.curve(x)).clamp(0.0, 1.0);
    (v * 255.0).round() as u8
}

/// Writes `img` to `path`, the format chosen by the extension (case-insensitive):
/// `.exr`: 32-bit float RGB, linear, the pixels exactly (`exposure` and
/// `tonemap` ignored); `.png`: 8-bit sRGB after exposure (stops) and the tone
/// curve (see the module documentation). Any other extension is an error naming
/// the path and the supported ones. The write is atomic (temporary file in the
/// same folder, then renamed); the folder must exist.
pub fn write_image(
    img: &Image,
    path: &Path,
    exposure: f32,
    tonemap: Tonemap,
) -> Result<(), ImageError> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let format = match ext.as_str() {
        "exr" => Format::Exr,
        "png" => Format::Png,
        _ => {
            return Err(ImageError::UnsupportedExtension {
                path: path.to_path_buf(),
                ext,
            });
        }
    };
    check_size(
        path,
        img.width,
        img.height,
        img.pixels.len(),
        pixel_count(img.width, img.height),
        "pixels",
    )?;
    match format {
        Format::Png => write_png_rgb8(
            path,
            img.width,
            img.height,
            &img.to_srgb8(exposure, tonemap),
        ),
        Format::Exr => {
            let mut bytes = Vec::with_capacity(img.pixels.len() * 12);
            for p in &img.pixels {
                for c in p.to_array() {
                    bytes.extend_from_slice(&c.to_ne_bytes());
                }
            }
            write_atomically(path, |w| {
                OpenExrEncoder::new(w)
                    .write_image(&bytes, img.width, img.height, ExtendedColorType::Rgb32F)
                    .map_err(|source| ImageError::Encode {
                        path: path.to_path_buf(),
                        source,
                    })
            })
        }
    }
}

enum Format {
    Png,
    Exr,
}

/// Writes 8-bit RGB bytes (row-major, `width * height * 3` of them) as a PNG,
/// whatever the extension, atomically like [`write_image`]. For images made
/// elsewhere (false-colour maps).
pub fn write_png_rgb8(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), ImageError> {
    check_size(
        path,
        width,
        height,
        rgb.len(),
        pixel_count(width, height) * 3,
        "bytes",
    )?;
    write_atomically(path, |w| {
        PngEncoder::new(w)
            .write_image(rgb, width, height, ExtendedColorType::Rgb8)
            .map_err(|source| ImageError::Encode {
                path: path.to_path_buf(),
                source,
            })
    })
}

fn check_size(
    path: &Path,
    width: u32,
    height: u32,
    got: usize,
    want: usize,
    what: &str,
) -> Result<(), ImageError> {
    let reason = if width == 0 || height == 0 {
        format!("a {width}x{height} image is empty")
    } else if got != want {
        format!("a {width}x{height} image needs {want} {what}, got {got}")
    } else {
        return Ok(());
    };
    Err(ImageError::InvalidImage {
        path: path.to_path_buf(),
        reason,
    })
}

/// Writes `bytes` to `path` whole or not at all (a temporary file beside it,
/// renamed over it): the text files of the reports (CSV, JSON, HTML).
pub fn write_bytes_atomically(path: &Path, bytes: &[u8]) -> Result<(), ImageError> {
    write_atomically(path, |w| {
        w.write_all(bytes).map_err(|source| ImageError::Write {
            path: path.to_path_buf(),
            source,
        })
    })
}

/// Runs `write` on a fresh temporary file `.NAME.tmp-PID-N` beside `path`,
/// syncs it and renames it over `path`. On any error the temporary file is
/// removed and `path` is untouched. Public for the writers that stream a
/// file rather than build it in memory (the part file, `parts`).
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> Result<(), ImageError>,
) -> Result<(), ImageError> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let io_err = |source| ImageError::Write {
        path: path.to_path_buf(),
        source,
    };
    let Some(name) = path.file_name() else {
        return Err(ImageError::InvalidImage {
            path: path.to_path_buf(),
            reason: "the path names no file".into(),
        });
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(format!(
        ".{}.tmp-{}-{n}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let file = match File::create_new(&tmp) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::NotFound && !dir.is_dir() => {
            return Err(ImageError::MissingFolder {
                path: path.to_path_buf(),
                dir: dir.to_path_buf(),
            });
        }
        Err(e) => return Err(io_err(e)),
    };
    let result = (|| {
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        w.flush().map_err(io_err)?;
        let file = w.into_inner().map_err(|e| io_err(e.into_error()))?;
        file.sync_all().map_err(io_err)?;
        drop(file);
        fs::rename(&tmp, path).map_err(io_err)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Reads an RGB or RGBA EXR (float or half samples; alpha is dropped) as a
/// linear image, e.g. a Mitsuba reference. The first RGB layer is used.
pub fn read_exr(path: &Path) -> Result<Image, ImageError> {
    let file = File::open(path).map_err(|source| ImageError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let decode_err = |source| ImageError::Decode {
        path: path.to_path_buf(),
        source,
    };
    let decoder = OpenExrDecoder::with_alpha_preference(BufReader::new(file), Some(false))
        .map_err(decode_err)?;
    let rgb = DynamicImage::from_decoder(decoder)
        .map_err(decode_err)?
        .into_rgb32f();
    let (width, height) = rgb.dimensions();
    let pixels = rgb.pixels().map(|p| Vec3::from_array(p.0)).collect();
    Ok(Image {
        width,
        height,
        pixels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two pixels of luminance 0.5 and 2 (grey): log-average 1, so the
    /// exposure is log₂ 0.18 = −2.4739 stops; a black pixel and a NaN one
    /// change nothing; an all-black image gets 0.
    #[test]
    fn key_exposure_maps_the_log_average_to_middle_grey() {
        let img = Image::from_pixels(
            4,
            1,
            vec![
                Vec3::splat(0.5),
                Vec3::splat(2.0),
                Vec3::ZERO,
                Vec3::splat(f32::NAN),
            ],
        );
        let e = key_exposure(&img);
        assert!((f64::from(e) - 0.18f64.log2()).abs() < 1e-6, "{e}");
        assert!((f64::from(e) + 2.473931).abs() < 1e-5, "{e}");
        assert_eq!(key_exposure(&Image::filled(2, 2, Vec3::ZERO)), 0.0);
    }

    /// A fresh empty folder under the system's temporary folder, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> TempDir {
            let dir =
                std::env::temp_dir().join(format!("illum-image-test-{tag}-{}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            fs::create_dir_all(&dir).unwrap();
            TempDir(dir)
        }

        fn join(&self, name: &str) -> PathBuf {
            self.0.join(name)
        }

        /// The names of the files in the folder, sorted.
        fn names(&self) -> Vec<String> {
            let mut v: Vec<String> = fs::read_dir(&self.0)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            v.sort();
            v
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn srgb_transfer_hand_values() {
        assert_eq!(srgb_encode(0.0), 0.0);
        // At the threshold the power branch applies; both branches meet there
        // to about 1e-8 (12.92 · 0.0031308 = 0.040449936).
        assert!(
            close(srgb_encode(0.0031308), 0.040449936, 1e-7),
            "{}",
            srgb_encode(0.0031308)
        );
        assert!(close(srgb_encode(0.003), 12.92 * 0.003, 1e-15));
        assert!(
            close(srgb_encode(0.5), 0.735356983, 1e-8),
            "{}",
            srgb_encode(0.5)
        );
        assert!(close(srgb_encode(1.0), 1.0, 1e-12));
        // Bytes: 0.5 → 0.735357 · 255 = 187.516 → 188.
        assert_eq!(encode_channel(0.0, 0.0, Tonemap::Clamp), 0);
        assert_eq!(encode_channel(0.5, 0.0, Tonemap::Clamp), 188);
        assert_eq!(encode_channel(1.0, 0.0, Tonemap::Clamp), 255);
    }

    #[test]
    fn tone_curves() {
        assert_eq!(Tonemap::Clamp.curve(0.3), 0.3);
        assert_eq!(Tonemap::Clamp.curve(1.0), 1.0);
        assert_eq!(Tonemap::Clamp.curve(7.0), 1.0);
        assert_eq!(Tonemap::Reinhard.curve(1.0), 0.5);
        assert_eq!(Tonemap::Reinhard.curve(3.0), 0.75);
        assert_eq!(Tonemap::Reinhard.curve(0.0), 0.0);
        assert!(
            Tonemap::Reinhard.curve(1e30) < 1.0 + 1e-12
                && Tonemap::Reinhard.curve(1e30) > 1.0 - 1e-12
        );
        assert_eq!(Tonemap::Aces.curve(0.0), 0.0);
        // x = 1: 2.54 / 3.16; x = 0.5: 0.6425 / 1.0425.
        assert!(close(Tonemap::Aces.curve(1.0), 2.54 / 3.16, 1e-12));
        assert!(close(Tonemap::Aces.curve(0.5), 0.6425 / 1.0425, 1e-12));
        // The fit exceeds 1 from x ≈ 10.6 on (limit 2.51/2.43), so it is clamped.
        assert_eq!(Tonemap::Aces.curve(100.0), 1.0);
        assert_eq!(Tonemap::Aces.curve(f64::from(f32::MAX)), 1.0);
        assert_eq!(Tonemap::Aces.curve(1e200), 1.0);
        for t in Tonemap::ALL {
            let mut last = 0.0;
            for i in 0..2000 {
                let y = t.curve(f64::from(i) * 0.01);
                assert!(
                    (0.0..=1.0).contains(&y) && y >= last,
                    "{t} not monotone in [0, 1] at {i}"
                );
                last = y;
            }
        }
    }

    #[test]
    fn exposure_in_stops() {
        for t in Tonemap::ALL {
            for c in [0.01f32, 0.1, 0.3, 0.7, 2.0] {
                assert_eq!(
                    display_value(c, 1.0, t),
                    display_value(2.0 * c, 0.0, t),
                    "{t} at {c}"
                );
                assert_eq!(
                    display_value(c, -1.0, t),
                    display_value(0.5 * c, 0.0, t),
                    "{t} at {c}"
                );
                assert_eq!(
                    display_value(c, 3.0, t),
                    display_value(8.0 * c, 0.0, t),
                    "{t} at {c}"
                );
            }
        }
        let img = Image::filled(1, 1, Vec3::splat(0.2));
        assert_eq!(
            img.to_srgb8(1.0, Tonemap::Clamp),
            img.scale(2.0).to_srgb8(0.0, Tonemap::Clamp)
        );
    }

    #[test]
    fn nan_inf_negative_give_defined_bytes() {
        for t in Tonemap::ALL {
            assert_eq!(encode_channel(f32::NAN, 0.0, t), 0, "{t}");
            assert_eq!(encode_channel(-f32::NAN, 0.0, t), 0, "{t}");
            assert_eq!(encode_channel(f32::INFINITY, 0.0, t), 255, "{t}");
            assert_eq!(encode_channel(f32::NEG_INFINITY, 0.0, t), 0, "{t}");
            assert_eq!(encode_channel(-1.0, 0.0, t), 0, "{t}");
            assert_eq!(encode_channel(-0.0, 0.0, t), 0, "{t}");
            assert_eq!(encode_channel(f32::MAX, 0.0, t), 255, "{t}");
            assert_eq!(
                encode_channel(f32::MAX, 1000.0, t),
                255,
                "{t}: overflow to +inf"
            );
            assert_eq!(encode_channel(0.0, f32::INFINITY, t), 0, "{t}: 0 · inf");
            assert_eq!(
                encode_channel(f32::INFINITY, f32::NEG_INFINITY, t),
                0,
                "{t}: inf · 0"
            );
            assert_eq!(encode_channel(1.0, f32::NAN, t), 0, "{t}: NaN exposure");
        }
        let img = Image::from_pixels(
            2,
            1,
            vec![
                Vec3::new(f32::NAN, f32::INFINITY, -3.0),
                Vec3::new(0.0, 1.0, f32::NEG_INFINITY),
            ],
        );
        assert_eq!(
            img.to_srgb8(0.0, Tonemap::Reinhard),
            vec![0, 255, 0, 0, 188, 0]
        );
    }

    #[test]
    fn tonemap_names() {
        for t in Tonemap::ALL {
            assert_eq!(t.to_string().parse::<Tonemap>(), Ok(t));
        }
        assert_eq!("ACES".parse::<Tonemap>(), Ok(Tonemap::Aces));
        assert_eq!(" reinhard ".parse::<Tonemap>(), Ok(Tonemap::Reinhard));
        let e = "filmic".parse::<Tonemap>().unwrap_err();
        assert!(
            e.to_string().contains("\"filmic\"")
                && e.to_string().contains("clamp, reinhard or aces"),
            "{e}"
        );
        assert_eq!(Tonemap::default(), Tonemap::Clamp);
    }

    #[test]
    fn image_basics() {
        let mut img = Image::new(3, 2);
        assert_eq!(img.pixels.len(), 6);
        img.set(2, 1, Vec3::new(6.0, 12.0, 18.0));
        assert_eq!(img.get(2, 1), Vec3::new(6.0, 12.0, 18.0));
        assert_eq!(
            img.pixels[5],
            Vec3::new(6.0, 12.0, 18.0),
            "row-major, (0, 0) first"
        );
        assert_eq!(img.mean(), Vec3::new(1.0, 2.0, 3.0));
        let b = Image::from_fn(3, 2, |x, y| Vec3::splat((x + 10 * y) as f32));
        assert_eq!(b.get(1, 1), Vec3::splat(11.0));
        let d = img.sub(&b);
        assert_eq!(d.get(2, 1), Vec3::new(-6.0, 0.0, 6.0));
        assert_eq!(d.add(&b), img);
        assert_eq!(img.scale(0.5).get(2, 1), Vec3::new(3.0, 6.0, 9.0));
        assert_eq!(img.map(|p| p * 2.0).mean(), Vec3::new(2.0, 4.0, 6.0));
        assert_eq!(Image::new(0, 0).mean(), Vec3::ZERO);
        assert!(img.is_finite() && !Image::filled(1, 1, Vec3::NAN).is_finite());
    }

    #[test]
    #[should_panic(expected = "outside")]
    fn get_outside_panics() {
        Image::new(2, 2).get(2, 0);
    }

    #[test]
    fn exr_round_trip_is_bit_identical() {
        let dir = TempDir::new("exr");
        let path = dir.join("out.exr");
        let special = [
            0.0f32,
            -0.0,
            1.0,
            0.1,
            1e-42,
            3.4e38,
            -2.5,
            f32::INFINITY,
            1.0 / 3.0,
            18.387,
            6.75357,
        ];
        let img = Image::from_fn(5, 3, |x, y| {
            let i = (y * 5 + x) as usize;
            Vec3::new(
                special[i % special.len()],
                special[(i * 7 + 3) % special.len()],
                i as f32 * 0.123_456_79,
            )
        });
        // Exposure and tone curve are ignored for EXR.
        write_image(&img, &path, 5.0, Tonemap::Aces).unwrap();
        let back = read_exr(&path).unwrap();
        assert_eq!((back.width, back.height), (5, 3));
        for (a, b) in img.pixels.iter().zip(&back.pixels) {
            for (ca, cb) in a.to_array().iter().zip(b.to_array()) {
                assert_eq!(ca.to_bits(), cb.to_bits());
            }
        }
        assert_eq!(dir.names(), vec!["out.exr"], "no temporary file left");
    }

    #[test]
    fn read_rgba_exr_drops_alpha() {
        let dir = TempDir::new("rgba");
        let path = dir.join("rgba.exr");
        let data: Vec<f32> = vec![0.25, 0.5, 2.0, 0.5, 1e-3, 7.0, 0.0, 1.0];
        let buf = ::image::ImageBuffer::<::image::Rgba<f32>, _>::from_raw(2, 1, data).unwrap();
        buf.save(&path).unwrap();
        let back = read_exr(&path).unwrap();
        assert_eq!(
            back.pixels,
            vec![Vec3::new(0.25, 0.5, 2.0), Vec3::new(1e-3, 7.0, 0.0)]
        );
    }

    #[test]
    fn read_exr_errors_name_the_file() {
        let dir = TempDir::new("readerr");
        let missing = dir.join("missing.exr");
        let e = read_exr(&missing).unwrap_err();
        assert!(
            matches!(e, ImageError::Read { .. }) && e.to_string().contains("missing.exr"),
            "{e}"
        );
        let junk = dir.join("junk.exr");
        fs::write(&junk, b"not an exr file").unwrap();
        let e = read_exr(&junk).unwrap_err();
        assert!(
            matches!(e, ImageError::Decode { .. }) && e.to_string().contains("junk.exr"),
            "{e}"
        );
        // A PNG is not an EXR whatever it is called.
        let png = dir.join("png.exr");
        write_png_rgb8(&png, 1, 1, &[1, 2, 3]).unwrap();
        let e = read_exr(&png).unwrap_err();
        assert!(e.to_string().contains("png.exr"), "{e}");
    }

    #[test]
    fn png_decodes_to_expected_bytes() {
        let dir = TempDir::new("png");
        let path = dir.join("out.PNG");
        let img = Image::from_pixels(
            2,
            2,
            vec![
                Vec3::new(0.0, 0.5, 1.0),
                Vec3::new(2.0, -1.0, f32::NAN),
                Vec3::new(0.001, 0.0031308, 0.2),
                Vec3::splat(0.25),
            ],
        );
        write_image(&img, &path, 0.0, Tonemap::Clamp).unwrap();
        let back = ::image::open(&path).unwrap();
        assert_eq!(back.color(), ::image::ColorType::Rgb8);
        let bytes = back.into_rgb8().into_raw();
        // 0.001 → 12.92e-3 · 255 = 3.29 → 3; 0.0031308 → 10.31 → 10;
        // 0.2 → 0.484529 → 123.55 → 124; 0.25 → 0.537099 → 136.96 → 137.
        assert_eq!(
            bytes,
            vec![0, 188, 255, 255, 0, 0, 3, 10, 124, 137, 137, 137]
        );
        assert_eq!(bytes, img.to_srgb8(0.0, Tonemap::Clamp));
        // Reinhard at exposure +1: 0.25 → 0.5 → 1/3 → sRGB 0.612501 → 156.19 → 156.
        write_image(&img, &path, 1.0, Tonemap::Reinhard).unwrap();
        let bytes = ::image::open(&path).unwrap().into_rgb8().into_raw();
        assert_eq!(bytes[9..], [156, 156, 156]);
        assert_eq!(dir.names(), vec!["out.PNG"]);
    }

    #[test]
    fn write_png_rgb8_checks_length() {
        let dir = TempDir::new("rgb8");
        let path = dir.join("map.png");
        write_png_rgb8(&path, 2, 1, &[255, 0, 0, 0, 0, 255]).unwrap();
        assert_eq!(
            ::image::open(&path).unwrap().into_rgb8().into_raw(),
            vec![255, 0, 0, 0, 0, 255]
        );
        let e = write_png_rgb8(&path, 2, 2, &[0; 6]).unwrap_err();
        assert!(
            matches!(e, ImageError::InvalidImage { .. }) && e.to_string().contains("map.png"),
            "{e}"
        );
        let e = write_png_rgb8(&path, 0, 2, &[]).unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
        assert_eq!(
            ::image::open(&path).unwrap().into_rgb8().into_raw(),
            vec![255, 0, 0, 0, 0, 255]
        );
        assert_eq!(dir.names(), vec!["map.png"]);
    }

    #[test]
    fn unsupported_extension_names_path_and_formats() {
        let dir = TempDir::new("ext");
        for name in ["out.jpg", "out", "out.exr.bak"] {
            let e =
                write_image(&Image::new(1, 1), &dir.join(name), 0.0, Tonemap::Clamp).unwrap_err();
            let msg = e.to_string();
            assert!(
                matches!(e, ImageError::UnsupportedExtension { .. }),
                "{msg}"
            );
            assert!(
                msg.contains(name) && msg.contains(".png") && msg.contains(".exr"),
                "{msg}"
            );
        }
        assert!(dir.names().is_empty());
    }

    #[test]
    fn missing_folder_is_named() {
        let dir = TempDir::new("nofolder");
        let target = dir.join("no/such/folder/out.png");
        let e = write_image(&Image::new(1, 1), &target, 0.0, Tonemap::Clamp).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, ImageError::MissingFolder { .. }), "{msg}");
        assert!(
            msg.contains("no/such/folder") && msg.contains("out.png"),
            "{msg}"
        );
        assert!(dir.names().is_empty());
    }

    #[test]
    fn failed_write_keeps_target_and_removes_temp() {
        let dir = TempDir::new("atomic");
        let target = dir.join("keep.png");
        fs::write(&target, b"old contents").unwrap();
        // The writer fails half way, after bytes reached the temporary file.
        let e = write_atomically(&target, |w| {
            w.write_all(&[0u8; 100_000]).unwrap();
            Err(ImageError::InvalidImage {
                path: target.clone(),
                reason: "simulated failure".into(),
            })
        })
        .unwrap_err();
        assert!(e.to_string().contains("simulated failure"));
        assert_eq!(fs::read(&target).unwrap(), b"old contents");
        assert_eq!(dir.names(), vec!["keep.png"]);
        // A target that is a folder: the rename fails, the temporary file goes.
        let sub = dir.join("sub.png");
        fs::create_dir(&sub).unwrap();
        let e = write_image(&Image::new(2, 2), &sub, 0.0, Tonemap::Clamp).unwrap_err();
        assert!(
            matches!(e, ImageError::Write { .. }) && e.to_string().contains("sub.png"),
            "{e}"
        );
        assert_eq!(dir.names(), vec!["keep.png", "sub.png"]);
        assert!(sub.is_dir());
        // A successful write replaces the target.
        write_image(
            &Image::filled(1, 1, Vec3::ONE),
            &target,
            0.0,
            Tonemap::Clamp,
        )
        .unwrap();
        assert_eq!(
            ::image::open(&target).unwrap().into_rgb8().into_raw(),
            vec![255, 255, 255]
        );
        assert_eq!(dir.names(), vec!["keep.png", "sub.png"]);
    }

    #[test]
    fn mismatched_pixels_are_an_error() {
        let dir = TempDir::new("mismatch");
        let img = Image {
            width: 2,
            height: 2,
            pixels: vec![Vec3::ZERO; 3],
        };
        let e = write_image(&img, &dir.join("bad.exr"), 0.0, Tonemap::Clamp).unwrap_err();
        assert!(
            e.to_string().contains("bad.exr") && e.to_string().contains("4 pixels, got 3"),
            "{e}"
        );
        assert!(dir.names().is_empty());
    }
}
