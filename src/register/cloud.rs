//! Point clouds from depth images (with normals from the image grid), and the visible
//! surface of a robot rendered at given joint values.

use glam::{Vec2, Vec3};

use super::RegisterError;
use crate::dataset::DepthImage;
use crate::geometry::{PinholeCamera, Pose};
use crate::robot::Robot;

/// Points in the camera frame (metres), each with a unit normal facing the camera, or
/// `Vec3::ZERO` where the image grid gives none (a depth edge, a missing neighbour).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DepthCloud {
    /// The points, camera frame, metres.
    pub points_in_camera: Vec<Vec3>,
    /// One normal per point (unit, facing the camera), or zero where unknown.
    pub normals_in_camera: Vec<Vec3>,
}

impl DepthCloud {
    /// Back-projects every `stride`-th pixel (in both directions) of `depth` whose depth is
    /// finite and in `(0, max_depth_m]`. A point's normal is the cross product of the
    /// differences between its grid neighbours `stride` pixels away (left–right,
    /// up–down), where all four are valid and none is more than 5 % of the depth away
    /// along the ray (no normal across an occluding edge).
    ///
    /// Errors when the image and the camera disagree in size, or `stride` is zero.
    pub fn from_depth(
        camera: &PinholeCamera,
        depth: &DepthImage,
        stride: u32,
        max_depth_m: f32,
    ) -> Result<Self, RegisterError> {
        if (depth.width(), depth.height()) != (camera.width, camera.height) {
            return Err(RegisterError::ImageSize {
                image: (depth.width(), depth.height()),
                camera: (camera.width, camera.height),
            });
        }
        if stride == 0 {
            return Err(RegisterError::Params(
                "the cloud's stride must be at least 1".into(),
            ));
        }
        let (w, h) = (camera.width, camera.height);
        let valid = |x: u32, y: u32| -> Option<f32> {
            depth
                .at(x, y)
                .filter(|d| d.is_finite() && *d > 0.0 && *d <= max_depth_m)
        };
        let point = |x: u32, y: u32, d: f32| camera.back_project(Vec2::new(x as f32, y as f32), d);
        let mut cloud = DepthCloud::default();
        for y in (0..h).step_by(stride as usize) {
            for x in (0..w).step_by(stride as usize) {
                let Some(d) = valid(x, y) else { continue };
                let p = point(x, y, d);
                let neighbour = |dx: i64, dy: i64| -> Option<Vec3> {
                    let (nx, ny) = (i64::from(x) + dx, i64::from(y) + dy);
                    if nx < 0 || ny < 0 || nx >= i64::from(w) || ny >= i64::from(h) {
                        return None;
                    }
                    let (nx, ny) = (nx as u32, ny as u32);
                    valid(nx, ny)
                        .filter(|dn| (dn - d).abs() <= 0.05 * d)
                        .map(|dn| point(nx, ny, dn))
                };
                let s = i64::from(stride);
                let normal = match (
                    neighbour(-s, 0),
                    neighbour(s, 0),
                    neighbour(0, -s),
                    neighbour(0, s),
                ) {
                    (Some(l), Some(r), Some(u), Some(b)) => {
                        let n = (r - l).cross(b - u).normalize_or_zero();
                        if n.dot(p) > 0.0 { -n } else { n }
                    }
                    _ => Vec3::ZERO,
                };
                cloud.points_in_camera.push(p);
                cloud.normals_in_camera.push(normal);
            }
        }
        Ok(cloud)
    }

    /// The number of points.
    pub fn len(&self) -> usize {
        self.points_in_camera.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.points_in_camera.is_empty()
    }

    /// The cloud mapped by `target_from_camera` (points and normals).
    pub fn transformed(&self, target_from_camera: &Pose) -> DepthCloud {
        DepthCloud {
            points_in_camera: self
                .points_in_camera
                .iter()
                .map(|&p| target_from_camera.transform_point(p))
                .collect(),
            normals_in_camera: self
                .normals_in_camera
                .iter()
                .map(|&n| target_from_camera.transform_vector(n))
                .collect(),
        }
    }
}

