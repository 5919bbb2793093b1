//! NumPy's `.npz`: a zip archive of `.npy` arrays, one entry `NAME.npy` per
//! array, which `numpy.load` opens as a dict-like object (`f["NAME"]`).
//!
//! Written here: entries stored (no compression; the zip crate writes the
//! archive, with zip64 records where an entry reaches 4 GiB), each entry an
//! `.npy` file of format version 1.0 (NumPy's `format.rst`): the magic
//! `\x93NUMPY`, the bytes 1 and 0, the header's length as a little-endian
//! u16, the header (an ASCII Python dict literal
//! `{'descr': '<u8', 'fortran_order': False, 'shape': (2, 3), }`, padded with
//! spaces and ended by `\n` so that the data starts at a multiple of 64
//! bytes), then the data in C order. Read back: versions 1.0, 2.0 and 3.0
//! (a u32 header length), stored entries (the zip crate is built without
//! its compression features), C order, the dtypes `|u1` and `<u8`.
//!
//! Streamed both ways (issue 16): [`write_npz`] has each array serialise its
//! data straight into its entry ([`NpyArray`]), to a file as well as to
//! memory, and [`NpzReader`] reads each array's data straight from the entry
//! into the array's buffer; neither makes a copy of the archive.

use std::io::{self, Cursor, Read, Seek, Write};
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, ZipArchive, ZipWriter};

/// An array the `.npz` writer ([`write_npz`]) serialises as it goes: its
/// dtype, its shape, and its data in C order written in pieces straight into
/// the archive's entry, so that no copy of an array, nor of the archive, need
/// be made in memory (issue 16: a part file of 7.9 MB was built in memory in
/// three copies).
pub trait NpyArray {
    /// The dtype as NumPy spells it: `<u8` or `|u1` (see [`item_size`]).
    fn descr(&self) -> &str;
    fn shape(&self) -> &[usize];
    /// Writes the data, exactly `shape`'s product × the item's size bytes
    /// (the writer refuses any other count), in pieces of any size.
    fn write_data(&self, out: &mut dyn Write) -> io::Result<()>;
}

/// One array: its dtype as NumPy spells it (`<u8`: little-endian u64,
/// `|u1`: bytes), its shape, and its data in C order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Array {
    pub descr: String,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

impl NpyArray for Array {
    fn descr(&self) -> &str {
        &self.descr
    }

    fn shape(&self) -> &[usize] {
        &self.shape
    }

    fn write_data(&self, out: &mut dyn Write) -> io::Result<()> {
        out.write_all(&self.data)
    }
}

/// The size in bytes of one item of the dtypes read and written here; `None`
/// for any other.
pub fn item_size(descr: &str) -> Option<usize> {
    match descr {
        "|u1" | "<u1" | "|i1" => Some(1),
        "<u8" | "<i8" => Some(8),
        _ => None,
    }
}

