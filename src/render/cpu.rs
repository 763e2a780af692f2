//! The CPU z-buffer rasteriser.
//!
//! Per hypothesis, the triangles are set up [`CHUNK`] at a time, in straight-line code
//! over one array per quantity so that it runs many triangles per instruction: each corner
//! is moved into the camera frame and projected, back faces are culled by the winding of
//! the projection (for points in front of the camera, the sign of the normal against the
//! view ray), and each triangle gets its clipped pixel bounds, its three edge functions and
//! its `1/z` plane (depth is perspective-correct: `1/z` is affine on screen). Then the
//! triangles with pixels to draw are listed by size and drawn, keeping the largest `1/z`:
//! most triangles of a detailed mesh cover a pixel or two, and are drawn as a block of
//! 8 × 2 pixels tested at once against the edge functions and the bounds; larger ones row
//! by row. Pixel centres are at integers (OpenCV); a pixel is covered when its centre is
//! inside or on an edge. Triangles with a vertex closer than [`NEAR_M`] to the camera
//! plane are skipped (hypotheses are in front of the camera).
//!
//! The same code is compiled for the target's baseline and, on x86-64, for AVX2 and
//! AVX-512, picked at run time from what the CPU has. They give the same depth bit for
//! bit: the same IEEE operations in the same order (Rust never fuses a multiply and an
//! add by itself), only more of them per instruction.
//!
//! Hypotheses are split into blocks rendered in parallel with rayon; each block owns its
//! scratch buffers, so nothing is allocated per hypothesis and the result does not depend
//! on the thread count. A crop is cleared only where the previous render of that slot
//! drew (see `DepthCrops`' support rectangles).

use rayon::prelude::*;

use super::{
    CropCameras, DepthCrops, NO_SUPPORT, RenderError, Renderer, prepare_batch, validate_batch,
};
use crate::geometry::{PinholeCamera, Pose};
use crate::mesh::TriangleMesh;
use crate::simd::Isa;

/// Closest depth at which triangles are drawn, metres.
pub const NEAR_M: f32 = 0.01;

/// The default, deterministic CPU renderer.
#[derive(Debug, Clone)]
pub struct CpuRenderer {
    isa: Isa,
}

impl Default for CpuRenderer {
    fn default() -> Self {
        Self::new()
    }
}

impl CpuRenderer {
    /// A renderer using rayon's global thread pool and the widest vector instructions
    /// this CPU has.
    pub fn new() -> Self {
        Self { isa: Isa::detect() }
    }

    /// A renderer that uses only the instructions every CPU of the target has (on x86-64,
    /// SSE2). It gives the same depth as [`CpuRenderer::new`], bit for bit, more slowly;
    /// it is there to check exactly that.
    pub fn baseline() -> Self {
        Self { isa: Isa::Baseline }
    }

    /// The instruction set in use: `baseline`, `avx2` or `avx512`.
    pub fn instructions(&self) -> &'static str {
        self.isa.name()
    }

    /// One renderer per instruction set this CPU has, widest first (the last is
    /// [`CpuRenderer::baseline`]): all give the same depth bit for bit.
    pub fn every_instruction_set() -> Vec<Self> {
        Isa::supported()
            .into_iter()
            .map(|isa| Self { isa })
            .collect()
    }
}

/// Triangles are set up this many at a time, into arrays that stay in the L1 cache.
const CHUNK: usize = 256;

/// A mesh's triangle corners in the object frame, [`CHUNK`] triangles at a time with one
/// array per coordinate (`a.x`, `a.y`, `a.z`, `b.x`, …), so that the per-triangle set-up
/// runs over plain arrays of a fixed length and vectorises. The last chunk is padded with
/// NaN corners, as is a corner whose index is out of range: NaN culls its triangle.
struct Corners {
    chunks: Vec<[[f32; CHUNK]; 9]>,
    /// Per group of [`GROUP`] consecutive triangles, chunk by chunk: its normal cone and
    /// bounding sphere, where the group has one.
    cones: Vec<Option<Cone>>,
}

/// Triangles are culled as a whole this many at a time, where they all face away.
const GROUP: usize = 16;

/// The directions of a group of triangles' normals (all within `spread` of `axis`) and
/// a sphere holding its corners, in the object frame. A detailed mesh whose consecutive
/// triangles are neighbours (as subdivision makes them) has narrow cones, and about half
/// of its groups face away from any viewpoint.
#[derive(Debug, Clone, Copy)]
struct Cone {
    axis: glam::Vec3,
    cos_spread: f32,
    sin_spread: f32,
    centre: glam::Vec3,
    radius: f32,
}

