//! Weight files: what a trained network is, in one file that says what it is for.
//!
//! Layout: the line `beliefscope-weights`, one line of JSON (format version, kind,
//! modality, architecture, the name and shape of every tensor, and for a learned unary
//! its robot's fingerprint and link point), then every tensor's
//! values as little-endian `f32`, in the header's order. Loading checks each of these
//! against what the caller expects and names the file in every error.

use std::io::{BufRead, Read, Write};

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Architecture, LearnError, ModelKind};
use crate::robot::LinkPoint;
use crate::session::Mode;

/// The first line of every weights file.
const MAGIC: &str = "beliefscope-weights";
/// The version of the layout this build reads and writes.
pub const WEIGHTS_VERSION: u32 = 1;

/// One named parameter tensor.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTensor {
    /// Its name (`encoder.0.weight`, …).
    pub name: String,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values, row-major.
    pub values: Vec<f32>,
}

/// A trained network's parameters and what they are for.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// What the network computes.
    pub kind: ModelKind,
    /// The observation it reads: RGB, or RGB plus depth.
    pub mode: Mode,
    /// Its shape.
    pub architecture: Architecture,
    /// Its parameters, in [`Architecture::parameter_shapes_of`] order.
    pub tensors: Vec<NamedTensor>,
    /// An embedding's likelihood width: σ of `L = exp(−½ ((1 − cos) / σ)²)`, set at the
    /// end of training to the median `1 − cos` of the validation positives, so that a
    /// typical right hypothesis has `L = e^(−½)` whatever the modality's code scale
    /// (`None` for the doubt classifier, and while training).
    pub likelihood_sigma: Option<f64>,
    /// A learned unary's robot: its [`crate::robot::Robot::fingerprint`] (`None` for the
    /// other kinds).
    pub robot: Option<String>,
    /// A learned unary's point of each link (`None` for the other kinds).
    pub point: Option<LinkPoint>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    version: u32,
    kind: ModelKind,
    mode: Mode,
    architecture: Architecture,
    tensors: Vec<(String, Vec<usize>)>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    likelihood_sigma: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    robot: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    point: Option<LinkPoint>,
}

impl Weights {
    /// No tensors yet, for `architecture` (a doubt classifier for RGB-D).
    pub(crate) fn empty(architecture: Architecture) -> Self {
        Self {
            kind: ModelKind::ChpfDoubt,
            mode: Mode::Rgbd,
            architecture,
            tensors: Vec::new(),
            likelihood_sigma: None,
            robot: None,
            point: None,
        }
    }

    /// `Ok` when the tensors are exactly those of the architecture, by name and shape.
    pub fn check_shapes(&self) -> Result<(), String> {
        self.architecture.validate_for(self.kind)?;
        let expected = self.architecture.parameter_shapes_of(self.kind);
        if expected.len() != self.tensors.len() {
            return Err(format!(
                "it holds {} tensors where its architecture has {}",
                self.tensors.len(),
                expected.len()
            ));
        }
        for ((name, shape), t) in expected.iter().zip(&self.tensors) {
            if *name != t.name || *shape != t.shape {
                return Err(format!(
                    "tensor `{}` has shape {:?} where the architecture wants `{name}` of shape {shape:?}",
                    t.name, t.shape
                ));
            }
            let len: usize = shape.iter().product();
            if t.values.len() != len {
                return Err(format!(
                    "tensor `{name}` holds {} values for shape {shape:?}",
                    t.values.len()
                ));
            }
        }
        Ok(())
    }

    /// `Ok` when every value is finite.
    pub fn check_finite(&self) -> Result<(), String> {
        for t in &self.tensors {
            if let Some(v) = t.values.iter().find(|v| !v.is_finite()) {
                return Err(format!(
                    "tensor `{}` holds a non-finite value ({v})",
                    t.name
                ));
            }
        }
        Ok(())
    }

