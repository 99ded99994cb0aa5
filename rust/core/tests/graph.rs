//! Motion graphs built from the embedded default takes: connectivity, measure synchrony,
//! playback continuity and the graph file.
#![allow(missing_docs, reason = "integration tests are not API")]

use std::collections::VecDeque;
use std::path::PathBuf;

use duet_core::body::floor::Floor;
use duet_core::distance::{Progress, default_joint_weight};
use duet_core::graph::{GraphClip, GraphParams, MeasureSpec, MotionGraph, Threshold, blend_weight};
use duet_core::{CoreError, bvh, graph_file};
use glam::DVec3;

fn default_clips() -> Vec<GraphClip> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../pyengine/default_data");
    ["steps_and_turns", "waves", "travel", "salsa", "party"]
        .iter()
        .map(|n| {
            let m = bvh::read_file(&dir.join(format!("{n}.bvh"))).expect("default take");
            GraphClip::new((*n).to_string(), m.scaled(0.01).expect("scaled"))
        })
        .collect()
}

fn params(clips: &[GraphClip], measure: Option<usize>) -> GraphParams {
    let sk = &clips[0].motion.skeleton;
    GraphParams {
        window: 33,
        weights: sk
            .joints
            .iter()
            .map(|j| default_joint_weight(&j.name, j.parent.is_none()))
            .collect(),
        threshold: Threshold::Quantile(if measure.is_some() { 0.1 } else { 0.005 }),
        band: 33,
        measure: measure.map(|frames| MeasureSpec {
            frames,
            beats: Some(4),
            first_downbeat: vec![0; clips.len()],
        }),
        transition: duet_core::graph::TransitionMethod::Blend,
        carrier: None,
        analysis: 1,
    }
}

fn build(measure: Option<usize>) -> MotionGraph {
    let clips = default_clips();
    let p = params(&clips, measure);
    MotionGraph::build(clips, &p, &Progress::default()).expect("graph")
}

/// Breadth-first reach from node 0, forwards or backwards.
fn reach(g: &MotionGraph, forward: bool) -> usize {
    let n = g.nodes.len();
    let mut adj = vec![Vec::new(); n];
    for e in &g.edges {
        let (a, b) = (e.from as usize, e.to as usize);
        if forward {
            adj[a].push(b);
        } else {
            adj[b].push(a);
        }
    }
    let mut seen = vec![false; n];
    seen[0] = true;
    let mut todo = VecDeque::from([0]);
    let mut count = 1;
    while let Some(v) = todo.pop_front() {
        for &w in &adj[v] {
            if !seen[w] {
                seen[w] = true;
                count += 1;
                todo.push_back(w);
            }
        }
    }
    count
}

fn walk(g: &MotionGraph, steps: usize, mut seed: u64) -> Vec<u32> {
    let mut node = 0u32;
    let mut out = Vec::new();
    for _ in 0..steps {
        seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        let r = g.out_edges(node);
        let n = u64::from(r.end - r.start);
        let e = r.start + ((seed >> 33) % n) as u32;
        out.push(e);
        node = g.edges[e as usize].to;
    }
    out
}

#[test]
fn free_graph_is_strongly_connected_with_consistent_edges() {
    let g = build(None);
    assert!(
        g.transitions.len() > 50,
        "{} transitions",
        g.transitions.len()
    );
    assert_eq!(reach(&g, true), g.nodes.len());
    assert_eq!(reach(&g, false), g.nodes.len());
    for (i, e) in g.edges.iter().enumerate() {
        assert!(e.frames > 0);
        assert!(g.out_edges(e.from).contains(&u32::try_from(i).unwrap()));
        let to = g.nodes[e.to as usize];
        match e.transition {
            None => {
                // A clip piece ends where its end node is, in the same clip.
                assert_eq!((to.clip, to.frame), (e.clip, e.tail.end));
                assert_eq!(g.nodes[e.from as usize].frame, e.tail.start);
            }
            Some(t) => {
                let t = g.transitions[t as usize];
                assert_eq!((to.clip, to.frame), (t.to_clip, t.to_frame + 1));
                assert!(t.distance <= g.info.threshold * (1.0 + 1e-3));
            }
        }
    }
}

#[test]
fn measure_graph_walks_keep_a_boundary_every_measure() {
    let g = build(Some(200));
    assert_eq!(reach(&g, true), g.nodes.len());
    assert_eq!(reach(&g, false), g.nodes.len());
    assert!(g.nodes.iter().all(|n| n.frame % 200 == 0));
    let w = walk(&g, 500, 9);
    assert!(w.iter().all(|&e| g.edges[e as usize].frames == 200));
    assert!(w.iter().any(|&e| g.edges[e as usize].transition.is_some()));
}

