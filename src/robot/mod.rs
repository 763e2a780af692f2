//! Articulated robots: a URDF's links and joints (read with `urdf-rs`), each link's visual
//! mesh in its own frame (OBJ, STL, glTF or PLY files, or primitives), forward kinematics from a base pose and a joint vector to every
//! link's pose, and the kinematic tree as a graph of links (the graph belief propagation
//! runs on). [`humanoid`] is the project's own simplified humanoid with Digit's 29 link
//! names and joint layout, the embedded default.

mod humanoid;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};

pub use humanoid::{LEFT_ARM_LINKS, humanoid};

use crate::geometry::Pose;
use crate::mesh::{TriangleMesh, builtin, load_mesh};

/// Which point of each link the articulated trackers track, and their error is measured
/// at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinkPoint {
    /// The middle of the link's geometry (its visual mesh's bounding box).
    #[default]
    Centre,
    /// The link frame's origin: the joint location, where the joint to its parent turns
    /// (URDF's convention, and where chapter 5 measures the error).
    Joint,
}

impl LinkPoint {
    /// Both, in the order the command line lists them.
    pub const ALL: [LinkPoint; 2] = [LinkPoint::Centre, LinkPoint::Joint];

    /// What it is, in words (`centre`, `joint location`).
    pub fn noun(self) -> &'static str {
        match self {
            LinkPoint::Centre => "centre",
            LinkPoint::Joint => "joint location",
        }
    }

    /// Its name (`centre`, `joint`), as the command line and TOML spell it.
    pub fn name(self) -> &'static str {
        match self {
            LinkPoint::Centre => "centre",
            LinkPoint::Joint => "joint",
        }
    }
}

impl std::fmt::Display for LinkPoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for LinkPoint {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("`{s}` is not a link point (centre or joint)"))
    }
}

/// Why a robot model could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RobotError {
    /// The URDF could not be read or parsed.
    #[error("{path}: {message}")]
    Urdf {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The joints do not form one tree over the links.
    #[error("{path}: {message}")]
    Tree {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A visual mesh could not be loaded.
    #[error("link `{link}`: {source}")]
    Mesh {
        /// The link.
        link: String,
        /// The mesh loader's error.
        source: crate::mesh::MeshError,
    },
    /// A joint vector of the wrong length or with a non-finite value.
    #[error("joint vector: {0}")]
    Joints(String),
}

/// How a joint moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointKind {
    /// Rigidly attached.
    Fixed,
    /// Rotates about an axis (in the joint frame); revolute and continuous joints.
    Revolute {
        /// Unit axis.
        axis: Vec3,
    },
    /// Slides along an axis.
    Prismatic {
        /// Unit axis.
        axis: Vec3,
    },
}

/// A joint between two links.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Its name in the URDF.
    pub name: String,
    /// How it moves.
    pub kind: JointKind,
    /// The parent link (index into [`Robot::links`]).
    pub parent: usize,
    /// The child link.
    pub child: usize,
    /// The joint frame in the parent link's frame at zero motion.
    pub parent_from_joint: Pose,
    /// Lower limit (radians or metres; −∞ for a continuous joint).
    pub lower: f32,
    /// Upper limit (+∞ for a continuous joint).
    pub upper: f32,
}

/// A link with its visual geometry merged into one mesh in the link's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    /// Its name in the URDF.
    pub name: String,
    /// Its visual mesh (link frame, metres); empty for links without visuals.
    pub mesh: TriangleMesh,
}

/// A robot: links, joints, and the order forward kinematics visits them in.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    /// Its name.
    pub name: String,
    /// The links.
    pub links: Vec<Link>,
    /// The joints.
    pub joints: Vec<Joint>,
    /// The root link (the one that is no joint's child).
    pub root: usize,
    /// Joints in an order where each parent link is placed before its child.
    order: Vec<usize>,
    /// The movable joints, in URDF order: the layout of a joint vector.
    movable: Vec<usize>,
}

