//! The learned evidence: the doubt classifier's training, its shipped weights, its
//! independence from the likelihood on shapes it never saw, and its failures.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use beliefscope::evidence::{DepthEvidence, DepthEvidenceParams, LearnedEvidence};
use beliefscope::learn::train::{Progress, batch_of, card_path, evaluate};
use beliefscope::learn::{
    Architecture, Card, DoubtClassifier, LearnError, ModelKind, PairGenerator, PairSpec,
    PositiveBand, ShapeSet, TrainSpec, Weights, auroc, shipped_doubt_classifier,
};
use beliefscope::session::Mode;
use beliefscope::{Evidence, EvidenceModel};

/// A network small enough to train in a test.
fn tiny() -> TrainSpec {
    TrainSpec {
        steps: 200,
        batch: 16,
        learning_rate: 2e-3,
        architecture: Architecture {
            side_px: 16,
            input_channels: 4,
            encoder_channels: vec![6, 8],
            hidden: [16, 8],
            code_len: 16,
            ..Architecture::default()
        },
        frame_px: 32,
        validation_pairs: 96,
        validate_every: 50,
        checkpoint_every: 1000,
        ..TrainSpec::default()
    }
}

fn train_to(spec: &TrainSpec, out: &Path, stop_at: Option<usize>) -> Result<Card, LearnError> {
    beliefscope::learn::train(spec, out, "test", &mut |p| match p {
        Progress::Logged(point) => Some(point.step) != stop_at,
        _ => true,
    })
}

#[test]
fn a_short_training_run_lowers_the_loss_the_same_way_twice_and_resumes_exactly() {
    let dir = common::scratch("learned-train");
    let spec = tiny();
    let (a, b, c) = (dir.join("a.bsw"), dir.join("b.bsw"), dir.join("c.bsw"));
    let card = common::one_thread(|| train_to(&spec, &a, None)).expect("train");
    let first = &card.log[0];
    let last = card.log.last().expect("log");
    assert!(
        last.train_loss < 0.85 * first.train_loss && last.validation_loss < first.validation_loss,
        "the loss did not fall: {:?}",
        card.log
    );
    assert!(last.validation_auroc > 0.7, "{:?}", card.log);
    // The same spec, the same weights, bit for bit.
    common::one_thread(|| train_to(&spec, &b, None)).expect("train again");
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    // Stopped at step 100 and resumed: the same weights as without the stop.
    let stopped = common::one_thread(|| train_to(&spec, &c, Some(100)));
    assert!(
        matches!(stopped, Err(LearnError::Interrupted { step: 100, .. })),
        "{stopped:?}"
    );
    assert!(!c.exists());
    let resumed = common::one_thread(|| train_to(&spec, &c, None)).expect("resume");
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&c).unwrap());
    assert_eq!(resumed.log, card.log);
    // The card says how the weights were made and what they score.
    let written: Card =
        serde_json::from_str(&std::fs::read_to_string(card_path(&a)).unwrap()).unwrap();
    assert_eq!(written.spec, spec);
    assert_eq!(written.validation_auroc, last.validation_auroc);
    let _ = std::fs::remove_dir_all(&dir);
}

fn shipped_card(name: &str) -> Card {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets")
        .join(format!("{name}.json"));
    serde_json::from_str(&std::fs::read_to_string(&path).expect("card")).expect("card json")
}