#[test]
fn blends_start_at_the_source_and_end_exactly_at_the_destination() {
    assert!((blend_weight(0, 33) - 1.0).abs() < 3.0 / (33.0 * 33.0));
    assert!(blend_weight(32, 33).abs() < 1e-12);
    let g = build(None);
    let (e, edge) = g
        .edges
        .iter()
        .enumerate()
        .find(|(_, e)| e.transition.is_some())
        .expect("a transition edge");
    let t = g.transitions[edge.transition.unwrap() as usize];
    let k = g.info.window;
    let last = g.edge_pose(e, k - 1);
    // The last blended frame is the destination frame, aligned.
    let dest = &g.clips[t.to_clip as usize];
    let mut want = duet_core::graph::LocalPose {
        rotations: dest.motion.local_rotations()[t.to_frame as usize * last.rotations.len()..]
            [..last.rotations.len()]
            .to_vec(),
        translations: dest.motion.local_translations()
            [t.to_frame as usize * last.rotations.len()..][..last.rotations.len()]
            .iter()
            .map(glam::DVec3::as_vec3)
            .collect(),
    };
    g.carrier().transform(&mut want, &t.align);
    for (a, b) in last.rotations.iter().zip(&want.rotations) {
        assert!(a.dot(*b).abs() > 1.0 - 1e-5, "{a} vs {b}");
    }
    assert!((last.translations[0] - want.translations[0]).length() < 1e-4);
}

#[test]
fn a_turn_about_a_point_leaves_it_and_turns_the_rest() {
    let (x, z, theta) = (1.5, -0.7, 0.6_f64);
    let t = Floor::about(theta, x, z);
    let c = t.apply(DVec3::new(x, 2.0, z));
    assert!((c - DVec3::new(x, 2.0, z)).length() < 1e-12);
    // A point 1 m along +Z from it ends 1 m away along the heading turned by theta.
    let q = t.apply(DVec3::new(x, 0.0, z + 1.0));
    assert!((q.x - (x + theta.sin())).abs() < 1e-12 && (q.z - (z + theta.cos())).abs() < 1e-12);
}

#[test]
fn floor_composition_applies_right_to_left() {
    let a = Floor {
        theta: 0.7,
        x0: 1.0,
        z0: -2.0,
    };
    let b = Floor {
        theta: -2.1,
        x0: 0.3,
        z0: 0.5,
    };
    let p = DVec3::new(0.4, 1.2, -0.9);
    let ab = a.then_after(&b);
    assert!((ab.apply(p) - a.apply(b.apply(p))).length() < 1e-12);
}

