//! The BOP layout (as used for YCB-V, LM-O and T-LESS in the BOP challenge): a reader, and
//! a writer for generated sequences.
//!
//! A scene folder holds `scene_camera.json` (`cam_K` row-major, `depth_scale`: millimetres
//! per depth unit), `scene_gt.json` (`cam_R_m2c` row-major, `cam_t_m2c` in mm, `obj_id`),
//! `scene_gt_info.json` (`bbox_visib` as `[x, y, w, h]` pixels, `visib_fract`), and the
//! folders `rgb/`, `depth/`, `mask_visib/` (`IMID_GTIDX.png`). A scene without
//! `scene_camera.json` takes the dataset's own `camera.json` (`<scene>/../../camera.json`:
//! `fx`, `fy`, `cx`, `cy`, `depth_scale`) for every image of `scene_gt.json`. Models
//! (`obj_NNNNNN.ply`, millimetres) and `models_info.json` are looked for in the folder
//! given, else in `<scene>/models/`, the scene folder itself, and `<scene>/../../models/`,
//! each file in the first of these that has it.
//! A release without `depth/` is read as RGB-only: frames have no depth, and depth
//! evidence says so. A scene without `scene_gt_info.json` has no detection boxes, which
//! [`BopScene::warnings`] says.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use super::image::{
    SourceImages, depth_to_units, load_depth_png_with_source, load_label_png,
    load_rgb_png_with_source, write_rgb_png, write_u8_png, write_u16_png,
};
use super::{DatasetError, Detection, Frame, LabelImage, ObjectInfo, ObjectPose, Sequence};
use crate::geometry::{BoxPx, PinholeCamera, Pose};
use crate::mesh::{TriangleMesh, write_ply};

/// The model name of a BOP object id (`obj_000001`).
pub fn bop_object_name(obj_id: u32) -> String {
    format!("obj_{obj_id:06}")
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CameraEntry {
    #[serde(rename = "cam_K")]
    cam_k: [f64; 9],
    depth_scale: f64,
}

/// A BOP dataset's `camera.json`: one camera for every image.
#[derive(Debug, Clone, Deserialize)]
struct DatasetCamera {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    depth_scale: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct GtEntry {
    #[serde(rename = "cam_R_m2c")]
    cam_r_m2c: [f64; 9],
    cam_t_m2c: [f64; 3],
    obj_id: u32,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct GtInfoEntry {
    bbox_visib: [f64; 4],
    visib_fract: f64,
}

/// What `models_info.json` says about a model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BopModelInfo {
    /// The model's diameter, millimetres.
    pub diameter: f64,
    /// Discrete symmetries as row-major 4×4 matrices (millimetres), if any.
    #[serde(default)]
    pub symmetries_discrete: Vec<Vec<f64>>,
    /// Continuous symmetries (`axis`, `offset`), if any.
    #[serde(default)]
    pub symmetries_continuous: Vec<serde_json::Value>,
}

impl BopModelInfo {
    /// True when the model has a symmetry (its pose is evaluated with ADD-S).
    pub fn is_symmetric(&self) -> bool {
        !self.symmetries_discrete.is_empty() || !self.symmetries_continuous.is_empty()
    }
}

/// Reads a BOP `models_info.json` (keyed by object id).
pub fn read_models_info(path: &Path) -> Result<BTreeMap<u32, BopModelInfo>, DatasetError> {
    read_json(path)
}

/// One BOP scene, read frame by frame.
#[derive(Debug, Clone)]
pub struct BopScene {
    dir: PathBuf,
    name: String,
    image_ids: Vec<u32>,
    cameras: BTreeMap<u32, CameraEntry>,
    gt: BTreeMap<u32, Vec<GtEntry>>,
    gt_info: BTreeMap<u32, Vec<GtInfoEntry>>,
    objects: Vec<ObjectInfo>,
    /// Where models are looked for, in order.
    model_dirs: Vec<PathBuf>,
    /// The file the cameras came from (`scene_camera.json` or the dataset's `camera.json`).
    camera_file: PathBuf,
    has_depth: bool,
    warnings: Vec<String>,
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<BTreeMap<u32, T>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let raw: BTreeMap<String, T> = serde_json::from_str(&text).map_err(|e| DatasetError::Meta {
        path: path.to_path_buf(),
        message: format!("not a BOP file: {e}"),
    })?;
    raw.into_iter()
        .map(|(k, v)| {
            k.parse::<u32>()
                .map(|id| (id, v))
                .map_err(|_| DatasetError::Meta {
                    path: path.to_path_buf(),
                    message: format!("key `{k}` is not an image id"),
                })
        })
        .collect()
}

fn read_dataset_camera(path: &Path) -> Result<DatasetCamera, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| DatasetError::Meta {
        path: path.to_path_buf(),
        message: format!("not a BOP camera.json: {e}"),
    })
}

