//! The estimate and candidate choices on a symmetric object (the bowl, symmetric about its
//! z axis) and an asymmetric one (the banana, alike after a half-turn about y), judged by
//! ADD and ADD-S of the built-in meshes' points:
//! - a set split between the banana's true pose and its flip 3 cm aside, with lighter
//!   fresh candidates of every rotation: the mode-seeking estimate is the truth's, the
//!   weighted mean lies between the two places (Markley's rotation mean does not mix a
//!   half-turn in: the two quaternions are orthogonal, so the heavier wins);
//! - a set spread all round the bowl's axis at the true place (every particle right by
//!   ADD-S): both estimates are right by ADD-S;
//! - the codebook's candidate rotations are right by ADD-S far more often than uniform
//!   ones, for the banana and for the bowl seen into its opening (where a single guess of
//!   the centre's depth behind the surface, 2 cm, fitted the upside-down bowl's templates
//!   better: the codebook searches that depth).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::dataset::Sequence;
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::eval::ModelPoints;
use beliefscope::filter::{
    BoxCandidate, BoxCandidateParams, CandidateDistribution, CodebookCandidate, FilterRng,
    RbpfParams,
};
use beliefscope::mesh::builtin;
use beliefscope::{EstimateKind, EstimateParams, Pose};
use glam::{Quat, Vec3};
use rand::SeedableRng;

fn points(name: &str) -> ModelPoints {
    let mesh = builtin::by_name(name).unwrap();
    ModelPoints::new(
        mesh.sample_surface(500, &mut rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(1)),
    )
}

fn estimates(poses: &[Pose], weights: &[f64]) -> (Pose, Pose) {
    let mean = EstimateParams::default();
    assert_eq!(mean.kind, EstimateKind::Mean);
    let mode = EstimateParams {
        kind: EstimateKind::Mode,
        ..EstimateParams::default()
    };
    (
        mean.of(poses, weights).unwrap(),
        mode.of(poses, weights).unwrap(),
    )
}

/// A small deterministic offset for particle `k`.
fn jitter(k: usize) -> Pose {
    let a = 0.002 * ((k * 7 % 11) as f32 - 5.0);
    Pose::new(
        Quat::from_rotation_x(5.0 * a) * Quat::from_rotation_z(-3.0 * a),
        Vec3::new(a, -0.5 * a, a),
    )
}

#[test]
fn on_the_banana_the_mode_keeps_the_truth_and_the_mean_mixes_in_the_flip() {
    let points = points("banana");
    let truth = Pose::new(
        Quat::from_rotation_y(0.5) * Quat::from_rotation_x(-0.3),
        Vec3::new(0.05, -0.02, 0.7),
    );
    let axis = builtin::flip_axis("banana").unwrap();
    let flipped = Pose::new(
        (truth.rotation * Quat::from_axis_angle(axis, std::f32::consts::PI)).normalize(),
        truth.translation,
    );
    // The flipped hypothesis fits the silhouette 3 cm to the side.
    let flipped = Pose::new(
        flipped.rotation,
        flipped.translation + Vec3::new(0.03, 0.0, 0.0),
    );
    let (mut poses, mut weights) = (Vec::new(), Vec::new());
    for k in 0..50 {
        let base = if k < 30 { truth } else { flipped };
        let j = jitter(k);
        poses.push(Pose::new(
            j.rotation * base.rotation,
            base.translation + j.translation,
        ));
        weights.push(1.0);
    }
    // Fresh box candidates of every rotation, lighter.
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(2);
    for k in 0..20 {
        poses.push(Pose::new(
            beliefscope::geometry::uniform_rotation(&mut rng),
            truth.translation + 2.0 * jitter(k).translation,
        ));
        weights.push(0.3);
    }
    // The flip looks alike: ADD-S forgives it, ADD does not.
    assert!(points.add(&flipped, &truth) > 0.03);
    let (mean, mode) = estimates(&poses, &weights);
    let (mean_add, mode_add) = (points.add(&mean, &truth), points.add(&mode, &truth));
    eprintln!("banana: mean ADD {mean_add}, mode ADD {mode_add}");
    assert!(mode_add < 0.005, "mode ADD {mode_add}");
    assert!(mean_add > 0.008, "mean ADD {mean_add}");
    assert!(
        mean_add > 3.0 * mode_add,
        "mean {mean_add}, mode {mode_add}"
    );
}

