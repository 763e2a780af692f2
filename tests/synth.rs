//! The synthetic generator: deterministic frames whose ground truth matches what they
//! show, the depth noise it claims, detections from the visible pixels, and the named
//! scenarios and benchmark set.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use beliefscope::dataset::Sequence;
use beliefscope::dataset::detector::DetectorParams;
use beliefscope::dataset::synth::{LONG_FRAMES, SynthScenario, SynthSequence};
use beliefscope::render::{CpuRenderer, CropCameras, DepthCrops, Renderer};

fn sequence(name: &str) -> SynthSequence {
    SynthSequence::new(SynthScenario::named(name).unwrap()).unwrap()
}

#[test]
fn frames_are_a_function_of_the_scenario_and_index() {
    let s = sequence("can-pole");
    let (a, b) = (s.frame(7).unwrap(), s.frame(7).unwrap());
    assert_eq!(a, b);
    assert_ne!(a.depth, s.frame(8).unwrap().depth);
    assert!(s.frame(60).is_err());
}

#[test]
fn the_ground_truth_renders_onto_its_label_at_the_measured_depth() {
    for name in SynthScenario::NAMES {
        let s = sequence(name);
        for index in [0, 30, 59] {
            let f = s.frame(index).unwrap();
            let object = &s.objects()[0];
            let truth = *f.ground_truth(&object.name).unwrap();
            let mut crops = DepthCrops::new();
            CpuRenderer::new()
                .render(
                    s.mesh(&object.name).unwrap(),
                    CropCameras::Shared(&f.camera),
                    &[truth],
                    &mut crops,
                )
                .unwrap();
            let labels = &f.labels.as_ref().unwrap().labels;
            let depth = f.depth.as_ref().unwrap().depth_m();
            let rendered = crops.crop(0);
            let on_label = labels.iter().filter(|&&l| Some(l) == object.label).count();
            assert!(
                on_label > 200,
                "{name} frame {index}: {on_label} label pixels"
            );
            // Every label pixel is a rendered pixel of the object.
            assert!(
                labels
                    .iter()
                    .zip(rendered)
                    .all(|(&l, &r)| Some(l) != object.label || r > 0.0)
            );
            let mut gaps: Vec<f32> = labels
                .iter()
                .zip(rendered.iter().zip(depth))
                .filter(|(l, (_, d))| Some(**l) == object.label && **d > 0.0)
                .map(|(_, (r, d))| (r - d).abs())
                .collect();
            let mid = gaps.len() / 2;
            let median = *gaps.select_nth_unstable_by(mid, f32::total_cmp).1;
            assert!(
                median < 0.004,
                "{name} frame {index}: median gap {median} m"
            );
        }
    }
}

#[test]
fn background_noise_follows_the_model() {
    let s = sequence("bowl-open");
    let f = s.frame(3).unwrap();
    let depth = f.depth.as_ref().unwrap().depth_m();
    let labels = &f.labels.as_ref().unwrap().labels;
    let wall: Vec<f64> = depth
        .iter()
        .zip(labels)
        .filter(|(d, l)| **l == 0 && **d > 1.3)
        .map(|(d, _)| f64::from(*d) - 1.4)
        .collect();
    let n = wall.len() as f64;
    let mean = wall.iter().sum::<f64>() / n;
    let std = (wall.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n).sqrt();
    // σ(1.4 m) = 1.2 mm + 1.9 mm/m² · (1.0 m)², plus 1 mm quantisation (variance q²/12).
    let expected = (0.0031f64.powi(2) + 0.001f64.powi(2) / 12.0).sqrt();
    assert!(mean.abs() < 2e-4, "bias {mean}");
    assert!((std / expected - 1.0).abs() < 0.1, "σ {std} vs {expected}");
    // Quantised to millimetres, with holes.
    assert!(
        depth
            .iter()
            .all(|d| ((d * 1000.0).round() - d * 1000.0).abs() < 1e-3)
    );
    let missing = depth.iter().filter(|&&d| d == 0.0).count();
    assert!(
        missing > 0 && missing < depth.len() / 20,
        "{missing} missing pixels"
    );
}

