//! Building a graph: transitions of free and measure-synchronous databases, splitting clips
//! into edges, blending, pruning to the largest strongly connected component.

use std::collections::BTreeSet;

use glam::Vec3;
use petgraph::graph::{DiGraph, NodeIndex};
use rayon::prelude::*;

use super::{
    Annotations, BuildInfo, BuildStage, Edge, Floor, GraphClip, GraphParams, MeasureSpec,
    MotionGraph, Node, Pruned, Threshold, Transition,
};
use crate::body::fk::forward_kinematics;
use crate::body::skeleton::Skeleton;
use crate::distance::{Candidates, PairSearch, Progress, frame_distance, transition_candidates};
use crate::error::CoreError;

impl MotionGraph {
    /// Build a graph from clips that share one skeleton and frame time (meters).
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] on inconsistent clips or parameters,
    /// [`CoreError::Cancelled`] if `progress` is cancelled.
    pub fn build(
        clips: Vec<GraphClip>,
        params: &GraphParams,
        progress: &Progress,
    ) -> Result<MotionGraph, CoreError> {
        Self::build_with(clips, params, None, progress)
    }

    /// [`MotionGraph::build`] of a free graph whose all-pairs search was done elsewhere (by
    /// [`PairSearch`] blocks, on a cluster's workers, merged and mirrored): `candidates` must
    /// be the whole matrix's, for these clips laid end to end and these parameters.
    ///
    /// # Errors
    /// As [`MotionGraph::build`], and [`CoreError::InvalidArgument`] for a
    /// measure-synchronous graph or candidates outside the clips.
    pub fn build_with(
        clips: Vec<GraphClip>,
        params: &GraphParams,
        candidates: Option<Candidates>,
        progress: &Progress,
    ) -> Result<MotionGraph, CoreError> {
        check_clips(&clips, params)?;
        let poses = positions(&clips);
        let views: Vec<&[Vec3]> = poses.iter().map(Vec::as_slice).collect();
        let p = clips[0].motion.skeleton.num_joints();
        progress.begin(BuildStage::DISTANCES, 0);
        let (found, candidates) = match (&params.measure, candidates) {
            (None, given) => {
                let cand = match given {
                    Some(_) if params.analysis > 1 => {
                        return Err(CoreError::InvalidArgument(
                            "candidates searched elsewhere are the full rate's: an analysis \
                             rate does not apply to them"
                                .into(),
                        ));
                    }
                    Some(c) => {
                        let frames: usize = clips.iter().map(GraphClip::num_frames).sum();
                        if c.minima.iter().any(|m| m.from.max(m.to) as usize >= frames) {
                            return Err(CoreError::InvalidArgument(
                                "the candidates point outside the clips: they were searched \
                                 over other clips"
                                    .into(),
                            ));
                        }
                        c
                    }
                    None if params.analysis > 1 => {
                        super::coarse::candidates(&views, p, params, progress)?
                    }
                    None => transition_candidates(
                        &views,
                        p,
                        &params.weights,
                        params.window,
                        params.band,
                        progress,
                    )?,
                };
                (
                    free_transitions(&clips, &views, p, params, &cand)?,
                    Some(cand),
                )
            }
            (Some(_), Some(_)) => {
                return Err(CoreError::InvalidArgument(
                    "a measure-synchronous graph searches its measure boundaries itself".into(),
                ));
            }
            (Some(m), None) => (measure_transitions(&clips, &views, p, params, m)?, None),
        };
        finish(clips, params, &found, candidates, None, progress)
    }

    /// This graph with `clips` added to its database: the graph [`MotionGraph::build`] gives
    /// for all the clips with this graph's parameters, edge for edge, at the cost of the new
    /// pairs only (the new clips against every clip and themselves). The stored candidates
    /// are merged with the new ones, then the threshold, the transitions, pruning and the
    /// annotations of edges that changed are done again.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] for a measure-synchronous graph, a graph without stored
    /// candidates (a file from before format version 5), a clip name already in the graph, or
    /// clips that do not fit the graph; [`CoreError::Cancelled`] if `progress` is cancelled.
    pub fn extend(
        &self,
        clips: Vec<GraphClip>,
        progress: &Progress,
    ) -> Result<MotionGraph, CoreError> {
        if self.info.measure_frames.is_some() {
            return Err(CoreError::InvalidArgument(
                "a measure-synchronous graph is not extended: its transitions are searched \
                 among measure boundaries only, so build it again with every take"
                    .into(),
            ));
        }
        if self.info.analysis > 1 {
            return Err(CoreError::InvalidArgument(format!(
                "this graph's search looked at one frame in {}, and which minima it \
                 refined depends on the whole database's threshold: build it again with \
                 every take",
                self.info.analysis
            )));
        }
        let old = self.candidates.as_ref().ok_or_else(|| {
            CoreError::InvalidArgument(
                "this graph does not keep its candidates (a file written before format \
                 version 5): build it again once, then add takes to it"
                    .into(),
            )
        })?;
        if clips.is_empty() {
            return Err(CoreError::InvalidArgument("no clips to add".into()));
        }
        for c in &clips {
            if self.clips.iter().any(|o| o.name == c.name) {
                return Err(CoreError::InvalidArgument(format!(
                    "clip {:?} is already in the graph",
                    c.name
                )));
            }
        }
        let params = GraphParams {
            window: self.info.window,
            weights: self.info.weights.clone(),
            threshold: self.info.threshold_rule,
            band: self.info.band,
            measure: None,
            transition: self.info.transition,
            carrier: self.info.carrier,
            analysis: 1,
        };
        let before = self.clips.len();
        let mut all = self.clips.clone();
        all.extend(clips);
        check_clips(&all, &params)?;
        let poses = positions(&all);
        let views: Vec<&[Vec3]> = poses.iter().map(Vec::as_slice).collect();
        let p = self.skeleton.num_joints();
        let search = PairSearch::new(&views, p, &params.weights, params.window, params.band)?;
        let old_frames = search.clip_starts()[before];
        let (rows, cols) = (0..search.frames(), old_frames..search.frames());
        progress.begin(BuildStage::DISTANCES, search.work(&rows, &cols));
        // The new columns' upper half holds every new pair or its mirror image.
        let mut cand = search
            .candidates(rows, cols, progress)?
            .mirrored(params.window);
        cand.merge(old);
        cand.sort();
        let found = free_transitions(&all, &views, p, &params, &cand)?;
        finish(all, &params, &found, Some(cand), Some(self), progress)
    }
}

