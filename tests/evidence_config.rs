//! Evidence config files (`--evidence-config`): defaults, errors that name the file and the
//! key, and that the parameters reach the evidence every tracker of a run reads.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::path::Path;

use beliefscope::run::{EvidenceChoice, Reports, RunSpec, TrackerOptions, TrackerSpec};
use beliefscope::session::Mode;
use beliefscope::sweep::SweepSpec;
use beliefscope::{ConfigError, EvidenceConfig, StepReport};
use common::beliefscope;

fn parse(text: &str) -> Result<EvidenceConfig, ConfigError> {
    EvidenceConfig::parse(text, Path::new("evidence/test.toml"))
}

fn error_text(text: &str) -> String {
    parse(text).expect_err("must be refused").to_string()
}

#[test]
fn an_empty_file_is_the_default_and_a_section_sets_only_its_keys() {
    assert_eq!(parse("").unwrap(), EvidenceConfig::default());
    let config = parse("[depth]\nsupport_sigma = 0.4\n[rgb]\nouter = 1").err();
    assert!(config.is_some(), "an unknown key must be refused");
    let config = parse("[depth]\nsupport_sigma = 0.4\n[rgb]\nambiguity_weight = 0.5").unwrap();
    let mut expected = EvidenceConfig::default();
    expected.depth.support_sigma = 0.4;
    expected.rgb.ambiguity_weight = 0.5;
    assert_eq!(config, expected);
    assert!(!config.is_default() && EvidenceConfig::default().is_default());
}

#[test]
fn bad_values_and_unknown_keys_are_named_with_the_file() {
    for (text, key) in [
        ("[depth]\nsupport_sigma = 0.0", "depth.support_sigma"),
        ("[depth]\nsupport_sigma = -1.0", "depth.support_sigma"),
        ("[depth]\ntolerance_m = nan", "depth.tolerance_m"),
        ("[depth]\nambiguity_weight = -0.1", "depth.ambiguity_weight"),
        ("[depth]\ncrop_px = 4", "depth.crop_px"),
        ("[depth]\nrender_triangles = 0", "depth.render_triangles"),
        ("[depth]\nsupport_sigma = 1e-9", "depth.support_sigma"),
        ("[depth]\nmargin = 0.5", "depth.margin"),
        ("[depth]\nambiguity_weight = 1.5", "depth.ambiguity_weight"),
        (
            "[rgb]\nbackground_posterior = nan",
            "rgb.background_posterior",
        ),
        ("[rgb]\nmargin = nan", "rgb.margin"),
        ("[rgb]\nobject_posterior = 1.5", "rgb.object_posterior"),
        ("[rgb]\nsupport_sigma = inf", "rgb.support_sigma"),
        ("[rgb]\noutside_weight = -2.0", "rgb.outside_weight"),
    ] {
        let e = error_text(text);
        assert!(
            e.contains("evidence config evidence/test.toml") && e.contains(&format!("`{key}`")),
            "{text}: {e}"
        );
    }
    let e = error_text("[depth]\nsigma = 0.4");
    assert!(
        e.contains("evidence/test.toml") && e.contains("sigma"),
        "{e}"
    );
    let e = error_text("[colour]\nsupport_sigma = 0.4");
    assert!(e.contains("colour"), "{e}");
    let e = EvidenceConfig::load(Path::new("no/such/evidence.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cannot read evidence config no/such/evidence.toml"),
        "{e}"
    );
}

/// Every particle's evidence at each of the first frames of `spec`'s single tracker.
fn evidence_of(spec: &RunSpec) -> Vec<beliefscope::Evidence> {
    let mut run = spec.open_object().unwrap();
    let mut reports = Reports::<StepReport>::new(1);
    run.run_all(&mut [&mut reports]).unwrap();
    reports.reports()[0]
        .iter()
        .flat_map(|r| r.evidence.iter().copied())
        .collect()
}

/// The image models' likelihood of a hypothesis whose share `u` is unexplained, written
/// out here: a Gaussian density on `u` with deviation `sigma`.
fn density(u: f64, sigma: f64) -> f64 {
    (-0.5 * (u / sigma).powi(2)).exp() / (sigma * (2.0 * std::f64::consts::PI).sqrt())
}