/// The generated boxes are the visible pixels' bounds plus the detector's margin, with its
/// jitter: every labelled pixel lies within the jitter's reach of the box, and every edge
/// within 4σ of the tight box (so a box much wider than the object, the whole image say,
/// fails); over the sequence the edges are not biased outwards or inwards.
#[test]
fn detections_cover_the_visible_object() {
    let s = sequence("occluded-mug");
    let sigma = DetectorParams::default().box_sigma_px;
    let reach = 4.0 * sigma;
    let mut offsets = Vec::new();
    for index in 0..60 {
        let f = s.frame(index).unwrap();
        let labels = f.labels.as_ref().unwrap();
        let visible = labels.labels.iter().filter(|&&l| l == 1).count();
        let Some(d) = f.detection("mug") else {
            // Missed only when too little of it shows.
            assert!(
                visible < DetectorParams::default().min_visible_px,
                "frame {index}: {visible} visible pixels and no box"
            );
            continue;
        };
        let (b, tight) = (d.bbox, common::tight_box(labels, 1).unwrap());
        if [0, 25, 50].contains(&index) {
            for y in 0..labels.height {
                for x in 0..labels.width {
                    if labels.at(x, y) == Some(1) {
                        assert!(
                            x as f32 > b.x1 - reach
                                && (x as f32) < b.x2 + reach
                                && y as f32 > b.y1 - reach
                                && (y as f32) < b.y2 + reach,
                            "frame {index}: pixel ({x}, {y}) outside {b:?}"
                        );
                    }
                }
            }
        }
        for offset in common::edge_offsets(&b, &tight, DetectorParams::default().box_margin_px) {
            assert!(
                offset.abs() < reach,
                "frame {index}: {b:?} is not the tight {tight:?} plus the margin"
            );
            offsets.push(f64::from(offset));
        }
    }
    assert!(offsets.len() >= 4 * 50, "{} edges", offsets.len());
    let mean = offsets.iter().sum::<f64>() / offsets.len() as f64;
    assert!(
        mean.abs() < 0.3 * f64::from(sigma),
        "mean edge offset {mean} px"
    );
}

#[test]
fn the_banana_is_half_hidden_first_and_seen_whole_later() {
    let s = sequence("banana-flip");
    let visible = |index| {
        let f = s.frame(index).unwrap();
        f.labels.unwrap().labels.iter().filter(|&&l| l == 1).count()
    };
    let (early, late) = (visible(0), visible(59));
    assert!(
        (early as f64) < 0.7 * late as f64,
        "early {early} px, late {late} px"
    );
    // The simulated detector flips the banana about its symmetry axis now and then.
    let flips = (0..60)
        .filter(|&i| {
            let f = s.frame(i).unwrap();
            let (e, t) = (
                f.pose_estimate("banana").unwrap(),
                f.ground_truth("banana").unwrap(),
            );
            e.rotation_angle_to(t) > 2.0
        })
        .count();
    assert!(
        (3..=30).contains(&flips),
        "{flips} flipped estimates in 60 frames"
    );
}

#[test]
fn every_name_builds_and_the_benchmark_set_has_twenty_sequences() {
    let names = SynthScenario::all_names();
    assert!(names.iter().filter(|n| n.starts_with("bench-")).count() >= 20);
    for name in &names {
        let s = sequence(name);
        let frames = if name == "long-pole" { LONG_FRAMES } else { 60 };
        assert_eq!(s.len(), frames, "{name}");
        assert!(!s.objects().is_empty());
    }
    assert!(SynthScenario::named("bench-20").is_none());
    assert!(SynthScenario::named("nothing").is_none());
}

