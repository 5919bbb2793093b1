//! Parts of a render and their merge: `illum render SCENE --samples A..B -o
//! PART.npz` (or `--part K/N`) renders sample indices A..B−1 of every pixel,
//! the very samples a full render draws at those indices, and `illum merge
//! PART... -o OUT.exr` adds the parts' exact sums (`sample_sum`) and writes the
//! image and its variance, bit for bit those of the one-process render, and
//! the sidecar NAME.json that lets `illum sweep --reference` and `illum
//! compare --reference` use the merged image as a reference
//! ([`merged_reference`]).
//!
//! # The part file
//! A NumPy `.npz` (`npz`: a zip of stored `.npy` arrays), chosen because
//! NumPy, and anything that reads zip and NumPy's simple array header, opens
//! it without illum (`numpy.load(PART)`), and because it holds exact 64-bit
//! words (an EXR holds no integers wide enough). Three arrays:
//! - `header`: uint8, the UTF-8 bytes of a JSON object ([`PartHeader`]):
//!   `format` ("illum part"), `version` (1), `illum_version`, `scene` (the
//!   path given, for messages only), `scene_hash` ("sha256:" and 64 hex
//!   digits, see [`scene_content_hash`]), `scene_files` (the files hashed),
//!   `settings` ([`PartSettings`]: every setting that shapes the image),
//!   `samples` ([A, B]: indices A..B−1), `sum_scale_bits` (64: `sum`'s unit
//!   is 2^−64), `sum_sq_scale_bits` (46: `sum_sq`'s unit is 2^−46),
//!   `dropped_samples`, `first_dropped` ([x, y] or null), `rays`;
//! - `sum`: uint64, shape (height, width, 3, K) with K 1 or 2: per pixel and
//!   channel the i128 Σ trunc(x · 2^64) as K two's complement words, low word
//!   first (the higher words, not stored, are the sign's extension);
//! - `sum_sq`: uint64, shape (height, width, 3, K) with K 1, 2 or 3: the
//!   unsigned 192-bit Σ trunc(x² · 2^46) as K words, lowest word first (the
//!   higher words, not stored, are 0).
//!
//! Each array's K is the fewest words that hold every value of the part
//! ([`words_needed`]), so a part stores no words that are all sign: a part of
//! the Cornell box at 256² and 16 spp is 72 bytes a pixel (K = 2 and 1), 4.7
//! MB, where fixed K = 2 and 3 (format version 1) made 120 bytes, 7.9 MB, and
//! its writing, reading and checksums cost in proportion (issue 16: the cost
//! of splitting).
//!
//! Written streamed ([`Part::write`]): the words are serialised from the
//! sums a piece at a time straight into the archive's entries, in a
//! temporary file renamed over the part's path once whole (no copy of the
//! file is made in memory: at 256² it is 4.7 MB, and in format version 1 it
//! was 7.9 MB, built in three copies, issue 16). Read likewise: each array's
//! data goes straight from the file into its buffer, and the merge adds each
//! part's words to its totals as it decodes them, in a loop made for the
//! arrays' word counts (`Words::add_to`).
//!
//! # The merge's rules
//! Every part must have the same `format`, `version`, `illum_version`,
//! units, `scene_hash` and settings as the first one named; their
//! sample ranges, in any order, must tile 0..spp: no overlap, no gap, the
//! start 0 and the end spp each in a part. Each refusal names the files.
//! Parts rendered by different builds of illum with the same version may
//! still differ (the version is the crate's, not a commit's): render all
//! parts with one build.

pub mod merged_reference;

use crate::image::{Image, ImageError, write_atomically};
use crate::npz::{self, Array, NpzReader};
use crate::render::{Mode, RenderStats, render_sums};
use crate::sample_sum::{SUM_SCALE_BITS, SUM_SQ_SCALE_BITS, SampleSum};
use crate::scene::{Model, Scene, Shading, Shape};
use crate::world::World;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::fs::File;
use std::io::{self, BufReader, Cursor, Seek, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

/// The header's `format`.
pub const FORMAT: &str = "illum part";
/// The header's `version`.
pub const VERSION: u32 = 2;

/// Every setting that shapes the image; two parts merge only if theirs are
/// equal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartSettings {
    /// "local" or "global".
    pub mode: String,
    pub width: u32,
    pub height: u32,
    /// The whole render's spp (not the part's).
    pub spp: u32,
    pub max_depth: i32,
    pub rr_depth: u32,
    /// "none", "flat", "gouraud" or "phong".
    pub shading: String,
    pub shadows: bool,
    pub light_samples: u32,
    pub seed: u64,
    /// "independent" or "sobol".
    pub sampler: String,
    pub keep_coefficients: bool,
    /// "physical" or "classic", as rendered (the global mode is always physical).
    pub model: String,
}