#[test]
fn on_the_bowl_both_estimates_are_right_by_add_s() {
    let points = points("bowl");
    let truth = Pose::new(
        Quat::from_rotation_x(0.8) * Quat::from_rotation_y(0.2),
        Vec3::new(-0.03, 0.04, 0.75),
    );
    let (mut poses, mut weights) = (Vec::new(), Vec::new());
    for k in 0..48 {
        let about_axis = Quat::from_rotation_z(std::f32::consts::TAU * k as f32 / 48.0);
        poses.push(Pose::new(
            (truth.rotation * about_axis).normalize(),
            truth.translation + 0.5 * jitter(k).translation,
        ));
        weights.push(1.0 + 0.01 * (k % 5) as f64);
    }
    let (mean, mode) = estimates(&poses, &weights);
    for (what, e) in [("mean", mean), ("mode", mode)] {
        let d = points.add_s(&e, &truth);
        assert!(d < 0.01, "{what} ADD-S {d}");
    }
}

/// Share of 300 candidate rotations at the true place that are within 1 cm ADD-S of the
/// truth, drawn on frame 0 of `sequence` from the codebook or uniformly, the box's centre
/// taken `surface_to_center_m` behind its median depth.
fn right_by_add_s(sequence: &str, codebook: bool, surface_to_center_m: f64) -> f64 {
    let s = SynthSequence::new(SynthScenario::named(sequence).unwrap()).unwrap();
    let object = s.objects()[0].name.clone();
    let mesh = s.mesh(&object).unwrap().clone();
    let frame = s.frame(0).unwrap();
    let truth = *frame.ground_truth(&object).unwrap();
    let points = points(&object);
    let params = BoxCandidateParams {
        surface_to_center_m,
        ..BoxCandidateParams::default()
    };
    let candidates: Box<dyn CandidateDistribution> = if codebook {
        Box::new(CodebookCandidate::new(
            &object,
            &mesh,
            params,
            &RbpfParams::default(),
        ))
    } else {
        Box::new(BoxCandidate {
            object: object.clone(),
            params,
        })
    };
    let mut drawn = Vec::new();
    candidates.sample(&frame, 300, &mut FilterRng::seed_from_u64(4), &mut drawn);
    assert_eq!(drawn.len(), 300);
    let right = drawn
        .iter()
        .filter(|p| {
            let at_truth = Pose::new(p.camera_from_object.rotation, truth.translation);
            points.add_s(&at_truth, &truth) < 0.01
        })
        .count();
    right as f64 / 300.0
}

#[test]
fn codebook_rotations_are_right_more_often_than_uniform_ones_for_the_banana_and_the_bowl() {
    let default = BoxCandidateParams::default().surface_to_center_m;
    // bench-04: the banana in the open, its centre about the default 2 cm behind its
    // visible surface; bench-03: the bowl in the open, seen into its opening, so that its
    // origin lies in front of the visible (inner) surface, which the codebook's search
    // over the centre's depth finds.
    for (sequence, surface_to_center_m) in [
        ("bench-04", default),
        ("bench-03", default),
        ("bench-03", -0.04),
    ] {
        let (codebook, uniform) = (
            right_by_add_s(sequence, true, surface_to_center_m),
            right_by_add_s(sequence, false, surface_to_center_m),
        );
        eprintln!(
            "{sequence} at {surface_to_center_m} m: codebook {codebook:.3}, uniform {uniform:.3}"
        );
        assert!(
            codebook > 2.0 * uniform && codebook > 0.1,
            "{sequence} at {surface_to_center_m} m: codebook {codebook}, uniform {uniform}"
        );
    }
}