/// The depth image of `robot` alone, posed by `camera_from_base` and the joint vector
/// `joints`, as `camera` sees it: 0 where no link covers a pixel. Only the side facing the
/// camera is in it, which is what a depth frame can be registered against (§4.5.1).
pub fn render_robot_depth(
    robot: &Robot,
    camera: &PinholeCamera,
    camera_from_base: &Pose,
    joints: &[f32],
) -> Result<DepthImage, RegisterError> {
    let poses = robot
        .forward_kinematics(camera_from_base, joints)
        .map_err(|e| RegisterError::Robot(e.to_string()))?;
    let (mut depth_m, _) = crate::dataset::synth::render_scene(
        camera,
        f32::INFINITY,
        robot
            .links
            .iter()
            .zip(&poses)
            .enumerate()
            .map(|(i, (link, pose))| (&link.mesh, *pose, i as u16 + 1)),
        &[],
        &[],
        0.0,
    );
    for d in &mut depth_m {
        if !d.is_finite() {
            *d = 0.0;
        }
    }
    DepthImage::new(camera.width, camera.height, depth_m)
        .map_err(|e| RegisterError::Robot(e.to_string()))
}

/// The visible surface of `robot` at (`camera_from_base`, `joints`) as a cloud in the
/// robot's base frame: the model side of a registration, whose result is then a
/// `camera_from_base` pose. Every `stride`-th pixel of [`render_robot_depth`].
pub fn robot_surface_in_base(
    robot: &Robot,
    camera: &PinholeCamera,
    camera_from_base: &Pose,
    joints: &[f32],
    stride: u32,
) -> Result<DepthCloud, RegisterError> {
    let depth = render_robot_depth(robot, camera, camera_from_base, joints)?;
    let cloud = DepthCloud::from_depth(camera, &depth, stride, f32::MAX)?;
    Ok(cloud.transformed(&camera_from_base.inverse()))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn a_tilted_plane_comes_back_with_its_normal() {
        let camera = PinholeCamera {
            fx: 100.0,
            fy: 100.0,
            cx: 31.5,
            cy: 23.5,
            width: 64,
            height: 48,
        };
        // The plane z = 1 + 0.5 x, seen head on: depth along each pixel's ray.
        let normal = Vec3::new(0.5, 0.0, -1.0).normalize_or_zero();
        let mut depth = Vec::new();
        for y in 0..48 {
            for x in 0..64 {
                let ray = camera.back_project(Vec2::new(x as f32, y as f32), 1.0);
                // (ray · d) on the plane: d = 1 / (1 − 0.5 ray.x).
                depth.push(1.0 / (1.0 - 0.5 * ray.x));
            }
        }
        let image = DepthImage::new(64, 48, depth).unwrap();
        let cloud = DepthCloud::from_depth(&camera, &image, 2, 10.0).unwrap();
        assert_eq!(cloud.len(), 32 * 24);
        let mut with_normal = 0;
        for (p, n) in cloud.points_in_camera.iter().zip(&cloud.normals_in_camera) {
            assert!((p.z - (1.0 + 0.5 * p.x)).abs() < 1e-5, "{p}");
            if *n != Vec3::ZERO {
                with_normal += 1;
                assert!(n.dot(normal) > 0.9999, "{n} vs {normal}");
            }
        }
        // Only the border lacks a neighbour on some side.
        assert_eq!(with_normal, 30 * 22);
        let wrong = DepthImage::new(10, 10, vec![1.0; 100]).unwrap();
        assert!(matches!(
            DepthCloud::from_depth(&camera, &wrong, 1, 10.0),
            Err(RegisterError::ImageSize { .. })
        ));
    }
}
