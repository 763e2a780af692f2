//! Hypotheses rendered per second by the CPU rasteriser on the reference case: an
//! icosphere of 4 subdivisions (5,120 triangles) stretched to 6 × 10 × 20 cm, random
//! orientations, centred 0.8 m (± 5 cm) in front of the camera, with a focal length such
//! that 0.30 m at 0.8 m spans the crop. `cargo bench --bench render`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // benchmark code

use std::hint::black_box;
use std::time::Duration;

use beliefscope::render::{CpuRenderer, CropCameras, DepthCrops, Renderer, reference_case};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

fn render(c: &mut Criterion) {
    let mut group = c.benchmark_group("cpu_render_5120_triangles");
    for (crop, n) in [(64, 200), (128, 50), (128, 200), (128, 1000), (256, 200)] {
        let (mesh, camera, poses) = reference_case(crop, n, 7);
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