/// The `.npy` header of an array of `descr` and `shape` (format version
/// 1.0): the magic, the version, the dict's length, and the dict padded so
/// that the data starts at a multiple of 64 bytes.
pub fn npy_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let shape = match shape {
        [n] => format!("({n},)"),
        dims => format!(
            "({})",
            dims.iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n' to a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out
}

impl Array {
    /// A 1-D array of bytes (`|u1`).
    pub fn bytes(data: Vec<u8>) -> Array {
        Array {
            descr: "|u1".into(),
            shape: vec![data.len()],
            data,
        }
    }

    /// An array of little-endian u64 (`<u8`) of `shape`.
    pub fn u64s(shape: Vec<usize>, values: &[u64]) -> Array {
        assert_eq!(shape.iter().product::<usize>(), values.len());
        Array {
            descr: "<u8".into(),
            shape,
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    /// The data as little-endian u64; `None` unless the dtype is `<u8`.
    pub fn to_u64s(&self) -> Option<Vec<u64>> {
        (self.descr == "<u8").then(|| {
            self.data
                .chunks_exact(8)
                .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect()
        })
    }

    /// The `.npy` file of this array (format version 1.0).
    pub fn to_npy(&self) -> Vec<u8> {
        let mut out = npy_header(&self.descr, &self.shape);
        out.extend_from_slice(&self.data);
        out
    }

    /// Parses an `.npy` file; the error says what is wrong with it.
    pub fn from_npy(bytes: &[u8]) -> Result<Array, String> {
        read_npy(&mut &bytes[..], bytes.len() as u64)
    }
}

/// Reads one `.npy` array from `reader`, to its end: the data goes straight
/// from the reader into the array's buffer (no copy of the file is made),
/// and the reader is read up to its end, where the zip reader checks an
/// entry's CRC. `size` is the file's size as its container declares it: the
/// buffer is never made larger, whatever the header claims. The error says
/// what is wrong with the file.
pub fn read_npy(reader: &mut dyn Read, size: u64) -> Result<Array, String> {
    let mut data = Vec::new();
    let NpyHeader { descr, shape } = read_npy_into(reader, size, &mut data)?;
    Ok(Array { descr, shape, data })
}

/// An array's dtype and shape, as its `.npy` header gives them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NpyHeader {
    pub descr: String,
    pub shape: Vec<usize>,
}

/// [`read_npy`] into `data`, which is resized to the data's length and whose
/// memory is reused: a reader of many arrays of one size (the merge of a
/// render's parts) zeroes a buffer once, not once an array. A fresh buffer
/// is allocated zeroed (`vec![0; n]`: pages the system gives zeroed, which
/// need no clearing) rather than cleared as it is read into.
pub fn read_npy_into(
    reader: &mut dyn Read,
    size: u64,
    data: &mut Vec<u8>,
) -> Result<NpyHeader, String> {
    let io_error = |e: io::Error| format!("cannot read the .npy file: {e}");
    let mut prefix = Vec::with_capacity(12);
    Read::take(&mut *reader, 8)
        .read_to_end(&mut prefix)
        .map_err(io_error)?;
    let rest = prefix
        .strip_prefix(b"\x93NUMPY")
        .ok_or("not an .npy array (no \\x93NUMPY magic)")?;
    let length_bytes = match rest {
        [1, _] => 2,
        [2 | 3, _] => 4,
        [major, ..] => return Err(format!(".npy format version {major} is not supported")),
        [] => return Err("truncated .npy header".into()),
    };
    // Little-endian: a u16 read into the low bytes of a u32 is the same number.
    let mut length = [0u8; 4];
    reader
        .read_exact(&mut length[..length_bytes])
        .map_err(|_| "truncated .npy header")?;
    let header_len = u32::from_le_bytes(length) as usize;
    let mut header = Vec::with_capacity(header_len.min(size as usize));
    Read::take(&mut *reader, header_len as u64)
        .read_to_end(&mut header)
        .map_err(io_error)?;
    if header.len() < header_len {
        return Err("truncated .npy header".into());
    }
    let header = std::str::from_utf8(&header).map_err(|_| ".npy header is not text")?;
    let descr = dict_value(header, "descr")?
        .trim_matches(|c| c == '\'' || c == '"')
        .to_string();
    if dict_value(header, "fortran_order")? != "False" {
        return Err("the array is in Fortran order; only C order is read".into());
    }
    let shape_text = dict_value(header, "shape")?;
    let shape = shape_text
        .trim_start_matches('(')
        .trim_end_matches(')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|_| format!(".npy shape {shape_text} is not a tuple of sizes"))?;
    let item = item_size(&descr).ok_or_else(|| format!(".npy dtype {descr:?} is not supported"))?;
    let expected = shape
        .iter()
        .try_fold(item, |n: usize, &d| n.checked_mul(d))
        .ok_or("the .npy shape is too large")?;
    let n = expected.min(size as usize);
    if data.capacity() == 0 {
        *data = vec![0; n];
    } else {
        data.resize(n, 0);
    }
    let mut filled = 0;
    while filled < n {
        match reader.read(&mut data[filled..]) {
            Ok(0) => break,
            Ok(k) => filled += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(io_error(e)),
        }
    }
    data.truncate(filled);
    // Past the data: nothing, else the file is longer than its shape.
    let beyond = io::copy(reader, &mut io::sink()).map_err(io_error)?;
    if filled != expected || beyond > 0 {
        return Err(format!(
            "the .npy data holds {} bytes, its shape {shape_text} of {descr} needs {expected}",
            filled as u64 + beyond
        ));
    }
    Ok(NpyHeader { descr, shape })
}

/// The text of `key`'s value in a `.npy` header dict: a quoted string, a
/// word, or a parenthesised tuple.
fn dict_value<'a>(header: &'a str, key: &str) -> Result<&'a str, String> {
    let missing = || format!(".npy header has no {key:?}");
    let at = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))
        .ok_or_else(missing)?;
    let after = header[at + key.len() + 2..].trim_start();
    let value = after.strip_prefix(':').ok_or_else(missing)?.trim_start();
    let end = if value.starts_with('(') {
        value.find(')').map(|i| i + 1)
    } else if let Some(q) = value.chars().next().filter(|c| *c == '\'' || *c == '"') {
        value[1..].find(q).map(|i| i + 2)
    } else {
        value.find([',', '}'])
    }
    .ok_or_else(|| format!(".npy header's {key:?} has no end"))?;
    Ok(value[..end].trim())
}

