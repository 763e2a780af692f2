//! The BOP layout: what the generator writes, the reader reads back; an RGB-only release
//! (no `depth/`) is handled; bad files are named; PLY models in ASCII and binary.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use std::path::{Path, PathBuf};
use std::process::Command;

use beliefscope::dataset::Sequence;
use beliefscope::dataset::bop::{BopScene, write_bop_scene};
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::mesh::{builtin, load_ply, write_ply};

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("beliefscope-bop-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes the first `n` frames of a built-in sequence; returns it and the scene folder.
fn written(tag: &str, name: &str, n: usize) -> (SynthSequence, PathBuf, PathBuf) {
    let dir = scratch(tag);
    let seq = SynthSequence::new(SynthScenario::named(name).unwrap()).unwrap();
    let objects: Vec<_> = seq
        .objects()
        .iter()
        .map(|o| (o.name.clone(), seq.mesh(&o.name).unwrap().clone()))
        .collect();
    let scene = dir.join("test/000000");
    let count = write_bop_scene(
        &scene,
        &dir.join("models"),
        &objects,
        (0..n).map(|i| seq.frame(i)),
    )
    .unwrap();
    assert_eq!(count, n);
    (seq, scene, dir)
}

#[test]
fn written_frames_read_back_the_same() {
    let (seq, scene_dir, dir) = written("roundtrip", "occluded-mug", 4);
    let scene = BopScene::open(&scene_dir, None).unwrap();
    assert_eq!(scene.len(), 4);
    assert_eq!(scene.objects()[0].name, "obj_000001");
    assert!(scene.has_depth());
    for i in 0..4 {
        let (a, b) = (seq.frame(i).unwrap(), scene.frame(i).unwrap());
        assert_eq!(a.camera, b.camera);
        assert_eq!(a.rgb, b.rgb);
        let (da, db) = (a.depth.as_ref().unwrap(), b.depth.as_ref().unwrap());
        assert!(
            da.depth_m()
                .iter()
                .zip(db.depth_m())
                .all(|(x, y)| (x - y).abs() < 1e-4)
        );
        let (ta, tb) = (
            a.ground_truth[0].camera_from_object,
            b.ground_truth[0].camera_from_object,
        );
        assert!(ta.translation_distance_to(&tb) < 1e-6 && ta.rotation_angle_to(&tb) < 1e-3);
        let (ba, bb) = (
            a.detection("mug").unwrap().bbox,
            b.detection("obj_000001").unwrap().bbox,
        );
        assert!(
            (ba.x1 - bb.x1).abs() < 1e-3 && (ba.y2 - bb.y2).abs() < 1e-3,
            "{ba:?} vs {bb:?}"
        );
        let (la, lb) = (a.labels.as_ref().unwrap(), b.labels.as_ref().unwrap());
        assert!(
            la.labels
                .iter()
                .zip(&lb.labels)
                .all(|(x, y)| (*x == 1) == (*y == 1))
        );
    }
    let info = scene
        .model_info("obj_000001")
        .unwrap()
        .expect("models_info.json entry");
    let mug = builtin::by_name("mug").unwrap();
    assert!((info.diameter - f64::from(mug.diameter()) * 1000.0).abs() < 1e-3);
    assert!(!info.is_symmetric());
    let model = load_ply(&scene.model_path("obj_000001"), 0.001).unwrap();
    assert_eq!(model.mesh.triangles, mug.triangles);
    assert!(
        model
            .mesh
            .positions
            .iter()
            .zip(&mug.positions)
            .all(|(a, b)| a.distance(*b) < 1e-6)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_release_without_depth_is_rgb_only_and_rgbd_runs_say_so() {
    let (_, scene_dir, dir) = written("rgbonly", "can-pole", 2);
    std::fs::remove_dir_all(scene_dir.join("depth")).unwrap();
    let scene = BopScene::open(&scene_dir, None).unwrap();
    assert!(!scene.has_depth());
    assert!(scene.frame(0).unwrap().depth.is_none());
    let out = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
        .args([
            "run",
            "--sequence",
            scene_dir.to_str().unwrap(),
            "--tracker",
            "chpf",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("RGB-only"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_files_are_named() {
    let (_, scene_dir, dir) = written("bad", "can-pole", 2);
    let gt = scene_dir.join("scene_gt.json");
    let text = std::fs::read_to_string(&gt).unwrap();
    std::fs::write(&gt, &text[..text.len() / 2]).unwrap();
    let e = BopScene::open(&scene_dir, None).unwrap_err().to_string();
    assert!(e.contains("scene_gt.json"), "{e}");
    std::fs::write(&gt, text).unwrap();
    std::fs::remove_file(scene_dir.join("rgb/000001.png")).unwrap();
    let scene = BopScene::open(&scene_dir, None).unwrap();
    let e = scene.frame(1).unwrap_err().to_string();
    assert!(e.contains("000001.png"), "{e}");
    let missing = BopScene::open(Path::new("no/such/bop/scene"), None)
        .unwrap_err()
        .to_string();
    assert!(missing.contains("scene_camera.json"), "{missing}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ascii_ply_with_colours_and_quads_reads() {
    let dir = scratch("ply");
    let path = dir.join("quad.ply");
    std::fs::write(
        &path,
        "ply\nformat ascii 1.0\ncomment a unit square in mm\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 255 0 0\n1000 0 0 0 255 0\n1000 1000 0 0 0 255\n0 1000 0 9 9 9\n4 0 1 2 3\n",
    )
    .unwrap();
    let ply = load_ply(&path, 0.001).unwrap();
    assert_eq!(ply.mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    assert!((ply.mesh.positions[2] - glam::Vec3::new(1.0, 1.0, 0.0)).length() < 1e-6);
    assert_eq!(ply.colors.as_ref().unwrap()[3], [9, 9, 9]);
    // Binary round trip with colours.
    let out = dir.join("quad-bin.ply");
    write_ply(&out, &ply.mesh, ply.colors.as_deref(), 0.001).unwrap();
    assert_eq!(load_ply(&out, 0.001).unwrap(), ply);
    // Truncated bodies are named.
    let bytes = std::fs::read(&out).unwrap();
    std::fs::write(&out, &bytes[..bytes.len() - 5]).unwrap();
    let e = load_ply(&out, 0.001).unwrap_err().to_string();
    assert!(e.contains("quad-bin.ply") && e.contains("truncated"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
