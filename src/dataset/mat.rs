//! A small MATLAB 5 (`.mat`) writer for double matrices, as the YCB-Video meta files hold
//! them. Reading uses the `matfile` crate.

use std::path::Path;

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
