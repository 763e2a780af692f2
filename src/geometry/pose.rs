//! The `Pose` type: a rotation and a translation, SE(3).

use glam::{Mat3, Mat4, Quat, Vec3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::linalg::symmetric_eigen;
use super::normal::standard_normal6;
use super::so3::{so3_exp, so3_log};

/// A rigid transform `target_from_source`: `p_target = rotation * p_source + translation`.
///
/// The rotation is a unit quaternion; the translation is in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation from the source frame to the target frame (unit quaternion).
    pub rotation: Quat,
    /// Position of the source frame's origin in the target frame, metres.
    pub translation: Vec3,
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose {
        rotation: Quat::IDENTITY,
        translation: Vec3::ZERO,
    };

    /// A pose from a rotation and a translation (metres).
    pub fn new(rotation: Quat, translation: Vec3) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// A pure translation.
    pub fn from_translation(translation: Vec3) -> Self {
        Self::new(Quat::IDENTITY, translation)
    }

    /// Composition: `(a_from_b * b_from_c)` is `a_from_c`.
    #[inline]
    pub fn compose(&self, b_from_c: &Pose) -> Pose {
        Pose {
            rotation: (self.rotation * b_from_c.rotation).normalize(),
            translation: self.rotation * b_from_c.translation + self.translation,
        }
    }

    /// The inverse transform (`b_from_a` for `a_from_b`).
    pub fn inverse(&self) -> Pose {
        let rotation = self.rotation.conjugate();
        Pose {
            rotation,
            translation: -(rotation * self.translation),
        }
    }

    /// Maps a point from the source frame into the target frame.
    #[inline]
    pub fn transform_point(&self, point_in_source: Vec3) -> Vec3 {
        self.rotation * point_in_source + self.translation
    }

    /// Rotates a direction (no translation).
    pub fn transform_vector(&self, vector_in_source: Vec3) -> Vec3 {
        self.rotation * vector_in_source
    }

    /// Interpolates between `self` (at `t = 0`) and `other` (at `t = 1`): slerp on the
    /// rotation, linear on the translation.
    pub fn interpolate(&self, other: &Pose, t: f32) -> Pose {
        Pose {
            rotation: self.rotation.slerp(other.rotation, t).normalize(),
            translation: self.translation.lerp(other.translation, t),
        }
    }

    /// The 4×4 homogeneous matrix (column-major, as glam stores it).
    pub fn to_mat4(&self) -> Mat4 {
        Mat4::from_rotation_translation(self.rotation, self.translation)
    }

    /// The pose as 16 numbers of a row-major 4×4 matrix (metres), as written to JSON.
    pub fn to_row_major(&self) -> [f32; 16] {
        self.to_mat4().transpose().to_cols_array()
    }

    /// A pose from a rotation matrix and a translation. The matrix is re-orthonormalised
    /// through the quaternion.
    pub fn from_rotation_matrix(rotation: Mat3, translation: Vec3) -> Pose {
        Pose::new(Quat::from_mat3(&rotation).normalize(), translation)
    }

    /// A pose from a rotation matrix and a translation as a file gives them, checked: every
    /// entry finite, the columns orthonormal and the determinant 1, each within
    /// `tolerance`. A shear or scaling of determinant 1 is no rotation: its quaternion
    /// would be meaningless, or NaN. The error (`not finite`, `not rigid: …`) is worded to
    /// follow "pose … is".
    pub fn from_rigid_parts(
        rotation: Mat3,
        translation: Vec3,
        tolerance: f32,
    ) -> Result<Pose, String> {
        if !(rotation.is_finite() && translation.is_finite()) {
            return Err("not finite".into());
        }
        let gram = (rotation.transpose() * rotation - Mat3::IDENTITY).to_cols_array();
        let off = gram.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let det = rotation.determinant();
        if off > tolerance || (det - 1.0).abs() > tolerance {
            return Err(format!(
                "not rigid: the rotation has determinant {det} and its columns are off \
                 orthonormal by {off}"
            ));
        }
        Ok(Pose::from_rotation_matrix(rotation, translation))
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.rotation.is_finite() && self.translation.is_finite()
    }

    /// Geodesic angle between the two rotations, radians in `[0, π]`.
    pub fn rotation_angle_to(&self, other: &Pose) -> f32 {
        let dot = self.rotation.dot(other.rotation).abs().min(1.0);
        2.0 * dot.acos()
    }

    /// Euclidean distance between the two translations, metres.
    pub fn translation_distance_to(&self, other: &Pose) -> f32 {
        self.translation.distance(other.translation)
    }

    /// Applies a tangent-space increment on the left (in the target frame):
    /// rotation `exp(ω) · R`, translation `t + v`.
    #[inline]
    pub fn retract(&self, translation_delta_m: Vec3, rotation_delta_rad: Vec3) -> Pose {
        Pose {
            rotation: (so3_exp(rotation_delta_rad) * self.rotation).normalize(),
            translation: self.translation + translation_delta_m,
        }
    }

    /// The tangent-space difference `(v, ω)` such that `from.retract(v, ω) == self`.
    pub fn local_difference(&self, from: &Pose) -> (Vec3, Vec3) {
        let delta = self.rotation * from.rotation.conjugate();
        (self.translation - from.translation, so3_log(delta))
    }

    /// A sample from an isotropic Gaussian in the tangent space around `self`:
    /// each translation axis gets `N(0, σ_t²)` (metres), each rotation axis `N(0, σ_r²)`
    /// (radians), applied on the left.
    pub fn perturb<R: Rng + ?Sized>(
        &self,
        translation_sigma_m: f32,
        rotation_sigma_rad: f32,
        rng: &mut R,
    ) -> Pose {
        let (v, w) = standard_normal6(rng);
        self.retract(
            Vec3::from(v) * translation_sigma_m,
            Vec3::from(w) * rotation_sigma_rad,
        )
    }
}