impl PartSettings {
    /// The settings of `scene` rendered in `mode`.
    pub fn of(scene: &Scene, mode: Mode) -> PartSettings {
        let r = &scene.render;
        PartSettings {
            mode: mode.name().into(),
            width: r.width,
            height: r.height,
            spp: r.spp,
            max_depth: r.max_depth,
            rr_depth: r.rr_depth,
            shading: match r.shading {
                Shading::None => "none",
                Shading::Flat => "flat",
                Shading::Gouraud => "gouraud",
                Shading::Phong => "phong",
            }
            .into(),
            shadows: r.shadows,
            light_samples: r.light_samples,
            seed: r.seed,
            sampler: r.sampler.name().into(),
            keep_coefficients: scene.keep_coefficients,
            model: match (mode, scene.model) {
                (Mode::Global, _) | (_, Model::Physical) => "physical",
                (Mode::Local, Model::Classic) => "classic",
            }
            .into(),
        }
    }
}

/// The part file's `header` array, as JSON (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartHeader {
    pub format: String,
    pub version: u32,
    pub illum_version: String,
    pub scene: String,
    pub scene_hash: String,
    pub scene_files: Vec<String>,
    pub settings: PartSettings,
    /// [A, B]: sample indices A..B−1.
    pub samples: [u32; 2],
    /// 64: `sum` is in units of 2^−64.
    pub sum_scale_bits: u32,
    /// 46: `sum_sq` is in units of 2^−46.
    pub sum_sq_scale_bits: u32,
    pub dropped_samples: u64,
    pub first_dropped: Option<[u32; 2]>,
    pub rays: u64,
}

/// A part: its header and its sums, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    pub header: PartHeader,
    pub sums: Vec<SampleSum>,
}

/// The sample range a `--samples A..B` or `--part K/N` asks for, for a render
/// of `spp` samples; `None` for neither. The errors name the flag and say the
/// rule: A < B ≤ spp; 1 ≤ K ≤ N ≤ spp (K counts from 1), part K being
/// floor((K−1)·spp/N)..floor(K·spp/N).
pub fn requested_samples(
    samples: Option<&str>,
    part: Option<&str>,
    spp: u32,
) -> Result<Option<Range<u32>>, String> {
    match (samples, part) {
        (Some(text), _) => parse_samples(text, spp).map(Some),
        (None, Some(text)) => parse_part(text, spp).map(Some),
        (None, None) => Ok(None),
    }
}

/// The two numbers of `text` on either side of its first `separator`
/// (spaces around each allowed), or `malformed()`.
fn parse_pair(
    text: &str,
    separator: &str,
    malformed: impl Fn() -> String,
) -> Result<(u32, u32), String> {
    let (a, b) = text.split_once(separator).ok_or_else(&malformed)?;
    Ok((
        a.trim().parse().map_err(|_| malformed())?,
        b.trim().parse().map_err(|_| malformed())?,
    ))
}

fn parse_samples(text: &str, spp: u32) -> Result<Range<u32>, String> {
    let (a, b) = parse_pair(text, "..", || {
        format!("--samples expects A..B (sample indices A to B−1, e.g. 0..256), got {text:?}")
    })?;
    if a >= b {
        return Err(format!(
            "--samples {text}: the range is empty (A must be below B)"
        ));
    }
    if b > spp {
        return Err(format!(
            "--samples {text}: B = {b} is beyond the render's spp {spp} (the samples are 0..{spp})"
        ));
    }
    Ok(a..b)
}

fn parse_part(text: &str, spp: u32) -> Result<Range<u32>, String> {
    let (k, n) = parse_pair(text, "/", || {
        format!("--part expects K/N (the K-th of N parts, from 1, e.g. 1/4), got {text:?}")
    })?;
    if n == 0 {
        return Err(format!("--part {text}: N must be at least 1"));
    }
    if n > spp {
        return Err(format!(
            "--part {text}: {spp} spp split into at most {spp} parts"
        ));
    }
    if k == 0 || k > n {
        return Err(format!(
            "--part {text}: K must be 1 to {n} (parts count from 1)"
        ));
    }
    let at = |i: u32| (u64::from(i) * u64::from(spp) / u64::from(n)) as u32;
    Ok(at(k - 1)..at(k))
}

/// The SHA-256 of what `scene` was read from, and the files hashed, in order:
/// the scene file, then per object in file order each mesh's OBJ file and,
/// for a mesh without a material of the scene's own, the MTL files its
/// `mtllib` lines name (relative to the OBJ, as the mesh loader reads them;
/// a missing one, which the loader warns about, enters as "missing"). Each
/// file enters as its length (u64, little-endian) and its bytes, so no two
/// different sets of contents hash alike; paths do not enter, so a copy of
/// the scene elsewhere (another machine) hashes the same.
pub fn scene_content_hash(scene: &Scene) -> Result<(String, Vec<PathBuf>), String> {
    let mut hash = Sha256::new();
    let mut files = Vec::new();
    let read = |path: &Path| {
        std::fs::read(path).map_err(|e| format!("cannot read {} to hash it: {e}", path.display()))
    };
    let add = |hash: &mut Sha256, bytes: Option<&[u8]>| match bytes {
        Some(b) => {
            hash.update((b.len() as u64).to_le_bytes());
            hash.update(b);
        }
        None => hash.update(u64::MAX.to_le_bytes()),
    };
    add(&mut hash, Some(&read(&scene.path)?));
    files.push(scene.path.clone());
    for object in &scene.objects {
        let Shape::Mesh { path, .. } = &object.shape else {
            continue;
        };
        let obj = read(path)?;
        add(&mut hash, Some(&obj));
        files.push(path.clone());
        if object.material.is_some() {
            continue;
        }
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        for line in String::from_utf8_lossy(&obj).lines() {
            let line = line.trim();
            if line.split_whitespace().next() != Some("mtllib") {
                continue;
            }
            let lib = dir.join(
                line.split_once(char::is_whitespace)
                    .unwrap_or_default()
                    .1
                    .trim(),
            );
            add(&mut hash, std::fs::read(&lib).ok().as_deref());
            files.push(lib);
        }
    }
    let hex: String = hash.finalize().iter().map(|b| format!("{b:02x}")).collect();
    Ok((format!("sha256:{hex}"), files))
}

