//! Bad YCB-Video input gives an error naming the file and the problem: a missing frame
//! file, a truncated PNG, a depth image of the wrong size, a meta file without `poses`,
//! NaN poses. The cases are made from a copy of a real frame (skipped where
//! `../shared/data` is absent) and rewritten meta files.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::path::{Path, PathBuf};

use beliefscope::dataset::Sequence;
use beliefscope::dataset::mat::{MatVariable, write_mat};
use beliefscope::dataset::ycb::{YcbVideoScene, read_meta};

fn source_scene() -> Option<PathBuf> {
    common::shared_path("data/ycbv/scenes/0001")
}

/// A fresh scene folder with copies of frames 1 and 2.
fn scratch_scene(tag: &str) -> Option<PathBuf> {
    let src = source_scene()?;
    let dir = std::env::temp_dir().join(format!("beliefscope-ycb-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for id in ["000001", "000002"] {
        for suffix in ["color.png", "depth.png", "label.png", "box.txt", "meta.mat"] {
            let name = format!("{id}-{suffix}");
            std::fs::copy(src.join(&name), dir.join(&name)).unwrap();
        }
    }
    Some(dir)
}

/// Writes the variables with the project's MATLAB 5 writer (itself checked against
/// scipy's reader in `tests/ycb_written.rs`).
fn write_vars(path: &Path, vars: &[(&str, Vec<i32>, Vec<f64>)]) {
    let variables: Vec<MatVariable> = vars
        .iter()
        .map(|(name, dims, values)| MatVariable {
            name,
            dims: dims.iter().map(|&d| d as usize).collect(),
            values: values.clone(),
        })
        .collect();
    write_mat(path, &variables).unwrap();
}

/// The variables of frame 1's real meta file, rewritten with `edit` applied.
fn rewrite_meta(dir: &Path, edit: impl Fn(&mut Vec<(&'static str, Vec<i32>, Vec<f64>)>)) {
    let meta = read_meta(&dir.join("000001-meta.mat")).unwrap();
    let [fx, fy, cx, cy] = meta.intrinsics.map(f64::from);
    let n = meta.poses.len();
    let mut poses = Vec::with_capacity(12 * n);
    for (_, p) in &meta.poses {
        let m = p.to_mat4();
        for c in 0..4 {
            for r in 0..3 {
                poses.push(f64::from(m.col(c)[r]));
            }
        }
    }
    let mut vars = vec![
        (
            "intrinsic_matrix",
            vec![3, 3],
            vec![fx, 0.0, 0.0, 0.0, fy, 0.0, cx, cy, 1.0],
        ),
        (
            "factor_depth",
            vec![1, 1],
            vec![f64::from(meta.factor_depth)],
        ),
        (
            "cls_indexes",
            vec![n as i32, 1],
            meta.poses.iter().map(|(c, _)| f64::from(*c)).collect(),
        ),
        ("poses", vec![3, 4, n as i32], poses),
    ];
    edit(&mut vars);
    write_vars(&dir.join("000001-meta.mat"), &vars);
}

fn frame_error(dir: &Path, index: usize) -> String {
    let scene = YcbVideoScene::open(dir, None).expect("the scene opens");
    scene
        .frame(index)
        .expect_err("the frame must be rejected")
        .to_string()
}

#[test]
fn a_rewritten_meta_file_reads_back_the_same() {
    let Some(dir) = scratch_scene("roundtrip") else {
        return;
    };
    let before = read_meta(&dir.join("000001-meta.mat")).unwrap();
    rewrite_meta(&dir, |_| {});
    let after = read_meta(&dir.join("000001-meta.mat")).unwrap();
    assert_eq!(before.intrinsics, after.intrinsics);
    assert_eq!(before.factor_depth, after.factor_depth);
    for ((ca, pa), (cb, pb)) in before.poses.iter().zip(&after.poses) {
        assert_eq!(ca, cb);
        assert!(pa.translation_distance_to(pb) < 1e-6 && pa.rotation_angle_to(pb) < 1e-3);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_meta_file_without_poses_is_named() {
    let Some(dir) = scratch_scene("noposes") else {
        return;
    };
    rewrite_meta(&dir, |vars| vars.retain(|(name, _, _)| *name != "poses"));
    let e = read_meta(&dir.join("000001-meta.mat"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("000001-meta.mat") && e.contains("poses"), "{e}");
    let opened = YcbVideoScene::open(&dir, None).unwrap_err().to_string();
    assert!(opened.contains("000001-meta.mat"), "{opened}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nan_poses_are_named() {
    let Some(dir) = scratch_scene("nanpose") else {
        return;
    };
    rewrite_meta(&dir, |vars| {
        let poses = vars.iter_mut().find(|(n, _, _)| *n == "poses").unwrap();
        poses.2[12 + 9] = f64::NAN; // the second object's x translation
    });
    let e = read_meta(&dir.join("000001-meta.mat"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("000001-meta.mat") && e.contains("pose 1") && e.contains("not finite"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_truncated_png_is_named() {
    let Some(dir) = scratch_scene("truncated") else {
        return;
    };
    let path = dir.join("000002-color.png");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = frame_error(&dir, 1);
    assert!(e.contains("000002-color.png") && e.contains("PNG"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_depth_image_of_the_wrong_size_is_named() {
    let Some(dir) = scratch_scene("depthsize") else {
        return;
    };
    let path = dir.join("000002-depth.png");
    let file = std::fs::File::create(&path).unwrap();
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), 320, 240);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Sixteen);
    let mut writer = encoder.write_header().unwrap();
    writer
        .write_image_data(&vec![0x10u8; 320 * 240 * 2])
        .unwrap();
    writer.finish().unwrap();
    let e = frame_error(&dir, 1);
    assert!(
        e.contains("000002-depth.png") && e.contains("320×240") && e.contains("640×480"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_frame_file_is_named() {
    let Some(dir) = scratch_scene("missing") else {
        return;
    };
    std::fs::remove_file(dir.join("000002-label.png")).unwrap();
    let e = frame_error(&dir, 1);
    assert!(e.contains("000002-label.png"), "{e}");
    // The other frame still reads, and asking past the end is an error, not a panic.
    let scene = YcbVideoScene::open(&dir, None).unwrap();
    assert!(scene.frame(0).is_ok());
    assert!(
        scene
            .frame(2)
            .unwrap_err()
            .to_string()
            .contains("no frame 2")
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_folder_that_is_not_a_scene_is_named() {
    let dir = std::env::temp_dir().join(format!("beliefscope-ycb-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let e = YcbVideoScene::open(&dir, None).unwrap_err().to_string();
    assert!(e.contains("not a YCB-Video scene"), "{e}");
    let missing = YcbVideoScene::open(Path::new("no/such/scene"), None)
        .unwrap_err()
        .to_string();
    assert!(missing.contains("no/such/scene"), "{missing}");
    let _ = std::fs::remove_dir_all(&dir);
}