#[test]
fn the_shipped_weights_reproduce_their_cards_validation_auroc() {
    // The compiled-in classifiers (`--evidence learned`) and the wide-band ones read as
    // files (`--evidence learned:assets/chpf-doubt-MODE-wide.bsw`).
    for (mode, wide) in [
        (Mode::Rgbd, false),
        (Mode::Rgb, false),
        (Mode::Rgbd, true),
        (Mode::Rgb, true),
    ] {
        let name = format!(
            "chpf-doubt-{}{}",
            mode.name(),
            if wide { "-wide" } else { "" }
        );
        let card = shipped_card(&name);
        let weights = if wide {
            let file = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("assets")
                .join(format!("{name}.bsw"));
            Weights::load(&file, ModelKind::ChpfDoubt, mode).expect("wide weights")
        } else {
            shipped_doubt_classifier(mode)
                .expect("shipped weights")
                .weights()
                .clone()
        };
        let classifier = DoubtClassifier::new(weights).expect("a classifier");
        assert_eq!(classifier.architecture(), &card.spec.architecture);
        assert_eq!(card.validation_pairs.mode, mode);
        assert!(
            card.command.starts_with("beliefscope train "),
            "{}",
            card.command
        );
        // The wide band is what its card and its command say, the others the default.
        let band = if wide {
            PositiveBand {
                translation_m: 0.03,
                rotation_deg: 15.0,
            }
        } else {
            PositiveBand::default()
        };
        assert_eq!(card.validation_pairs.positive, band, "{name}");
        assert_eq!(card.training_pairs.positive, band, "{name}");
        assert_eq!(
            card.command
                .contains("--positive-translation-m 0.03 --positive-rotation-deg 15"),
            wide,
            "{}",
            card.command
        );
        let generator = PairGenerator::new(card.validation_pairs.clone()).unwrap();
        let (inputs, labels, _) = batch_of(
            &generator,
            0..card.spec.validation_pairs as u64,
            card.spec.architecture.side_px,
        )
        .unwrap();
        let (_, measured) = evaluate(classifier.weights(), &inputs, &labels).unwrap();
        assert!(
            (measured - card.validation_auroc).abs() <= 0.01,
            "{name}: AUROC {measured} against the card's {}",
            card.validation_auroc
        );
    }
}

/// The classifier's doubt of every pair of `inputs`.
fn doubts(classifier: &DoubtClassifier, inputs: &beliefscope::learn::InputBatch) -> Vec<f64> {
    classifier
        .doubt(inputs)
        .unwrap()
        .iter()
        .map(|&c| f64::from(c))
        .collect()
}

#[test]
fn the_learned_doubt_separates_held_out_pairs_even_among_equal_likelihoods() {
    // Shapes training never saw (tori, ellipsoids, capsules) and another seed.
    let generator = PairGenerator::new(PairSpec {
        seed: 424_242,
        shapes: ShapeSet::HeldOut,
        ..PairSpec::default()
    })
    .unwrap();
    let classifier = shipped_doubt_classifier(Mode::Rgbd).unwrap();
    let side = classifier.architecture().side_px;
    let (inputs, labels, pairs) = batch_of(&generator, 0..4000, side).unwrap();
    let learned = doubts(&classifier, &inputs);
    let negative: Vec<bool> = labels.iter().map(|&y| y > 0.5).collect();
    // The depth model's L and C on the same pairs.
    let (mut likelihood, mut depth_doubt) = (Vec::new(), Vec::new());
    for p in &pairs {
        let model = DepthEvidence::new(&p.mesh, DepthEvidenceParams::default());
        let mut e = [Evidence::default()];
        model.score(&p.frame, &[p.hypothesis], &mut e).unwrap();
        likelihood.push(e[0].likelihood);
        depth_doubt.push(e[0].doubt);
    }
    let overall = auroc(&learned, &negative);
    let learned_deciles = common::auroc_by_decile(&likelihood, &learned, &negative, 25);
    let depth_deciles = common::auroc_by_decile(&likelihood, &depth_doubt, &negative, 25);
    println!(
        "held-out AUROC: learned C {overall:.3}, depth C {:.3}",
        auroc(&depth_doubt, &negative)
    );
    for ((lo, hi, a), (_, _, d)) in learned_deciles.iter().zip(&depth_deciles) {
        println!("L in [{lo:.3}, {hi:.3}]: learned C {a:.3}, depth C {d:.3}");
    }
    assert!(overall >= 0.9, "learned C's AUROC {overall}");
    assert!(
        learned_deciles.len() >= 2,
        "too few deciles of L hold both kinds: {learned_deciles:?}"
    );
    for (lo, hi, a) in &learned_deciles {
        assert!(*a >= 0.75, "AUROC {a} among pairs with L in [{lo}, {hi}]");
    }
}

#[test]
fn the_rgb_doubt_separates_held_out_pairs() {
    let generator = PairGenerator::new(PairSpec {
        seed: 424_243,
        mode: Mode::Rgb,
        shapes: ShapeSet::HeldOut,
        ..PairSpec::default()
    })
    .unwrap();
    let classifier = shipped_doubt_classifier(Mode::Rgb).unwrap();
    let (inputs, labels, _) =
        batch_of(&generator, 0..2000, classifier.architecture().side_px).unwrap();
    let learned = doubts(&classifier, &inputs);
    let negative: Vec<bool> = labels.iter().map(|&y| y > 0.5).collect();
    let a = auroc(&learned, &negative);
    println!("held-out RGB AUROC: learned C {a:.3}");
    assert!(a >= 0.85, "RGB learned C's AUROC {a}");
}

