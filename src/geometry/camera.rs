//! The pinhole camera: projection, back-projection and crops.

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// An axis-aligned box in pixels, `[x1, x2) × [y1, y2)`, as detectors report them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoxPx {
    /// Left edge, pixels.
    pub x1: f32,
    /// Top edge, pixels.
    pub y1: f32,
    /// Right edge, pixels.
    pub x2: f32,
    /// Bottom edge, pixels.
    pub y2: f32,
}

impl BoxPx {
    /// A box from its corners.
    pub fn new(x1: f32, y1: f32, x2: f32, y2: f32) -> Self {
        Self { x1, y1, x2, y2 }
    }

    /// Width in pixels (zero for an inverted box).
    pub fn width(&self) -> f32 {
        (self.x2 - self.x1).max(0.0)
    }

    /// Height in pixels (zero for an inverted box).
    pub fn height(&self) -> f32 {
        (self.y2 - self.y1).max(0.0)
    }

    /// The centre of the box.
    pub fn center(&self) -> Vec2 {
        Vec2::new(0.5 * (self.x1 + self.x2), 0.5 * (self.y1 + self.y2))
    }

    /// True when the corners are finite and the box has a positive area.
    pub fn is_valid(&self) -> bool {
        [self.x1, self.y1, self.x2, self.y2]
            .iter()
            .all(|v| v.is_finite())
            && self.x2 > self.x1
            && self.y2 > self.y1
    }

    /// The box clipped to an image of `width × height` pixels (which spans
    /// `[−½, W − ½) × [−½, H − ½)`); `None` when nothing is left.
    pub fn clipped(&self, width: u32, height: u32) -> Option<BoxPx> {
        let b = BoxPx {
            x1: self.x1.max(-0.5),
            y1: self.y1.max(-0.5),
            x2: self.x2.min(width as f32 - 0.5),
            y2: self.y2.min(height as f32 - 0.5),
        };
        b.is_valid().then_some(b)
    }

    /// The pixels whose centres lie in the box, as column and row ranges, clipped to an
    /// image of `width × height`.
    pub fn pixel_ranges(
        &self,
        width: u32,
        height: u32,
    ) -> Option<(std::ops::Range<u32>, std::ops::Range<u32>)> {
        let b = self.clipped(width, height)?;
        // Pixel i is inside when x1 ≤ i < x2.
        let range = |lo: f32, hi: f32, n: u32| {
            let start = lo.ceil().max(0.0) as u32;
            let end = (hi.ceil().max(0.0) as u32).min(n);
            start..end
        };
        let (xs, ys) = (range(b.x1, b.x2, width), range(b.y1, b.y2, height));
        (!xs.is_empty() && !ys.is_empty()).then_some((xs, ys))
    }
}

