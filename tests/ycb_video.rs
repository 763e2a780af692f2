//! The YCB-Video reader on the real frames in `../shared/data/ycbv` (skipped with a
//! message where that folder is absent): layout, conventions, and two independent checks
//! of the ground truth against the images (projected model points on their own label,
//! and rendered depth against measured depth).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use std::path::PathBuf;

use beliefscope::dataset::ycb::{YcbVideoScene, ycb_class_index};
use beliefscope::dataset::{Frame, Sequence};
use beliefscope::mesh::{load_obj, load_xyz};
use beliefscope::render::{CpuRenderer, CropCameras, DepthCrops, Renderer};

fn data_dir() -> Option<PathBuf> {
    common::shared_path("data/ycbv/scenes")?;
    common::shared_path("data/ycbv")
}

fn scene(name: &str) -> Option<YcbVideoScene> {
    data_dir()?;
    let dir = common::shared_path(&format!("data/ycbv/scenes/{name}"))?;
    Some(YcbVideoScene::open(&dir, None).expect("scene opens"))
}

fn frame_by_id(scene: &YcbVideoScene, id: u32) -> Frame {
    let index = (0..scene.len())
        .find(|&i| scene.frame_id(i) == Some(id))
        .expect("frame id");
    scene.frame(index).expect("frame reads")
}

#[test]
fn scene_0001_frame_1_reads_with_the_dataset_conventions() {
    let Some(scene) = scene("0001") else { return };
    assert_eq!(scene.len(), 20);
    let names: Vec<&str> = scene.objects().iter().map(|o| o.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "002_master_chef_can",
            "003_cracker_box",
            "004_sugar_box",
            "006_mustard_bottle"
        ]
    );
    let f = scene.frame(0).unwrap();
    let c = f.camera;
    assert_eq!((c.width, c.height), (640, 480));
    assert!((c.fx - 1066.778).abs() < 1e-3 && (c.fy - 1067.487).abs() < 1e-3);
    assert!((c.cx - 312.9869).abs() < 1e-3 && (c.cy - 241.3109).abs() < 1e-3);
    let depth = f.depth.as_ref().unwrap();
    let valid: Vec<f32> = depth
        .depth_m()
        .iter()
        .copied()
        .filter(|d| *d > 0.0)
        .collect();
    assert!(valid.len() > 640 * 480 / 2);
    let mean = valid.iter().sum::<f32>() / valid.len() as f32;
    assert!(
        (0.4..2.5).contains(&mean),
        "mean depth {mean} m: wrong depth scale"
    );
    assert_eq!(f.ground_truth.len(), 4);
    for gt in &f.ground_truth {
        let t = gt.camera_from_object.translation;
        assert!(t.z > 0.3 && t.z < 2.0, "{}: {t}", gt.object);
        assert!(
            f.detection(&gt.object).is_some(),
            "no box for {}",
            gt.object
        );
    }
    assert_eq!(f.detection("003_cracker_box").unwrap().bbox.x1, 159.20);
}

/// (scene, object, lowest and highest on-label share in percent over frames 1 and 20).
const ON_LABEL: [(&str, &str, f64, f64); 9] = [
    ("0001", "002_master_chef_can", 98.0, 99.0),
    ("0001", "004_sugar_box", 97.0, 98.0),
    ("0001", "003_cracker_box", 85.0, 86.0),
    ("0002", "008_pudding_box", 95.0, 95.0),
    ("0002", "010_potted_meat_can", 97.0, 98.0),
    ("0002", "011_banana", 94.0, 94.0),
    ("0002", "036_wood_block", 59.0, 59.0),
    ("0049", "004_sugar_box", 97.0, 98.0),
    ("0049", "024_bowl", 31.0, 31.0),
];

#[test]
fn projected_model_points_land_on_their_own_label() {
    let Some(root) = data_dir() else { return };
    for (scene_name, object, lo, hi) in ON_LABEL {
        let Some(scene) = scene(scene_name) else {
            continue;
        };
        let points = load_xyz(&root.join("models").join(object).join("points.xyz")).unwrap();
        let class = ycb_class_index(object).unwrap();
        for id in [1, 20] {
            let f = frame_by_id(&scene, id);
            let pose = f.ground_truth(object).unwrap();
            let labels = f.labels.as_ref().unwrap();
            // Among the points that project into the image (objects may leave it).
            let pixels: Vec<(u32, u32)> = points
                .iter()
                .filter_map(|p| f.camera.project(pose.transform_point(*p)))
                .filter_map(|px| f.camera.pixel_of(px))
                .collect();
            let on_label = pixels
                .iter()
                .filter(|(x, y)| labels.at(*x, *y) == Some(class))
                .count();
            let share = 100.0 * on_label as f64 / pixels.len() as f64;
            eprintln!(
                "{scene_name} {object} frame {id}: {share:.1} % of {} in-image points on label",
                pixels.len()
            );
            assert!(
                share >= lo - 2.0 && share <= hi + 2.0,
                "{scene_name} {object} frame {id}: {share:.1} % on label, expected {lo}–{hi} %"
            );
        }
    }
}

