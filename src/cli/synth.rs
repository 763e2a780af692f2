//! `beliefscope synth`: the built-in synthetic sequences listed, or one written in the BOP,
//! YCB-Video or LUMBER layout.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use beliefscope::dataset::Sequence;
use beliefscope::dataset::bop::write_bop_scene;
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::dataset::ycb::write_ycb_scene;
use beliefscope::mesh::TriangleMesh;

#[derive(Debug, clap::Args)]
pub(crate) struct SynthArgs {
    /// List them with their objects, occluders and lengths.
    #[arg(long)]
    list: bool,
    /// The sequence to write (a name from --list; or `lumber/<setup>/<motion>`,
    /// `lumber-train`, `lumber-test` for sequences of the humanoid, or of --robot, in the
    /// LUMBER layout).
    name: Option<String>,
    /// Write it here: `OUT/models/` and `OUT/test/000000/` (BOP) or `OUT/data/0000/`
    /// (YCB-Video).
    #[arg(long)]
    out: Option<PathBuf>,
    /// The layout to write: `bop` or `ycb`; for the robot's sequences `lumber` (labelled)
    /// or `recorded` (as recorded before labelling: joints by name, a simulated drifting
    /// EKF in `ekf.csv`, simulated clicks in `pairs.json` and the truth in `truth.csv`).
    #[arg(long, default_value = "bop")]
    format: String,
    /// Replace the first object's built-in mesh with this file (OBJ, PLY in mm, glTF).
    #[arg(long)]
    mesh: Option<PathBuf>,
    /// Write only the first N frames.
    #[arg(long)]
    frames: Option<usize>,
    /// `--format recorded`: the seed of the depth noise and of the simulated EKF's drift
    /// and clicks (default: the built-in sequence's noise seed and the EKF's default).
    #[arg(long)]
    seed: Option<u64>,
    /// The robot of the LUMBER-like sequences, a URDF file (default: the built-in
    /// humanoid); its joints move within their limits.
    #[arg(long, value_name = "FILE.urdf")]
    robot: Option<PathBuf>,
}

/// `beliefscope synth`.
pub(crate) fn synth(args: &SynthArgs, out: &mut impl Write) -> Result<()> {
    match (args.list, &args.name, &args.out) {
        (true, _, _) => list_synth(out),
        (false, Some(name), Some(dir)) => write_synth(name, dir, args, out),
        _ => bail!(
            "nothing to do: `beliefscope synth --list` lists the built-in sequences, `beliefscope synth NAME --out DIR` writes one in the BOP layout, and `beliefscope run --sequence builtin:NAME` runs one"
        ),
    }
}

/// Prints the built-in synthetic sequences.
fn list_synth(out: &mut impl Write) -> Result<()> {
    for name in SynthScenario::all_names() {
        let Some(s) = SynthScenario::named(&name) else {
            continue;
        };
        let objects: Vec<&str> = s.objects.iter().map(|o| o.name.as_str()).collect();
        writeln!(
            out,
            "builtin:{name:<14} {} frames at {} Hz, {}×{}, objects: {}, occluders: {}",
            s.frames,
            s.fps,
            s.camera.width,
            s.camera.height,
            objects.join(", "),
            s.occluders.len()
        )?;
    }
    writeln!(
        out,
        "builtin:lumber/<setup>/<motion>  the built-in humanoid (29 links; --robot FILE.urdf for another), 60 frames at 15 Hz, 640×360 (Azure Kinect intrinsics halved); setups: {}; motions: {}; splits builtin:lumber-train, builtin:lumber-test",
        beliefscope::dataset::lumber::SETUPS.join(", "),
        beliefscope::dataset::lumber::MOTIONS.join(", ")
    )?;
    Ok(())
}