/// Global joint positions of every clip, frame-major (the distance's point clouds).
fn positions(clips: &[GraphClip]) -> Vec<Vec<Vec3>> {
    clips
        .par_iter()
        .map(|c| forward_kinematics(&c.motion, false).positions)
        .collect()
}

/// Thresholds, assembly and annotations, the same for a build and an extension.
fn finish(
    clips: Vec<GraphClip>,
    params: &GraphParams,
    found: &Found,
    candidates: Option<Candidates>,
    reuse: Option<&MotionGraph>,
    progress: &Progress,
) -> Result<MotionGraph, CoreError> {
    progress.check()?;
    progress.begin(BuildStage::TRANSITIONS, 1);
    let skeleton = clips[0].motion.skeleton.clone();
    let frame_time = clips[0].motion.frame_time;
    let mut graph = assemble(skeleton, frame_time, clips, params, found)?;
    progress.begin(BuildStage::ANNOTATIONS, graph.edges.len() as u64);
    graph.annotate(progress, reuse)?;
    graph.candidates = candidates.map(std::sync::Arc::new);
    Ok(graph)
}

/// The clips and parameters a build needs: one skeleton and frame time, a window of at least
/// two frames, weights for every joint, a carrier that fits, a threshold that makes sense.
fn check_clips(clips: &[GraphClip], params: &GraphParams) -> Result<(), CoreError> {
    let first = clips
        .first()
        .ok_or_else(|| CoreError::InvalidArgument("no clips to build a graph from".into()))?;
    let skeleton = &first.motion.skeleton;
    let frame_time = first.motion.frame_time;
    for c in clips {
        if c.motion.skeleton != *skeleton {
            return Err(CoreError::InvalidArgument(format!(
                "clip {:?} does not have the first clip's skeleton",
                c.name
            )));
        }
        if (c.motion.frame_time - frame_time).abs() > 1e-9 * frame_time {
            return Err(CoreError::InvalidArgument(format!(
                "clip {:?} has frame time {} s, the first clip {} s",
                c.name, c.motion.frame_time, frame_time
            )));
        }
    }
    let k = params.window;
    if k < 2 {
        return Err(CoreError::InvalidArgument(format!(
            "the window must be at least 2 frames, got {k}"
        )));
    }
    if params.analysis == 0 || params.analysis > k / 2 {
        return Err(CoreError::InvalidArgument(format!(
            "an analysis stride of {} frames does not fit the {k}-frame window (1 to {})",
            params.analysis,
            k / 2
        )));
    }
    if params.analysis > 1 && params.measure.is_some() {
        return Err(CoreError::InvalidArgument(
            "a measure-synchronous graph compares measure boundaries at the full rate; \
             an analysis rate is for free graphs"
                .into(),
        ));
    }
    if params.weights.len() != skeleton.num_joints() {
        return Err(CoreError::InvalidArgument(format!(
            "{} weights for {} joints",
            params.weights.len(),
            skeleton.num_joints()
        )));
    }
    if let Some(j) = params.carrier {
        crate::body::motion::check_carrier(&clips.iter().map(|c| &c.motion).collect::<Vec<_>>(), j)
            .map_err(CoreError::InvalidArgument)?;
    }
    match params.threshold {
        Threshold::Absolute(v) if !(v.is_finite() && v >= 0.0) => Err(CoreError::InvalidArgument(
            format!("an absolute threshold must be a finite distance >= 0, got {v}"),
        )),
        Threshold::Quantile(q) if !(q > 0.0 && q <= 1.0) => Err(CoreError::InvalidArgument(
            format!("a relative threshold must be a fraction in (0, 1], got {q}"),
        )),
        Threshold::Coverage(c) if !(c > 0.0 && c <= 1.0) => Err(CoreError::InvalidArgument(
            format!("a coverage threshold must be a share of the frames in (0, 1], got {c}"),
        )),
        _ => Ok(()),
    }
}

