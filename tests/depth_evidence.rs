//! The depth free-space evidence model: support at the truth, doubt for a hypothesis in
//! front of the observed surface, ambiguity behind it or behind an occluder — on a
//! synthetic frame rendered from a built-in object, and on a real YCB-Video frame.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use beliefscope::Evidence;
use beliefscope::dataset::ycb::YcbVideoScene;
use beliefscope::dataset::{DepthImage, Frame, Sequence};
use beliefscope::evidence::{DepthEvidence, DepthEvidenceParams, EvidenceModel, PixelClass};
use beliefscope::geometry::{PinholeCamera, Pose};
use beliefscope::mesh::{builtin, load_obj};
use beliefscope::render::{CpuRenderer, CropCameras, DepthCrops, Renderer};
use glam::{Quat, Vec3};

const CAMERA: PinholeCamera = PinholeCamera {
    fx: 300.0,
    fy: 300.0,
    cx: 79.5,
    cy: 59.5,
    width: 160,
    height: 120,
};

/// A frame whose depth is the mug rendered at `truth` over a wall 1.5 m away.
fn synthetic_frame(truth: &Pose) -> Frame {
    let mesh = builtin::by_name("mug").unwrap();
    let mut crops = DepthCrops::new();
    CpuRenderer::new()
        .render(&mesh, CropCameras::Shared(&CAMERA), &[*truth], &mut crops)
        .unwrap();
    let depth_m: Vec<f32> = crops
        .crop(0)
        .iter()
        .map(|&d| if d > 0.0 { d } else { 1.5 })
        .collect();
    Frame {
        index: 0,
        time_s: 0.0,
        camera: CAMERA,
        depth: Some(DepthImage::new(160, 120, depth_m).unwrap()),
        rgb: None,
        labels: None,
        source: Default::default(),
        detections: Vec::new(),
        pose_estimates: Vec::new(),
        ground_truth: Vec::new(),
    }
}

fn score(model: &DepthEvidence, frame: &Frame, poses: &[Pose]) -> Vec<Evidence> {
    let mut out = vec![Evidence::default(); poses.len()];
    model.score(frame, poses, &mut out).unwrap();
    out
}

#[test]
fn support_doubt_and_ambiguity_follow_free_space() {
    let truth = Pose::new(
        Quat::from_rotation_x(1.2) * Quat::from_rotation_z(0.4),
        Vec3::new(0.0, 0.0, 0.7),
    );
    let frame = synthetic_frame(&truth);
    let model = DepthEvidence::new(
        &builtin::by_name("mug").unwrap(),
        DepthEvidenceParams::default(),
    );
    let closer = Pose::new(
        truth.rotation,
        truth.translation - Vec3::new(0.0, 0.0, 0.05),
    );
    let farther = Pose::new(
        truth.rotation,
        truth.translation + Vec3::new(0.0, 0.0, 0.05),
    );
    let turned = Pose::new(
        Quat::from_rotation_y(1.5) * truth.rotation,
        truth.translation,
    );
    let e = score(&model, &frame, &[truth, closer, farther, turned]);
    assert!(
        e[0].likelihood > 0.5 && e[0].doubt < 0.05,
        "truth: {:?}",
        e[0]
    );
    assert!(e[1].doubt > 0.5, "in front of the surface: {:?}", e[1]);
    assert!(
        e[2].ambiguity > 0.5 && e[2].doubt < 0.1,
        "behind the surface: {:?}",
        e[2]
    );
    assert!(
        e[3].likelihood < e[0].likelihood && e[3].doubt > e[0].doubt,
        "turned: {:?}",
        e[3]
    );
    for x in &e {
        assert!((x.doubt + x.ambiguity) <= 1.0 + 1e-12);
    }
}

#[test]
fn an_occluder_turns_support_into_ambiguity_not_doubt() {
    let truth = Pose::new(Quat::from_rotation_x(1.2), Vec3::new(0.0, 0.0, 0.7));
    let mut frame = synthetic_frame(&truth);
    // A board 0.3 m from the camera over the left half of the image.
    let depth = frame.depth.as_mut().unwrap().depth_m_mut();
    for y in 0..120 {
        for x in 0..80 {
            depth[y * 160 + x] = 0.3;
        }
    }
    let model = DepthEvidence::new(
        &builtin::by_name("mug").unwrap(),
        DepthEvidenceParams::default(),
    );
    let e = score(&model, &frame, &[truth])[0];
    assert!(e.ambiguity > 0.3 && e.doubt < 0.05, "{e:?}");
}

