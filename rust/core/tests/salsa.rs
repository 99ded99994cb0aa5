//! Real recordings (CMU salsa, meters): reported as ignored when
//! `../shared/data/bvh/cmu-salsa` is absent (the build script sets `cfg(salsa_data)`).
#![allow(missing_docs, reason = "integration tests are not API")]

use std::path::PathBuf;

use duet_core::body::fk::forward_kinematics;
use duet_core::bvh::{parse_with, read_file, write};
use duet_core::units::{Unit, guess_units};

fn salsa_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/bvh/cmu-salsa")
}

#[test]
#[cfg_attr(not(salsa_data), ignore = "needs ../shared/data/bvh/cmu-salsa")]
fn salsa_files_parse_with_their_documented_layout() {
    let dir = salsa_dir();
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "bvh"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 16);
    for path in &files {
        let bytes = std::fs::read(path).unwrap();
        let name = path.display().to_string();
        let m = parse_with(&bytes, &name, true).unwrap();
        assert_eq!(m.skeleton.num_joints(), 43, "{name}");
        assert_eq!(m.skeleton.end_sites.len(), 14, "{name}");
        assert_eq!(m.skeleton.joints[0].name, "hip");
        assert!((m.frame_time - 0.008_333).abs() < 1e-12);
        assert_eq!(guess_units(&m).unit, Some(Unit::Meters), "{name}");
        // The parallel and single-thread paths agree exactly.
        let seq = parse_with(&bytes, &name, false).unwrap();
        assert_eq!(seq, m, "{name}");
    }
    let m = read_file(&dir.join("60_01_scaled.bvh")).unwrap();
    assert_eq!(m.num_frames(), 2242);
    let pose = forward_kinematics(&m, false);
    // Standing dancer in meters: head well above hips, feet near the floor.
    let heights: Vec<f32> = pose.positions.iter().map(|p| p.y).collect();
    let (lo, hi) = heights
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &y| (a.min(y), b.max(y)));
    assert!(lo > -0.2 && hi < 2.2 && hi > 1.3, "heights {lo}..{hi}");
    let back = duet_core::bvh::parse(write(&m).as_bytes(), "rewritten").unwrap();
    assert_eq!(back, m);
}
