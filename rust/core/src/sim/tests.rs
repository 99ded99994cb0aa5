//! The simulation on a small hand-made graph whose answers are known: four clips (standing
//! still, walking +Z, +X and -Z at 1 m/s), every clip's end joined to every clip's start by a
//! two-frame blend, so each decision chooses a direction.

use std::sync::Arc;

use glam::DVec3;

use super::*;
use crate::body::skeleton::Skeleton;
use crate::distance::Progress;
use crate::graph::{BuildInfo, Edge, GraphClip, Node, Pruned, Threshold, Transition};

const FRAMES: u32 = 101;
const K: u32 = 2;
/// Meters per frame of the walking clips.
const STEP: f64 = 0.01;
/// Clip 0 stands still; the others walk.
const FORWARD: u32 = 1;
const SIDE: u32 = 2;
const BACK: u32 = 3;
const DIRECTIONS: [[f64; 2]; 4] = [[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, -1.0]];

fn clip(c: usize) -> GraphClip {
    let sk = Skeleton::from_bones(&["Hips".to_string()], &[None], &[DVec3::ZERO], &[]).unwrap();
    let [dx, dz] = DIRECTIONS[c];
    let channels: Vec<f64> = (0..FRAMES)
        .flat_map(|f| {
            let s = f64::from(f) * STEP;
            [dx * s, 0.9, dz * s, 0.0, 0.0, 0.0]
        })
        .collect();
    GraphClip::new(
        format!("clip{c}"),
        crate::Motion::new(sk, 0.01, channels).unwrap(),
    )
}

/// Node `c` is frame 98 of clip `c`; edge `4a + b` blends the end of clip `a` into clip `b`
/// and plays it to frame 98. Edges are in the start clip's coordinates, so the alignment
/// places clip `b`'s start where clip `a` is at frame 98.
pub(crate) fn graph(measure: Option<(usize, u32)>) -> Arc<MotionGraph> {
    let clips: Vec<GraphClip> = (0..4).map(clip).collect();
    let nodes: Vec<Node> = (0..4).map(|c| Node { clip: c, frame: 98 }).collect();
    let mut transitions = Vec::new();
    let mut edges = Vec::new();
    for a in 0..4u32 {
        for b in 0..4u32 {
            let [dx, dz] = DIRECTIONS[a as usize];
            let align = Floor {
                theta: 0.0,
                x0: dx * 98.0 * STEP,
                z0: dz * 98.0 * STEP,
            };
            transitions.push(Transition {
                from_clip: a,
                from_frame: 98,
                to_clip: b,
                to_frame: K - 1,
                distance: 0.0,
                align,
            });
            edges.push(Edge {
                from: a,
                to: b,
                transition: Some(a * 4 + b),
                clip: b,
                tail: K..98,
                align,
                frames: K + 98 - K,
                annotations: crate::graph::Annotations::default(),
            });
        }
    }
    let info = BuildInfo {
        window: K as usize,
        band: 0,
        weights: vec![1.0],
        threshold_rule: Threshold::Absolute(0.0),
        threshold: 0.0,
        transition: crate::graph::TransitionMethod::Blend,
        carrier: None,
        measure_frames: measure.map(|m| m.0),
        measure_beats: measure.map(|m| m.1),
        pairs: 0,
        candidates: 0,
        transitions_before: 16,
        pruned: Pruned::default(),
        analysis: 1,
    };
    let sk = clips[0].motion.skeleton.clone();
    let mut g = MotionGraph::from_parts(sk, 0.01, clips, nodes, edges, transitions, info);
    g.annotate(&Progress::default(), None).unwrap();
    Arc::new(g)
}

/// The clip a candidate walks into.
fn direction(sim: &Sim, edge: u32) -> u32 {
    sim.graph().edges[edge as usize].clip
}

/// Run until the next decision point (external mode), returning the candidates.
fn to_decision(sim: &mut Sim) -> Vec<Candidate> {
    sim.set_mode(Mode::External(None));
    while sim.step() == StepResult::Advanced {}
    sim.candidates()
}

fn root(sim: &Sim) -> [f64; 2] {
    let p = sim.pose().root;
    [p.x, p.z]
}

