//! The RGB colour evidence model on frames painted from a rendered built-in object:
//! support at the truth, doubt for a shifted hypothesis (background colours inside its
//! silhouette, object colours outside it), ambiguity behind an occluder of a colour
//! neither model explains, and clear errors for missing or mis-sized images.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::Evidence;
use beliefscope::dataset::{Frame, RgbImage};
use beliefscope::evidence::{
    ColourModel, EvidenceModel, RgbEvidence, RgbEvidenceParams, colour_bin,
};
use beliefscope::geometry::{PinholeCamera, Pose};
use beliefscope::mesh::builtin;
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

const MUG: [u8; 3] = [200, 40, 30];

/// A frame whose image is the mug at `truth`, red and shaded by depth, over a wall of
/// grey-blue and brown stripes.
fn painted_frame(truth: &Pose) -> Frame {
    let mesh = builtin::by_name("mug").unwrap();
    let mut crops = DepthCrops::new();
    CpuRenderer::new()
        .render(&mesh, CropCameras::Shared(&CAMERA), &[*truth], &mut crops)
        .unwrap();
    let mut rgb = Vec::with_capacity(160 * 120 * 3);
    for (k, &d) in crops.crop(0).iter().enumerate() {
        let c = if d > 0.0 {
            let shade = (1.3 - d).clamp(0.4, 1.0);
            MUG.map(|v| (f32::from(v) * shade) as u8)
        } else if (k % 160) / 20 % 2 == 0 {
            [90, 100, 120]
        } else {
            [120, 95, 70]
        };
        rgb.extend_from_slice(&c);
    }
    Frame {
        index: 0,
        time_s: 0.0,
        camera: CAMERA,
        depth: None,
        rgb: Some(RgbImage {
            width: 160,
            height: 120,
            rgb,
        }),
        labels: None,
        source: Default::default(),
        detections: Vec::new(),
        pose_estimates: Vec::new(),
        ground_truth: Vec::new(),
    }
}

fn model() -> RgbEvidence {
    RgbEvidence::new(
        &builtin::by_name("mug").unwrap(),
        ColourModel::from_material(&[MUG]).unwrap(),
        RgbEvidenceParams::default(),
    )
}

fn score(model: &RgbEvidence, frame: &Frame, poses: &[Pose]) -> Vec<Evidence> {
    let mut out = vec![Evidence::default(); poses.len()];
    model.score(frame, poses, &mut out).unwrap();
    out
}

fn truth() -> Pose {
    Pose::new(
        Quat::from_rotation_x(1.2) * Quat::from_rotation_z(0.4),
        Vec3::new(0.0, 0.0, 0.7),
    )
}

#[test]
fn the_truth_is_supported_and_a_shifted_hypothesis_doubted() {
    let truth = truth();
    let frame = painted_frame(&truth);
    let model = model();
    let shifted = Pose::new(
        truth.rotation,
        truth.translation + Vec3::new(0.06, 0.0, 0.0),
    );
    let far = Pose::new(truth.rotation, truth.translation + Vec3::new(0.0, 0.1, 0.0));
    let [at_truth, near, away] = score(&model, &frame, &[truth, shifted, far])[..] else {
        unreachable!()
    };
    assert!(at_truth.doubt < 0.05, "{at_truth:?}");
    assert!(at_truth.ambiguity < 0.2, "{at_truth:?}");
    assert!(
        near.doubt > at_truth.doubt + 0.2,
        "{near:?} vs {at_truth:?}"
    );
    assert!(away.doubt > 0.6, "{away:?}");
    assert!(at_truth.likelihood > 2.0 * near.likelihood);
    assert!(near.likelihood > away.likelihood);
    for e in [at_truth, near, away] {
        assert!(e.is_valid() && e.doubt + e.ambiguity <= 1.0 + 1e-12);
    }
}

#[test]
fn an_occluder_of_an_unknown_colour_is_ambiguity_not_doubt() {
    let truth = truth();
    let mut frame = painted_frame(&truth);
    let clear = score(&model(), &frame, &[truth])[0];
    // A small green patch on the mug (1 % of the image): a colour neither the mug nor the
    // rest of the image has.
    let image = frame.rgb.as_mut().unwrap();
    for (k, px) in image.rgb.chunks_exact_mut(3).enumerate() {
        let (x, y) = (k % 160, k / 160);
        if (68..80).contains(&x) && (50..70).contains(&y) {
            px.copy_from_slice(&[40, 160, 60]);
        }
    }
    let hidden = score(&model(), &frame, &[truth])[0];
    assert!(
        hidden.ambiguity > clear.ambiguity + 0.1,
        "{hidden:?} vs {clear:?}"
    );
    assert!(hidden.doubt < 0.1, "{hidden:?}");
}

#[test]
fn bins_ignore_brightness_within_an_intensity_band() {
    let c = [200u8, 100, 50];
    let half = [100u8, 50, 25];
    // Same chromaticity, different intensity band.
    assert_ne!(colour_bin(c), colour_bin(half));
    assert_eq!(colour_bin(c) / 4, colour_bin(half) / 4);
    let m = ColourModel::from_material(&[c]).unwrap();
    assert!(m.probability(half) > 10.0 * m.probability([50, 100, 200]));
    assert!(ColourModel::from_colours(std::iter::empty(), 0.02).is_none());
}

#[test]
fn missing_or_mis_sized_images_are_clear_errors() {
    let truth = truth();
    let model = model();
    let mut frame = painted_frame(&truth);
    frame.rgb = None;
    let mut out = vec![Evidence::default(); 1];
    let e = model.score(&frame, &[truth], &mut out).unwrap_err();
    assert!(e.to_string().contains("colour image"), "{e}");
    let mut frame = painted_frame(&truth);
    frame.rgb.as_mut().unwrap().rgb.truncate(100);
    let e = model.score(&frame, &[truth], &mut out).unwrap_err();
    assert!(e.to_string().contains("160×120"), "{e}");
}