/// Bytes per pixel a part render or a merge may hold at its peak: the
/// merge's, the totals' sums (128), one part's words as read (120) and the
/// image with its variance (24), and slack; a part render holds its sums
/// (128) and a piece of its words, the file being streamed. Measured (peak
/// RSS from 256² to 1024², AMD EPYC Zen 3): a merge 272 bytes a pixel, a
/// part 128 (before the file was streamed, 371 and 440).
pub const PART_PEAK_BYTES_PER_PIXEL: u64 = 320;

/// Refuses a part render or merge of `width` × `height` pixels that would
/// need more memory than `available` bytes (the machine's:
/// `render::machine_memory`).
pub fn check_part_memory(width: u32, height: u32, available: Option<u64>) -> Result<(), String> {
    crate::render::refuse_beyond_memory(
        u64::from(width) * u64::from(height) * PART_PEAK_BYTES_PER_PIXEL,
        available,
        || format!("parts too large for this machine: {width} × {height} pixels of sums"),
    )
}

/// Renders samples `samples` of `world` (built from `scene`) in `mode`, at
/// the scene's `[render]` settings.
pub fn render_part(
    scene: &Scene,
    world: &World,
    mode: Mode,
    samples: Range<u32>,
    on_row: &(dyn Fn() + Sync),
) -> Result<(Part, RenderStats), String> {
    let (scene_hash, files) = scene_content_hash(scene)?;
    let settings = crate::render::Settings::of(&scene.render);
    let (sums, stats) = render_sums(world, &settings, mode, samples.clone(), on_row);
    let header = PartHeader {
        format: FORMAT.into(),
        version: VERSION,
        illum_version: env!("CARGO_PKG_VERSION").into(),
        scene: scene.path.display().to_string(),
        scene_hash,
        scene_files: files.iter().map(|f| f.display().to_string()).collect(),
        settings: PartSettings::of(scene, mode),
        samples: [samples.start, samples.end],
        sum_scale_bits: SUM_SCALE_BITS,
        sum_sq_scale_bits: SUM_SQ_SCALE_BITS,
        dropped_samples: stats.non_finite_samples,
        first_dropped: stats.first_non_finite.map(|(x, y)| [x, y]),
        rays: stats.rays,
    };
    Ok((Part { header, sums }, stats))
}

/// Pixels serialised at a time into one piece of a word array: 1024 pixels
/// are at most 48 KiB of `sum`, 72 KiB of `sum_sq`, each piece larger than
/// the file's `BufWriter` (8 KiB), which so passes it on to the file at once.
const PIXELS_PER_PIECE: usize = 1024;

/// Which of a pixel's sums a word array holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Sums {
    /// `sum`: per channel the i128, two's complement (at most 2 words).
    Sum,
    /// `sum_sq`: per channel the 192-bit unsigned sum (at most 3 words).
    SumSq,
}

impl Sums {
    /// The most words a channel's value takes.
    fn max_words(self) -> usize {
        match self {
            Sums::Sum => 2,
            Sums::SumSq => 3,
        }
    }

    /// The channel `c`'s value of `p` as its 3 words (lowest first), the
    /// words beyond [`Sums::max_words`] the sign's extension (`Sum`) or 0.
    fn words(self, p: &SampleSum, c: usize) -> [u64; 3] {
        match self {
            Sums::Sum => {
                let v = p.sum[c];
                [v as u64, (v >> 64) as u64, (v >> 127) as u64]
            }
            Sums::SumSq => {
                let low = p.sum_sq_low[c];
                [low as u64, (low >> 64) as u64, p.sum_sq_high[c]]
            }
        }
    }

    /// The words a channel's value needs: the fewest K whose words beyond
    /// the K-th are those that K words imply (the sign's extension of the
    /// K-th word's top bit for `Sum`, 0 for `SumSq`).
    fn words_of_value(self, w: [u64; 3]) -> usize {
        let implied = |k: usize| match self {
            Sums::Sum => ((w[k - 1] as i64) >> 63) as u64,
            Sums::SumSq => 0,
        };
        (1..self.max_words())
            .find(|&k| w[k..].iter().all(|&x| x == implied(k)))
            .unwrap_or(self.max_words())
    }
}

