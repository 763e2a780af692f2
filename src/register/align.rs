//! The closed-form rigid alignment of paired points (the absolute-orientation problem).

use glam::{DMat3, DQuat, DVec3, Vec3};

use super::RegisterError;
use crate::geometry::{Pose, symmetric_eigen};

/// The rigid transform `target_from_source` that minimises `Σ |R pᵢ + t − qᵢ|²` over the
/// pairs `(pᵢ, qᵢ)` = `(source, target)`: exact (to rounding) when the pairs are related by
/// a rigid motion, the least-squares optimum otherwise.
///
/// Solved in closed form by the unit-quaternion method for absolute orientation: the
/// rotation is the eigenvector of the largest eigenvalue of a symmetric 4 × 4 matrix built
/// from the pairs' cross-covariance (the same optimum the SVD solutions of Kabsch and
/// Umeyama give, without scale, and never a reflection). Computed in f64.
///
/// Errors: fewer than three pairs, a non-finite coordinate (naming the pair), or source
/// points that do not fix a rotation (all on one line or at one point).
pub fn align_pairs(source: &[Vec3], target: &[Vec3]) -> Result<Pose, RegisterError> {
    if source.len() != target.len() {
        return Err(RegisterError::Mismatch {
            source_len: source.len(),
            target_len: target.len(),
        });
    }
    if source.len() < 3 {
        return Err(RegisterError::TooFewPairs {
            given: source.len(),
            needed: 3,
        });
    }
    if let Some(index) = source
        .iter()
        .zip(target)
        .position(|(p, q)| !(p.is_finite() && q.is_finite()))
    {
        return Err(RegisterError::NonFinite {
            what: "point pair",
            index,
        });
    }
    let pairs = source
        .iter()
        .zip(target)
        .map(|(p, q)| (p.as_dvec3(), q.as_dvec3()));
    let (rotation, translation) = align_weighted(pairs.map(|(p, q)| (p, q, 1.0)))?;
    Ok(Pose::new(
        rotation.as_quat().normalize(),
        translation.as_vec3(),
    ))
}

/// [`align_pairs`] on weighted f64 pairs `(source, target, weight)`, weights ≥ 0; the
/// inputs are checked by the caller. Returns the rotation and translation.
pub(super) fn align_weighted(
    pairs: impl Iterator<Item = (DVec3, DVec3, f64)> + Clone,
) -> Result<(DQuat, DVec3), RegisterError> {
    let (mut total, mut source_sum, mut target_sum) = (0.0, DVec3::ZERO, DVec3::ZERO);
    for (p, q, w) in pairs.clone() {
        total += w;
        source_sum += w * p;
        target_sum += w * q;
    }
    if total <= 0.0 {
        return Err(RegisterError::Degenerate(
            "the pairs' weights sum to zero".into(),
        ));
    }
    let (source_mean, target_mean) = (source_sum / total, target_sum / total);
    // Cross-covariance s[a][b] = Σ w (p − p̄)_a (q − q̄)_b, and the source scatter.
    let mut s = [[0.0f64; 3]; 3];
    let mut scatter = [[0.0f64; 3]; 3];
    for (p, q, w) in pairs {
        let (p, q) = ((p - source_mean).to_array(), (q - target_mean).to_array());
        for a in 0..3 {
            for b in 0..3 {
                s[a][b] += w * p[a] * q[b];
                scatter[a][b] += w * p[a] * p[b];
            }
        }
    }
    // The source points must span at least a plane, or the rotation about their line is
    // free: the scatter's middle eigenvalue is then (relatively) zero.
    let (spread, _) = symmetric_eigen(scatter);
    let largest = spread.iter().fold(0.0f64, |m, &v| m.max(v));
    let mut sorted = spread;
    sorted.sort_by(f64::total_cmp);
    if largest <= 0.0 || sorted[1] <= 1e-12 * largest {
        return Err(RegisterError::Degenerate(
            "the source points lie on one line (or at one point), so they do not fix a \
             rotation"
                .into(),
        ));
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (values, vectors) = symmetric_eigen(n);
    let best = (0..4)
        .max_by(|&a, &b| values[a].total_cmp(&values[b]))
        .unwrap_or(0);
    let [w, x, y, z] = [0, 1, 2, 3].map(|r| vectors[r][best]);
    let rotation = DQuat::from_xyzw(x, y, z, w).normalize();
    if !rotation.is_finite() {
        return Err(RegisterError::Degenerate(
            "the alignment's rotation is not finite".into(),
        ));
    }
    let translation = target_mean - DMat3::from_quat(rotation) * source_mean;
    Ok((rotation, translation))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use glam::Quat;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn noiseless_pairs_give_the_motion_that_made_them() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        for n in [3usize, 4, 50] {
            for _ in 0..20 {
                let axis = Vec3::new(rng.random(), rng.random(), rng.random()) - 0.5;
                let motion = Pose::new(
                    Quat::from_axis_angle(axis.normalize_or_zero(), rng.random_range(-3.1..3.1)),
                    Vec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - 1.0,
                );
                let source: Vec<Vec3> = (0..n)
                    .map(|_| Vec3::new(rng.random(), rng.random(), rng.random()) - 0.5)
                    .collect();
                let target: Vec<Vec3> = source.iter().map(|&p| motion.transform_point(p)).collect();
                let found = align_pairs(&source, &target).unwrap();
                let angle = found.rotation.angle_between(motion.rotation);
                let shift = (found.translation - motion.translation).length();
                assert!(
                    angle < 1e-3 && shift < 1e-5,
                    "n {n}: {angle} rad, {shift} m"
                );
                for (p, q) in source.iter().zip(&target) {
                    assert!((found.transform_point(*p) - *q).length() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn bad_pairs_are_refused_with_the_reason() {
        let p = [Vec3::X, Vec3::Y];
        assert!(matches!(
            align_pairs(&p, &p),
            Err(RegisterError::TooFewPairs {
                given: 2,
                needed: 3
            })
        ));
        let line = [Vec3::ZERO, Vec3::X, Vec3::X * 2.0, Vec3::X * 3.0];
        let e = align_pairs(&line, &line).unwrap_err();
        assert!(e.to_string().contains("one line"), "{e}");
        let mut nan = [Vec3::ZERO, Vec3::X, Vec3::Y];
        nan[2].z = f32::NAN;
        let e = align_pairs(&[Vec3::ZERO, Vec3::X, Vec3::Y], &nan).unwrap_err();
        assert!(
            matches!(e, RegisterError::NonFinite { index: 2, .. }),
            "{e}"
        );
        assert!(matches!(
            align_pairs(&[Vec3::ZERO; 3], &[Vec3::ZERO; 4]),
            Err(RegisterError::Mismatch { .. })
        ));
    }
}