/// `R = Rz(yaw) · Ry(pitch) · Rx(roll)`, as URDF defines `rpy`.
pub fn rotation_from_rpy(roll: f64, pitch: f64, yaw: f64) -> Quat {
    let q = glam::DQuat::from_rotation_z(yaw)
        * glam::DQuat::from_rotation_y(pitch)
        * glam::DQuat::from_rotation_x(roll);
    q.as_quat().normalize()
}

fn urdf_pose(p: &urdf_rs::Pose) -> Pose {
    Pose::new(
        rotation_from_rpy(p.rpy[0], p.rpy[1], p.rpy[2]),
        Vec3::new(p.xyz[0] as f32, p.xyz[1] as f32, p.xyz[2] as f32),
    )
}

fn transformed(mesh: &TriangleMesh, pose: &Pose) -> TriangleMesh {
    let mut out = mesh.clone();
    for p in &mut out.positions {
        *p = pose.transform_point(*p);
    }
    out
}

impl Robot {
    /// Reads a URDF file; visual meshes are found relative to the file's folder
    /// (`package://` prefixes are dropped).
    pub fn from_urdf_file(path: &Path) -> Result<Self, RobotError> {
        let text = std::fs::read_to_string(path).map_err(|e| RobotError::Urdf {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::from_urdf_str(&text, base, path)
    }

    /// The robot of `urdf` (as [`Robot::from_urdf_file`]), or the built-in [`humanoid`]
    /// without one: what `--robot` selects.
    pub fn from_urdf_or_humanoid(urdf: Option<&Path>) -> Result<Self, RobotError> {
        match urdf {
            Some(path) => Self::from_urdf_file(path),
            None => humanoid(),
        }
    }

    /// Parses URDF text (`source` names it in errors); meshes relative to `mesh_dir`.
    pub fn from_urdf_str(text: &str, mesh_dir: &Path, source: &Path) -> Result<Self, RobotError> {
        let urdf = urdf_rs::read_from_string(text).map_err(|e| RobotError::Urdf {
            path: source.to_path_buf(),
            message: e.to_string(),
        })?;
        let index: HashMap<&str, usize> = urdf
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        let tree = |message: String| RobotError::Tree {
            path: source.to_path_buf(),
            message,
        };
        let mut links = Vec::with_capacity(urdf.links.len());
        for l in &urdf.links {
            let mut mesh = TriangleMesh::default();
            for v in &l.visual {
                let part = match &v.geometry {
                    urdf_rs::Geometry::Mesh { filename, scale } => {
                        let file = filename
                            .strip_prefix("package://")
                            .map(|f| f.split_once('/').map_or(f, |(_, rest)| rest))
                            .unwrap_or(filename);
                        let m =
                            load_mesh(&mesh_dir.join(file)).map_err(|source| RobotError::Mesh {
                                link: l.name.clone(),
                                source,
                            })?;
                        match scale {
                            Some(s) => m.scaled(Vec3::new(s[0] as f32, s[1] as f32, s[2] as f32)),
                            None => m,
                        }
                    }
                    urdf_rs::Geometry::Box { size } => {
                        builtin::cuboid(Vec3::new(size[0] as f32, size[1] as f32, size[2] as f32))
                    }
                    urdf_rs::Geometry::Cylinder { radius, length }
                    | urdf_rs::Geometry::Capsule { radius, length } => {
                        builtin::can(*radius as f32, *length as f32)
                    }
                    urdf_rs::Geometry::Sphere { radius } => {
                        let d = 2.0 * *radius as f32;
                        builtin::icosphere(2, Vec3::splat(d))
                    }
                };
                mesh.append(&transformed(&part, &urdf_pose(&v.origin)));
            }
            links.push(Link {
                name: l.name.clone(),
                mesh,
            });
        }
        let mut joints = Vec::with_capacity(urdf.joints.len());
        for j in &urdf.joints {
            let parent = *index
                .get(j.parent.link.as_str())
                .ok_or_else(|| tree(format!("joint `{}`: no link `{}`", j.name, j.parent.link)))?;
            let child = *index
                .get(j.child.link.as_str())
                .ok_or_else(|| tree(format!("joint `{}`: no link `{}`", j.name, j.child.link)))?;
            let axis = Vec3::new(
                j.axis.xyz[0] as f32,
                j.axis.xyz[1] as f32,
                j.axis.xyz[2] as f32,
            );
            let axis = axis.try_normalize().unwrap_or(Vec3::X);
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    JointKind::Revolute { axis }
                }
                urdf_rs::JointType::Prismatic => JointKind::Prismatic { axis },
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                ref other => {
                    return Err(tree(format!(
                        "joint `{}`: type {other:?} is not supported",
                        j.name
                    )));
                }
            };
            // A continuous joint has no limits (URDF gives it none).
            let (lower, upper) = match j.joint_type {
                urdf_rs::JointType::Continuous => (f32::NEG_INFINITY, f32::INFINITY),
                _ => (j.limit.lower as f32, j.limit.upper as f32),
            };
            joints.push(Joint {
                name: j.name.clone(),
                kind,
                parent,
                child,
                parent_from_joint: urdf_pose(&j.origin),
                lower,
                upper,
            });
        }
        Self::assemble(urdf.name, links, joints).map_err(tree)
    }

