//! Point clouds from depth images (with normals fitted to image-grid windows), and the visible
//! surface of a robot rendered at given joint values.

use glam::{Vec2, Vec3};

use super::RegisterError;
use crate::dataset::DepthImage;
use crate::geometry::{PinholeCamera, Pose, symmetric_eigen};
use crate::robot::Robot;

/// How many grid steps (of the cloud's stride) a point's normal window reaches in each
/// direction: 2, a 5 × 5 window.
pub const NORMAL_HALF_WINDOW_STEPS: u32 = 2;

/// The fewest pixels a normal is fitted to.
pub const NORMAL_MIN_POINTS: usize = 8;

/// The unit normal of the plane fitted to `points` by principal components (the
/// direction of least spread), `None` for fewer than [`NORMAL_MIN_POINTS`] points or
/// points that are not close to a plane.
fn plane_normal(points: &[Vec3]) -> Option<Vec3> {
    if points.len() < NORMAL_MIN_POINTS {
        return None;
    }
    let n = points.len() as f64;
    let mean = points
        .iter()
        .fold(glam::DVec3::ZERO, |m, p| m + p.as_dvec3())
        / n;
    let mut scatter = [[0.0f64; 3]; 3];
    for p in points {
        let d = (p.as_dvec3() - mean).to_array();
        for (row, &da) in scatter.iter_mut().zip(&d) {
            for (cell, &db) in row.iter_mut().zip(&d) {
                *cell += da * db;
            }
        }
    }
    let (values, vectors) = symmetric_eigen(scatter);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let (least, middle) = (values[order[0]], values[order[1]]);
    if !(middle > 0.0 && least <= 0.5 * middle) {
        return None;
    }
    let k = order[0];
    let normal = glam::DVec3::new(vectors[0][k], vectors[1][k], vectors[2][k]).as_vec3();
    let normal = normal.normalize_or_zero();
    (normal != Vec3::ZERO).then_some(normal)
}

/// Points in the camera frame (metres), each with a unit normal facing the camera, or
/// `Vec3::ZERO` where none was fitted (fewer than [`NORMAL_MIN_POINTS`] valid pixels on
/// the point's side of a depth edge, or a window not close to a plane).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DepthCloud {
    /// The points, camera frame, metres.
    pub points_in_camera: Vec<Vec3>,
    /// One normal per point (unit, facing the camera), or zero where unknown.
    pub normals_in_camera: Vec<Vec3>,
}