impl std::ops::Mul for Pose {
    type Output = Pose;
    fn mul(self, rhs: Pose) -> Pose {
        self.compose(&rhs)
    }
}

/// The mean of the heaviest cluster of weighted poses: a mode-seeking estimate. Clusters
/// are grown greedily from the heaviest pose not yet taken, each taking the untaken poses
/// within `radius_m` and `angle_rad` of its seed; the cluster of largest total weight
/// wins (the first on ties) and its [`average_poses`] is returned. Unlike the mean over
/// every pose it does not mix two modes (a flipped hypothesis and the right one) into a
/// pose between them. Non-positive and non-finite weights are ignored; `None` when no
/// weight is positive.
pub fn heaviest_cluster_mean(
    poses: &[Pose],
    weights: &[f64],
    radius_m: f32,
    angle_rad: f32,
) -> Option<Pose> {
    let valid = |w: f64| w > 0.0 && w.is_finite();
    let mut order: Vec<usize> = (0..poses.len().min(weights.len()))
        .filter(|&i| valid(weights[i]))
        .collect();
    // Heaviest first; equal weights by index, so the result does not depend on sorting.
    order.sort_by(|&a, &b| weights[b].total_cmp(&weights[a]).then(a.cmp(&b)));
    let mut taken = vec![false; poses.len()];
    let mut left: f64 = order.iter().map(|&i| weights[i]).sum();
    let mut best: Option<(f64, Vec<usize>)> = None;
    let mut members = Vec::new();
    for &seed in &order {
        if taken[seed] {
            continue;
        }
        // No cluster of what is left can outweigh the best one.
        if best.as_ref().is_some_and(|(w, _)| *w >= left) {
            break;
        }
        members.clear();
        let centre = poses[seed];
        let mut total = 0.0;
        for &j in &order {
            if !taken[j]
                && poses[j].translation.distance(centre.translation) <= radius_m
                && poses[j].rotation.angle_between(centre.rotation) <= angle_rad
            {
                taken[j] = true;
                members.push(j);
                total += weights[j];
            }
        }
        left -= total;
        if best.as_ref().is_none_or(|(w, _)| total > *w) {
            best = Some((total, members.clone()));
        }
    }
    let (_, members) = best?;
    let (p, w): (Vec<Pose>, Vec<f64>) = members.iter().map(|&i| (poses[i], weights[i])).unzip();
    average_poses(&p, &w)
}