impl Cone {
    /// The cone of at most [`GROUP`] triangles given by their corners, if they have one
    /// narrower than a half-space (finite corners, non-degenerate triangles).
    fn of(corners: &[[glam::Vec3; 3]]) -> Option<Self> {
        let mut normals = [glam::Vec3::ZERO; GROUP];
        for (n, [a, b, c]) in normals.iter_mut().zip(corners) {
            // Counter-clockwise seen from outside: this normal points out.
            *n = (*b - *a).cross(*c - *a).try_normalize()?;
        }
        let normals = &normals[..corners.len().min(GROUP)];
        let axis = normals.iter().sum::<glam::Vec3>().try_normalize()?;
        let cos_spread = normals
            .iter()
            .map(|n| n.dot(axis))
            .fold(f32::INFINITY, f32::min);
        // Not NaN, and narrower than a half-space.
        if cos_spread.is_nan() || cos_spread <= 0.0 {
            return None;
        }
        let points = corners.iter().flatten();
        let centre = points.clone().sum::<glam::Vec3>() / (3 * corners.len()) as f32;
        let radius = points.map(|p| p.distance(centre)).fold(0.0, f32::max);
        let cone = Self {
            axis,
            cos_spread,
            sin_spread: (1.0 - cos_spread * cos_spread).max(0.0).sqrt(),
            centre,
            radius,
        };
        cone.radius.is_finite().then_some(cone)
    }

    /// Whether every triangle of the group faces away from a camera at `camera` (object
    /// frame): `n · (camera − p) < 0` for all its normals `n` and corners `p`. With `v`
    /// from the centre to the camera, that holds when the angle between `v` and the axis
    /// is at least 90° plus the spread plus the angle the sphere subtends, `asin(r/|v|)`;
    /// a margin keeps it on the safe side of rounding.
    fn faces_away(&self, camera: glam::Vec3) -> bool {
        let v = camera - self.centre;
        let d = v.length();
        // Outside the sphere (and not NaN).
        if d.is_nan() || d <= self.radius * 1.01 {
            return false;
        }
        let sin_b = self.radius / d;
        let cos_b = (1.0 - sin_b * sin_b).sqrt();
        // The spread and the sphere together must stay within 90°.
        if self.cos_spread * cos_b - self.sin_spread * sin_b <= 0.0 {
            return false;
        }
        let cos_angle = self.axis.dot(v) / d;
        cos_angle < -(self.sin_spread * cos_b + self.cos_spread * sin_b) - 1e-3
    }
}

impl Corners {
    fn new(mesh: &TriangleMesh) -> Self {
        let mut chunks = Vec::with_capacity(mesh.triangles.len().div_ceil(CHUNK));
        let mut cones = Vec::with_capacity(chunks.capacity() * (CHUNK / GROUP));
        for triangles in mesh.triangles.chunks(CHUNK) {
            let mut chunk = [[f32::NAN; CHUNK]; 9];
            for (i, triangle) in triangles.iter().enumerate() {
                for (corner, &index) in triangle.iter().enumerate() {
                    let p = mesh
                        .positions
                        .get(index as usize)
                        .copied()
                        .unwrap_or(glam::Vec3::NAN);
                    chunk[3 * corner][i] = p.x;
                    chunk[3 * corner + 1][i] = p.y;
                    chunk[3 * corner + 2][i] = p.z;
                }
            }
            for (g, group) in triangles.chunks(GROUP).enumerate() {
                let mut corners = [[glam::Vec3::ZERO; 3]; GROUP];
                for (k, triangle) in corners.iter_mut().enumerate().take(group.len()) {
                    let i = g * GROUP + k;
                    *triangle = [0, 1, 2].map(|c| {
                        glam::Vec3::new(chunk[3 * c][i], chunk[3 * c + 1][i], chunk[3 * c + 2][i])
                    });
                }
                cones.push(Cone::of(&corners[..group.len()]));
            }
            // The padding of the last chunk: NaN triangles, culled by the set-up.
            cones.resize(chunks.len() * (CHUNK / GROUP) + CHUNK / GROUP, None);
            chunks.push(chunk);
        }
        Self { chunks, cones }
    }
}

/// The set-up of [`CHUNK`] triangles, one array per quantity.
struct Setup {
    /// How the triangle is drawn: not at all (0), as one block of 8 × 2 pixels (1), as up
    /// to four such blocks (2), row by row (3).
    drawn: [u32; CHUNK],
    /// The pixels whose centres can lie in it: first and last column, first and last row.
    bounds: [[i32; CHUNK]; 4],
    /// The pixel at which `edges` and `plane` are given: the top-left of the block it is
    /// drawn in.
    origin: [[i32; CHUNK]; 2],
    /// Per edge: the edge function's steps along x and y and its value at `origin`.
    edges: [[f32; CHUNK]; 9],
    /// `1/z` at `origin` and its steps along x and y.
    plane: [[f32; CHUNK]; 3],
    /// For a small triangle: which of the first 8 columns × 4 rows of its block are in
    /// its bounds, a bit each, row-major.
    lanes: [u32; CHUNK],
}

