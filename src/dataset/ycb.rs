//! The YCB-Video reader (the PoseCNN release layout).
//!
//! A scene folder holds, per frame `NNNNNN`: `-color.png` (8-bit RGB), `-depth.png`
//! (16-bit, metres = value / `factor_depth`), `-label.png` (class index per pixel),
//! `-box.txt` (`name x1 y1 x2 y2` per object) and `-meta.mat` (MATLAB 5: `cls_indexes`,
//! `poses` 3×4×N object-to-camera in metres, `intrinsic_matrix`, `factor_depth`). Models
//! are in `<scene>/../../models/<id>_<name>/` unless given.

use std::path::{Path, PathBuf};

use glam::{Mat3, Vec3};

use super::image::{FramePngs, SourceImages, load_frame_pngs};
use super::{DatasetError, Detection, Frame, ObjectInfo, ObjectPose, Sequence};
use crate::geometry::{BoxPx, PinholeCamera, Pose};

/// The 21 YCB-Video classes; class index `i` (1-based, as in `cls_indexes` and the label
/// images) is `YCB_CLASSES[i − 1]`.
pub const YCB_CLASSES: [&str; 21] = [
    "002_master_chef_can",
    "003_cracker_box",
    "004_sugar_box",
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "007_tuna_fish_can",
    "008_pudding_box",
    "009_gelatin_box",
    "010_potted_meat_can",
    "011_banana",
    "019_pitcher_base",
    "021_bleach_cleanser",
    "024_bowl",
    "025_mug",
    "035_power_drill",
    "036_wood_block",
    "037_scissors",
    "040_large_marker",
    "051_large_clamp",
    "052_extra_large_clamp",
    "061_foam_brick",
];

/// Objects whose pose is evaluated with ADD-S in the standard protocol.
pub const YCB_SYMMETRIC: [&str; 5] = [
    "024_bowl",
    "036_wood_block",
    "051_large_clamp",
    "052_extra_large_clamp",
    "061_foam_brick",
];

/// The frame rate of the YCB-Video recordings, used for `time_s` (the release has no
/// timestamps).
pub const YCB_FPS: f64 = 30.0;

/// The class names of a models folder, as the YCB-Video toolbox derives them: its
/// sub-folders whose names start with a digit, sorted (`002_master_chef_can` … for the
/// real models). Without such folders, the 21 standard classes.
pub fn class_names(models_dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(models_dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok())
                .filter(|e| e.path().is_dir())
                .filter_map(|e| e.file_name().into_string().ok())
                .filter(|n| n.starts_with(|c: char| c.is_ascii_digit()))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    if names.is_empty() {
        YCB_CLASSES.iter().map(|c| c.to_string()).collect()
    } else {
        names
    }
}

/// The label index of a YCB-Video class name.
pub fn ycb_class_index(name: &str) -> Option<u16> {
    YCB_CLASSES
        .iter()
        .position(|c| *c == name)
        .map(|i| i as u16 + 1)
}

/// One YCB-Video scene, read frame by frame.
#[derive(Debug, Clone)]
pub struct YcbVideoScene {
    dir: PathBuf,
    name: String,
    frame_ids: Vec<u32>,
    objects: Vec<ObjectInfo>,
    models_dir: PathBuf,
    classes: Vec<String>,
}

/// What a `-meta.mat` file says about a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct YcbMeta {
    /// The camera (size from the colour image).
    pub intrinsics: [f32; 4],
    /// Depth PNG values per metre.
    pub factor_depth: f32,
    /// Class index and pose of each object.
    pub poses: Vec<(u16, Pose)>,
}