    /// Builds a robot from links and joints, checking that the joints form one tree.
    pub fn assemble(name: String, links: Vec<Link>, joints: Vec<Joint>) -> Result<Self, String> {
        let n = links.len();
        if n == 0 {
            return Err("the robot has no links".into());
        }
        let mut parent_joint: Vec<Option<usize>> = vec![None; n];
        for (k, j) in joints.iter().enumerate() {
            if j.parent >= n || j.child >= n {
                return Err(format!("joint `{}` names a missing link", j.name));
            }
            if parent_joint[j.child].replace(k).is_some() {
                return Err(format!(
                    "link `{}` is the child of two joints",
                    links[j.child].name
                ));
            }
        }
        let roots: Vec<usize> = (0..n).filter(|&l| parent_joint[l].is_none()).collect();
        let root = match roots.as_slice() {
            [r] => *r,
            [] => return Err("the joints form a cycle: no root link".into()),
            many => {
                return Err(format!(
                    "the links do not form one tree: {} roots ({})",
                    many.len(),
                    many.iter()
                        .map(|&l| links[l].name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
        };
        // Breadth-first from the root: parents before children.
        let mut order = Vec::with_capacity(joints.len());
        let mut frontier = vec![root];
        while let Some(l) = frontier.pop() {
            for (k, j) in joints.iter().enumerate() {
                if j.parent == l {
                    order.push(k);
                    frontier.push(j.child);
                }
            }
        }
        if order.len() != joints.len() {
            return Err("some joints are not reachable from the root".into());
        }
        let movable = (0..joints.len())
            .filter(|&k| joints[k].kind != JointKind::Fixed)
            .collect();
        Ok(Self {
            name,
            links,
            joints,
            root,
            order,
            movable,
        })
    }

    /// The movable joints' names, in the order of a joint vector.
    pub fn joint_names(&self) -> Vec<&str> {
        self.movable
            .iter()
            .map(|&k| self.joints[k].name.as_str())
            .collect()
    }

    /// What the robot is, as a short string (`name:hash`): a 64-bit FNV-1a hash of its
    /// links (names, vertex counts, mesh bounds) and joints (names, kinds, axes, links,
    /// origins, limits), bit for bit. Two robots with the same fingerprint move and look
    /// alike to the trackers; an edited URDF gets another one.
    pub fn fingerprint(&self) -> String {
        let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bytes: &[u8]| {
            for &b in bytes {
                hash ^= u64::from(b);
                hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        let floats = |eat: &mut dyn FnMut(&[u8]), v: &[f32]| {
            for x in v {
                eat(&x.to_bits().to_le_bytes());
            }
        };
        for l in &self.links {
            eat(l.name.as_bytes());
            eat(&(l.mesh.positions.len() as u64).to_le_bytes());
            if let Some(b) = l.mesh.bounds() {
                floats(&mut eat, &b.min.to_array());
                floats(&mut eat, &b.max.to_array());
            }
        }
        for j in &self.joints {
            eat(j.name.as_bytes());
            let (tag, axis) = match j.kind {
                JointKind::Fixed => (0u8, Vec3::ZERO),
                JointKind::Revolute { axis } => (1, axis),
                JointKind::Prismatic { axis } => (2, axis),
            };
            eat(&[tag]);
            floats(&mut eat, &axis.to_array());
            eat(&(j.parent as u64).to_le_bytes());
            eat(&(j.child as u64).to_le_bytes());
            let o = &j.parent_from_joint;
            floats(&mut eat, &o.rotation.to_array());
            floats(&mut eat, &o.translation.to_array());
            floats(&mut eat, &[j.lower, j.upper]);
        }
        format!("{}:{hash:016x}", self.name)
    }

    /// The movable joints, in the order of a joint vector (their limits bound a motion).
    pub fn movable_joints(&self) -> Vec<&Joint> {
        self.movable.iter().map(|&k| &self.joints[k]).collect()
    }

    /// The number of movable joints.
    pub fn dof(&self) -> usize {
        self.movable.len()
    }

    /// The index of the link called `name`.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// The links' names.
    pub fn link_names(&self) -> Vec<&str> {
        self.links.iter().map(|l| l.name.as_str()).collect()
    }

    /// Each link's `point` in the frame of `poses` (from [`Robot::forward_kinematics`]):
    /// its centre ([`Robot::link_centres`]) or its joint location (the link frame's
    /// origin: for a revolute or fixed joint where it sits on the parent, for a prismatic
    /// one that point moved along the axis; for the root its base frame).
    pub fn link_points(&self, poses: &[Pose], point: LinkPoint) -> Vec<Vec3> {
        match point {
            LinkPoint::Centre => self.link_centres(poses),
            LinkPoint::Joint => poses.iter().map(|p| p.translation).collect(),
        }
    }

    /// Each link's centre: the middle of its visual mesh's bounding box (the link origin
    /// for a link without visuals), in the frame of `poses` (from
    /// [`Robot::forward_kinematics`]).
    pub fn link_centres(&self, poses: &[Pose]) -> Vec<Vec3> {
        self.links
            .iter()
            .zip(poses)
            .map(|(l, p)| {
                let c = l.mesh.bounds().map_or(Vec3::ZERO, |b| b.center());
                p.transform_point(c)
            })
            .collect()
    }

    /// The kinematic tree as undirected edges between links (parent, child), one per
    /// joint: the graph of belief propagation.
    pub fn edges(&self) -> Vec<(usize, usize)> {
        self.joints.iter().map(|j| (j.parent, j.child)).collect()
    }

    /// Every link's pose in the frame of `world_from_root` (e.g. the camera), for joint
    /// values `q` in [`Robot::joint_names`] order (radians, metres).
    pub fn forward_kinematics(
        &self,
        world_from_root: &Pose,
        q: &[f32],
    ) -> Result<Vec<Pose>, RobotError> {
        if q.len() != self.movable.len() {
            return Err(RobotError::Joints(format!(
                "{} values for {} movable joints",
                q.len(),
                self.movable.len()
            )));
        }
        if let Some(k) = q.iter().position(|v| !v.is_finite()) {
            return Err(RobotError::Joints(format!(
                "value {k} ({}) is not finite",
                self.joints[self.movable[k]].name
            )));
        }
        let mut value = vec![0.0f32; self.joints.len()];
        for (&k, &v) in self.movable.iter().zip(q) {
            value[k] = v;
        }
        let mut poses = vec![Pose::IDENTITY; self.links.len()];
        poses[self.root] = *world_from_root;
        for &k in &self.order {
            let j = &self.joints[k];
            let motion = match j.kind {
                JointKind::Fixed => Pose::IDENTITY,
                JointKind::Revolute { axis } => {
                    Pose::new(Quat::from_axis_angle(axis, value[k]), Vec3::ZERO)
                }
                JointKind::Prismatic { axis } => Pose::new(Quat::IDENTITY, axis * value[k]),
            };
            poses[j.child] = poses[j.parent]
                .compose(&j.parent_from_joint)
                .compose(&motion);
        }
        Ok(poses)
    }
}