impl BopScene {
    /// Opens a scene folder; models are looked for in `models_dir` when given, else as
    /// the module docs say.
    pub fn open(dir: &Path, models_dir: Option<&Path>) -> Result<Self, DatasetError> {
        let gt: BTreeMap<u32, Vec<GtEntry>> = read_json(&dir.join("scene_gt.json"))?;
        let scene_camera = dir.join("scene_camera.json");
        let dataset_camera = dir.join("..").join("..").join("camera.json");
        let camera_file = if scene_camera.exists() {
            scene_camera.clone()
        } else {
            dataset_camera.clone()
        };
        let cameras: BTreeMap<u32, CameraEntry> = if scene_camera.exists() {
            read_json(&scene_camera)?
        } else if dataset_camera.exists() {
            let c = read_dataset_camera(&dataset_camera)?;
            let entry = CameraEntry {
                cam_k: [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0],
                depth_scale: c.depth_scale,
            };
            gt.keys().map(|&id| (id, entry.clone())).collect()
        } else {
            return Err(DatasetError::Layout {
                path: scene_camera,
                message: format!(
                    "missing, and there is no dataset camera {} either",
                    dataset_camera.display()
                ),
            });
        };
        let gt_info_path = dir.join("scene_gt_info.json");
        let mut warnings = Vec::new();
        let gt_info: BTreeMap<u32, Vec<GtInfoEntry>> = if gt_info_path.exists() {
            read_json(&gt_info_path)?
        } else {
            warnings.push(format!(
                "{} is missing: the frames have no detection boxes, so the trackers draw \
                 candidates from the whole image (--detector sim makes boxes from the ground \
                 truth)",
                gt_info_path.display()
            ));
            BTreeMap::new()
        };
        let image_ids: Vec<u32> = cameras.keys().copied().collect();
        if image_ids.is_empty() {
            return Err(DatasetError::Layout {
                path: camera_file.clone(),
                message: "no images".into(),
            });
        }
        let mut ids: Vec<u32> = gt.values().flatten().map(|g| g.obj_id).collect();
        ids.sort_unstable();
        ids.dedup();
        let objects = ids
            .iter()
            .map(|&id| ObjectInfo {
                name: bop_object_name(id),
                label: u16::try_from(id).ok(),
            })
            .collect();
        Ok(Self {
            dir: dir.to_path_buf(),
            name: dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| dir.display().to_string()),
            image_ids,
            cameras,
            gt,
            gt_info,
            objects,
            model_dirs: match models_dir {
                Some(d) => vec![d.to_path_buf()],
                None => vec![
                    dir.join("models"),
                    dir.to_path_buf(),
                    dir.join("..").join("..").join("models"),
                ],
            },
            has_depth: dir.join("depth").is_dir(),
            camera_file,
            warnings,
        })
    }

    /// What the scene lacks that changes a run and that a user should hear once (e.g. no
    /// `scene_gt_info.json`, so no detection boxes), each naming the file.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// `file` in the first of the model folders that has it, else in the last (the
    /// standard layout), which errors then name.
    fn model_file(&self, file: &str) -> PathBuf {
        self.model_dirs
            .iter()
            .map(|d| d.join(file))
            .find(|p| p.is_file())
            .or_else(|| self.model_dirs.last().map(|d| d.join(file)))
            .unwrap_or_else(|| PathBuf::from(file))
    }

    /// True when the release has depth images.
    pub fn has_depth(&self) -> bool {
        self.has_depth
    }

    /// The entry of `models_info.json` for an object (`obj_NNNNNN`), when the models
    /// folder has that file.
    pub fn model_info(&self, object: &str) -> Result<Option<BopModelInfo>, DatasetError> {
        let path = self.model_file("models_info.json");
        if !path.exists() {
            return Ok(None);
        }
        let id: Option<u32> = object.strip_prefix("obj_").and_then(|n| n.parse().ok());
        Ok(id.and_then(|id| read_models_info(&path).ok()?.remove(&id)))
    }

    /// The PLY model file of an object (`obj_NNNNNN`).
    pub fn model_path(&self, object: &str) -> PathBuf {
        self.model_file(&format!("{object}.ply"))
    }
}

