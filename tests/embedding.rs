//! The embedding likelihood: the augmented autoencoder's training, its shipped weights,
//! how well its `L` tells negatives from positives on shapes it never saw, the learned
//! doubt's independence from it, and its failures.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::path::Path;
use std::sync::Arc;

use beliefscope::evidence::{DepthEvidence, DepthEvidenceParams, LearnedEvidence};
use beliefscope::learn::train::{batch_of, evaluate_embedding, truth_batch_of};
use beliefscope::learn::{
    Architecture, Card, EmbedNet, Embedding, INPUT_CHANNELS, InputBatch, LearnError, ModelKind,
    PairGenerator, PairSpec, ShapeSet, TrainSpec, Weights, auroc, shipped_doubt_classifier,
    shipped_embedding,
};
use beliefscope::session::Mode;
use beliefscope::{Evidence, EvidenceModel};
use burn::tensor::{Device, Tensor, TensorData};

/// An autoencoder small enough to train in a test.
fn tiny() -> TrainSpec {
    TrainSpec {
        kind: ModelKind::Embedding,
        steps: 150,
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

/// The mean squared error of `weights`' reconstructions of `batch`'s observed crops
/// against its rendered crops, summed here element by element.
fn reconstruction_error(weights: &Weights, batch: &InputBatch) -> f64 {
    let device = Device::flex();
    let net = EmbedNet::from_weights(weights, &device).unwrap();
    let side = weights.architecture.side_px as usize;
    let n = batch.has_crop.len();
    let x = Tensor::<4>::from_data(
        TensorData::new(batch.observed.clone(), [n, INPUT_CHANNELS, side, side]),
        &device,
    );
    let r: Vec<f32> = net
        .decode(net.encode(x))
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert_eq!(r.len(), batch.rendered.len());
    r.iter()
        .zip(&batch.rendered)
        .map(|(&a, &b)| f64::from(a - b).powi(2))
        .sum::<f64>()
        / r.len() as f64
}

#[test]
fn a_short_embedding_training_run_lowers_the_reconstruction_error_the_same_way_twice() {
    let dir = common::scratch("embedding-train");
    let spec = tiny();
    let (a, b) = (dir.join("a.bsw"), dir.join("b.bsw"));
    let card = common::one_thread(|| beliefscope::learn::train(&spec, &a, "test", &mut |_| true))
        .expect("train");
    let first = &card.log[0];
    let last = card.log.last().expect("log");
    assert!(
        last.validation_loss < first.validation_loss,
        "the loss did not fall: {:?}",
        card.log
    );
    // Against the untrained network of the same seed, on pairs neither run saw,
    // measured here.
    let fresh = Weights {
        kind: ModelKind::Embedding,
        mode: Mode::Rgbd,
        architecture: spec.architecture.clone(),
        tensors: EmbedNet::init(&spec.architecture, spec.seed, &Device::flex())
            .unwrap()
            .tensors(&spec.architecture)
            .unwrap(),
        likelihood_sigma: None,
        robot: None,
        point: None,
    };
    let trained = Weights::load(&a, ModelKind::Embedding, Mode::Rgbd).unwrap();
    let unseen = PairGenerator::new(PairSpec {
        seed: 777,
        frame_px: 32,
        negatives: 0.0,
        ..PairSpec::default()
    })
    .unwrap();
    let truths = truth_batch_of(&unseen, 0..64, 16, true).unwrap();
    let (before, after) = (
        reconstruction_error(&fresh, &truths),
        reconstruction_error(&trained, &truths),
    );
    assert!(
        after < 0.5 * before,
        "reconstruction error {before} → {after}"
    );
    // The same spec, the same weights, bit for bit.
    common::one_thread(|| beliefscope::learn::train(&spec, &b, "test", &mut |_| true))
        .expect("again");
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let _ = std::fs::remove_dir_all(&dir);
}

fn shipped_card(mode: Mode) -> Card {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets")
        .join(format!("embedding-{}.json", mode.name()));
    serde_json::from_str(&std::fs::read_to_string(&path).expect("card")).expect("card json")
}

#[test]
fn the_shipped_embeddings_reproduce_their_cards_validation_figures() {
    for mode in [Mode::Rgbd, Mode::Rgb] {
        let card = shipped_card(mode);
        let embedding = shipped_embedding(mode).expect("shipped weights");
        assert_eq!(embedding.architecture(), &card.spec.architecture);
        assert_eq!(card.spec.kind, ModelKind::Embedding);
        assert!(
            card.command
                .starts_with("beliefscope train --kind embedding "),
            "{}",
            card.command
        );
        let generator = PairGenerator::new(card.validation_pairs.clone()).unwrap();
        let side = card.spec.architecture.side_px;
        let range = 0..card.spec.validation_pairs as u64;
        let (inputs, labels, _) = batch_of(&generator, range.clone(), side).unwrap();
        let truths = truth_batch_of(&generator, range, side, true).unwrap();
        let (loss, measured) =
            evaluate_embedding(embedding.weights(), &inputs, &labels, &truths).unwrap();
        assert!(
            (measured - card.validation_auroc).abs() <= 0.01,
            "{}: AUROC {measured} against the card's {}",
            mode.name(),
            card.validation_auroc
        );
        assert!(
            (loss - card.validation_loss).abs() <= 0.01 * card.validation_loss,
            "{}: loss {loss} against the card's {}",
            mode.name(),
            card.validation_loss
        );
        // The likelihood width is the median 1 − cos of the validation positives.
        assert_eq!(card.likelihood_sigma, Some(embedding.sigma()));
        let cos = embedding.similarity(&inputs).unwrap();
        let mut d: Vec<f64> = cos
            .iter()
            .zip(&labels)
            .filter(|(_, y)| **y < 0.5)
            .map(|(&c, _)| 1.0 - f64::from(c))
            .collect();
        d.sort_by(f64::total_cmp);
        let median = if d.len() % 2 == 1 {
            d[d.len() / 2]
        } else {
            0.5 * (d[d.len() / 2 - 1] + d[d.len() / 2])
        };
        // (Trained at two threads; the backend's reductions may differ in the last bits
        // at another count.)
        assert!(
            (median - embedding.sigma()).abs() <= 1e-4 * median,
            "{}: σ {} where the positives' median 1 − cos is {median}",
            mode.name(),
            embedding.sigma()
        );
        // The independent sum agrees with the trainer's.
        let here = reconstruction_error(embedding.weights(), &truths);
        // (The trainer averages in f32 over each batch of 128 crops.)
        assert!(
            (here - loss).abs() <= 2e-3 * loss.max(1e-9),
            "{here} against {loss}"
        );
    }
}

/// Held-out pairs of `mode`: the embedding's `cos`, the learned doubt, the labels.
fn held_out(mode: Mode, seed: u64, pairs: u64) -> (Vec<f64>, Vec<f64>, Vec<bool>) {
    let generator = PairGenerator::new(PairSpec {
        seed,
        mode,
        shapes: ShapeSet::HeldOut,
        ..PairSpec::default()
    })
    .unwrap();
    let embedding = shipped_embedding(mode).unwrap();
    let classifier = shipped_doubt_classifier(mode).unwrap();
    assert_eq!(
        embedding.architecture().side_px,
        classifier.architecture().side_px
    );
    let (inputs, labels, _) =
        batch_of(&generator, 0..pairs, embedding.architecture().side_px).unwrap();
    let cos: Vec<f64> = embedding
        .similarity(&inputs)
        .unwrap()
        .iter()
        .map(|&c| f64::from(c))
        .collect();
    let doubt: Vec<f64> = classifier
        .doubt(&inputs)
        .unwrap()
        .iter()
        .map(|&c| f64::from(c))
        .collect();
    (cos, doubt, labels.iter().map(|&y| y > 0.5).collect())
}

#[test]
fn the_embedding_likelihood_separates_held_out_pairs_and_the_doubt_adds_to_it() {
    for (mode, seed, floor) in [(Mode::Rgbd, 424_242, 0.85), (Mode::Rgb, 424_243, 0.75)] {
        let (cos, doubt, negative) = held_out(mode, seed, 2000);
        let embedding = shipped_embedding(mode).unwrap();
        let likelihood: Vec<f64> = cos
            .iter()
            .map(|&c| embedding.likelihood(c as f32))
            .collect();
        let distance: Vec<f64> = cos.iter().map(|c| 1.0 - c).collect();
        let l_auroc = auroc(&distance, &negative);
        let c_auroc = auroc(&doubt, &negative);
        let deciles = common::auroc_by_decile(&cos, &doubt, &negative, 25);
        println!(
            "{}: held-out AUROC of 1 − cos {l_auroc:.3}, of learned C {c_auroc:.3}",
            mode.name()
        );
        for (lo, hi, a) in &deciles {
            println!("  cos in [{lo:.3}, {hi:.3}]: learned C {a:.3}");
        }
        for (kind, want) in [("positives", false), ("negatives", true)] {
            let mut v: Vec<f64> = cos
                .iter()
                .zip(&negative)
                .filter(|(_, n)| **n == want)
                .map(|(c, _)| *c)
                .collect();
            v.sort_by(f64::total_cmp);
            let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
            println!(
                "  cos of the {kind}: 10 % {:.3}, median {:.3}, 90 % {:.3}",
                q(0.1),
                q(0.5),
                q(0.9)
            );
        }
        assert!(
            l_auroc >= floor,
            "{}: AUROC of the embedding {l_auroc}",
            mode.name()
        );
        // The doubt is not a function of the embedding's L: it still separates pairs
        // whose L is alike.
        assert!(
            deciles.len() >= 2,
            "too few deciles of cos hold both kinds: {deciles:?}"
        );
        for (lo, hi, a) in &deciles {
            assert!(
                *a >= 0.7,
                "{}: AUROC {a} among cos in [{lo}, {hi}]",
                mode.name()
            );
        }
        assert!(likelihood.iter().all(|l| (0.0..=1.0).contains(l)));
    }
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
    let hypotheses = (0..60)
        .map(|i| {
            let a = i as f32 * 0.37;
            beliefscope::Pose::new(
                (glam::Quat::from_rotation_y(0.05 * (i % 9) as f32) * truth.rotation).normalize(),
                truth.translation
                    + glam::Vec3::new(a.sin(), a.cos(), (2.0 * a).sin()) * 0.003 * (i % 30) as f32,
            )
        })
        .collect();
    (frame, mesh, hypotheses)
}

#[test]
fn the_embedding_evidence_gives_the_gaussian_of_the_codes_cosine_as_its_likelihood() {
    let (frame, mesh, hypotheses) = banana_frame();
    let base: Arc<dyn EvidenceModel> =
        Arc::new(DepthEvidence::new(&mesh, DepthEvidenceParams::default()));
    let embedding = Arc::new(shipped_embedding(Mode::Rgbd).unwrap());
    let model = LearnedEvidence::new(
        base.clone(),
        2.66,
        &mesh,
        Arc::new(shipped_doubt_classifier(Mode::Rgbd).unwrap()),
        Mode::Rgbd,
    )
    .with_embedding(&mesh, embedding.clone());
    assert_eq!(model.name(), "embedding");
    let mut out = vec![Evidence::default(); hypotheses.len()];
    model.score(&frame, &hypotheses, &mut out).unwrap();
    let mut depth = vec![Evidence::default(); hypotheses.len()];
    base.score(&frame, &hypotheses, &mut depth).unwrap();
    // The codes, and their cosine summed here.
    let inputs = model.inputs(&frame, &hypotheses).unwrap();
    let observed = embedding.codes(&inputs.observed).unwrap();
    let rendered = embedding.codes(&inputs.rendered).unwrap();
    let len = embedding.architecture().code_len;
    for (i, e) in out.iter().enumerate() {
        let (a, b) = (
            &observed[i * len..(i + 1) * len],
            &rendered[i * len..(i + 1) * len],
        );
        let dot: f64 = a
            .iter()
            .zip(b)
            .map(|(&x, &y)| f64::from(x) * f64::from(y))
            .sum();
        let norm = |v: &[f32]| v.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>().sqrt();
        let cos = if inputs.has_crop[i] {
            dot / (norm(a) * norm(b))
        } else {
            0.0
        };
        let expected = (-0.5 * ((1.0 - cos) / embedding.sigma()).powi(2)).exp();
        assert!(
            (e.likelihood - expected).abs() <= 1e-5,
            "hypothesis {i}: L {} where the codes give {expected}",
            e.likelihood
        );
        // A stays the depth model's in RGB-D.
        assert_eq!(e.ambiguity, depth[i].ambiguity);
    }
    assert!(
        out.iter()
            .zip(&depth)
            .any(|(e, d)| e.likelihood != d.likelihood)
    );
    assert!(out.iter().all(|e| e.is_valid()));
    // The same evidence, bit for bit, at any thread count.
    for threads in [1, 3] {
        let again = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let mut again = vec![Evidence::default(); hypotheses.len()];
                model.score(&frame, &hypotheses, &mut again).unwrap();
                again
            });
        assert_eq!(again, out, "{threads} threads");
    }
}

