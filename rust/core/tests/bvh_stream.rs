//! The streaming BVH writer: a loadable file after every frame, exact values, no NaN, repair.
#![allow(missing_docs, reason = "integration tests are not API")]

use std::io::Write as _;

use duet_core::body::fk::{forward_kinematics_frame, global_to_local};
use duet_core::body::skeleton::Skeleton;
use duet_core::bvh::{StreamWriter, read_file, repair};
use glam::{DQuat, DVec3, EulerRot, Quat, Vec3};

fn arm() -> Skeleton {
    let names: Vec<String> = ["Hips", "Spine 1", "Left Arm", ""]
        .iter()
        .map(|s| (*s).to_string())
        .collect();
    let parents = [None, Some(0), Some(1), Some(2)];
    let offsets = [
        DVec3::new(9.0, 9.0, 9.0),
        DVec3::new(0.0, 0.3, 0.0),
        DVec3::new(0.2, 0.1, 0.0),
        DVec3::new(0.3, 0.0, 0.0),
    ];
    Skeleton::from_bones(
        &names,
        &parents,
        &offsets,
        &[(3, DVec3::new(0.1, 0.0, 0.0))],
    )
    .unwrap()
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("duet-stream-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn the_layout_recorders_write() {
    let sk = arm();
    let names = sk.joint_names();
    assert_eq!(names, ["Hips", "Spine_1", "Left_Arm", "bone"]);
    assert_eq!(
        sk.joints[0].offset,
        DVec3::ZERO,
        "the root's position channels replace it"
    );
    assert_eq!(sk.num_channels(), 6 + 3 * 3);
    for (parents, why) in [
        (vec![None, None, Some(1), Some(2)], "second root"),
        (
            vec![None, Some(2), Some(1), Some(2)],
            "parents must come first",
        ),
    ] {
        let e = Skeleton::from_bones(&names, &parents, &[DVec3::ZERO; 4], &[]).unwrap_err();
        assert!(e.to_string().contains(why), "{e}");
    }
}

#[test]
fn every_frame_is_a_complete_file_with_exact_values() {
    let path = tmp("frames.bvh");
    let sk = arm();
    let mut w = StreamWriter::create(&path, sk.clone(), 1.0 / 120.0).unwrap();
    assert_eq!(read_file(&path).unwrap().num_frames(), 0);
    let mut want = Vec::new();
    for f in 0..25 {
        let t = f64::from(f) * 0.1;
        let rot: Vec<DQuat> = (0..4)
            .map(|j| DQuat::from_euler(EulerRot::ZXY, 0.3 * t, 0.2 * f64::from(j), -t))
            .collect();
        let mut tr: Vec<DVec3> = sk.joints.iter().map(|j| j.offset).collect();
        tr[0] = DVec3::new(t, 0.9, -t);
        let fill = usize::from(f == 10) * 3;
        w.append_local(&rot, &tr, fill).unwrap();
        for _ in 0..fill {
            want.push(want.last().cloned().unwrap());
        }
        want.push((rot, tr));
        let m = read_file(&path).unwrap();
        assert_eq!(m.num_frames(), want.len(), "loadable after frame {f}");
    }
    assert_eq!(w.finish().unwrap(), 28);
    let m = read_file(&path).unwrap();
    assert!((m.frame_time - 1.0 / 120.0).abs() < 1e-15);
    let local = m.local_drotations();
    let trans = m.local_translations();
    for (f, (rot, tr)) in want.iter().enumerate() {
        for j in 0..4 {
            let got = local[f * 4 + j];
            assert!(got.dot(rot[j]).abs() > 1.0 - 1e-12, "frame {f} joint {j}");
            assert!(
                (trans[f * 4 + j] - tr[j]).length() < 1e-12,
                "frame {f} joint {j}"
            );
        }
    }
}

#[test]
fn non_finite_frames_are_refused_and_nothing_is_written() {
    let path = tmp("nan.bvh");
    let mut w = StreamWriter::create(&path, arm(), 0.01).unwrap();
    let rot = vec![DQuat::IDENTITY; 4];
    let mut tr = vec![DVec3::ZERO; 4];
    w.append_local(&rot, &tr, 0).unwrap();
    let before = std::fs::read(&path).unwrap();
    tr[0].x = f64::NAN;
    assert!(w.append_local(&rot, &tr, 0).is_err());
    let mut values = vec![0.0; 15];
    values[7] = f64::INFINITY;
    let e = w.append_channels(&values).unwrap_err().to_string();
    assert!(e.contains("value 7 of frame 1"), "{e}");
    assert_eq!(std::fs::read(&path).unwrap(), before);
    assert_eq!(w.frames(), 1);
}

#[test]
fn repair_recounts_a_file_cut_by_a_hard_kill() {
    let path = tmp("cut.bvh");
    let mut w = StreamWriter::create(&path, arm(), 0.01).unwrap();
    w.append_channels(&[0.5; 15 * 4]).unwrap();
    drop(w);
    // Killed between a line and its count, in the middle of the next line.
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(&path)
        .unwrap();
    f.write_all(b"1 2 3 4 5 6 7 8 9 10 11 12 13 14 15\n1 2 3")
        .unwrap();
    drop(f);
    assert_eq!(repair(&path).unwrap(), 5);
    let m = read_file(&path).unwrap();
    assert_eq!(m.num_frames(), 5);
    assert_eq!(m.frame(4)[14].to_bits(), 15.0f64.to_bits());
    assert!(repair(&tmp("none.bvh")).is_err());
}

#[test]
fn global_to_local_inverts_forward_kinematics() {
    let sk = arm();
    let rot: Vec<Quat> = (0..4)
        .map(|j| Quat::from_euler(EulerRot::ZXY, 0.4, -0.3 * j as f32, 1.1))
        .collect();
    let tr: Vec<Vec3> = vec![
        Vec3::new(1.0, 0.9, -2.0),
        Vec3::new(0.0, 0.3, 0.0),
        Vec3::new(0.2, 0.1, 0.0),
        Vec3::new(0.3, 0.0, 0.0),
    ];
    let (pos, grot) = forward_kinematics_frame(&sk, &rot, &tr);
    let parents: Vec<Option<usize>> = sk.joints.iter().map(|j| j.parent).collect();
    let (lrot, ltr) = global_to_local(&parents, &pos, &grot);
    for j in 0..4 {
        assert!(lrot[j].dot(rot[j]).abs() > 1.0 - 1e-6, "joint {j}");
        assert!((ltr[j] - tr[j]).length() < 1e-6, "joint {j}");
    }
}