/// The fewest words a channel (the K of the array's shape) that hold every
/// value of `sums` in the array `which` (1 for no pixels).
fn words_needed(sums: &[SampleSum], which: Sums) -> usize {
    let mut k = 1;
    for p in sums {
        for c in 0..3 {
            k = k.max(which.words_of_value(which.words(p, c)));
        }
        if k == which.max_words() {
            break;
        }
    }
    k
}

/// One of a part's word arrays (`sum`, `sum_sq`), serialised from the sums
/// a piece at a time ([`PIXELS_PER_PIECE`]) as the archive is written: no
/// copy of the words is made in memory.
struct SumWords<'a> {
    /// (height, width, 3, K): K words a channel.
    shape: [usize; 4],
    sums: &'a [SampleSum],
    which: Sums,
}

impl npz::NpyArray for SumWords<'_> {
    fn descr(&self) -> &str {
        "<u8"
    }

    fn shape(&self) -> &[usize] {
        &self.shape
    }

    fn write_data(&self, out: &mut dyn Write) -> io::Result<()> {
        let k = self.shape[3];
        let pixel_bytes = 3 * k * 8;
        let mut piece = vec![0u8; PIXELS_PER_PIECE * pixel_bytes];
        for pixels in self.sums.chunks(PIXELS_PER_PIECE) {
            let piece = &mut piece[..pixels.len() * pixel_bytes];
            let sum = |p: &SampleSum, c| Sums::Sum.words(p, c);
            let sum_sq = |p: &SampleSum, c| Sums::SumSq.words(p, c);
            match (self.which, k) {
                (Sums::Sum, 1) => serialise::<1>(pixels, sum, piece),
                (Sums::Sum, _) => serialise::<2>(pixels, sum, piece),
                (Sums::SumSq, 1) => serialise::<1>(pixels, sum_sq, piece),
                (Sums::SumSq, 2) => serialise::<2>(pixels, sum_sq, piece),
                (Sums::SumSq, _) => serialise::<3>(pixels, sum_sq, piece),
            }
            out.write_all(piece)?;
        }
        Ok(())
    }
}

/// The first `K` words of each channel of `pixels` (`words` gives a
/// channel's 3), as little-endian u64 into `piece` (3 × K × 8 bytes a pixel).
/// `K` a constant, so that the loop has no loop over words.
#[inline(always)]
fn serialise<const K: usize>(
    pixels: &[SampleSum],
    words: impl Fn(&SampleSum, usize) -> [u64; 3],
    piece: &mut [u8],
) {
    for (p, bytes) in pixels.iter().zip(piece.chunks_exact_mut(3 * K * 8)) {
        for c in 0..3 {
            let w = words(p, c);
            for (i, word) in w.iter().take(K).enumerate() {
                let at = 8 * (K * c + i);
                bytes[at..at + 8].copy_from_slice(&word.to_le_bytes());
            }
        }
    }
}

/// Word `i` of a word array's bytes (little-endian u64).
#[inline(always)]
fn word(bytes: &[u8], i: usize) -> u64 {
    u64::from_le_bytes(bytes[8 * i..8 * i + 8].try_into().expect("8 bytes"))
}

/// A pixel's sums from its words in the file: `sum`'s 3 × `KS` and
/// `sum_sq`'s 3 × `KQ` words (the inverse of [`SumWords`]: the words not
/// stored are the sign's extension for `sum`, 0 for `sum_sq`). The word
/// counts are constants, so that the merge's loop over a part's pixels has
/// no loop over words.
#[inline(always)]
fn pixel_of_words<const KS: usize, const KQ: usize>(sum: &[u8], sum_sq: &[u8]) -> SampleSum {
    let mut p = SampleSum::default();
    for c in 0..3 {
        let low = word(sum, KS * c);
        let high = if KS == 2 {
            word(sum, KS * c + 1)
        } else {
            ((low as i64) >> 63) as u64
        };
        p.sum[c] = (u128::from(low) | u128::from(high) << 64) as i128;
        let q0 = word(sum_sq, KQ * c);
        let q1 = if KQ >= 2 { word(sum_sq, KQ * c + 1) } else { 0 };
        p.sum_sq_low[c] = u128::from(q0) | u128::from(q1) << 64;
        p.sum_sq_high[c] = if KQ == 3 { word(sum_sq, KQ * c + 2) } else { 0 };
    }
    p
}