/// The positives of the first `n` pairs of `band`: each one's distance from the truth,
/// metres, and its rotation from the truth, degrees (from the quaternions' dot product).
fn positive_offsets(band: PositiveBand, n: u64) -> Vec<(f32, f32)> {
    let generator = PairGenerator::new(PairSpec {
        seed: 77,
        frame_px: 32,
        positive: band,
        ..PairSpec::default()
    })
    .unwrap();
    (0..n)
        .map(|i| generator.pair(i).unwrap())
        .filter(|p| p.negative.is_none())
        .map(|p| {
            let dot = p.truth.rotation.dot(p.hypothesis.rotation).abs().min(1.0);
            (
                (p.hypothesis.translation - p.truth.translation).length(),
                2.0 * dot.acos().to_degrees(),
            )
        })
        .collect()
}

#[test]
fn positives_stay_within_their_band_and_a_wider_band_reaches_past_the_default() {
    let default = positive_offsets(PositiveBand::default(), 120);
    let wide = PositiveBand {
        translation_m: 0.03,
        rotation_deg: 15.0,
    };
    let widened = positive_offsets(wide, 120);
    assert!(default.len() >= 40 && widened.len() >= 40);
    // f32 rounding of the pose and of the angle from the dot product.
    let within = |(t, r): (f32, f32), band: PositiveBand| {
        t <= band.translation_m + 1e-5 && r <= band.rotation_deg + 0.1
    };
    for &o in &default {
        assert!(within(o, PositiveBand::default()), "{o:?} outside 1 cm, 5°");
    }
    for &o in &widened {
        assert!(within(o, wide), "{o:?} outside 3 cm, 15°");
    }
    // Each axis on its own: about 63 % of uniform draws in [0, 3 cm] are past 1.1 cm, and
    // of those in [0°, 15°] past 5.5°.
    type Axis = fn(&(f32, f32)) -> bool;
    let beyond =
        |v: &[(f32, f32)], axis: Axis| v.iter().filter(|o| axis(o)).count() as f64 / v.len() as f64;
    let far: Axis = |o| o.0 > 0.011;
    let turned: Axis = |o| o.1 > 5.5;
    assert_eq!(beyond(&default, far), 0.0);
    assert_eq!(beyond(&default, turned), 0.0);
    for (axis, name) in [(far, "translation"), (turned, "rotation")] {
        let share = beyond(&widened, axis);
        assert!(
            share > 0.4,
            "the wide band's positives are not wider in {name} ({share}): {widened:?}"
        );
    }
}