impl Default for Setup {
    fn default() -> Self {
        Self {
            drawn: [0; CHUNK],
            bounds: [[0; CHUNK]; 4],
            origin: [[0; CHUNK]; 2],
            edges: [[0.0; CHUNK]; 9],
            plane: [[0.0; CHUNK]; 3],
            lanes: [0; CHUNK],
        }
    }
}

#[derive(Default)]
struct Scratch {
    setup: Box<Setup>,
    /// The 1/z buffer, all zeros between hypotheses: `stride × (height + 3)`, so that a
    /// small triangle's block of 8 columns from a multiple of 4 and 4 rows from its first
    /// row always lies inside it.
    inv_z: Vec<f32>,
    /// Cells from one row of `inv_z` to the next.
    stride: usize,
}

impl Scratch {
    /// Makes the 1/z buffer right for a `width × height` crop and all zeros (it is kept
    /// zeroed after each hypothesis, so this only clears when the size changes).
    fn prepare(&mut self, width: usize, height: usize) {
        let stride = (width.max(1) - 1) / 8 * 8 + 16;
        let cells = stride * (height + 3);
        if self.inv_z.len() != cells || self.stride != stride {
            self.inv_z.clear();
            self.inv_z.resize(cells, 0.0);
            self.stride = stride;
        }
    }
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
        let corners = Corners::new(mesh);
        let threads = rayon::current_num_threads().max(1);
        let block = n.div_ceil(threads * 4).max(1);
        let (depth_m, support) = out.depth_m_and_support_mut();
        depth_m
            .par_chunks_mut(block * pixels)
            .zip(support.par_chunks_mut(block))
            .enumerate()
            .for_each(|(b, (chunk, support))| {
                let mut scratch = Scratch::default();
                for (k, (crop, support)) in chunk.chunks_mut(pixels).zip(support).enumerate() {
                    let i = b * block + k;
                    render_one(
                        self.isa,
                        &corners,
                        cameras.get(i),
                        &camera_from_object[i],
                        &mut scratch,
                        Crop {
                            depth_m: crop,
                            support,
                        },
                    );
                }
            });
        Ok(())
    }
}

impl CpuRenderer {
    /// Renders each hypothesis and hands its depth crop (metres, row-major, `0` where the
    /// object is absent) with the rectangle it was drawn in to `reduce` while it is still
    /// in cache, storing what `reduce` returns in `out[i]`: rendering fused with whatever
    /// consumes the crop (the evidence models' comparisons), without a batch of crops in
    /// memory. Parallel across hypotheses; each result depends only on its hypothesis.
    /// `reduce` also gets a state of its own per worker (`S::default()` once per block of
    /// hypotheses), for buffers it reuses from crop to crop.
    pub fn render_reduce<S: Default, T: Send>(
        &self,
        mesh: &TriangleMesh,
        cameras: CropCameras<'_>,
        camera_from_object: &[Pose],
        out: &mut [T],
        reduce: impl Fn(&mut S, usize, RenderedCrop<'_>) -> T + Sync,
    ) -> Result<(), RenderError> {
        let (width, height) = validate_batch(&cameras, camera_from_object)?;
        if out.len() != camera_from_object.len() {
            return Err(RenderError::BatchSize {
                hypotheses: camera_from_object.len(),
                outputs: out.len(),
            });
        }
        let pixels = width as usize * height as usize;
        let corners = Corners::new(mesh);
        let threads = rayon::current_num_threads().max(1);
        let block = camera_from_object.len().div_ceil(threads * 4).max(1);
        out.par_chunks_mut(block)
            .enumerate()
            .for_each(|(b, chunk)| {
                let mut scratch = Scratch::default();
                let mut state = S::default();
                let mut crop = vec![0.0f32; pixels];
                let mut support = NO_SUPPORT;
                for (k, slot) in chunk.iter_mut().enumerate() {
                    let i = b * block + k;
                    render_one(
                        self.isa,
                        &corners,
                        cameras.get(i),
                        &camera_from_object[i],
                        &mut scratch,
                        Crop {
                            depth_m: &mut crop,
                            support: &mut support,
                        },
                    );
                    let [x0, x1, y0, y1] = support;
                    let drawn = (x0 <= x1 && y0 <= y1).then_some(PixelRect {
                        x0: x0 as usize,
                        x1: x1 as usize,
                        y0: y0 as usize,
                        y1: y1 as usize,
                    });
                    *slot = reduce(
                        &mut state,
                        i,
                        RenderedCrop {
                            depth_m: &crop,
                            width: width as usize,
                            drawn,
                        },
                    );
                }
            });
        Ok(())
    }
}

/// One rendered crop, as [`CpuRenderer::render_reduce`] hands it over.
#[derive(Debug, Clone, Copy)]
pub struct RenderedCrop<'a> {
    /// The depths, metres, row-major, `0.0` where the object is absent.
    pub depth_m: &'a [f32],
    /// The crop's width, pixels.
    pub width: usize,
    /// The rectangle outside of which every depth is `0.0`; `None` when the hypothesis
    /// drew no pixel.
    pub drawn: Option<PixelRect>,
}

