//! BVH conventions checked against hand-computed rotation matrices (independent of glam).
#![allow(missing_docs, reason = "integration tests are not API")]

mod common;

use common::{add, apply, assert_close, mul, rot};
use duet_core::body::fk::forward_kinematics;
use duet_core::bvh::parse;
use duet_core::units::{Unit, guess_units};

const ORDERS: [&str; 6] = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"];

fn chain(order: &str, angles: [f64; 3]) -> String {
    let names: Vec<String> = order.chars().map(|c| format!("{c}rotation")).collect();
    format!(
        "HIERARCHY\nROOT A\n{{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition {}\n \
         JOINT B\n {{\n  OFFSET 1 0 0\n  CHANNELS 3 {}\n  End Site\n  {{\n   OFFSET 0 2 0\n  }}\n }}\n}}\n\
         MOTION\nFrames: 1\nFrame Time: 0.01\n0.5 0.25 -1 {} {} {} {} {} {}\n",
        names.join(" "),
        names.join(" "),
        angles[0],
        angles[1],
        angles[2],
        angles[2],
        angles[0],
        angles[1]
    )
}

#[test]
fn every_rotation_order_is_intrinsic_in_channel_order() {
    for order in ORDERS {
        let ang = [90.0, 30.0, -45.0];
        let m = parse(chain(order, ang).as_bytes(), "chain.bvh").unwrap();
        let pose = forward_kinematics(&m, true);
        let axes: Vec<char> = order.chars().collect();
        let r_root = mul(
            &mul(&rot(axes[0], ang[0]), &rot(axes[1], ang[1])),
            &rot(axes[2], ang[2]),
        );
        let child_ang = [ang[2], ang[0], ang[1]];
        let r_child = mul(
            &mul(&rot(axes[0], child_ang[0]), &rot(axes[1], child_ang[1])),
            &rot(axes[2], child_ang[2]),
        );
        let root = [0.5, 0.25, -1.0];
        let b = add(root, apply(&r_root, [1.0, 0.0, 0.0]));
        let tip = add(b, apply(&mul(&r_root, &r_child), [0.0, 2.0, 0.0]));
        assert_close(root, pose.positions[0], 1e-6, order);
        assert_close(b, pose.positions[1], 1e-6, order);
        assert_close(tip, pose.end_sites[0], 1e-5, order);
    }
}

#[test]
fn ninety_degrees_per_axis() {
    // 90 degrees about Z takes the +X bone to +Y; about Y takes it to -Z; about X leaves it.
    for (axis, expect) in [
        ('Z', [0.0, 1.0, 0.0]),
        ('Y', [0.0, 0.0, -1.0]),
        ('X', [1.0, 0.0, 0.0]),
    ] {
        let src = format!(
            "HIERARCHY\nROOT r\n{{\nOFFSET 0 0 0\nCHANNELS 1 {axis}rotation\nEnd Site\n{{\nOFFSET 1 0 0\n}}\n}}\nMOTION\nFrames: 1\nFrame Time: 0.1\n90\n"
        );
        let m = parse(src.as_bytes(), "x").unwrap();
        assert_close(
            expect,
            forward_kinematics(&m, false).end_sites[0],
            1e-6,
            &axis.to_string(),
        );
    }
}

