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

use std::io::{Cursor, Read, Seek, Write};
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, ZipArchive, ZipWriter};

/// One array: its dtype as NumPy spells it (`<u8`: little-endian u64,
/// `|u1`: bytes), its shape, and its data in C order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Array {
    pub descr: String,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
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
        let shape = match self.shape.as_slice() {
            [n] => format!("({n},)"),
            dims => format!(
                "({})",
                dims.iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut header = format!(
            "{{'descr': '{}', 'fortran_order': False, 'shape': {shape}, }}",
            self.descr
        );
        // Magic (6) + version (2) + length (2) + header + '\n' to a multiple of 64.
        let unpadded = 10 + header.len() + 1;
        header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
        header.push('\n');
        let mut out = Vec::with_capacity(10 + header.len() + self.data.len());
        out.extend_from_slice(b"\x93NUMPY\x01\x00");
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(&self.data);
        out
    }

    /// Parses an `.npy` file; the error says what is wrong with it.
    pub fn from_npy(bytes: &[u8]) -> Result<Array, String> {
        let rest = bytes
            .strip_prefix(b"\x93NUMPY")
            .ok_or("not an .npy array (no \\x93NUMPY magic)")?;
        let (header_len, rest) = match rest {
            [1, _, a, b, rest @ ..] => (usize::from(u16::from_le_bytes([*a, *b])), rest),
            [2 | 3, _, a, b, c, d, rest @ ..] => {
                (u32::from_le_bytes([*a, *b, *c, *d]) as usize, rest)
            }
            [major, ..] => return Err(format!(".npy format version {major} is not supported")),
            [] => return Err("truncated .npy header".into()),
        };
        if rest.len() < header_len {
            return Err("truncated .npy header".into());
        }
        let (header, data) = rest.split_at(header_len);
        let header = std::str::from_utf8(header).map_err(|_| ".npy header is not text")?;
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
        let item = match descr.as_str() {
            "|u1" | "<u1" | "|i1" => 1,
            "<u8" | "<i8" => 8,
            other => return Err(format!(".npy dtype {other:?} is not supported")),
        };
        let expected = shape
            .iter()
            .try_fold(item, |n: usize, &d| n.checked_mul(d))
            .ok_or("the .npy shape is too large")?;
        if data.len() != expected {
            return Err(format!(
                "the .npy data holds {} bytes, its shape {shape_text} of {descr} needs {expected}",
                data.len()
            ));
        }
        Ok(Array {
            descr,
            shape,
            data: data.to_vec(),
        })
    }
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

/// The `.npz` archive of `arrays` (names without `.npy`), entries stored.
pub fn to_npz(arrays: &[(&str, &Array)]) -> Vec<u8> {
    let mut zip = ZipWriter::new(Cursor::new(Vec::new()));
    for (name, array) in arrays {
        let npy = array.to_npy();
        let options = SimpleFileOptions::default()
            .compression_method(CompressionMethod::Stored)
            .large_file(npy.len() as u64 >= u64::from(u32::MAX));
        // Writing to memory cannot fail but for a malformed entry name.
        zip.start_file(format!("{name}.npy"), options)
            .expect("a plain entry name");
        zip.write_all(&npy).expect("writing to memory");
    }
    zip.finish().expect("writing to memory").into_inner()
}

/// The arrays `names` (without `.npy`) of the `.npz` archive `reader`, in
/// the order asked; the error says what is wrong (not a zip archive, a
/// missing array, a malformed one).
pub fn read_arrays<R: Read + Seek, const N: usize>(
    reader: R,
    names: [&str; N],
) -> Result<[Array; N], String> {
    let mut zip =
        ZipArchive::new(reader).map_err(|e| format!("not an .npz file (a zip archive): {e}"))?;
    let mut arrays = Vec::with_capacity(N);
    for name in names {
        let entry_name = format!("{name}.npy");
        let mut entry = zip
            .by_name(&entry_name)
            .map_err(|_| format!("no array {name:?} in the archive"))?;
        let mut npy = Vec::new();
        entry
            .read_to_end(&mut npy)
            .map_err(|e| format!("cannot read array {name:?}: {e}"))?;
        arrays.push(Array::from_npy(&npy).map_err(|e| format!("array {name:?}: {e}"))?);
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