#[test]
fn the_configured_sigma_and_ambiguity_weight_are_the_likelihood_of_each_mode() {
    for (mode, evidence) in [
        (Mode::Rgbd, EvidenceChoice::Depth),
        (Mode::Rgb, EvidenceChoice::Rgb),
    ] {
        let (sigma, w_a) = (0.4, 0.5);
        let mut config = EvidenceConfig::default();
        match mode {
            Mode::Rgbd => {
                (config.depth.support_sigma, config.depth.ambiguity_weight) = (sigma, w_a)
            }
            Mode::Rgb => (config.rgb.support_sigma, config.rgb.ambiguity_weight) = (sigma, w_a),
        }
        let spec = RunSpec {
            sequence: "builtin:banana-flip".into(),
            mode,
            evidence: Some(evidence),
            evidence_config: config,
            trackers: TrackerSpec::from_names("chpf", &TrackerOptions::particles(20)).unwrap(),
            frames: Some(3),
            ..RunSpec::default()
        };
        let configured = evidence_of(&spec);
        let default = evidence_of(&RunSpec {
            evidence_config: EvidenceConfig::default(),
            ..spec.clone()
        });
        assert_eq!(configured.len(), 60);
        let mut differs = 0;
        for (e, d) in configured.iter().zip(&default) {
            let u = e.doubt + w_a * e.ambiguity;
            let expected = if e.doubt == 0.0 && e.ambiguity == 1.0 && e.likelihood == 0.0 {
                0.0 // nothing rendered: no support either way
            } else {
                density(u, sigma)
            };
            assert!(
                (e.likelihood - expected).abs() <= 1e-9 * expected.max(1.0),
                "{mode:?}: L {} where C {} and A {} give {expected}",
                e.likelihood,
                e.doubt,
                e.ambiguity
            );
            differs += usize::from(e.likelihood != d.likelihood);
        }
        assert!(
            differs > 30,
            "{mode:?}: the config changed {differs} of 60 likelihoods"
        );
    }
}

#[test]
fn a_spec_writes_the_config_only_when_it_is_not_the_default_and_reads_it_back() {
    let plain = RunSpec::default().to_toml().unwrap();
    assert!(!plain.contains("evidence_config"), "{plain}");
    let mut spec = RunSpec {
        sequence: "builtin:bench-05".into(),
        ..RunSpec::default()
    };
    spec.evidence_config.depth.support_sigma = 0.6;
    let dir = common::scratch("evidence-config-spec");
    let path = dir.join("run.toml");
    spec.save(&path).unwrap();
    assert_eq!(RunSpec::load(&path).unwrap(), spec);
    // A sweep hands it to every object job.
    let sweep = SweepSpec {
        sequences: vec!["builtin:bench-05".into(), "builtin:bench-06".into()],
        trackers: vec!["chpf".into(), "srl".into()],
        seeds: 2,
        evidence_config: spec.evidence_config.clone(),
        ..SweepSpec::default()
    };
    let plan = sweep.plan().unwrap();
    assert_eq!(plan.jobs.len(), 8);
    assert!(
        plan.jobs
            .iter()
            .all(|j| j.run.evidence_config == spec.evidence_config)
    );
    // A sweep spec file holds the same table, and a bad value stops the plan.
    let sweep_file = dir.join("sweep.toml");
    std::fs::write(
        &sweep_file,
        "sequences = [\"builtin:bench-05\"]\n[evidence_config.depth]\nsupport_sigma = 0.6\n",
    )
    .unwrap();
    assert_eq!(
        SweepSpec::load(&sweep_file).unwrap().evidence_config,
        spec.evidence_config
    );
    let mut bad = sweep.clone();
    bad.evidence_config.rgb.margin = 0.0;
    let e = bad.plan().unwrap_err().to_string();
    assert!(e.contains("rgb.margin"), "{e}");
}

#[test]
fn the_configured_crop_side_reaches_the_model_and_crop_px_overrides_it() {
    let base = RunSpec {
        sequence: "builtin:bench-05".into(),
        trackers: TrackerSpec::from_names("chpf", &TrackerOptions::particles(20)).unwrap(),
        frames: Some(2),
        ..RunSpec::default()
    };
    let mut small = EvidenceConfig::default();
    small.depth.crop_px = 24;
    let default = evidence_of(&base);
    let configured = evidence_of(&RunSpec {
        evidence_config: small.clone(),
        ..base.clone()
    });
    assert_ne!(
        configured, default,
        "a 24-pixel crop must change the evidence"
    );
    // `--crop-px 64` over the file's 24 is the default crop again, bit for bit.
    let overridden = evidence_of(&RunSpec {
        evidence_config: small,
        crop_px: Some(64),
        ..base.clone()
    });
    assert_eq!(overridden, default);
}