impl DepthCloud {
    /// Back-projects every `stride`-th pixel (in both directions) of `depth` whose depth is
    /// finite and in `(0, max_depth_m]`. A point's normal is that of the plane fitted (by
    /// principal components) to its grid neighbourhood: the valid pixels up to
    /// [`NORMAL_HALF_WINDOW_STEPS`] grid steps of `stride` away in each direction whose depth is
    /// within 5 % of the point's (so no normal is fitted across an occluding edge). It is
    /// left zero when fewer than [`NORMAL_MIN_POINTS`] such pixels remain or they do not
    /// lie close to a plane (the smallest spread not under half the middle one). A window,
    /// rather than the two nearest neighbours' cross product, because a sensor's depth
    /// noise between adjacent pixels is of the order of their spacing: the cross product's
    /// normals scatter by tens of degrees there, and point-to-plane ICP with them.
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
        let reach = i64::from(stride) * i64::from(NORMAL_HALF_WINDOW_STEPS);
        let mut window: Vec<Vec3> =
            Vec::with_capacity((2 * NORMAL_HALF_WINDOW_STEPS as usize + 1).pow(2));
        for y in (0..h).step_by(stride as usize) {
            for x in (0..w).step_by(stride as usize) {
                let Some(d) = valid(x, y) else { continue };
                let p = point(x, y, d);
                window.clear();
                for dy in (-reach..=reach).step_by(stride as usize) {
                    for dx in (-reach..=reach).step_by(stride as usize) {
                        let (nx, ny) = (i64::from(x) + dx, i64::from(y) + dy);
                        if nx < 0 || ny < 0 || nx >= i64::from(w) || ny >= i64::from(h) {
                            continue;
                        }
                        let (nx, ny) = (nx as u32, ny as u32);
                        if let Some(dn) = valid(nx, ny).filter(|dn| (dn - d).abs() <= 0.05 * d) {
                            window.push(point(nx, ny, dn));
                        }
                    }
                }
                let normal = match plane_normal(&window) {
                    Some(n) if n.dot(p) > 0.0 => -n,
                    Some(n) => n,
                    None => Vec3::ZERO,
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
    Ok(render_robot(robot, camera, camera_from_base, joints)?.0)
}

/// [`render_robot_depth`] with the label image beside it: at each pixel the index of the
/// link seen there plus one, 0 where none is.
pub fn render_robot(
    robot: &Robot,
    camera: &PinholeCamera,
    camera_from_base: &Pose,
    joints: &[f32],
) -> Result<(DepthImage, Vec<u16>), RegisterError> {
    let poses = robot
        .forward_kinematics(camera_from_base, joints)
        .map_err(|e| RegisterError::Robot(e.to_string()))?;
    let (mut depth_m, labels) = crate::dataset::synth::render_scene(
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
    let depth = DepthImage::new(camera.width, camera.height, depth_m)
        .map_err(|e| RegisterError::Robot(e.to_string()))?;
    Ok((depth, labels))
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
        for (p, n) in cloud.points_in_camera.iter().zip(&cloud.normals_in_camera) {
            assert!((p.z - (1.0 + 0.5 * p.x)).abs() < 1e-5, "{p}");
            // The border's windows are cut short, but still span the plane.
            assert!(n.dot(normal) > 0.9999, "{n} vs {normal}");
        }
        let wrong = DepthImage::new(10, 10, vec![1.0; 100]).unwrap();
        assert!(matches!(
            DepthCloud::from_depth(&camera, &wrong, 1, 10.0),
            Err(RegisterError::ImageSize { .. })
        ));
    }

    /// Normals on a noisy plane: the window fit stays within a few degrees where the two
    /// nearest neighbours' cross product (computed here, independently) scatters widely.
    #[test]
    fn noisy_depth_still_gives_the_planes_normal() {
        use rand::SeedableRng;
        let camera = PinholeCamera {
            fx: 500.0,
            fy: 500.0,
            cx: 63.5,
            cy: 47.5,
            width: 128,
            height: 96,
        };
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        // A wall 2 m away, tilted 30° about the vertical, with 2 mm of depth noise: about
        // the spacing of adjacent pixels' points there (4 mm).
        let normal = Vec3::new(0.5, 0.0, -(0.75f32).sqrt());
        let depth: Vec<f32> = (0..96)
            .flat_map(|y| (0..128).map(move |x| (x, y)))
            .map(|(x, y)| {
                let ray = camera.back_project(Vec2::new(x as f32, y as f32), 1.0);
                let d = 2.0 * normal.z / normal.dot(ray);
                d + 0.002 * crate::geometry::standard_normal(&mut rng)
            })
            .collect();
        let image = DepthImage::new(128, 96, depth.clone()).unwrap();
        let cloud = DepthCloud::from_depth(&camera, &image, 1, 10.0).unwrap();
        let angle = |n: Vec3| n.dot(normal).clamp(-1.0, 1.0).acos().to_degrees();
        let mut fitted: Vec<f32> = cloud.normals_in_camera.iter().map(|&n| angle(n)).collect();
        fitted.sort_by(f32::total_cmp);
        // The cross product of the four nearest neighbours' differences, as before.
        let at = |x: u32, y: u32| {
            camera.back_project(Vec2::new(x as f32, y as f32), depth[(y * 128 + x) as usize])
        };
        let mut crossed: Vec<f32> = Vec::new();
        for y in 1..95 {
            for x in 1..127 {
                let n = (at(x + 1, y) - at(x - 1, y))
                    .cross(at(x, y + 1) - at(x, y - 1))
                    .normalize_or_zero();
                crossed.push(angle(if n.dot(normal) < 0.0 { -n } else { n }));
            }
        }
        crossed.sort_by(f32::total_cmp);
        let median = |v: &[f32]| v[v.len() / 2];
        assert!(
            median(&fitted) < 5.0,
            "window fit: median {}°",
            median(&fitted)
        );
        assert!(
            median(&crossed) > 3.0 * median(&fitted),
            "cross product {}° vs window {}°",
            median(&crossed),
            median(&fitted)
        );
    }
}