/// Transitions found, before the graph is assembled.
struct Found {
    transitions: Vec<Transition>,
    threshold: f64,
    pairs: u64,
    candidates: usize,
}

fn clip_offsets(views: &[&[Vec3]], p: usize) -> Vec<usize> {
    let mut off = vec![0];
    for v in views {
        off.push(off.last().copied().unwrap_or(0) + v.len() / p);
    }
    off
}

/// A minimum located in its clips: `((clip, frame), (clip, frame), distance)`.
type Located = ((usize, usize), (usize, usize), f64);

fn free_transitions(
    clips: &[GraphClip],
    views: &[&[Vec3]],
    p: usize,
    params: &GraphParams,
    cand: &Candidates,
) -> Result<Found, CoreError> {
    let k = params.window;
    let off = clip_offsets(views, p);
    let locate = |g: u32| {
        let g = g as usize;
        let c = off.partition_point(|&o| o <= g) - 1;
        (c, g - off[c])
    };
    // The minima at or under `limit` whose destination clip goes on after the window (a
    // transition must land on a frame that exists), located in their clips. Only those under
    // the threshold are ever held: a big library has tens of millions of minima.
    let usable = |limit: f64| -> Vec<Located> {
        cand.minima
            .iter()
            .filter(|m| f64::from(m.distance) <= limit)
            .map(|m| (locate(m.from), locate(m.to), f64::from(m.distance)))
            .filter(|&(_, (cb, j), _)| j + 1 < clips[cb].num_frames())
            .collect()
    };
    let (threshold, under) = match params.threshold {
        Threshold::Absolute(v) => (v, usable(v)),
        Threshold::Quantile(q) => {
            let t = cand.histogram.quantile(q).unwrap_or(0.0);
            (t, usable(t))
        }
        Threshold::Coverage(share) => {
            let all = usable(f64::INFINITY);
            let as_transitions: Vec<Transition> = all
                .iter()
                .map(|&((ca, i), (cb, j), d)| sketch(ca, i, cb, j, d))
                .collect();
            let t = coverage_threshold(clips, params, as_transitions, share);
            (t, all.into_iter().filter(|u| u.2 <= t).collect())
        }
    };
    let kept: Vec<_> = under.iter().map(|&(a, b, _)| (a, b)).collect();
    let transitions = kept
        .par_iter()
        .map(|&((ca, i), (cb, j))| {
            let al = frame_distance(views[ca], i, views[cb], j, p, &params.weights, k)?;
            Ok(Transition {
                from_clip: ca as u32,
                from_frame: i as u32,
                to_clip: cb as u32,
                to_frame: j as u32,
                distance: al.distance,
                align: al.floor,
            })
        })
        .collect::<Result<Vec<_>, CoreError>>()?;
    Ok(Found {
        transitions,
        threshold,
        pairs: cand.pairs,
        candidates: cand.minima.len(),
    })
}