#[test]
fn rendered_depth_at_the_ground_truth_matches_the_measured_depth() {
    let Some(root) = data_dir() else { return };
    let mut renderer = CpuRenderer::new();
    let mut crops = DepthCrops::new();
    for (scene_name, object, _, _) in ON_LABEL {
        let Some(scene) = scene(scene_name) else {
            continue;
        };
        let mesh = load_obj(&root.join("models").join(object).join("textured_simple.obj")).unwrap();
        let class = ycb_class_index(object).unwrap();
        for id in [1, 20] {
            let f = frame_by_id(&scene, id);
            let pose = *f.ground_truth(object).unwrap();
            renderer
                .render(&mesh, CropCameras::Shared(&f.camera), &[pose], &mut crops)
                .unwrap();
            let rendered = crops.crop(0);
            let labels = f.labels.as_ref().unwrap();
            let observed = f.depth.as_ref().unwrap().depth_m();
            let mut gaps: Vec<f32> = labels
                .labels
                .iter()
                .zip(rendered.iter().zip(observed))
                .filter(|(l, (r, o))| **l == class && **r > 0.0 && **o > 0.0)
                .map(|(_, (r, o))| (r - o).abs())
                .collect();
            assert!(
                gaps.len() > 100,
                "{scene_name} {object} frame {id}: {} pixels",
                gaps.len()
            );
            let mid = gaps.len() / 2;
            let median = *gaps.select_nth_unstable_by(mid, f32::total_cmp).1;
            eprintln!(
                "{scene_name} {object} frame {id}: median rendered-depth gap {median} m over {mid}×2 px"
            );
            assert!(
                median < 0.02,
                "{scene_name} {object} frame {id}: median gap {median} m"
            );
        }
    }
}

/// The meta files read for their four variables alone (`vertmap` neither inflated nor
/// converted) give those variables exactly as a whole read does, in every scene.
#[test]
fn meta_files_read_for_some_variables_give_them_as_a_whole_read_does() {
    use beliefscope::dataset::mat::{read_mat, read_mat_where};
    let Some(dir) = data_dir() else { return };
    let wanted = ["intrinsic_matrix", "factor_depth", "cls_indexes", "poses"];
    let mut files = 0;
    for scene in std::fs::read_dir(dir.join("scenes")).unwrap() {
        for file in std::fs::read_dir(scene.unwrap().path()).unwrap() {
            let path = file.unwrap().path();
            if !path.to_string_lossy().ends_with("-meta.mat") {
                continue;
            }
            let bytes = std::fs::read(&path).unwrap();
            let whole = read_mat(&bytes).unwrap();
            assert!(whole.iter().any(|a| a.name == "vertmap"), "{path:?}");
            let expected: Vec<_> = whole
                .into_iter()
                .filter(|a| wanted.contains(&a.name.as_str()))
                .collect();
            assert_eq!(expected.len(), wanted.len(), "{path:?}");
            let some = read_mat_where(&bytes, |name| wanted.contains(&name)).unwrap();
            assert_eq!(some, expected, "{path:?}");
            files += 1;
        }
    }
    assert!(files >= 3, "{files} meta files");
}

/// A frame's images decoded in parallel are those the loaders give one after the other.
#[test]
fn frame_images_read_in_parallel_are_those_read_one_by_one() {
    use beliefscope::dataset::{
        load_depth_png_with_source, load_frame_pngs, load_label_png, load_rgb_png_with_source,
    };
    let Some(dir) = common::shared_path("data/ycbv/scenes/0001") else {
        return;
    };
    let scene = YcbVideoScene::open(&dir, None).unwrap();
    let meta = scene.meta(0).unwrap();
    let id = scene.frame_id(0).unwrap();
    let path = |suffix: &str| dir.join(format!("{id:06}-{suffix}"));
    let all = load_frame_pngs(
        &path("color.png"),
        &path("depth.png"),
        meta.factor_depth,
        &path("label.png"),
    )
    .unwrap();
    let (rgb, rgb_png) = load_rgb_png_with_source(&path("color.png"), None).unwrap();
    let size = Some((rgb.width, rgb.height));
    let (depth, depth_png) =
        load_depth_png_with_source(&path("depth.png"), meta.factor_depth, size).unwrap();
    let labels = load_label_png(&path("label.png"), size).unwrap();
    assert_eq!(all.rgb, (rgb, rgb_png));
    assert_eq!(all.depth, (depth, depth_png));
    assert_eq!(all.labels, labels);
    // A missing file is an error that names it.
    let error = load_frame_pngs(
        &path("color.png"),
        &path("depth.png"),
        meta.factor_depth,
        &common::shared_path("data/ycbv/scenes/0001")
            .unwrap()
            .join("no-such-label.png"),
    )
    .unwrap_err()
    .to_string();
    assert!(error.contains("no-such-label.png"), "{error}");
}