/// Writes a built-in sequence in the BOP or the YCB-Video layout.
fn write_synth(name: &str, dir: &Path, args: &SynthArgs, out: &mut impl Write) -> Result<()> {
    let (frames, format, mesh, seed) = (
        args.frames,
        args.format.as_str(),
        args.mesh.as_deref(),
        args.seed,
    );
    if name.starts_with("lumber") {
        let recorded = (format == "recorded").then_some(seed);
        let robot = beliefscope::robot::Robot::from_urdf_or_humanoid(args.robot.as_deref())?;
        return write_lumber(name, dir, frames, recorded, &robot, out);
    }
    if let Some(path) = &args.robot {
        bail!(
            "--robot {} applies to the LUMBER-like sequences (lumber/<setup>/<motion>, lumber-train, lumber-test), not `{name}`",
            path.display()
        );
    }
    let mut scenario = SynthScenario::named(name).with_context(|| {
        format!("unknown built-in sequence `{name}`; `beliefscope synth --list` lists them")
    })?;
    if let (Some(path), Some(first)) = (mesh, scenario.objects.first_mut()) {
        first.mesh_file = Some(path.to_path_buf());
        // Name it by its file, or by its folder for YCB-Video's `textured_simple.obj`.
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        let folder = path
            .parent()
            .and_then(|p| p.file_name())
            .map(|s| s.to_string_lossy().into_owned());
        first.name = match (stem, folder) {
            (Some(s), Some(f)) if s == "textured_simple" => f,
            (Some(s), _) => s,
            _ => "object".into(),
        };
    }
    let sequence = SynthSequence::new(scenario)?;
    let objects: Vec<(String, TriangleMesh)> = sequence
        .objects()
        .iter()
        .filter_map(|o| sequence.mesh(&o.name).map(|m| (o.name.clone(), m.clone())))
        .collect();
    let n = frames.unwrap_or(sequence.len()).min(sequence.len());
    let frames = (0..n).map(|i| sequence.frame(i));
    let (scene_dir, written, names): (PathBuf, usize, Vec<String>) = match format {
        "bop" => {
            let scene_dir = dir.join("test").join("000000");
            let written = write_bop_scene(&scene_dir, &dir.join("models"), &objects, frames)?;
            let names = (1..=objects.len()).map(|i| format!("obj_{i:06}")).collect();
            (scene_dir, written, names)
        }
        "ycb" => {
            let scene_dir = dir.join("data").join("0000");
            let written = write_ycb_scene(&scene_dir, &dir.join("models"), &objects, frames)?;
            let names = objects
                .iter()
                .enumerate()
                .map(|(i, (n, _))| format!("{:03}_{n}", i + 1))
                .collect();
            (scene_dir, written, names)
        }
        other => bail!("--format `{other}`: expected bop or ycb"),
    };
    writeln!(
        out,
        "wrote {written} frames of builtin:{name} to {} (objects: {})",
        scene_dir.display(),
        names
            .iter()
            .zip(&objects)
            .map(|(written, (n, _))| format!("{written} = {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    Ok(())
}

/// Writes built-in sequences of `robot` in the LUMBER layout: one
/// (`lumber/<setup>/<motion>`) or a split (`lumber-train`, `lumber-test`), as
/// `DIR/<setup>/<motion>/`.
fn write_lumber(
    name: &str,
    dir: &Path,
    frames: Option<usize>,
    recorded: Option<Option<u64>>,
    robot: &beliefscope::robot::Robot,
    out: &mut impl Write,
) -> Result<()> {
    use beliefscope::dataset::lumber::{
        LumberScenario, LumberSynthSequence, write_lumber_sequence,
    };
    let names = LumberScenario::split(name).unwrap_or_else(|| vec![name.to_string()]);
    for n in &names {
        let scenario = LumberScenario::named(n).with_context(|| {
            format!("unknown LUMBER sequence `{n}`: expected lumber/<setup>/<motion>, lumber-train or lumber-test")
        })?;
        let mut scenario = scenario;
        if let Some(Some(seed)) = recorded {
            scenario.seed = seed;
        }
        let target = dir.join(&scenario.setup).join(&scenario.motion);
        let seq = LumberSynthSequence::new(scenario, robot.clone());
        let count = frames.unwrap_or(seq.len()).min(seq.len());
        let written = if let Some(seed) = recorded {
            use beliefscope::dataset::recorded::{EkfDrift, write_recorded_sequence};
            let default = EkfDrift::default();
            let drift = EkfDrift {
                seed: seed.unwrap_or(default.seed),
                ..default
            };
            write_recorded_sequence(&target, &seq, count, &drift)?
        } else {
            write_lumber_sequence(
                &target,
                (0..count).map(|k| Ok((seq.frame(k)?, seq.labels(k)?.1))),
            )?
        };
        writeln!(
            out,
            "wrote {written} frames of builtin:{n} to {}",
            target.display()
        )?;
    }
    Ok(())
}