#[test]
fn a_weights_file_that_is_not_an_embedding_is_a_clear_error() {
    let doubt = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/chpf-doubt-rgbd.bsw");
    let e = Embedding::load(&doubt, Mode::Rgbd).unwrap_err();
    assert!(matches!(e, LearnError::Weights { .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.contains("chpf-doubt-rgbd.bsw") && text.contains("`chpf-doubt` model"),
        "{text}"
    );
    let rgb = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/embedding-rgb.bsw");
    let text = Embedding::load(&rgb, Mode::Rgbd).unwrap_err().to_string();
    assert!(
        text.contains("embedding-rgb.bsw") && text.contains("--mode rgb"),
        "{text}"
    );
    // An embedding without its likelihood width (an unfinished run's), or with a width
    // that is not a positive number.
    let dir = common::scratch("embedding-bad");
    let spec = tiny();
    let mut weights = Weights {
        kind: ModelKind::Embedding,
        mode: Mode::Rgbd,
        architecture: spec.architecture.clone(),
        tensors: EmbedNet::init(&spec.architecture, 3, &Device::flex())
            .unwrap()
            .tensors(&spec.architecture)
            .unwrap(),
        likelihood_sigma: None,
        robot: None,
        point: None,
    };
    let unfinished = dir.join("unfinished.bsw");
    weights.save(&unfinished).unwrap();
    let text = Embedding::load(&unfinished, Mode::Rgbd)
        .unwrap_err()
        .to_string();
    assert!(
        text.contains("unfinished.bsw") && text.contains("likelihood width"),
        "{text}"
    );
    weights.likelihood_sigma = Some(-1.0);
    let negative = dir.join("negative.bsw");
    weights.save(&negative).unwrap();
    let text = Embedding::load(&negative, Mode::Rgbd)
        .unwrap_err()
        .to_string();
    assert!(
        text.contains("negative.bsw") && text.contains("not a positive number"),
        "{text}"
    );
    weights.likelihood_sigma = Some(0.2);
    let fine = dir.join("fine.bsw");
    weights.save(&fine).unwrap();
    assert_eq!(Embedding::load(&fine, Mode::Rgbd).unwrap().sigma(), 0.2);
    let _ = std::fs::remove_dir_all(&dir);
    // And through the command line, naming the file.
    let (ok, _, err) = common::beliefscope(&[
        "run",
        "--sequence",
        "builtin:banana-flip",
        "--frames",
        "2",
        "--evidence",
        &format!("embedding:{}", doubt.display()),
    ]);
    assert!(!ok && err.contains("chpf-doubt-rgbd.bsw"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn chpf_runs_on_the_embedding_evidence_from_the_command_line() {
    let dir = common::scratch("embedding-run");
    // Mean L and C of each frame, with the given evidence.
    let run = |evidence: &str| -> Vec<(f64, f64)> {
        let metrics = dir.join(format!("{evidence}.json"));
        let (ok, out, err) = common::beliefscope(&[
            "run",
            "--sequence",
            "builtin:banana-flip",
            "--frames",
            "4",
            "--tracker",
            "chpf",
            "--particles",
            "40",
            "--evidence",
            evidence,
            "--metrics",
            metrics.to_str().unwrap(),
        ]);
        assert!(ok, "{out}\n{err}");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&metrics).unwrap()).unwrap();
        json["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                (
                    f["mean_likelihood"].as_f64().unwrap(),
                    f["mean_doubt"].as_f64().unwrap(),
                )
            })
            .collect()
    };
    let embedding = run("embedding");
    let learned = run("learned");
    let codebook = run("embedding-codebook");
    assert_eq!(embedding.len(), 4);
    // Read from the codebook, the same doubt and another likelihood again.
    assert_eq!(codebook[0].1, learned[0].1);
    assert_ne!(codebook[0].0, embedding[0].0);
    // The same seed and doubt model, another likelihood: the first frame's particles are
    // the same draws, so the doubt agrees and the likelihood does not.
    assert_eq!(embedding[0].1, learned[0].1);
    assert_ne!(embedding[0].0, learned[0].0);
    assert!(
        embedding
            .iter()
            .all(|(l, c)| (0.0..=1.0).contains(l) && (0.0..=1.0).contains(c))
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Per frame of `tracker` (N = 50, seed 0) on `sequence` in `mode`, with `evidence` or
/// the default: ADD-S and ADD (m).
fn rbpf_errors(
    sequence: &str,
    tracker: &str,
    mode: &str,
    evidence: Option<&str>,
) -> Vec<(f64, f64)> {
    use beliefscope::run::{EvidenceChoice, ObjectMetrics, RunSpec, TrackerOptions, TrackerSpec};
    let spec = RunSpec {
        sequence: sequence.into(),
        trackers: TrackerSpec::from_names(tracker, &TrackerOptions::particles(50)).unwrap(),
        evidence: evidence.map(|e| EvidenceChoice::parse(e).unwrap()),
        mode: beliefscope::session::Mode::parse(mode).unwrap(),
        ..RunSpec::default()
    };
    let mut run = spec.open_object().unwrap();
    let mut metrics = ObjectMetrics::new(run.info(), &run.subject().object);
    run.run_all(&mut [&mut metrics]).unwrap();
    metrics.finish()[0]
        .frames
        .iter()
        .map(|f| (f.add_s.unwrap(), f.add.unwrap()))
        .collect()
}

#[test]
fn the_poserbpf_baselines_score_with_the_embeddings_codebook() {
    // Under `--evidence embedding` rbpf's rotation likelihood is PoseRBPF's: the cosine of
    // the observed crop's code with each bin's code. On the unoccluded box the depth
    // templates lose the box's rotation (ADD AUC 0 over five seeds in the README), the
    // codes keep it.
    // The share of frames within 5 cm.
    let within = |v: &[(f64, f64)], add_s: bool| {
        let n = v
            .iter()
            .filter(|e| if add_s { e.0 } else { e.1 } < 0.05)
            .count();
        n as f64 / v.len() as f64
    };
    let templates = rbpf_errors("builtin:bench-00", "rbpf", "rgbd", None);
    let codes = rbpf_errors("builtin:bench-00", "rbpf", "rgbd", Some("embedding"));
    println!(
        "bench-00, frames within 5 cm, ADD-S / ADD: templates {:.2} / {:.2}, codes {:.2} / {:.2}",
        within(&templates, true),
        within(&templates, false),
        within(&codes, true),
        within(&codes, false)
    );
    assert_ne!(templates, codes);
    assert!(within(&codes, true) > 0.9, "{codes:?}");
    assert!(
        within(&codes, false) > within(&templates, false) + 0.1,
        "{codes:?}"
    );
    // In RGB the RGB embedding replaces the colour model.
    let rgb = rbpf_errors("builtin:bench-00", "rbpf++", "rgb", Some("embedding"));
    let colours = rbpf_errors("builtin:bench-00", "rbpf++", "rgb", None);
    assert_eq!(rgb.len(), 60);
    assert_ne!(rgb, colours);
    assert!(rgb.iter().all(|e| e.0.is_finite()));
}

#[test]
fn every_evidence_name_parses_back_to_itself() {
    use beliefscope::run::EvidenceChoice;
    for name in [
        "depth",
        "rgb",
        "learned",
        "learned:a.bsw",
        "embedding",
        "embedding:b.bsw",
        "embedding-codebook",
        "embedding-codebook:c.bsw",
    ] {
        let choice = EvidenceChoice::parse(name).unwrap();
        assert_eq!(choice.name(), name);
        assert_eq!(choice.is_learned(), !matches!(name, "depth" | "rgb"));
    }
    let err = EvidenceChoice::parse("embedding-codebok")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("embedding-codebok") && err.contains("embedding-codebook:FILE"),
        "{err}"
    );
}

#[test]
fn the_codebooks_give_the_same_runs_at_any_thread_count() {
    // The PoseRBPF baseline on the embedding's codebook and CH-PF with L read from it.
    for (tracker, evidence) in [("rbpf++", "embedding"), ("chpf", "embedding-codebook")] {
        let runs: Vec<Vec<(f64, f64)>> = [1, 3]
            .iter()
            .map(|&threads| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| rbpf_errors("builtin:bench-05", tracker, "rgbd", Some(evidence)))
            })
            .collect();
        assert_eq!(runs[0], runs[1], "{tracker} with {evidence}");
    }
}
