//! Robot models: forward kinematics on the real Digit v3 URDF against link positions
//! composed by hand from the file's numbers, and the built-in humanoid's 29 links with
//! Digit's names and joint tree.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

mod common;

use beliefscope::Pose;
use beliefscope::robot::{JointKind, Robot, humanoid};
use glam::{DMat3, DVec3, Quat, Vec3};

/// `Rz(yaw) Ry(pitch) Rx(roll)` written out element by element (not via quaternions).
fn rpy(r: f64, p: f64, y: f64) -> DMat3 {
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sy, cy) = y.sin_cos();
    DMat3::from_cols(
        DVec3::new(cy * cp, sy * cp, -sp),
        DVec3::new(cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr),
        DVec3::new(cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr),
    )
}

/// Rotation about z by `a` (every Digit joint turns about ±z).
fn rz(a: f64) -> DMat3 {
    let (s, c) = a.sin_cos();
    DMat3::from_cols(DVec3::new(c, s, 0.0), DVec3::new(-s, c, 0.0), DVec3::Z)
}

fn digit() -> Option<Robot> {
    let path = common::shared_path("data/digit-v3/digit_model.urdf")?;
    Some(Robot::from_urdf_file(&path).expect("the Digit URDF loads"))
}

#[test]
fn digit_forward_kinematics_matches_hand_composed_positions() {
    let Some(robot) = digit() else { return };
    assert_eq!(robot.links.len(), 29);
    assert_eq!(robot.link_names()[robot.root], "torso");
    assert_eq!(robot.dof(), 24, "{:?}", robot.joint_names());
    let left_hip_roll = robot.link_index("left_hip_roll").unwrap();
    let left_hip_yaw = robot.link_index("left_hip_yaw").unwrap();
    let left_hip_pitch = robot.link_index("left_hip_pitch").unwrap();
    let names = robot.joint_names();
    let slot = |n: &str| names.iter().position(|x| *x == n).unwrap();

    for (roll, yaw) in [(0.0f64, 0.0f64), (0.3, -0.2), (-0.5, 0.6)] {
        let mut q = vec![0.0f32; robot.dof()];
        q[slot("left-hip-roll")] = roll as f32;
        q[slot("left-hip-yaw")] = yaw as f32;
        let poses = robot.forward_kinematics(&Pose::IDENTITY, &q).unwrap();
        // From the URDF: left-hip-roll at xyz (-0.001, 0.091, 0), rpy (1.5708, -1.19555,
        // -1.5708), axis z; left-hip-yaw at (-0.0505, 0, 0.044), rpy (0, -1.5708, 0),
        // axis z; left-hip-pitch at (0, 0.004, 0.068), rpy (-1.5708, -0.7854, 3.1416).
        let half = std::f64::consts::FRAC_PI_2;
        let t1 = DVec3::new(-0.001, 0.091, 0.0);
        let r1 = rpy(half, -1.1955506, -half) * rz(roll);
        let t2 = t1 + r1 * DVec3::new(-0.0505, 0.0, 0.044);
        let r2 = r1 * rpy(0.0, -half, 0.0) * rz(yaw);
        let t3 = t2 + r2 * DVec3::new(0.0, 0.004, 0.068);
        for (link, expected) in [
            (left_hip_roll, t1),
            (left_hip_yaw, t2),
            (left_hip_pitch, t3),
        ] {
            let got = poses[link].translation.as_dvec3();
            assert!(
                (got - expected).length() < 1e-5,
                "{}: {got} vs {expected} at roll {roll}, yaw {yaw}",
                robot.links[link].name
            );
        }
    }
    // A base pose moves every link rigidly.
    let base = Pose::new(Quat::from_rotation_y(0.7), Vec3::new(0.2, -0.1, 2.5));
    let q = vec![0.1f32; robot.dof()];
    let at_origin = robot.forward_kinematics(&Pose::IDENTITY, &q).unwrap();
    let moved = robot.forward_kinematics(&base, &q).unwrap();
    for (a, b) in at_origin.iter().zip(&moved) {
        assert!((base.transform_point(a.translation) - b.translation).length() < 1e-5);
    }
    // The meshes loaded, mirrored ones with their winding flipped (outward volume).
    for l in &robot.links {
        if !l.mesh.triangles.is_empty() {
            assert!(l.mesh.signed_volume() > 0.0, "{} is inside out", l.name);
        }
    }
}

