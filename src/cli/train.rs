//! `beliefscope train`: trains a learned evidence model and writes its weights with a
//! card beside them (the library's [`beliefscope::learn::train`]).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use beliefscope::learn::train::{Progress, card_path};
use beliefscope::learn::{ModelKind, ShapeSet, TrainSpec, UnarySpec};
use beliefscope::session::Mode;

#[derive(Debug, clap::Args)]
pub(crate) struct TrainArgs {
    /// The model: `chpf-doubt`, the counter-hypothetical classifier (§3.4.2),
    /// `embedding`, the augmented autoencoder of the embedding likelihood, or
    /// `dnbp-unary`, the articulated trackers' three-head unary (§5.3), trained on
    /// `builtin:lumber-train` and validated on `builtin:lumber-test`.
    #[arg(long, default_value = "chpf-doubt")]
    kind: String,
    /// The observation it reads: `rgbd` or `rgb`.
    #[arg(long, default_value = "rgbd")]
    mode: String,
    /// The shapes of the training scenes: `training` (the built-in objects scaled, random
    /// cuboids, cylinders and bowls), `held-out` (tori, ellipsoids, capsules) or `files`
    /// (only the mesh files given: per-object fine-tuning, with --init), plus any mesh
    /// files (OBJ, PLY in mm, glTF), comma-separated.
    #[arg(long, default_value = "training")]
    objects: String,
    /// Where to write the weights (the card goes beside them as `.json`; a checkpoint
    /// folder `OUT.checkpoint` while training, from which a second call resumes).
    #[arg(long)]
    out: PathBuf,
    /// Optimiser steps.
    #[arg(long)]
    steps: Option<usize>,
    /// Training pairs per step.
    #[arg(long)]
    batch: Option<usize>,
    /// Adam's step size.
    #[arg(long)]
    learning_rate: Option<f64>,
    /// Seed of the initial weights and of the pairs.
    #[arg(long)]
    seed: Option<u64>,
    /// Pairs of the validation set.
    #[arg(long)]
    validation_pairs: Option<usize>,
    /// Steps between validations.
    #[arg(long)]
    validate_every: Option<usize>,
    /// Side of the network's crops, pixels.
    #[arg(long)]
    crop_px: Option<u32>,
    /// `chpf-doubt`: the largest translation of a positive hypothesis from the truth,
    /// metres (default 0.01; below the negatives' 0.05).
    #[arg(long, value_name = "METRES")]
    positive_translation_m: Option<f32>,
    /// `chpf-doubt`: the largest rotation of a positive from the truth, degrees (default
    /// 5; below the negatives' 30).
    #[arg(long, value_name = "DEGREES")]
    positive_rotation_deg: Option<f32>,
    /// Start from these weights instead of a fresh network: fine-tuning (e.g.
    /// `--init assets/chpf-doubt-rgbd.bsw --objects files,MY_OBJECT.obj`).
    #[arg(long, value_name = "WEIGHTS")]
    init: Option<PathBuf>,
    /// `dnbp-unary`: the robot, a URDF file (default: the built-in humanoid).
    #[arg(long, value_name = "FILE.urdf")]
    robot: Option<PathBuf>,
    /// `dnbp-unary`: the point of each link, `centre` or `joint` (as for `run --point`).
    #[arg(long, default_value = "centre")]
    point: beliefscope::robot::LinkPoint,
    /// `dnbp-unary`: held-out frames of `builtin:lumber-test` in the validation set.
    #[arg(long)]
    validation_frames: Option<usize>,
}

impl TrainArgs {
    /// The learned unary's spec (`--kind dnbp-unary`), refusing the flags of the image
    /// models.
    fn unary_spec(&self) -> Result<UnarySpec> {
        if self.mode != "rgbd"
            || self.objects != "training"
            || self.batch.is_some()
            || self.validation_pairs.is_some()
            || self.init.is_some()
            || self.positive_translation_m.is_some()
            || self.positive_rotation_deg.is_some()
        {
            anyhow::bail!(
                "--kind dnbp-unary reads depth frames of builtin:lumber-train: --mode, --objects, --batch, --validation-pairs, --init and --positive-* do not apply"
            );
        }
        let mut spec = UnarySpec {
            point: self.point,
            robot: self.robot.clone(),
            ..UnarySpec::default()
        };
        spec.steps = self.steps.unwrap_or(spec.steps);
        spec.seed = self.seed.unwrap_or(spec.seed);
        spec.learning_rate = self.learning_rate.unwrap_or(spec.learning_rate);
        spec.validate_every = self.validate_every.unwrap_or(spec.validate_every);
        spec.validation_frames = self.validation_frames.unwrap_or(spec.validation_frames);
        if let Some(side) = self.crop_px {
            spec.architecture.side_px = side;
        }
        Ok(spec)
    }

