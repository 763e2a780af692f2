//! What the image evidence models share: a square crop per hypothesis around the
//! projection of the object's bounding sphere, the hypothesis rendered into it (fused
//! with the model's per-crop comparison), and the mapping from crop pixels to image
//! pixels.

use std::sync::Mutex;

use glam::{Vec2, Vec3};

use super::{Evidence, EvidenceError};
use crate::dataset::{DepthImage, Frame, RgbImage};
use crate::geometry::{BoxPx, PinholeCamera, Pose};
use crate::mesh::{TriangleMesh, simplify_to_budget};
use crate::render::{CpuRenderer, CropCameras, DepthCrops, RenderedCrop, Renderer};

/// A mesh ready for crop rendering, with reusable per-batch buffers.
pub(crate) struct CropRenderer {
    pub(crate) mesh: TriangleMesh,
    center: Vec3,
    radius_m: f32,
    margin: f32,
    side: u32,
    buffers: Mutex<(Vec<PinholeCamera>, Vec<Option<BoxPx>>)>,
}

impl CropRenderer {
    /// `mesh` simplified to `triangles`, crops of `side` pixels spanning `margin` times
    /// the bounding sphere's projected diameter.
    pub(crate) fn new(mesh: &TriangleMesh, triangles: usize, side: u32, margin: f64) -> Self {
        let mesh = simplify_to_budget(mesh, triangles.max(4));
        let (center, radius_m) = mesh.bounding_sphere();
        Self {
            mesh,
            center,
            radius_m,
            margin: margin as f32,
            side: side.max(1),
            buffers: Mutex::new((Vec::new(), Vec::new())),
        }
    }

    /// Side of the crops, pixels.
    pub(crate) fn side(&self) -> u32 {
        self.side
    }

    /// The crop box of a hypothesis in image coordinates, `None` when its bounding
    /// sphere does not lie in front of the camera or the crop is off the image.
    pub(crate) fn crop_box(&self, camera: &PinholeCamera, hypothesis: &Pose) -> Option<BoxPx> {
        self.sphere_box(camera, hypothesis.transform_point(self.center))
    }

    /// The crop box of the bounding sphere centred at `c` (camera frame, metres), as
    /// [`crop_box`](Self::crop_box) has it.
    pub(crate) fn sphere_box(&self, camera: &PinholeCamera, c: Vec3) -> Option<BoxPx> {
        if c.z <= self.radius_m + 0.01 {
            return None;
        }
        let uv = camera.project(c)?;
        let half = self.margin * camera.fx.max(camera.fy) * self.radius_m / c.z;
        let b = BoxPx::new(uv.x - half, uv.y - half, uv.x + half, uv.y + half);
        b.clipped(camera.width, camera.height).map(|_| b)
    }

    /// The image position of the centre of crop pixel `k` (row-major) of crop `b`.
    #[inline]
    pub(crate) fn pixel_centre(&self, b: &BoxPx, k: usize) -> Vec2 {
        let scale = crop_scale(b, self.side);
        let (col, row) = (k as u32 % self.side, k as u32 / self.side);
        Vec2::new(centre(b.x1, col, scale), centre(b.y1, row, scale))
    }