#[test]
fn bad_joint_vectors_and_files_are_clear_errors() {
    let robot = humanoid().unwrap();
    let err = robot
        .forward_kinematics(&Pose::IDENTITY, &[0.0; 3])
        .unwrap_err();
    assert!(err.to_string().contains("3 values for 24"), "{err}");
    let mut q = vec![0.0; robot.dof()];
    q[5] = f32::NAN;
    assert!(robot.forward_kinematics(&Pose::IDENTITY, &q).is_err());
    let err = Robot::from_urdf_str(
        "<robot name='x'><link name='a'/><link name='b'/></robot>",
        std::path::Path::new("."),
        std::path::Path::new("two.urdf"),
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("two.urdf") && err.to_string().contains("2 roots"),
        "{err}"
    );
    let err = Robot::from_urdf_file(std::path::Path::new("no/such.urdf")).unwrap_err();
    assert!(err.to_string().contains("no/such.urdf"), "{err}");
}

#[test]
fn the_built_in_humanoid_has_digits_links_and_joint_tree() {
    let h = humanoid().unwrap();
    assert_eq!(h.links.len(), 29);
    assert_eq!(h.dof(), 24);
    assert!(h.links.iter().all(|l| !l.mesh.triangles.is_empty()));
    // Standing at zero motion: feet below the torso, shoulders above, left on +y.
    let poses = h.forward_kinematics(&Pose::IDENTITY, &[0.0; 24]).unwrap();
    let at = |n: &str| poses[h.link_index(n).unwrap()].translation;
    assert!(at("left_toe_roll").z < -0.8 && at("right_toe_roll").z < -0.8);
    assert!(at("left_elbow").z > 0.0 && at("left_elbow").y > 0.1 && at("right_elbow").y < -0.1);
    let Some(digit) = digit() else { return };
    let mut ours: Vec<(String, String, String, bool)> = h
        .joints
        .iter()
        .map(|j| {
            (
                j.name.clone(),
                h.links[j.parent].name.clone(),
                h.links[j.child].name.clone(),
                j.kind == JointKind::Fixed,
            )
        })
        .collect();
    let mut theirs: Vec<(String, String, String, bool)> = digit
        .joints
        .iter()
        .map(|j| {
            (
                j.name.clone(),
                digit.links[j.parent].name.clone(),
                digit.links[j.child].name.clone(),
                j.kind == JointKind::Fixed,
            )
        })
        .collect();
    ours.sort();
    theirs.sort();
    assert_eq!(ours, theirs);
}

/// A link's joint location is where its joint sits on its parent: the parent's pose
/// applied to the joint's origin in the parent frame, whatever the joint's angle (a
/// revolute joint turns about its own origin). Composed here from the joint table for a
/// bent pose of the humanoid (and of Digit where its file is at hand); the centres are
/// elsewhere for the long links. The point's names parse and print as the flags spell
/// them.
#[test]
fn joint_locations_are_where_each_joint_sits_on_its_parent() {
    use beliefscope::robot::LinkPoint;
    let h = humanoid().unwrap();
    let mut robots = vec![h];
    robots.extend(digit());
    for robot in &robots {
        let q: Vec<f32> = (0..robot.dof())
            .map(|k| 0.3 * ((k % 5) as f32 - 2.0))
            .collect();
        let camera_from_root = Pose::from_translation(Vec3::new(0.1, -0.2, 2.5));
        let poses = robot.forward_kinematics(&camera_from_root, &q).unwrap();
        let joints = robot.link_points(&poses, LinkPoint::Joint);
        let centres = robot.link_points(&poses, LinkPoint::Centre);
        assert_eq!(centres, robot.link_centres(&poses));
        let root = (0..robot.links.len())
            .find(|&l| robot.joints.iter().all(|j| j.child != l))
            .unwrap();
        assert!((joints[root] - camera_from_root.translation).length() < 1e-5);
        let mut apart = 0;
        for j in &robot.joints {
            let expected = poses[j.parent].transform_point(j.parent_from_joint.translation);
            let got = joints[j.child];
            assert!(
                (got - expected).length() < 1e-4,
                "{}: {got} vs {expected}",
                j.name
            );
            apart += usize::from((centres[j.child] - got).length() > 0.05);
        }
        assert!(
            apart >= 8,
            "{}: {apart} links with a centre apart",
            robot.name
        );
    }
    for p in LinkPoint::ALL {
        assert_eq!(p.name().parse::<LinkPoint>(), Ok(p));
    }
    assert!("middle".parse::<LinkPoint>().is_err());
}

