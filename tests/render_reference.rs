//! The CPU rasteriser against an independent reference: brute-force ray–triangle
//! intersection through every pixel centre, in f64. Masks must agree on ≥ 99.9 % of the
//! pixels and depths within 0.1 mm where both hit, over random poses and three crop sizes.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::geometry::{PinholeCamera, Pose, uniform_rotation};
use beliefscope::mesh::{TriangleMesh, builtin};
use beliefscope::render::{
    CpuRenderer, CropCameras, DepthCrops, PixelRect, Renderer, reference_case,
};
use glam::{DVec3, Vec3};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Depth (along the optical axis) of the nearest intersection of the ray through pixel
/// centre `(x, y)`, by Möller–Trumbore over every triangle; 0 when it misses.
fn ray_cast(mesh: &TriangleMesh, camera: &PinholeCamera, pose: &Pose, x: u32, y: u32) -> f64 {
    let dir = DVec3::new(
        (x as f64 - camera.cx as f64) / camera.fx as f64,
        (y as f64 - camera.cy as f64) / camera.fy as f64,
        1.0,
    );
    let rotation = glam::DQuat::from_xyzw(
        pose.rotation.x as f64,
        pose.rotation.y as f64,
        pose.rotation.z as f64,
        pose.rotation.w as f64,
    )
    .normalize();
    let t = pose.translation.as_dvec3();
    let mut best = f64::INFINITY;
    for tri in &mesh.triangles {
        let [a, b, c] = tri.map(|i| rotation * mesh.positions[i as usize].as_dvec3() + t);
        let (e1, e2) = (b - a, c - a);
        let p = dir.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-15 {
            continue;
        }
        let inv = 1.0 / det;
        let s = -a;
        let u = s.dot(p) * inv;
        if !(0.0..=1.0).contains(&u) {
            continue;
        }
        let q = s.cross(e1);
        let v = dir.dot(q) * inv;
        if v < 0.0 || u + v > 1.0 {
            continue;
        }
        let dist = e2.dot(q) * inv;
        if dist > 0.0 && dist < best {
            best = dist;
        }
    }
    // dir.z = 1, so the ray parameter is the depth.
    if best.is_finite() { best } else { 0.0 }
}