    /// Renders every hypothesis into its crop and sets `out[i] = compare(box, map, crop)`,
    /// `map` the crop pixels' places in the frame's image (`image_width × image_height`);
    /// hypotheses without a crop get `(0, 0, 1)`: nothing supports or refutes them.
    pub(crate) fn score_each(
        &self,
        camera: &PinholeCamera,
        hypotheses: &[Pose],
        out: &mut [Evidence],
        frame: usize,
        compare: impl Fn(&BoxPx, &mut PixelMap, RenderedCrop<'_>) -> Evidence + Sync,
    ) -> Result<(), EvidenceError> {
        self.map_each(
            camera,
            hypotheses,
            out,
            frame,
            |map, _, b, rendered| match b {
                Some(b) => {
                    map.fill(b, self.side, camera.width, camera.height);
                    compare(b, map, rendered)
                }
                None => Evidence::new(0.0, 0.0, 1.0),
            },
        )
    }

    /// Renders every hypothesis into its crop and sets `out[i] = f(map, i, box, crop)`,
    /// the box `None` (and the crop empty of the object) for hypotheses without a crop;
    /// `map` is a [`PixelMap`] of the worker's own, for `f` to fill and reuse.
    pub(crate) fn map_each<T: Send>(
        &self,
        camera: &PinholeCamera,
        hypotheses: &[Pose],
        out: &mut [T],
        frame: usize,
        f: impl Fn(&mut PixelMap, usize, Option<&BoxPx>, RenderedCrop<'_>) -> T + Sync,
    ) -> Result<(), EvidenceError> {
        // The buffers are taken out of their lock, not held across the parallel work below
        // (a worker that waits for a lock it holds itself would never wake).
        let (mut cameras, mut boxes) = std::mem::take(
            &mut *self
                .buffers
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner),
        );
        let side = self.side;
        boxes.clear();
        boxes.extend(hypotheses.iter().map(|h| self.crop_box(camera, h)));
        cameras.clear();
        cameras.extend(boxes.iter().map(|b| match b {
            Some(b) => camera.crop(b, side, side),
            // A valid camera whose crop is never compared.
            None => PinholeCamera {
                fx: 1.0,
                fy: 1.0,
                cx: 0.0,
                cy: 0.0,
                width: side,
                height: side,
            },
        }));
        // Rendering fused with the comparison: each crop is compared while in cache.
        let rendered = CpuRenderer::new()
            .render_reduce(
                &self.mesh,
                CropCameras::PerHypothesis(&cameras),
                hypotheses,
                out,
                |map: &mut PixelMap, i, rendered| f(map, i, boxes[i].as_ref(), rendered),
            )
            .map_err(|e| EvidenceError::MissingInput {
                frame,
                what: format!("rendering failed: {e}"),
            });
        *self
            .buffers
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = (cameras, boxes);
        rendered
    }

    /// Renders every hypothesis into its crop as [`map_each`](Self::map_each) does, and
    /// compares nothing.
    pub(crate) fn render_only(
        &self,
        camera: &PinholeCamera,
        hypotheses: &[Pose],
        frame: usize,
    ) -> Result<(), EvidenceError> {
        let mut out = vec![0.0f32; hypotheses.len()];
        // One pixel read per crop, so that the rendering cannot be optimised away.
        self.map_each(camera, hypotheses, &mut out, frame, |_, _, _, rendered| {
            std::hint::black_box(rendered.depth_m)
                .first()
                .copied()
                .unwrap_or(0.0)
        })
    }

    /// The centre of the object's bounding sphere (object frame) and its radius, metres.
    pub(crate) fn sphere(&self) -> (Vec3, f32) {
        (self.center, self.radius_m)
    }

    /// One hypothesis' crop box and rendered crop, `None` without a crop.
    pub(crate) fn render_one(
        &self,
        camera: &PinholeCamera,
        hypothesis: &Pose,
        frame: usize,
    ) -> Result<Option<(BoxPx, Vec<f32>)>, EvidenceError> {
        let Some(b) = self.crop_box(camera, hypothesis) else {
            return Ok(None);
        };
        let mut crops = DepthCrops::new();
        CpuRenderer::new()
            .render(
                &self.mesh,
                CropCameras::Shared(&camera.crop(&b, self.side, self.side)),
                std::slice::from_ref(hypothesis),
                &mut crops,
            )
            .map_err(|e| EvidenceError::MissingInput {
                frame,
                what: format!("rendering failed: {e}"),
            })?;
        Ok(Some((b, crops.crop(0).to_vec())))
    }
}

impl std::fmt::Debug for CropRenderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CropRenderer")
            .field("triangles", &self.mesh.triangle_count())
            .field("side", &self.side)
            .finish()
    }
}

/// Where the pixels of one crop fall in the frame's image: the image column of each crop
/// column and the image row of each crop row, and which of them lie on the image. A crop
/// pixel's image pixel is the one its centre ([`CropRenderer::pixel_centre`]) falls in
/// ([`PinholeCamera::pixel_of`]), so the map gives the same pixels, computed once per
/// column and row instead of once per pixel.
/// It also holds the buffers a comparison gathers one crop row's image values into, so
/// that it then runs over contiguous slices.
#[derive(Debug, Default)]
pub(crate) struct PixelMap {
    columns: Vec<u32>,
    rows: Vec<u32>,
    on_columns: std::ops::Range<usize>,
    on_rows: std::ops::Range<usize>,
    depth_m: Vec<f32>,
    cells: Vec<u8>,
}

