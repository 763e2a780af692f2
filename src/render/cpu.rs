//! The CPU z-buffer rasteriser.
//!
//! Per hypothesis: transform the vertices into the camera frame, project them, and for
//! each front-facing triangle (back faces are culled by the winding of their projection,
//! which for points in front of the camera is the sign of the normal against the view
//! ray) walk the pixels of its clipped bounding box with incremental edge functions, keeping the largest interpolated `1/z` (depth is perspective-correct:
//! `1/z` is affine in screen space). Pixel centres are at integers (OpenCV); a pixel is
//! covered when its centre is inside or on an edge. Triangles with a vertex closer than
//! `NEAR_M` to the camera plane are skipped (hypotheses are in front of the camera).
//!
//! Hypotheses are split into blocks rendered in parallel with rayon; each block owns its
//! scratch buffers, so nothing is allocated per hypothesis and the result does not depend
//! on the thread count.

use rayon::prelude::*;

use super::{CropCameras, DepthCrops, RenderError, Renderer, prepare_batch, validate_batch};
use crate::geometry::{PinholeCamera, Pose};
use crate::mesh::TriangleMesh;

/// Closest depth at which triangles are drawn, metres.
pub const NEAR_M: f32 = 0.01;

/// The default, deterministic CPU renderer.
#[derive(Debug, Clone, Default)]
pub struct CpuRenderer;

impl CpuRenderer {
    /// A renderer using rayon's global thread pool.
    pub fn new() -> Self {
        Self
    }
}

#[derive(Default)]
struct Scratch {
    /// Per vertex: pixel u, pixel v, 1/z.
    screen: Vec<[f32; 3]>,
    inv_z: Vec<f32>,
}

impl Renderer for CpuRenderer {
    fn name(&self) -> &str {
        "cpu"
    }

    fn render(
        &mut self,
        mesh: &TriangleMesh,
        cameras: CropCameras<'_>,
        camera_from_object: &[Pose],
        out: &mut DepthCrops,
    ) -> Result<(), RenderError> {
        let n = camera_from_object.len();
        let (width, height) = prepare_batch(&cameras, camera_from_object, out)?;
        let pixels = width as usize * height as usize;
        if n == 0 || pixels == 0 {
            return Ok(());
        }
        let threads = rayon::current_num_threads().max(1);
        let block = n.div_ceil(threads * 4).max(1);
        out.depth_m_mut()
            .par_chunks_mut(block * pixels)
            .enumerate()
            .for_each(|(b, chunk)| {
                let mut scratch = Scratch::default();
                for (k, crop) in chunk.chunks_mut(pixels).enumerate() {
                    let i = b * block + k;
                    render_one(
                        mesh,
                        cameras.get(i),
                        &camera_from_object[i],
                        &mut scratch,
                        crop,
                    );
                }
            });
        Ok(())
    }
}

impl CpuRenderer {
    /// Renders each hypothesis and hands its depth crop (metres, row-major, `0` where the
    /// object is absent) to `reduce` while it is still in cache, storing what `reduce`
    /// returns in `out[i]`: rendering fused with whatever consumes the crop (the depth
    /// evidence model's comparison), without a batch of crops in memory. Parallel across
    /// hypotheses; each result depends only on its hypothesis.
    pub fn render_reduce<T: Send>(
        &self,
        mesh: &TriangleMesh,
        cameras: CropCameras<'_>,
        camera_from_object: &[Pose],
        out: &mut [T],
        reduce: impl Fn(usize, &[f32]) -> T + Sync,
    ) -> Result<(), RenderError> {
        let (width, height) = validate_batch(&cameras, camera_from_object)?;
        if out.len() != camera_from_object.len() {
            return Err(RenderError::BatchSize {
                hypotheses: camera_from_object.len(),
                outputs: out.len(),
            });
        }
        let pixels = width as usize * height as usize;
        let threads = rayon::current_num_threads().max(1);
        let block = camera_from_object.len().div_ceil(threads * 4).max(1);
        out.par_chunks_mut(block)
            .enumerate()
            .for_each(|(b, chunk)| {
                let mut scratch = Scratch::default();
                let mut crop = vec![0.0f32; pixels];
                for (k, slot) in chunk.iter_mut().enumerate() {
                    let i = b * block + k;
                    render_one(
                        mesh,
                        cameras.get(i),
                        &camera_from_object[i],
                        &mut scratch,
                        &mut crop,
                    );
                    *slot = reduce(i, &crop);
                }
            });
        Ok(())
    }
}

/// `⌈x⌉` as an integer for `x` in a modest range, without a libm call on baseline x86-64.
#[inline(always)]
fn ceil_i32(x: f32) -> i32 {
    let i = x as i32;
    // Without a branch: which way a vertex falls between pixel centres is unpredictable.
    i + i32::from((i as f32) < x)
}