fn meshes() -> Vec<(&'static str, TriangleMesh)> {
    let mut out: Vec<(&'static str, TriangleMesh)> = builtin::NAMES
        .iter()
        .map(|&n| (n, builtin::by_name(n).unwrap()))
        .collect();
    out.push((
        "ellipsoid",
        builtin::icosphere(2, Vec3::new(0.06, 0.10, 0.20)),
    ));
    out
}

/// Depth errors, split by where they occur.
#[derive(Default, Debug)]
struct DepthErrors {
    /// Largest error on pixels whose four neighbours are object pixels too.
    interior: f64,
    /// Largest error on silhouette pixels.
    silhouette: f64,
    /// Silhouette pixels off by more than 0.1 mm.
    silhouette_over: usize,
}

impl DepthErrors {
    fn add(&mut self, error: f64, crop: &[f32], size: u32, x: u32, y: u32) {
        let hit = |dx: i32, dy: i32| {
            let (nx, ny) = (x as i32 + dx, y as i32 + dy);
            nx >= 0
                && ny >= 0
                && nx < size as i32
                && ny < size as i32
                && crop[(ny as u32 * size + nx as u32) as usize] > 0.0
        };
        if hit(1, 0) && hit(-1, 0) && hit(0, 1) && hit(0, -1) {
            self.interior = self.interior.max(error);
        } else {
            self.silhouette = self.silhouette.max(error);
            self.silhouette_over += usize::from(error >= 1e-4);
        }
    }

    /// Every pixel within 0.1 mm (the CPU rasteriser), or, with `silhouette_slack`, the
    /// interior within 0.1 mm and at most 0.1 % of the pixels, all on the silhouette, up
    /// to 1 cm off. A GPU snaps vertices to 1/256 pixel, and at a silhouette the surface is
    /// seen edge-on, so a pixel centre there can land millimetres away in depth.
    fn check(&self, both_hit: usize, silhouette_slack: bool) {
        if silhouette_slack {
            assert!(
                self.interior < 1e-4,
                "interior depth error up to {} m",
                self.interior
            );
            assert!(
                self.silhouette < 0.01,
                "silhouette depth error up to {} m",
                self.silhouette
            );
            assert!(
                (self.silhouette_over as f64) <= 0.001 * both_hit as f64,
                "{} silhouette pixels off by more than 0.1 mm",
                self.silhouette_over
            );
        } else {
            let worst = self.interior.max(self.silhouette);
            assert!(worst < 1e-4, "depth error up to {worst} m");
        }
    }
}

/// Renders random poses of every mesh at three crop sizes with `renderer` and compares
/// every pixel with ray casting.
fn agrees_with_ray_casting(renderer: &mut dyn Renderer, silhouette_slack: bool) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2024);
    let mut crops = DepthCrops::new();
    let (mut pixels, mut mask_disagree, mut both_hit) = (0usize, 0usize, 0usize);
    let mut errors = DepthErrors::default();
    for size in [32u32, 48, 80] {
        for (name, mesh) in meshes() {
            let diameter = mesh.diameter();
            let poses: Vec<Pose> = (0..3)
                .map(|_| {
                    let z = rng.random_range(0.5f32..0.9);
                    let lateral = Vec3::new(
                        rng.random_range(-0.02..0.02),
                        rng.random_range(-0.02..0.02),
                        z,
                    );
                    Pose::new(uniform_rotation(&mut rng), lateral)
                })
                .collect();
            // The crop spans 1.3 object diameters at the hypothesis' depth.
            let cameras: Vec<PinholeCamera> = poses
                .iter()
                .map(|p| {
                    let f = size as f32 * p.translation.z / (1.3 * diameter);
                    PinholeCamera {
                        fx: f,
                        fy: f,
                        cx: 0.5 * size as f32 - 0.5,
                        cy: 0.5 * size as f32 - 0.5,
                        width: size,
                        height: size,
                    }
                })
                .collect();
            renderer
                .render(
                    &mesh,
                    CropCameras::PerHypothesis(&cameras),
                    &poses,
                    &mut crops,
                )
                .unwrap();
            for (i, (pose, camera)) in poses.iter().zip(&cameras).enumerate() {
                let crop = crops.crop(i);
                assert!(
                    crops.mask_count(i) > 0,
                    "{name} at size {size} drew nothing"
                );
                for y in 0..size {
                    for x in 0..size {
                        let reference = ray_cast(&mesh, camera, pose, x, y);
                        let ours = f64::from(crop[(y * size + x) as usize]);
                        pixels += 1;
                        match (reference > 0.0, ours > 0.0) {
                            (true, true) => {
                                both_hit += 1;
                                errors.add((reference - ours).abs(), crop, size, x, y);
                            }
                            (false, false) => {}
                            _ => mask_disagree += 1,
                        }
                    }
                }
            }
        }
    }
    let agreement = 1.0 - mask_disagree as f64 / pixels as f64;
    assert!(
        agreement >= 0.999,
        "mask agreement {agreement:.5} ({mask_disagree} of {pixels})"
    );
    assert!(both_hit > pixels / 10, "only {both_hit} object pixels");
    eprintln!("{}: {errors:?}", renderer.name());
    errors.check(both_hit, silhouette_slack);
}

#[test]
fn cpu_rasteriser_agrees_with_ray_casting() {
    agrees_with_ray_casting(&mut CpuRenderer::new(), false);
}

/// The wgpu renderer, or `None` (with a message) where no adapter exists. With
/// `BELIEFSCOPE_REQUIRE_GPU=1` (set by `.ci/run`, which installs lavapipe) a missing
/// adapter is a failure.
#[cfg(feature = "gpu")]
fn gpu() -> Option<beliefscope::render::WgpuRenderer> {
    match beliefscope::render::WgpuRenderer::new() {
        Ok(r) => {
            eprintln!("wgpu adapter: {}", r.adapter_name());
            Some(r)
        }
        Err(e) if std::env::var("BELIEFSCOPE_REQUIRE_GPU").as_deref() == Ok("1") => {
            panic!("BELIEFSCOPE_REQUIRE_GPU=1 but {e}")
        }
        Err(e) => {
            eprintln!("skipped: {e}");
            None
        }
    }
}