/// The sums behind [`average_poses`]: `(Σ w, Σ w t (metres), the upper triangle of
/// Σ w q qᵀ row by row with q = (x, y, z, w))`, each accumulated in the poses' order,
/// over the weights that are finite and positive.
type Sums = (f64, [f64; 3], [f64; 10]);

/// Computes [`Sums`]. The fourteen sums are independent: they are kept in four vectors of
/// four lanes, each lane one sum with its own products (the total as `w · 1`, which is
/// `w`), so that a vector instruction set adds several at once with the bits of one at a
/// time. The loop is compiled for each [`Isa`](crate::simd::Isa); the variants give the
/// same bits.
struct PoseSums;

/// [`Sums`] on the instructions the caller was compiled for.
#[inline(always)]
fn pose_sums_with(poses: &[Pose], weights: &[f64]) -> Sums {
    // Lanes: [u0 u1 u2 u3], [u4 u5 u6 u9], [u7 u8 t0 t1], [t2 total 0 0].
    let mut acc = [[0.0f64; 4]; 4];
    for (pose, &w) in poses.iter().zip(weights) {
        if !(w > 0.0 && w.is_finite()) {
            continue;
        }
        let q = pose.rotation;
        let (x, y, z, s) = (
            f64::from(q.x),
            f64::from(q.y),
            f64::from(q.z),
            f64::from(q.w),
        );
        let (tx_m, ty_m, tz_m) = (
            f64::from(pose.translation.x),
            f64::from(pose.translation.y),
            f64::from(pose.translation.z),
        );
        let (wx, wy, wz, ws) = (w * x, w * y, w * z, w * s);
        let left = [
            [wx, wx, wx, wx],
            [wy, wy, wy, ws],
            [wz, wz, w, w],
            [w, w, 0.0, 0.0],
        ];
        let right = [
            [x, y, z, s],
            [y, z, s, s],
            [z, s, tx_m, ty_m],
            [tz_m, 1.0, 0.0, 0.0],
        ];
        for ((a, l), r) in acc.iter_mut().zip(&left).zip(&right) {
            for k in 0..4 {
                a[k] += l[k] * r[k];
            }
        }
    }
    let [u0123, u4569, u78_t01, t2_total] = acc;
    (
        t2_total[1],
        [u78_t01[2], u78_t01[3], t2_total[0]],
        [
            u0123[0], u0123[1], u0123[2], u0123[3], u4569[0], u4569[1], u4569[2], u78_t01[0],
            u78_t01[1], u4569[3],
        ],
    )
}

/// [`pose_sums_with`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn pose_sums_avx2(poses: &[Pose], weights: &[f64]) -> Sums {
    pose_sums_with(poses, weights)
}

/// [`pose_sums_with`] compiled for AVX-512.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512dq,avx512vl")]
fn pose_sums_avx512(poses: &[Pose], weights: &[f64]) -> Sums {
    pose_sums_with(poses, weights)
}

impl PoseSums {
    /// The sums on the widest instruction set this CPU has.
    fn of(poses: &[Pose], weights: &[f64]) -> Sums {
        Self::on(crate::simd::Isa::detect(), poses, weights)
    }

    /// The sums on `isa`, which must be one of [`Isa::supported`](crate::simd::Isa).
    #[allow(unsafe_code)] // Calls of functions compiled for instructions the CPU was checked for.
    fn on(isa: crate::simd::Isa, poses: &[Pose], weights: &[f64]) -> Sums {
        use crate::simd::Isa;
        debug_assert!(Isa::supported().contains(&isa), "{isa:?} not supported");
        match isa {
            Isa::Baseline => pose_sums_with(poses, weights),
            // SAFETY: `Isa::Avx2` is only chosen from `Isa::supported`, where the CPU has
            // AVX2.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { pose_sums_avx2(poses, weights) },
            // SAFETY: `Isa::Avx512` is only chosen from `Isa::supported`, where the CPU
            // has AVX2 and the AVX-512 subsets enabled.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { pose_sums_avx512(poses, weights) },
        }
    }
}