impl Part {
    /// Writes the part's `.npz` to `out` (see the module documentation), the
    /// sums serialised straight into the archive's entries; returns `out`.
    /// Sums that do not fill the header's image are refused (`InvalidInput`).
    pub fn write_npz<W: Write + Seek>(&self, out: W) -> io::Result<W> {
        let s = &self.header.settings;
        let (h, w) = (s.height as usize, s.width as usize);
        if self.sums.len() != h * w {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "{} pixels of sums for the header's {w} × {h} image",
                    self.sums.len()
                ),
            ));
        }
        let header = Array::bytes(serde_json::to_vec_pretty(&self.header)?);
        let words = |which| SumWords {
            shape: [h, w, 3, words_needed(&self.sums, which)],
            sums: &self.sums,
            which,
        };
        let (sum, sum_sq) = (words(Sums::Sum), words(Sums::SumSq));
        npz::write_npz(
            out,
            &[("header", &header), ("sum", &sum), ("sum_sq", &sum_sq)],
        )
    }

    /// The `.npz` file's bytes, in memory ([`Part::write_npz`] to a buffer).
    pub fn to_npz(&self) -> Vec<u8> {
        self.write_npz(Cursor::new(Vec::new()))
            .expect("writing to memory the sums of the header's image")
            .into_inner()
    }

    /// Writes the part file, whole or not at all: streamed to a temporary
    /// file beside `path`, synced and renamed over it (`write_atomically`);
    /// on an error, which names `path`, no file is left.
    pub fn write(&self, path: &Path) -> Result<(), ImageError> {
        write_atomically(path, |w| {
            self.write_npz(w)
                .map(drop)
                .map_err(|source| ImageError::Write {
                    path: path.to_path_buf(),
                    source,
                })
        })
    }
}

/// Reads a part file's header; the error names the file.
pub fn read_header(path: &Path) -> Result<PartHeader, String> {
    header_of(path, &mut open_part(path)?)
}

