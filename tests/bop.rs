//! The BOP layout: a scene written by hand from the format's documentation reads with its
//! conventions (millimetres, row-major matrices, `depth_scale`, sparse image ids); what
//! the generator writes, the reader reads back; an RGB-only release (no `depth/`) is
//! handled; bad files are named; PLY models in ASCII and binary.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use std::path::{Path, PathBuf};
use std::process::Command;

use beliefscope::dataset::Sequence;
use beliefscope::dataset::bop::{BopScene, write_bop_scene};
use beliefscope::dataset::synth::{SynthScenario, SynthSequence};
use beliefscope::mesh::{builtin, load_ply, write_ply};

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("beliefscope-bop-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes the first `n` frames of a built-in sequence; returns it and the scene folder.
fn written(tag: &str, name: &str, n: usize) -> (SynthSequence, PathBuf, PathBuf) {
    let dir = scratch(tag);
    let seq = SynthSequence::new(SynthScenario::named(name).unwrap()).unwrap();
    let objects: Vec<_> = seq
        .objects()
        .iter()
        .map(|o| (o.name.clone(), seq.mesh(&o.name).unwrap().clone()))
        .collect();
    let scene = dir.join("test/000000");
    let count = write_bop_scene(
        &scene,
        &dir.join("models"),
        &objects,
        (0..n).map(|i| seq.frame(i)),
    )
    .unwrap();
    assert_eq!(count, n);
    (seq, scene, dir)
}

#[test]
fn written_frames_read_back_the_same() {
    let (seq, scene_dir, dir) = written("roundtrip", "occluded-mug", 4);
    let scene = BopScene::open(&scene_dir, None).unwrap();
    assert_eq!(scene.len(), 4);
    assert_eq!(scene.objects()[0].name, "obj_000001");
    assert!(scene.has_depth());
    for i in 0..4 {
        let (a, b) = (seq.frame(i).unwrap(), scene.frame(i).unwrap());
        assert_eq!(a.camera, b.camera);
        assert_eq!(a.rgb, b.rgb);
        let (da, db) = (a.depth.as_ref().unwrap(), b.depth.as_ref().unwrap());
        assert!(
            da.depth_m()
                .iter()
                .zip(db.depth_m())
                .all(|(x, y)| (x - y).abs() < 1e-4)
        );
        let (ta, tb) = (
            a.ground_truth[0].camera_from_object,
            b.ground_truth[0].camera_from_object,
        );
        assert!(ta.translation_distance_to(&tb) < 1e-6 && ta.rotation_angle_to(&tb) < 1e-3);
        let (ba, bb) = (
            a.detection("mug").unwrap().bbox,
            b.detection("obj_000001").unwrap().bbox,
        );
        assert!(
            (ba.x1 - bb.x1).abs() < 1e-3 && (ba.y2 - bb.y2).abs() < 1e-3,
            "{ba:?} vs {bb:?}"
        );
        let (la, lb) = (a.labels.as_ref().unwrap(), b.labels.as_ref().unwrap());
        assert!(
            la.labels
                .iter()
                .zip(&lb.labels)
                .all(|(x, y)| (*x == 1) == (*y == 1))
        );
    }
    let info = scene
        .model_info("obj_000001")
        .unwrap()
        .expect("models_info.json entry");
    let mug = builtin::by_name("mug").unwrap();
    assert!((info.diameter - f64::from(mug.diameter()) * 1000.0).abs() < 1e-3);
    assert!(!info.is_symmetric());
    let model = load_ply(&scene.model_path("obj_000001"), 0.001).unwrap();
    assert_eq!(model.mesh.triangles, mug.triangles);
    assert!(
        model
            .mesh
            .positions
            .iter()
            .zip(&mug.positions)
            .all(|(a, b)| a.distance(*b) < 1e-6)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_release_without_depth_is_rgb_only_and_rgbd_runs_say_so() {
    let (_, scene_dir, dir) = written("rgbonly", "can-pole", 2);
    std::fs::remove_dir_all(scene_dir.join("depth")).unwrap();
    let scene = BopScene::open(&scene_dir, None).unwrap();
    assert!(!scene.has_depth());
    assert!(scene.frame(0).unwrap().depth.is_none());
    let out = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
        .args([
            "run",
            "--sequence",
            scene_dir.to_str().unwrap(),
            "--tracker",
            "chpf",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("RGB-only"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_files_are_named() {
    let (_, scene_dir, dir) = written("bad", "can-pole", 2);
    let gt = scene_dir.join("scene_gt.json");
    let text = std::fs::read_to_string(&gt).unwrap();
    std::fs::write(&gt, &text[..text.len() / 2]).unwrap();
    let e = BopScene::open(&scene_dir, None).unwrap_err().to_string();
    assert!(e.contains("scene_gt.json"), "{e}");
    std::fs::write(&gt, text).unwrap();
    std::fs::remove_file(scene_dir.join("rgb/000001.png")).unwrap();
    let scene = BopScene::open(&scene_dir, None).unwrap();
    let e = scene.frame(1).unwrap_err().to_string();
    assert!(e.contains("000001.png"), "{e}");
    let missing = BopScene::open(Path::new("no/such/bop/scene"), None)
        .unwrap_err()
        .to_string();
    assert!(
        missing.contains("no/such/bop/scene/scene_gt.json"),
        "{missing}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ascii_ply_with_colours_and_quads_reads() {
    let dir = scratch("ply");
    let path = dir.join("quad.ply");
    std::fs::write(
        &path,
        "ply\nformat ascii 1.0\ncomment a unit square in mm\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 255 0 0\n1000 0 0 0 255 0\n1000 1000 0 0 0 255\n0 1000 0 9 9 9\n4 0 1 2 3\n",
    )
    .unwrap();
    let ply = load_ply(&path, 0.001).unwrap();
    assert_eq!(ply.mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    assert!((ply.mesh.positions[2] - glam::Vec3::new(1.0, 1.0, 0.0)).length() < 1e-6);
    assert_eq!(ply.colors.as_ref().unwrap()[3], [9, 9, 9]);
    // Binary round trip with colours.
    let out = dir.join("quad-bin.ply");
    write_ply(&out, &ply.mesh, ply.colors.as_deref(), 0.001).unwrap();
    assert_eq!(load_ply(&out, 0.001).unwrap(), ply);
    // Truncated bodies are named.
    let bytes = std::fs::read(&out).unwrap();
    std::fs::write(&out, &bytes[..bytes.len() - 5]).unwrap();
    let e = load_ply(&out, 0.001).unwrap_err().to_string();
    assert!(e.contains("quad-bin.ply") && e.contains("truncated"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

// A BOP scene written by hand from the format's documentation (bop_toolkit,
// `docs/bop_datasets_format.md`), not by our writer: three images with sparse ids 3, 7
// and 12, listed out of order in `scene_camera.json`; `cam_K` and `cam_R_m2c` row-major;
// `cam_t_m2c` and the model in millimetres; `depth_scale` 0.1 mm per unit on two images
// and 1 mm on the third; `bbox_visib` as `[x, y, width, height]` of the visible pixels
// with `(x, y)` the top-left pixel; masks `mask_visib/IMID_GTIDX.png`; a second object
// annotated but not visible; an ASCII PLY model with normals and colours.

const HAND_W: u32 = 40;
const HAND_H: u32 = 30;

/// Image ids, in the order the scene's frames must come.
const HAND_IDS: [u32; 3] = [3, 7, 12];

const HAND_CAMERA: &str = r#"{
  "12": {"cam_K": [600.0, 0.0, 18.5, 0.0, 610.0, 16.0, 0.0, 0.0, 1.0], "depth_scale": 1.0},
  "3": {"cam_K": [572.4114, 0.0, 20.25, 0.0, 573.57043, 14.75, 0.0, 0.0, 1.0], "depth_scale": 0.1},
  "7": {"cam_K": [572.4114, 0.0, 20.25, 0.0, 573.57043, 14.75, 0.0, 0.0, 1.0], "depth_scale": 0.1}
}"#;

const HAND_GT: &str = r#"{
  "3": [{"cam_R_m2c": [0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0], "cam_t_m2c": [100.0, -50.0, 800.0], "obj_id": 5}],
  "7": [{"cam_R_m2c": [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0], "cam_t_m2c": [-20.5, 30.0, 950.0], "obj_id": 5}],
  "12": [
    {"cam_R_m2c": [0.79204, -0.376535, 0.480515, 0.480515, 0.870025, -0.110282, -0.376535, 0.318243, 0.870025], "cam_t_m2c": [5.0, 12.5, 1234.0], "obj_id": 5},
    {"cam_R_m2c": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "cam_t_m2c": [-60.0, 0.0, 1100.0], "obj_id": 2}
  ]
}"#;

const HAND_GT_INFO: &str = r#"{
  "3": [{"bbox_obj": [9, 4, 12, 12], "bbox_visib": [10, 5, 10, 10], "px_count_all": 144, "px_count_valid": 144, "px_count_visib": 100, "visib_fract": 0.694}],
  "7": [{"bbox_obj": [4, 8, 27, 13], "bbox_visib": [4, 8, 27, 13], "px_count_all": 351, "px_count_valid": 351, "px_count_visib": 351, "visib_fract": 1.0}],
  "12": [
    {"bbox_obj": [0, 0, 12, 6], "bbox_visib": [0, 0, 10, 5], "px_count_all": 72, "px_count_valid": 72, "px_count_visib": 50, "visib_fract": 0.694},
    {"bbox_obj": [30, 20, 5, 5], "bbox_visib": [-1, -1, 0, 0], "px_count_all": 25, "px_count_valid": 25, "px_count_visib": 0, "visib_fract": 0.0}
  ]
}"#;

/// The cam_K, depth_scale, cam_R_m2c and cam_t_m2c of object 5, and its visible
/// rectangle `[x, y, w, h]`, per image, as the files above say.
struct HandImage {
    id: u32,
    k: [f64; 9],
    depth_scale: f64,
    r: [f64; 9],
    t_mm: [f64; 3],
    visib: [u32; 4],
}

fn hand_images() -> [HandImage; 3] {
    let k = [572.4114, 0.0, 20.25, 0.0, 573.57043, 14.75, 0.0, 0.0, 1.0];
    [
        HandImage {
            id: 3,
            k,
            depth_scale: 0.1,
            r: [0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0],
            t_mm: [100.0, -50.0, 800.0],
            visib: [10, 5, 10, 10],
        },
        HandImage {
            id: 7,
            k,
            depth_scale: 0.1,
            r: [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            t_mm: [-20.5, 30.0, 950.0],
            visib: [4, 8, 27, 13],
        },
        HandImage {
            id: 12,
            k: [600.0, 0.0, 18.5, 0.0, 610.0, 16.0, 0.0, 0.0, 1.0],
            depth_scale: 1.0,
            r: [
                0.79204, -0.376535, 0.480515, 0.480515, 0.870025, -0.110282, -0.376535, 0.318243,
                0.870025,
            ],
            t_mm: [5.0, 12.5, 1234.0],
            visib: [0, 0, 10, 5],
        },
    ]
}

const HAND_MODELS_INFO: &str = r#"{
  "2": {"diameter": 50.0, "min_x": -25.0, "min_y": -25.0, "min_z": -10.0, "size_x": 50.0, "size_y": 50.0, "size_z": 20.0,
        "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]},
  "5": {"diameter": 128.062485, "min_x": -50.0, "min_y": -40.0, "min_z": -30.0, "size_x": 100.0, "size_y": 80.0, "size_z": 60.0}
}"#;

/// Object 5: a tetrahedron in millimetres, with the normals and colours BOP models carry.
const HAND_PLY: &str = "ply
format ascii 1.0
comment written by hand: a tetrahedron in millimetres
element vertex 4
property float x
property float y
property float z
property float nx
property float ny
property float nz
property uchar red
property uchar green
property uchar blue
element face 4
property list uchar int vertex_indices
end_header
-50 -40 -30 -0.577 -0.577 -0.577 200 30 30
50 -40 -30 0.8 -0.4 -0.4 200 30 30
-50 40 -30 -0.4 0.8 -0.4 200 30 30
-50 -40 30 -0.4 -0.4 0.8 200 30 30
3 0 2 1
3 0 1 3
3 0 3 2
3 1 2 3
";

/// Object 5's vertices, metres.
const HAND_VERTICES_M: [[f32; 3]; 4] = [
    [-0.05, -0.04, -0.03],
    [0.05, -0.04, -0.03],
    [-0.05, 0.04, -0.03],
    [-0.05, -0.04, 0.03],
];

/// The stored depth value at `(x, y)` of image `id` (0 at the top-left corner: missing).
fn hand_depth_value(id: u32, x: u32, y: u32) -> u16 {
    if (x, y) == (0, 0) {
        return 0;
    }
    match id {
        3 => 8000 + 10 * x as u16 + 100 * y as u16,
        7 => 9500 + 10 * x as u16 + 100 * y as u16,
        _ => 1234 + x as u16 + 10 * y as u16,
    }
}

fn png_file(path: &Path, color: png::ColorType, depth: png::BitDepth, data: &[u8]) {
    let file = std::fs::File::create(path).unwrap();
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), HAND_W, HAND_H);
    encoder.set_color(color);
    encoder.set_depth(depth);
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(data).unwrap();
    writer.finish().unwrap();
}

/// Writes the hand-made scene: `<dir>/test/000048` and `<dir>/models`.
fn hand_scene(dir: &Path) -> PathBuf {
    let scene = dir.join("test/000048");
    for sub in ["rgb", "depth", "mask_visib"] {
        std::fs::create_dir_all(scene.join(sub)).unwrap();
    }
    let models = dir.join("models");
    std::fs::create_dir_all(&models).unwrap();
    std::fs::write(scene.join("scene_camera.json"), HAND_CAMERA).unwrap();
    std::fs::write(scene.join("scene_gt.json"), HAND_GT).unwrap();
    std::fs::write(scene.join("scene_gt_info.json"), HAND_GT_INFO).unwrap();
    std::fs::write(models.join("models_info.json"), HAND_MODELS_INFO).unwrap();
    std::fs::write(models.join("obj_000005.ply"), HAND_PLY).unwrap();
    for image in hand_images() {
        let id = image.id;
        let mut rgb = Vec::new();
        let mut depth = Vec::new();
        let mut mask = Vec::new();
        let [vx, vy, vw, vh] = image.visib;
        for y in 0..HAND_H {
            for x in 0..HAND_W {
                rgb.extend([id as u8 * 20, x as u8 * 6, y as u8 * 8]);
                // 16-bit PNG samples are big-endian.
                depth.extend(hand_depth_value(id, x, y).to_be_bytes());
                let inside = (vx..vx + vw).contains(&x) && (vy..vy + vh).contains(&y);
                mask.push(if inside { 255 } else { 0 });
            }
        }
        let name = format!("{id:06}.png");
        use png::{BitDepth, ColorType};
        png_file(
            &scene.join("rgb").join(&name),
            ColorType::Rgb,
            BitDepth::Eight,
            &rgb,
        );
        png_file(
            &scene.join("depth").join(&name),
            ColorType::Grayscale,
            BitDepth::Sixteen,
            &depth,
        );
        png_file(
            &scene.join("mask_visib").join(format!("{id:06}_000000.png")),
            ColorType::Grayscale,
            BitDepth::Eight,
            &mask,
        );
    }
    scene
}

/// `R · p + t`, in f64, from a row-major rotation and a translation in millimetres; metres.
fn row_major_apply(r: &[f64; 9], t_mm: &[f64; 3], p: [f32; 3]) -> [f64; 3] {
    let p = p.map(f64::from);
    std::array::from_fn(|i| {
        r[3 * i] * p[0] + r[3 * i + 1] * p[1] + r[3 * i + 2] * p[2] + t_mm[i] / 1000.0
    })
}

#[test]
fn a_hand_written_bop_scene_reads_with_the_formats_conventions() {
    use beliefscope::session::{Mode, open_sequence};
    let dir = scratch("hand");
    let scene_dir = hand_scene(&dir);
    let opened = open_sequence(
        scene_dir.to_str().unwrap(),
        Some("obj_000005"),
        None,
        Mode::Rgbd,
    )
    .unwrap();
    let sequence = &opened.sequence;
    assert_eq!(sequence.name(), "000048");
    assert_eq!(sequence.len(), HAND_IDS.len());
    let objects: Vec<(&str, Option<u16>)> = sequence
        .objects()
        .iter()
        .map(|o| (o.name.as_str(), o.label))
        .collect();
    assert_eq!(objects, [("obj_000002", Some(2)), ("obj_000005", Some(5))]);

    // The model in millimetres, read in metres; BOP's ADD runs on its vertices.
    assert_eq!(
        opened.mesh.triangles,
        vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    );
    for (got, want) in opened.mesh.positions.iter().zip(HAND_VERTICES_M) {
        assert!(
            got.distance(glam::Vec3::from(want)) < 1e-7,
            "{got} vs {want:?}"
        );
    }
    assert_eq!(opened.mesh.positions.len(), 4);
    assert_eq!(opened.model_points, opened.mesh.positions);
    let scene = BopScene::open(&scene_dir, None).unwrap();
    let info = scene.model_info("obj_000005").unwrap().unwrap();
    assert!(!info.is_symmetric());
    assert!((f64::from(opened.mesh.diameter()) * 1000.0 - info.diameter).abs() < 1e-3);
    assert!(
        scene
            .model_info("obj_000002")
            .unwrap()
            .unwrap()
            .is_symmetric()
    );

    for (index, image) in hand_images().iter().enumerate() {
        let id = image.id;
        let what = format!("frame {index} (image {id})");
        let frame = sequence.frame(index).unwrap();
        assert_eq!(frame.index, index);
        assert!(
            (frame.time_s - f64::from(id - HAND_IDS[0]) / 30.0).abs() < 1e-12,
            "{what}: {} s",
            frame.time_s
        );
        // Its own image, and its own camera (cam_K row-major: fx, 0, cx; 0, fy, cy).
        let rgb = frame.rgb.as_ref().unwrap();
        assert_eq!((rgb.width, rgb.height), (HAND_W, HAND_H));
        let at = |x: u32, y: u32| 3 * (y * HAND_W + x) as usize;
        assert_eq!(
            rgb.rgb[at(13, 17)..at(13, 17) + 3],
            [id as u8 * 20, 13 * 6, 17 * 8],
            "{what}"
        );
        let c = frame.camera;
        assert_eq!(
            [c.fx, c.fy, c.cx, c.cy].map(f64::from),
            [image.k[0], image.k[4], image.k[2], image.k[5]].map(|v| f64::from(v as f32)),
            "{what}"
        );
        assert_eq!((c.width, c.height), (HAND_W, HAND_H));
        // Depth: value × depth_scale is millimetres.
        let depth = frame.depth.as_ref().unwrap();
        for (x, y) in [(0, 0), (1, 0), (13, 17), (39, 29)] {
            let want_m = f64::from(hand_depth_value(id, x, y)) * image.depth_scale / 1000.0;
            let got = f64::from(depth.depth_m()[(y * HAND_W + x) as usize]);
            assert!(
                (got - want_m).abs() < 1e-6,
                "{what}: depth at ({x}, {y}) {got} m, expected {want_m} m"
            );
        }
        // The pose: cam_R_m2c row-major, cam_t_m2c millimetres; every model vertex lands
        // where the documentation's `R · p + t` puts it.
        let pose = frame.ground_truth("obj_000005").unwrap();
        for p in HAND_VERTICES_M {
            let want = row_major_apply(&image.r, &image.t_mm, p);
            let got = pose.transform_point(glam::Vec3::from(p)).to_array();
            for k in 0..3 {
                assert!(
                    (f64::from(got[k]) - want[k]).abs() < 2e-6,
                    "{what}: vertex {p:?} at {got:?}, expected {want:?}"
                );
            }
        }
        // bbox_visib `[x, y, w, h]` covers pixels x..x+w−1: edges half a pixel out.
        let [vx, vy, vw, vh] = image.visib.map(|v| v as f32);
        let b = frame.detection("obj_000005").unwrap().bbox;
        assert_eq!(
            [b.x1, b.y1, b.x2, b.y2],
            [vx - 0.5, vy - 0.5, vx + vw - 0.5, vy + vh - 0.5],
            "{what}"
        );
        // The mask's pixels carry the object's id, and only those.
        let labels = frame.labels.as_ref().unwrap();
        let labelled: Vec<(u32, u32)> = (0..HAND_H)
            .flat_map(|y| (0..HAND_W).map(move |x| (x, y)))
            .filter(|&(x, y)| labels.at(x, y) != Some(0))
            .collect();
        assert_eq!(
            labelled.len(),
            (image.visib[2] * image.visib[3]) as usize,
            "{what}"
        );
        assert!(labelled.iter().all(|&(x, y)| labels.at(x, y) == Some(5)
            && (x as f32) > b.x1
            && (x as f32) < b.x2
            && (y as f32) > b.y1
            && (y as f32) < b.y2));
    }
    // Image 12 also annotates object 2, hidden: its pose is read, no box is made.
    let last = sequence.frame(2).unwrap();
    let hidden = last.ground_truth("obj_000002").unwrap();
    assert!((hidden.translation - glam::Vec3::new(-0.06, 0.0, 1.1)).length() < 1e-6);
    assert!(last.detection("obj_000002").is_none());
    assert!(sequence.frame(3).is_err());
    // Each frame reads its own id's files.
    std::fs::remove_file(scene_dir.join("depth/000007.png")).unwrap();
    assert!(sequence.frame(0).is_ok() && sequence.frame(2).is_ok());
    let e = sequence.frame(1).unwrap_err().to_string();
    assert!(e.contains("000007.png"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_scene_without_boxes_says_so_once_and_the_dataset_camera_and_scene_models_are_found() {
    let (seq, scene_dir, dir) = written("lacking", "occluded-mug", 2);
    let before = BopScene::open(&scene_dir, None).unwrap();
    assert!(before.warnings().is_empty());
    let frame = before.frame(1).unwrap();

    // No scene_camera.json: the dataset's camera.json (BOP's own keys) serves every image.
    let k = seq.frame(0).unwrap().camera;
    std::fs::remove_file(scene_dir.join("scene_camera.json")).unwrap();
    let e = BopScene::open(&scene_dir, None).unwrap_err().to_string();
    assert!(
        e.contains("scene_camera.json") && e.contains("camera.json"),
        "{e}"
    );
    std::fs::write(
        dir.join("camera.json"),
        format!(
            "{{\"cx\": {}, \"cy\": {}, \"depth_scale\": 0.1, \"fx\": {}, \"fy\": {}, \"height\": 480, \"width\": 640}}",
            k.cx, k.cy, k.fx, k.fy
        ),
    )
    .unwrap();
    let scene = BopScene::open(&scene_dir, None).unwrap();
    assert_eq!(scene.len(), 2);
    let again = scene.frame(1).unwrap();
    assert_eq!(again.camera, frame.camera);
    assert_eq!(
        again.depth, frame.depth,
        "depth_scale of camera.json applied"
    );

    // Models in the scene folder (or its models/ folder) are found.
    let model = "obj_000001.ply";
    for place in [scene_dir.join("models"), scene_dir.clone()] {
        std::fs::create_dir_all(&place).unwrap();
        std::fs::rename(dir.join("models").join(model), place.join(model)).unwrap();
        let scene = BopScene::open(&scene_dir, None).unwrap();
        assert_eq!(scene.model_path("obj_000001"), place.join(model));
        load_ply(&scene.model_path("obj_000001"), 0.001).unwrap();
        std::fs::rename(place.join(model), dir.join("models").join(model)).unwrap();
    }

    // No scene_gt_info.json: no boxes, which `run` and `eval` say once, naming the file.
    let info = scene_dir.join("scene_gt_info.json");
    std::fs::remove_file(&info).unwrap();
    let scene = BopScene::open(&scene_dir, None).unwrap();
    assert!(scene.frame(0).unwrap().detections.is_empty());
    assert_eq!(scene.warnings().len(), 1);
    assert!(scene.warnings()[0].contains(info.to_str().unwrap()));
    let sequence = scene_dir.to_str().unwrap();
    let run = |extra: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
            .args([
                "run",
                "--sequence",
                sequence,
                "--tracker",
                "chpf",
                "--frames",
                "2",
            ])
            .args(extra)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let stderr = run(&[]);
    assert_eq!(stderr.matches("warning:").count(), 1, "{stderr}");
    assert!(
        stderr.contains("scene_gt_info.json") && stderr.contains("--detector sim"),
        "{stderr}"
    );
    let stderr = run(&["--detector", "sim"]);
    assert!(
        !stderr.contains("warning"),
        "boxes from the simulator: {stderr}"
    );
    let out_dir = dir.join("eval");
    let out = Command::new(env!("CARGO_BIN_EXE_beliefscope"))
        .args([
            "eval",
            "--sequences",
            sequence,
            "--trackers",
            "chpf,srl",
            "--seeds",
            "2",
            "--frames",
            "2",
            "--particles",
            "10",
            "--out",
        ])
        .arg(&out_dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(
        stderr.matches("scene_gt_info.json is missing").count(),
        1,
        "four jobs, one warning: {stderr}"
    );
    let table = std::fs::read_to_string(out_dir.join("table.md")).unwrap();
    assert!(table.contains("## Warnings") && table.contains("scene_gt_info.json"));
    let _ = std::fs::remove_dir_all(&dir);
}
