//! PoseRBPF's codebook of an embedding: the autoencoder's code of the object's view at
//! every rotation of a grid, computed once, so that a crop's code is compared with every
//! view's (the PoseRBPF baselines' rotation likelihood) or with its hypothesis' bin's
//! (the particle filters' embedding likelihood read from the codebook).
//!
//! A view is the learned models' rendered crop ([`CropInputs::templates`]) of the object at
//! the bin's rotation with its bounding sphere's centre on the optical axis. A bin is a
//! rotation relative to the viewing ray: an object at rotation `R` seen along the ray `r`
//! looks like the view of `arc(z, r)⁻¹ R` ([`ViewCodebook::bin_of`]).

use std::sync::Arc;

use glam::{Quat, Vec3};
use rayon::prelude::*;

use super::Embedding;
use super::input::CropInputs;
use crate::dataset::Frame;
use crate::mesh::TriangleMesh;

/// The codes of a rotation grid's views ([module docs](self)).
pub(crate) struct ViewCodebook {
    model: Arc<Embedding>,
    inputs: CropInputs,
    rotations: Vec<Quat>,
    /// `bins × len` values, each code of unit length (zeros where a code is zero).
    codes: Vec<f32>,
    len: usize,
}

impl std::fmt::Debug for ViewCodebook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ViewCodebook")
            .field("bins", &self.rotations.len())
            .field("code_len", &self.len)
            .finish()
    }
}

/// `v` scaled to unit length, unchanged where it is zero; the length summed in `f64`, in
/// order.
fn unit(v: &mut [f32]) {
    let norm = v
        .iter()
        .map(|&x| f64::from(x) * f64::from(x))
        .sum::<f64>()
        .sqrt();
    if norm > 0.0 {
        v.iter_mut()
            .for_each(|x| *x = (f64::from(*x) / norm) as f32);
    }
}

/// The dot product of `a` and `b`, summed in order.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl ViewCodebook {
    /// The codes of `mesh`'s views at `rotations` by `model`; an error saying what failed
    /// if the views cannot be rendered or a code is not finite.
    pub(crate) fn build(
        mesh: &TriangleMesh,
        rotations: Vec<Quat>,
        model: Arc<Embedding>,
    ) -> Result<Self, String> {
        if rotations.is_empty() {
            return Err("a codebook needs at least one rotation".into());
        }
        if let Some((k, q)) = rotations
            .iter()
            .enumerate()
            .find(|(_, q)| !(q.is_finite() && (q.length() - 1.0).abs() < 1e-3))
        {
            return Err(format!(
                "rotation {k} of the codebook is not a unit quaternion ({q})"
            ));
        }
        let architecture = model.architecture();
        let inputs = CropInputs::new(mesh, architecture.side_px, model.weights().mode);
        let len = architecture.code_len.max(1);
        let templates = inputs
            .templates(&rotations)
            .map_err(|e| format!("rendering the codebook's views failed: {e}"))?;
        let mut table = Self {
            model,
            inputs,
            rotations,
            codes: Vec::new(),
            len,
        };
        table.codes = table
            .checked_unit_codes(&templates, table.rotations.len())
            .map_err(|e| format!("encoding the codebook's views (crop i is bin i): {e}"))?;
        Ok(table)
    }

    /// Number of bins.
    pub(crate) fn bins(&self) -> usize {
        self.rotations.len()
    }

    /// The embedding.
    pub(crate) fn model(&self) -> &Embedding {
        &self.model
    }

    /// The embedding, shared.
    pub(crate) fn shared_model(&self) -> &Arc<Embedding> {
        &self.model
    }

    /// The grid's rotations, one per bin.
    pub(crate) fn rotations(&self) -> &[Quat] {
        &self.rotations
    }

    /// The unit codes of `n` crops (`[n, INPUT_CHANNELS, side, side]`, flattened); a NaN
    /// in a code passes on (to its cosines).
    pub(crate) fn unit_codes(&self, images: &[f32], n: usize) -> Result<Vec<f32>, String> {
        let len = self.len;
        let mut codes = self
            .model
            .codes(images)
            .map_err(|e| format!("the embedding failed: {e}"))?;
        if codes.len() != n * len {
            return Err(format!(
                "the embedding gave {} code values for {n} crops of {len}",
                codes.len()
            ));
        }
        codes.par_chunks_mut(len).for_each(unit);
        Ok(codes)
    }

    /// As [`unit_codes`](Self::unit_codes), an error naming the first crop whose code is
    /// not finite.
    pub(crate) fn checked_unit_codes(&self, images: &[f32], n: usize) -> Result<Vec<f32>, String> {
        let codes = self.unit_codes(images, n)?;
        match codes.iter().position(|c| !c.is_finite()) {
            Some(i) => Err(format!(
                "the embedding's code of crop {} is not finite (NaN or infinite)",
                i / self.len
            )),
            None => Ok(codes),
        }
    }

    /// The cosine of the unit `code` with bin `k`'s.
    pub(crate) fn cosine_with(&self, code: &[f32], k: usize) -> f32 {
        dot(code, &self.codes[k * self.len..(k + 1) * self.len])
    }

    /// The bin nearest to the view of an object at `rotation` whose centre lies along
    /// `ray` (camera frame); the first of equally near bins.
    pub(crate) fn bin_of(&self, rotation: Quat, ray: Vec3) -> usize {
        let relative =
            Quat::from_rotation_arc(Vec3::Z, ray.normalize_or(Vec3::Z)).inverse() * rotation;
        // The nearest rotation has the largest |⟨q, r⟩| (q and −q are one rotation).
        let mut best = (0, f32::NEG_INFINITY);
        for (k, r) in self.rotations.iter().enumerate() {
            let d = relative.dot(*r).abs();
            if d > best.1 {
                best = (k, d);
            }
        }
        best.0
    }

    /// Per object centred at each of `translations_m` (camera frame): the cosine of its
    /// observed crop's code with every bin's, `None` without a crop; an error naming the
    /// crop whose code is not finite.
    pub(crate) fn cosines_around(
        &self,
        frame: &Frame,
        translations_m: &[Vec3],
    ) -> Result<Vec<Option<Vec<f32>>>, String> {
        let (observed, has_crop) =
            self.inputs
                .observed_around(frame, translations_m)
                .map_err(|e| match e {
                    // The caller names the frame.
                    crate::evidence::EvidenceError::MissingInput { what, .. } => what,
                    e => e.to_string(),
                })?;
        let codes = self.checked_unit_codes(&observed, translations_m.len())?;
        Ok(codes
            .par_chunks(self.len)
            .zip(has_crop.par_iter())
            .map(|(code, &seen)| {
                seen.then(|| {
                    (0..self.bins())
                        .map(|k| self.cosine_with(code, k))
                        .collect()
                })
            })
            .collect())
    }
}
