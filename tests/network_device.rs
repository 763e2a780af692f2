//! Where the learned models' networks run (`--network-device`): the name round trip, the
//! error of a build without the wgpu backend, and, in a build with `learn-wgpu`, the
//! wgpu backend's outputs against the CPU's.
//!
//! The wgpu tests skip where no adapter exists, except where `BELIEFSCOPE_REQUIRE_GPU` is
//! set (CI, with Mesa's lavapipe), where they fail instead.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::learn::NetworkDevice;
use beliefscope::run::{DetectorSource, EvidenceChoice, RunSpec, TrackerOptions, TrackerSpec};

#[test]
fn every_network_device_parses_back_to_itself() {
    for device in NetworkDevice::ALL {
        assert_eq!(device.name().parse::<NetworkDevice>(), Ok(device));
        let spec = RunSpec {
            network_device: device,
            ..RunSpec::default()
        };
        let text = toml::to_string(&spec).unwrap();
        assert!(
            text.contains(&format!("network_device = \"{}\"", device.name())),
            "{text}"
        );
        let back: RunSpec = toml::from_str(&text).unwrap();
        assert_eq!(back.network_device, device);
    }
    let err = "gpu".parse::<NetworkDevice>().unwrap_err();
    assert!(err.contains("gpu") && err.contains("cpu or wgpu"), "{err}");
    assert_eq!(RunSpec::default().network_device, NetworkDevice::Cpu);
}

/// CH-PF with the learned doubt and the codebook's embedding likelihood on a few frames
/// of the unoccluded box, its networks on `device`.
fn learned_spec(device: NetworkDevice) -> RunSpec {
    RunSpec {
        sequence: "builtin:bench-00".into(),
        trackers: TrackerSpec::from_names("e2e", &TrackerOptions::particles(20)).unwrap(),
        evidence: Some(EvidenceChoice::parse("embedding-codebook").unwrap()),
        frames: Some(2),
        // Candidates around the truth, so that the doubts are not all near 1.
        detector: DetectorSource::Ideal,
        network_device: device,
        ..RunSpec::default()
    }
}

#[cfg(not(feature = "learn-wgpu"))]
#[test]
fn without_the_wgpu_backend_asking_for_it_is_a_clear_error() {
    let err = learned_spec(NetworkDevice::Wgpu)
        .open_object()
        .expect_err("a build without learn-wgpu cannot run the networks on wgpu");
    let text = err.to_string();
    assert!(
        text.contains("--network-device wgpu") && text.contains("learn-wgpu"),
        "{text}"
    );
    // A run without networks does not need one.
    let spec = RunSpec {
        evidence: Some(EvidenceChoice::Depth),
        ..learned_spec(NetworkDevice::Wgpu)
    };
    assert!(spec.open_object().is_ok());
}

#[cfg(not(feature = "learn-wgpu"))]
#[test]
fn the_command_line_names_the_device_and_its_errors() {
    let run = |device: &str| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_beliefscope"))
            .args([
                "run",
                "--sequence",
                "builtin:bench-00",
                "--frames",
                "1",
                "--tracker",
                "chpf",
                "--particles",
                "5",
                "--evidence",
                "learned",
                "--network-device",
                device,
            ])
            .output()
            .expect("the binary runs");
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (ok, err) = run("cpu");
    assert!(ok, "{err}");
    let (ok, err) = run("wgpu");
    assert!(!ok && err.contains("learn-wgpu"), "{err}");
    let (ok, err) = run("tpu");
    assert!(
        !ok && err.contains("`tpu` is not a network device"),
        "{err}"
    );
}

#[cfg(feature = "learn-wgpu")]
mod wgpu {
    use beliefscope::Evidence;
    use beliefscope::geometry::Pose;
    use beliefscope::learn::input::InputBatch;
    use beliefscope::learn::{INPUT_CHANNELS, NetworkDevice, shipped_doubt_classifier};
    use beliefscope::learn::{LearnedUnary, shipped_embedding};
    use beliefscope::robot::LinkPoint;
    use beliefscope::session::Mode;
    use glam::{Quat, Vec3};
    use rand::{Rng, SeedableRng};

    /// Whether the wgpu backend came up; where it did not, the test skips (or fails in
    /// CI).
    fn wgpu_available() -> bool {
        match NetworkDevice::Wgpu.device() {
            Ok(_) => true,
            Err(e) => {
                assert!(
                    std::env::var_os("BELIEFSCOPE_REQUIRE_GPU").is_none(),
                    "BELIEFSCOPE_REQUIRE_GPU is set but wgpu did not come up: {e}"
                );
                eprintln!("skipped: {e}");
                false
            }
        }
    }

    /// `n` pairs of crops of `side` pixels with values in [0, 1], from `seed`.
    fn random_batch(n: usize, side: usize, seed: u64) -> InputBatch {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        let len = n * INPUT_CHANNELS * side * side;
        let mut image = || (0..len).map(|_| rng.random::<f32>()).collect::<Vec<f32>>();
        InputBatch {
            observed: image(),
            rendered: image(),
            has_crop: (0..n).map(|i| i % 7 != 3).collect(),
        }
    }

    fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn the_networks_on_wgpu_give_the_cpus_outputs() {
        if !wgpu_available() {
            return;
        }
        for mode in [Mode::Rgbd, Mode::Rgb] {
            let cpu = shipped_doubt_classifier(mode).unwrap();
            let gpu = shipped_doubt_classifier(mode)
                .unwrap()
                .on(NetworkDevice::Wgpu)
                .unwrap();
            let side = cpu.architecture().side_px as usize;
            // More pairs than one inference batch holds, so that two batches run.
            let batch = random_batch(150, side, 7);
            let (a, b) = (cpu.logits(&batch).unwrap(), gpu.logits(&batch).unwrap());
            let spread = a.iter().fold(0.0f32, |m, z| m.max(z.abs()));
            let diff = max_abs_diff(&a, &b);
            println!("{mode:?}: logits differ by {diff:e} at most (|logit| up to {spread})");
            assert!(spread > 0.1, "the logits are all near 0: a weak test");
            assert!(diff < 1e-3, "{mode:?}: logits differ by {diff}");
            let (a, b) = (cpu.doubt(&batch).unwrap(), gpu.doubt(&batch).unwrap());
            assert!(max_abs_diff(&a, &b) < 1e-4);
            for (i, (&x, &y)) in a.iter().zip(&b).enumerate() {
                assert_eq!(x == 0.0, y == 0.0, "pair {i}: only one says it has no crop");
            }
            let (ga, gb) = (
                cpu.doubt_gradient(&batch, 5).unwrap(),
                gpu.doubt_gradient(&batch, 5).unwrap(),
            );
            let scale = ga.iter().fold(0.0f32, |m, g| m.max(g.abs()));
            assert!(scale > 0.0);
            assert!(
                max_abs_diff(&ga, &gb) < 1e-3 * scale.max(1.0),
                "{mode:?}: the doubt's gradients differ"
            );

            let cpu = shipped_embedding(mode).unwrap();
            let gpu = shipped_embedding(mode)
                .unwrap()
                .on(NetworkDevice::Wgpu)
                .unwrap();
            let (a, b) = (
                cpu.codes(&batch.observed).unwrap(),
                gpu.codes(&batch.observed).unwrap(),
            );
            let spread = a.iter().fold(0.0f32, |m, z| m.max(z.abs()));
            assert!(spread > 0.01, "the codes are all near 0: a weak test");
            assert!(
                max_abs_diff(&a, &b) < 1e-4 * spread.max(1.0),
                "{mode:?}: the codes differ by {}",
                max_abs_diff(&a, &b)
            );
            let (a, b) = (
                cpu.similarity(&batch).unwrap(),
                gpu.similarity(&batch).unwrap(),
            );
            assert!(max_abs_diff(&a, &b) < 1e-4);
        }
        // The learned unary's weights move too (its outputs need a depth image: the
        // articulated tests run it).
        assert!(
            LearnedUnary::shipped(LinkPoint::Centre)
                .unwrap()
                .on(NetworkDevice::Wgpu)
                .is_ok()
        );
    }

    /// The triples `spec`'s run's own evidence model gives hypotheses around the truth of
    /// its first frame: the truth moved by up to 2 cm and turned by up to 20°, so that
    /// the doubts are neither all 0 nor all 1.
    fn scores_near_the_truth(spec: &beliefscope::run::RunSpec) -> Vec<Evidence> {
        let mut run = spec.open_object().unwrap();
        let frame = run.frame(0).unwrap();
        let object = run.subject().object.clone();
        let truth = *frame.ground_truth(&object).unwrap();
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
        let hypotheses: Vec<Pose> = (0..40)
            .map(|i| {
                let s = i as f32 / 40.0;
                let mut r = || rng.random_range(-1.0f32..1.0);
                let axis = Vec3::new(r(), r(), r()).normalize_or(Vec3::Z);
                Pose {
                    rotation: Quat::from_axis_angle(axis, s * 20f32.to_radians()) * truth.rotation,
                    translation: truth.translation + 0.02 * s * Vec3::new(r(), r(), r()),
                }
            })
            .collect();
        let mut out = vec![Evidence::default(); hypotheses.len()];
        run.subject()
            .evidence
            .score(&frame, &hypotheses, &mut out)
            .unwrap();
        out
    }

    #[test]
    fn a_run_with_its_networks_on_wgpu_scores_as_on_the_cpu() {
        if !wgpu_available() {
            return;
        }
        let cpu = scores_near_the_truth(&super::learned_spec(NetworkDevice::Cpu));
        let gpu = scores_near_the_truth(&super::learned_spec(NetworkDevice::Wgpu));
        let mut worst = (0.0f64, 0.0f64);
        for (x, y) in cpu.iter().zip(&gpu) {
            worst.0 = worst.0.max((x.likelihood - y.likelihood).abs());
            worst.1 = worst.1.max((x.doubt - y.doubt).abs());
            assert_eq!(x.ambiguity, y.ambiguity);
        }
        println!("L differs by {:e}, C by {:e} at most", worst.0, worst.1);
        assert!(worst.0 < 1e-4 && worst.1 < 1e-4, "{worst:?}");
        // The same networks on the CPU give the same bits every time: a difference in
        // each says that both of the run's networks did run on wgpu.
        assert!(
            worst.0 > 0.0 && worst.1 > 0.0,
            "the run did not use wgpu: {worst:?}"
        );
        let open = |v: f64| v > 0.01 && v < 0.99;
        assert!(
            cpu.iter().filter(|e| open(e.doubt)).count() >= 3
                && cpu.iter().filter(|e| open(e.likelihood)).count() >= 3,
            "the scores are all saturated: a weak test"
        );
    }
}