/// The weighted mean of poses on SE(3): the weighted mean of translations, and for the
/// rotation the eigenvector of `Σ wᵢ qᵢ qᵢᵀ` with the largest eigenvalue (Markley et al.,
/// "Averaging quaternions", 2007), which is sign-invariant and exact for any spread.
///
/// `weights` need not be normalised; non-positive and non-finite weights are ignored.
/// Returns `None` when no weight is positive.
pub fn average_poses(poses: &[Pose], weights: &[f64]) -> Option<Pose> {
    let (total, t, u) = PoseSums::of(poses, weights);
    if total <= 0.0 {
        return None;
    }
    let m = [
        [u[0], u[1], u[2], u[3]],
        [u[1], u[4], u[5], u[6]],
        [u[2], u[5], u[7], u[8]],
        [u[3], u[6], u[8], u[9]],
    ];
    let q = dominant_eigenvector_sym4(m);
    let rotation = Quat::from_xyzw(q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32);
    let rotation = if rotation.is_finite() && rotation.length_squared() > 0.0 {
        rotation.normalize()
    } else {
        Quat::IDENTITY
    };
    Some(Pose {
        rotation,
        translation: Vec3::new(
            (t[0] / total) as f32,
            (t[1] / total) as f32,
            (t[2] / total) as f32,
        ),
    })
}