/// Writes the `.npz` archive of `arrays` (names without `.npy`) to `out`,
/// entries stored, each array's data serialised by the array itself
/// straight into its entry ([`NpyArray::write_data`]): the zip writer
/// computes the entry's CRC as the data passes and, `out` being seekable,
/// goes back to write it and the size into the entry's local header (no data
/// descriptor), exactly as it does for an archive made in memory. Returns
/// `out`. An array whose data is not its shape's size is refused
/// (`InvalidData`); the caller discards what was written (the part file's
/// writer writes a temporary file and renames it only on success).
pub fn write_npz<W: Write + Seek>(out: W, arrays: &[(&str, &dyn NpyArray)]) -> io::Result<W> {
    let mut zip = ZipWriter::new(out);
    for (name, array) in arrays {
        let (descr, shape) = (array.descr(), array.shape());
        let item = item_size(descr).ok_or_else(|| {
            io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("array {name:?}: .npy dtype {descr:?} is not supported"),
            )
        })?;
        let data_len = shape.iter().product::<usize>() as u64 * item as u64;
        let header = npy_header(descr, shape);
        let options = SimpleFileOptions::default()
            .compression_method(CompressionMethod::Stored)
            .large_file(header.len() as u64 + data_len >= u64::from(u32::MAX));
        zip.start_file(format!("{name}.npy"), options)?;
        zip.write_all(&header)?;
        let mut counted = CountingWriter {
            inner: &mut zip,
            count: 0,
        };
        array.write_data(&mut counted)?;
        if counted.count != data_len {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!(
                    "array {name:?}: {} bytes of data, its shape {shape:?} of {descr} needs {data_len}",
                    counted.count
                ),
            ));
        }
    }
    Ok(zip.finish()?)
}

/// A writer that counts the bytes it passes on.
struct CountingWriter<'a> {
    inner: &'a mut dyn Write,
    count: u64,
}

impl Write for CountingWriter<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.count += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

/// The `.npz` archive of `arrays` (names without `.npy`), entries stored, in
/// memory ([`write_npz`] to a buffer).
pub fn to_npz(arrays: &[(&str, &Array)]) -> Vec<u8> {
    let arrays: Vec<(&str, &dyn NpyArray)> = arrays
        .iter()
        .map(|&(name, array)| (name, array as &dyn NpyArray))
        .collect();
    // Writing to memory cannot fail but for an array of the wrong size or
    // dtype, which is the caller's error.
    write_npz(Cursor::new(Vec::new()), &arrays)
        .expect("arrays of their shapes' sizes")
        .into_inner()
}

/// An `.npz` archive opened for reading its arrays one by one.
pub struct NpzReader<R: Read + Seek> {
    zip: ZipArchive<R>,
}