    fn spec(&self) -> Result<TrainSpec> {
        if self.robot.is_some() || self.validation_frames.is_some() {
            anyhow::bail!("--robot and --validation-frames apply to --kind dnbp-unary");
        }
        let mut spec = TrainSpec {
            kind: ModelKind::parse(&self.kind)?,
            mode: Mode::parse(&self.mode)?,
            ..TrainSpec::default()
        };
        for part in self
            .objects
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
        {
            match part {
                "training" => spec.shapes = ShapeSet::Training,
                "held-out" => spec.shapes = ShapeSet::HeldOut,
                "files" => spec.shapes = ShapeSet::Files,
                file => {
                    let path = PathBuf::from(file);
                    if !path.is_file() {
                        anyhow::bail!(
                            "--objects `{file}`: expected training, held-out or a mesh file, and there is no such file"
                        );
                    }
                    spec.mesh_files.push(path);
                }
            }
        }
        let or = |v: Option<usize>, d: usize| v.unwrap_or(d);
        spec.steps = or(self.steps, spec.steps);
        spec.batch = or(self.batch, spec.batch);
        spec.validation_pairs = or(self.validation_pairs, spec.validation_pairs);
        spec.validate_every = or(self.validate_every, spec.validate_every);
        spec.learning_rate = self.learning_rate.unwrap_or(spec.learning_rate);
        spec.seed = self.seed.unwrap_or(spec.seed);
        if let Some(side) = self.crop_px {
            spec.architecture.side_px = side;
        }
        spec.init = self.init.clone();
        if self.positive_translation_m.is_some() || self.positive_rotation_deg.is_some() {
            if spec.kind != ModelKind::ChpfDoubt {
                anyhow::bail!(
                    "--positive-translation-m and --positive-rotation-deg label the doubt classifier's pairs (--kind chpf-doubt)"
                );
            }
            let band = &mut spec.positive;
            band.translation_m = self.positive_translation_m.unwrap_or(band.translation_m);
            band.rotation_deg = self.positive_rotation_deg.unwrap_or(band.rotation_deg);
        }
        Ok(spec)
    }
}

/// `beliefscope train`.
pub(crate) fn train(args: &TrainArgs, out: &mut impl Write) -> Result<()> {
    // The command as typed, without the machine's path to the binary.
    let command = std::iter::once("beliefscope".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");
    if ModelKind::parse(&args.kind)? == ModelKind::DnbpUnary {
        return train_unary(args, &command, out);
    }
    let spec = args.spec()?;
    writeln!(
        out,
        "training {} for --mode {}: {} steps of {} pairs, validation on {} pairs",
        spec.kind.name(),
        spec.mode.name(),
        spec.steps,
        spec.batch,
        spec.validation_pairs
    )?;
    let started = std::time::Instant::now();
    let mut failed = None;
    let card = beliefscope::learn::train(&spec, &args.out, &command, &mut |p| {
        let line = progress_line(&p, spec.steps, started, "AUROC");
        if let Err(e) = writeln!(out, "{line}") {
            failed.get_or_insert(e);
        }
        // Ctrl-C stops at the next validation, with a checkpoint to resume from.
        !super::interrupted()
    })
    .with_context(|| format!("training {}", args.out.display()))?;
    if let Some(e) = failed {
        return Err(e.into());
    }
    writeln!(
        out,
        "wrote {} and {} (validation AUROC {:.4})",
        args.out.display(),
        card_path(&args.out).display(),
        card.validation_auroc
    )?;
    Ok(())
}

/// `beliefscope train --kind dnbp-unary`.
fn train_unary(args: &TrainArgs, command: &str, out: &mut impl Write) -> Result<()> {
    let spec = args.unary_spec()?;
    writeln!(
        out,
        "training dnbp-unary for the links' {}s: {} steps of {} frames × {} groups × {} hypotheses, validation on {} frames of builtin:lumber-test",
        spec.point.noun(),
        spec.steps,
        spec.frames_per_step,
        spec.groups_per_frame,
        spec.hypotheses,
        spec.validation_frames
    )?;
    let started = std::time::Instant::now();
    let mut failed = None;
    let card = beliefscope::learn::unary::train(&spec, &args.out, command, &mut |p| {
        let line = progress_line(&p, spec.steps, started, "C AUROC");
        if let Err(e) = writeln!(out, "{line}") {
            failed.get_or_insert(e);
        }
        !super::interrupted()
    })
    .with_context(|| format!("training {}", args.out.display()))?;
    if let Some(e) = failed {
        return Err(e.into());
    }
    let v = &card.validation;
    writeln!(
        out,
        "wrote {} and {} (held out: mean C {:.3} beyond 10 cm, {:.3} within 2 cm, AUROC {:.3}; L at the label above another link's point in {:.1} % of {} pairs)",
        args.out.display(),
        card_path(&args.out).display(),
        v.doubt_far,
        v.doubt_near,
        v.doubt_auroc,
        100.0 * v.label_rank,
        v.rank_pairs
    )?;
    Ok(())
}

/// One line of a training run's progress.
fn progress_line(
    p: &Progress<'_>,
    steps: usize,
    started: std::time::Instant,
    auroc: &str,
) -> String {
    match p {
        Progress::Resumed(step) => format!("resuming from the checkpoint at step {step}"),
        Progress::Logged(point) => format!(
            "step {:>6}/{}  loss {:.4}  validation loss {:.4}  {auroc} {:.4}  ({:.0} s)",
            point.step,
            steps,
            point.train_loss,
            point.validation_loss,
            point.validation_auroc,
            started.elapsed().as_secs_f64()
        ),
        Progress::Checkpoint(step, dir) => {
            format!("checkpoint at step {step} in {}", dir.display())
        }
    }
}