/// A rectangle of pixels, its bounds included: columns `x0..=x1`, rows `y0..=y1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub x0: usize,
    /// Last column.
    pub x1: usize,
    /// First row.
    pub y0: usize,
    /// Last row.
    pub y1: usize,
}

/// `1.5 · 2²³`: adding it to a number under `2²²` in magnitude rounds that number to an
/// integer, which then sits in the low bits of the sum's mantissa.
const ROUNDING: f32 = 12_582_912.0;

/// `x` rounded to the nearest integer, for `|x| < 2²²`, with float additions only (no
/// rounding instruction on baseline x86-64, and no libm call), so that it vectorises.
#[inline(always)]
fn round_f(x: f32) -> f32 {
    (x + ROUNDING) - ROUNDING
}

/// An integer-valued `x` with `|x| < 2²²` as an `i32`, by its bits rather than by a
/// conversion (Rust's saturating `as` does not vectorise on x86-64).
#[inline(always)]
fn to_i32(x: f32) -> i32 {
    (x + ROUNDING).to_bits() as i32 - ROUNDING.to_bits() as i32
}

/// `⌈x⌉` as an integer for `|x| < 2²²`. Without a branch: which way a vertex falls
/// between pixel centres is unpredictable.
#[inline(always)]
fn ceil_i32(x: f32) -> i32 {
    let r = round_f(x);
    to_i32(if r < x { r + 1.0 } else { r })
}

/// `x` clamped to `[-1, limit]`, NaN to `-1`, with plain comparisons (no NaN handling
/// beyond that, which `f32::clamp` would add).
#[inline(always)]
fn clamp_to(x: f32, limit: f32) -> f32 {
    let x = if x > -1.0 { x } else { -1.0 };
    if x < limit { x } else { limit }
}