impl YcbVideoScene {
    /// Opens a scene folder; `models_dir` defaults to `<scene>/../../models`.
    pub fn open(dir: &Path, models_dir: Option<&Path>) -> Result<Self, DatasetError> {
        let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::Io {
            path: dir.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut frame_ids: Vec<u32> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                name.strip_suffix("-meta.mat")?.parse().ok()
            })
            .collect();
        frame_ids.sort_unstable();
        if frame_ids.is_empty() {
            return Err(DatasetError::Layout {
                path: dir.to_path_buf(),
                message: "no NNNNNN-meta.mat files: not a YCB-Video scene folder".into(),
            });
        }
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| dir.display().to_string());
        let models_dir = models_dir
            .map(Path::to_path_buf)
            .unwrap_or_else(|| dir.join("..").join("..").join("models"));
        let classes = class_names(&models_dir);
        let mut scene = Self {
            dir: dir.to_path_buf(),
            name,
            frame_ids,
            objects: Vec::new(),
            models_dir,
            classes,
        };
        let first = scene.meta(0)?;
        scene.objects = first
            .poses
            .iter()
            .map(|(class, _)| {
                Ok(ObjectInfo {
                    name: scene.class_name(*class, 0)?,
                    label: Some(*class),
                })
            })
            .collect::<Result<_, DatasetError>>()?;
        Ok(scene)
    }

    fn path(&self, index: usize, suffix: &str) -> PathBuf {
        self.dir
            .join(format!("{:06}-{suffix}", self.frame_ids[index]))
    }

    /// The class names, in class-index order.
    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    /// The name of class `index` (1-based), or an error naming frame `frame`'s meta file.
    fn class_name(&self, index: u16, frame: usize) -> Result<String, DatasetError> {
        self.classes
            .get(usize::from(index).wrapping_sub(1))
            .cloned()
            .ok_or_else(|| DatasetError::Meta {
                path: self.path(frame, "meta.mat"),
                message: format!(
                    "class index {index}, but {} lists {} classes",
                    self.models_dir.display(),
                    self.classes.len()
                ),
            })
    }

    /// The folder of an object's model files (`points.xyz`, `textured_simple.obj`).
    pub fn model_dir(&self, object: &str) -> PathBuf {
        self.models_dir.join(object)
    }

    /// The dataset's frame number of frame `index` (`000001` → 1).
    pub fn frame_id(&self, index: usize) -> Option<u32> {
        self.frame_ids.get(index).copied()
    }

    /// Reads frame `index`'s `-meta.mat`.
    pub fn meta(&self, index: usize) -> Result<YcbMeta, DatasetError> {
        let path = self.path(index, "meta.mat");
        read_meta(&path)
    }
}

/// Reads and checks a YCB-Video `-meta.mat` file.
pub fn read_meta(path: &Path) -> Result<YcbMeta, DatasetError> {
    let meta_error = |message: String| DatasetError::Meta {
        path: path.to_path_buf(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| DatasetError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    // Only the variables read below: the meta files' `vertmap` is most of their bytes.
    let arrays = super::mat::read_mat_where(&bytes, |name| {
        ["intrinsic_matrix", "factor_depth", "cls_indexes", "poses"].contains(&name)
    })
    .map_err(|e| meta_error(format!("not a readable MATLAB 5 file: {e}")))?;
    let doubles = |name: &str| -> Result<(Vec<usize>, Vec<f64>), DatasetError> {
        arrays
            .iter()
            .find(|a| a.name == name)
            .map(|a| (a.dims.clone(), a.values.clone()))
            .ok_or_else(|| meta_error(format!("no `{name}` variable")))
    };
    let (k_size, k) = doubles("intrinsic_matrix")?;
    if k_size != [3, 3] || k.iter().any(|v| !v.is_finite()) {
        return Err(meta_error(format!(
            "`intrinsic_matrix` is {k_size:?} or not finite, expected a finite 3×3"
        )));
    }
    // Column-major: K[r][c] = k[r + 3c].
    let intrinsics = [k[0] as f32, k[4] as f32, k[6] as f32, k[7] as f32];
    if !intrinsics.iter().all(|v| v.is_finite()) {
        return Err(meta_error(format!(
            "`intrinsic_matrix` {intrinsics:?} is not finite in single precision"
        )));
    }
    if intrinsics[0] <= 0.0 || intrinsics[1] <= 0.0 {
        return Err(meta_error(format!(
            "focal lengths {} and {} are not positive",
            intrinsics[0], intrinsics[1]
        )));
    }
    let (_, factor) = doubles("factor_depth")?;
    let factor_depth = factor.first().copied().unwrap_or(f64::NAN) as f32;
    if !(factor_depth.is_finite() && factor_depth > 0.0) {
        return Err(meta_error(format!(
            "`factor_depth` {factor_depth} is not a positive number"
        )));
    }
    let (_, classes) = doubles("cls_indexes")?;
    let (p_size, p) = doubles("poses")?;
    let n = classes.len();
    let expected = if n == 1 { vec![3, 4] } else { vec![3, 4, n] };
    if p_size != expected && !(p_size.len() == 3 && p_size[..2] == [3, 4] && p_size[2] == n) {
        return Err(meta_error(format!(
            "`poses` is {p_size:?}, expected 3×4×{n} for {n} objects in `cls_indexes`"
        )));
    }
    let mut poses = Vec::with_capacity(n);
    for (k, &class) in classes.iter().enumerate() {
        if !(class >= 1.0 && class <= f64::from(u16::MAX) && class.fract() == 0.0) {
            return Err(meta_error(format!(
                "`cls_indexes` entry {k} is {class}, not a class index"
            )));
        }
        let m = &p[12 * k..12 * (k + 1)];
        if m.iter().any(|v| !v.is_finite()) {
            return Err(meta_error(format!(
                "pose {k} (class {class}) is not finite"
            )));
        }
        // Column-major 3×4: element (r, c) at r + 3c.
        let at = |r: usize, c: usize| m[r + 3 * c] as f32;
        let rotation = Mat3::from_cols(
            Vec3::new(at(0, 0), at(1, 0), at(2, 0)),
            Vec3::new(at(0, 1), at(1, 1), at(2, 1)),
            Vec3::new(at(0, 2), at(1, 2), at(2, 2)),
        );
        let translation = Vec3::new(at(0, 3), at(1, 3), at(2, 3));
        let pose = Pose::from_rigid_parts(rotation, translation, 0.01)
            .map_err(|e| meta_error(format!("pose {k} (class {class}) is {e}")))?;
        poses.push((class as u16, pose));
    }
    Ok(YcbMeta {
        intrinsics,
        factor_depth,
        poses,
    })
}

/// Reads a `-box.txt` file: `name x1 y1 x2 y2` per line.
pub fn read_boxes(path: &Path) -> Result<Vec<Detection>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        let numbers: Option<Vec<f32>> = fields
            .get(1..5)
            .and_then(|f| f.iter().map(|v| v.parse().ok()).collect());
        match (fields.len(), numbers) {
            (5, Some(v)) if v.iter().all(|x| x.is_finite()) => out.push(Detection {
                object: fields[0].to_string(),
                bbox: BoxPx::new(v[0], v[1], v[2], v[3]),
                score: 1.0,
            }),
            _ => {
                return Err(DatasetError::Layout {
                    path: path.to_path_buf(),
                    message: format!("line {}: expected `name x1 y1 x2 y2`, got `{line}`", i + 1),
                });
            }
        }
    }
    Ok(out)
}

