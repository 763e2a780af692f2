//! Opening what a run works on: a sequence named by a spec (a YCB-Video or BOP scene
//! folder, or `builtin:NAME`), the tracked object, its mesh and model points, and the
//! evidence model for the mode (RGB-D or RGB). [`crate::run::RunSpec::open`] starts here
//! for every front end, so they all read sequences the same way.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::Vec3;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::config::EvidenceConfig;
use crate::dataset::bop::BopScene;
use crate::dataset::shared::open_builtin;
use crate::dataset::synth::SynthScenario;
use crate::dataset::ycb::YcbVideoScene;
use crate::dataset::{DatasetError, Frame, Sequence};
use crate::evidence::{ColourModel, DepthEvidence, EvidenceModel, RgbEvidence};
use crate::mesh::{MeshError, TriangleMesh, load_obj, load_ply, load_xyz};

/// Why a sequence or its object could not be opened.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SessionError {
    /// `builtin:NAME` names no built-in sequence.
    #[error("unknown built-in sequence `{0}`; `beliefscope synth --list` lists them")]
    UnknownBuiltin(String),
    /// The spec is neither a folder nor `builtin:NAME`.
    #[error(
        "sequence `{0}` is not a folder, builtin:NAME or analytic:NAME (`beliefscope synth --list` lists the built-in ones)"
    )]
    NotASequence(String),
    /// The folder holds scene folders, not a scene.
    #[error("{folder} holds scenes ({scenes}), not one scene: pass one of them, e.g. {example}")]
    FolderOfScenes {
        /// The folder given.
        folder: PathBuf,
        /// Its scene folders' names, comma-separated.
        scenes: String,
        /// One of them, as a path.
        example: PathBuf,
    },
    /// The object is not in the sequence.
    #[error("object `{object}` is not in {sequence}; it has {available}")]
    UnknownObject {
        /// The object asked for.
        object: String,
        /// The sequence spec.
        sequence: String,
        /// The objects it has, comma-separated.
        available: String,
    },
    /// The sequence lists no objects.
    #[error("{0} lists no objects")]
    NoObjects(String),
    /// The object has no mesh.
    #[error("object `{0}` has no mesh")]
    NoMesh(String),
    /// RGB-D mode on an RGB-only release.
    #[error("{0} has no depth/ folder: it is an RGB-only release, and --mode rgbd needs depth")]
    NoDepth(PathBuf),
    /// RGB mode could not learn the object's colours.
    #[error("--mode rgb: {0}")]
    Colours(String),
    /// The mode is neither `rgbd` nor `rgb`.
    #[error("--mode `{0}`: expected rgbd or rgb")]
    Mode(String),
    /// Reading the sequence failed.
    #[error("opening {spec}: {source}")]
    Dataset {
        /// The sequence spec.
        spec: String,
        /// The reader's error.
        source: DatasetError,
    },
    /// Reading the object's model failed.
    #[error(transparent)]
    Mesh(#[from] MeshError),
}

/// Which evidence a run uses.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Default,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Depth free-space evidence; candidates at the measured depth.
    #[default]
    Rgbd,
    /// Colour evidence only; nothing reads depth.
    Rgb,
}

impl Mode {
    /// Parses `rgbd` or `rgb`.
    pub fn parse(s: &str) -> Result<Self, SessionError> {
        match s {
            "rgbd" => Ok(Mode::Rgbd),
            "rgb" => Ok(Mode::Rgb),
            other => Err(SessionError::Mode(other.to_string())),
        }
    }

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Rgbd => "rgbd",
            Mode::Rgb => "rgb",
        }
    }
}

/// A sequence opened for tracking one object.
pub struct OpenedSequence {
    /// The frames.
    pub sequence: Box<dyn Sequence>,
    /// The tracked object's name.
    pub object: String,
    /// Its mesh (object frame, metres).
    pub mesh: TriangleMesh,
    /// Its model points for ADD / ADD-S (object frame, metres).
    pub model_points: Vec<Vec3>,
    /// Its model colours, where the model has them (for the RGB evidence model).
    pub colours: Option<ColourModel>,
    /// What the sequence lacks that a user should hear once, each naming the file.
    pub warnings: Vec<String>,
}

impl OpenedSequence {
    /// The object's label in the sequence's label images, if it has one.
    pub fn label(&self) -> Option<u16> {
        self.sequence
            .objects()
            .iter()
            .find(|o| o.name == self.object)
            .and_then(|o| o.label)
    }
}