#[test]
fn two_objects_get_their_own_labels_boxes_and_poses() {
    let s = sequence("mug-and-can");
    assert_eq!(s.objects().len(), 2);
    let f = s.frame(10).unwrap();
    let labels = &f.labels.as_ref().unwrap().labels;
    let reach = 4.0 * DetectorParams::default().box_sigma_px;
    for (i, name) in ["mug", "can"].iter().enumerate() {
        let label = i as u16 + 1;
        assert!(
            labels.iter().filter(|&&l| l == label).count() > 500,
            "{name}"
        );
        assert!(
            f.detection(name).is_some()
                && f.ground_truth(name).is_some()
                && f.pose_estimate(name).is_some()
        );
        // Each box is its own object's: tight around that object's label.
        let tight = common::tight_box(f.labels.as_ref().unwrap(), label).unwrap();
        let b = f.detection(name).unwrap().bbox;
        assert!(
            common::edge_offsets(&b, &tight, DetectorParams::default().box_margin_px)
                .iter()
                .all(|o| o.abs() < reach),
            "{name}: {b:?} vs its label's {tight:?}"
        );
    }
}

#[test]
fn an_object_can_come_from_a_mesh_file() {
    use beliefscope::mesh::write_obj;
    let dir = std::env::temp_dir().join(format!("beliefscope-synth-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tall_box.obj");
    let tall = beliefscope::mesh::builtin::cuboid(glam::Vec3::new(0.04, 0.04, 0.2));
    write_obj(&path, &tall).unwrap();
    let mut scenario = SynthScenario::named("occluded-mug").unwrap();
    scenario.objects[0].name = "tall_box".into();
    scenario.objects[0].mesh_file = Some(path.clone());
    let s = SynthSequence::new(scenario).unwrap();
    assert!((s.mesh("tall_box").unwrap().signed_volume() - tall.signed_volume()).abs() < 1e-9);
    let f = s.frame(0).unwrap();
    assert!(f.labels.unwrap().labels.iter().filter(|&&l| l == 1).count() > 500);
    // A missing file is named.
    let mut broken = SynthScenario::named("occluded-mug").unwrap();
    broken.objects[0].mesh_file = Some(dir.join("missing.obj"));
    let e = SynthSequence::new(broken).unwrap_err().to_string();
    assert!(e.contains("missing.obj"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn long_pole_is_can_pole_for_two_thousand_frames_with_the_can_in_view() {
    let (short, long) = (sequence("can-pole"), sequence("long-pole"));
    assert_eq!(long.len(), LONG_FRAMES);
    // The same scene: its first frames are can-pole's.
    let (a, b) = (short.frame(30).unwrap(), long.frame(30).unwrap());
    assert_eq!(a.depth, b.depth);
    assert_eq!(a.ground_truth("can"), b.ground_truth("can"));
    // Every motion in it is periodic: the can is still in view, and seen, at the end.
    let first = long.frame(0).unwrap();
    for index in [1000, 1999] {
        let f = long.frame(index).unwrap();
        let labels = &f.labels.as_ref().unwrap().labels;
        let seen = labels.iter().filter(|&&l| l == 1).count();
        assert!(seen > 500, "frame {index}: {seen} can pixels");
        let (t0, t) = (
            first.ground_truth("can").unwrap().translation,
            f.ground_truth("can").unwrap().translation,
        );
        assert!(
            t0.distance(t) < 0.05,
            "frame {index}: the can drifted to {t}"
        );
    }
    assert!(long.frame(LONG_FRAMES).is_err());
    // The pole still swings across the can in the last seconds: the can's seen pixels
    // (its silhouette turns about its axis, so only the pole changes them) dip.
    let seen: Vec<usize> = (LONG_FRAMES - 90..LONG_FRAMES)
        .step_by(3)
        .map(|i| {
            let f = long.frame(i).unwrap();
            f.labels
                .as_ref()
                .unwrap()
                .labels
                .iter()
                .filter(|&&l| l == 1)
                .count()
        })
        .collect();
    let (least, most) = (seen.iter().min().unwrap(), seen.iter().max().unwrap());
    assert!(
        (*least as f64) < 0.9 * *most as f64,
        "the pole hides too little of the can: {seen:?}"
    );
}