#[test]
fn hypotheses_off_the_image_or_behind_the_camera_are_ambiguous() {
    let truth = Pose::from_translation(Vec3::new(0.0, 0.0, 0.7));
    let frame = synthetic_frame(&truth);
    let model = DepthEvidence::new(
        &builtin::by_name("mug").unwrap(),
        DepthEvidenceParams::default(),
    );
    let behind = Pose::from_translation(Vec3::new(0.0, 0.0, -0.7));
    let aside = Pose::from_translation(Vec3::new(3.0, 0.0, 0.7));
    for e in score(&model, &frame, &[behind, aside]) {
        assert_eq!(e, Evidence::new(0.0, 0.0, 1.0));
    }
}

#[test]
fn an_explanation_gives_the_same_triple_as_scoring_and_counts_its_pixels() {
    let truth = Pose::new(Quat::from_rotation_x(1.2), Vec3::new(0.0, 0.0, 0.7));
    let mut frame = synthetic_frame(&truth);
    // An occluder over the left third, so that all three classes occur.
    let depth = frame.depth.as_mut().unwrap();
    let width = depth.width() as usize;
    for (k, d) in depth.depth_m_mut().iter_mut().enumerate() {
        if k % width < 60 {
            *d = 0.3;
        }
    }
    let model = DepthEvidence::new(
        &builtin::by_name("mug").unwrap(),
        DepthEvidenceParams::default(),
    );
    let hypotheses = [
        truth,
        truth.compose(&Pose::from_translation(Vec3::new(0.0, 0.0, -0.03))),
        Pose::new(Quat::from_rotation_y(0.7), Vec3::new(0.01, 0.01, 0.65)),
    ];
    let scored = score(&model, &frame, &hypotheses);
    for (h, want) in hypotheses.iter().zip(&scored) {
        let e = model.explain(&frame, h).unwrap().expect("in view");
        assert_eq!(e.evidence, *want);
        let count = |c: PixelClass| e.classes.iter().filter(|&&k| k == c).count() as f64;
        let object = e.classes.len() as f64 - count(PixelClass::Background);
        assert!((count(PixelClass::Doubt) / object - want.doubt).abs() < 1e-12);
        assert!((count(PixelClass::Ambiguity) / object - want.ambiguity).abs() < 1e-12);
        // Rendered depth exactly where the classes say the object is.
        for (d, c) in e.rendered_depth_m.iter().zip(&e.classes) {
            assert_eq!(*d > 0.0, *c != PixelClass::Background);
        }
        assert_eq!(e.class_rgb().len(), e.classes.len() * 3);
    }
    // The three hypotheses together show every class.
    let all: Vec<PixelClass> = hypotheses
        .iter()
        .flat_map(|h| model.explain(&frame, h).unwrap().unwrap().classes)
        .collect();
    for c in [
        PixelClass::Support,
        PixelClass::Doubt,
        PixelClass::Ambiguity,
    ] {
        assert!(all.contains(&c), "{c:?} never occurs");
    }
    let behind = Pose::from_translation(Vec3::new(0.0, 0.0, -0.7));
    assert!(model.explain(&frame, &behind).unwrap().is_none());
}

/// The class of every crop pixel as the model's documentation defines it, one pixel at a
/// time: the pixel's centre in the image, the measured depth of the image pixel it falls
/// in (none off the image, or where the depth is not finite and positive), compared with
/// the rendered depth.
fn per_pixel_classes(frame: &Frame, e: &beliefscope::evidence::Explanation) -> Vec<PixelClass> {
    let side = e.side_px as usize;
    let scale = e.crop.width() / side as f32;
    let depth = frame.depth.as_ref().unwrap();
    e.rendered_depth_m
        .iter()
        .enumerate()
        .map(|(k, &r)| {
            if r <= 0.0 {
                return PixelClass::Background;
            }
            let x = e.crop.x1 + ((k % side) as f32 + 0.5) * scale;
            let y = e.crop.y1 + ((k / side) as f32 + 0.5) * scale;
            let on = x >= -0.5 && y >= -0.5 && x < 159.5 && y < 119.5;
            let (col, row) = ((x + 0.5) as usize, (y + 0.5) as usize);
            let d = if on && col < 160 && row < 120 {
                depth.depth_m()[row * 160 + col]
            } else {
                f32::NAN
            };
            let tau = 0.01;
            if !(d.is_finite() && d > 0.0) {
                PixelClass::Ambiguity
            } else if (d - r).abs() <= tau {
                PixelClass::Support
            } else if d > r + tau {
                PixelClass::Doubt
            } else {
                PixelClass::Ambiguity
            }
        })
        .collect()
}