impl Sequence for YcbVideoScene {
    fn name(&self) -> &str {
        &self.name
    }

    fn len(&self) -> usize {
        self.frame_ids.len()
    }

    fn objects(&self) -> &[ObjectInfo] {
        &self.objects
    }

    fn frame(&self, index: usize) -> Result<Frame, DatasetError> {
        if index >= self.frame_ids.len() {
            return Err(DatasetError::NoSuchFrame {
                sequence: self.name.clone(),
                index,
                len: self.frame_ids.len(),
            });
        }
        let meta = self.meta(index)?;
        let FramePngs {
            rgb: (rgb, rgb_png),
            depth: (depth, depth_png),
            labels,
        } = load_frame_pngs(
            &self.path(index, "color.png"),
            &self.path(index, "depth.png"),
            meta.factor_depth,
            &self.path(index, "label.png"),
        )?;
        let detections = read_boxes(&self.path(index, "box.txt"))?;
        let [fx, fy, cx, cy] = meta.intrinsics;
        let camera = PinholeCamera {
            fx,
            fy,
            cx,
            cy,
            width: rgb.width,
            height: rgb.height,
        };
        let ground_truth = meta
            .poses
            .iter()
            .map(|(class, pose)| {
                Ok(ObjectPose {
                    object: self.class_name(*class, index)?,
                    camera_from_object: *pose,
                })
            })
            .collect::<Result<_, DatasetError>>()?;
        Ok(Frame {
            index,
            time_s: f64::from(self.frame_ids[index].saturating_sub(self.frame_ids[0])) / YCB_FPS,
            camera,
            depth: Some(depth),
            rgb: Some(rgb),
            labels: Some(labels),
            source: SourceImages {
                rgb: rgb_png,
                depth: Some(depth_png),
            },
            detections,
            pose_estimates: Vec::new(),
            ground_truth,
        })
    }
}

