//! glTF 2.0 meshes (`.gltf` with external or embedded base64 buffers, and `.glb`): every
//! triangle primitive of the default scene, with its node transforms applied.

use std::io::Read;
use std::path::Path;

use glam::{Mat4, Vec3};

use super::{MeshError, TriangleMesh};

/// Decodes standard base64 (with or without padding).
fn decode_base64(text: &str) -> Option<Vec<u8>> {
    let value = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => u32::from(c - b'A'),
            b'a'..=b'z' => u32::from(c - b'a') + 26,
            b'0'..=b'9' => u32::from(c - b'0') + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        })
    };
    let bytes: Vec<u8> = text
        .bytes()
        .filter(|c| !c.is_ascii_whitespace() && *c != b'=')
        .collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let mut acc = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            acc |= value(c)? << (18 - 6 * i);
        }
        let n = chunk.len();
        if n < 2 {
            return None;
        }
        out.push((acc >> 16) as u8);
        if n > 2 {
            out.push((acc >> 8) as u8);
        }
        if n > 3 {
            out.push(acc as u8);
        }
    }
    Some(out)
}

/// Reads an external buffer: a regular file, at most `length` bytes of it (a URI could
/// name `/dev/zero`, which would be read without end).
fn read_buffer_file(path: &Path, length: usize) -> Result<Vec<u8>, MeshError> {
    let read_error = |message: String| MeshError::Read {
        path: path.to_path_buf(),
        message,
    };
    let file = std::fs::File::open(path).map_err(|e| read_error(e.to_string()))?;
    let meta = file.metadata().map_err(|e| read_error(e.to_string()))?;
    if !meta.is_file() {
        return Err(read_error("a glTF buffer must be a regular file".into()));
    }
    let mut data = Vec::new();
    file.take((length as u64).min(meta.len()))
        .read_to_end(&mut data)
        .map_err(|e| read_error(e.to_string()))?;
    Ok(data)
}

/// Checks that `count` elements of `size` bytes, `stride` apart from `offset` in `view`,
/// lie inside the view, and the view inside its buffer, in checked arithmetic: the gltf
/// crate computes these ranges unchecked.
fn check_range(
    view: &gltf::buffer::View,
    offset: usize,
    count: usize,
    size: usize,
    buffers: &[Vec<u8>],
) -> Result<(), String> {
    let stride = view.stride().unwrap_or(size);
    if stride < size {
        return Err(format!(
            "buffer view {} has a stride of {stride} bytes, less than its {size}-byte elements",
            view.index()
        ));
    }
    let end = count
        .checked_sub(1)
        .and_then(|n| n.checked_mul(stride))
        .and_then(|n| n.checked_add(size))
        .and_then(|n| n.checked_add(offset));
    if end.is_none_or(|end| end > view.length()) {
        return Err(format!(
            "{count} elements of {size} bytes from byte {offset} do not fit in buffer view {} \
             ({} bytes)",
            view.index(),
            view.length()
        ));
    }
    let buffer = view.buffer().index();
    let held = buffers.get(buffer).map_or(0, Vec::len);
    if view
        .offset()
        .checked_add(view.length())
        .is_none_or(|end| end > held)
    {
        return Err(format!(
            "buffer view {} ends past the {held} bytes of buffer {buffer}",
            view.index()
        ));
    }
    Ok(())
}