#[test]
fn graph_file_round_trips_and_refuses_damage() {
    let g = build(None);
    let bytes = graph_file::to_bytes(&g);
    let back = graph_file::from_bytes(&bytes, "mem").expect("round trip");
    assert_eq!(back.nodes, g.nodes);
    assert_eq!(back.edges, g.edges);
    assert_eq!(back.transitions, g.transitions);
    assert_eq!(back.info, g.info);
    let expect = |b: &[u8], what: &str| match graph_file::from_bytes(b, "f") {
        Err(CoreError::GraphFile { message, .. }) => {
            assert!(
                message.contains(what),
                "{message:?} should mention {what:?}"
            );
        }
        other => panic!("expected a graph file error about {what}, got {other:?}"),
    };
    expect(&bytes[..bytes.len() - 7], "truncated");
    expect(&bytes[..20], "truncated");
    expect(b"BVH", "not a Duet graph file");
    let mut flipped = bytes.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 1;
    expect(&flipped, "checksum");
    let mut version = bytes.clone();
    version[8] = 9;
    expect(&version, "version 9");
    let dir = std::env::temp_dir().join(format!("duet-graph-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("g.duetgraph");
    graph_file::save(&g, &path).unwrap();
    assert_eq!(graph_file::load(&path).unwrap().edges.len(), g.edges.len());
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        1,
        "no temporary file is left"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cancelling_stops_a_build() {
    let clips = default_clips();
    let p = params(&clips, None);
    let progress = Progress::default();
    progress
        .cancel
        .store(true, std::sync::atomic::Ordering::Relaxed);
    assert_eq!(
        MotionGraph::build(clips, &p, &progress).unwrap_err(),
        CoreError::Cancelled
    );
}

#[test]
fn simulation_is_deterministic_and_external_choices_are_checked() {
    use duet_core::sim::{Mode, Sim, Stage, StepResult};
    use std::sync::Arc;
    let g = Arc::new(build(None));
    let run = |seed: u64| {
        let mut sim = Sim::new(g.clone(), seed, Stage::default(), [1.0, 0.5, 0.3]).unwrap();
        sim.set_mode(Mode::Avoid(duet_core::sim::AvoidParams::default()));
        sim.set_performer(Some(duet_core::sim::Performer {
            position: [0.0, 0.0],
            velocity: [0.1, 0.0],
            time: 0.0,
        }));
        (0..600)
            .map(|_| {
                sim.step();
                sim.pose().positions.clone()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8));
    let mut sim = Sim::new(g.clone(), 1, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    sim.set_mode(Mode::External(None));
    if g.edges[sim.position().0 as usize].frames > 1 {
        // Mid-edge there is nothing to choose.
        assert!(sim.choose(0, vec![], "x", String::new()).is_err());
    }
    let mut steps = 0;
    while sim.step() == StepResult::Advanced {
        steps += 1;
        assert!(steps < 100_000, "an edge must end");
    }
    let n = sim.candidates().len();
    assert!(sim.choose(n, vec![0.0; n], "x", String::new()).is_err());
    let tick = sim.tick();
    sim.choose(0, vec![0.0; n], "x", "test".into()).unwrap();
    assert_eq!(sim.tick(), tick + 1);
    assert_eq!(sim.last_decision().unwrap().reason, "test");
}

/// Angle between two rotations, degrees (atan2 of the relative rotation: well conditioned
/// near zero, where acos of a dot product is not in f32).
fn degrees_between(a: glam::Quat, b: glam::Quat) -> f32 {
    let r = a.conjugate() * b;
    2.0 * glam::Vec3::new(r.x, r.y, r.z)
        .length()
        .atan2(r.w.abs())
        .to_degrees()
}

#[test]
fn a_blends_hemispheres_in_one_pass_are_those_of_each_frame() {
    use duet_core::graph::{blend_hemisphere_refs, blend_hemispheres};
    use glam::{Quat, Vec3};
    // Rotations that wander through both hemispheres and flip sign from frame to frame.
    for k in [1, 2, 7, 40] {
        let q = |i: usize, s: f32| {
            let axis = Vec3::new(1.0, (i as f32 * 0.7 + s).sin(), 0.3 * s).normalize();
            let r = Quat::from_axis_angle(axis, 0.4 * i as f32 + 2.0 * s);
            if (i + s as usize) % 3 == 0 { -r } else { r }
        };
        let pair = |i: usize| (q(i, 1.0), q(i, 3.0));
        let all = blend_hemisphere_refs(k, pair);
        assert_eq!(all.len(), k);
        for (p, r) in all.iter().enumerate() {
            assert_eq!(*r, blend_hemispheres(p, k, pair), "k {k} frame {p}");
        }
    }
}

#[test]
fn a_blend_through_half_a_turn_never_flips_a_joint() {
    use duet_core::graph::{blend_hemispheres, blend_rotation, blend_weight};
    use glam::Quat;
    // A wrist held still in the source, twisting from 170 to 190 degrees in the destination:
    // the two poses pass half a turn apart mid-blend, where per-frame shortest arcs flip side.
    let k = 20;
    let a = |_: usize| Quat::IDENTITY;
    let b =
        |p: usize| Quat::from_rotation_y((170.0 + 20.0 * p as f32 / (k - 1) as f32).to_radians());
    let w = |p: usize| (1.0 - blend_weight(p, k)) as f32;
    let ours: Vec<Quat> = (0..k)
        .map(|p| blend_rotation(a(p), b(p), blend_hemispheres(p, k, |i| (a(i), b(i))), w(p)))
        .collect();
    let shortest: Vec<Quat> = (0..k).map(|p| a(p).slerp(b(p), w(p))).collect();
    let step = |q: &[Quat]| {
        q.windows(2)
            .map(|s| degrees_between(s[0], s[1]))
            .fold(0.0_f32, f32::max)
    };
    // Each frame turns by the weight's change times half a turn, and b's own degree: no more.
    let source = (0..k - 1)
        .map(|p| degrees_between(b(p), b(p + 1)))
        .fold(0.0_f32, f32::max);
    assert!(
        step(&ours) < source + 30.0,
        "ours turns {} deg in a frame",
        step(&ours)
    );
    assert!(
        step(&shortest) > 150.0,
        "the per-frame shortest arc flips: {}",
        step(&shortest)
    );
    // It starts at the source and ends exactly at the destination.
    assert!(degrees_between(ours[0], a(0)) < 3.0); // the first frame's weight is not quite 0
    assert!(degrees_between(ours[k - 1], b(k - 1)) < 1e-2);
}

#[test]
fn under_half_a_turn_the_blend_is_the_shortest_arc() {
    use duet_core::graph::{blend_hemispheres, blend_rotation};
    use glam::{Quat, Vec3};
    let mut seed = 7_u64;
    let mut next = || {
        seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        ((seed >> 33) as f32 / (1u64 << 31) as f32) * 2.0 - 1.0
    };
    for _ in 0..500 {
        let axis = Vec3::new(next(), next(), next()).normalize_or(Vec3::Y);
        let a = Quat::from_axis_angle(
            Vec3::new(next(), next(), next()).normalize_or(Vec3::X),
            3.0 * next(),
        );
        // Up to 170 degrees apart, and with either sign of the quaternion.
        let mut b = a * Quat::from_axis_angle(axis, 170_f32.to_radians() * next());
        if next() < 0.0 {
            b = -b;
        }
        let w = 0.5 * (next() + 1.0);
        let ours = blend_rotation(a, b, blend_hemispheres(0, 1, |_| (a, b)), w);
        let theirs = a.slerp(b, w).normalize();
        let d = degrees_between(ours, theirs);
        assert!(d < 0.05, "{d} deg apart: {ours} {theirs} (w {w})");
    }
}

#[test]
fn the_inertial_offset_starts_at_the_difference_and_ends_at_zero() {
    use duet_core::graph::inertial_offset;
    let (x0, v0) = (
        glam::Vec3::new(0.3, -0.1, 0.2),
        glam::Vec3::new(0.01, 0.02, -0.03),
    );
    let k = 40;
    assert!((inertial_offset(x0, v0, 0, k) - x0).length() < 1e-6);
    assert!(inertial_offset(x0, v0, k - 1, k).length() < 1e-6);
    // A critically damped spring never overshoots from rest: the offset only shrinks.
    let mut last = f32::INFINITY;
    for p in 0..k {
        let now = inertial_offset(x0, glam::Vec3::ZERO, p, k).length();
        assert!(now <= last + 1e-7, "frame {p}: {now} after {last}");
        last = now;
    }
}

/// Two graphs are the same graph: nodes, edges with their annotations, transitions, the
/// resolved threshold and what the search found.
fn assert_same_graph(a: &MotionGraph, b: &MotionGraph) {
    assert_eq!(a.nodes, b.nodes);
    assert_eq!(a.transitions, b.transitions);
    assert_eq!(a.edges.len(), b.edges.len());
    for (i, (x, y)) in a.edges.iter().zip(&b.edges).enumerate() {
        assert_eq!(x, y, "edge {i}");
    }
    assert_eq!(a.info.threshold.to_bits(), b.info.threshold.to_bits());
    assert_eq!(
        (a.info.pairs, a.info.candidates, a.info.transitions_before),
        (b.info.pairs, b.info.candidates, b.info.transitions_before)
    );
    assert_eq!(a.info.pruned, b.info.pruned);
    let (ca, cb) = (
        a.candidates.as_deref().unwrap(),
        b.candidates.as_deref().unwrap(),
    );
    assert_eq!(ca.minima, cb.minima);
    assert_eq!(ca.histogram.counts(), cb.histogram.counts());
}

#[test]
fn adding_takes_gives_the_graph_a_full_build_gives() {
    let clips = default_clips();
    for rule in [Threshold::Quantile(0.005), Threshold::Coverage(0.9)] {
        let mut p = params(&clips, None);
        p.threshold = rule;
        let full = MotionGraph::build(clips.clone(), &p, &Progress::default()).unwrap();
        // Built from the first three takes, saved and read back (as `duet build --add` does),
        // then the last two added one at a time.
        let first = MotionGraph::build(clips[..3].to_vec(), &p, &Progress::default()).unwrap();
        let mut g = graph_file::from_bytes(&graph_file::to_bytes(&first), "first").unwrap();
        for c in &clips[3..] {
            g = g.extend(vec![c.clone()], &Progress::default()).unwrap();
        }
        assert!(full.transitions.len() > 20, "{}", full.transitions.len());
        assert_same_graph(&full, &g);
    }
    // What cannot be extended says why.
    let full = build(None);
    let again = full.extend(vec![default_clips().remove(0)], &Progress::default());
    assert!(
        again
            .unwrap_err()
            .to_string()
            .contains("already in the graph")
    );
    let measured = build(Some(60));
    let more = measured.extend(default_clips()[..1].to_vec(), &Progress::default());
    assert!(
        more.unwrap_err()
            .to_string()
            .contains("measure-synchronous")
    );
}
