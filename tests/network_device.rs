//! Where the learned models' networks run (`--network-device`): the name round trip, the
//! error of a build without the wgpu backend, and, in a build with `learn-wgpu`, the
//! wgpu backend's outputs against the CPU's.
//!
//! The wgpu tests skip where no adapter exists, except where `BELIEFSCOPE_REQUIRE_GPU=1`
//! (CI, with Mesa's lavapipe), where they fail instead.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::learn::NetworkDevice;
use beliefscope::run::{DetectorSource, EvidenceChoice, RunSpec, TrackerOptions, TrackerSpec};
use beliefscope::sweep::SweepSpec;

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
    assert!(!spec.uses_networks());
    assert!(spec.open_object().is_ok());
    // The learned unary is moved too.
    use beliefscope::robot::LinkPoint;
    use beliefscope::run::UnaryChoice;
    let robot = beliefscope::robot::humanoid().unwrap();
    let err = UnaryChoice::Learned(None)
        .load(&robot, LinkPoint::Centre, NetworkDevice::Wgpu)
        .expect_err("the unary cannot move to wgpu in this build");
    assert!(err.to_string().contains("learn-wgpu"), "{err}");
    assert!(
        UnaryChoice::Learned(None)
            .load(&robot, LinkPoint::Centre, NetworkDevice::Cpu)
            .unwrap()
            .is_some()
    );
}

#[test]
fn a_sweeps_jobs_carry_its_network_device() {
    for device in NetworkDevice::ALL {
        let plan = SweepSpec {
            sequences: vec![
                "builtin:bench-00".into(),
                "builtin:lumber/unoccluded/torso-arms".into(),
            ],
            trackers: vec!["chpf".into(), "wager".into()],
            seeds: 2,
            network_device: device,
            ..SweepSpec::default()
        }
        .plan()
        .unwrap();
        assert!(plan.jobs.len() >= 4);
        assert!(plan.jobs.iter().all(|j| j.run.network_device == device));
    }
}

#[cfg(not(feature = "learn-wgpu"))]
#[test]
fn the_command_line_names_the_device_and_its_errors() {
    // One frame of CH-PF with `evidence`, its networks on `device`: success and stderr.
    let run = |evidence: &str, device: &str| {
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
                evidence,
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
    let (ok, err) = run("learned", "cpu");
    assert!(ok, "{err}");
    assert!(!err.contains("no effect"), "{err}");
    let (ok, err) = run("learned", "wgpu");
    assert!(!ok && err.contains("learn-wgpu"), "{err}");
    let (ok, err) = run("learned", "tpu");
    assert!(
        !ok && err.contains("`tpu` is not a network device"),
        "{err}"
    );
    // Without a learned model the device does nothing, and the command line says so.
    let (ok, err) = run("depth", "wgpu");
    assert!(ok, "{err}");
    assert!(err.contains("--network-device wgpu has no effect"), "{err}");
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
                    std::env::var("BELIEFSCOPE_REQUIRE_GPU").as_deref() != Ok("1"),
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
    }

    #[test]
    fn the_learned_unary_on_wgpu_gives_the_cpus_scores() {
        if !wgpu_available() {
            return;
        }
        // A depth image of a wall 1.5 m away with a box 1.2 m away in its middle, and link
        // hypotheses in and around it.
        let camera = beliefscope::PinholeCamera {
            fx: 300.0,
            fy: 300.0,
            cx: 159.5,
            cy: 119.5,
            width: 320,
            height: 240,
        };
        let depth_m: Vec<f32> = (0..240 * 320)
            .map(|i| {
                let (u, v) = (i % 320, i / 320);
                if (120..200).contains(&u) && (80..160).contains(&v) {
                    1.2
                } else {
                    1.5
                }
            })
            .collect();
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        let xs: Vec<Vec3> = (0..30)
            .map(|_| {
                Vec3::new(
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.2..0.2),
                    rng.random_range(1.0..1.6),
                )
            })
            .collect();
        let cpu = LearnedUnary::shipped(LinkPoint::Centre).unwrap();
        let gpu = LearnedUnary::shipped(LinkPoint::Centre)
            .unwrap()
            .on(NetworkDevice::Wgpu)
            .unwrap();
        let mut worst = 0.0f64;
        for link in [0, 5, 17] {
            let a = cpu.score(&camera, &depth_m, link, &xs).unwrap();
            let b = gpu.score(&camera, &depth_m, link, &xs).unwrap();
            for (x, y) in a.iter().zip(&b) {
                for (p, q) in [
                    (x.likelihood, y.likelihood),
                    (x.doubt, y.doubt),
                    (x.ambiguity, y.ambiguity),
                ] {
                    worst = worst.max((p - q).abs());
                }
            }
            let spread = a.iter().map(|e| e.doubt).fold(0.0f64, f64::max)
                - a.iter().map(|e| e.doubt).fold(1.0f64, f64::min);
            assert!(
                spread > 0.01,
                "link {link}: the doubts are all alike: a weak test"
            );
        }
        println!("the unary's triples differ by {worst:e} at most");
        assert!(worst < 1e-4, "{worst}");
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