/// The smaller of two numbers with one comparison (for numbers that are not NaN, or where
/// a NaN result is discarded), which vectorises to one instruction.
#[inline(always)]
fn min_f(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

/// The larger of two numbers, as [`min_f`].
#[inline(always)]
fn max_f(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// `⌊x⌋` as an integer for `|x| < 2²²`.
#[inline(always)]
fn floor_i32(x: f32) -> i32 {
    let r = round_f(x);
    to_i32(if r > x { r - 1.0 } else { r })
}

/// What the set-up of a hypothesis needs: the pose, the camera and the crop.
#[derive(Clone, Copy)]
struct View {
    /// `camera_from_object`'s rotation, row-major, and translation.
    rotation: [f32; 9],
    translation: [f32; 3],
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    /// `-1` where a triangle facing the camera winds clockwise on screen, else `1`.
    facing: f32,
    width: i32,
    height: i32,
}

impl View {
    /// Pixel `u`, `v` and `1/z` of an object-frame point; `u` is NaN for a point closer
    /// than [`NEAR_M`] (or not finite), which makes its triangle fail the area test.
    #[inline(always)]
    fn project(&self, x: f32, y: f32, z: f32) -> (f32, f32, f32) {
        let r = &self.rotation;
        let t = &self.translation;
        let qx = r[0] * x + r[1] * y + r[2] * z + t[0];
        let qy = r[3] * x + r[4] * y + r[5] * z + t[1];
        let qz = r[6] * x + r[7] * y + r[8] * z + t[2];
        let inv_z = 1.0 / qz;
        let u = self.fx * qx * inv_z + self.cx;
        let v = self.fy * qy * inv_z + self.cy;
        let u = if qz > NEAR_M { u } else { f32::NAN };
        (u, v, inv_z)
    }
}

/// Sets up a chunk of triangles: projection, culling, pixel bounds, edge functions and
/// the `1/z` plane. Straight-line code over arrays of a fixed length, so that it runs
/// several triangles per instruction.
#[inline(always)]
fn set_up(
    view: &View,
    c: &[[f32; CHUNK]; 9],
    away: &[bool; CHUNK / GROUP],
    setup: &mut Setup,
    dirty: &mut [i32; 4],
) {
    let (width_f, height_f) = (view.width as f32, view.height as f32);
    let (max_x, max_y) = (view.width - 1, view.height - 1);
    let facing = view.facing;
    let Setup {
        drawn,
        bounds,
        origin,
        edges,
        plane,
        lanes,
    } = setup;
    let [x0s, x1s, y0s, y1s] = bounds;
    let [xss, yss] = origin;
    for (g, &away) in away.iter().enumerate() {
        let group = g * GROUP..(g + 1) * GROUP;
        if away {
            drawn[group].fill(0);
            continue;
        }
        for i in group {
            let (au, av, az) = view.project(c[0][i], c[1][i], c[2][i]);
            let (bu, bv, bz) = view.project(c[3][i], c[4][i], c[5][i]);
            let (cu, cv, cz) = view.project(c[6][i], c[7][i], c[8][i]);
            let area = ((bu - au) * (cv - av) - (bv - av) * (cu - au)) * facing;
            // Facing the camera, not degenerate, not too close and finite (NaN fails both).
            let front = (area > 0.0) & (area < f32::INFINITY);
            // Pixels whose centres (x, y) can lie in the triangle. The extremes are clamped to
            // [-1, size] first, which leaves the clipped bounds as they were and keeps the
            // conversions in range.
            let min_u = clamp_to(min_f(min_f(au, bu), cu), width_f);
            let max_u = clamp_to(max_f(max_f(au, bu), cu), width_f);
            let min_v = clamp_to(min_f(min_f(av, bv), cv), height_f);
            let max_v = clamp_to(max_f(max_f(av, bv), cv), height_f);
            let x0 = ceil_i32(min_u).max(0);
            let x1 = floor_i32(max_u).min(max_x);
            let y0 = ceil_i32(min_v).max(0);
            let y1 = floor_i32(max_v).min(max_y);
            let visible = front & (x0 <= x1) & (y0 <= y1);
            x0s[i] = x0;
            x1s[i] = x1;
            y0s[i] = y0;
            y1s[i] = y1;
            // A small triangle is drawn in a block of 8 columns from a multiple of 4, which
            // holds its at most 4 columns, and 2 or 4 rows from its first row; a large one row
            // by row from its first pixel. Blocks at the same place in the same buffer are
            // read and written whole, which the CPU forwards from store to load; blocks
            // overlapping at other offsets would stall it.
            let small = (x1 - x0 < 4) & (y1 - y0 < 4);
            let xs = if small { x0 & !7 } else { x0 };
            // How it is drawn: 0 not at all, 1 one block of 8 × 2, 2 up to four of them, 3 row
            // by row.
            let one_block = small & (y1 - y0 < 2) & (x1 < xs + 8);
            // Which pixels of the block's first 8 columns are in the bounds.
            lanes[i] = block_lanes(x0 - xs, x1 - xs, y1 - y0);
            drawn[i] = if !visible {
                0
            } else if one_block {
                1
            } else if small {
                2
            } else {
                3
            };
            let ys = y0;
            xss[i] = xs;
            yss[i] = ys;
            let (fx, fy) = (xs as f32, ys as f32);
            // Edge functions, signed so that the inside is non-negative:
            // e(x, y) = ((q.u − p.u)(y − p.v) − (q.v − p.v)(x − p.u)) · facing.
            let d0x = -(cv - bv) * facing;
            let d0y = (cu - bu) * facing;
            let d1x = -(av - cv) * facing;
            let d1y = (au - cu) * facing;
            let d2x = -(bv - av) * facing;
            let d2y = (bu - au) * facing;
            let e0 = d0x * (fx - bu) + d0y * (fy - bv);
            let e1 = d1x * (fx - cu) + d1y * (fy - cv);
            let e2 = d2x * (fx - au) + d2y * (fy - av);
            // 1/z is affine on screen: Σ e_i z_i / area.
            let inv_area = 1.0 / area;
            let (za, zb, zc) = (az * inv_area, bz * inv_area, cz * inv_area);
            edges[0][i] = d0x;
            edges[1][i] = d0y;
            edges[2][i] = e0;
            edges[3][i] = d1x;
            edges[4][i] = d1y;
            edges[5][i] = e1;
            edges[6][i] = d2x;
            edges[7][i] = d2y;
            edges[8][i] = e2;
            plane[0][i] = e0 * za + e1 * zb + e2 * zc;
            plane[1][i] = d0x * za + d1x * zb + d2x * zc;
            plane[2][i] = d0y * za + d1y * zb + d2y * zc;
        }
    }
    // The pixels written, as an inclusive rectangle.
    for i in 0..CHUNK {
        let visible = drawn[i] != 0;
        dirty[0] = dirty[0].min(if visible { x0s[i] } else { i32::MAX });
        dirty[1] = dirty[1].max(if visible { x1s[i] } else { -1 });
        dirty[2] = dirty[2].min(if visible { y0s[i] } else { i32::MAX });
        dirty[3] = dirty[3].max(if visible { y1s[i] } else { -1 });
    }
}

impl Setup {
    /// Triangle `i`'s bounds: first and last column, first and last row.
    #[inline(always)]
    fn bounds(&self, i: usize) -> [i32; 4] {
        [
            self.bounds[0][i],
            self.bounds[1][i],
            self.bounds[2][i],
            self.bounds[3][i],
        ]
    }
}

/// Which pixels of a window of 8 columns × 4 rows are in a triangle's bounds, a bit each,
/// row-major: columns `first..=last` of rows `0..=rows` (each clamped into the window).
#[inline(always)]
fn block_lanes(first: i32, last: i32, rows: i32) -> u32 {
    let (first, last) = (first.clamp(0, 7) as u32, last.clamp(0, 7) as u32);
    let row = 2u32.wrapping_shl(last).wrapping_sub(1) & !1u32.wrapping_shl(first).wrapping_sub(1);
    let rows = 0x0101_0101
        & 2u32
            .wrapping_shl(8 * rows.clamp(0, 3) as u32)
            .wrapping_sub(1);
    (row & 0xff) * rows
}

/// Draws rows `first_row` and `first_row + 1` (0 or 2) of the 8 columns from
/// `first_column` (0 or 8) of a small triangle's block, all at once, keeping the largest
/// `1/z`: the pixels are masked by `lanes` (see [`block_lanes`]), so every one is tested
/// the same way, without branches.
#[inline(always)]
fn draw_block(
    buffer: &mut [f32],
    stride: usize,
    setup: &Setup,
    i: usize,
    [first_column, first_row]: [usize; 2],
    lanes: u32,
) {
    const COLUMN: [f32; 16] = [
        0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0,
    ];
    const ROW: [f32; 16] = [
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
    ];
    let (xs, ys) = (setup.origin[0][i], setup.origin[1][i]);
    let e = |k: usize| setup.edges[k][i];
    let (z_origin, z_dx, z_dy) = (setup.plane[0][i], setup.plane[1][i], setup.plane[2][i]);
    let lanes = lanes >> (8 * first_row);
    let start = (ys as usize + first_row) * stride + xs as usize + first_column;
    let next = start + stride;
    let mut current = [0.0f32; 16];
    current[..8].copy_from_slice(&buffer[start..start + 8]);
    current[8..].copy_from_slice(&buffer[next..next + 8]);
    let mut drawn = [0.0f32; 16];
    let (column_offset, row_offset) = (first_column as f32, first_row as f32);
    for k in 0..16 {
        let (dx, dy) = (COLUMN[k] + column_offset, ROW[k] + row_offset);
        let e0 = e(2) + dx * e(0) + dy * e(1);
        let e1 = e(5) + dx * e(3) + dy * e(4);
        let e2 = e(8) + dx * e(6) + dy * e(7);
        let inv_z = z_origin + dx * z_dx + dy * z_dy;
        let inside = (e0 >= 0.0) & (e1 >= 0.0) & (e2 >= 0.0) & ((lanes >> k) & 1 != 0);
        drawn[k] = if inside & (inv_z > current[k]) {
            inv_z
        } else {
            current[k]
        };
    }
    buffer[start..start + 8].copy_from_slice(&drawn[..8]);
    buffer[next..next + 8].copy_from_slice(&drawn[8..]);
}

/// Draws a triangle of any size row by row from its origin (its first pixel), with
/// incremental edge functions, keeping the largest `1/z`.
fn draw_rows(buffer: &mut [f32], stride: usize, setup: &Setup, i: usize) {
    let [x0, x1, y0, y1] = setup.bounds(i);
    let e: [f32; 9] = std::array::from_fn(|k| setup.edges[k][i]);
    let plane = [setup.plane[0][i], setup.plane[1][i], setup.plane[2][i]];
    let [mut row0, mut row1, mut row2, mut row_z] = [e[2], e[5], e[8], plane[0]];
    let (x0, x1) = (x0 as usize, x1 as usize);
    for y in y0 as usize..=y1 as usize {
        let row = &mut buffer[y * stride + x0..=y * stride + x1];
        let (mut e0, mut e1, mut e2, mut inv_z) = (row0, row1, row2, row_z);
        for cell in row {
            // Without branches: whether a pixel is covered is close to a coin toss for
            // the small triangles of a detailed mesh, and a mispredicted branch costs more
            // than computing 1/z for nothing.
            let inside = (e0 >= 0.0) & (e1 >= 0.0) & (e2 >= 0.0);
            let current = *cell;
            *cell = if inside & (inv_z > current) {
                inv_z
            } else {
                current
            };
            e0 += e[0];
            e1 += e[3];
            e2 += e[6];
            inv_z += plane[1];
        }
        row0 += e[1];
        row1 += e[4];
        row2 += e[7];
        row_z += plane[2];
    }
}

/// Zeroes the pixels of the `w × h` crop `depth_m` that are in the rectangle `old` but
/// not in `new` (both inclusive: first and last column, first and last row, and empty
/// where the first is past the last).
fn clear_outside(depth_m: &mut [f32], w: usize, h: usize, old: [i32; 4], new: [i32; 4]) {
    let clip = |r: [i32; 4]| {
        [
            r[0].max(0),
            r[1].min(w as i32 - 1),
            r[2].max(0),
            r[3].min(h as i32 - 1),
        ]
    };
    let [ox0, ox1, oy0, oy1] = clip(old);
    let [nx0, nx1, ny0, ny1] = clip(new);
    if ox0 > ox1 || oy0 > oy1 {
        return;
    }
    let new_empty = nx0 > nx1 || ny0 > ny1;
    for y in oy0..=oy1 {
        let row = &mut depth_m[y as usize * w..(y as usize + 1) * w];
        if new_empty || y < ny0 || y > ny1 {
            row[ox0 as usize..=ox1 as usize].fill(0.0);
        } else {
            if ox0 < nx0 {
                row[ox0 as usize..(nx0.min(ox1 + 1)) as usize].fill(0.0);
            }
            if ox1 > nx1 {
                row[(nx1 + 1).max(ox0) as usize..=ox1 as usize].fill(0.0);
            }
        }
    }
}

/// A crop to draw into: its depths (`width × height` of the camera) and the rectangle
/// outside of which they are all zeros, which drawing keeps true.
struct Crop<'a> {
    depth_m: &'a mut [f32],
    support: &'a mut [i32; 4],
}

/// Renders one hypothesis into `crop` (`width × height` of `camera`) with the
/// instructions of `isa`.
#[allow(unsafe_code)] // Calls of functions compiled for instructions the CPU was checked for.
fn render_one(
    isa: Isa,
    corners: &Corners,
    camera: &PinholeCamera,
    camera_from_object: &Pose,
    scratch: &mut Scratch,
    crop: Crop<'_>,
) {
    match isa {
        Isa::Baseline => render_one_with(corners, camera, camera_from_object, scratch, crop),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::Avx2` is only chosen by `Isa::detect` where the CPU has AVX2.
        Isa::Avx2 => unsafe { render_one_avx2(corners, camera, camera_from_object, scratch, crop) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::Avx512` is only chosen by `Isa::detect` where the CPU has these
        // AVX-512 subsets.
        Isa::Avx512 => unsafe {
            render_one_avx512(corners, camera, camera_from_object, scratch, crop)
        },
    }
}

/// [`render_one_with`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn render_one_avx2(
    corners: &Corners,
    camera: &PinholeCamera,
    camera_from_object: &Pose,
    scratch: &mut Scratch,
    crop: Crop<'_>,
) {
    render_one_with(corners, camera, camera_from_object, scratch, crop)
}