#[cfg(feature = "gpu")]
#[test]
fn wgpu_renderer_agrees_with_ray_casting() {
    let Some(mut renderer) = gpu() else { return };
    agrees_with_ray_casting(&mut renderer, true);
}

#[cfg(feature = "gpu")]
#[test]
fn wgpu_and_cpu_give_the_same_depth_on_large_batches() {
    let Some(mut gpu) = gpu() else { return };
    let mesh = builtin::icosphere(3, Vec3::new(0.06, 0.10, 0.20));
    for (size, n) in [(64u32, 300usize), (128, 40)] {
        let camera = PinholeCamera {
            fx: size as f32 * 0.8 / 0.3,
            fy: size as f32 * 0.8 / 0.3,
            cx: 0.5 * size as f32 - 0.5,
            cy: 0.5 * size as f32 - 0.5,
            width: size,
            height: size,
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(u64::from(size));
        let poses: Vec<Pose> = (0..n)
            .map(|_| Pose::new(uniform_rotation(&mut rng), Vec3::new(0.0, 0.0, 0.8)))
            .collect();
        let (mut a, mut b) = (DepthCrops::new(), DepthCrops::new());
        CpuRenderer::new()
            .render(&mesh, CropCameras::Shared(&camera), &poses, &mut a)
            .unwrap();
        gpu.render(&mesh, CropCameras::Shared(&camera), &poses, &mut b)
            .unwrap();
        let (mut disagree, mut both_hit) = (0usize, 0usize);
        let mut errors = DepthErrors::default();
        for i in 0..n {
            for (k, (x, y)) in a.crop(i).iter().zip(b.crop(i)).enumerate() {
                match (*x > 0.0, *y > 0.0) {
                    (true, true) => {
                        both_hit += 1;
                        let (px, py) = (k as u32 % size, k as u32 / size);
                        errors.add(f64::from((x - y).abs()), a.crop(i), size, px, py);
                    }
                    (false, false) => {}
                    _ => disagree += 1,
                }
            }
        }
        let total = n * (size * size) as usize;
        assert!(
            (disagree as f64) < 0.001 * total as f64,
            "{disagree} of {total} mask pixels differ"
        );
        eprintln!("wgpu vs cpu, {n} crops of {size}: {errors:?}");
        errors.check(both_hit, true);
    }
}

#[test]
fn rendering_is_identical_on_one_and_two_threads_and_reuses_buffers() {
    let mesh = builtin::by_name("mug").unwrap();
    let camera = PinholeCamera {
        fx: 300.0,
        fy: 300.0,
        cx: 32.0,
        cy: 32.0,
        width: 64,
        height: 64,
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    let poses: Vec<Pose> = (0..37)
        .map(|_| Pose::new(uniform_rotation(&mut rng), Vec3::new(0.0, 0.0, 0.7)))
        .collect();
    let render = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut crops = DepthCrops::new();
            CpuRenderer::new()
                .render(&mesh, CropCameras::Shared(&camera), &poses, &mut crops)
                .unwrap();
            crops
        })
    };
    assert_eq!(render(1), render(2));
    // A smaller batch into the same buffer leaves no stale crops behind.
    let mut crops = render(2);
    CpuRenderer::new()
        .render(&mesh, CropCameras::Shared(&camera), &poses[..3], &mut crops)
        .unwrap();
    assert_eq!(crops.len(), 3);
    assert_eq!(crops.crop(0), render(1).crop(0));
}