impl Sequence for BopScene {
    fn name(&self) -> &str {
        &self.name
    }

    fn len(&self) -> usize {
        self.image_ids.len()
    }

    fn objects(&self) -> &[ObjectInfo] {
        &self.objects
    }

    fn frame(&self, index: usize) -> Result<Frame, DatasetError> {
        let Some(&id) = self.image_ids.get(index) else {
            return Err(DatasetError::NoSuchFrame {
                sequence: self.name.clone(),
                index,
                len: self.image_ids.len(),
            });
        };
        let cam = &self.cameras[&id];
        let (rgb, rgb_png) =
            load_rgb_png_with_source(&self.dir.join("rgb").join(format!("{id:06}.png")), None)?;
        let size = Some((rgb.width, rgb.height));
        let k = cam.cam_k;
        let camera = PinholeCamera {
            fx: k[0] as f32,
            fy: k[4] as f32,
            cx: k[2] as f32,
            cy: k[5] as f32,
            width: rgb.width,
            height: rgb.height,
        };
        // In single precision, as the camera holds them (1e39 is finite only in `f64`).
        if ![camera.fx, camera.fy, camera.cx, camera.cy]
            .iter()
            .all(|v| v.is_finite())
            || camera.fx <= 0.0
            || camera.fy <= 0.0
        {
            return Err(DatasetError::Meta {
                path: self.camera_file.clone(),
                message: format!(
                    "image {id}: the camera has focal lengths {} and {} and principal point \
                     ({}, {}); expected finite numbers and positive focal lengths",
                    camera.fx, camera.fy, camera.cx, camera.cy
                ),
            });
        }
        let (depth, depth_png) = if self.has_depth {
            // Metres = value · depth_scale / 1000.
            let factor = (1000.0 / cam.depth_scale) as f32;
            let (depth, png) = load_depth_png_with_source(
                &self.dir.join("depth").join(format!("{id:06}.png")),
                factor,
                size,
            )?;
            (Some(depth), Some(png))
        } else {
            (None, None)
        };
        let gts = self.gt.get(&id).map(Vec::as_slice).unwrap_or(&[]);
        let infos = self.gt_info.get(&id).map(Vec::as_slice).unwrap_or(&[]);
        let gt_path = || self.dir.join("scene_gt.json");
        let mut ground_truth = Vec::with_capacity(gts.len());
        let mut detections = Vec::new();
        let mut labels = vec![0u16; rgb.width as usize * rgb.height as usize];
        let mut have_masks = false;
        for (k, g) in gts.iter().enumerate() {
            let r = g.cam_r_m2c.map(|v| v as f32);
            // Row-major: row i is r[3i..3i+3]; glam takes columns.
            let rotation = Mat3::from_cols(
                Vec3::new(r[0], r[3], r[6]),
                Vec3::new(r[1], r[4], r[7]),
                Vec3::new(r[2], r[5], r[8]),
            );
            let t = Vec3::new(
                g.cam_t_m2c[0] as f32,
                g.cam_t_m2c[1] as f32,
                g.cam_t_m2c[2] as f32,
            ) * 0.001;
            let pose =
                Pose::from_rigid_parts(rotation, t, 0.01).map_err(|e| DatasetError::Meta {
                    path: gt_path(),
                    message: format!("image {id}, object {k}: pose is {e}"),
                })?;
            let object = bop_object_name(g.obj_id);
            ground_truth.push(ObjectPose {
                object: object.clone(),
                camera_from_object: pose,
            });
            if let Some(info) = infos.get(k)
                && info.bbox_visib[2] > 0.0
                && info.bbox_visib[3] > 0.0
            {
                let [x, y, w, h] = info.bbox_visib.map(|v| v as f32);
                if ![x, y, w, h].iter().all(|v| v.is_finite()) {
                    return Err(DatasetError::Meta {
                        path: self.dir.join("scene_gt_info.json"),
                        message: format!(
                            "image {id}, object {k}: `bbox_visib` {:?} is not finite in \
                             single precision",
                            info.bbox_visib
                        ),
                    });
                }
                detections.push(Detection {
                    object,
                    bbox: BoxPx::new(x - 0.5, y - 0.5, x + w - 0.5, y + h - 0.5),
                    score: 1.0,
                });
            }
            let mask_path = self
                .dir
                .join("mask_visib")
                .join(format!("{id:06}_{k:06}.png"));
            if mask_path.exists() {
                let mask = load_label_png(&mask_path, size)?;
                have_masks = true;
                for (l, &m) in labels.iter_mut().zip(&mask.labels) {
                    if m > 0 {
                        *l = u16::try_from(g.obj_id).unwrap_or(u16::MAX);
                    }
                }
            }
        }
        Ok(Frame {
            index,
            time_s: f64::from(id - self.image_ids[0]) / 30.0,
            camera,
            depth,
            labels: have_masks.then_some(LabelImage {
                width: rgb.width,
                height: rgb.height,
                labels,
            }),
            rgb: Some(rgb),
            source: SourceImages {
                rgb: rgb_png,
                depth: depth_png,
            },
            detections,
            pose_estimates: Vec::new(),
            ground_truth,
        })
    }
}