fn measure_transitions(
    clips: &[GraphClip],
    views: &[&[Vec3]],
    p: usize,
    params: &GraphParams,
    m: &MeasureSpec,
) -> Result<Found, CoreError> {
    let (k, n) = (params.window, m.frames);
    if m.first_downbeat.len() != clips.len() {
        return Err(CoreError::InvalidArgument(format!(
            "{} first downbeats for {} clips",
            m.first_downbeat.len(),
            clips.len()
        )));
    }
    if n < k {
        return Err(CoreError::InvalidArgument(format!(
            "a measure of {n} frames is shorter than the {k}-frame blend window"
        )));
    }
    if m.beats == Some(0) {
        return Err(CoreError::InvalidArgument(
            "a measure needs at least one beat".into(),
        ));
    }
    // Every (clip, boundary) a transition may leave (its window fits) or enter (a whole
    // measure fits after the boundary).
    let mut leave = Vec::new();
    let mut enter = Vec::new();
    for (c, clip) in clips.iter().enumerate() {
        let f = clip.num_frames();
        let mut b = m.first_downbeat[c];
        while b + k <= f {
            leave.push((c, b));
            if b + n <= f {
                enter.push((c, b));
            }
            b += n;
        }
    }
    let pairs: Vec<((usize, usize), (usize, usize))> = leave
        .iter()
        .flat_map(|&a| enter.iter().map(move |&b| (a, b)))
        .filter(|&(a, b)| a != b)
        .collect();
    let scored = pairs
        .par_iter()
        .map(|&((ca, ba), (cb, bb))| {
            frame_distance(views[ca], ba, views[cb], bb + k - 1, p, &params.weights, k)
                .map(|al| (ca, ba, cb, bb, al))
        })
        .collect::<Result<Vec<_>, CoreError>>()?;
    let threshold = match params.threshold {
        Threshold::Absolute(v) => v,
        Threshold::Quantile(q) => {
            let mut d: Vec<f64> = scored.iter().map(|s| s.4.distance).collect();
            d.sort_by(f64::total_cmp);
            if d.is_empty() {
                0.0
            } else {
                d[((q * d.len() as f64).ceil() as usize).clamp(1, d.len()) - 1]
            }
        }
        Threshold::Coverage(share) => {
            let as_transitions: Vec<Transition> = scored
                .iter()
                .map(|&(ca, ba, cb, bb, al)| sketch(ca, ba, cb, bb + k - 1, al.distance))
                .collect();
            coverage_threshold(clips, params, as_transitions, share)
        }
    };
    let transitions = scored
        .iter()
        .filter(|s| s.4.distance <= threshold)
        .map(|&(ca, ba, cb, bb, al)| Transition {
            from_clip: ca as u32,
            from_frame: ba as u32,
            to_clip: cb as u32,
            to_frame: (bb + k - 1) as u32,
            distance: al.distance,
            align: al.floor,
        })
        .collect();
    Ok(Found {
        transitions,
        threshold,
        pairs: scored.len() as u64,
        candidates: scored.len(),
    })
}

/// A transition with only what the graph's shape needs (no alignment yet).
fn sketch(ca: usize, i: usize, cb: usize, j: usize, distance: f64) -> Transition {
    Transition {
        from_clip: ca as u32,
        from_frame: i as u32,
        to_clip: cb as u32,
        to_frame: j as u32,
        distance,
        align: Floor::IDENTITY,
    }
}