/// Pinhole intrinsics of an undistorted image of `width × height` pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl PinholeCamera {
    /// The intrinsics of the YCB-Video test videos (640×480).
    pub const YCB_VIDEO: PinholeCamera = PinholeCamera {
        fx: 1066.778,
        fy: 1067.487,
        cx: 312.9869,
        cy: 241.3109,
        width: 640,
        height: 480,
    };

    /// Projects a point in the camera frame (z forward, metres) to pixel coordinates.
    /// `None` for points at or behind the camera plane.
    pub fn project(&self, point_in_camera: Vec3) -> Option<Vec2> {
        if point_in_camera.z.is_nan() || point_in_camera.z <= 1e-6 {
            return None;
        }
        let inv_z = 1.0 / point_in_camera.z;
        Some(Vec2::new(
            self.fx * point_in_camera.x * inv_z + self.cx,
            self.fy * point_in_camera.y * inv_z + self.cy,
        ))
    }

    /// The point in the camera frame that projects to `pixel` at depth `depth_m`
    /// (depth along the optical axis, as depth sensors report it).
    pub fn back_project(&self, pixel: Vec2, depth_m: f32) -> Vec3 {
        Vec3::new(
            (pixel.x - self.cx) / self.fx * depth_m,
            (pixel.y - self.cy) / self.fy * depth_m,
            depth_m,
        )
    }

    /// True when the image point lies inside the image (`[−½, W − ½) × [−½, H − ½)`).
    pub fn contains(&self, pixel: Vec2) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x < self.width as f32 - 0.5
            && pixel.y < self.height as f32 - 0.5
    }

    /// The pixel `(column, row)` an image point falls in (pixel centres at integers),
    /// `None` outside the image.
    pub fn pixel_of(&self, point: Vec2) -> Option<(u32, u32)> {
        self.contains(point)
            .then_some(((point.x + 0.5) as u32, (point.y + 0.5) as u32))
    }

    /// The camera of a crop: the region `crop` (in image coordinates, its edges on pixel
    /// edges for whole pixels, e.g. `x1 = i − ½`) resampled to `out_width × out_height`
    /// pixels. The crop's pixel `k` covers `[x1 + k/s, x1 + (k + 1)/s)` here, with
    /// `s = out_width / crop.width()`; with pixel centres at integers in both images this
    /// gives `c' = (c − x1 − ½)·s − ½`.
    pub fn crop(&self, crop: &BoxPx, out_width: u32, out_height: u32) -> PinholeCamera {
        let sx = out_width as f32 / crop.width().max(f32::MIN_POSITIVE);
        let sy = out_height as f32 / crop.height().max(f32::MIN_POSITIVE);
        PinholeCamera {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx - crop.x1) * sx - 0.5,
            cy: (self.cy - crop.y1) * sy - 0.5,
            width: out_width,
            height: out_height,
        }
    }

    /// The box of the whole image, edge to edge.
    pub fn full_box(&self) -> BoxPx {
        BoxPx::new(
            -0.5,
            -0.5,
            self.width as f32 - 0.5,
            self.height as f32 - 0.5,
        )
    }

    /// True when the focal lengths are positive and every value is finite.
    pub fn is_valid(&self) -> bool {
        self.fx.is_finite()
            && self.fy.is_finite()
            && self.cx.is_finite()
            && self.cy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
            && self.width > 0
            && self.height > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn back_projection_inverts_projection() {
        let cam = PinholeCamera::YCB_VIDEO;
        let p = Vec3::new(0.05, -0.03, 0.8);
        let px = cam.project(p).expect("in front");
        let back = cam.back_project(px, 0.8);
        assert!((back - p).length() < 1e-6);
    }

    #[test]
    fn crop_maps_pixels_by_offset_and_scale() {
        let cam = PinholeCamera::YCB_VIDEO;
        // Pixels 200–327 × 100–291, edge to edge, halved.
        let crop = BoxPx::new(199.5, 99.5, 327.5, 291.5);
        let small = cam.crop(&crop, 64, 96);
        let p = Vec3::new(0.02, 0.01, 0.9);
        let full = cam.project(p).expect("in front");
        let cropped = small.project(p).expect("in front");
        // Crop pixel k is the mean of pixels 200 + 2k and 201 + 2k: centre 200.5 + 2k.
        let expected = (full - Vec2::new(200.5, 100.5)) * 0.5;
        assert!(
            (cropped - expected).length() < 1e-3,
            "{cropped} vs {expected}"
        );
        // An unscaled crop shifts by whole pixels.
        let same = cam.crop(&BoxPx::new(9.5, 19.5, 73.5, 83.5), 64, 64);
        let shifted = same.project(p).expect("in front");
        assert!((shifted - (full - Vec2::new(10.0, 20.0))).length() < 1e-3);
    }

    #[test]
    fn pixels_round_to_their_centres() {
        let cam = PinholeCamera {
            width: 4,
            height: 3,
            ..PinholeCamera::YCB_VIDEO
        };
        assert_eq!(cam.pixel_of(Vec2::new(0.49, -0.5)), Some((0, 0)));
        assert_eq!(cam.pixel_of(Vec2::new(0.5, 1.4)), Some((1, 1)));
        assert_eq!(cam.pixel_of(Vec2::new(3.49, 2.49)), Some((3, 2)));
        assert_eq!(cam.pixel_of(Vec2::new(3.5, 0.0)), None);
        assert_eq!(cam.pixel_of(Vec2::new(-0.51, 0.0)), None);
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        let cam = PinholeCamera::YCB_VIDEO;
        assert!(cam.project(Vec3::new(0.0, 0.0, -1.0)).is_none());
        assert!(cam.project(Vec3::new(0.0, 0.0, f32::NAN)).is_none());
    }
}