#[test]
fn bad_requests_are_errors() {
    let mesh = builtin::by_name("box").unwrap();
    let camera = PinholeCamera {
        fx: 300.0,
        fy: 300.0,
        cx: 32.0,
        cy: 32.0,
        width: 64,
        height: 64,
    };
    let mut crops = DepthCrops::new();
    let mut r = CpuRenderer::new();
    let nan = Pose::new(glam::Quat::IDENTITY, Vec3::new(0.0, f32::NAN, 1.0));
    assert!(
        r.render(&mesh, CropCameras::Shared(&camera), &[nan], &mut crops)
            .is_err()
    );
    let ok = Pose::from_translation(Vec3::new(0.0, 0.0, 1.0));
    assert!(
        r.render(
            &mesh,
            CropCameras::PerHypothesis(&[camera]),
            &[ok, ok],
            &mut crops
        )
        .is_err()
    );
    let small = PinholeCamera {
        width: 32,
        ..camera
    };
    assert!(
        r.render(
            &mesh,
            CropCameras::PerHypothesis(&[camera, small]),
            &[ok, ok],
            &mut crops
        )
        .is_err()
    );
    // Behind the camera: nothing is drawn, nothing fails.
    let behind = Pose::from_translation(Vec3::new(0.0, 0.0, -1.0));
    r.render(&mesh, CropCameras::Shared(&camera), &[behind], &mut crops)
        .unwrap();
    assert_eq!(crops.mask_count(0), 0);
}

#[test]
fn the_fused_render_hands_each_hypothesis_the_crop_render_would_give() {
    let (mesh, camera, poses) = reference_case(64, 37, 11);
    let mut crops = DepthCrops::new();
    let renderer = CpuRenderer::new();
    renderer
        .clone()
        .render(&mesh, CropCameras::Shared(&camera), &poses, &mut crops)
        .unwrap();
    let mut fused: Vec<(Vec<f32>, Option<PixelRect>)> = vec![(Vec::new(), None); poses.len()];
    // The per-worker state counts the crops each worker saw.
    renderer
        .render_reduce(
            &mesh,
            CropCameras::Shared(&camera),
            &poses,
            &mut fused,
            |seen: &mut usize, _, crop| {
                *seen += 1;
                assert_eq!(crop.width, 64);
                (crop.depth_m.to_vec(), crop.drawn)
            },
        )
        .unwrap();
    let mut drawn_somewhere = 0;
    for (i, (crop, drawn)) in fused.iter().enumerate() {
        assert_eq!(crop.as_slice(), crops.crop(i), "hypothesis {i}");
        // Every object pixel lies in the rectangle handed over with the crop.
        for (k, &d) in crop.iter().enumerate() {
            let (x, y) = (k % 64, k / 64);
            let inside =
                drawn.is_some_and(|r| (r.x0..=r.x1).contains(&x) && (r.y0..=r.y1).contains(&y));
            assert!(
                d == 0.0 || inside,
                "hypothesis {i}: pixel ({x}, {y}) outside {drawn:?}"
            );
        }
        assert_eq!(drawn.is_none(), crops.mask_count(i) == 0, "hypothesis {i}");
        drawn_somewhere += usize::from(drawn.is_some_and(|r| r.x1 - r.x0 < 63 || r.y1 - r.y0 < 63));
    }
    assert!(
        drawn_somewhere > 0,
        "no crop is drawn in less than the whole crop"
    );
    let mut short = vec![0usize; 3];
    assert!(
        renderer
            .render_reduce(
                &mesh,
                CropCameras::Shared(&camera),
                &poses,
                &mut short,
                |_: &mut (), _, c| c.depth_m.len()
            )
            .is_err()
    );
}

#[test]
fn every_instruction_set_gives_the_same_depth_bit_for_bit() {
    // The reference case and a mug close up (large triangles, drawn row by row), at three
    // crop sizes, including one whose width is not a multiple of the block width.
    let renderers = CpuRenderer::every_instruction_set();
    let names: Vec<_> = renderers.iter().map(|r| r.instructions()).collect();
    println!("instruction sets on this CPU: {names:?}");
    assert_eq!(names.last(), Some(&"baseline"));
    let mut cases: Vec<_> = [37u32, 64, 128]
        .into_iter()
        .map(|crop| reference_case(crop, 60, 11))
        .collect();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
    let close = PinholeCamera {
        fx: 900.0,
        fy: 900.0,
        cx: 60.0,
        cy: 50.0,
        width: 121,
        height: 99,
    };
    let poses = (0..20)
        .map(|_| Pose::new(uniform_rotation(&mut rng), Vec3::new(0.01, -0.02, 0.5)))
        .collect();
    cases.push((builtin::by_name("mug").unwrap(), close, poses));
    for (mesh, camera, poses) in cases {
        let crop = camera.width;
        let mut baseline = DepthCrops::new();
        CpuRenderer::baseline()
            .render(&mesh, CropCameras::Shared(&camera), &poses, &mut baseline)
            .unwrap();
        let mut fast = DepthCrops::new();
        for renderer in &renderers {
            renderer
                .clone()
                .render(&mesh, CropCameras::Shared(&camera), &poses, &mut fast)
                .unwrap();
            for i in 0..poses.len() {
                let same = bit_identical(fast.crop(i), baseline.crop(i));
                assert!(
                    same,
                    "{}, crop {crop} px, hypothesis {i}: the depths differ",
                    renderer.instructions()
                );
            }
        }
        assert!(fast.mask_count(0) > 0, "nothing drawn at {crop} px");
    }
}

