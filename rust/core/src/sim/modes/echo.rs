//! `echo`, call and response: when the performer has danced a phrase and stands still for
//! `pause` seconds, the dancer answers with the nearest phrase in its database (the last
//! `window` seconds of what they danced, [`crate::analysis::phrases`]): it walks the graph the soonest way
//! to that phrase's start, plays it, and goes on from where it ends. All the while it keeps
//! clear of the performer and on the stage as `avoid` does; the answer only chooses among
//! the moves that do.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::Arc;

use super::EchoParams;
use crate::analysis::phrases::{Match, PhraseIndex};
use crate::graph::MotionGraph;
use crate::sim::{Candidate, Decision, Ordered, Sim};

/// Phrases retrieved per query; the nearest one the dancer can reach soon is answered.
const RETRIEVED: usize = 8;
/// Seconds of walk within which an answer must be reachable to be taken.
const REACH: f64 = 12.0;
/// Seconds before its start at which the dancer may join the answer's clip and play along
/// into it (a clip is entered only at its nodes, which may be far apart).
const LEAD: f64 = 2.0;
/// Frames after its start at which joining still counts as answering it.
const LATE: u32 = 5;

/// An answer and how far the dancer has got with it.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    /// The phrase answered with.
    pub phrase: Match,
    /// When the performer's phrase ended (their time, seconds).
    pub asked: f64,
    /// The clip frame at which the dancer reached the phrase (at or just after its start),
    /// once it has.
    pub joined: Option<u32>,
    /// When the dancer set out for it (simulation seconds).
    pub since: f64,
    /// The dancer is in the phrase's clip playing towards it or through it.
    boarded: bool,
    /// Seconds of walk to the phrase from each node (infinite where it cannot be reached).
    to_go: Arc<Vec<f64>>,
}

/// What `echo` keeps between decisions.
#[derive(Debug, Clone, Default)]
pub struct EchoState {
    index: Option<Arc<PhraseIndex>>,
    /// Per clip, the running count of the frames its clip edges play.
    played: Arc<Vec<Vec<u32>>>,
    /// Per node, the edges into it: `(from, seconds)` (the reversed graph the walks to an
    /// answer are searched on).
    into: Arc<Vec<Vec<(u32, f64)>>>,
    answer: Option<Answer>,
    /// The end of the last phrase answered (performer time).
    answered: f64,
}

impl Sim {
    /// The phrase index for `window` seconds, made the first time it is asked for (when the
    /// mode is set: tens of milliseconds on a large graph).
    pub(in crate::sim) fn echo_index(&mut self, window: f64) -> Arc<PhraseIndex> {
        match &self.memory.echo.index {
            Some(i) if (i.window() - window).abs() < 1e-12 => i.clone(),
            _ => {
                let clips: Vec<&crate::body::motion::Motion> =
                    self.graph.clips.iter().map(|c| &c.motion).collect();
                // Only phrases the graph plays through: the frames of its clip edges.
                let played = Arc::new(played_frames(&self.graph));
                self.memory.echo.played = played.clone();
                let mut into = vec![Vec::new(); self.graph.nodes.len()];
                for e in &self.graph.edges {
                    into[e.to as usize].push((e.from, e.annotations.duration));
                }
                self.memory.echo.into = Arc::new(into);
                let index = Arc::new(PhraseIndex::keeping(&clips, window, |c, a, b| {
                    let p = &played[c as usize];
                    (b as usize) < p.len() && p[b as usize] - p[a as usize] == b - a
                }));
                self.memory.echo.index = Some(index.clone());
                index
            }
        }
    }

    /// What `echo` answers now, if anything.
    #[must_use]
    pub fn echo_answer(&self) -> Option<&Answer> {
        self.memory.echo.answer.as_ref()
    }

    /// A phrase of the performer's that ended `pause` seconds ago and is not yet answered:
    /// the nearest reachable phrase of the database, as the new answer.
    fn listen(&mut self, params: &EchoParams) -> Option<String> {
        let rec = self.phrases.as_ref()?;
        let (last, now) = (rec.last_move()?, rec.now()?);
        // Every decision asks: the phrase is only read back once it has ended, unanswered.
        if last <= self.memory.echo.answered + 1e-9 || now - last < params.pause {
            return None;
        }
        let (start, end) = rec.latest_phrase(params.pause)?;
        self.memory.echo.answered = end;
        if end - start < 0.5 * params.window {
            return Some(format!(
                "the performer's phrase was {:.1} s, too short to answer",
                end - start
            ));
        }
        let feature = rec.feature(end, params.window)?;
        let index = self.echo_index(params.window);
        let apart = (params.window / self.graph.frame_time / 2.0) as u32;
        let here = self.graph.edges[self.edge as usize].to;
        for phrase in index.nearest(&feature, RETRIEVED, apart.max(1)) {
            let to_go = Arc::new(walk_to(&self.graph, &self.memory.echo, &phrase));
            if to_go[here as usize] <= REACH {
                self.memory.echo.answer = Some(Answer {
                    phrase,
                    asked: end,
                    joined: None,
                    since: self.time(),
                    boarded: false,
                    to_go,
                });
                return None;
            }
        }
        Some("no phrase near the performer's is within reach".into())
    }