#[test]
fn every_pixel_is_classified_as_a_per_pixel_comparison_says_on_and_off_the_image() {
    let truth = Pose::new(Quat::from_rotation_x(1.2), Vec3::new(0.0, 0.0, 0.7));
    let mut frame = synthetic_frame(&truth);
    // Missing, infinite, negative and NaN depths among the measured ones, and an occluder.
    let depth = frame.depth.as_mut().unwrap();
    for (k, d) in depth.depth_m_mut().iter_mut().enumerate() {
        *d = match k % 23 {
            0 => 0.0,
            5 => f32::INFINITY,
            9 => -1.0,
            14 => f32::NAN,
            _ if k % 160 < 30 => 0.3,
            _ => *d,
        };
    }
    let model = DepthEvidence::new(
        &builtin::by_name("mug").unwrap(),
        DepthEvidenceParams {
            crop_px: 37,
            ..DepthEvidenceParams::default()
        },
    );
    // In the middle, across each edge and corner.
    let hypotheses: Vec<Pose> = [
        (0.0, 0.0),
        (0.19, 0.0),
        (-0.19, 0.0),
        (0.0, 0.14),
        (0.0, -0.14),
        (0.18, 0.13),
        (-0.2, -0.15),
        (0.005, 0.01),
    ]
    .into_iter()
    .enumerate()
    .map(|(k, (x, y))| {
        let rotation = Quat::from_rotation_x(1.2 + 0.5 * k as f32);
        Pose::new(rotation, Vec3::new(x, y, 0.7 - 0.01 * k as f32))
    })
    .collect();
    let scored = score(&model, &frame, &hypotheses);
    let mut off_image = 0;
    for (h, got) in hypotheses.iter().zip(&scored) {
        let e = model.explain(&frame, h).unwrap().expect("in view");
        let classes = per_pixel_classes(&frame, &e);
        assert_eq!(e.classes, classes, "{h:?}");
        let count = |c: PixelClass| classes.iter().filter(|&&k| k == c).count() as f64;
        let object = classes.len() as f64 - count(PixelClass::Background);
        let (c, a) = (
            count(PixelClass::Doubt) / object,
            count(PixelClass::Ambiguity) / object,
        );
        let u = c + 0.3 * a;
        let sigma = 0.15f64;
        let l =
            (-u * u / (2.0 * sigma * sigma)).exp() / (sigma * (2.0 * std::f64::consts::PI).sqrt());
        assert_eq!((got.doubt, got.ambiguity), (c, a), "{h:?}");
        assert!((got.likelihood - l).abs() <= 1e-12 * l, "{h:?}");
        assert_eq!(e.evidence, *got);
        off_image += usize::from(
            e.crop.x1 < 0.0 || e.crop.y1 < 0.0 || e.crop.x2 > 160.0 || e.crop.y2 > 120.0,
        );
    }
    assert!(off_image >= 6, "only {off_image} crops reach off the image");
}