/// The unit eigenvector of the largest eigenvalue of a symmetric 4×4 matrix (the first
/// such on a tie), its scalar part (the last entry) made non-negative.
fn dominant_eigenvector_sym4(a: [[f64; 4]; 4]) -> [f64; 4] {
    let (values, v) = symmetric_eigen(a);
    let mut best = 0;
    for (i, &value) in values.iter().enumerate().skip(1) {
        if value > values[best] {
            best = i;
        }
    }
    let mut out = [0, 1, 2, 3].map(|row| v[row][best]);
    // Fix the sign so that the scalar part is non-negative (a canonical representative).
    if out[3] < 0.0 {
        for x in &mut out {
            *x = -*x;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sums of [`average_poses`] one at a time, as they were written before the lanes.
    fn scalar_sums(poses: &[Pose], weights: &[f64]) -> Sums {
        let mut total = 0.0f64;
        let mut t = [0.0f64; 3];
        let mut u = [0.0f64; 10];
        for (pose, &w) in poses.iter().zip(weights) {
            if !(w > 0.0 && w.is_finite()) {
                continue;
            }
            total += w;
            t[0] += w * f64::from(pose.translation.x);
            t[1] += w * f64::from(pose.translation.y);
            t[2] += w * f64::from(pose.translation.z);
            let q = pose.rotation;
            let (x, y, z, s) = (
                f64::from(q.x),
                f64::from(q.y),
                f64::from(q.z),
                f64::from(q.w),
            );
            let (wx, wy, wz, ws) = (w * x, w * y, w * z, w * s);
            u[0] += wx * x;
            u[1] += wx * y;
            u[2] += wx * z;
            u[3] += wx * s;
            u[4] += wy * y;
            u[5] += wy * z;
            u[6] += wy * s;
            u[7] += wz * z;
            u[8] += wz * s;
            u[9] += ws * s;
        }
        (total, t, u)
    }

    #[test]
    fn the_pose_sums_in_lanes_are_the_scalar_sums_bit_for_bit() {
        use rand::SeedableRng;
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(9);
        let poses: Vec<Pose> = (0..1003)
            .map(|i| {
                Pose::new(
                    crate::geometry::uniform_rotation(&mut rng),
                    Vec3::new(i as f32 * 1e-3, -0.3 + (i % 7) as f32 * 0.1, 0.8),
                )
            })
            .collect();
        let mut weights: Vec<f64> = (0..1003).map(|i| 1.0 / (1.0 + (i % 13) as f64)).collect();
        weights[5] = 0.0;
        weights[6] = f64::NAN;
        weights[7] = -1.0;
        weights[8] = f64::INFINITY;
        let bits =
            |(total, t, u): Sums| (total.to_bits(), t.map(f64::to_bits), u.map(f64::to_bits));
        let expected = bits(scalar_sums(&poses, &weights));
        for isa in crate::simd::Isa::supported() {
            assert_eq!(
                bits(PoseSums::on(isa, &poses, &weights)),
                expected,
                "{isa:?}"
            );
        }
    }

    #[test]
    fn compose_with_inverse_is_identity() {
        let p = Pose::new(
            Quat::from_euler(glam::EulerRot::XYZ, 0.3, -1.2, 2.0),
            Vec3::new(0.1, -0.2, 0.7),
        );
        let id = p.compose(&p.inverse());
        assert!(id.translation.length() < 1e-6);
        assert!(id.rotation_angle_to(&Pose::IDENTITY) < 1e-3);
    }

    #[test]
    fn average_of_one_pose_is_that_pose() {
        let p = Pose::new(Quat::from_rotation_y(2.5), Vec3::new(1.0, 2.0, 3.0));
        let avg = average_poses(&[p], &[0.3]).expect("positive weight");
        assert!(avg.rotation_angle_to(&p) < 1e-4);
        assert!(avg.translation_distance_to(&p) < 1e-6);
    }

    #[test]
    fn average_is_sign_invariant_and_symmetric() {
        let a = Pose::new(Quat::from_rotation_z(0.4), Vec3::ZERO);
        let b = Pose::new(-Quat::from_rotation_z(-0.4), Vec3::X);
        let avg = average_poses(&[a, b], &[1.0, 1.0]).expect("positive weights");
        assert!(avg.rotation_angle_to(&Pose::IDENTITY) < 1e-4);
        assert!((avg.translation - Vec3::new(0.5, 0.0, 0.0)).length() < 1e-6);
    }

    #[test]
    fn average_with_no_positive_weight_is_none() {
        let p = Pose::IDENTITY;
        assert!(average_poses(&[p, p], &[0.0, f64::NAN]).is_none());
        assert!(heaviest_cluster_mean(&[p, p], &[0.0, f64::NAN], 0.03, 0.35).is_none());
    }

    #[test]
    fn the_heaviest_cluster_does_not_mix_a_second_mode_in() {
        // 12 particles around the truth (total weight 0.6), 8 around a second hypothesis
        // 6 cm away and turned a quarter about x (0.4), as fresh candidates elsewhere: the
        // mean over all lies between the modes; the cluster mean is the truth's.
        let truth = Pose::new(
            Quat::from_rotation_y(0.4) * Quat::from_rotation_z(0.3),
            Vec3::new(0.1, -0.05, 0.8),
        );
        let flipped = Pose::new(
            truth.rotation * Quat::from_rotation_x(std::f32::consts::FRAC_PI_2),
            truth.translation + Vec3::new(0.06, 0.0, 0.0),
        );
        let jitter = |k: usize| {
            let a = 0.0008 * (k as f32 - 10.0);
            Pose::new(
                Quat::from_rotation_z(a * 5.0) * Quat::from_rotation_x(-a * 3.0),
                Vec3::new(a, -a, 0.5 * a),
            )
        };
        let mut poses = Vec::new();
        let mut weights = Vec::new();
        for k in 0..20 {
            let (base, w) = if k % 5 < 3 {
                (truth, 0.05)
            } else {
                (flipped, 0.05)
            };
            let j = jitter(k);
            poses.push(Pose::new(
                j.rotation * base.rotation,
                base.translation + j.translation,
            ));
            weights.push(w);
        }
        let near: Vec<usize> = (0..20).filter(|k| k % 5 < 3).collect();
        assert_eq!(near.len(), 12);
        let mean = average_poses(&poses, &weights).expect("weights");
        let mode = heaviest_cluster_mean(&poses, &weights, 0.03, 0.35).expect("weights");
        assert!(mean.rotation.angle_between(truth.rotation) > 0.2);
        assert!(mean.translation.distance(truth.translation) > 0.02);
        assert!(mode.rotation.angle_between(truth.rotation) < 0.05);
        assert!(mode.translation.distance(truth.translation) < 0.005);
        let (p, w): (Vec<Pose>, Vec<f64>) = near.iter().map(|&k| (poses[k], weights[k])).unzip();
        assert_eq!(
            Some(mode),
            average_poses(&p, &w),
            "the mean of exactly the 12"
        );
        // Heavier second particles: that cluster wins.
        for (k, w) in weights.iter_mut().enumerate() {
            if k % 5 >= 3 {
                *w = 0.1;
            }
        }
        let mode = heaviest_cluster_mean(&poses, &weights, 0.03, 0.35).expect("weights");
        assert!(mode.rotation.angle_between(flipped.rotation) < 0.05);
    }
}