/// The lowest candidate distance whose transitions (all candidates at or under it) give a
/// largest strongly connected component that plays at least `share` of the database's
/// frames; when no threshold reaches it, the lowest that plays the most. Adding transitions
/// only merges components, so the share played grows with the threshold: a binary search.
fn coverage_threshold(
    clips: &[GraphClip],
    params: &GraphParams,
    mut candidates: Vec<Transition>,
    share: f64,
) -> f64 {
    candidates.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    let shapes = shapes(clips);
    let total = shapes.iter().map(|c| c.frames).sum::<usize>().max(1) as f64;
    let played = |n: usize| {
        let p = prune(&shapes, params, &candidates[..n]);
        if p.edges.is_empty() { 0 } else { p.played }
    };
    if candidates.is_empty() {
        return 0.0;
    }
    let all = played(candidates.len());
    let goal = ((share * total).ceil() as usize).min(all);
    // The fewest candidates (in distance order) that play `goal` frames.
    let (mut lo, mut hi) = (1, candidates.len());
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if played(mid) >= goal {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    candidates[lo - 1].distance
}

/// The shape of a graph: nodes at split points, clip edges and transition edges, pruned to the
/// largest strongly connected component (by the frames its edges play).
struct Pruning {
    /// Nodes and edges before pruning.
    nodes_before: usize,
    edges_before: usize,
    nodes: Vec<Node>,
    /// Sorted by start node; transition indices into `transitions`.
    edges: Vec<Edge>,
    /// The transitions kept, in the order the edges reference them.
    transitions: Vec<Transition>,
    /// Database frames some kept edge plays.
    played: usize,
}

/// Nodes, clip edges and transition edges, pruned to the largest strongly connected component.
fn assemble(
    skeleton: Skeleton,
    frame_time: f64,
    clips: Vec<GraphClip>,
    params: &GraphParams,
    found: &Found,
) -> Result<MotionGraph, CoreError> {
    let shapes = shapes(&clips);
    let shape = prune(&shapes, params, &found.transitions);
    if shape.edges.is_empty() {
        return Err(CoreError::InvalidArgument(format!(
            "no cycle survives: {} transitions under the threshold {:.6} leave no strongly \
             connected part; raise the threshold or add clips",
            found.transitions.len(),
            found.threshold
        )));
    }
    let measure = params.measure.as_ref();
    let info = BuildInfo {
        window: params.window,
        band: params.band,
        weights: params.weights.clone(),
        threshold_rule: params.threshold,
        threshold: found.threshold,
        transition: params.transition,
        carrier: params.carrier,
        measure_frames: measure.map(|m| m.frames),
        measure_beats: measure.and_then(|m| m.beats),
        pairs: found.pairs,
        candidates: found.candidates,
        transitions_before: found.transitions.len(),
        analysis: params.analysis,
        pruned: Pruned {
            nodes: shape.nodes_before - shape.nodes.len(),
            edges: shape.edges_before - shape.edges.len(),
            transitions: found.transitions.len() - shape.transitions.len(),
            frames: shapes.iter().map(|c| c.frames).sum::<usize>() - shape.played,
        },
    };
    Ok(MotionGraph::from_parts(
        skeleton,
        frame_time,
        clips,
        shape.nodes,
        shape.edges,
        shape.transitions,
        info,
    ))
}

/// What the shape of a graph needs of a clip: its length and its glitch frames.
struct ClipShape<'a> {
    frames: usize,
    glitches: &'a [std::ops::Range<usize>],
}

impl ClipShape<'_> {
    /// Whether frames `a..b` include a glitch frame.
    fn glitched(&self, a: u32, b: u32) -> bool {
        self.glitches
            .iter()
            .any(|g| (g.start as u32) < b && a < g.end as u32)
    }
}

fn shapes(clips: &[GraphClip]) -> Vec<ClipShape<'_>> {
    clips
        .iter()
        .map(|c| ClipShape {
            frames: c.num_frames(),
            glitches: c.glitches(),
        })
        .collect()
}