#[test]
fn random_poses_at_every_crop_size_are_classified_as_per_pixel() {
    let truth = Pose::new(Quat::from_rotation_x(1.2), Vec3::new(0.0, 0.0, 0.7));
    let mut frame = synthetic_frame(&truth);
    let depth = frame.depth.as_mut().unwrap();
    for (k, d) in depth.depth_m_mut().iter_mut().enumerate() {
        *d = match k % 17 {
            0 => 0.0,
            3 => f32::INFINITY,
            6 => f32::NEG_INFINITY,
            8 => -1.0,
            11 => f32::NAN,
            _ if k % 160 < 40 => 0.3 + (k % 7) as f32 * 0.1,
            _ => *d,
        };
    }
    let mut state = 12_345u64;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut checked = 0;
    for crop_px in [1u32, 2, 3, 7, 16, 50, 129] {
        let model = DepthEvidence::new(
            &builtin::by_name("mug").unwrap(),
            DepthEvidenceParams {
                crop_px,
                ..DepthEvidenceParams::default()
            },
        );
        let hypotheses: Vec<Pose> = (0..40)
            .map(|_| {
                let rotation = Quat::from_euler(
                    glam::EulerRot::XYZ,
                    6.3 * uniform(),
                    6.3 * uniform(),
                    6.3 * uniform(),
                );
                let z = 0.25 + 1.5 * uniform();
                let (x, y) = ((uniform() - 0.5) * 0.9 * z, (uniform() - 0.5) * 0.7 * z);
                Pose::new(rotation, Vec3::new(x, y, z))
            })
            .collect();
        let scored = score(&model, &frame, &hypotheses);
        for (h, got) in hypotheses.iter().zip(&scored) {
            let Some(e) = model.explain(&frame, h).unwrap() else {
                assert_eq!(*got, Evidence::new(0.0, 0.0, 1.0));
                continue;
            };
            let classes = per_pixel_classes(&frame, &e);
            assert_eq!(e.classes, classes, "{h:?}, crop {crop_px}");
            let count = |c: PixelClass| classes.iter().filter(|&&k| k == c).count() as f64;
            let object = classes.len() as f64 - count(PixelClass::Background);
            if object > 0.0 {
                let (c, a) = (
                    count(PixelClass::Doubt) / object,
                    count(PixelClass::Ambiguity) / object,
                );
                assert_eq!((got.doubt, got.ambiguity), (c, a), "{h:?}, crop {crop_px}");
                checked += 1;
            } else {
                assert_eq!((got.doubt, got.ambiguity), (0.0, 1.0));
            }
            assert_eq!(e.evidence, *got);
        }
    }
    assert!(checked > 150, "only {checked} hypotheses drew pixels");
}

#[test]
fn an_rgb_only_frame_is_a_clear_error() {
    let mut frame = synthetic_frame(&Pose::from_translation(Vec3::new(0.0, 0.0, 0.7)));
    frame.depth = None;
    let model = DepthEvidence::new(
        &builtin::by_name("mug").unwrap(),
        DepthEvidenceParams::default(),
    );
    let mut out = vec![Evidence::default(); 1];
    let e = model
        .score(&frame, &[Pose::IDENTITY], &mut out)
        .unwrap_err()
        .to_string();
    assert!(e.contains("depth image") && e.contains("RGB-only"), "{e}");
}

#[test]
fn on_real_frames_the_ground_truth_is_supported_and_a_shifted_pose_doubted() {
    let Some(dir) = common::shared_path("data/ycbv/scenes/0001") else {
        return;
    };
    let scene = YcbVideoScene::open(&dir, None).unwrap();
    let frame = scene.frame(0).unwrap();
    for object in ["004_sugar_box", "002_master_chef_can"] {
        let mesh = load_obj(&scene.model_dir(object).join("textured_simple.obj")).unwrap();
        let model = DepthEvidence::new(&mesh, DepthEvidenceParams::default());
        let truth = *frame.ground_truth(object).unwrap();
        let toward = Pose::new(truth.rotation, truth.translation * 0.92);
        let aside = Pose::new(
            truth.rotation,
            truth.translation + Vec3::new(0.04, 0.0, 0.0),
        );
        let e = score(&model, &frame, &[truth, toward, aside]);
        assert!(e[0].doubt < 0.15, "{object} truth: {:?}", e[0]);
        assert!(
            e[0].likelihood > 5.0 * e[1].likelihood,
            "{object}: {:?} vs toward {:?}",
            e[0],
            e[1]
        );
        assert!(e[1].doubt > 0.5, "{object} toward the camera: {:?}", e[1]);
        assert!(
            e[0].likelihood > e[2].likelihood,
            "{object}: {:?} vs aside {:?}",
            e[0],
            e[2]
        );
    }
}
