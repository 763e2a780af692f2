//! MATLAB 5 (`.mat`) files as the YCB-Video meta files are: a reader of their numeric
//! matrices ([`read_mat`], compressed or not, either byte order; [`read_mat_where`] for
//! some of them) and a small writer of double matrices ([`write_mat`]).

use std::io::Read;
use std::path::Path;

/// A numeric matrix read from a MAT file, its values converted to `f64`.
#[derive(Debug, Clone, PartialEq)]
pub struct MatArray {
    /// The variable's name.
    pub name: String,
    /// Its dimensions.
    pub dims: Vec<usize>,
    /// Its real values, column-major (`dims` multiplied).
    pub values: Vec<f64>,
}

/// Deflate expands at most 1032:1, so a compressed variable that inflates past this many
/// times its size is corrupt.
const MAX_INFLATION: usize = 1032;

/// Bytes inflated first of a compressed variable: enough for its tag, array flags,
/// dimensions and name (up to MATLAB's 63 characters), so that a variable nobody wants is
/// skipped without inflating the rest.
const HEADER_BYTES: u64 = 256;

const MI_INT8: u32 = 1;
const MI_UINT32: u32 = 6;
const MI_INT32: u32 = 5;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;

/// The byte order of a file: true for big-endian (`MI`).
#[derive(Clone, Copy)]
struct Order(bool);

impl Order {
    fn u32(self, b: [u8; 4]) -> u32 {
        if self.0 {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        }
    }

    /// The values of a numeric data element of type `ty`, or `None` for a type that is not
    /// numeric or a length that is not a whole number of values.
    fn numbers(self, ty: u32, data: &[u8]) -> Option<Vec<f64>> {
        let size = match ty {
            1 | 2 => 1,
            3 | 4 => 2,
            5..=7 => 4,
            9 | 12 | 13 => 8,
            _ => return None,
        };
        if !data.len().is_multiple_of(size) {
            return None;
        }
        macro_rules! read {
            ($t:ty) => {
                data.chunks_exact(size)
                    .map(|c| {
                        let mut b = [0u8; std::mem::size_of::<$t>()];
                        b.copy_from_slice(c);
                        let v = if self.0 {
                            <$t>::from_be_bytes(b)
                        } else {
                            <$t>::from_le_bytes(b)
                        };
                        v as f64
                    })
                    .collect()
            };
        }
        Some(match ty {
            1 => read!(i8),
            2 => read!(u8),
            3 => read!(i16),
            4 => read!(u16),
            5 => read!(i32),
            6 => read!(u32),
            7 => read!(f32),
            9 => read!(f64),
            12 => read!(i64),
            _ => read!(u64),
        })
    }
}

/// One data element at the start of `b`: its type, its data and what follows it (past the
/// padding to 8 bytes, which the last element may lack; compressed elements have none).
/// The size the tag declares is checked against the bytes there are.
fn element(b: &[u8], order: Order) -> Result<(u32, &[u8], &[u8]), String> {
    let word = |at: usize| {
        b.get(at..at + 4)
            .map(|w| order.u32([w[0], w[1], w[2], w[3]]))
            .ok_or_else(|| format!("an element tag is truncated ({} bytes left)", b.len()))
    };
    let first = word(0)?;
    if first >> 16 != 0 {
        // The small format: type and size in one word, up to 4 bytes of data in the next.
        let size = (first >> 16) as usize;
        if size > 4 || b.len() < 8 {
            return Err(format!(
                "a small element declares {size} bytes ({} left)",
                b.len()
            ));
        }
        return Ok((first & 0xFFFF, &b[4..4 + size], &b[8..]));
    }
    let size = word(4)? as usize;
    let data = b.get(8..8 + size).ok_or_else(|| {
        format!(
            "an element of type {first} declares {size} bytes, but only {} remain",
            b.len() - 8
        )
    })?;
    let padded = if first == MI_COMPRESSED {
        size
    } else {
        size.div_ceil(8) * 8
    };
    Ok((first, data, b.get(8 + padded..).unwrap_or(&[])))
}