/// `⌊x⌋` as an integer for `x` in a modest range.
#[inline(always)]
fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    i - i32::from((i as f32) > x)
}

/// Renders one hypothesis into `depth_m` (`width × height` of `camera`).
fn render_one(
    mesh: &TriangleMesh,
    camera: &PinholeCamera,
    camera_from_object: &Pose,
    scratch: &mut Scratch,
    depth_m: &mut [f32],
) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    scratch.screen.clear();
    let rotation = glam::Mat3::from_quat(camera_from_object.rotation);
    let t = camera_from_object.translation;
    // Screen position and 1/z per vertex; 1/z = 0 marks a vertex too close to draw.
    scratch.screen.extend(mesh.positions.iter().map(|&p| {
        let q = rotation * p + t;
        let inv_z = if q.z > NEAR_M { 1.0 / q.z } else { 0.0 };
        [
            camera.fx * q.x * inv_z + camera.cx,
            camera.fy * q.y * inv_z + camera.cy,
            inv_z,
        ]
    }));
    scratch.inv_z.clear();
    scratch.inv_z.resize(w * h, 0.0);
    let buffer = &mut scratch.inv_z;
    let screen = &scratch.screen;
    // With positive focal lengths a triangle faces the camera exactly when its projection
    // winds clockwise in pixel coordinates (y down): negative signed area. For points in
    // front of the camera this equals the 3D test n · p < 0.
    let facing = if camera.fx * camera.fy > 0.0 {
        -1.0f32
    } else {
        1.0
    };
    let (max_x, max_y) = (w as i32 - 1, h as i32 - 1);
    for tri in &mesh.triangles {
        let a = screen[tri[0] as usize];
        let b = screen[tri[1] as usize];
        let c = screen[tri[2] as usize];
        if a[2] == 0.0 || b[2] == 0.0 || c[2] == 0.0 {
            continue;
        }
        let area = ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])) * facing;
        // Back-facing, degenerate or not finite (NaN fails the comparison).
        if !(area > 0.0 && area < f32::INFINITY) {
            continue;
        }
        // Pixels whose centres (x, y) can lie in the triangle.
        let x0 = ceil_i32(a[0].min(b[0]).min(c[0])).max(0);
        let x1 = floor_i32(a[0].max(b[0]).max(c[0])).min(max_x);
        if x0 > x1 {
            continue;
        }
        let y0 = ceil_i32(a[1].min(b[1]).min(c[1])).max(0);
        let y1 = floor_i32(a[1].max(b[1]).max(c[1])).min(max_y);
        if y0 > y1 {
            continue;
        }
        // Edge functions, signed so that the inside is non-negative:
        // e(x, y) = ((q.u − p.u)(y − p.v) − (q.v − p.v)(x − p.u)) · facing.
        let (px, py) = (x0 as f32, y0 as f32);
        let edge = |p: [f32; 3], q: [f32; 3]| {
            let dx = -(q[1] - p[1]) * facing;
            let dy = (q[0] - p[0]) * facing;
            (dx, dy, dx * (px - p[0]) + dy * (py - p[1]))
        };
        let (dx0, dy0, mut row0) = edge(b, c);
        let (dx1, dy1, mut row1) = edge(c, a);
        let (dx2, dy2, mut row2) = edge(a, b);
        // 1/z is affine in the edge values: l_i = e_i / area.
        let inv_area = 1.0 / area;
        let (za, zb, zc) = (a[2] * inv_area, b[2] * inv_area, c[2] * inv_area);
        let (x0, x1) = (x0 as usize, x1 as usize);
        for y in y0 as usize..=y1 as usize {
            let row = &mut buffer[y * w + x0..=y * w + x1];
            let (mut e0, mut e1, mut e2) = (row0, row1, row2);
            for cell in row {
                // Without branches: whether a pixel is covered is close to a coin toss
                // for the small triangles of a detailed mesh, and a mispredicted branch
                // costs more than computing 1/z for nothing.
                let inside = (e0 >= 0.0) & (e1 >= 0.0) & (e2 >= 0.0);
                let inv_z = e0 * za + e1 * zb + e2 * zc;
                let current = *cell;
                *cell = if inside & (inv_z > current) {
                    inv_z
                } else {
                    current
                };
                e0 += dx0;
                e1 += dx1;
                e2 += dx2;
            }
            row0 += dy0;
            row1 += dy1;
            row2 += dy2;
        }
    }
    // Depth from 1/z. Written as a select over a plain slice loop so that it compiles to
    // packed divisions; the division of empty pixels by 1 is discarded.
    for (d, &iz) in depth_m.iter_mut().zip(buffer.iter()) {
        let inv = 1.0 / if iz > 0.0 { iz } else { 1.0 };
        *d = if iz > 0.0 { inv } else { 0.0 };
    }
}
