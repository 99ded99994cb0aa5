//! Property tests: the parser never panics on random or mutated input, keeps the corpus of past
//! crashers as regressions, and write -> parse is exact for random skeletons and motions.
#![allow(missing_docs, reason = "integration tests are not API")]

use std::path::Path;

use duet_core::body::fk::forward_kinematics;
use duet_core::bvh::{parse, write};
use duet_core::{Axis, Channel, EndSite, Joint, Motion, Skeleton};
use glam::DVec3;
use proptest::prelude::*;

const SEED_FILE: &str = include_str!("corpus/valid_small.bvh");

fn no_panic(bytes: &[u8]) {
    if let Ok(m) = parse(bytes, "fuzz") {
        // Whatever parses must also pose and write without panicking.
        let _ = forward_kinematics(&m, true);
        let again = parse(write(&m).as_bytes(), "rewritten").expect("written file must parse");
        assert_eq!(again.channels(), m.channels());
    }
}

#[test]
fn corpus_of_crashers_and_edge_cases() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        no_panic(&std::fs::read(&path).unwrap());
        n += 1;
    }
    assert!(n >= 5, "corpus has {n} files");
}

fn channel_strategy() -> impl Strategy<Value = Vec<Channel>> {
    let all = vec![
        Channel::Position(Axis::X),
        Channel::Position(Axis::Y),
        Channel::Position(Axis::Z),
        Channel::Rotation(Axis::X),
        Channel::Rotation(Axis::Y),
        Channel::Rotation(Axis::Z),
    ];
    Just(all)
        .prop_shuffle()
        .prop_flat_map(|v| (0..=6usize).prop_map(move |n| v[..n].to_vec()))
}

prop_compose! {
    fn motion_strategy()(
        layout in prop::collection::vec((channel_strategy(), any::<u8>()), 1..8),
        frames in 0..5usize,
        seed in any::<u64>(),
    ) -> Motion {
        let mut sk = Skeleton::default();
        let mut rng = seed;
        let mut next = || {
            rng = rng.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            // Values with awkward decimal expansions, signs and magnitudes.
            ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 10f64.powi(((rng >> 3) % 7) as i32 - 2)
        };
        // Parents drawn from the ancestors of the previous joint keep file (depth-first) order.
        let mut path: Vec<usize> = Vec::new();
        for (k, (channels, parent)) in layout.iter().enumerate() {
            let parent = (k > 0).then(|| {
                let depth = usize::from(*parent) % path.len();
                path.truncate(depth + 1);
                path[depth]
            });
            path.push(k);
            sk.joints.push(Joint {
                name: format!("joint:{k} part"),
                parent,
                offset: DVec3::new(next(), next(), next()),
                channels: channels.clone(),
                first_channel: 0,
            });
        }
        sk.end_sites.push(EndSite { parent: layout.len() - 1, offset: DVec3::new(next(), 1.0, 0.0) });
        sk.renumber_channels();
        let values: Vec<f64> = (0..frames * sk.num_channels()).map(|_| next()).collect();
        Motion::new(sk, 0.008_333_333_333_333_333, values).unwrap()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        no_panic(&bytes);
    }

    #[test]
    fn random_tokens_never_panic(tokens in prop::collection::vec(
        prop::sample::select(vec!["HIERARCHY", "ROOT", "JOINT", "End", "Site", "{", "}", "OFFSET",
            "CHANNELS", "3", "6", "0", "Xrotation", "Yposition", "MOTION", "Frames:", "Frame", "Time:",
            "1", "0.01", "-2e3", "nan", "a:b", "\n", "\t", "\r"]), 0..80)) {
        no_panic(tokens.join(" ").as_bytes());
    }

    #[test]
    fn mutated_valid_file_never_panics(edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0..3u8), 1..6)) {
        let mut bytes = SEED_FILE.as_bytes().to_vec();
        for (at, byte, kind) in edits {
            if bytes.is_empty() { break; }
            let i = at.index(bytes.len());
            match kind {
                0 => bytes[i] = byte,
                1 => { bytes.remove(i); }
                _ => bytes.truncate(i),
            }
        }
        no_panic(&bytes);
    }

    #[test]
    fn write_then_parse_is_exact(m in motion_strategy()) {
        let text = write(&m);
        let back = parse(text.as_bytes(), "roundtrip").unwrap();
        prop_assert_eq!(&back, &m);
    }
}

#[test]
fn writing_a_skeleton_not_in_file_order_keeps_values_with_their_joints() {
    let src = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Yrotation\n\
               JOINT a\n{\nOFFSET 1 0 0\nCHANNELS 1 Zrotation\nJOINT a2\n{\nOFFSET 1 0 0\nCHANNELS 1 Xrotation\n}\n}\n\
               JOINT b\n{\nOFFSET 0 1 0\nCHANNELS 1 Xrotation\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n10 20 30 40\n";
    let m = parse(src.as_bytes(), "x").unwrap();
    // Reorder to r, a, b, a2 (parents still first, but not depth-first).
    let mut sk = m.skeleton.clone();
    let order = [0usize, 1, 3, 2];
    sk.joints = order
        .iter()
        .map(|&i| m.skeleton.joints[i].clone())
        .collect();
    sk.joints[1].parent = Some(0);
    sk.joints[2].parent = Some(0);
    sk.joints[3].parent = Some(1);
    sk.renumber_channels();
    let reordered = Motion::new(sk, 0.1, vec![10.0, 20.0, 40.0, 30.0]).unwrap();
    let back = parse(write(&reordered).as_bytes(), "y").unwrap();
    assert_eq!(back, m);
}