impl<R: Read + Seek> NpzReader<R> {
    /// Reads the archive's directory; the error says it is not a zip archive.
    pub fn new(reader: R) -> Result<NpzReader<R>, String> {
        let zip = ZipArchive::new(reader)
            .map_err(|e| format!("not an .npz file (a zip archive): {e}"))?;
        Ok(NpzReader { zip })
    }

    /// The array `name` (without `.npy`), read straight from the file into
    /// its buffer ([`read_npy`]); the error names the array and says what is
    /// wrong (missing, unreadable, malformed).
    pub fn array(&mut self, name: &str) -> Result<Array, String> {
        let mut data = Vec::new();
        let NpyHeader { descr, shape } = self.array_into(name, &mut data)?;
        Ok(Array { descr, shape, data })
    }

    /// [`NpzReader::array`] with its data read into `data`
    /// ([`read_npy_into`]: the buffer's memory reused).
    pub fn array_into(&mut self, name: &str, data: &mut Vec<u8>) -> Result<NpyHeader, String> {
        let mut entry = self
            .zip
            .by_name(&format!("{name}.npy"))
            .map_err(|_| format!("no array {name:?} in the archive"))?;
        let size = entry.size();
        read_npy_into(&mut entry, size, data).map_err(|e| format!("array {name:?}: {e}"))
    }
}