/// Split clips at the transitions' ends and around their glitches, leave out every edge that
/// would play a glitch frame (the clip is cut there), and prune (see [`Pruning`]). Every
/// transition must join two frames of its clips (the callers filter them).
#[allow(clippy::too_many_lines, reason = "one pass that reads best whole")]
fn prune(clips: &[ClipShape<'_>], params: &GraphParams, transitions: &[Transition]) -> Pruning {
    let k = params.window as u32;
    let measure = params.measure.as_ref();
    // Split points of every clip.
    let mut points: Vec<BTreeSet<u32>> = vec![BTreeSet::new(); clips.len()];
    if let Some(m) = measure {
        for (c, clip) in clips.iter().enumerate() {
            let mut b = m.first_downbeat[c];
            while b <= clip.frames {
                points[c].insert(b as u32);
                b += m.frames;
            }
        }
    } else {
        for t in transitions {
            points[t.from_clip as usize].insert(t.from_frame);
            points[t.to_clip as usize].insert(t.to_frame + 1);
        }
        // A glitch becomes edges of its own, left out below.
        for (c, clip) in clips.iter().enumerate() {
            for g in clip.glitches {
                points[c].insert(g.start as u32);
                points[c].insert(g.end.min(clip.frames) as u32);
            }
        }
    }
    let nodes: Vec<Node> = points
        .iter()
        .enumerate()
        .flat_map(|(c, s)| {
            s.iter().map(move |&f| Node {
                clip: c as u32,
                frame: f,
            })
        })
        .collect();
    let node_of = |clip: u32, frame: u32| {
        nodes
            .binary_search(&Node { clip, frame })
            .map(|i| i as u32)
            .ok()
    };
    let mut edges = Vec::new();
    // Clip edges between consecutive split points (in measure mode, exactly one measure).
    for (c, s) in points.iter().enumerate() {
        let v: Vec<u32> = s.iter().copied().collect();
        for w in v.windows(2) {
            if let Some(m) = measure {
                if (w[1] - w[0]) as usize != m.frames {
                    continue;
                }
            }
            if clips[c].glitched(w[0], w[1]) {
                continue;
            }
            edges.push(Edge {
                from: node_of(c as u32, w[0]).unwrap_or(0),
                to: node_of(c as u32, w[1]).unwrap_or(0),
                transition: None,
                clip: c as u32,
                tail: w[0]..w[1],
                align: Floor::IDENTITY,
                frames: w[1] - w[0],
                annotations: Annotations::default(),
            });
        }
    }
    for (ti, t) in transitions.iter().enumerate() {
        let (from, to, tail) = match measure {
            // Blend, then the rest of the destination's measure: the edge is one measure long.
            Some(m) => {
                let b = t.to_frame + 1 - k;
                (
                    t.from_frame,
                    b + m.frames as u32,
                    t.to_frame + 1..b + m.frames as u32,
                )
            }
            None => (t.from_frame, t.to_frame + 1, t.to_frame + 1..t.to_frame + 1),
        };
        // Both ends are split points by construction (free: inserted above; measure: the
        // boundaries a transition may leave or enter).
        let (Some(from), Some(to)) = (node_of(t.from_clip, from), node_of(t.to_clip, to)) else {
            continue;
        };
        // No blend or tail may play a glitch frame.
        let b = t.to_frame + 1 - k;
        if clips[t.from_clip as usize].glitched(t.from_frame, t.from_frame + k)
            || clips[t.to_clip as usize].glitched(b, tail.end.max(t.to_frame + 1))
        {
            continue;
        }
        edges.push(Edge {
            from,
            to,
            transition: Some(ti as u32),
            clip: t.to_clip,
            frames: k + (tail.end - tail.start),
            tail,
            align: t.align,
            annotations: Annotations::default(),
        });
    }
    // Largest strongly connected component, by the frames its edges play.
    let mut g: DiGraph<(), u32> = DiGraph::with_capacity(nodes.len(), edges.len());
    for _ in &nodes {
        g.add_node(());
    }
    for e in &edges {
        g.add_edge(
            NodeIndex::new(e.from as usize),
            NodeIndex::new(e.to as usize),
            e.frames,
        );
    }
    // Kosaraju's with petgraph's iterative depth-first searches: its Tarjan is recursive and
    // overflowed the build thread's stack on a 330,000-frame library.
    let sccs = petgraph::algo::kosaraju_scc(&g);
    let mut comp = vec![usize::MAX; nodes.len()];
    for (ci, scc) in sccs.iter().enumerate() {
        for n in scc {
            comp[n.index()] = ci;
        }
    }
    let mut weight = vec![0u64; sccs.len()];
    for e in &edges {
        let (a, b) = (comp[e.from as usize], comp[e.to as usize]);
        if a == b {
            weight[a] += u64::from(e.frames);
        }
    }
    // Ties go to the component with the first node, whatever order the search found them in.
    let first: Vec<usize> = sccs
        .iter()
        .map(|c| c.iter().map(|n| n.index()).min().unwrap_or(usize::MAX))
        .collect();
    let best = (0..sccs.len()).max_by_key(|&c| (weight[c], std::cmp::Reverse(first[c])));
    let keep_node: Vec<bool> = match best {
        Some(b) if weight[b] > 0 => comp.iter().map(|&c| c == b).collect(),
        _ => vec![false; nodes.len()],
    };
    let mut renumber = vec![u32::MAX; nodes.len()];
    let mut kept_nodes = Vec::new();
    for (i, n) in nodes.iter().enumerate() {
        if keep_node[i] {
            renumber[i] = kept_nodes.len() as u32;
            kept_nodes.push(*n);
        }
    }
    let mut kept_trans = Vec::new();
    let mut trans_renumber = vec![u32::MAX; transitions.len()];
    let mut kept_edges: Vec<Edge> = Vec::new();
    for e in &edges {
        if keep_node[e.from as usize] && keep_node[e.to as usize] {
            let mut e = e.clone();
            e.from = renumber[e.from as usize];
            e.to = renumber[e.to as usize];
            if let Some(t) = e.transition {
                trans_renumber[t as usize] = kept_trans.len() as u32;
                kept_trans.push(transitions[t as usize]);
                e.transition = Some(trans_renumber[t as usize]);
            }
            kept_edges.push(e);
        }
    }
    kept_edges.sort_by_key(|e| (e.from, e.transition.is_some(), e.to, e.transition));
    // A database frame is played if a kept edge plays it: in a clip piece, a transition's
    // tail, or either side of a blend.
    let mut played: Vec<Vec<bool>> = clips.iter().map(|c| vec![false; c.frames]).collect();
    for e in &kept_edges {
        played[e.clip as usize][e.tail.start as usize..e.tail.end as usize].fill(true);
        if let Some(t) = e.transition {
            let t = &kept_trans[t as usize];
            let (a, b) = (t.from_frame as usize, (t.to_frame + 1 - k) as usize);
            played[t.from_clip as usize][a..a + k as usize].fill(true);
            played[t.to_clip as usize][b..b + k as usize].fill(true);
        }
    }
    Pruning {
        nodes_before: nodes.len(),
        edges_before: edges.len(),
        nodes: kept_nodes,
        edges: kept_edges,
        transitions: kept_trans,
        played: played.iter().flatten().filter(|p| **p).count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pruning_a_long_chain_needs_little_stack() {
        // One clip of 400,000 frames with a small backward jump every 10 frames and one from
        // the end to the start: a single component 80,000 nodes deep. A recursive search
        // overflows a 512 KiB stack long before that.
        let k = 4u32;
        let frames = 400_000usize;
        let mut transitions: Vec<Transition> = (0..39_999u32)
            .map(|m| sketch(0, (10 * m + 8) as usize, 0, (10 * m + 4) as usize, 1.0))
            .collect();
        transitions.push(sketch(0, frames - k as usize, 0, k as usize - 1, 1.0));
        let params = GraphParams {
            window: k as usize,
            weights: vec![1.0],
            threshold: Threshold::Absolute(1.0),
            band: 0,
            measure: None,
            transition: super::super::TransitionMethod::Blend,
            carrier: None,
            analysis: 1,
        };
        let shapes = [ClipShape {
            frames,
            glitches: &[],
        }];
        let pruned = std::thread::Builder::new()
            .stack_size(512 << 10)
            .spawn(move || prune(&shapes, &params, &transitions))
            .unwrap()
            .join()
            .expect("pruning ran out of stack");
        assert_eq!(pruned.nodes.len(), pruned.nodes_before);
        assert!(pruned.nodes.len() >= 80_000, "{}", pruned.nodes.len());
        assert_eq!(pruned.transitions.len(), 40_000);
    }
}
