//! The simulated detector: boxes around the visible pixels, misses, noisy 6D estimates
//! with flips and occlusion failures, seeded per frame and object.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use std::path::PathBuf;

use beliefscope::dataset::detector::{
    DetectorObject, DetectorParams, SimulatedDetector, longest_axis,
};
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::dataset::ycb::YcbVideoScene;
use beliefscope::dataset::{Frame, Sequence};
use beliefscope::mesh::load_obj;

fn mug_frame(index: usize) -> (SynthSequence, Frame) {
    let s = SynthSequence::new(SynthScenario::named("bowl-open").unwrap()).unwrap();
    let f = s.frame(index).unwrap();
    (s, f)
}

#[test]
fn boxes_hold_the_visible_pixels_and_estimates_stay_near_the_truth() {
    let (s, f) = mug_frame(5);
    let mesh = s.mesh("bowl").unwrap();
    let object = DetectorObject {
        name: "bowl",
        mesh,
        label: Some(1),
        flip_axis: None,
    };
    let detector = SimulatedDetector {
        params: DetectorParams {
            box_sigma_px: 0.0,
            ..Default::default()
        },
        seed: 1,
    };
    let (boxes, estimates) = detector.detect(&f, &[object]);
    let b = boxes[0].bbox;
    let labels = f.labels.as_ref().unwrap();
    for y in 0..labels.height {
        for x in 0..labels.width {
            if labels.at(x, y) == Some(1) {
                assert!(
                    x as f32 > b.x1 && (x as f32) < b.x2 && y as f32 > b.y1 && (y as f32) < b.y2
                );
            }
        }
    }
    let truth = f.ground_truth("bowl").unwrap();
    let e = estimates[0].camera_from_object;
    assert!(
        e.translation_distance_to(truth) < 0.06 && e.rotation_angle_to(truth) < 0.6,
        "{e:?}"
    );
}

#[test]
fn flips_and_misses_happen_as_configured() {
    let (s, mut f) = mug_frame(5);
    let mesh = s.mesh("bowl").unwrap();
    let axis = longest_axis(mesh);
    let object = DetectorObject {
        name: "bowl",
        mesh,
        label: Some(1),
        flip_axis: Some(axis),
    };
    let always_flip = SimulatedDetector {
        params: DetectorParams {
            flip_probability: 1.0,
            rotation_sigma_rad: 0.0,
            translation_sigma_m: 0.0,
            ..Default::default()
        },
        seed: 2,
    };
    let truth = *f.ground_truth("bowl").unwrap();
    let (_, e) = always_flip.detect(&f, &[object]);
    assert!(
        (e[0].camera_from_object.rotation_angle_to(&truth) - std::f32::consts::PI).abs() < 1e-3
    );
    // Hidden entirely: no box, and (with certainty here) an occlusion failure.
    f.labels.as_mut().unwrap().labels.fill(0);
    let occluded = SimulatedDetector {
        params: DetectorParams {
            occlusion_failure_probability: 1.0,
            rotation_sigma_rad: 0.0,
            ..Default::default()
        },
        seed: 3,
    };
    let (boxes, e) = occluded.detect(&f, &[object]);
    assert!(boxes.is_empty());
    assert!(e[0].camera_from_object.rotation_angle_to(&truth) > 1e-3);
}

#[test]
fn detections_are_seeded_per_frame() {
    let (s, f) = mug_frame(7);
    let object = DetectorObject {
        name: "bowl",
        mesh: s.mesh("bowl").unwrap(),
        label: Some(1),
        flip_axis: None,
    };
    let d = |seed| {
        SimulatedDetector {
            params: DetectorParams::default(),
            seed,
        }
        .detect(&f, &[object])
    };
    assert_eq!(d(4), d(4));
    assert_ne!(d(4), d(5));
}

#[test]
fn without_labels_the_visible_pixels_come_from_the_depth() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/ycbv/scenes/0001");
    if !dir.is_dir() {
        eprintln!(
            "skipped: the YCB-Video test frames are not at {}",
            dir.display()
        );
        return;
    }
    let scene = YcbVideoScene::open(&dir, None).unwrap();
    let mut f = scene.frame(0).unwrap();
    let dataset_box = f.detection("004_sugar_box").unwrap().bbox;
    f.labels = None;
    let mesh = load_obj(&scene.model_dir("004_sugar_box").join("textured_simple.obj")).unwrap();
    let object = DetectorObject {
        name: "004_sugar_box",
        mesh: &mesh,
        label: None,
        flip_axis: None,
    };
    let detector = SimulatedDetector {
        params: DetectorParams {
            box_sigma_px: 0.0,
            ..Default::default()
        },
        seed: 0,
    };
    let (boxes, _) = detector.detect(&f, &[object]);
    let b = boxes[0].bbox;
    let inter = (b.x2.min(dataset_box.x2) - b.x1.max(dataset_box.x1)).max(0.0)
        * (b.y2.min(dataset_box.y2) - b.y1.max(dataset_box.y1)).max(0.0);
    let iou = inter / (b.width() * b.height() + dataset_box.width() * dataset_box.height() - inter);
    assert!(
        iou > 0.7,
        "IoU {iou} between {b:?} and the dataset's {dataset_box:?}"
    );
}