/// Checks an accessor before the gltf crate reads it: its element type (which that crate
/// assumes, asserting it only in debug builds) and that every element, sparse ones
/// included, lies inside the buffers. An accessor without a buffer view (all zeros but
/// its sparse elements) may not claim more elements than the buffers have bytes.
fn check_accessor(
    accessor: &gltf::Accessor,
    what: &str,
    types: &[(gltf::accessor::Dimensions, gltf::accessor::DataType)],
    buffers: &[Vec<u8>],
) -> Result<(), String> {
    let name = format!("the {what} accessor {}", accessor.index());
    let kind = (accessor.dimensions(), accessor.data_type());
    if !types.contains(&kind) {
        return Err(format!(
            "{name} holds {:?} of {:?}, expected one of {types:?}",
            kind.0, kind.1
        ));
    }
    let count = accessor.count();
    if count == 0 {
        return Err(format!("{name} has no elements"));
    }
    let size = accessor.size();
    match accessor.view() {
        Some(view) => check_range(&view, accessor.offset(), count, size, buffers),
        None => {
            let bytes: usize = buffers.iter().map(Vec::len).sum();
            if count > bytes {
                Err(format!(
                    "{name} has no buffer view and claims {count} elements, more than the \
                     buffers' {bytes} bytes"
                ))
            } else {
                Ok(())
            }
        }
    }
    .map_err(|e| format!("{name}: {e}"))?;
    if let Some(sparse) = accessor.sparse() {
        let n = sparse.count();
        if n == 0 || n > count {
            return Err(format!(
                "{name} has {n} sparse elements for {count} elements"
            ));
        }
        let indices = sparse.indices();
        check_range(
            &indices.view(),
            indices.offset(),
            n,
            indices.index_type().size(),
            buffers,
        )
        .and_then(|()| {
            let values = sparse.values();
            check_range(&values.view(), values.offset(), n, size, buffers)
        })
        .map_err(|e| format!("{name}, sparse: {e}"))?;
    }
    Ok(())
}