#[test]
fn a_reused_buffer_holds_exactly_what_a_fresh_one_would() {
    // Each slot is cleared only where its previous render drew: render one batch, then
    // another with other poses (some far off to the side, some behind the camera) into
    // the same buffer, and compare with a fresh buffer; then the first batch again.
    let (mesh, camera, first) = reference_case(96, 40, 3);
    let (_, _, mut second) = reference_case(96, 40, 4);
    for (k, pose) in second.iter_mut().enumerate() {
        match k % 4 {
            0 => pose.translation.x += 0.12,
            1 => pose.translation.z = -0.5,
            _ => {}
        }
    }
    let fresh = |poses: &[Pose]| {
        let mut crops = DepthCrops::new();
        CpuRenderer::new()
            .render(&mesh, CropCameras::Shared(&camera), poses, &mut crops)
            .unwrap();
        crops
    };
    let mut reused = fresh(&first);
    let mut r = CpuRenderer::new();
    r.render(&mesh, CropCameras::Shared(&camera), &second, &mut reused)
        .unwrap();
    assert_eq!(reused, fresh(&second));
    r.render(&mesh, CropCameras::Shared(&camera), &first, &mut reused)
        .unwrap();
    assert_eq!(reused, fresh(&first));
    // Writing through the public buffer makes the renderer clear everything next time.
    reused.depth_m_mut().fill(7.0);
    r.render(&mesh, CropCameras::Shared(&camera), &first, &mut reused)
        .unwrap();
    assert_eq!(reused, fresh(&first));
}

#[test]
fn an_oversized_crop_is_an_error() {
    let (mesh, camera, poses) = reference_case(64, 2, 1);
    let huge = PinholeCamera {
        width: beliefscope::render::MAX_CROP_PX + 1,
        ..camera
    };
    let err = CpuRenderer::new()
        .render(
            &mesh,
            CropCameras::Shared(&huge),
            &poses,
            &mut DepthCrops::new(),
        )
        .unwrap_err();
    assert!(err.to_string().contains("larger than"), "{err}");
}

#[test]
fn culling_groups_that_face_away_changes_no_pixel() {
    // The icosphere's consecutive triangles are neighbours, so whole groups of them are
    // culled when they face away; shuffled, no group has a narrow normal cone and nothing
    // is culled early. The depth must be the same bit for bit: the z-buffer keeps the
    // largest 1/z whatever the order.
    let (mesh, camera, poses) = reference_case(128, 80, 21);
    let mut shuffled = mesh.clone();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    for i in (1..shuffled.triangles.len()).rev() {
        let j = rng.random_range(0..=i);
        shuffled.triangles.swap(i, j);
    }
    let render = |mesh: &TriangleMesh| {
        let mut crops = DepthCrops::new();
        CpuRenderer::new()
            .render(mesh, CropCameras::Shared(&camera), &poses, &mut crops)
            .unwrap();
        crops
    };
    let (ordered, unordered) = (render(&mesh), render(&shuffled));
    for i in 0..poses.len() {
        let same = bit_identical(ordered.crop(i), unordered.crop(i));
        assert!(same, "hypothesis {i}: culling changed the depth");
    }
}

/// Whether two depth crops are the same bit for bit (and of the same size).
fn bit_identical(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}