#[test]
fn edges_compose_on_the_stage_without_a_jump() {
    // Start facing +X (heading pi/2): "forward" (+Z in the clip) walks along +X on stage.
    let g = graph(None);
    // A stage big enough that its guard never acts: this is about edges composing.
    let mut sim = Sim::new(
        g,
        1,
        Stage::new(20.0, 20.0).unwrap(),
        [-3.0, 1.0, std::f64::consts::FRAC_PI_2],
    )
    .unwrap();
    let start = root(&sim);
    assert!((start[0] + 3.0).abs() < 1e-6 && (start[1] - 1.0).abs() < 1e-6);
    let _ = to_decision(&mut sim);
    let mut prev = root(&sim);
    // Where the walk is once the first forward edge (blended out of whatever the random first
    // edge was) has played, and the tick then.
    let mut first = [0.0; 2];
    let mut t0 = 0;
    for n in 0..5 {
        if n == 1 {
            (first, t0) = (root(&sim), sim.tick());
        }
        let cands = to_decision(&mut sim);
        let i = cands
            .iter()
            .position(|c| direction(&sim, c.edge) == FORWARD)
            .unwrap();
        sim.choose(i, vec![0.0; cands.len()], "test", String::new())
            .unwrap();
        loop {
            let now = root(&sim);
            let step = ((now[0] - prev[0]).powi(2) + (now[1] - prev[1]).powi(2)).sqrt();
            assert!(
                step < 1.5 * STEP,
                "a jump of {step} m at tick {} from {prev:?} to {now:?}",
                sim.tick()
            );
            prev = now;
            if sim.position().1 + 1 >= sim.graph().edges[sim.position().0 as usize].frames {
                break;
            }
            sim.step();
        }
    }
    // Every tick of the forward walk moves 1 cm along +X (the blends too); z stays.
    let end = root(&sim);
    let want = first[0] + (sim.tick() - t0) as f64 * STEP;
    assert!((end[0] - want).abs() < 1e-4, "x {} want {want}", end[0]);
    assert!(
        (end[1] - first[1]).abs() < 1e-6,
        "z {} want {}",
        end[1],
        first[1]
    );
}