/// Loads the triangles of a glTF file; positions are taken as metres (glTF's unit).
pub fn load_gltf(path: &Path) -> Result<TriangleMesh, MeshError> {
    use gltf::accessor::{DataType, Dimensions};

    let invalid = |message: String| MeshError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| MeshError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    if bytes.starts_with(b"glTF") {
        // The gltf crate subtracts the 12-byte header from this length unchecked.
        let declared = bytes
            .get(8..12)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
        if !declared.is_some_and(|n| (12..=bytes.len()).contains(&n)) {
            return Err(invalid(format!(
                "the GLB header declares {} bytes, but the file has {}",
                declared.map_or_else(|| "no length".into(), |n| n.to_string()),
                bytes.len()
            )));
        }
    }
    let read_error = |e: gltf::Error| MeshError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let gltf::Gltf { document, blob } =
        gltf::Gltf::from_slice_without_validation(&bytes).map_err(read_error)?;
    // The gltf crate's validation looks up each POSITION accessor unchecked.
    let json = document.into_json();
    for (m, mesh) in json.meshes.iter().enumerate() {
        for primitive in &mesh.primitives {
            let position = primitive
                .attributes
                .get(&gltf::json::validation::Checked::Valid(
                    gltf::json::mesh::Semantic::Positions,
                ));
            if let Some(a) = position.filter(|a| a.value() >= json.accessors.len()) {
                return Err(invalid(format!(
                    "mesh {m} takes its positions from accessor {}, but there are {}",
                    a.value(),
                    json.accessors.len()
                )));
            }
        }
    }
    let gltf = gltf::Document::from_json(json).map_err(read_error)?;
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    let mut buffers = Vec::new();
    for buffer in gltf.buffers() {
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => blob
                .clone()
                .ok_or_else(|| invalid("the GLB binary chunk is missing".into()))?,
            gltf::buffer::Source::Uri(uri) => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let encoded = rest
                        .split_once(";base64,")
                        .map(|(_, b)| b)
                        .ok_or_else(|| invalid("only base64 data URIs are supported".into()))?;
                    decode_base64(encoded)
                        .ok_or_else(|| invalid("a data URI is not valid base64".into()))?
                } else {
                    read_buffer_file(&base.join(uri), buffer.length())?
                }
            }
        };
        if data.len() < buffer.length() {
            return Err(invalid(format!(
                "buffer {} holds {} bytes, {} declared",
                buffer.index(),
                data.len(),
                buffer.length()
            )));
        }
        buffers.push(data);
    }
    // Every vertex of every instance: at most 16 per byte of input, so that many nodes
    // instancing one large mesh cannot multiply it without bound.
    let max_vertices = 16 * (bytes.len() + buffers.iter().map(Vec::len).sum::<usize>());
    let mut mesh = TriangleMesh::default();
    let roots: Vec<gltf::Node> = match gltf.default_scene().or_else(|| gltf.scenes().next()) {
        Some(scene) => scene.nodes().collect(),
        // No scene: the nodes that are no node's child are the roots.
        None => {
            let children: std::collections::BTreeSet<usize> = gltf
                .nodes()
                .flat_map(|n| n.children().map(|c| c.index()).collect::<Vec<_>>())
                .collect();
            gltf.nodes()
                .filter(|n| !children.contains(&n.index()))
                .collect()
        }
    };
    // The nodes form trees (glTF 2.0 §3.5.3): a node reached twice is a cycle or a shared
    // child, either of which would be walked without end.
    let mut reached = vec![false; gltf.nodes().count()];
    let mut stack: Vec<(gltf::Node, Mat4)> =
        roots.into_iter().map(|n| (n, Mat4::IDENTITY)).collect();
    while let Some((node, parent)) = stack.pop() {
        match reached.get_mut(node.index()) {
            Some(seen) if !*seen => *seen = true,
            _ => {
                return Err(invalid(format!(
                    "node {} is reached twice: the node hierarchy is not a tree",
                    node.index()
                )));
            }
        }
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if let Some(m) = node.mesh() {
            for primitive in m.primitives() {
                if primitive.mode() != gltf::mesh::Mode::Triangles {
                    continue;
                }
                let Some(position) = primitive.get(&gltf::Semantic::Positions) else {
                    return Err(invalid(format!("mesh {} has no positions", m.index())));
                };
                check_accessor(
                    &position,
                    "POSITION",
                    &[(Dimensions::Vec3, DataType::F32)],
                    &buffers,
                )
                .map_err(invalid)?;
                if let Some(indices) = primitive.indices() {
                    check_accessor(
                        &indices,
                        "index",
                        &[
                            (Dimensions::Scalar, DataType::U8),
                            (Dimensions::Scalar, DataType::U16),
                            (Dimensions::Scalar, DataType::U32),
                        ],
                        &buffers,
                    )
                    .map_err(invalid)?;
                }
                let index_count = primitive.indices().map_or(position.count(), |a| a.count());
                if mesh.positions.len() + position.count() > max_vertices
                    || 3 * mesh.triangles.len() + index_count > max_vertices
                {
                    return Err(invalid(format!(
                        "the scene instances more than {max_vertices} vertices or indices, 16 \
                         per byte of input"
                    )));
                }
                let reader = primitive.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
                let positions: Vec<Vec3> = reader
                    .read_positions()
                    .ok_or_else(|| invalid(format!("mesh {} has no positions", m.index())))?
                    .map(|p| world.transform_point3(Vec3::from(p)))
                    .collect();
                let indices: Vec<u32> = match reader.read_indices() {
                    Some(i) => i.into_u32().collect(),
                    None => (0..positions.len() as u32).collect(),
                };
                let part = TriangleMesh::new(
                    positions,
                    indices
                        .chunks_exact(3)
                        .map(|t| [t[0], t[1], t[2]])
                        .collect(),
                )
                .map_err(invalid)?;
                mesh.append(&part);
            }
        }
        stack.extend(node.children().map(|c| (c, world)));
    }
    if mesh.triangles.is_empty() {
        return Err(invalid("no triangles".into()));
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_decodes() {
        assert_eq!(decode_base64("TWFu").as_deref(), Some(&b"Man"[..]));
        assert_eq!(decode_base64("TWE=").as_deref(), Some(&b"Ma"[..]));
        assert_eq!(decode_base64("TQ==").as_deref(), Some(&b"M"[..]));
        assert!(decode_base64("T$==").is_none());
    }
}