/// A URDF's mesh visuals load by their extension: binary STL (written here), ASCII STL and
/// OBJ, each with the file's triangles and the visual's scale; an unknown format is an
/// error naming the link and the file.
#[test]
fn urdf_visuals_load_from_stl_and_obj() {
    use beliefscope::mesh::{builtin, write_obj, write_stl};
    let dir = std::env::temp_dir().join(format!("beliefscope-urdf-stl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cube = builtin::cuboid(glam::Vec3::new(0.2, 0.1, 0.4));
    write_stl(&dir.join("body.stl"), &cube).unwrap();
    write_obj(&dir.join("arm.obj"), &cube).unwrap();
    std::fs::write(
        dir.join("tip.STL"),
        "solid tip\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 0.1 0 0\n   \
         vertex 0 0.1 0\n  endloop\n endfacet\nendsolid tip\n",
    )
    .unwrap();
    let urdf = |tip: &str| {
        format!(
            "<robot name='r'>\
             <link name='body'><visual><geometry><mesh filename='package://r/body.stl'/></geometry></visual></link>\
             <link name='arm'><visual><geometry><mesh filename='arm.obj' scale='2 2 2'/></geometry></visual></link>\
             <link name='tip'><visual><geometry><mesh filename='{tip}'/></geometry></visual></link>\
             <joint name='a' type='revolute'><parent link='body'/><child link='arm'/><axis xyz='0 0 1'/>\
             <limit lower='-1' upper='1' effort='1' velocity='1'/></joint>\
             <joint name='b' type='fixed'><parent link='arm'/><child link='tip'/></joint>\
             </robot>"
        )
    };
    let robot = Robot::from_urdf_str(&urdf("tip.STL"), &dir, &dir.join("r.urdf")).unwrap();
    let extent = |name: &str| {
        let l = &robot.links[robot.link_index(name).unwrap()];
        (l.mesh.triangles.len(), l.mesh.bounds().unwrap().extent())
    };
    let (n, e) = extent("body");
    assert_eq!(n, cube.triangles.len());
    assert!((e - glam::Vec3::new(0.2, 0.1, 0.4)).length() < 1e-6, "{e}");
    let body = &robot.links[robot.link_index("body").unwrap()].mesh;
    assert_eq!(
        body.positions.len(),
        cube.positions.len(),
        "shared corners merged"
    );
    let (_, e) = extent("arm");
    assert!((e - glam::Vec3::new(0.4, 0.2, 0.8)).length() < 1e-6, "{e}");
    let (n, e) = extent("tip");
    assert_eq!(n, 1);
    assert!((e - glam::Vec3::new(0.1, 0.1, 0.0)).length() < 1e-6, "{e}");
    std::fs::write(dir.join("tip.dae"), "<COLLADA/>").unwrap();
    let err = Robot::from_urdf_str(&urdf("tip.dae"), &dir, &dir.join("r.urdf")).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("tip") && msg.contains("tip.dae") && msg.contains(".dae"),
        "{msg}"
    );
    std::fs::write(dir.join("bad.stl"), b"not an stl at all").unwrap();
    let err = Robot::from_urdf_str(&urdf("bad.stl"), &dir, &dir.join("r.urdf")).unwrap_err();
    assert!(err.to_string().contains("bad.stl"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
