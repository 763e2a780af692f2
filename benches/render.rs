//! Hypotheses rendered per second by the CPU rasteriser on the reference case: an
//! icosphere of 4 subdivisions (5,120 triangles) stretched to 6 × 10 × 20 cm, random
//! orientations, centred 0.8 m (± 5 cm) in front of the camera, with a focal length such
//! that 0.30 m at 0.8 m spans the crop. `cargo bench --bench render`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // benchmark code

use std::hint::black_box;
use std::time::Duration;

use beliefscope::geometry::{PinholeCamera, Pose, uniform_rotation};
use beliefscope::mesh::builtin;
use beliefscope::render::{CpuRenderer, CropCameras, DepthCrops, Renderer};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

fn reference_case(crop: u32, n: usize) -> (PinholeCamera, Vec<Pose>) {
    let f = crop as f32 * 0.8 / 0.30;
    let camera = PinholeCamera {
        fx: f,
        fy: f,
        cx: 0.5 * crop as f32,
        cy: 0.5 * crop as f32,
        width: crop,
        height: crop,
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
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
    (camera, poses)
}

fn render(c: &mut Criterion) {
    let mesh = builtin::icosphere(4, Vec3::new(0.06, 0.10, 0.20));
    let mut group = c.benchmark_group("cpu_render_5120_triangles");
    for (crop, n) in [(64, 200), (128, 50), (128, 200), (128, 1000), (256, 200)] {
        let (camera, poses) = reference_case(crop, n);
        let mut out = DepthCrops::new();
        let mut renderer = CpuRenderer::new();
        group.throughput(Throughput::Elements(n as u64));
        group.bench_function(BenchmarkId::new(format!("crop{crop}"), n), |b| {
            b.iter(|| {
                renderer
                    .render(
                        &mesh,
                        CropCameras::Shared(&camera),
                        black_box(&poses),
                        &mut out,
                    )
                    .unwrap();
                black_box(out.len())
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    targets = render
}
criterion_main!(benches);
