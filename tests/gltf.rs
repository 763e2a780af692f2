//! glTF models: embedded base64, external `.bin` and binary `.glb` files, with node
//! transforms, read back as the mesh they were written from.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::mesh::{builtin, load_gltf};
use glam::Vec3;

fn encode_base64(bytes: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for c in bytes.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for i in 0..4 {
            if i <= c.len() {
                out.push(T[((n >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// The buffer (positions, then u32 indices) and the glTF JSON referring to it by `uri`.
fn document(uri: Option<&str>) -> (Vec<u8>, String) {
    let mesh = builtin::cuboid(Vec3::new(0.1, 0.2, 0.3));
    let mut buffer = Vec::new();
    for p in &mesh.positions {
        for v in p.to_array() {
            buffer.extend(v.to_le_bytes());
        }
    }
    let positions_len = buffer.len();
    for t in &mesh.triangles {
        for i in t {
            buffer.extend(i.to_le_bytes());
        }
    }
    let b = mesh.bounds().unwrap();
    let uri_field = uri.map(|u| format!(r#""uri": "{u}","#)).unwrap_or_default();
    let json = format!(
        r#"{{"asset": {{"version": "2.0"}}, "scene": 0, "scenes": [{{"nodes": [0]}}],
        "nodes": [{{"children": [1], "translation": [0.5, 0.0, 0.0]}}, {{"mesh": 0, "translation": [0.0, 0.0, 1.0]}}],
        "meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0}}, "indices": 1}}]}}],
        "buffers": [{{{uri_field} "byteLength": {len}}}],
        "bufferViews": [{{"buffer": 0, "byteOffset": 0, "byteLength": {positions_len}}},
                        {{"buffer": 0, "byteOffset": {positions_len}, "byteLength": {index_len}}}],
        "accessors": [{{"bufferView": 0, "componentType": 5126, "count": {nv}, "type": "VEC3",
                        "min": [{x0}, {y0}, {z0}], "max": [{x1}, {y1}, {z1}]}},
                      {{"bufferView": 1, "componentType": 5125, "count": {ni}, "type": "SCALAR"}}]}}"#,
        len = buffer.len(),
        index_len = buffer.len() - positions_len,
        nv = mesh.positions.len(),
        ni = mesh.triangles.len() * 3,
        x0 = b.min.x,
        y0 = b.min.y,
        z0 = b.min.z,
        x1 = b.max.x,
        y1 = b.max.y,
        z1 = b.max.z,
    );
    (buffer, json)
}

fn check(path: &std::path::Path) {
    let loaded = load_gltf(path).unwrap();
    let mesh = builtin::cuboid(Vec3::new(0.1, 0.2, 0.3));
    assert_eq!(loaded.triangles, mesh.triangles);
    for (a, b) in loaded.positions.iter().zip(&mesh.positions) {
        assert!(
            (*a - (*b + Vec3::new(0.5, 0.0, 1.0))).length() < 1e-6,
            "{a} vs {b}"
        );
    }
}

#[test]
fn embedded_external_and_binary_gltf_read_back() {
    let dir = std::env::temp_dir().join(format!("beliefscope-gltf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (buffer, _) = document(None);
    let data_uri = format!(
        "data:application/octet-stream;base64,{}",
        encode_base64(&buffer)
    );
    let (_, json) = document(Some(&data_uri));
    std::fs::write(dir.join("embedded.gltf"), json).unwrap();
    check(&dir.join("embedded.gltf"));

    let (buffer, json) = document(Some("box.bin"));
    std::fs::write(dir.join("box.bin"), &buffer).unwrap();
    std::fs::write(dir.join("external.gltf"), json).unwrap();
    check(&dir.join("external.gltf"));

    let (mut buffer, json) = document(None);
    let mut json = json.into_bytes();
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    while buffer.len() % 4 != 0 {
        buffer.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + buffer.len();
    let mut glb = Vec::new();
    glb.extend(b"glTF");
    glb.extend(2u32.to_le_bytes());
    glb.extend((total as u32).to_le_bytes());
    glb.extend((json.len() as u32).to_le_bytes());
    glb.extend(b"JSON");
    glb.extend(&json);
    glb.extend((buffer.len() as u32).to_le_bytes());
    glb.extend(b"BIN\0");
    glb.extend(&buffer);
    std::fs::write(dir.join("box.glb"), glb).unwrap();
    check(&dir.join("box.glb"));

    // Without a scene, the roots are the nodes that are no node's child: the child node
    // (with the mesh) is read once, under its parent's transform.
    let (_, json) = document(Some(&data_uri));
    let sceneless = json.replace(r#""scene": 0, "scenes": [{"nodes": [0]}],"#, "");
    assert_ne!(sceneless, json);
    std::fs::write(dir.join("sceneless.gltf"), sceneless).unwrap();
    check(&dir.join("sceneless.gltf"));

    // A missing external buffer is named.
    std::fs::remove_file(dir.join("box.bin")).unwrap();
    let e = load_gltf(&dir.join("external.gltf"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("box.bin"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