impl PixelMap {
    /// The map of crop `b` of `side × side` pixels on an image of `width × height`.
    pub(crate) fn fill(&mut self, b: &BoxPx, side: u32, width: u32, height: u32) {
        // As `CropRenderer::pixel_centre`: one scale for both axes.
        let scale = crop_scale(b, side);
        self.on_columns = axis(&mut self.columns, b.x1, scale, side, width);
        self.on_rows = axis(&mut self.rows, b.y1, scale, side, height);
    }

    /// The crop columns that lie on the image (a range: the centres grow with the column).
    pub(crate) fn on_columns(&self) -> std::ops::Range<usize> {
        self.on_columns.clone()
    }

    /// `image_row[c]` for the image column `c` of each crop column in `crop_columns`
    /// (inside [`Self::on_columns`]), in a buffer of the map's.
    pub(crate) fn gather_depth(
        &mut self,
        image_row: &[f32],
        crop_columns: std::ops::Range<usize>,
    ) -> &[f32] {
        gather(
            &self.columns,
            image_row,
            0,
            crop_columns,
            f32::NAN,
            &mut self.depth_m,
        )
    }

    /// As [`Self::gather_depth`], for a row of bytes that starts at image column
    /// `first_column`; `missing` for columns the row does not hold.
    pub(crate) fn gather_cells(
        &mut self,
        row: &[u8],
        first_column: usize,
        crop_columns: std::ops::Range<usize>,
        missing: u8,
    ) -> &[u8] {
        gather(
            &self.columns,
            row,
            first_column,
            crop_columns,
            missing,
            &mut self.cells,
        )
    }

    /// The image pixels the on-image pixels of crop `b` (`side × side`) can fall in, on an
    /// image of `width × height`: columns `x0..=x1` and rows `y0..=y1` as
    /// `[x0, x1, y0, y1]`, a rectangle that holds every pixel [`Self::fill`] maps to
    /// (the first and last crop pixel's, clamped to the image: the mapping grows with the
    /// crop pixel).
    pub(crate) fn bounds(b: &BoxPx, side: u32, width: u32, height: u32) -> [u32; 4] {
        let scale = crop_scale(b, side);
        // As `axis`, at its first and last pixel; the casts saturate.
        let end = |start: f32, k: u32, limit: u32| {
            ((centre(start, k, scale) + 0.5) as u32).min(limit.saturating_sub(1))
        };
        let last = side.saturating_sub(1);
        [
            end(b.x1, 0, width),
            end(b.x1, last, width),
            end(b.y1, 0, height),
            end(b.y1, last, height),
        ]
    }

    /// The image row of crop row `row`, `None` off the image.
    pub(crate) fn row(&self, row: usize) -> Option<usize> {
        self.on_rows.contains(&row).then(|| self.rows[row] as usize)
    }
}

/// Image pixels per crop pixel of crop `b`, `side` pixels a side (both axes: crops are
/// square).
#[inline]
fn crop_scale(b: &BoxPx, side: u32) -> f32 {
    b.width() / side as f32
}

/// The image coordinate of the centre of crop pixel `k` along an axis on which the crop
/// starts at `start`: the one formula `pixel_centre`, `PixelMap::fill` and
/// `PixelMap::bounds` share, so that they map every pixel alike, bit for bit.
#[inline]
fn centre(start: f32, k: u32, scale: f32) -> f32 {
    start + (k as f32 + 0.5) * scale
}

/// `source[columns[k] − first]` for each `k` of `range` in `out` (`missing` where
/// `source` does not hold the column), which is returned.
fn gather<'a, T: Copy>(
    columns: &[u32],
    source: &[T],
    first: usize,
    range: std::ops::Range<usize>,
    missing: T,
    out: &'a mut Vec<T>,
) -> &'a [T] {
    out.clear();
    out.extend(columns[range].iter().map(|&c| {
        (c as usize)
            .checked_sub(first)
            .and_then(|i| source.get(i))
            .copied()
            .unwrap_or(missing)
    }));
    out
}

