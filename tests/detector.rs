//! The simulated detector: boxes around the visible pixels (tight: the pixels' own bounds
//! plus the margin, jittered by the configured σ), misses, noisy 6D estimates with flips
//! and occlusion failures, seeded per frame and object.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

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

/// The sequence's bowl, found in the label images by its label 1, never flipped.
fn labelled_bowl(s: &SynthSequence) -> DetectorObject<'_> {
    DetectorObject {
        name: "bowl",
        mesh: s.mesh("bowl").unwrap(),
        label: Some(1),
        flip_axis: None,
    }
}

/// The simulated detector with the defaults but no box jitter.
fn without_jitter(seed: u64) -> SimulatedDetector {
    SimulatedDetector {
        params: DetectorParams {
            box_sigma_px: 0.0,
            ..Default::default()
        },
        seed,
    }
}

#[test]
fn boxes_hold_the_visible_pixels_and_estimates_stay_near_the_truth() {
    let (s, f) = mug_frame(5);
    let object = labelled_bowl(&s);
    let detector = without_jitter(1);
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
    // Without jitter the box is the labelled pixels' bounds plus the margin, exactly: a
    // box any wider (the whole image holds the pixels too) fails.
    let tight = common::tight_box(labels, 1).unwrap();
    let margin = detector.params.box_margin_px;
    assert!(tight.width() > 20.0 && tight.height() > 20.0, "{tight:?}");
    for (edge, offset) in ["left", "top", "right", "bottom"]
        .iter()
        .zip(common::edge_offsets(&b, &tight, margin))
    {
        assert!(
            offset.abs() < 1e-3,
            "{edge} edge {offset} px off the tight box {tight:?} + {margin} px: {b:?}"
        );
    }
    let truth = f.ground_truth("bowl").unwrap();
    let e = estimates[0].camera_from_object;
    assert!(
        e.translation_distance_to(truth) < 0.06 && e.rotation_angle_to(truth) < 0.6,
        "{e:?}"
    );
}

/// With the default jitter, each edge of the box scatters around the tight box plus the
/// margin as `N(0, σ²)`: over many frames and seeds the offsets have mean 0 and standard
/// deviation σ, and none is beyond 5σ. A box widened by a few pixels, or not jittered,
/// fails.
#[test]
fn box_edges_scatter_by_the_configured_jitter_around_the_tight_box() {
    let s = SynthSequence::new(SynthScenario::named("bowl-open").unwrap()).unwrap();
    let object = labelled_bowl(&s);
    let params = DetectorParams::default();
    let (sigma, margin) = (params.box_sigma_px, params.box_margin_px);
    assert!(sigma > 0.5, "the default jitters the boxes");
    let mut offsets = Vec::new();
    for index in (0..60).step_by(6) {
        let f = s.frame(index).unwrap();
        let tight = common::tight_box(f.labels.as_ref().unwrap(), 1).unwrap();
        for seed in 0..10 {
            let detector = SimulatedDetector {
                params: params.clone(),
                seed,
            };
            let (boxes, _) = detector.detect(&f, &[object]);
            let b = boxes[0].bbox;
            for offset in common::edge_offsets(&b, &tight, margin) {
                assert!(
                    offset.abs() < 5.0 * sigma,
                    "frame {index} seed {seed}: {b:?} vs tight {tight:?}"
                );
                offsets.push(f64::from(offset));
            }
        }
    }
    let n = offsets.len() as f64;
    let mean = offsets.iter().sum::<f64>() / n;
    let sd = (offsets.iter().map(|o| (o - mean).powi(2)).sum::<f64>() / n).sqrt();
    // n = 400: the mean's standard error is σ/20, the deviation's about σ/28.
    assert!(mean.abs() < 0.2 * f64::from(sigma), "mean offset {mean} px");
    assert!(
        (sd / f64::from(sigma) - 1.0).abs() < 0.15,
        "offsets' deviation {sd} px for σ = {sigma} px"
    );
}

/// Without labels the visible pixels are the rendered ones the depth agrees with: on a
/// synthetic frame with no occluder that is the labelled object, less the silhouette
/// pixels the sensor dropped, so the box is the labels' tight box plus the margin to
/// within the pixel or two of dropped edges (here exactly), and never larger.
#[test]
fn without_labels_a_synthetic_box_is_as_tight_as_the_labels_one() {
    let s = SynthSequence::new(SynthScenario::named("bowl-open").unwrap()).unwrap();
    let object = DetectorObject {
        name: "bowl",
        mesh: s.mesh("bowl").unwrap(),
        label: None,
        flip_axis: None,
    };
    let detector = without_jitter(0);
    let margin = detector.params.box_margin_px;
    for index in [0, 30, 59] {
        let mut f = s.frame(index).unwrap();
        let tight = common::tight_box(f.labels.as_ref().unwrap(), 1).unwrap();
        f.labels = None;
        let (boxes, _) = detector.detect(&f, &[object]);
        let b = boxes[0].bbox;
        for offset in common::edge_offsets(&b, &tight, margin) {
            assert!(
                (-2.0..=0.0).contains(&offset),
                "frame {index}: {b:?} vs the labels' {tight:?} + {margin} px"
            );
        }
    }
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
    let object = labelled_bowl(&s);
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
    let Some(dir) = common::shared_path("data/ycbv/scenes/0001") else {
        return;
    };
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
    let detector = without_jitter(0);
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
