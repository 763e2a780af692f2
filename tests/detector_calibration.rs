//! The simulated detector's calibration: over the benchmark's frames (`bench-00` …
//! `bench-19`, every other frame), the 6D estimates of the default detector
//! ([`DetectorParams::posecnn`]) reach PoseCNN's published YCB-Video accuracy from RGB
//! (Xiang et al., RSS 2018: ADD AUC 53.7, ADD-S AUC 75.9, both up to 10 cm) within 0.03,
//! and its failures concentrate on occluded objects; its share of estimates within 10 cm
//! ADD-S and its boxes' IoU with the label pixels' tight box are the README's figures;
//! the ideal detector of earlier versions is far better than that. The AUCs are computed here from the distances, not
//! by the detector.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::dataset::Sequence;
use beliefscope::dataset::detector::{DetectorObject, DetectorParams, SimulatedDetector};
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::eval::{ModelPoints, vocap_auc};
use beliefscope::mesh::builtin;
use rand::SeedableRng;

/// PoseCNN's ADD and ADD-S AUCs on YCB-Video from RGB, as the README cites them.
const POSECNN_ADD_AUC: f64 = 0.537;
const POSECNN_ADD_S_AUC: f64 = 0.759;

/// The detector's figures over the benchmark frames.
struct Figures {
    add_auc: f64,
    add_s_auc: f64,
    /// Share of estimates within 10 cm ADD-S.
    within_10cm: f64,
    /// Share of estimates more than 5 cm ADD-S off, on occluded and unoccluded objects.
    far_occluded: f64,
    far_unoccluded: f64,
    /// The boxes' IoU with the tight box of the object's label pixels: 10th percentile and
    /// median, over the frames it was detected in.
    iou_p10: f64,
    iou_median: f64,
}