/// Writes `frames` of a sequence in the YCB-Video layout: frames `000001`, `000002`, … into
/// `scene_dir`, and object `i` of `objects` into `models_dir/{i+1:03}_{name}/`
/// (`textured_simple.obj`, and 2,620 surface samples as `points.xyz`), so that class
/// index `i + 1` is that object, as the sorted model folders make it. Object names in the
/// frames become the folder names. Depth is stored with `factor_depth = 10000`.
pub fn write_ycb_scene(
    scene_dir: &Path,
    models_dir: &Path,
    objects: &[(String, crate::mesh::TriangleMesh)],
    frames: impl IntoIterator<Item = Result<Frame, DatasetError>>,
) -> Result<usize, DatasetError> {
    use rand::SeedableRng;

    use super::image::{depth_to_units, write_rgb_png, write_u8_png, write_u16_png};
    use super::mat::{MatVariable, write_mat};
    use crate::mesh::{write_obj, write_xyz};

    let io = |path: &Path, e: std::io::Error| DatasetError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(scene_dir).map_err(|e| io(scene_dir, e))?;
    let folder = |i: usize, name: &str| format!("{:03}_{name}", i + 1);
    for (i, (name, mesh)) in objects.iter().enumerate() {
        let dir = models_dir.join(folder(i, name));
        std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        let obj = dir.join("textured_simple.obj");
        write_obj(&obj, mesh).map_err(|e| io(&obj, e))?;
        let points = mesh.sample_surface(
            2620,
            &mut rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(i as u64),
        );
        let xyz = dir.join("points.xyz");
        write_xyz(&xyz, &points).map_err(|e| io(&xyz, e))?;
    }
    let class_of = |name: &str| objects.iter().position(|(n, _)| n == name);
    let mut written = 0;
    for (k, frame) in frames.into_iter().enumerate() {
        let frame = frame?;
        let stem = scene_dir.join(format!("{:06}", k + 1));
        let file = |suffix: &str| PathBuf::from(format!("{}-{suffix}", stem.display()));
        let c = frame.camera;
        if let Some(rgb) = &frame.rgb {
            write_rgb_png(&file("color.png"), rgb)?;
        }
        if let Some(depth) = &frame.depth {
            let units = depth_to_units(depth.depth_m(), 10_000.0);
            write_u16_png(&file("depth.png"), c.width, c.height, &units)?;
        }
        let labels: Vec<u8> = match &frame.labels {
            Some(l) => l.labels.iter().map(|&v| v.min(255) as u8).collect(),
            None => vec![0; c.width as usize * c.height as usize],
        };
        write_u8_png(&file("label.png"), c.width, c.height, &labels)?;
        let mut boxes = String::new();
        for d in &frame.detections {
            if let Some(i) = class_of(&d.object) {
                let b = d.bbox;
                boxes.push_str(&format!(
                    "{} {:.2} {:.2} {:.2} {:.2}\n",
                    folder(i, &d.object),
                    b.x1,
                    b.y1,
                    b.x2,
                    b.y2
                ));
            }
        }
        std::fs::write(file("box.txt"), boxes).map_err(|e| io(&file("box.txt"), e))?;
        let gts: Vec<(usize, &Pose)> = frame
            .ground_truth
            .iter()
            .filter_map(|g| class_of(&g.object).map(|i| (i, &g.camera_from_object)))
            .collect();
        let mut poses = Vec::with_capacity(12 * gts.len());
        for (_, p) in &gts {
            let m = p.to_mat4();
            for col in 0..4 {
                for row in 0..3 {
                    poses.push(f64::from(m.col(col)[row]));
                }
            }
        }
        let n = gts.len();
        write_mat(
            &file("meta.mat"),
            &[
                MatVariable {
                    name: "cls_indexes",
                    dims: vec![n, 1],
                    values: gts.iter().map(|(i, _)| *i as f64 + 1.0).collect(),
                },
                MatVariable {
                    name: "factor_depth",
                    dims: vec![1, 1],
                    values: vec![10_000.0],
                },
                MatVariable {
                    name: "intrinsic_matrix",
                    dims: vec![3, 3],
                    values: vec![
                        f64::from(c.fx),
                        0.0,
                        0.0,
                        0.0,
                        f64::from(c.fy),
                        0.0,
                        f64::from(c.cx),
                        f64::from(c.cy),
                        1.0,
                    ],
                },
                MatVariable {
                    name: "poses",
                    dims: vec![3, 4, n],
                    values: poses,
                },
            ],
        )
        .map_err(|e| io(&file("meta.mat"), e))?;
        written += 1;
    }
    Ok(written)
}