    /// Writes the file atomically (a temporary beside it, then a rename).
    pub fn save(&self, path: &Path) -> Result<(), LearnError> {
        let io = |e: std::io::Error| LearnError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let header = Header {
            version: WEIGHTS_VERSION,
            kind: self.kind,
            mode: self.mode,
            architecture: self.architecture.clone(),
            tensors: self
                .tensors
                .iter()
                .map(|t| (t.name.clone(), t.shape.clone()))
                .collect(),
            likelihood_sigma: self.likelihood_sigma,
            robot: self.robot.clone(),
            point: self.point,
        };
        let json = serde_json::to_string(&header).map_err(|e| LearnError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut bytes = Vec::new();
        bytes.extend_from_slice(MAGIC.as_bytes());
        bytes.push(b'\n');
        bytes.extend_from_slice(json.as_bytes());
        bytes.push(b'\n');
        for t in &self.tensors {
            for v in &t.values {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let tmp = path.with_extension("partial");
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(&bytes).map_err(io)?;
        f.sync_all().map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads a file, checking that it holds a `kind` model for `mode`.
    pub fn load(path: &Path, kind: ModelKind, mode: Mode) -> Result<Self, LearnError> {
        let weights = Self::load_any(path)?;
        let bad = |message: String| LearnError::Weights {
            path: path.to_path_buf(),
            message,
        };
        if weights.kind != kind {
            return Err(bad(format!(
                "it holds a `{}` model where a `{}` model is needed",
                weights.kind.name(),
                kind.name()
            )));
        }
        if weights.mode != mode {
            return Err(bad(format!(
                "it was trained for --mode {} and this run is --mode {}",
                weights.mode.name(),
                mode.name()
            )));
        }
        Ok(weights)
    }

    /// Reads a file of any kind and modality.
    pub fn load_any(path: &Path) -> Result<Self, LearnError> {
        let bytes = std::fs::read(path).map_err(|e| LearnError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses the bytes of a weights file; `source` names it in errors.
    pub fn from_bytes(bytes: &[u8], source: &Path) -> Result<Self, LearnError> {
        let bad = |message: String| LearnError::Weights {
            path: source.to_path_buf(),
            message,
        };
        let mut reader = bytes;
        let mut line = String::new();
        let read_line = |reader: &mut &[u8], line: &mut String| {
            line.clear();
            // A binary file may hold no newline for a long way: read a bounded line.
            let mut limited = reader.take(1 << 20);
            limited.read_line(line)
        };
        if read_line(&mut reader, &mut line).is_err() || line.trim_end() != MAGIC {
            return Err(bad(format!(
                "it is not a beliefscope weights file (its first line is not `{MAGIC}`)"
            )));
        }
        read_line(&mut reader, &mut line).map_err(|e| bad(format!("its header: {e}")))?;
        let version: Option<u32> = serde_json::from_str::<serde_json::Value>(&line)
            .ok()
            .and_then(|v| v.get("version")?.as_u64())
            .and_then(|v| u32::try_from(v).ok());
        match version {
            Some(WEIGHTS_VERSION) => {}
            Some(v) => {
                return Err(bad(format!(
                    "it is format version {v}, and this build reads version {WEIGHTS_VERSION}"
                )));
            }
            None => return Err(bad("its header is not valid JSON with a version".into())),
        }
        let header: Header =
            serde_json::from_str(&line).map_err(|e| bad(format!("its header: {e}")))?;
        let mut tensors = Vec::with_capacity(header.tensors.len());
        for (name, shape) in header.tensors {
            let len: usize = shape.iter().product();
            let mut raw = vec![0u8; len * 4];
            reader.read_exact(&mut raw).map_err(|_| {
                bad(format!(
                    "it ends inside tensor `{name}` (truncated, or not what its header says)"
                ))
            })?;
            let values = raw
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            tensors.push(NamedTensor {
                name,
                shape,
                values,
            });
        }
        if !reader.is_empty() {
            return Err(bad("it holds more data than its header describes".into()));
        }
        let weights = Weights {
            kind: header.kind,
            mode: header.mode,
            architecture: header.architecture,
            tensors,
            likelihood_sigma: header.likelihood_sigma,
            robot: header.robot,
            point: header.point,
        };
        let unary = weights.kind == ModelKind::DnbpUnary;
        for (what, has) in [
            ("a robot's fingerprint", weights.robot.is_some()),
            ("a link point", weights.point.is_some()),
        ] {
            if has != unary {
                return Err(bad(format!(
                    "a `{}` model {} {what}, which only a learned unary has",
                    weights.kind.name(),
                    if has { "carries" } else { "lacks" }
                )));
            }
        }
        if weights.likelihood_sigma.is_some() && weights.kind != ModelKind::Embedding {
            return Err(bad(format!(
                "a `{}` model carries a likelihood width, which only an embedding has",
                weights.kind.name()
            )));
        }
        if let Some(sigma) = weights.likelihood_sigma
            && !(sigma.is_finite() && sigma > 0.0)
        {
            return Err(bad(format!(
                "its likelihood width {sigma} is not a positive number"
            )));
        }
        weights.check_shapes().map_err(bad)?;
        weights.check_finite().map_err(bad)?;
        Ok(weights)
    }
}
