//! Sampling on SO(3) and SE(3): the uniform distribution and tangent-space perturbations.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::geometry::{Pose, so3_log, uniform_rotation};
use glam::{Quat, Vec3};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The CDF of the rotation angle of a uniform rotation: density (1 − cos θ)/π on [0, π].
fn angle_cdf(theta: f64) -> f64 {
    (theta - theta.sin()) / std::f64::consts::PI
}

#[test]
fn uniform_rotation_angles_follow_the_haar_density() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(42);
    let n = 20_000;
    let mut angles: Vec<f64> = (0..n)
        .map(|_| {
            let q = uniform_rotation(&mut rng);
            assert!((q.length() - 1.0).abs() < 1e-5);
            f64::from(so3_log(q).length())
        })
        .collect();
    angles.sort_by(f64::total_cmp);
    // Kolmogorov–Smirnov statistic against the exact CDF.
    let d = angles
        .iter()
        .enumerate()
        .map(|(i, &a)| {
            let f = angle_cdf(a);
            (f - i as f64 / n as f64)
                .abs()
                .max((f - (i + 1) as f64 / n as f64).abs())
        })
        .fold(0.0, f64::max);
    // Critical value at α = 0.001 is 1.95 / √n.
    let critical = 1.95 / (n as f64).sqrt();
    assert!(d < critical, "KS statistic {d:.4} ≥ {critical:.4}");
}

#[test]
fn uniform_rotation_axes_are_isotropic() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(43);
    let n = 20_000;
    let mut mean = Vec3::ZERO;
    for _ in 0..n {
        // The image of a fixed vector under a uniform rotation is uniform on the sphere.
        mean += uniform_rotation(&mut rng) * Vec3::X;
    }
    mean /= n as f32;
    // Each coordinate has variance 1/3: mean within 5 standard errors of zero.
    let bound = 5.0 * (1.0f32 / 3.0 / n as f32).sqrt();
    assert!(mean.abs().max_element() < bound, "mean direction {mean}");
}

#[test]
fn perturbation_has_the_requested_spread_in_the_tangent_space() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(44);
    let center = Pose::new(Quat::from_rotation_x(1.0), Vec3::new(0.1, 0.2, 0.9));
    let (sigma_t, sigma_r) = (0.01f32, 0.05f32);
    let n = 20_000;
    let (mut sum_t, mut sum_r) = (Vec3::ZERO, Vec3::ZERO);
    let (mut sq_t, mut sq_r) = (Vec3::ZERO, Vec3::ZERO);
    for _ in 0..n {
        let p = center.perturb(sigma_t, sigma_r, &mut rng);
        let (dt, dr) = p.local_difference(&center);
        sum_t += dt;
        sum_r += dr;
        sq_t += dt * dt;
        sq_r += dr * dr;
    }
    let nf = n as f32;
    let std_t = (sq_t / nf - (sum_t / nf) * (sum_t / nf)).powf(0.5);
    let std_r = (sq_r / nf - (sum_r / nf) * (sum_r / nf)).powf(0.5);
    for axis in 0..3 {
        assert!(
            (std_t[axis] / sigma_t - 1.0).abs() < 0.05,
            "translation σ {std_t}"
        );
        assert!(
            (std_r[axis] / sigma_r - 1.0).abs() < 0.05,
            "rotation σ {std_r}"
        );
    }
    assert!((sum_t / nf).abs().max_element() < 5.0 * sigma_t / nf.sqrt());
    assert!((sum_r / nf).abs().max_element() < 5.0 * sigma_r / nf.sqrt());
}

#[test]
fn interpolation_hits_both_ends_and_the_middle() {
    let a = Pose::new(Quat::IDENTITY, Vec3::ZERO);
    let b = Pose::new(Quat::from_rotation_z(1.2), Vec3::new(1.0, -2.0, 0.5));
    assert!(a.interpolate(&b, 0.0).rotation_angle_to(&a) < 1e-3);
    assert!(a.interpolate(&b, 1.0).rotation_angle_to(&b) < 1e-3);
    let mid = a.interpolate(&b, 0.5);
    assert!((mid.rotation_angle_to(&a) - 0.6).abs() < 1e-3);
    assert!((mid.translation - Vec3::new(0.5, -1.0, 0.25)).length() < 1e-6);
    let p = Vec3::new(0.3, 0.1, -0.2);
    let composed = b.compose(&a.interpolate(&b, 0.25));
    let stepwise = b.transform_point(a.interpolate(&b, 0.25).transform_point(p));
    assert!((composed.transform_point(p) - stepwise).length() < 1e-5);
}