/// The part file at `path`, opened (its zip directory read); the error names the file.
fn open_part(path: &Path) -> Result<NpzReader<BufReader<File>>, String> {
    let file = File::open(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    NpzReader::new(BufReader::new(file))
        .map_err(|e| format!("{}: not an illum part file ({e})", path.display()))
}

/// The array `name` of the part file `npz` at `path`; the error names the file.
fn part_array(
    path: &Path,
    npz: &mut NpzReader<BufReader<File>>,
    name: &str,
) -> Result<Array, String> {
    npz.array(name)
        .map_err(|e| format!("{}: not an illum part file ({e})", path.display()))
}

/// The header of the part file `npz` at `path`, checked (format, version,
/// units, image size); the error names the file.
fn header_of(path: &Path, npz: &mut NpzReader<BufReader<File>>) -> Result<PartHeader, String> {
    let header = part_array(path, npz, "header")?;
    let header: PartHeader = serde_json::from_slice(&header.data).map_err(|e| {
        format!(
            "{}: not an illum part file (its header: {e})",
            path.display()
        )
    })?;
    if header.format != FORMAT
        || header.version != VERSION
        || header.sum_scale_bits != SUM_SCALE_BITS
        || header.sum_sq_scale_bits != SUM_SQ_SCALE_BITS
    {
        return Err(format!(
            "{}: a part file of format {:?} version {} with sums in units of 2^-{} and 2^-{}; this illum reads {FORMAT:?} version {VERSION}, units of 2^-{SUM_SCALE_BITS} and 2^-{SUM_SQ_SCALE_BITS}",
            path.display(),
            header.format,
            header.version,
            header.sum_scale_bits,
            header.sum_sq_scale_bits
        ));
    }
    let s = &header.settings;
    let pixels = u64::from(s.width) * u64::from(s.height);
    if pixels == 0 || pixels > 1 << 28 {
        return Err(format!(
            "{}: its header's image is {} × {} pixels",
            path.display(),
            s.width,
            s.height
        ));
    }
    Ok(header)
}

/// A part file's word arrays, read: their bytes (`sum`, `sum_sq`) and the
/// words a channel of each (the K of their shapes).
struct Words {
    sum: Vec<u8>,
    k_sum: usize,
    sum_sq: Vec<u8>,
    k_sq: usize,
}

impl Words {
    fn new() -> Words {
        Words {
            sum: Vec::new(),
            k_sum: 2,
            sum_sq: Vec::new(),
            k_sq: 3,
        }
    }

    /// Adds each pixel's sums to `totals` (row-major, one a pixel), and
    /// says whether no sum overflowed (see [`SampleSum::try_add`]).
    fn add_to(&self, totals: &mut [SampleSum]) -> bool {
        fn each<const KS: usize, const KQ: usize>(words: &Words, totals: &mut [SampleSum]) -> bool {
            let sums = words.sum.chunks_exact(3 * 8 * KS);
            let squares = words.sum_sq.chunks_exact(3 * 8 * KQ);
            let mut ok = true;
            for (total, (v, q)) in totals.iter_mut().zip(sums.zip(squares)) {
                ok &= total.try_add(&pixel_of_words::<KS, KQ>(v, q));
            }
            ok
        }
        // `read_words` accepts K_sum 1 or 2 and K_sq 1 to 3 only.
        match (self.k_sum, self.k_sq) {
            (1, 1) => each::<1, 1>(self, totals),
            (1, 2) => each::<1, 2>(self, totals),
            (1, _) => each::<1, 3>(self, totals),
            (_, 1) => each::<2, 1>(self, totals),
            (_, 2) => each::<2, 2>(self, totals),
            (_, _) => each::<2, 3>(self, totals),
        }
    }
}

/// A part file's header, its two word arrays read into `words` (their
/// memory reused, see `npz::read_npy_into`) and checked against the header's
/// image; the error names the file and the array.
fn read_words(path: &Path, words: &mut Words) -> Result<PartHeader, String> {
    let mut npz = open_part(path)?;
    let header = header_of(path, &mut npz)?;
    let s = &header.settings;
    let (h, w) = (s.height as usize, s.width as usize);
    for (name, which, data, k) in [
        ("sum", Sums::Sum, &mut words.sum, &mut words.k_sum),
        ("sum_sq", Sums::SumSq, &mut words.sum_sq, &mut words.k_sq),
    ] {
        let array = npz
            .array_into(name, data)
            .map_err(|e| format!("{}: not an illum part file ({e})", path.display()))?;
        let max = which.max_words();
        match array.shape[..] {
            [ah, aw, 3, ak]
                if array.descr == "<u8" && (ah, aw) == (h, w) && (1..=max).contains(&ak) =>
            {
                *k = ak
            }
            _ => {
                return Err(format!(
                    "{}: array {name} is {} of shape {:?}; the header's {w} × {h} image needs uint64 (<u8) of shape [{h}, {w}, 3, K], K from 1 to {max}",
                    path.display(),
                    array.descr,
                    array.shape
                ));
            }
        }
    }
    Ok(header)
}

/// Reads a whole part file; the error names the file and the array.
pub fn read_part(path: &Path) -> Result<Part, String> {
    let mut words = Words::new();
    let header = read_words(path, &mut words)?;
    // Added to zeros, a part's sums are its sums; they cannot overflow.
    let mut sums = vec![SampleSum::default(); words.sum.len() / (3 * 8 * words.k_sum)];
    words.add_to(&mut sums);
    Ok(Part { header, sums })
}

/// A merged render: the image, its variance, the first part's header (its
/// settings) and the totals of the parts' counts.
pub struct Merged {
    pub image: Image,
    pub variance: Image,
    pub header: PartHeader,
    pub dropped_samples: u64,
    /// The first pixel (row-major) that dropped a sample, in any part.
    pub first_dropped: Option<[u32; 2]>,
    pub rays: u64,
}

/// Checks that the parts at `paths` make one render (see the module
/// documentation) and merges them; the errors name the files.
pub fn merge(paths: &[PathBuf]) -> Result<Merged, String> {
    let first_path = paths.first().ok_or("no part files to merge")?;
    let headers = paths
        .iter()
        .map(|p| read_header(p))
        .collect::<Result<Vec<_>, _>>()?;
    let first = &headers[0];
    for (path, h) in paths.iter().zip(&headers).skip(1) {
        check_same_render(first_path, first, path, h)?;
    }
    check_tiling(paths, &headers)?;
    check_part_memory(
        first.settings.width,
        first.settings.height,
        crate::render::machine_memory(),
    )?;

    let s = &first.settings;
    let mut sums = vec![SampleSum::default(); s.width as usize * s.height as usize];
    let (mut dropped, mut first_dropped, mut rays) = (0u64, None, 0u64);
    // Each part's words are read into the same two buffers and added to the
    // totals as they are decoded: no part's sums are built in memory.
    let mut words = Words::new();
    for (path, h) in paths.iter().zip(&headers) {
        let header = read_words(path, &mut words)?;
        if &header != h {
            return Err(format!(
                "{}: the file changed while it was merged",
                path.display()
            ));
        }
        if !words.add_to(&mut sums) {
            return Err(format!(
                "{}: its sums overflow the merge's (not sums illum rendered)",
                path.display()
            ));
        }
        dropped += h.dropped_samples;
        rays += h.rays;
        let row_major = |p: [u32; 2]| (p[1], p[0]);
        first_dropped = match (first_dropped, h.first_dropped) {
            (Some(a), Some(b)) => Some(if row_major(b) < row_major(a) { b } else { a }),
            (a, b) => a.or(b),
        };
    }
    let spp = s.spp;
    let image = Image::from_pixels(
        s.width,
        s.height,
        sums.iter().map(|p| p.mean(spp)).collect(),
    );
    let variance = Image::from_pixels(
        s.width,
        s.height,
        sums.iter().map(|p| p.variance(spp)).collect(),
    );
    Ok(Merged {
        image,
        variance,
        header: first.clone(),
        dropped_samples: dropped,
        first_dropped,
        rays,
    })
}

/// Refuses two parts of different builds, scenes or settings, naming both
/// files and the first difference.
fn check_same_render(
    a_path: &Path,
    a: &PartHeader,
    b_path: &Path,
    b: &PartHeader,
) -> Result<(), String> {
    let (a_name, b_name) = (a_path.display(), b_path.display());
    if a.illum_version != b.illum_version {
        return Err(format!(
            "cannot merge {a_name} and {b_name}: rendered by illum {} and {}",
            a.illum_version, b.illum_version
        ));
    }
    if a.scene_hash != b.scene_hash {
        return Err(format!(
            "cannot merge {a_name} and {b_name}: parts of different scenes (the content of {} and {} differs: {} against {})",
            a.scene, b.scene, a.scene_hash, b.scene_hash
        ));
    }
    if a.settings != b.settings {
        let (sa, sb) = (
            serde_json::to_value(&a.settings).expect("settings are JSON"),
            serde_json::to_value(&b.settings).expect("settings are JSON"),
        );
        let field = sa
            .as_object()
            .and_then(|o| o.iter().find(|(k, v)| sb.get(k.as_str()) != Some(v)))
            .map(|(k, v)| format!("{k} {v} against {}", sb[k.as_str()]))
            .unwrap_or_default();
        // Parts from before Sobol became the default (issue #13) say "independent".
        let hint = if a.settings.sampler != b.settings.sampler {
            "; the sampler is sobol unless --sampler says otherwise: render every part with the same --sampler"
        } else {
            ""
        };
        return Err(format!(
            "cannot merge {a_name} and {b_name}: parts of different settings ({field}){hint}"
        ));
    }
    Ok(())
}

/// Refuses ranges that do not tile 0..spp, naming the files.
fn check_tiling(paths: &[PathBuf], headers: &[PartHeader]) -> Result<(), String> {
    let spp = headers[0].settings.spp;
    let mut order: Vec<usize> = (0..headers.len()).collect();
    order.sort_by_key(|&i| (headers[i].samples, i));
    let range = |i: usize| {
        let [a, b] = headers[i].samples;
        format!("{} (samples {a}..{b})", paths[i].display())
    };
    for &i in &order {
        let [a, b] = headers[i].samples;
        if a >= b || b > spp {
            return Err(format!(
                "{}: its samples {a}..{b} are not a range within the render's 0..{spp}",
                paths[i].display()
            ));
        }
    }
    let first = order[0];
    if headers[first].samples[0] > 0 {
        return Err(format!(
            "cannot merge: samples 0..{} are in no part (the first, {}, starts at {})",
            headers[first].samples[0],
            range(first),
            headers[first].samples[0]
        ));
    }
    for pair in order.windows(2) {
        let (p, q) = (pair[0], pair[1]);
        let (end, start) = (headers[p].samples[1], headers[q].samples[0]);
        if start < end {
            return Err(format!(
                "cannot merge: {} and {} overlap (samples {start}..{} are in both)",
                range(p),
                range(q),
                end.min(headers[q].samples[1])
            ));
        }
        if start > end {
            return Err(format!(
                "cannot merge: samples {end}..{start} are in no part (a gap between {} and {})",
                range(p),
                range(q)
            ));
        }
    }
    let last = order[order.len() - 1];
    let end = headers[last].samples[1];
    if end < spp {
        return Err(format!(
            "cannot merge: samples {end}..{spp} are in no part (the last, {}, ends at {end}; the render has {spp} spp)",
            range(last)
        ));
    }
    Ok(())
}

/// Where `illum merge` writes the variance of the image at `image`:
/// beside it, `NAME.var.exr` (as the Mitsuba references in tests/references).
pub fn variance_path(image: &Path) -> PathBuf {
    let stem = image
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    image.with_file_name(format!("{stem}.var.exr"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_k_of_n_splits_evenly_from_1() {
        let ranges: Vec<_> = (1..=7)
            .map(|k| parse_part(&format!("{k}/7"), 1024).unwrap())
            .collect();
        assert_eq!(ranges[0], 0..146);
        assert_eq!(ranges[6].end, 1024);
        assert!(ranges.windows(2).all(|w| w[0].end == w[1].start));
        assert_eq!(parse_part("1/1", 5).unwrap(), 0..5);
        assert_eq!(parse_samples(" 3 .. 9", 16).unwrap(), 3..9);
    }

    /// A header of a `width` × `height` part, its other fields any.
    fn fake_header(width: u32, height: u32) -> PartHeader {
        PartHeader {
            format: FORMAT.into(),
            version: VERSION,
            illum_version: env!("CARGO_PKG_VERSION").into(),
            scene: "test.toml".into(),
            scene_hash: "sha256:0".into(),
            scene_files: vec![],
            settings: PartSettings {
                mode: "global".into(),
                width,
                height,
                spp: 1,
                max_depth: 8,
                rr_depth: 5,
                shading: "phong".into(),
                shadows: true,
                light_samples: 1,
                seed: 0,
                sampler: "independent".into(),
                keep_coefficients: false,
                model: "physical".into(),
            },
            samples: [0, 1],
            sum_scale_bits: SUM_SCALE_BITS,
            sum_sq_scale_bits: SUM_SQ_SCALE_BITS,
            dropped_samples: 0,
            first_dropped: None,
            rays: 0,
        }
    }

    /// A pixel whose channels are `sum` and `sum_sq` (the 192 bits as high
    /// u64 and low u128), every channel the same.
    fn pixel(sum: i128, high: u64, low: u128) -> SampleSum {
        SampleSum {
            sum: [sum; 3],
            sum_sq_low: [low; 3],
            sum_sq_high: [high; 3],
        }
    }

    /// Each array stores the fewest words that hold its values: `sum` one
    /// word for every i128 from −2^63 to 2^63 − 1, two beyond; `sum_sq` one
    /// word below 2^64, two below 2^128, three from there.
    #[test]
    fn a_part_stores_the_fewest_words_that_hold_its_sums() {
        let k = |p: SampleSum| {
            (
                words_needed(&[SampleSum::default(), p], Sums::Sum),
                words_needed(&[p, SampleSum::default()], Sums::SumSq),
            )
        };
        let min = i128::from(i64::MIN);
        let max = i128::from(i64::MAX);
        assert_eq!(k(SampleSum::default()), (1, 1));
        assert_eq!(k(pixel(-1, 0, u128::from(u64::MAX))), (1, 1));
        assert_eq!(k(pixel(min, 0, 1 << 64)), (1, 2));
        assert_eq!(k(pixel(max, 0, u128::MAX)), (1, 2));
        assert_eq!(k(pixel(min - 1, 1, 0)), (2, 3));
        assert_eq!(k(pixel(max + 1, u64::MAX, 5)), (2, 3));
        assert_eq!(k(pixel(i128::MIN, 0, 0)), (2, 1));
        assert_eq!(words_needed(&[], Sums::SumSq), 1);
        // One channel alone decides: the green one here.
        let mut p = SampleSum::default();
        p.sum[1] = max + 1;
        p.sum_sq_high[1] = 1;
        assert_eq!(k(p), (2, 3));
    }

    /// Written and read back, a part's sums are the same whatever words its
    /// arrays need, and the shapes say how many.
    #[test]
    fn sums_round_trip_through_the_file_in_any_word_count() {
        let values = [
            (0, 0, 0),
            (-1, 0, 7),
            (i128::from(i64::MIN), 0, u128::from(u64::MAX)),
            (i128::from(i64::MAX) + 1, 0, 1 << 64),
            (-(1 << 100), 0, u128::MAX),
            (i128::MAX, u64::MAX, u128::MAX),
            (i128::MIN, 1, 0),
        ];
        for (i, &(sum, high, low)) in values.iter().enumerate() {
            // Two pixels: the value and −value / a small square, so that
            // pixels of different widths share one array.
            let sums = vec![pixel(sum, high, low), pixel(sum.wrapping_neg() / 3, 0, 3)];
            let mut header = fake_header(2, 1);
            header.samples = [0, 1];
            let part = Part { header, sums };
            let bytes = part.to_npz();
            let dir = std::env::temp_dir().join(format!("illum-words-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join(format!("{i}.npz"));
            std::fs::write(&path, &bytes).unwrap();
            let back = read_part(&path).unwrap();
            assert_eq!(back.sums, part.sums, "value {i}");
            let [_, sum_array, sum_sq_array] =
                npz::read_arrays(Cursor::new(bytes), ["header", "sum", "sum_sq"]).unwrap();
            let expect = (
                words_needed(&part.sums, Sums::Sum),
                words_needed(&part.sums, Sums::SumSq),
            );
            assert_eq!(
                (sum_array.shape[3], sum_sq_array.shape[3]),
                expect,
                "value {i}"
            );
            std::fs::remove_file(&path).unwrap();
        }
    }

    /// Parts whose sums overflow when added (no render makes them: a file
    /// made by hand) are refused, naming the file, not wrapped around.
    #[test]
    fn sums_that_overflow_the_merge_are_refused() {
        let dir = std::env::temp_dir().join(format!("illum-overflow-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut paths = Vec::new();
        for (k, (sum, high)) in [(i128::MAX, 0), (1, 0), (0, u64::MAX), (0, 1)]
            .into_iter()
            .enumerate()
        {
            let mut header = fake_header(1, 1);
            header.settings.spp = 2;
            header.samples = [k as u32 % 2, k as u32 % 2 + 1];
            let part = Part {
                header,
                sums: vec![pixel(sum, high, 0)],
            };
            let path = dir.join(format!("{k}.npz"));
            part.write(&path).unwrap();
            paths.push(path);
        }
        for pair in paths.chunks(2) {
            let e = merge(pair).err().expect("an overflow");
            assert_eq!(
                e,
                format!(
                    "{}: its sums overflow the merge's (not sums illum rendered)",
                    pair[1].display()
                )
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// 1920 × 1080 × 320 bytes = 0.62 GiB: refused on a machine of 0.5 GiB.
    #[test]
    fn parts_too_large_for_the_machine_are_refused() {
        assert_eq!(
            check_part_memory(1920, 1080, Some(1 << 29)).unwrap_err(),
            "parts too large for this machine: 1920 × 1080 pixels of sums need about 0.6 GiB, it has 0.5 GiB"
        );
        assert_eq!(check_part_memory(1920, 1080, Some(2 << 30)), Ok(()));
        assert_eq!(check_part_memory(1920, 1080, None), Ok(()));
    }
}