/// The name of the matrix whose element (tag included) starts `prefix`, the first bytes
/// of an inflated variable; `None` when they do not hold it whole or are not a matrix.
fn matrix_name(prefix: &[u8], order: Order) -> Option<String> {
    let tag = prefix.get(..4)?;
    if order.u32([tag[0], tag[1], tag[2], tag[3]]) != MI_MATRIX {
        return None;
    }
    let (_, _, rest) = element(prefix.get(8..)?, order).ok()?;
    let (_, _, rest) = element(rest, order).ok()?;
    let (ty, name, _) = element(rest, order).ok()?;
    (ty == MI_INT8).then(|| String::from_utf8_lossy(name).into_owned())
}

/// A numeric matrix from the data of a matrix element; `None` for the classes that are
/// skipped (cell, struct, object, char, sparse) and for names `wanted` refuses.
fn matrix(
    data: &[u8],
    order: Order,
    wanted: &dyn Fn(&str) -> bool,
) -> Result<Option<MatArray>, String> {
    let (ty, flags, rest) = element(data, order)?;
    if ty != MI_UINT32 || flags.len() != 8 {
        return Err("a matrix has no array flags".into());
    }
    let class = order.u32([flags[0], flags[1], flags[2], flags[3]]) & 0xFF;
    if !(6..=15).contains(&class) {
        return Ok(None);
    }
    let (ty, dims, rest) = element(rest, order)?;
    if ty != MI_INT32 || dims.len() < 8 || !dims.len().is_multiple_of(4) {
        return Err("a matrix has no dimensions".into());
    }
    let dims: Vec<i32> = dims
        .chunks_exact(4)
        .map(|c| order.u32([c[0], c[1], c[2], c[3]]) as i32)
        .collect();
    let (ty, name, rest) = element(rest, order)?;
    if ty != MI_INT8 {
        return Err("a matrix has no name".into());
    }
    let name = String::from_utf8_lossy(name).into_owned();
    if !wanted(&name) {
        return Ok(None);
    }
    let shape = dims
        .iter()
        .map(i32::to_string)
        .collect::<Vec<_>>()
        .join("×");
    let dims: Vec<usize> = dims
        .iter()
        .map(|&d| usize::try_from(d))
        .collect::<Result<_, _>>()
        .map_err(|_| format!("`{name}` has a negative dimension ({shape})"))?;
    let (ty, real, _) = element(rest, order)?;
    let values = order.numbers(ty, real).ok_or_else(|| {
        format!(
            "`{name}` holds {} bytes of type {ty}, not numbers",
            real.len()
        )
    })?;
    // Checked against the values there are: a dimension of 2^31 is an error, not a size.
    let count = dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d));
    if count != Some(values.len()) {
        return Err(format!(
            "`{name}` is {shape}, but holds {} values",
            values.len()
        ));
    }
    Ok(Some(MatArray { name, dims, values }))
}

/// Reads the numeric matrices of a MATLAB 5 file, in file order; other variables (cells,
/// structs, text, sparse matrices) are skipped, imaginary parts ignored. Every size the
/// file declares is checked against the bytes it has before anything that size is
/// allocated; the message names what is wrong.
pub fn read_mat(bytes: &[u8]) -> Result<Vec<MatArray>, String> {
    read_mat_where(bytes, |_| true)
}