/// The arrays `names` (without `.npy`) of the `.npz` archive `reader`, in
/// the order asked; the error says what is wrong (not a zip archive, a
/// missing array, a malformed one).
pub fn read_arrays<R: Read + Seek, const N: usize>(
    reader: R,
    names: [&str; N],
) -> Result<[Array; N], String> {
    let mut npz = NpzReader::new(reader)?;
    let mut arrays = Vec::with_capacity(N);
    for name in names {
        arrays.push(npz.array(name)?);
    }
    Ok(arrays.try_into().expect("N arrays"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The header as NumPy writes it for the same array (np.save of
    /// np.zeros((2, 3), '<u8')): 118 bytes of dict and padding plus `\n`,
    /// the data at byte 128.
    #[test]
    fn npy_header_is_numpys() {
        let a = Array::u64s(vec![2, 3], &[0; 6]);
        let npy = a.to_npy();
        assert_eq!(&npy[..10], b"\x93NUMPY\x01\x00\x76\x00");
        let header = std::str::from_utf8(&npy[10..128]).unwrap();
        assert!(header.starts_with("{'descr': '<u8', 'fortran_order': False, 'shape': (2, 3), }"));
        assert!(header.ends_with(" \n"));
        assert_eq!(npy.len(), 128 + 48);
        let one = Array::bytes(b"abc".to_vec()).to_npy();
        assert!(
            std::str::from_utf8(&one[10..128])
                .unwrap()
                .contains("'shape': (3,), }")
        );
    }

    /// The archive as it was made before the writer streamed (issue 16):
    /// each entry's whole `.npy` built in memory and written at once, to a
    /// zip in memory.
    fn in_memory_npz_of_before(arrays: &[(&str, &Array)]) -> Vec<u8> {
        let mut zip = ZipWriter::new(Cursor::new(Vec::new()));
        for (name, array) in arrays {
            let npy = array.to_npy();
            let options = SimpleFileOptions::default()
                .compression_method(CompressionMethod::Stored)
                .large_file(npy.len() as u64 >= u64::from(u32::MAX));
            zip.start_file(format!("{name}.npy"), options).unwrap();
            zip.write_all(&npy).unwrap();
        }
        zip.finish().unwrap().into_inner()
    }

    /// An array that writes its data in pieces of `piece` bytes, and
    /// `missing` bytes short of its shape.
    struct Pieces {
        array: Array,
        piece: usize,
        missing: usize,
    }

    impl NpyArray for Pieces {
        fn descr(&self) -> &str {
            &self.array.descr
        }

        fn shape(&self) -> &[usize] {
            &self.array.shape
        }

        fn write_data(&self, out: &mut dyn Write) -> io::Result<()> {
            let data = &self.array.data[..self.array.data.len() - self.missing];
            for piece in data.chunks(self.piece) {
                out.write_all(piece)?;
            }
            Ok(())
        }
    }

    /// Streamed to a file through a `BufWriter` (the part file's writer), in
    /// pieces smaller and larger than its buffer, the archive is byte for
    /// byte the one made in memory before.
    #[test]
    fn a_streamed_npz_file_is_the_in_memory_archive_of_before() {
        let header = Array::bytes(br#"{"format": "illum part"}"#.to_vec());
        let values: Vec<u64> = (0..3000u64)
            .map(|i| i.wrapping_mul(0x9e37_79b9_7f4a_7c15))
            .collect();
        let words = Array::u64s(vec![10, 100, 3], &values);
        let before = in_memory_npz_of_before(&[("header", &header), ("sum", &words)]);
        let path =
            std::env::temp_dir().join(format!("illum-npz-stream-{}.npz", std::process::id()));
        for piece in [7, 64 * 1024] {
            let pieces = Pieces {
                array: words.clone(),
                piece,
                missing: 0,
            };
            let file = std::fs::File::create(&path).unwrap();
            let arrays: [(&str, &dyn NpyArray); 2] = [("header", &header), ("sum", &pieces)];
            let mut w = write_npz(io::BufWriter::new(file), &arrays).unwrap();
            w.flush().unwrap();
            drop(w);
            let streamed = std::fs::read(&path).unwrap();
            assert!(
                streamed == before,
                "pieces of {piece} bytes: the file differs"
            );
        }
        std::fs::remove_file(&path).unwrap();
        assert_eq!(to_npz(&[("header", &header), ("sum", &words)]), before);
    }

    #[test]
    fn an_array_short_of_its_shape_is_refused() {
        let short = Pieces {
            array: Array::u64s(vec![2, 2], &[1, 2, 3, 4]),
            piece: 8,
            missing: 8,
        };
        let e =
            write_npz(Cursor::new(Vec::new()), &[("sum", &short as &dyn NpyArray)]).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
        assert_eq!(
            e.to_string(),
            "array \"sum\": 24 bytes of data, its shape [2, 2] of <u8 needs 32"
        );
    }

    #[test]
    fn npz_round_trips() {
        let a = Array::u64s(vec![1, 2, 2], &[1, u64::MAX, 3, 1 << 63]);
        let b = Array::bytes(b"{\"x\": 1}".to_vec());
        let zip = to_npz(&[("a", &a), ("b", &b)]);
        let [b2, a2] = read_arrays(Cursor::new(&zip), ["b", "a"]).unwrap();
        assert_eq!((&a2, &b2), (&a, &b));
        assert_eq!(a2.to_u64s().unwrap(), [1, u64::MAX, 3, 1 << 63]);
        assert_eq!(
            read_arrays(Cursor::new(&zip), ["c"]).unwrap_err(),
            "no array \"c\" in the archive"
        );
    }

    #[test]
    fn bad_npy_is_refused_with_its_reason() {
        let good = Array::u64s(vec![2], &[1, 2]).to_npy();
        assert_eq!(
            Array::from_npy(b"PK\x03\x04").unwrap_err(),
            "not an .npy array (no \\x93NUMPY magic)"
        );
        assert_eq!(
            Array::from_npy(&good[..good.len() - 1]).unwrap_err(),
            "the .npy data holds 15 bytes, its shape (2,) of <u8 needs 16"
        );
        let mut long = good.clone();
        long.push(0);
        assert_eq!(
            Array::from_npy(&long).unwrap_err(),
            "the .npy data holds 17 bytes, its shape (2,) of <u8 needs 16"
        );
        assert_eq!(Array::from_npy(&good).unwrap().to_u64s().unwrap(), [1, 2]);
        let mut fortran = good.clone();
        let at = fortran.windows(5).position(|w| w == b"False").unwrap();
        fortran[at..at + 5].copy_from_slice(b"True ");
        assert_eq!(
            Array::from_npy(&fortran).unwrap_err(),
            "the array is in Fortran order; only C order is read"
        );
        assert!(
            read_arrays(Cursor::new(b"not a zip"), ["a"])
                .unwrap_err()
                .starts_with("not an .npz file (a zip archive): ")
        );
    }
}
