//! The project's own simplified humanoid: Digit's 29 link names and joint tree (the same
//! parents, children, joint names and kinds), built from boxes, cylinders and spheres
//! with proportions of a 1.6 m biped. Every joint frame is aligned with the torso at zero
//! motion (x forward, y left, z up, as URDF has it), so roll joints turn about x, pitch
//! about y and yaw about z.

use glam::{Quat, Vec3};

use super::{Joint, JointKind, Link, Robot, RobotError};
use crate::geometry::Pose;
use crate::mesh::{TriangleMesh, builtin};

fn at(mesh: TriangleMesh, offset: Vec3) -> TriangleMesh {
    let mut m = mesh;
    for p in &mut m.positions {
        *p += offset;
    }
    m
}

/// A box of `size` whose centre is at `offset` in the link frame.
fn block(size: [f32; 3], offset: [f32; 3]) -> TriangleMesh {
    at(builtin::cuboid(Vec3::from(size)), Vec3::from(offset))
}

/// A sphere of radius `r` at the link origin.
fn ball(r: f32) -> TriangleMesh {
    builtin::icosphere(1, Vec3::splat(2.0 * r))
}

/// A cylinder of radius `r` and length `h` along x at the link origin.
fn drum_x(r: f32, h: f32) -> TriangleMesh {
    let mut m = builtin::can(r, h);
    let q = Quat::from_rotation_y(std::f32::consts::FRAC_PI_2);
    for p in &mut m.positions {
        *p = q * *p;
    }
    m
}

struct Builder {
    links: Vec<Link>,
    joints: Vec<Joint>,
}

impl Builder {
    fn link(&mut self, name: &str, mesh: TriangleMesh) -> usize {
        self.links.push(Link {
            name: name.into(),
            mesh,
        });
        self.links.len() - 1
    }

    #[allow(clippy::too_many_arguments)]
    fn joint(
        &mut self,
        name: &str,
        parent: usize,
        child_name: &str,
        mesh: TriangleMesh,
        offset: [f32; 3],
        kind: JointKind,
        limits: (f32, f32),
    ) -> usize {
        let child = self.link(child_name, mesh);
        self.joints.push(Joint {
            name: name.into(),
            kind,
            parent,
            child,
            parent_from_joint: Pose::from_translation(Vec3::from(offset)),
            lower: limits.0,
            upper: limits.1,
        });
        child
    }
}

const ROLL: JointKind = JointKind::Revolute { axis: Vec3::X };
const PITCH: JointKind = JointKind::Revolute { axis: Vec3::Y };
const YAW: JointKind = JointKind::Revolute { axis: Vec3::Z };

/// The left arm's links, shoulder to elbow (Digit's names): the limb the recovery trials
/// displace.
pub const LEFT_ARM_LINKS: [&str; 4] = [
    "left_shoulder_roll",
    "left_shoulder_pitch",
    "left_shoulder_yaw",
    "left_elbow",
];