/// [`read_mat`] for the variables whose names `wanted` accepts: the others are skipped
/// before their values are read, and of a compressed one only the first 256 bytes are
/// inflated, which hold its name (YCB-Video's meta files hold a 480 × 640 × 3 `vertmap`
/// that the readers do not use). The wanted ones are checked as `read_mat` checks them.
/// Of a skipped variable, an uncompressed one has its flags, dimensions and name checked,
/// a compressed one only that its first bytes inflate and name it: the rest of its
/// stream is not read, so a skipped variable that is corrupt further on is no error.
pub fn read_mat_where(
    bytes: &[u8],
    wanted: impl Fn(&str) -> bool,
) -> Result<Vec<MatArray>, String> {
    if bytes.len() < 128 || bytes[..4].contains(&0) {
        return Err("no MATLAB 5 header".into());
    }
    let order = match &bytes[126..128] {
        b"IM" => Order(false),
        b"MI" => Order(true),
        _ => return Err("no byte-order mark in the header".into()),
    };
    let version = if order.0 {
        u16::from_be_bytes([bytes[124], bytes[125]])
    } else {
        u16::from_le_bytes([bytes[124], bytes[125]])
    };
    if version != 0x0100 {
        return Err(format!("version {version:#06x}, not 0x0100"));
    }
    let mut arrays = Vec::new();
    let mut rest = &bytes[128..];
    while !rest.is_empty() {
        let (ty, data, next) = element(rest, order)?;
        rest = next;
        let array = match ty {
            MI_MATRIX => matrix(data, order, &wanted)?,
            MI_COMPRESSED => {
                let limit = MAX_INFLATION * data.len();
                let inflate_error =
                    |e: std::io::Error| format!("a compressed variable does not inflate: {e}");
                let mut decoder = flate2::read::ZlibDecoder::new(data).take(limit as u64 + 1);
                let mut inflated = Vec::new();
                // Its header first: the rest only when the variable is wanted.
                (&mut decoder)
                    .take(HEADER_BYTES)
                    .read_to_end(&mut inflated)
                    .map_err(inflate_error)?;
                if matrix_name(&inflated, order).is_some_and(|name| !wanted(&name)) {
                    continue;
                }
                decoder.read_to_end(&mut inflated).map_err(inflate_error)?;
                if inflated.len() > limit {
                    return Err(format!(
                        "a compressed variable of {} bytes inflates past {limit}",
                        data.len()
                    ));
                }
                match element(&inflated, order)? {
                    (MI_MATRIX, data, _) => matrix(data, order, &wanted)?,
                    _ => None,
                }
            }
            _ => None,
        };
        arrays.extend(array);
    }
    Ok(arrays)
}

/// A named double matrix: its dimensions and its values in column-major order.
pub struct MatVariable<'a> {
    /// The variable's name.
    pub name: &'a str,
    /// Its dimensions (at least two).
    pub dims: Vec<usize>,
    /// Its values, column-major (`dims` multiplied).
    pub values: Vec<f64>,
}

fn pad8(v: &mut Vec<u8>) {
    while !v.len().is_multiple_of(8) {
        v.push(0);
    }
}