#[test]
fn only_the_doubt_classifier_takes_a_positive_band() {
    let wide = PositiveBand {
        translation_m: 0.03,
        rotation_deg: 15.0,
    };
    let embedding = TrainSpec {
        kind: ModelKind::Embedding,
        positive: wide,
        ..tiny()
    };
    let dir = common::scratch("learned-band-embedding");
    let err = train_to(&embedding, &dir.join("e.bsw"), None)
        .expect_err("an embedding with a band must be refused")
        .to_string();
    assert!(err.contains("band") && err.contains("embedding"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_positive_band_that_reaches_the_negatives_is_refused() {
    for (translation_m, rotation_deg, word) in [
        (0.05, 5.0, "translation"),
        (-0.01, 5.0, "translation"),
        (f32::NAN, 5.0, "translation"),
        (0.01, 30.0, "rotation"),
        (0.01, f32::INFINITY, "rotation"),
    ] {
        let Err(err) = PairGenerator::new(PairSpec {
            positive: PositiveBand {
                translation_m,
                rotation_deg,
            },
            ..PairSpec::default()
        }) else {
            panic!("the band ({translation_m} m, {rotation_deg}°) must be refused");
        };
        let err = err.to_string();
        assert!(err.contains(word) && err.contains("negatives"), "{err}");
    }
}

#[test]
fn train_takes_the_band_for_the_classifier_only_and_refuses_one_that_reaches_the_negatives() {
    let dir = common::scratch("learned-band-flags");
    let out = dir.join("w.bsw");
    let out = out.to_str().unwrap();
    let (ok, _, err) = common::beliefscope(&[
        "train",
        "--kind",
        "embedding",
        "--positive-rotation-deg",
        "10",
        "--out",
        out,
    ]);
    assert!(!ok && err.contains("--kind chpf-doubt"), "{err}");
    let (ok, _, err) = common::beliefscope(&[
        "train",
        "--positive-translation-m",
        "0.08",
        "--steps",
        "1",
        "--out",
        out,
    ]);
    assert!(
        !ok && err.contains("translation 0.08 m") && err.contains("negatives"),
        "{err}"
    );
    // The rotation flag reaches the rotation bound, not the translation one.
    let (ok, _, err) = common::beliefscope(&[
        "train",
        "--positive-rotation-deg",
        "30",
        "--steps",
        "1",
        "--out",
        out,
    ]);
    assert!(!ok && err.contains("rotation 30°"), "{err}");
    assert!(!Path::new(out).exists());
    let _ = std::fs::remove_dir_all(dir);
}

fn write_bytes(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn a_weights_file_of_the_wrong_kind_shape_modality_or_version_is_a_clear_error() {
    let dir = common::scratch("learned-bad-weights");
    let good = dir.join("good.bsw");
    let weights = shipped_doubt_classifier(Mode::Rgbd)
        .unwrap()
        .weights()
        .clone();
    weights.save(&good).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let header_end = bytes
        .iter()
        .enumerate()
        .filter(|(_, b)| **b == b'\n')
        .nth(1)
        .map(|(i, _)| i)
        .unwrap();
    let header = String::from_utf8(bytes[..header_end].to_vec()).unwrap();
    let with_header = |h: String| {
        let mut v = h.into_bytes();
        v.extend_from_slice(&bytes[header_end..]);
        v
    };
    let check = |path: &Path, mode: Mode, needle: &str| {
        let err = DoubtClassifier::load(path, mode)
            .expect_err("must fail")
            .to_string();
        assert!(
            err.contains(&path.display().to_string()) && err.contains(needle),
            "{err}"
        );
    };
    check(&good, Mode::Rgb, "trained for --mode rgbd");
    check(
        &write_bytes(&dir, "png.bsw", b"\x89PNG\r\n\x1a\n"),
        Mode::Rgbd,
        "not a beliefscope weights file",
    );
    check(
        &write_bytes(
            &dir,
            "v9.bsw",
            &with_header(header.replace("\"version\":1", "\"version\":9")),
        ),
        Mode::Rgbd,
        "format version 9",
    );
    check(
        &write_bytes(
            &dir,
            "shape.bsw",
            &with_header(header.replacen("[16,4,3,3]", "[16,3,3,3]", 1)),
        ),
        Mode::Rgbd,
        "shape",
    );
    check(
        &write_bytes(&dir, "short.bsw", &bytes[..bytes.len() - 100]),
        Mode::Rgbd,
        "truncated",
    );
    // Through the command line, the file named.
    let (ok, _, err) = common::beliefscope(&[
        "run",
        "--sequence",
        "builtin:banana-flip",
        "--tracker",
        "chpf",
        "--frames",
        "2",
        "--evidence",
        &format!("learned:{}", dir.join("png.bsw").display()),
    ]);
    assert!(
        !ok && err.contains("png.bsw") && err.contains("not a beliefscope weights file"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The first frame of `builtin:banana-flip`, its mesh, and hypotheses around the truth.
fn banana_frame() -> (
    beliefscope::dataset::Frame,
    beliefscope::mesh::TriangleMesh,
    Vec<beliefscope::Pose>,
) {
    use beliefscope::dataset::Sequence;
    use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
    let sequence = SynthSequence::new(SynthScenario::named("banana-flip").unwrap()).unwrap();
    let frame = sequence.frame(5).unwrap();
    let mesh = sequence.mesh("banana").unwrap().clone();
    let truth = *frame.ground_truth("banana").unwrap();
    let hypotheses = (0..200)
        .map(|i| {
            let a = i as f32 * 0.37;
            beliefscope::Pose::new(
                (glam::Quat::from_rotation_y(0.03 * (i % 7) as f32) * truth.rotation).normalize(),
                truth.translation
                    + glam::Vec3::new(a.sin(), a.cos(), (2.0 * a).sin()) * 0.002 * (i % 40) as f32,
            )
        })
        .collect();
    (frame, mesh, hypotheses)
}

fn learned_on(
    mesh: &beliefscope::mesh::TriangleMesh,
    classifier: DoubtClassifier,
) -> LearnedEvidence {
    let base: Arc<dyn EvidenceModel> =
        Arc::new(DepthEvidence::new(mesh, DepthEvidenceParams::default()));
    LearnedEvidence::new(base, 2.66, mesh, Arc::new(classifier), Mode::Rgbd)
}

#[test]
fn the_learned_evidence_is_the_same_at_any_thread_count() {
    let (frame, mesh, hypotheses) = banana_frame();
    let model = learned_on(&mesh, shipped_doubt_classifier(Mode::Rgbd).unwrap());
    let score = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let mut out = vec![Evidence::default(); hypotheses.len()];
                model.score(&frame, &hypotheses, &mut out).unwrap();
                out
            })
    };
    let one = score(1);
    assert!(one.iter().any(|e| e.doubt > 0.0) && one.iter().all(|e| e.is_valid()));
    for threads in [2, 3] {
        assert_eq!(score(threads), one, "{threads} threads");
    }
    // The doubt is the classifier's, not the depth model's count.
    let depth = DepthEvidence::new(&mesh, DepthEvidenceParams::default());
    let mut plain = vec![Evidence::default(); hypotheses.len()];
    depth.score(&frame, &hypotheses, &mut plain).unwrap();
    assert!(
        one.iter()
            .zip(&plain)
            .all(|(l, d)| l.likelihood == d.likelihood && l.ambiguity == d.ambiguity)
    );
    assert!(one.iter().zip(&plain).any(|(l, d)| l.doubt != d.doubt));
}

#[test]
fn a_nan_from_the_network_stops_the_step_with_the_filters_error() {
    let (frame, mesh, _) = banana_frame();
    let mut weights: Weights = shipped_doubt_classifier(Mode::Rgbd)
        .unwrap()
        .weights()
        .clone();
    let last = weights.tensors.last_mut().unwrap();
    assert_eq!(last.name, "head.2.bias");
    last.values[0] = f32::NAN;
    let evidence: Arc<dyn EvidenceModel> =
        Arc::new(learned_on(&mesh, DoubtClassifier::new(weights).unwrap()));
    let config = beliefscope::TrackerConfig::default();
    let mut filter =
        beliefscope::ParticleFilter::new("chpf", config, "banana", evidence, 0).unwrap();
    let err = filter
        .step(&frame)
        .expect_err("a NaN doubt must stop the step");
    let text = err.to_string();
    assert!(
        text.contains("doubt") && text.contains("NaN") && text.contains("learned"),
        "{text}"
    );
    assert_eq!(ModelKind::ChpfDoubt.name(), "chpf-doubt");
}

/// Per frame of CH-PF on `builtin:banana-flip` (N = 100, seed `seed`): ADD (m) and rate,
/// with `evidence`.
fn banana_run(evidence: &str, seed: u64) -> Vec<(f64, f64)> {
    use beliefscope::run::{EvidenceChoice, ObjectMetrics, RunSpec, TrackerOptions, TrackerSpec};
    let spec = RunSpec {
        sequence: "builtin:banana-flip".into(),
        trackers: TrackerSpec::from_names("chpf", &TrackerOptions::particles(100)).unwrap(),
        evidence: Some(EvidenceChoice::parse(evidence).unwrap()),
        seed,
        ..RunSpec::default()
    };
    let mut run = spec.open_object().unwrap();
    let mut metrics = ObjectMetrics::new(run.info(), &run.subject().object);
    run.run_all(&mut [&mut metrics]).unwrap();
    metrics.finish()[0]
        .frames
        .iter()
        .map(|f| (f.add.unwrap(), f.rate))
        .collect()
}

#[test]
fn with_learned_doubt_chpf_keeps_reinvigorating_while_its_estimate_is_wrong() {
    // On builtin:banana-flip CH-PF starts on the flipped banana and, when the post slides
    // away, its estimate ends up tens of centimetres off. The depth model's doubt is a
    // share of the same pixels that make its likelihood, so a wrong estimate that fits
    // some surface well is not doubted and the rate falls; the classifier doubts it.
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    for seed in 0..3 {
        let (mut learned_wrong, mut depth_wrong) = (Vec::new(), Vec::new());
        for (add, rate) in banana_run("learned", seed) {
            if add > 0.05 {
                learned_wrong.push(rate);
            }
        }
        for (add, rate) in banana_run("depth", seed) {
            if add > 0.3 {
                depth_wrong.push(rate);
            }
        }
        assert!(
            learned_wrong.len() >= 20 && !depth_wrong.is_empty(),
            "seed {seed}: the estimate was not wrong long enough to test"
        );
        let (l, d) = (mean(&learned_wrong), mean(&depth_wrong));
        println!("seed {seed}: rate while wrong, learned {l:.2}, depth {d:.2}");
        assert!(l > 0.4, "seed {seed}: learned rate while wrong {l}");
        assert!(d < 0.2, "seed {seed}: depth rate while far off {d}");
    }
}

#[test]
fn a_colour_image_that_does_not_fit_its_camera_is_an_error_not_a_panic() {
    let (mut frame, mesh, hypotheses) = banana_frame();
    let model = learned_on(&mesh, shipped_doubt_classifier(Mode::Rgbd).unwrap());
    if let Some(rgb) = frame.rgb.as_mut() {
        rgb.rgb.truncate(rgb.rgb.len() / 2);
    }
    let mut out = vec![Evidence::default(); hypotheses.len()];
    let err = model
        .score(&frame, &hypotheses, &mut out)
        .expect_err("a short colour image must be refused")
        .to_string();
    assert!(
        err.contains("colour image") && err.contains("bytes"),
        "{err}"
    );
}

#[test]
fn fine_tuning_starts_from_the_given_weights_and_fits_the_object_better() {
    let dir = common::scratch("learned-finetune");
    // An object-agnostic start, a few steps on the training shapes.
    let base = TrainSpec {
        steps: 60,
        ..tiny()
    };
    let start = dir.join("start.bsw");
    common::one_thread(|| train_to(&base, &start, None)).expect("train the start");
    let start_weights = Weights::load(&start, ModelKind::ChpfDoubt, Mode::Rgbd).unwrap();
    // One object, a torus (never among the training shapes), as a mesh file.
    let object = dir.join("torus.obj");
    beliefscope::mesh::write_obj(
        &object,
        &beliefscope::mesh::builtin::torus(0.05, 0.018, 32, 16),
    )
    .unwrap();
    let object_pairs = PairGenerator::new(PairSpec {
        seed: 4242,
        mode: Mode::Rgbd,
        shapes: ShapeSet::Files,
        mesh_files: vec![object.clone()],
        frame_px: 32,
        ..PairSpec::default()
    })
    .unwrap();
    let (inputs, labels, _) = batch_of(&object_pairs, 0..128, 16).unwrap();
    let (before, _) = evaluate(&start_weights, &inputs, &labels).unwrap();
    let tune = |steps: usize, learning_rate: f64, out: &Path| {
        let spec = TrainSpec {
            steps,
            learning_rate,
            seed: 9,
            shapes: ShapeSet::Files,
            mesh_files: vec![object.clone()],
            init: Some(start.clone()),
            validate_every: steps,
            ..tiny()
        };
        common::one_thread(|| train_to(&spec, out, None)).expect("fine-tune");
        Weights::load(out, ModelKind::ChpfDoubt, Mode::Rgbd).unwrap()
    };
    // A step of no size keeps the start's weights: training began from them.
    let kept = tune(1, 1e-30, &dir.join("kept.bsw"));
    for (a, b) in kept.tensors.iter().zip(&start_weights.tensors) {
        assert_eq!(a.name, b.name);
        assert!(
            a.values
                .iter()
                .zip(&b.values)
                .all(|(x, y)| (x - y).abs() < 1e-6),
            "{} moved",
            a.name
        );
    }
    // Fine-tuned on the torus, the loss on the torus' own (other-seed) pairs falls.
    let tuned = tune(120, 2e-3, &dir.join("tuned.bsw"));
    let (after, _) = evaluate(&tuned, &inputs, &labels).unwrap();
    assert!(
        after < 0.9 * before,
        "loss on the object {before} → {after}"
    );
    // Weights of another modality, or another architecture, are refused, naming the file.
    let rgb = dir.join("rgb.bsw");
    Weights {
        mode: Mode::Rgb,
        ..start_weights.clone()
    }
    .save(&rgb)
    .unwrap();
    let wrong = TrainSpec {
        init: Some(rgb.clone()),
        ..base.clone()
    };
    let e = train_to(&wrong, &dir.join("x.bsw"), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("rgb.bsw"), "{e}");
    let wider = TrainSpec {
        init: Some(start.clone()),
        architecture: Architecture {
            side_px: 32,
            ..tiny().architecture
        },
        ..base
    };
    let e = train_to(&wider, &dir.join("y.bsw"), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("start.bsw") && e.contains("architecture"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