/// The humanoid. Its torso frame is at the hips' height; standing at zero motion the feet
/// are ≈ 0.93 m below it and the head ≈ 0.6 m above.
pub fn humanoid() -> Result<Robot, RobotError> {
    let mut b = Builder {
        links: Vec::new(),
        joints: Vec::new(),
    };
    let torso = b.link("torso", {
        let mut m = block([0.2, 0.3, 0.5], [0.0, 0.0, 0.27]);
        m.append(&block([0.14, 0.14, 0.12], [0.0, 0.0, 0.6]));
        m
    });
    for (side, s) in [("left", 1.0f32), ("right", -1.0f32)] {
        let l = |n: &str| format!("{side}_{n}");
        let j = |n: &str| format!("{side}-{n}");
        // Leg.
        let hip_roll = b.joint(
            &j("hip-roll"),
            torso,
            &l("hip_roll"),
            drum_x(0.05, 0.1),
            [0.0, s * 0.1, 0.0],
            ROLL,
            (-1.05, 1.05),
        );
        let hip_yaw = b.joint(
            &j("hip-yaw"),
            hip_roll,
            &l("hip_yaw"),
            block([0.08, 0.08, 0.06], [0.0, 0.0, -0.03]),
            [0.0, 0.0, -0.06],
            YAW,
            (-0.7, 0.7),
        );
        let hip_pitch = b.joint(
            &j("hip-pitch"),
            hip_yaw,
            &l("hip_pitch"),
            block([0.1, 0.09, 0.36], [0.0, 0.0, -0.18]),
            [0.0, 0.0, -0.06],
            PITCH,
            (-1.05, 1.57),
        );
        let knee = b.joint(
            &j("knee"),
            hip_pitch,
            &l("knee"),
            ball(0.05),
            [0.0, 0.0, -0.36],
            PITCH,
            (-1.24, 0.87),
        );
        let shin = b.joint(
            &j("shin"),
            knee,
            &l("shin"),
            block([0.07, 0.07, 0.36], [0.0, 0.0, -0.2]),
            [0.0, 0.0, -0.02],
            PITCH,
            (-0.35, 0.35),
        );
        let tarsus = b.joint(
            &j("tarsus"),
            shin,
            &l("tarsus"),
            block([0.05, 0.05, 0.36], [0.0, 0.0, -0.18]),
            [0.0, 0.0, -0.38],
            PITCH,
            (-0.88, 1.25),
        );
        let toe_pitch = b.joint(
            &j("toe-pitch"),
            tarsus,
            &l("toe_pitch"),
            ball(0.03),
            [0.0, 0.0, -0.36],
            PITCH,
            (-0.79, 0.79),
        );
        b.joint(
            &j("toe-roll"),
            toe_pitch,
            &l("toe_roll"),
            block([0.22, 0.09, 0.03], [0.03, 0.0, -0.03]),
            [0.0, 0.0, 0.0],
            ROLL,
            (-0.61, 0.61),
        );
        // Arm.
        let shoulder_roll = b.joint(
            &j("shoulder-roll"),
            torso,
            &l("shoulder_roll"),
            drum_x(0.045, 0.09),
            [0.0, s * 0.2, 0.45],
            ROLL,
            (-1.31, 1.31),
        );
        let shoulder_pitch = b.joint(
            &j("shoulder-pitch"),
            shoulder_roll,
            &l("shoulder_pitch"),
            ball(0.05),
            [0.0, s * 0.05, 0.0],
            PITCH,
            (-2.53, 2.53),
        );
        let shoulder_yaw = b.joint(
            &j("shoulder-yaw"),
            shoulder_pitch,
            &l("shoulder_yaw"),
            block([0.07, 0.07, 0.26], [0.0, 0.0, -0.13]),
            [0.0, 0.0, -0.04],
            YAW,
            (-1.75, 1.75),
        );
        b.joint(
            &j("elbow"),
            shoulder_yaw,
            &l("elbow"),
            block([0.06, 0.06, 0.28], [0.0, 0.0, -0.14]),
            [0.0, 0.0, -0.26],
            PITCH,
            (-1.35, 1.35),
        );
    }
    // The caps, fixed to the torso: round covers over the shoulders and the hips.
    let caps = [
        (
            "shoulder_roll_cap_left",
            "left_shoulder_cap",
            [0.0, 0.16, 0.45],
        ),
        (
            "shoulder_cap_joint_right",
            "right_shoulder_cap",
            [0.0, -0.16, 0.45],
        ),
        ("waist_cap_joint_right", "left_waist_cap", [0.0, 0.12, 0.04]),
        (
            "waist_cap_joint_left",
            "right_waist_cap",
            [0.0, -0.12, 0.04],
        ),
    ];
    for (joint, link, offset) in caps {
        b.joint(
            joint,
            torso,
            link,
            ball(0.06),
            offset,
            JointKind::Fixed,
            (0.0, 0.0),
        );
    }
    Robot::assemble("beliefscope-humanoid".into(), b.links, b.joints).map_err(|message| {
        RobotError::Tree {
            path: "builtin:humanoid".into(),
            message,
        }
    })
}