/// The IoU of two boxes given as (x1, y1, x2, y2).
fn iou(a: [f32; 4], b: [f32; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = f64::from(w * h);
    let area = |r: [f32; 4]| f64::from((r[2] - r[0]) * (r[3] - r[1]));
    inter / (area(a) + area(b) - inter)
}

fn measure(params: &DetectorParams, seed: u64) -> Figures {
    let (mut add, mut add_s) = (Vec::new(), Vec::new());
    let (mut far, mut count) = ([0usize; 2], [0usize; 2]);
    let mut ious = Vec::new();
    for i in 0..20 {
        let name = format!("bench-{i:02}");
        let s = SynthSequence::new(SynthScenario::named(&name).unwrap()).unwrap();
        let object = s.scenario().objects[0].name.clone();
        let mesh = s.mesh(&object).unwrap().clone();
        let points = ModelPoints::new(mesh.sample_surface(
            1000,
            &mut rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(0),
        ));
        let detector = SimulatedDetector {
            params: params.clone(),
            seed: seed ^ i as u64,
        };
        let occluded = usize::from(!s.scenario().occluders.is_empty());
        for f in (0..s.len()).step_by(2) {
            let frame = s.frame(f).unwrap();
            let truth = *frame.ground_truth(&object).unwrap();
            let (boxes, estimates) = detector.detect(
                &frame,
                &[DetectorObject {
                    name: &object,
                    mesh: &mesh,
                    label: Some(1),
                    flip_axis: builtin::flip_axis(&object),
                }],
            );
            let estimate = estimates[0].camera_from_object;
            let labels = frame.labels.as_ref().unwrap();
            let mut tight: Option<[f32; 4]> = None;
            for y in 0..labels.height {
                for x in 0..labels.width {
                    if labels.at(x, y) == Some(1) {
                        let (x, y) = (x as f32, y as f32);
                        let t = tight.get_or_insert([x, y, x + 1.0, y + 1.0]);
                        *t = [
                            t[0].min(x),
                            t[1].min(y),
                            t[2].max(x + 1.0),
                            t[3].max(y + 1.0),
                        ];
                    }
                }
            }
            if let (Some(b), Some(t)) = (boxes.first(), tight) {
                let b = b.bbox;
                // Pixel centres at integers: the box's edges at half pixels.
                ious.push(iou([b.x1 + 0.5, b.y1 + 0.5, b.x2 + 0.5, b.y2 + 0.5], t));
            }
            let d = points.add_s(&estimate, &truth);
            add.push(points.add(&estimate, &truth));
            add_s.push(d);
            count[occluded] += 1;
            far[occluded] += usize::from(d > 0.05);
        }
    }
    ious.sort_by(f64::total_cmp);
    Figures {
        iou_p10: ious[ious.len() / 10],
        iou_median: ious[ious.len() / 2],
        add_auc: vocap_auc(&add, 0.1),
        add_s_auc: vocap_auc(&add_s, 0.1),
        within_10cm: add_s.iter().filter(|&&d| d <= 0.1).count() as f64 / add_s.len() as f64,
        far_occluded: far[1] as f64 / count[1] as f64,
        far_unoccluded: far[0] as f64 / count[0] as f64,
    }
}

#[test]
fn the_default_detector_is_as_accurate_as_posecnn_and_fails_under_occlusion() {
    for seed in [0, 1] {
        let f = measure(&DetectorParams::default(), seed);
        eprintln!(
            "seed {seed}: ADD AUC {:.3}, ADD-S AUC {:.3}, within 10 cm {:.3}, > 5 cm occluded {:.3} / unoccluded {:.3}, box IoU p10 {:.3} median {:.3}",
            f.add_auc,
            f.add_s_auc,
            f.within_10cm,
            f.far_occluded,
            f.far_unoccluded,
            f.iou_p10,
            f.iou_median
        );
        assert!(
            (f.add_auc - POSECNN_ADD_AUC).abs() < 0.03,
            "ADD AUC {}",
            f.add_auc
        );
        assert!(
            (f.add_s_auc - POSECNN_ADD_S_AUC).abs() < 0.03,
            "ADD-S AUC {}",
            f.add_s_auc
        );
        // The figures the README gives for it (its own: PoseCNN publishes no box or
        // 10 cm share to match).
        assert!(
            (f.within_10cm - 0.977).abs() < 0.01,
            "within 10 cm {}",
            f.within_10cm
        );
        assert!(
            (f.iou_median - 0.93).abs() < 0.02 && (f.iou_p10 - 0.84).abs() < 0.03,
            "box IoU median {}, 10th percentile {}",
            f.iou_median,
            f.iou_p10
        );
        assert!(
            f.far_occluded > 1.5 * f.far_unoccluded,
            "failures occluded {} vs unoccluded {}",
            f.far_occluded,
            f.far_unoccluded
        );
    }
}

#[test]
fn the_ideal_detector_is_far_better_than_posecnn() {
    let f = measure(&DetectorParams::ideal(), 0);
    assert!(
        f.add_s_auc > POSECNN_ADD_S_AUC + 0.08,
        "ADD-S AUC {}",
        f.add_s_auc
    );
    assert!(f.add_auc > POSECNN_ADD_AUC + 0.1, "ADD AUC {}", f.add_auc);
}

/// The calibration itself: `BELIEFSCOPE_CALIBRATE="t ray r occ_below occ_p fail fail_t"` prints
/// the figures of those parameters.
#[test]
#[ignore]
fn calibrate() {
    let v: Vec<f64> = std::env::var("BELIEFSCOPE_CALIBRATE")
        .unwrap()
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    let p = DetectorParams {
        translation_sigma_m: v[0] as f32,
        ray_sigma_m: v[1] as f32,
        rotation_sigma_rad: v[2] as f32,
        occluded_below: v[3],
        occlusion_failure_probability: v[4],
        failure_probability: v[5],
        failure_translation_sigma_m: v[6] as f32,
        ..DetectorParams::posecnn()
    };
    let f = measure(&p, 0);
    eprintln!(
        "{v:?}: ADD AUC {:.3}, ADD-S AUC {:.3}, within 10 cm {:.3}, > 5 cm occluded {:.3} / unoccluded {:.3}",
        f.add_auc, f.add_s_auc, f.within_10cm, f.far_occluded, f.far_unoccluded
    );
}
