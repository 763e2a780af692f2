//! MATLAB 5 (`.mat`) files as the YCB-Video meta files are: a reader of their numeric
//! matrices ([`read_mat`], compressed or not, either byte order) and a small writer of
//! double matrices ([`write_mat`]).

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

/// A numeric matrix from the data of a matrix element; `None` for the classes that are
/// skipped (cell, struct, object, char, sparse).
fn matrix(data: &[u8], order: Order) -> Result<Option<MatArray>, String> {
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
            MI_MATRIX => matrix(data, order)?,
            MI_COMPRESSED => {
                let limit = MAX_INFLATION * data.len();
                let mut inflated = Vec::new();
                flate2::read::ZlibDecoder::new(data)
                    .take(limit as u64 + 1)
                    .read_to_end(&mut inflated)
                    .map_err(|e| format!("a compressed variable does not inflate: {e}"))?;
                if inflated.len() > limit {
                    return Err(format!(
                        "a compressed variable of {} bytes inflates past {limit}",
                        data.len()
                    ));
                }
                match element(&inflated, order)? {
                    (MI_MATRIX, data, _) => matrix(data, order)?,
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