/// [`render_one_with`] compiled for AVX-512.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512dq,avx512vl")]
fn render_one_avx512(
    corners: &Corners,
    camera: &PinholeCamera,
    camera_from_object: &Pose,
    scratch: &mut Scratch,
    crop: Crop<'_>,
) {
    render_one_with(corners, camera, camera_from_object, scratch, crop)
}

/// Renders one hypothesis into `crop` (`width × height` of `camera`).
#[inline(always)]
fn render_one_with(
    corners: &Corners,
    camera: &PinholeCamera,
    camera_from_object: &Pose,
    scratch: &mut Scratch,
    crop: Crop<'_>,
) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let rotation = glam::Mat3::from_quat(camera_from_object.rotation).transpose();
    let t = camera_from_object.translation;
    let view = View {
        rotation: rotation.to_cols_array(),
        translation: [t.x, t.y, t.z],
        fx: camera.fx,
        fy: camera.fy,
        cx: camera.cx,
        cy: camera.cy,
        // With positive focal lengths a triangle faces the camera exactly when its
        // projection winds clockwise in pixel coordinates (y down): negative signed area.
        // For points in front of the camera this equals the 3D test n · p < 0.
        facing: if camera.fx * camera.fy > 0.0 {
            -1.0
        } else {
            1.0
        },
        width: w as i32,
        height: h as i32,
    };
    scratch.prepare(w, h);
    let stride = scratch.stride;
    let buffer = &mut scratch.inv_z[..];
    let setup = &mut *scratch.setup;
    // The pixels written, as an inclusive rectangle.
    let mut dirty = [i32::MAX, -1, i32::MAX, -1];
    // The triangles to draw, by how, listed without branches (which ones are drawn, and
    // how, is hard to predict). The order of drawing does not change the result.
    let (mut blocks, mut others) = ([0u16; CHUNK], [0u16; CHUNK]);
    // The camera's centre in the object frame, for culling groups that face away.
    let camera_in_object = -(rotation * t);
    let mut away = [false; CHUNK / GROUP];
    for (chunk, cones) in corners
        .chunks
        .iter()
        .zip(corners.cones.chunks_exact(CHUNK / GROUP))
    {
        for (away, cone) in away.iter_mut().zip(cones) {
            *away = cone.is_some_and(|c| c.faces_away(camera_in_object));
        }
        set_up(&view, chunk, &away, setup, &mut dirty);
        let (mut n_blocks, mut n_others) = (0, 0);
        for (i, &how) in setup.drawn.iter().enumerate() {
            // `n & (CHUNK - 1)` is `n` (never more than `i`), without a bounds check.
            blocks[n_blocks & (CHUNK - 1)] = i as u16;
            others[n_others & (CHUNK - 1)] = i as u16;
            n_blocks += usize::from(how == 1);
            n_others += usize::from(how > 1);
        }
        for &i in &blocks[..n_blocks] {
            let i = i as usize;
            draw_block(buffer, stride, setup, i, [0, 0], setup.lanes[i]);
        }
        for &i in &others[..n_others] {
            let i = i as usize;
            if setup.drawn[i] == 3 {
                draw_rows(buffer, stride, setup, i);
                continue;
            }
            let [_, x1, y0, y1] = setup.bounds(i);
            // The block's second 8 columns and last 2 rows only where the bounds reach
            // into them.
            let right = x1 - (setup.origin[0][i] + 8);
            let (wide, tall) = (right >= 0, y1 - y0 >= 2);
            let lanes = setup.lanes[i];
            draw_block(buffer, stride, setup, i, [0, 0], lanes);
            if tall {
                draw_block(buffer, stride, setup, i, [0, 2], lanes);
            }
            if wide {
                let lanes = block_lanes(0, right, y1 - y0);
                draw_block(buffer, stride, setup, i, [8, 0], lanes);
                if tall {
                    draw_block(buffer, stride, setup, i, [8, 2], lanes);
                }
            }
        }
    }
    let [dirty_x0, dirty_x1, dirty_y0, dirty_y1] = dirty;
    // Depth from 1/z inside the written rectangle, zero elsewhere: the crop was zero
    // outside its support, which is cleared first. The rectangle of the buffer is cleared
    // on the way, so the buffer is all zeros for the next hypothesis.
    let Crop { depth_m, support } = crop;
    let new = if dirty_x0 > dirty_x1 {
        NO_SUPPORT
    } else {
        dirty
    };
    clear_outside(depth_m, w, h, *support, new);
    *support = new;
    if dirty_x0 > dirty_x1 {
        return;
    }
    let (x0, x1) = (dirty_x0 as usize, dirty_x1 as usize);
    for y in dirty_y0 as usize..=dirty_y1 as usize {
        let cells = y * stride + x0..=y * stride + x1;
        let pixels = y * w + x0..=y * w + x1;
        // A select over plain slices, so that it compiles to packed divisions; the
        // division of empty pixels by 1 is discarded.
        for (d, iz) in depth_m[pixels].iter_mut().zip(&mut buffer[cells]) {
            let value = *iz;
            let inv = 1.0 / if value > 0.0 { value } else { 1.0 };
            *d = if value > 0.0 { inv } else { 0.0 };
            *iz = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // test code: a failed expectation is the failure

    use super::*;
    use crate::render::reference_case;

    /// Every triangle of a group culled as facing away does face away (in f64), and on a
    /// subdivided sphere a good share of the groups is culled.
    #[test]
    fn groups_culled_as_facing_away_do() {
        let (mesh, _, poses) = reference_case(128, 50, 3);
        let corners = Corners::new(&mesh);
        let (mut culled, mut groups) = (0, 0);
        for pose in &poses {
            let rotation = glam::Mat3::from_quat(pose.rotation).transpose();
            let camera = -(rotation * pose.translation);
            for (g, cone) in corners.cones.iter().enumerate() {
                let Some(cone) = cone else { continue };
                groups += 1;
                if !cone.faces_away(camera) {
                    continue;
                }
                culled += 1;
                for t in (g * GROUP..(g + 1) * GROUP).filter(|&t| t < mesh.triangles.len()) {
                    let [a, b, c] =
                        mesh.triangles[t].map(|i| mesh.positions[i as usize].as_dvec3());
                    let n = (b - a).cross(c - a);
                    assert!(
                        n.dot(camera.as_dvec3() - a) < 0.0,
                        "group {g}, triangle {t}"
                    );
                }
            }
        }
        let share = culled as f64 / groups as f64;
        assert!(share > 0.25, "only {share:.2} of the groups culled");
    }
}
