//! `beliefscope train`: trains a learned evidence model and writes its weights with a
//! card beside them (the library's [`beliefscope::learn::train`]).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use beliefscope::learn::train::{Progress, card_path};
use beliefscope::learn::{ModelKind, ShapeSet, TrainSpec};
use beliefscope::session::Mode;

#[derive(Debug, clap::Args)]
pub(crate) struct TrainArgs {
    /// The model: `chpf-doubt`, the counter-hypothetical classifier (§3.4.2), or
    /// `embedding`, the augmented autoencoder of the embedding likelihood.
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
    /// Start from these weights instead of a fresh network: fine-tuning (e.g.
    /// `--init assets/chpf-doubt-rgbd.bsw --objects files,MY_OBJECT.obj`).
    #[arg(long, value_name = "WEIGHTS")]
    init: Option<PathBuf>,
}

impl TrainArgs {
    fn spec(&self) -> Result<TrainSpec> {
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
        Ok(spec)
    }
}

/// `beliefscope train`.
pub(crate) fn train(args: &TrainArgs, out: &mut impl Write) -> Result<()> {
    let spec = args.spec()?;
    // The command as typed, without the machine's path to the binary.
    let command = std::iter::once("beliefscope".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");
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
        let line = match p {
            Progress::Resumed(step) => format!("resuming from the checkpoint at step {step}"),
            Progress::Logged(point) => format!(
                "step {:>6}/{}  loss {:.4}  validation loss {:.4}  AUROC {:.4}  ({:.0} s)",
                point.step,
                spec.steps,
                point.train_loss,
                point.validation_loss,
                point.validation_auroc,
                started.elapsed().as_secs_f64()
            ),
            Progress::Checkpoint(step, dir) => {
                format!("checkpoint at step {step} in {}", dir.display())
            }
        };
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
