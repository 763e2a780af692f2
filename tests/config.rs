//! Tracker config files: defaults, round trips, and errors that name the file and the key.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use std::path::Path;

use beliefscope::filter::{MotionConfig, ResamplingScheme, RuleConfig, SrlParams};
use beliefscope::{ConfigError, TrackerConfig};

fn parse(text: &str) -> Result<TrackerConfig, ConfigError> {
    TrackerConfig::parse(text, Path::new("trackers/test.toml"))
}

#[test]
fn an_empty_file_is_the_default_config() {
    assert_eq!(parse("").expect("valid"), TrackerConfig::default());
}

#[test]
fn a_full_file_sets_every_part() {
    let config = parse(
        r#"
        particles = 50
        resampling = "residual"
        [rule]
        name = "srl"
        beta = 0.25
        [motion]
        kind = "constant_velocity"
        damping = 0.5
        [candidate]
        depth_source = "uniform"
        min_depth_m = 0.4
        [estimate]
        kind = "mode"
        cluster_m = 0.05
        "#,
    )
    .expect("valid");
    assert_eq!(config.estimate.kind, beliefscope::EstimateKind::Mode);
    assert_eq!(config.estimate.cluster_m, 0.05);
    assert_eq!(config.particles, 50);
    assert_eq!(config.resampling, ResamplingScheme::Residual);
    assert_eq!(config.rule, RuleConfig::Srl(SrlParams { beta: 0.25 }));
    match config.motion {
        MotionConfig::ConstantVelocity(m) => assert_eq!(m.damping, 0.5),
        other => panic!("wrong motion {other:?}"),
    }
    assert_eq!(config.candidate.min_depth_m, 0.4);
}

#[test]
fn the_default_of_every_rule_round_trips_through_toml() {
    for rule in RuleConfig::all_defaults() {
        let config = TrackerConfig::with_rule(rule);
        assert_eq!(parse(&config.to_toml()).expect("valid"), config);
    }
}

fn error_text(text: &str) -> String {
    let e = parse(text).expect_err("must be rejected");
    let msg = e.to_string();
    assert!(msg.contains("trackers/test.toml"), "no file name in: {msg}");
    msg
}

#[test]
fn an_unknown_key_is_named() {
    let msg = error_text("particels = 10\n");
    assert!(msg.contains("particels"), "{msg}");
    let msg = error_text("[rule]\nname = \"srl\"\nbta = 0.3\n");
    assert!(msg.contains("bta"), "{msg}");
    let msg = error_text("[motion]\nkind = \"random_walk\"\nsigma = 1.0\n");
    assert!(msg.contains("sigma"), "{msg}");
}

#[test]
fn an_unknown_rule_or_scheme_is_named() {
    let msg = error_text("[rule]\nname = \"magic\"\n");
    assert!(msg.contains("magic"), "{msg}");
    let msg = error_text("resampling = \"bogus\"\n");
    assert!(msg.contains("bogus") && msg.contains("resampling"), "{msg}");
}

#[test]
fn a_wrong_type_is_named() {
    let msg = error_text("particles = \"many\"\n");
    assert!(msg.contains("particles"), "{msg}");
}

#[test]
fn out_of_range_values_are_named() {
    for (text, key) in [
        ("particles = 0\n", "particles"),
        ("particles = 2000000000\n", "particles"),
        ("[rule]\nname = \"fixed\"\nrate = 1.5\n", "rule.rate"),
        ("[rule]\nname = \"srl\"\nbeta = 0.0\n", "rule.beta"),
        (
            "[rule]\nname = \"anneal\"\nmax_temperature = 0.5\n",
            "rule.max_temperature",
        ),
        (
            "[motion]\nkind = \"random_walk\"\nrotation_sigma_rad = -1.0\n",
            "motion.rotation_sigma_rad",
        ),
        (
            "[candidate]\nmin_depth_m = 2.0\nmax_depth_m = 1.0\n",
            "candidate.max_depth_m",
        ),
        (
            "[rule]\nname = \"e2e\"\nrotation_sigma_rad = nan\n",
            "rule.rotation_sigma_rad",
        ),
        ("[estimate]\ncluster_rad = 0.0\n", "estimate.cluster_rad"),
    ] {
        let msg = error_text(text);
        assert!(msg.contains(&format!("`{key}`")), "{text:?} gave: {msg}");
    }
}

#[test]
fn a_missing_file_is_named() {
    let e = TrackerConfig::load(Path::new("no/such/tracker.toml")).expect_err("missing");
    assert!(e.to_string().contains("no/such/tracker.toml"), "{e}");
}

#[test]
fn bad_toml_syntax_is_reported_with_its_line() {
    let msg = error_text("particles = 10\n[rule\nname = \"srl\"\n");
    assert!(msg.contains("line 2") || msg.contains("2 |"), "{msg}");
}

#[test]
fn a_codebook_variant_is_its_rule_with_codebook_rotations_and_the_plain_rule_is_uniform() {
    use beliefscope::filter::RotationSource;
    use beliefscope::run::{TrackerOptions, TrackerSpec};
    let options = TrackerOptions::particles(30);
    let config_of = |name: &str| match TrackerSpec::named(name, &options).unwrap() {
        TrackerSpec::Filter { name, config } => (name, config),
        other => panic!("{other:?} is not a particle filter"),
    };
    let (name, plain) = config_of("srl");
    assert_eq!(name, "srl");
    assert_eq!(plain.candidate.rotations, RotationSource::Uniform);
    let (name, variant) = config_of("srl+codebook");
    assert_eq!(name, "srl+codebook");
    assert_eq!(variant.candidate.rotations, RotationSource::Codebook);
    assert_eq!(variant.rule, plain.rule);
    assert_eq!(variant.particles, 30);
    let e = TrackerSpec::named("nope+codebook", &options).unwrap_err();
    assert!(
        e.to_string().contains("unknown tracker `nope+codebook`"),
        "{e}"
    );
    assert!(TrackerSpec::named("rbpf+codebook", &options).is_err());
}
