//! The generator writes the YCB-Video layout and the YCB-Video reader reads it back: frames,
//! ground truth, boxes, labels and models; and the independent `recompute_metrics.py`
//! (scipy's MATLAB reader) agrees with a run on the written scene.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::path::PathBuf;
use std::process::Command;

use beliefscope::dataset::Sequence;
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::dataset::ycb::{YcbVideoScene, write_ycb_scene};
use beliefscope::mesh::{load_obj, load_xyz};

fn written(tag: &str, name: &str, n: usize) -> (SynthSequence, PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("beliefscope-ycbw-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let seq = SynthSequence::new(SynthScenario::named(name).unwrap()).unwrap();
    let objects: Vec<_> = seq
        .objects()
        .iter()
        .map(|o| (o.name.clone(), seq.mesh(&o.name).unwrap().clone()))
        .collect();
    let scene = dir.join("data/0000");
    assert_eq!(
        write_ycb_scene(
            &scene,
            &dir.join("models"),
            &objects,
            (0..n).map(|i| seq.frame(i))
        )
        .unwrap(),
        n
    );
    (seq, scene, dir)
}

#[test]
fn written_frames_read_back_the_same() {
    let (seq, scene_dir, dir) = written("roundtrip", "banana-flip", 3);
    let scene = YcbVideoScene::open(&scene_dir, None).unwrap();
    assert_eq!(scene.classes(), ["001_banana"]);
    assert_eq!(scene.objects()[0].name, "001_banana");
    for i in 0..3 {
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
        assert_eq!(a.labels, b.labels);
        let (ta, tb) = (
            a.ground_truth[0].camera_from_object,
            b.ground_truth[0].camera_from_object,
        );
        assert!(ta.translation_distance_to(&tb) < 1e-6 && ta.rotation_angle_to(&tb) < 1e-3);
        let (ba, bb) = (
            a.detection("banana").unwrap().bbox,
            b.detection("001_banana").unwrap().bbox,
        );
        assert!((ba.x1 - bb.x1).abs() < 0.01 && (ba.y2 - bb.y2).abs() < 0.01);
    }
    let model = scene.model_dir("001_banana");
    let mesh = load_obj(&model.join("textured_simple.obj")).unwrap();
    // OBJ readers may renumber vertices: compare the geometry, not the indices.
    let original = seq.mesh("banana").unwrap();
    assert_eq!(mesh.triangle_count(), original.triangle_count());
    assert!((mesh.signed_volume() - original.signed_volume()).abs() < 1e-9);
    assert!((mesh.area() - original.area()).abs() < 1e-7);
    assert_eq!(load_xyz(&model.join("points.xyz")).unwrap().len(), 2620);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_independent_recomputation_agrees_on_a_written_scene() {
    let (_, scene_dir, dir) = written("metrics", "can-pole", 6);
    let metrics = dir.join("m.json");
    let out = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
        .args([
            "run",
            "--sequence",
            scene_dir.to_str().unwrap(),
            "--tracker",
            "chpf",
            "--particles",
            "60",
        ])
        .args(["--metrics", metrics.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let Some(check) = common::recompute_metrics(&metrics, &scene_dir, "001_can") else {
        let _ = std::fs::remove_dir_all(&dir);
        return;
    };
    assert!(
        check["max_frame_diff_m"].as_f64().unwrap() < 1e-5,
        "{check}"
    );
    let ours: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&metrics).unwrap()).unwrap();
    assert!(
        (ours["auc_add_s"].as_f64().unwrap() - check["auc_add_s"].as_f64().unwrap()).abs() < 1e-4
    );
    let _ = std::fs::remove_dir_all(&dir);
}
