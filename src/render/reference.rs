//! The renderer's reference benchmark case, shared by `cargo bench` and `beliefscope bench`.

use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::geometry::{PinholeCamera, Pose, uniform_rotation};
use crate::mesh::{TriangleMesh, builtin};

/// The reference case: an icosphere of 4 subdivisions (5,120 triangles) stretched to
/// 6 × 10 × 20 cm, `n` random orientations centred 0.8 m (± 5 cm) in front of the camera,
/// and a `crop × crop` camera whose focal length makes 0.30 m at 0.8 m span the crop.
pub fn reference_case(crop: u32, n: usize, seed: u64) -> (TriangleMesh, PinholeCamera, Vec<Pose>) {
    let mesh = builtin::icosphere(4, Vec3::new(0.06, 0.10, 0.20));
    let f = crop as f32 * 0.8 / 0.30;
    let camera = PinholeCamera {
        fx: f,
        fy: f,
        cx: 0.5 * crop as f32 - 0.5,
        cy: 0.5 * crop as f32 - 0.5,
        width: crop,
        height: crop,
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let poses = (0..n)
        .map(|_| {
            let offset = Vec3::new(
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.05..0.05),
                0.8 + rng.random_range(-0.05..0.05),
            );
            Pose::new(uniform_rotation(&mut rng), offset)
        })
        .collect();
    (mesh, camera, poses)
}