#[test]
fn the_command_line_reads_the_file_prints_the_defaults_and_names_bad_ones() {
    let dir = common::scratch("evidence-config-cli");
    // `config --evidence` prints a file that reads back as the defaults.
    let (ok, out, err) = beliefscope(&["config", "--evidence"]);
    assert!(ok, "{err}");
    assert_eq!(
        EvidenceConfig::parse(&out, Path::new("printed")).unwrap(),
        EvidenceConfig::default()
    );
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[depth]\nsupport_sigma = -0.2\n").unwrap();
    let bad_arg = bad.to_str().unwrap();
    for command in ["run", "eval"] {
        let mut args = vec![command, "--evidence-config", bad_arg];
        let out_dir = dir.join("eval");
        match command {
            "run" => args.extend(["--sequence", "builtin:bench-05", "--frames", "2"]),
            _ => args.extend([
                "--sequences",
                "builtin:bench-05",
                "--frames",
                "2",
                "--out",
                out_dir.to_str().unwrap(),
            ]),
        }
        let (ok, _, err) = beliefscope(&args);
        assert!(!ok, "{command}");
        assert!(
            err.contains("bad.toml") && err.contains("depth.support_sigma"),
            "{command}: {err}"
        );
    }
    // Where no image evidence runs, the option is refused, not ignored.
    let good = dir.join("good.toml");
    std::fs::write(&good, "[depth]\nsupport_sigma = 0.3\n").unwrap();
    let (ok, _, err) = beliefscope(&[
        "run",
        "--sequence",
        "analytic:flip",
        "--evidence-config",
        good.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("--evidence-config"), "{err}");
    let (ok, _, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:lumber/pole/lateral-walk",
        "--evidence-config",
        good.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("--evidence-config"), "{err}");
    // The embedding's likelihood has its own σ: the file's would be ignored, so it is refused.
    let (ok, _, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:bench-05",
        "--frames",
        "2",
        "--evidence",
        "embedding",
        "--evidence-config",
        good.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("depth.support_sigma"), "{err}");
    // A spec file with a bad table is refused when read, naming the file and the key.
    let spec_file = dir.join("bad-spec.toml");
    std::fs::write(
        &spec_file,
        "sequence = \"builtin:bench-05\"\n[evidence_config.depth]\nsupport_sigma = 0.0\n",
    )
    .unwrap();
    let e = RunSpec::load(&spec_file).unwrap_err().to_string();
    assert!(
        e.contains("bad-spec.toml") && e.contains("evidence_config.depth.support_sigma"),
        "{e}"
    );
    // A good file is kept in the spec the run writes.
    let (ok, out, err) = beliefscope(&[
        "run",
        "--sequence",
        "builtin:bench-05",
        "--frames",
        "3",
        "--tracker",
        "chpf",
        "--particles",
        "20",
        "--evidence-config",
        good.to_str().unwrap(),
        "--write-spec",
        dir.join("written.toml").to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let written = RunSpec::load(&dir.join("written.toml")).unwrap();
    assert_eq!(written.evidence_config.depth.support_sigma, 0.3, "{out}");
}

#[test]
fn the_learned_models_read_their_likelihood_and_its_peak_from_the_modes_section() {
    // In RGB the learned evidence's `A` is ch. 5's `|1 − L/L_max − C|`, with `L_max` the
    // colour model's peak at the configured σ: `1 / (σ√2π)`.
    let sigma = 0.4;
    let mut config = EvidenceConfig::default();
    config.rgb.support_sigma = sigma;
    let spec = RunSpec {
        sequence: "builtin:banana-flip".into(),
        mode: Mode::Rgb,
        evidence: Some(EvidenceChoice::Learned(None)),
        evidence_config: config,
        trackers: TrackerSpec::from_names("chpf", &TrackerOptions::particles(20)).unwrap(),
        frames: Some(2),
        ..RunSpec::default()
    };
    let peak = density(0.0, sigma);
    let evidence = evidence_of(&spec);
    assert_eq!(evidence.len(), 40);
    // Its `L` is the colour model's at that σ: on the first frame, where every particle
    // is a candidate drawn alike, the colour evidence's run (whose `L` the test above
    // holds to the density) gives the same likelihoods.
    let colour = evidence_of(&RunSpec {
        evidence: Some(EvidenceChoice::Rgb),
        ..spec.clone()
    });
    for (e, c) in evidence.iter().zip(&colour).take(20) {
        assert_eq!(e.likelihood, c.likelihood);
    }
    // With some support the peak matters: at the default σ it would be 2.66, not 1.0.
    let mut supported = 0;
    for e in &evidence {
        let expected = (1.0 - (e.likelihood / peak).min(1.0) - e.doubt)
            .abs()
            .min(1.0);
        assert!(
            (e.ambiguity - expected).abs() < 1e-12,
            "A {} where L {} and C {} give {expected}",
            e.ambiguity,
            e.likelihood,
            e.doubt
        );
        supported += usize::from(e.likelihood > 0.01);
    }
    assert!(supported >= 5, "only {supported} hypotheses have support");
}