    pub(in crate::sim) fn decide_echo(
        &mut self,
        cands: &[Candidate],
        params: &EchoParams,
    ) -> Decision {
        let note = self.listen(params);
        let here = self.graph.nodes[self.graph.edges[self.edge as usize].to as usize];
        let now = self.time();
        let mut done = false;
        let prefer: Option<Vec<f64>> = self.memory.echo.answer.as_mut().map(|a| {
            let p = a.phrase;
            let inside = here.clip == p.clip
                && here.frame + frames(LEAD, self.graph.frame_time) >= p.start
                && here.frame < p.end;
            let playing = inside && (a.boarded || here.frame <= p.start + LATE);
            if playing {
                a.boarded = true;
                if a.joined.is_none() && here.frame >= p.start {
                    a.joined = Some(here.frame);
                }
            }
            // Played through, or kept from it too long (by the performer, say): done.
            if (a.boarded && !inside) || (!playing && now - a.since > 2.0 * REACH) {
                done = true;
            }
            let inside = playing;
            cands
                .iter()
                .map(|c| {
                    let e = &self.graph.edges[c.edge as usize];
                    let to = self.graph.nodes[e.to as usize];
                    if inside {
                        // Play on through the phrase: the move that goes on in its clip.
                        if e.transition.is_none() && to.clip == p.clip && to.frame > here.frame {
                            -f64::from(to.frame - here.frame) * self.graph.frame_time
                        } else {
                            -REACH
                        }
                    } else {
                        -(e.annotations.duration + a.to_go[e.to as usize]).min(2.0 * REACH)
                    }
                })
                .collect()
        });
        if done {
            self.memory.echo.answer = None;
        }
        let prefer = if done { None } else { prefer };
        let mut d = self.decide_keeping(cands, &params.avoid, prefer.as_deref(), false);
        let lead = match (&self.memory.echo.answer, note) {
            (Some(a), _) => {
                let clip = &self.graph.clips[a.phrase.clip as usize].name;
                let what = if a.joined.is_some() {
                    "answering with".to_string()
                } else {
                    let e = &self.graph.edges[cands[d.chosen].edge as usize];
                    let left = e.annotations.duration + a.to_go[e.to as usize];
                    format!("{left:.1} s from")
                };
                format!(
                    "{what} {clip} frames {}-{} (distance {:.2})",
                    a.phrase.start, a.phrase.end, a.phrase.distance
                )
            }
            (None, Some(n)) => n,
            (None, None) if self.phrases.is_none() => {
                "the performer's pose is not known: no phrases to answer".into()
            }
            (None, None) => "listening to the performer".into(),
        };
        d.reason = format!("{lead}; {}", d.reason);
        d
    }
}

/// Per clip, the running count of its frames that a clip edge plays (so `[a, b)` is played
/// through when the count grows by `b - a` between them).
fn played_frames(graph: &MotionGraph) -> Vec<Vec<u32>> {
    let mut on: Vec<Vec<bool>> = graph
        .clips
        .iter()
        .map(|c| vec![false; c.motion.num_frames() + 1])
        .collect();
    for e in graph.edges.iter().filter(|e| e.transition.is_none()) {
        let clip = &mut on[e.clip as usize];
        for f in e.tail.clone() {
            if let Some(v) = clip.get_mut(f as usize) {
                *v = true;
            }
        }
    }
    on.into_iter()
        .map(|c| {
            let mut n = 0;
            std::iter::once(0)
                .chain(c.into_iter().map(|v| {
                    n += u32::from(v);
                    n
                }))
                .collect()
        })
        .collect()
}

fn frames(seconds: f64, frame_time: f64) -> u32 {
    (seconds / frame_time).round() as u32
}

/// Seconds of walk from every node to the first frame of `phrase`: Dijkstra on the reversed
/// graph by edge duration, from the nodes of its clip up to [`LEAD`] seconds before its
/// start (or [`LATE`] frames after) whose clip edges play on to it, each starting at the
/// seconds it plays to get there.
fn walk_to(graph: &MotionGraph, state: &EchoState, phrase: &Match) -> Vec<f64> {
    let n = graph.nodes.len();
    let into = &state.into;
    let lead = frames(LEAD, graph.frame_time);
    let mut dist = vec![f64::INFINITY; n];
    let mut heap = BinaryHeap::new();
    let through = state.played.get(phrase.clip as usize);
    for (i, node) in graph.nodes.iter().enumerate() {
        let f = node.frame;
        if node.clip != phrase.clip || f + lead < phrase.start || f > phrase.start + LATE {
            continue;
        }
        let (a, b) = (f.min(phrase.start) as usize, phrase.start as usize);
        if through.is_none_or(|p| b >= p.len() || p[b] - p[a] != (b - a) as u32) {
            continue;
        }
        let d = f64::from(phrase.start.saturating_sub(f)) * graph.frame_time;
        dist[i] = d;
        heap.push((Reverse(Ordered(d)), i));
    }
    while let Some((Reverse(Ordered(d)), i)) = heap.pop() {
        if d > dist[i] || d > REACH {
            continue;
        }
        for &(from, w) in &into[i] {
            let nd = d + w;
            if nd < dist[from as usize] {
                dist[from as usize] = nd;
                heap.push((Reverse(Ordered(nd)), from as usize));
            }
        }
    }
    dist
}