/// Writes `frames` of a sequence in the BOP layout: the scene into `scene_dir`, and the
/// objects' meshes (object `i` of `objects` as `obj_{i+1}`) into `models_dir` with a
/// `models_info.json`. Depth is stored in units of 0.1 mm.
pub fn write_bop_scene(
    scene_dir: &Path,
    models_dir: &Path,
    objects: &[(String, TriangleMesh)],
    frames: impl IntoIterator<Item = Result<Frame, DatasetError>>,
) -> Result<usize, DatasetError> {
    let io = |path: &Path, e: std::io::Error| DatasetError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    for sub in ["rgb", "depth", "mask_visib"] {
        let d = scene_dir.join(sub);
        std::fs::create_dir_all(&d).map_err(|e| io(&d, e))?;
    }
    std::fs::create_dir_all(models_dir).map_err(|e| io(models_dir, e))?;
    let mut info = serde_json::Map::new();
    for (i, (_, mesh)) in objects.iter().enumerate() {
        let id = i as u32 + 1;
        let path = models_dir.join(format!("{}.ply", bop_object_name(id)));
        write_ply(&path, mesh, None, 0.001).map_err(|e| io(&path, e))?;
        let b = mesh.bounds().unwrap_or(crate::mesh::Aabb {
            min: Vec3::ZERO,
            max: Vec3::ZERO,
        });
        info.insert(
            id.to_string(),
            serde_json::json!({
                "diameter": f64::from(mesh.diameter()) * 1000.0,
                "min_x": f64::from(b.min.x) * 1000.0, "min_y": f64::from(b.min.y) * 1000.0, "min_z": f64::from(b.min.z) * 1000.0,
                "size_x": f64::from(b.extent().x) * 1000.0, "size_y": f64::from(b.extent().y) * 1000.0, "size_z": f64::from(b.extent().z) * 1000.0,
            }),
        );
    }
    let info_path = models_dir.join("models_info.json");
    std::fs::write(&info_path, serde_json::Value::Object(info).to_string())
        .map_err(|e| io(&info_path, e))?;
    let id_of = |name: &str| {
        objects
            .iter()
            .position(|(n, _)| n == name)
            .map(|i| i as u32 + 1)
    };
    let (mut cameras, mut gts, mut infos) = (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
    let mut written = 0;
    for (image, frame) in frames.into_iter().enumerate() {
        let frame = frame?;
        let c = frame.camera;
        cameras.insert(
            image.to_string(),
            CameraEntry {
                cam_k: [
                    f64::from(c.fx),
                    0.0,
                    f64::from(c.cx),
                    0.0,
                    f64::from(c.fy),
                    f64::from(c.cy),
                    0.0,
                    0.0,
                    1.0,
                ],
                depth_scale: 0.1,
            },
        );
        if let Some(rgb) = &frame.rgb {
            write_rgb_png(&scene_dir.join("rgb").join(format!("{image:06}.png")), rgb)?;
        }
        if let Some(depth) = &frame.depth {
            let units = depth_to_units(depth.depth_m(), 10_000.0);
            write_u16_png(
                &scene_dir.join("depth").join(format!("{image:06}.png")),
                c.width,
                c.height,
                &units,
            )?;
        }
        let mut frame_gt = Vec::new();
        let mut frame_info = Vec::new();
        for (k, gt) in frame.ground_truth.iter().enumerate() {
            let Some(obj_id) = id_of(&gt.object) else {
                continue;
            };
            let m = Mat3::from_quat(gt.camera_from_object.rotation);
            let t = gt.camera_from_object.translation * 1000.0;
            frame_gt.push(GtEntry {
                // Row-major.
                cam_r_m2c: [
                    m.x_axis.x, m.y_axis.x, m.z_axis.x, m.x_axis.y, m.y_axis.y, m.z_axis.y,
                    m.x_axis.z, m.y_axis.z, m.z_axis.z,
                ]
                .map(f64::from),
                cam_t_m2c: [f64::from(t.x), f64::from(t.y), f64::from(t.z)],
                obj_id,
            });
            let label = frame.labels.as_ref().and_then(|l| {
                objects
                    .iter()
                    .position(|(n, _)| n == &gt.object)
                    .map(|i| (l, i as u16 + 1))
            });
            let bbox = frame.detection(&gt.object).map(|d| d.bbox);
            let bbox_visib = bbox
                .map(|b| {
                    [
                        f64::from(b.x1 + 0.5),
                        f64::from(b.y1 + 0.5),
                        f64::from(b.width()),
                        f64::from(b.height()),
                    ]
                })
                .unwrap_or([-1.0, -1.0, 0.0, 0.0]);
            let mut visible = 0usize;
            if let Some((labels, value)) = label {
                let mask: Vec<u8> = labels
                    .labels
                    .iter()
                    .map(|&l| if l == value { 255 } else { 0 })
                    .collect();
                visible = mask.iter().filter(|&&m| m > 0).count();
                write_u8_png(
                    &scene_dir
                        .join("mask_visib")
                        .join(format!("{image:06}_{k:06}.png")),
                    labels.width,
                    labels.height,
                    &mask,
                )?;
            }
            frame_info.push(serde_json::json!({
                "bbox_visib": bbox_visib,
                "px_count_visib": visible,
                "visib_fract": 0.0,
            }));
        }
        gts.insert(image.to_string(), frame_gt);
        infos.insert(image.to_string(), frame_info);
        written += 1;
    }
    for (name, value) in [
        ("scene_camera.json", serde_json::to_value(&cameras)),
        ("scene_gt.json", serde_json::to_value(&gts)),
        ("scene_gt_info.json", serde_json::to_value(&infos)),
    ] {
        let path = scene_dir.join(name);
        let value = value.map_err(|e| DatasetError::Meta {
            path: path.clone(),
            message: e.to_string(),
        })?;
        std::fs::write(&path, value.to_string()).map_err(|e| io(&path, e))?;
    }
    Ok(written)
}