/// Writes an uncompressed MATLAB 5 file of double matrices.
pub fn write_mat(path: &Path, variables: &[MatVariable<'_>]) -> std::io::Result<()> {
    let mut out = vec![b' '; 116];
    let text = b"MATLAB 5.0 MAT-file, written by beliefscope";
    out[..text.len()].copy_from_slice(text);
    out.extend([0u8; 8]);
    out.extend(0x0100u16.to_le_bytes());
    out.extend(b"IM");
    for v in variables {
        let mut body = Vec::new();
        // Array flags: mxDOUBLE_CLASS.
        body.extend(6u32.to_le_bytes());
        body.extend(8u32.to_le_bytes());
        body.extend(6u32.to_le_bytes());
        body.extend(0u32.to_le_bytes());
        // Dimensions.
        body.extend(5u32.to_le_bytes());
        body.extend((4 * v.dims.len() as u32).to_le_bytes());
        for d in &v.dims {
            body.extend((*d as i32).to_le_bytes());
        }
        pad8(&mut body);
        // Name.
        body.extend(1u32.to_le_bytes());
        body.extend((v.name.len() as u32).to_le_bytes());
        body.extend(v.name.as_bytes());
        pad8(&mut body);
        // Real part.
        body.extend(9u32.to_le_bytes());
        body.extend((8 * v.values.len() as u32).to_le_bytes());
        for x in &v.values {
            body.extend(x.to_le_bytes());
        }
        out.extend(14u32.to_le_bytes());
        out.extend((body.len() as u32).to_le_bytes());
        out.extend(body);
    }
    std::fs::write(path, out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // test code: a failed expectation is the failure

    use std::io::Write;

    use super::*;

    /// A file of three double matrices as `write_mat` writes it, and the same file with
    /// each variable compressed (as MATLAB and the YCB-Video meta files store them); in
    /// the second, `vertmap`'s compressed bytes are cut to `keep` of their length.
    fn files(keep: f64) -> (Vec<u8>, Vec<u8>) {
        let mut state = 12345u64;
        let mut noise = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let vertmap: Vec<f64> = (0..3 * 4 * 200).map(|_| noise()).collect();
        let variables = [
            MatVariable {
                name: "poses",
                dims: vec![3, 4],
                values: (0..12).map(f64::from).collect(),
            },
            MatVariable {
                name: "vertmap",
                dims: vec![3, 4, 200],
                values: vertmap,
            },
            MatVariable {
                name: "k",
                dims: vec![1, 1],
                values: vec![0.5],
            },
        ];
        let path = std::env::temp_dir().join(format!(
            "beliefscope-mat-{}-{}.mat",
            std::process::id(),
            (keep * 100.0) as u32
        ));
        write_mat(&path, &variables).unwrap();
        let plain = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let mut compressed = plain[..128].to_vec();
        let mut rest = &plain[128..];
        while !rest.is_empty() {
            let size = u32::from_le_bytes(rest[4..8].try_into().unwrap()) as usize;
            let whole = &rest[..8 + size];
            let name = matrix_name(whole, Order(false)).unwrap();
            let mut encoder =
                flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
            encoder.write_all(whole).unwrap();
            let mut z = encoder.finish().unwrap();
            if name == "vertmap" {
                z.truncate((z.len() as f64 * keep) as usize);
            }
            compressed.extend(MI_COMPRESSED.to_le_bytes());
            compressed.extend((z.len() as u32).to_le_bytes());
            compressed.extend(z);
            rest = &rest[8 + size..];
        }
        (plain, compressed)
    }

    #[test]
    fn some_variables_read_as_the_whole_file_gives_them() {
        let (plain, compressed) = files(1.0);
        let whole = read_mat(&plain).unwrap();
        assert_eq!(
            whole.iter().map(|a| a.name.as_str()).collect::<Vec<_>>(),
            ["poses", "vertmap", "k"]
        );
        assert_eq!(read_mat(&compressed).unwrap(), whole);
        let wanted = |name: &str| name != "vertmap";
        let expected: Vec<_> = whole.into_iter().filter(|a| wanted(&a.name)).collect();
        assert_eq!(read_mat_where(&plain, wanted).unwrap(), expected);
        assert_eq!(read_mat_where(&compressed, wanted).unwrap(), expected);
        assert_eq!(read_mat_where(&compressed, |_| false).unwrap(), []);
    }

    #[test]
    fn an_unwanted_compressed_variable_is_not_inflated_past_its_name() {
        // The second half of `vertmap`'s stream is gone: a whole read fails on it, a read
        // that does not want it never gets there.
        let (plain, cut) = files(0.5);
        let error = read_mat(&cut).unwrap_err();
        assert!(
            error.contains("inflate") || error.contains("remain"),
            "{error}"
        );
        let expected: Vec<_> = read_mat(&plain)
            .unwrap()
            .into_iter()
            .filter(|a| a.name != "vertmap")
            .collect();
        assert_eq!(
            read_mat_where(&cut, |name| name != "vertmap").unwrap(),
            expected
        );
        // Wanted, it is still an error.
        assert!(read_mat_where(&cut, |name| name == "vertmap").is_err());
    }
}