fn pick_object(
    sequence: &dyn Sequence,
    wanted: Option<&str>,
    spec: &str,
) -> Result<String, SessionError> {
    match wanted {
        Some(o) => {
            if !sequence.objects().iter().any(|x| x.name == o) {
                return Err(SessionError::UnknownObject {
                    object: o.to_string(),
                    sequence: spec.to_string(),
                    available: sequence
                        .objects()
                        .iter()
                        .map(|x| x.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            }
            Ok(o.to_string())
        }
        None => sequence
            .objects()
            .first()
            .map(|o| o.name.clone())
            .ok_or_else(|| SessionError::NoObjects(spec.to_string())),
    }
}

/// Opens the sequence `spec` for tracking `object` (default: its first object), with the
/// models in `models` (default: the layout's own place). `mode` Rgbd refuses an RGB-only
/// release.
pub fn open_sequence(
    spec: &str,
    object: Option<&str>,
    models: Option<&Path>,
    mode: Mode,
) -> Result<OpenedSequence, SessionError> {
    let dataset = |source| SessionError::Dataset {
        spec: spec.to_string(),
        source,
    };
    if let Some(name) = spec.strip_prefix("builtin:") {
        let scenario =
            SynthScenario::named(name).ok_or_else(|| SessionError::UnknownBuiltin(name.into()))?;
        // Shared with the other runs of the scenario in a sweep (`dataset::shared`).
        let shared = open_builtin(scenario).map_err(dataset)?;
        let sequence = shared.sequence();
        let object = pick_object(sequence, object, spec)?;
        let mesh = sequence
            .mesh(&object)
            .cloned()
            .ok_or_else(|| SessionError::NoMesh(object.clone()))?;
        // Model points for ADD: a fixed area-uniform sample of the surface.
        let model_points = mesh.sample_surface(2000, &mut Xoshiro256PlusPlus::seed_from_u64(0));
        // A built-in object is made of one material: its colour is its model colour.
        let colours = sequence
            .scenario()
            .objects
            .iter()
            .find(|o| o.name == object)
            .and_then(|o| ColourModel::from_material(&[o.color]));
        return Ok(OpenedSequence {
            sequence: Box::new(shared),
            object,
            mesh,
            model_points,
            colours,
            warnings: Vec::new(),
        });
    }
    let dir = Path::new(spec);
    if !dir.is_dir() {
        return Err(SessionError::NotASequence(spec.to_string()));
    }
    if dir.join("scene_gt.json").exists() {
        let scene = BopScene::open(dir, models).map_err(dataset)?;
        let object = pick_object(&scene, object, spec)?;
        if !scene.has_depth() && mode == Mode::Rgbd {
            return Err(SessionError::NoDepth(dir.to_path_buf()));
        }
        let ply = load_ply(&scene.model_path(&object), 0.001)?;
        let warnings = scene.warnings().to_vec();
        // BOP evaluates ADD on the model's vertices.
        let model_points = ply.mesh.positions.clone();
        let colours = ply
            .colors
            .as_ref()
            .and_then(|c| ColourModel::from_colours(c.iter().copied(), 0.02));
        return Ok(OpenedSequence {
            sequence: Box::new(scene),
            object,
            mesh: ply.mesh,
            model_points,
            colours,
            warnings,
        });
    }
    if let Some(e) = folder_of_scenes(dir) {
        return Err(e);
    }
    let scene = YcbVideoScene::open(dir, models).map_err(dataset)?;
    let object = pick_object(&scene, object, spec)?;
    let model_dir = scene.model_dir(&object);
    let mesh = load_obj(&model_dir.join("textured_simple.obj"))?;
    let model_points = load_xyz(&model_dir.join("points.xyz"))?;
    // `textured_simple.obj` refers to a texture the YCB-Video release does not always
    // ship; the RGB model then learns the colours from the first detection.
    Ok(OpenedSequence {
        sequence: Box::new(scene),
        object,
        mesh,
        model_points,
        colours: None,
        warnings: Vec::new(),
    })
}

/// The error for a folder that holds scene folders (YCB-Video or BOP) but no frames of
/// its own, naming them; `None` for any other folder.
fn folder_of_scenes(dir: &Path) -> Option<SessionError> {
    let is_scene = |d: &Path| {
        d.join("scene_gt.json").exists()
            || std::fs::read_dir(d).is_ok_and(|entries| {
                entries
                    .flatten()
                    .any(|e| e.file_name().to_string_lossy().ends_with("-meta.mat"))
            })
    };
    if is_scene(dir) {
        return None;
    }
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir() && is_scene(p))
        .collect();
    scenes.sort();
    let example = scenes.first()?.clone();
    let names: Vec<String> = scenes
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    Some(SessionError::FolderOfScenes {
        folder: dir.to_path_buf(),
        scenes: names.join(", "),
        example,
    })
}

/// The object's colours learnt from what `first`'s detection box shows (its central
/// half), for models without colours.
pub fn learn_colours(first: &Frame, object: &str) -> Result<ColourModel, SessionError> {
    let rgb = first.rgb.as_ref().ok_or_else(|| {
        SessionError::Colours("it needs colour images, and frame 0 has none".into())
    })?;
    let detection = first.detection(object).ok_or_else(|| {
        SessionError::Colours(format!(
            "the model of `{object}` has no colours, and frame 0 has no detection box of it to learn them from"
        ))
    })?;
    ColourModel::from_box(rgb, &detection.bbox, 0.5).ok_or_else(|| {
        SessionError::Colours(format!(
            "frame 0's detection box of `{object}` holds no pixel"
        ))
    })
}

/// The evidence model of a mode: depth free-space evidence (RGB-D), or colour evidence
/// with `colours` (RGB), with the parameters of `config`, on crops of `crop_px` pixels a
/// side when given (else the config's). The depth model is also returned on its own, for
/// explanations.
pub fn evidence_model(
    mesh: &TriangleMesh,
    colours: Option<&ColourModel>,
    crop_px: Option<u32>,
    config: &EvidenceConfig,
) -> (Arc<dyn EvidenceModel>, Option<Arc<DepthEvidence>>) {
    match colours {
        Some(colours) => {
            let mut params = config.rgb.clone();
            params.crop_px = crop_px.unwrap_or(params.crop_px);
            let model = RgbEvidence::new(mesh, colours.clone(), params);
            (Arc::new(model), None)
        }
        None => {
            let mut params = config.depth.clone();
            params.crop_px = crop_px.unwrap_or(params.crop_px);
            let model = Arc::new(DepthEvidence::new(mesh, params));
            (model.clone(), Some(model))
        }
    }
}