/// The image coordinate of each of `side` crop pixels along one axis, starting at `start`
/// with `scale` image pixels per crop pixel, on an image `limit` pixels long; returns the
/// range of those on the image.
fn axis(
    out: &mut Vec<u32>,
    start: f32,
    scale: f32,
    side: u32,
    limit: u32,
) -> std::ops::Range<usize> {
    out.clear();
    let (mut first, mut end, mut count) = (usize::MAX, 0, 0);
    for k in 0..side {
        // As `pixel_centre`, then as `PinholeCamera::pixel_of` and the images' bounds.
        let x = centre(start, k, scale);
        let on = x >= -0.5 && x < limit as f32 - 0.5;
        let pixel = (x + 0.5) as u32;
        let on = on && pixel < limit;
        out.push(if on { pixel } else { 0 });
        if on {
            first = first.min(k as usize);
            end = k as usize + 1;
            count += 1;
        }
    }
    if count == 0 {
        return 0..0;
    }
    debug_assert_eq!(count, end - first, "crop pixels on the image form a range");
    first..end
}

/// The frame's colour image, checked against its camera; `model` names who needs it in
/// the error (`the RGB evidence model`).
pub(crate) fn checked_rgb<'a>(
    frame: &'a Frame,
    model: &str,
) -> Result<&'a RgbImage, EvidenceError> {
    let image = frame
        .rgb
        .as_ref()
        .ok_or_else(|| EvidenceError::MissingInput {
            frame: frame.index,
            what: format!("{model} needs a colour image"),
        })?;
    let camera = frame.camera;
    if (image.width, image.height) != (camera.width, camera.height)
        || image.rgb.len() != 3 * image.width as usize * image.height as usize
    {
        return Err(EvidenceError::MissingInput {
            frame: frame.index,
            what: format!(
                "colour image is {}×{} ({} bytes) but the camera is {}×{}",
                image.width,
                image.height,
                image.rgb.len(),
                camera.width,
                camera.height
            ),
        });
    }
    Ok(image)
}

/// The frame's depth image, checked against its camera; `model` names who needs it in
/// the error.
pub(crate) fn checked_depth<'a>(
    frame: &'a Frame,
    model: &str,
) -> Result<&'a DepthImage, EvidenceError> {
    let depth = frame
        .depth
        .as_ref()
        .ok_or_else(|| EvidenceError::MissingInput {
            frame: frame.index,
            what: format!("{model} needs a depth image (this sequence is RGB-only; use an RGB evidence model or --mode rgb)"),
        })?;
    let camera = frame.camera;
    if (depth.width(), depth.height()) != (camera.width, camera.height) {
        return Err(EvidenceError::MissingInput {
            frame: frame.index,
            what: format!(
                "depth image is {}×{} but the camera is {}×{}",
                depth.width(),
                depth.height(),
                camera.width,
                camera.height
            ),
        });
    }
    Ok(depth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pixel_map_gives_each_crop_pixel_the_image_pixel_its_centre_falls_in() {
        let camera = PinholeCamera {
            fx: 300.0,
            fy: 300.0,
            cx: 79.5,
            cy: 59.5,
            width: 160,
            height: 120,
        };
        let crops = CropRenderer::new(
            &crate::mesh::builtin::by_name("mug").expect("built in"),
            100,
            23,
            1.1,
        );
        let mut map = PixelMap::default();
        // Inside, across every edge, past the far edges, and on pixel edges exactly.
        let boxes = [
            BoxPx::new(10.0, 20.0, 50.0, 60.0),
            BoxPx::new(-13.3, -7.1, 20.2, 26.0),
            BoxPx::new(140.7, 100.2, 175.5, 135.0),
            BoxPx::new(-0.5, -0.5, 159.5, 159.5),
            BoxPx::new(-40.0, 110.0, 0.0, 150.0),
            BoxPx::new(159.49, 119.49, 170.0, 130.0),
        ];
        let mut on_image = 0;
        for b in &boxes {
            map.fill(b, 23, 160, 120);
            let [x0, x1, y0, y1] = PixelMap::bounds(b, 23, 160, 120);
            for k in 0..23 * 23 {
                let (col, row) = (k % 23, k / 23);
                let want = camera.pixel_of(crops.pixel_centre(b, k));
                let got = map
                    .row(row)
                    .filter(|_| map.on_columns().contains(&col))
                    .map(|y| (map.columns[col], y as u32));
                assert_eq!(got, want, "box {b:?}, crop pixel ({col}, {row})");
                if let Some((x, y)) = got {
                    assert!((x0..=x1).contains(&x) && (y0..=y1).contains(&y));
                    on_image += 1;
                }
            }
        }
        assert!(on_image > 0 && on_image < boxes.len() * 23 * 23);
    }
}