#[test]
fn avoid_never_walks_into_the_performer() {
    let g = graph(None);
    for seed in 0..8 {
        let mut sim = Sim::new(g.clone(), seed, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
        let _ = to_decision(&mut sim);
        let here = root(&sim);
        // Standing 1.6 m ahead: walking forward for 2 s would come within 0.6 m.
        sim.observe_performer([here[0], here[1] + 1.6], Some([0.0, 0.0]))
            .unwrap();
        sim.set_mode(Mode::from_params("avoid", &[("min_distance", 1.0)]).unwrap());
        sim.step();
        let d = sim.last_decision().unwrap().clone();
        let chosen = direction(&sim, d.candidates[d.chosen]);
        assert_ne!(chosen, FORWARD, "seed {seed}: {}", d.reason);
        for (c, s) in d.candidates.iter().zip(&d.scores) {
            let safe = *s >= 1.0;
            assert_eq!(
                safe,
                direction(&sim, *c) != FORWARD,
                "seed {seed}: {:?}",
                d.scores
            );
        }
    }
}

#[test]
fn seek_takes_the_edge_towards_the_target() {
    let g = graph(None);
    for (target, want) in [
        ([3.0, 0.0], SIDE),
        ([0.0, -3.0], BACK),
        ([0.0, 3.0], FORWARD),
    ] {
        let mut sim = Sim::new(g.clone(), 5, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
        let _ = to_decision(&mut sim);
        sim.set_target(Some(target)).unwrap();
        sim.set_mode(Mode::Seek(SeekParams::default()));
        sim.step();
        let d = sim.last_decision().unwrap();
        assert_eq!(
            direction(&sim, d.candidates[d.chosen]),
            want,
            "{target:?}: {}",
            d.reason
        );
        // Still the same way after it: it arrives within the radius.
        for _ in 0..1000 {
            sim.step();
        }
        assert!(sim.arrived(), "{target:?} not reached: {:?}", root(&sim));
    }
    let mut sim = Sim::new(g, 5, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    let _ = to_decision(&mut sim);
    sim.set_mode(Mode::Seek(SeekParams::default()));
    sim.step();
    assert!(sim.last_decision().unwrap().reason.starts_with("no target"));
}

#[test]
fn random_stays_on_the_stage() {
    let g = graph(None);
    // 1 m from the +Z edge of a 4 x 4 stage, facing +Z: a meter forward reaches the edge (and
    // the half-meter margin the walk keeps long before); a meter aside or back, then standing,
    // stays clear of it, and so does standing now.
    let stage = Stage {
        width: 4.0,
        depth: 4.0,
    };
    for seed in 0..8 {
        let mut sim = Sim::new(g.clone(), seed, stage, [0.0, 0.0, 0.0]).unwrap();
        let _ = to_decision(&mut sim);
        sim.place_at([0.0, 1.0, 0.0]);
        sim.set_mode(Mode::Random);
        sim.step();
        let d = sim.last_decision().unwrap();
        assert_ne!(
            direction(&sim, d.candidates[d.chosen]),
            FORWARD,
            "{}",
            d.reason
        );
        assert!(d.reason.contains("3 of 4 stay on stage"), "{}", d.reason);
    }
}

#[test]
#[allow(
    clippy::float_cmp,
    reason = "determinism means bit-identical positions"
)]
fn the_same_seed_and_inputs_give_the_same_walk() {
    let g = graph(None);
    let run = |seed: u64| {
        let mut sim = Sim::new(g.clone(), seed, Stage::default(), [0.5, -0.5, 1.0]).unwrap();
        sim.set_mode(Mode::from_params("avoid", &[]).unwrap());
        let mut out = Vec::new();
        for t in 0..3000 {
            if t % 7 == 0 {
                let a = f64::from(t) * 0.001;
                sim.observe_performer([a.cos(), a.sin()], None).unwrap();
            }
            sim.step();
            out.push((sim.position(), sim.pose().root));
        }
        out
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
}

#[test]
fn staleness_and_velocity_are_the_cores() {
    let g = graph(None);
    let mut sim = Sim::new(g, 1, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    sim.set_mode(Mode::from_params("avoid", &[("stale_after", 0.5)]).unwrap());
    assert_eq!(sim.performer_stale(), None);
    sim.observe_performer([1.0, 1.0], None).unwrap();
    for _ in 0..10 {
        sim.step();
    }
    sim.observe_performer([1.2, 1.0], None).unwrap(); // 0.2 m in 0.1 s
    let p = sim.performer().unwrap();
    assert!((p.velocity[0] - 2.0).abs() < 1e-9 && p.velocity[1].abs() < 1e-12);
    sim.observe_performer([1.3, 1.0], None).unwrap(); // same tick: keeps the estimate
    assert!((sim.performer().unwrap().velocity[0] - 2.0).abs() < 1e-9);
    assert!(sim.observe_performer([f64::NAN, 0.0], None).is_err());
    // The refused measurement left the last one as it was, bit for bit.
    assert_eq!(
        sim.performer().unwrap().position.map(f64::to_bits),
        [1.3f64, 1.0].map(f64::to_bits)
    );
    for _ in 0..50 {
        sim.step();
    }
    assert_eq!(sim.performer_stale(), Some(false));
    sim.step();
    assert_eq!(sim.performer_stale(), Some(true));
    sim.set_mode(Mode::Random); // the table's default, 1 s
    assert_eq!(sim.performer_stale(), Some(false));
}

#[test]
fn the_meter_counts_measures_and_beats() {
    let g = graph(Some((98, 2)));
    let mut sim = Sim::new(g, 1, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    let m = sim.meter().unwrap();
    assert_eq!((m.measure, m.beat, m.beats), (0, Some(0), Some(2)));
    for _ in 0..49 {
        sim.step();
    }
    assert_eq!(sim.meter().unwrap().beat, Some(1));
    for _ in 0..49 {
        sim.step();
    }
    let m = sim.meter().unwrap();
    assert_eq!((m.measure, m.beat, m.phase), (1, Some(0), 0.0));
    assert!(
        Sim::new(graph(None), 1, Stage::default(), [0.0; 3])
            .unwrap()
            .meter()
            .is_none()
    );
}

/// Seconds from each of the dancer's measure boundaries (interpolated between ticks) to the
/// music's nearest downbeat, over `ticks` ticks; with the rates played.
fn boundary_errors(
    sim: &mut Sim,
    music: MusicReading,
    ticks: usize,
) -> (Vec<(f64, f64)>, Vec<f64>) {
    let dt = sim.graph().frame_time;
    let (mut errors, mut rates) = (Vec::new(), Vec::new());
    let mut before = sim.meter().unwrap();
    for _ in 0..ticks {
        let t0 = sim.time();
        sim.step();
        rates.push(sim.warp());
        let now = sim.meter().unwrap();
        if now.measure > before.measure {
            // The phase runs linearly within a tick: where it crossed 1.
            let span = now.phase + 1.0 - before.phase;
            let t = t0 + (1.0 - before.phase) / span * dt;
            errors.push((t, warp::wrap_phase(music.phase_at(t)) * music.period));
        }
        before = now;
    }
    (errors, rates)
}

#[test]
fn the_phase_lock_puts_measure_boundaries_on_the_downbeats() {
    // Measures of 98 frames at 100 fps (0.98 s) against music 6% slower, its downbeat
    // 0.3 measure away from the dancer's at the start.
    let g = graph(Some((98, 2)));
    let music = MusicReading::new(0.98 * 1.06, 0.3, 0.0, 1.0).unwrap();
    let mut sim = Sim::new(g, 3, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    sim.set_music(Some(music));
    let (errors, rates) = boundary_errors(&mut sim, music, 3000);
    let late: Vec<f64> = errors
        .iter()
        .filter(|(t, _)| *t > 10.0)
        .map(|e| e.1.abs())
        .collect();
    assert!(late.len() >= 15, "{} boundaries", late.len());
    assert!(late.iter().all(|e| *e < 0.002), "{late:?}");
    // Locked, the rate is the tempo ratio; it never left the band nor jumped.
    let last = *rates.last().unwrap();
    assert!((last - 1.0 / 1.06).abs() < 1e-3, "{last}");
    assert!(rates.iter().all(|r| (0.88..=1.12).contains(r)));
    let steps = rates
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    assert!(steps < 0.01, "rate step {steps}");
    // The error it reports is the one measured.
    let e = sim.phase_error().unwrap();
    assert!(e.abs() < 0.002, "{e}");
}

#[test]
fn a_warped_walk_moves_at_the_rate_and_shows_poses_between_frames() {
    // The forward clip walks 1 cm per frame; under a rate r the root moves r cm per tick,
    // between frames too (the pose shown lags the latest frame by a fraction).
    let g = graph(Some((98, 2)));
    let mut sim = Sim::new(g, 0, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    // Music far faster than the band: the rate goes to its edge and stays there.
    sim.set_warp_band(0.1).unwrap();
    sim.set_music(Some(MusicReading::new(0.25, 0.0, 0.0, 1.0).unwrap()));
    for _ in 0..400 {
        sim.step();
    }
    assert!((sim.warp() - 1.1).abs() < 1e-6, "{}", sim.warp());
    let walking = |sim: &Sim| sim.graph().edges[sim.position().0 as usize].clip != 0;
    let mut checked = 0;
    for _ in 0..300 {
        let (e, f) = sim.position();
        let before = sim.pose().root;
        sim.step();
        // Within one edge, past its two-frame blend.
        let same_edge = sim.position().0 == e && f > K + 1;
        if same_edge && walking(&sim) {
            let moved = (sim.pose().root - before).length();
            assert!((moved - sim.warp() * STEP).abs() < 1e-6, "{moved}");
            checked += 1;
        }
    }
    assert!(checked > 50, "{checked}");
    assert!(sim.pose().positions.len() == 1);
    assert!(sim.set_warp_band(0.6).is_err());
    assert!((sim.warp_band() - 0.1).abs() < 1e-15);
}

#[test]
#[allow(
    clippy::float_cmp,
    reason = "without a confident clock playback is bit-identical to no clock"
)]
fn without_a_confident_clock_or_in_a_free_graph_the_recorded_tempo_plays() {
    for (measure, music) in [
        (
            Some((98, 2)),
            MusicReading::new(0.9, 0.4, 0.0, 0.3).unwrap(),
        ),
        (None, MusicReading::new(0.9, 0.4, 0.0, 1.0).unwrap()),
    ] {
        let g = graph(measure);
        let mut plain = Sim::new(g.clone(), 5, Stage::default(), [0.0; 3]).unwrap();
        let mut told = Sim::new(g, 5, Stage::default(), [0.0; 3]).unwrap();
        told.set_music(Some(music));
        for _ in 0..500 {
            plain.step();
            told.step();
            assert_eq!(told.warp(), 1.0);
            assert_eq!(plain.pose(), told.pose());
        }
        assert_eq!(told.phase_error().is_some(), measure.is_some());
    }
}

/// Samples one edge of the test graph costs a search, at most (with the coarsest stride 1).
const EDGE_SAMPLES: usize = FRAMES as usize + 1;

#[test]
fn every_search_stays_within_its_work_budget_whatever_the_parameters() {
    let g = graph(None);
    let hostile = [
        (
            "seek",
            vec![
                ("lookahead", 30.0),
                ("max_expansions", 10_000.0),
                ("horizon", 10.0),
            ],
        ),
        ("avoid", vec![("horizon", 10.0), ("min_distance", 5.0)]),
    ];
    for budget in [WORK_BUDGET, 200] {
        for (mode, params) in &hostile {
            let mut sim = Sim::new(g.clone(), 1, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
            sim.work_budget = budget;
            let _ = to_decision(&mut sim);
            let here = root(&sim);
            // A performer in the way and a target no walk reaches in time: nothing ends the
            // searches early but their budgets.
            sim.observe_performer([here[0] + 0.5, here[1] + 0.5], Some([0.3, 0.0]))
                .unwrap();
            sim.stage = Stage {
                width: 100.0,
                depth: 100.0,
            };
            sim.set_target(Some([49.0, 49.0])).unwrap();
            sim.set_mode(Mode::from_params(mode, params).unwrap());
            sim.step();
            let used = sim.last_work();
            let d = sim.last_decision().unwrap();
            // Past the budget a search only finishes the edges it has started: at most one
            // per branch of the queue's last expansion.
            assert!(
                used <= budget + 4 * 4 * EDGE_SAMPLES,
                "{mode} used {used} samples of {budget}: {}",
                d.reason
            );
            assert!(d.chosen < d.candidates.len());
            if budget < WORK_BUDGET {
                assert!(used >= budget, "{mode}: {used} of {budget}: {}", d.reason);
            }
        }
    }
}

#[test]
fn a_fallback_decision_starts_with_the_whole_work_budget() {
    let g = graph(None);
    let mut sim = Sim::new(g, 1, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    sim.set_mode(Mode::External(None));
    let _ = to_decision(&mut sim);
    // The budget spent by whatever searched last must not starve the stand-in's lookahead.
    let _ = sim.spend(WORK_BUDGET + 1);
    assert!(!sim.spend(0));
    sim.choose_fallback("plugin", "plugin late").unwrap();
    let used = sim.last_work();
    assert!(used > 0 && used < WORK_BUDGET, "{used}");
    assert!(
        sim.last_decision()
            .unwrap()
            .reason
            .starts_with("plugin late")
    );
}

#[test]
fn the_music_mode_walks_to_loud_music_and_stands_to_quiet() {
    // The standing clip has no energy, the walking ones some: loud music (a loud, busy
    // reading) asks for walking, silence-like music for standing (on a stage too large to
    // turn the walk).
    let g = graph(None);
    let stage = Stage {
        width: 200.0,
        depth: 200.0,
    };
    let stand = g.edges[0].annotations.energy;
    let walk = g.edges[FORWARD as usize].annotations.energy;
    assert!(walk > stand + 0.1, "{stand} {walk}");
    for (loudness, onsets, want_walk) in [(-12.0, 6.0, true), (-70.0, 0.0, false)] {
        let mut sim = Sim::new(g.clone(), 2, stage, [0.0; 3]).unwrap();
        let music = MusicReading::new(1.0, 0.0, 0.0, 1.0)
            .unwrap()
            .with_audio(Some(loudness), Some(onsets));
        sim.set_music(Some(music));
        sim.set_mode(Mode::from_params("music", &[("smoothing", 0.5)]).unwrap());
        let mut walking = 0;
        let mut decisions = 0;
        for _ in 0..3000 {
            let before = sim.last_decision().map(|d| d.tick);
            sim.step();
            if let Some(d) = sim.last_decision() {
                if Some(d.tick) != before {
                    decisions += 1;
                    walking += usize::from(direction(&sim, d.candidates[d.chosen]) != 0);
                    assert!(d.reason.starts_with("music energy"), "{}", d.reason);
                }
            }
        }
        let share = walking as f64 / f64::from(decisions);
        let energy = sim.music_energy().unwrap();
        if want_walk {
            assert!(energy > 0.9, "{energy}");
            assert!(share > 0.9, "walked {share}");
        } else {
            assert!(energy < 0.05, "{energy}");
            assert!(share < 0.1, "walked {share}");
        }
    }
}

#[test]
fn music_energy_is_loudness_and_onsets_or_confidence() {
    let m = MusicReading::new(2.0, 0.0, 0.0, 0.7).unwrap();
    assert!((m.energy() - 0.7).abs() < 1e-12, "no audio: the confidence");
    let (quiet, full) = warp::LOUDNESS_RANGE;
    let mid = m.with_audio(Some(0.5 * (quiet + full)), Some(warp::ONSETS_FULL));
    assert!((mid.energy() - 0.75).abs() < 1e-12, "{}", mid.energy());
    let loud = m.with_audio(Some(0.0), None);
    assert!((loud.energy() - 1.0).abs() < 1e-12);
    let bad = m.with_audio(Some(f64::NAN), Some(-1.0));
    assert!(
        (bad.energy() - 0.7).abs() < 1e-12,
        "bad readings are dropped"
    );
}

#[test]
fn a_commitment_is_where_the_dancer_will_be() {
    let g = graph(None);
    let mut sim = Sim::new(g, 3, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    let _ = to_decision(&mut sim);
    // Walk forward: the next edge plays clip 1 (+Z at 1 m/s) for 98 frames.
    let cands = sim.candidates();
    let k = cands
        .iter()
        .position(|c| direction(&sim, c.edge) == FORWARD);
    let scores = vec![0.0; cands.len()];
    sim.choose(k.unwrap(), scores, "test", String::new())
        .unwrap();
    let c = sim.committed();
    let ends = c.ends();
    sim.set_mode(Mode::Random);
    let mut checked = 0;
    while sim.time() < ends - 1e-9 {
        sim.step();
        let w = c.at(sim.time());
        let here = root(&sim);
        assert!(
            floor_length(w[0] - here[0], w[1] - here[1]) < 1e-4 && w[2] == 0.0,
            "at {:.2} s: committed {w:?}, the dancer at {here:?}",
            sim.time()
        );
        checked += 1;
    }
    assert!(checked > 90, "{checked}");
    // Past its end the commitment stays where it ends, less sure at NEIGHBOUR_SPREAD.
    let after = c.at(ends + 2.0);
    let end = c.at(ends);
    assert!(
        floor_length(after[0] - end[0], after[1] - end[1]) < 1e-12,
        "{after:?} {end:?}"
    );
    assert!(
        (after[2] - 2.0 * NEIGHBOUR_SPREAD).abs() < 1e-9,
        "{after:?}"
    );
}

/// A dancer standing at `at`, committed to standing there (clip 0) for a whole edge.
fn standing_dancer(g: &Arc<MotionGraph>, at: [f64; 2]) -> Sim {
    let mut sim = Sim::new(g.clone(), 1, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    let _ = to_decision(&mut sim);
    let cands = sim.candidates();
    let k = cands.iter().position(|c| direction(&sim, c.edge) == 0);
    sim.choose(k.unwrap(), vec![0.0; cands.len()], "test", String::new())
        .unwrap();
    sim.place_at([at[0], at[1], 0.0]);
    sim
}

#[test]
fn avoid_keeps_clear_of_another_dancer_as_of_the_performer() {
    let g = graph(None);
    for seed in 0..8 {
        let mut sim = Sim::new(g.clone(), seed, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
        let _ = to_decision(&mut sim);
        let here = root(&sim);
        // Another dancer stands 1.6 m ahead: walking forward for 2 s comes within 0.6 m.
        let other = standing_dancer(&g, [here[0], here[1] + 1.6]);
        sim.set_neighbours(vec![other.committed()]);
        sim.set_mode(Mode::from_params("avoid", &[("min_distance", 1.0)]).unwrap());
        sim.step();
        assert_eq!(sim.neighbours_near(), 1);
        let d = sim.last_decision().unwrap().clone();
        assert!(d.reason.contains("from 1 dancer"), "{}", d.reason);
        for (c, s) in d.candidates.iter().zip(&d.scores) {
            assert_eq!(
                *s >= 1.0,
                direction(&sim, *c) != FORWARD,
                "seed {seed}: {:?}",
                d.scores
            );
        }
        assert_ne!(direction(&sim, d.candidates[d.chosen]), FORWARD);
    }
}

#[test]
fn seek_goes_round_another_dancer_and_random_ignores_them() {
    let g = graph(None);
    let mut sim = Sim::new(g.clone(), 5, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    let _ = to_decision(&mut sim);
    let here = root(&sim);
    let other = standing_dancer(&g, [here[0], here[1] + 0.8]);
    sim.set_neighbours(vec![other.committed()]);
    sim.set_target(Some([here[0], here[1] + 3.0])).unwrap();
    sim.set_mode(Mode::Seek(SeekParams::default()));
    sim.step();
    let d = sim.last_decision().unwrap().clone();
    assert_ne!(
        direction(&sim, d.candidates[d.chosen]),
        FORWARD,
        "{}",
        d.reason
    );
    let mut random = Sim::new(g.clone(), 5, Stage::default(), [0.0, 0.0, 0.0]).unwrap();
    let _ = to_decision(&mut random);
    random.set_neighbours(vec![other.committed()]);
    random.set_mode(Mode::Random);
    random.step();
    assert_eq!(random.neighbours_near(), 0);
}

#[test]
fn only_neighbours_within_reach_are_looked_at() {
    let g = graph(None);
    let stage = Stage {
        width: 200.0,
        depth: 200.0,
    };
    let mut sim = Sim::new(g.clone(), 2, stage, [0.0, 0.0, 0.0]).unwrap();
    let _ = to_decision(&mut sim);
    let here = root(&sim);
    // The walks reach at most 1 m/s over the horizon (6 s): 80 m away cannot matter.
    let mut far = standing_dancer(&g, [here[0] + 80.0, here[1]]);
    far.stage = stage;
    let near = standing_dancer(&g, [here[0] + 5.0, here[1]]);
    sim.set_neighbours(vec![far.committed(), near.committed()]);
    sim.set_mode(Mode::from_params("avoid", &[]).unwrap());
    sim.step();
    assert_eq!(sim.neighbours_near(), 1);
    assert_eq!(sim.neighbours().len(), 2);
}

#[test]
fn the_walk_reach_bounds_how_far_a_walk_goes() {
    // Walking at 1 m/s, a walk covers t meters in t seconds; the bound counts a started
    // edge's whole excursion (0.98 m), so it lies between t and t + 0.98 m.
    let g = graph(None);
    for t in [0.5, 1.0, 2.0, 6.0, 9.5] {
        let r = g.walk_reach(t);
        assert!(
            r >= t - 1e-6 && r <= t + 0.98 + 1e-4 + t / 98.0,
            "{t} s: {r} m"
        );
    }
    // Past the table, three walks of its 10 s.
    let r = g.walk_reach(25.0);
    assert!((25.0..=3.0 * g.walk_reach(10.0) + 1e-4).contains(&r), "{r}");
    assert!(g.walk_reach(0.0).abs() < 1e-12);
}

/// A standing dancer at the origin in `avoid` (whose slide is `steer`), with a performer at
/// `at` moving at `velocity`.
fn facing_performer(g: &Arc<MotionGraph>, steer: f64, at: [f64; 2], velocity: [f64; 2]) -> Sim {
    let mut sim = standing_dancer(g, [0.0, 0.0]);
    sim.set_mode(Mode::from_params("avoid", &[("steer", steer)]).unwrap());
    sim.observe_performer(at, Some(velocity)).unwrap();
    sim
}

/// No slide at all (exactly: the goal is then the literal zero).
fn still(v: [f64; 2]) -> bool {
    v[0] == 0.0 && v[1] == 0.0
}

fn unit(v: [f64; 2]) -> [f64; 2] {
    let l = floor_length(v[0], v[1]);
    [v[0] / l, v[1] / l]
}

#[test]
fn the_slide_steps_round_a_performer_coming_head_on() {
    let g = graph(None);
    // Walking at the dancer 0.2 m off its line: the closest approach (0.2 m, in 1.6 s, past
    // the 1.5 s looked at) is to the dancer's -X side, so it steps to -X, not back.
    let sim = facing_performer(&g, 0.8, [0.2, 1.2], [0.0, -0.75]);
    let goal = sim.slide_goal();
    // At the look's end (1.5 s) the gap is (-0.2, -0.075): the push lies along it.
    let want = unit([-0.2, 1.5 * 0.75 - 1.2]);
    let got = unit(goal);
    assert!(
        floor_length(got[0] - want[0], got[1] - want[1]) < 1e-9,
        "{goal:?}"
    );
    assert!(
        goal[0] < 0.0 && goal[0].abs() > 2.0 * goal[1].abs(),
        "{goal:?}"
    );
    // Weight (1.5 - 0.214) / 1.5 / 2.5, times 3: 1.03, so the whole 0.8 m/s.
    assert!(
        (floor_length(goal[0], goal[1]) - 0.8).abs() < 1e-9,
        "{goal:?}"
    );
    // Walking away, or standing beyond min_distance: nothing to slide from.
    for (at, v) in [([0.2, 1.2], [0.0, 0.75]), ([0.0, 1.2], [0.0, 0.0])] {
        let goal = facing_performer(&g, 0.8, at, v).slide_goal();
        assert!(still(goal), "{at:?} {v:?}: {goal:?}");
    }
    // Standing within it: straight away, (1 - 0.7) / 1 times 3 of the 0.8 m/s.
    let goal = facing_performer(&g, 0.8, [0.0, 0.7], [0.0, 0.0]).slide_goal();
    assert!(
        goal[0].abs() < 1e-12 && (goal[1] + 0.72).abs() < 1e-9,
        "{goal:?}"
    );
    // steer = 0 and the random walk never slide.
    assert!(still(
        facing_performer(&g, 0.0, [0.0, 0.7], [0.0, 0.0]).slide_goal()
    ));
    let mut random = facing_performer(&g, 0.8, [0.0, 0.7], [0.0, 0.0]);
    random.set_mode(Mode::Random);
    assert!(still(random.slide_goal()));
    // A plugin's external mode slides only when it keeps clear, then exactly as avoid does.
    let mut plugin = facing_performer(&g, 0.8, [0.0, 0.7], [0.0, 0.0]);
    plugin.set_mode(Mode::external(None).unwrap());
    assert!(still(plugin.slide_goal()));
    plugin.set_mode(Mode::external(Some(&[("steer", 0.8)])).unwrap());
    assert_eq!(
        plugin.slide_goal().map(f64::to_bits),
        goal.map(f64::to_bits)
    );
}

#[test]
fn the_stage_edges_take_away_the_slide_that_would_leave() {
    let g = graph(None);
    let stage = Stage::default();
    let mut sim = standing_dancer(&g, [stage.width / 2.0, 0.0]);
    sim.set_mode(Mode::from_params("avoid", &[]).unwrap());
    // Within min_distance, from inside the stage and a little to one side: away is out.
    sim.observe_performer([stage.width / 2.0 - 0.6, -0.2], Some([0.0, 0.0]))
        .unwrap();
    let goal = sim.slide_goal();
    assert!(goal[0].abs() < 1e-12, "{goal:?}");
    assert!(
        goal[1] > 0.1,
        "along the edge, away from the performer's side: {goal:?}"
    );
    // Half the wall's depth in, half the outward part stays.
    let mut inner = standing_dancer(&g, [stage.width / 2.0 - 0.25, 0.0]);
    inner.set_mode(Mode::from_params("avoid", &[]).unwrap());
    inner
        .observe_performer([stage.width / 2.0 - 0.85, 0.0], Some([0.0, 0.0]))
        .unwrap();
    let goal = inner.slide_goal();
    assert!((goal[0] - 0.5 * 0.8 * 1.0).abs() < 1e-9, "{goal:?}");
}

#[test]
fn the_partner_slides_back_into_its_band() {
    let g = graph(None);
    let mut sim = standing_dancer(&g, [0.0, 0.0]);
    sim.set_mode(Mode::from_params("partner", &[]).unwrap());
    // 3.5 m away: a meter beyond the band, the whole pull toward them.
    sim.observe_performer([2.1, 2.8], Some([0.0, 0.0])).unwrap();
    let goal = sim.slide_goal();
    assert!(
        floor_length(goal[0] - 0.8 * 0.6, goal[1] - 0.8 * 0.8) < 1e-9,
        "{goal:?}"
    );
    // In the band's middle, nothing.
    sim.observe_performer([1.8, 0.0], Some([0.0, 0.0])).unwrap();
    assert!(still(sim.slide_goal()));
}

#[test]
fn the_slide_is_bounded_and_its_path_is_committed() {
    let g = graph(None);
    let mut sim = standing_dancer(&g, [0.0, 0.0]);
    sim.set_mode(Mode::from_params("avoid", &[]).unwrap());
    let dt = g.frame_time;
    let (mut slid, mut before) = (0.0_f64, sim.slide());
    for i in 0..300 {
        // A performer walking through the dancer's place, on and on.
        let t = f64::from(i) * dt;
        sim.observe_performer([0.3, 2.0 - 0.75 * t], Some([0.0, -0.75]))
            .unwrap();
        sim.step();
        let s = sim.slide();
        let change = floor_length(s[0] - before[0], s[1] - before[1]);
        assert!(floor_length(s[0], s[1]) <= 0.8 + 1e-9, "tick {i}: {s:?}");
        assert!(change <= steer::ACCEL * dt + 1e-9, "tick {i}: {change}");
        before = s;
        slid = slid.max(floor_length(s[0], s[1]));
        // What the others plan against is where the dancer is, slide and all.
        let w = sim.committed().at(sim.time());
        let here = root(&sim);
        assert!(
            floor_length(w[0] - here[0], w[1] - here[1]) < 1e-4,
            "tick {i}: committed {w:?}, the dancer at {here:?}"
        );
    }
    assert!(slid > 0.2, "it slid: {slid}");
}

#[test]
fn the_crowd_sensed_is_the_others_near_enough() {
    let g = graph(None);
    let stage = Stage {
        width: 200.0,
        depth: 200.0,
    };
    let mut sim = standing_dancer(&g, [0.0, 0.0]);
    sim.stage = stage;
    sim.set_mode(Mode::from_params("avoid", &[]).unwrap());
    let near = standing_dancer(&g, [0.7, 0.0]);
    let far = standing_dancer(&g, [80.0, 0.0]);
    sim.sense_crowd([near.committed(), far.committed()].iter());
    assert_eq!(sim.crowd.len(), 1);
    // Standing 0.7 m off: straight away at (1 - 0.7) / 1 times 3 of the 0.8 m/s.
    let goal = sim.slide_goal();
    assert!(
        (goal[0] + 0.72).abs() < 1e-9 && goal[1].abs() < 1e-12,
        "{goal:?}"
    );
}

#[test]
fn an_ensemble_steps_in_the_core_with_every_commitment_on_its_board() {
    use super::Commitments;
    assert!(Commitments::new(0).is_err());
    assert!(Commitments::new(super::MAX_DANCERS + 1).is_err());
    let g = graph(None);
    let mut board = Commitments::new(2).unwrap();
    assert!(board.check(2).is_err());
    let mut a = Sim::new(g.clone(), 1, Stage::default(), [-1.5, 0.0, 0.0]).unwrap();
    let mut b = Sim::new(g.clone(), 2, Stage::default(), [1.5, 0.0, 0.0]).unwrap();
    assert!(board.get(0).is_none());
    for _ in 0..300 {
        assert_eq!(a.step_among(&mut board, 0), StepResult::Advanced);
        assert_eq!(b.step_among(&mut board, 1), StepResult::Advanced);
    }
    // Each left its move where the other reads it: where it is committed to be now is where
    // it is.
    for (k, sim) in [(0, &a), (1, &b)] {
        let at = board.get(k).unwrap().at(sim.time());
        let here = root(sim);
        assert!(floor_length(at[0] - here[0], at[1] - here[1]) < 1e-6, "{k}");
    }
    // And each was told of the other when it decided.
    assert_eq!(a.neighbours().len(), 1);
    assert_eq!(b.neighbours().len(), 1);
}
