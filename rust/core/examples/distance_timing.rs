//! Times the all-pairs distance pass over BVH files in meters:
//! `cargo run --release --example distance_timing -- FILES...`.
#![allow(
    missing_docs,
    clippy::print_stdout,
    reason = "a timing example: it prints its figures"
)]

use std::time::Instant;

use duet_core::distance::{Progress, default_joint_weight, transition_candidates};

fn main() {
    let files: Vec<String> = std::env::args().skip(1).collect();
    let motions: Vec<_> = files
        .iter()
        .map(|f| duet_core::bvh::read_file(std::path::Path::new(f)).expect("valid BVH"))
        .collect();
    let sk = &motions[0].skeleton;
    let weights: Vec<f64> = sk
        .joints
        .iter()
        .map(|j| default_joint_weight(&j.name, j.parent.is_none()))
        .collect();
    let poses: Vec<_> = motions
        .iter()
        .map(|m| duet_core::body::fk::forward_kinematics(m, false).positions)
        .collect();
    let clips: Vec<&[glam::Vec3]> = poses.iter().map(Vec::as_slice).collect();
    let frames: usize = motions.iter().map(duet_core::Motion::num_frames).sum();
    let k = (1.0 / (3.0 * motions[0].frame_time)).round() as usize;
    let t = Instant::now();
    let c = transition_candidates(
        &clips,
        sk.num_joints(),
        &weights,
        k,
        k,
        &Progress::default(),
    )
    .expect("pass");
    println!(
        "{frames} frames, window {k}: {:.3} s, {} minima, {} pairs, median {:?}",
        t.elapsed().as_secs_f64(),
        c.minima.len(),
        c.pairs,
        c.histogram.quantile(0.5)
    );
}