#[test]
fn position_channels_replace_offset_on_every_joint() {
    // Static dummy root; the moving translation sits on its child; every joint has 6 channels
    // and the non-root position channels equal OFFSET. Adding would double every bone.
    let src = "HIERARCHY
ROOT Dummy
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Hips
  {
    OFFSET 0 90 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT Leg
    {
      OFFSET 0 -90 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -5 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 0 0 0 0 0 10 90 20 0 0 0 0 -90 0 0 0 0
0 0 0 0 0 0 12 91 20 0 0 0 0 -90 0 0 0 0
";
    let m = parse(src.as_bytes(), "replace.bvh").unwrap();
    let pose = forward_kinematics(&m, false);
    assert_close([10.0, 90.0, 20.0], pose.positions[1], 1e-5, "hips frame 0");
    assert_close([10.0, 0.0, 20.0], pose.positions[2], 1e-5, "leg frame 0");
    assert_close([12.0, 91.0, 20.0], pose.positions[4], 1e-5, "hips frame 1");
    assert_close(
        [12.0, -4.0, 20.0],
        pose.end_sites[1],
        1e-5,
        "foot tip frame 1",
    );
    assert!(
        (m.frame_time - 0.033_333_3).abs() < 1e-15,
        "frame time kept as a float"
    );
}

#[test]
fn translation_is_not_rotated_by_its_own_joint() {
    let src = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 6 Zrotation Xrotation Yrotation Xposition Yposition Zposition\n\
               End Site\n{\nOFFSET 1 0 0\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.01\n90 0 0 3 0 0\n";
    let m = parse(src.as_bytes(), "x").unwrap();
    let pose = forward_kinematics(&m, false);
    assert_close([3.0, 0.0, 0.0], pose.positions[0], 1e-6, "root");
    assert_close([3.0, 1.0, 0.0], pose.end_sites[0], 1e-6, "tip");
}

#[test]
fn whitespace_names_numbers_and_partial_channels() {
    let src = "\u{feff}HIERARCHY\r\nROOT  mixamorig:Hips  \r\n{\r\n\tOFFSET\t0.0 1e-05 -0 \t\r\n\tCHANNELS 3 Zrotation Xrotation Yrotation \r\n\
               \tJOINT Left Upper Arm {\r\tOFFSET .5 0 0\n\t\tCHANNELS 2 Xrotation Zrotation\n\
               \t\tJOINT Static\n\t\t{\n\t\t\tOFFSET 1 0 0\n\t\t\tCHANNELS 0\n\t\t\tEnd Site\n\t\t\t{ OFFSET 1 0 0 }\n\t\t}\n\t}\n}\n\
               MOTION\r\nFrames:\t2\r\nFrame Time: 8.333e-3   \r\n\
               0 0 0\t-2.25e+01 90\n\r0 0 0 \n 0 90   \t\t\r\n";
    let m = parse(src.as_bytes(), "mixed.bvh").unwrap();
    let names: Vec<&str> = m.skeleton.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["mixamorig:Hips", "Left Upper Arm", "Static"]);
    assert_eq!(m.skeleton.parents(), [-1, 0, 1]);
    assert_eq!(m.num_frames(), 2);
    assert_eq!(m.num_channels(), 5);
    assert!((m.frame_time - 0.008_333).abs() < 1e-15);
    assert_eq!(m.frame(0), [0.0, 0.0, 0.0, -22.5, 90.0]);
    let pose = forward_kinematics(&m, false);
    // Frame 0: arm = Rx(-22.5) Rz(90) takes +X to +Y rotated about X by -22.5.
    let r = mul(&rot('X', -22.5), &rot('Z', 90.0));
    let tip = add(
        add([0.5, 1e-5, 0.0], apply(&r, [1.0, 0.0, 0.0])),
        apply(&r, [1.0, 0.0, 0.0]),
    );
    assert_close(tip, pose.end_sites[0], 1e-5, "end site frame 0");
    // Frame 1: arm Rz(90) only (channel order X then Z with X = 0).
    let r1 = rot('Z', 90.0);
    let tip1 = add(
        add([0.5, 1e-5, 0.0], apply(&r1, [1.0, 0.0, 0.0])),
        apply(&r1, [1.0, 0.0, 0.0]),
    );
    assert_close(tip1, pose.end_sites[1], 1e-5, "end site frame 1");
}

#[test]
fn root_without_position_channels_stays_at_its_offset() {
    let src = "HIERARCHY\nROOT r\n{\nOFFSET 1 2 3\nCHANNELS 3 Yrotation Xrotation Zrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.04\n45 0 0\n";
    let m = parse(src.as_bytes(), "x").unwrap();
    assert_close(
        [1.0, 2.0, 3.0],
        forward_kinematics(&m, false).positions[0],
        1e-6,
        "root",
    );
}

#[test]
fn units_from_the_rest_height_of_a_take_without_frames() {
    let make = |h: f64| {
        format!(
            "HIERARCHY\nROOT r\n{{\nOFFSET 0 0 0\nCHANNELS 0\nEnd Site\n{{\nOFFSET 0 {h} 0\n}}\n}}\nMOTION\nFrames: 0\nFrame Time: 0.01\n"
        )
    };
    let guess = |h: f64| guess_units(&parse(make(h).as_bytes(), "u").unwrap());
    let unit = |h: f64| guess(h).unit;
    assert_eq!(unit(1.7), Some(Unit::Meters));
    assert_eq!(unit(170.0), Some(Unit::Centimeters));
    assert_eq!(unit(67.0), Some(Unit::Inches));
    assert_eq!(unit(10.0), None);
    // Millimetres are tried too: no other unit makes 1700 a person.
    assert_eq!(unit(1700.0), Some(Unit::Millimeters));
    assert_eq!(unit(5000.0), None);
    // 90 is a child in centimeters or a tall adult in inches: no guess, and it says why.
    let g = guess(90.0);
    assert_eq!(g.unit, None);
    assert_eq!(g.plausible, vec![Unit::Centimeters, Unit::Inches]);
    assert!(
        g.reasoning.contains("cm and in all give a human size"),
        "{}",
        g.reasoning
    );
}
