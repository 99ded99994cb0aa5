//! Builds a motion graph from BVH files in meters and prints its statistics:
//! `cargo run --release --example graph_build -- [--measure N] FILES...`.
#![allow(
    missing_docs,
    clippy::print_stdout,
    reason = "a timing example: it prints its figures"
)]

use std::time::Instant;

use duet_core::distance::{Progress, default_joint_weight};
use duet_core::graph::{GraphClip, GraphParams, MeasureSpec, MotionGraph, Threshold};

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut measure = None;
    if args.first().map(String::as_str) == Some("--measure") {
        measure = Some(args[1].parse::<usize>().expect("frames per measure"));
        args.drain(..2);
    }
    let clips: Vec<GraphClip> = args
        .iter()
        .map(|f| {
            let m = duet_core::bvh::read_file(std::path::Path::new(f)).expect("valid BVH");
            GraphClip::new(f.clone(), m)
        })
        .collect();
    let sk = &clips[0].motion.skeleton;
    let k = (1.0 / (3.0 * clips[0].motion.frame_time)).round() as usize;
    let params = GraphParams {
        window: k,
        weights: sk
            .joints
            .iter()
            .map(|j| default_joint_weight(&j.name, j.parent.is_none()))
            .collect(),
        threshold: Threshold::Quantile(0.02),
        band: k,
        measure: measure.map(|n| MeasureSpec {
            beats: None,
            frames: n,
            first_downbeat: vec![0; args.len()],
        }),
        transition: duet_core::graph::TransitionMethod::Blend,
        carrier: None,
        analysis: 1,
    };
    let t = Instant::now();
    let g = MotionGraph::build(clips, &params, &Progress::default()).expect("graph");
    println!(
        "{:.2} s: {} nodes, {} edges, {} transitions; info {:?}",
        t.elapsed().as_secs_f64(),
        g.nodes.len(),
        g.edges.len(),
        g.transitions.len(),
        (
            g.info.threshold,
            g.info.candidates,
            g.info.transitions_before,
            g.info.pruned
        )
    );
}
