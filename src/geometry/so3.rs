//! Sampling and the exponential map on SO(3).

use glam::{Quat, Vec3};
use rand::Rng;

use super::normal::{standard_normal, standard_normal_pair};

/// The exponential map: the rotation by `|ω|` radians about `ω / |ω|`.
#[inline]
pub fn so3_exp(omega_rad: Vec3) -> Quat {
    let theta_sq = omega_rad.length_squared();
    if theta_sq < 0.25 {
        // |θ| < 0.5 (every motion-noise step): Taylor series of sin(θ/2)/θ and cos(θ/2),
        // truncation error below 3e-8, so the result is a unit quaternion to f32
        // precision without normalising. No division, no trigonometry.
        let t2 = theta_sq;
        let s = 0.5 - t2 * (1.0 / 48.0) + t2 * t2 * (1.0 / 3840.0);
        let c = 1.0 - t2 * (1.0 / 8.0) + t2 * t2 * (1.0 / 384.0) - t2 * t2 * t2 * (1.0 / 46080.0);
        let v = omega_rad * s;
        return Quat::from_xyzw(v.x, v.y, v.z, c);
    }
    let theta = theta_sq.sqrt();
    let (s, c) = (0.5 * theta).sin_cos();
    let axis = omega_rad * (s / theta);
    Quat::from_xyzw(axis.x, axis.y, axis.z, c)
}

/// The logarithm map: the rotation vector `ω` (radians, `|ω| ≤ π`) with `exp(ω) = q`.
pub fn so3_log(q: Quat) -> Vec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let v = Vec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-7 {
        return v * 2.0;
    }
    let theta = 2.0 * s.atan2(q.w);
    v * (theta / s)
}

/// A rotation drawn uniformly (Haar measure) on SO(3), by Shoemake's subgroup algorithm
/// ("Uniform random rotations", Graphics Gems III, 1992).
pub fn uniform_rotation<R: Rng + ?Sized>(rng: &mut R) -> Quat {
    let u1: f32 = rng.random();
    let u2: f32 = rng.random();
    let u3: f32 = rng.random();
    let a = (1.0 - u1).sqrt();
    let b = u1.sqrt();
    let (s2, c2) = (std::f32::consts::TAU * u2).sin_cos();
    let (s3, c3) = (std::f32::consts::TAU * u3).sin_cos();
    Quat::from_xyzw(a * s2, a * c2, b * s3, b * c3).normalize()
}

/// A rotation `exp(ω)` with each component of `ω` drawn from `N(0, σ²)` (radians).
pub fn gaussian_rotation<R: Rng + ?Sized>(sigma_rad: f32, rng: &mut R) -> Quat {
    if sigma_rad <= 0.0 {
        return Quat::IDENTITY;
    }
    let (a, b) = standard_normal_pair(rng);
    let c = standard_normal(rng);
    so3_exp(Vec3::new(a, b, c) * sigma_rad)
}

/// A grid of `viewpoints × in_plane` rotations, as PoseRBPF's codebook has them: viewing
/// directions on a Fibonacci sphere, each with `in_plane` turns about the optical axis.
/// Each rotation takes the object frame to a camera frame looking along `+z` at it; they
/// are listed viewpoint by viewpoint.
pub fn rotation_grid(viewpoints: usize, in_plane: usize) -> Vec<Quat> {
    let m = viewpoints.max(1);
    let turns = in_plane.max(1);
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    let mut rotations = Vec::with_capacity(m * turns);
    for j in 0..m {
        let z = 1.0 - 2.0 * (j as f32 + 0.5) / m as f32;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = golden * j as f32;
        // The direction from the object towards the camera, in the object frame.
        let towards_camera = Vec3::new(r * phi.cos(), r * phi.sin(), z);
        let view = Quat::from_rotation_arc(towards_camera, Vec3::NEG_Z);
        for p in 0..turns {
            let angle = std::f32::consts::TAU * p as f32 / turns as f32;
            rotations.push(Quat::from_rotation_z(angle) * view);
        }
    }
    rotations
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_and_log_are_inverse() {
        for omega in [
            Vec3::new(0.1, -0.2, 0.3),
            Vec3::new(3.0, 0.0, 0.0),
            Vec3::new(1e-9, 0.0, 0.0),
            Vec3::new(0.3, 0.3, -0.2),
            Vec3::new(0.5, 0.0, 0.0),
            Vec3::ZERO,
        ] {
            let back = so3_log(so3_exp(omega));
            assert!((back - omega).length() < 1e-5, "{omega} -> {back}");
        }
    }

    #[test]
    fn exp_matches_axis_angle_on_both_sides_of_the_series_switch() {
        for angle in [1e-4f32, 0.1, 0.3, 0.4999, 0.5, 0.5001, 1.0, 3.0] {
            let axis = Vec3::new(0.2, -0.5, 0.8).normalize_or_zero();
            let q = so3_exp(axis * angle);
            let r = Quat::from_axis_angle(axis, angle);
            let r = if q.dot(r) < 0.0 { -r } else { r };
            assert!((q - r).length() < 1e-6, "angle {angle}: {q} vs {r}");
            assert!((q.length() - 1.0).abs() < 1e-6);
        }
    }
}
