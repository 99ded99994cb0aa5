//! `style`: the dancer recognises the dance style the performer is dancing and prefers moves
//! of that style. The graph's clips carry style tags (from the database's manifest); a
//! nearest-centroid model ([`crate::analysis::style`]) is fit on the qualities of the tagged clips,
//! windows of `window` seconds every second, and reads the performer's qualities of the last
//! `window` seconds. Among the moves that keep clear of the performer and on the stage, the
//! dancer takes one whose walk spends the fewest seconds outside the style (a move of
//! another style only on the soonest way back into it).

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::Arc;

use super::StyleParams;
use crate::analysis::qualities::Qualities;
use crate::analysis::style::{FEATURE, StyleModel};
use crate::graph::MotionGraph;
use crate::sim::tuning::PERFORMER_HISTORY_STEP;
use crate::sim::{Candidate, Decision, Ordered, Sim};

/// Seconds between the database windows the model is fit on.
const FIT_HOP: f64 = 1.0;
/// Seconds every verdict must name another style than the one recognised before the
/// recognition switches to it (so a performer between two styles, or one passing move,
/// does not flip the dancer every tenth of a second).
pub const SWITCH_AFTER: f64 = 1.0;
/// Share of the window the performer's memory must cover before a style is read.
const COVERED: f64 = 0.75;

/// The style the performer is recognised dancing.
#[derive(Debug, Clone, PartialEq)]
pub struct Recognised {
    /// The style's name (a tag of the graph's clips).
    pub style: String,
    /// How sure the latest verdict is of it (0 halfway to the next style, 1 on it; 0 while
    /// the verdicts name another style, for less than [`SWITCH_AFTER`] so far).
    pub confidence: f64,
}

/// What `style` keeps: its model and plan (made when the mode is set), and the performer's
/// style as last recognised.
#[derive(Debug, Clone, Default)]
pub(in crate::sim) struct Memory {
    pub plan: Option<Arc<StylePlan>>,
    pub recognised: Option<Reading>,
}

/// The recognition as the simulation keeps it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(in crate::sim) struct Reading {
    /// Index into the plan's names.
    style: usize,
    confidence: f64,
    /// Another style the verdicts have named, and since when (simulation seconds).
    other: Option<(usize, f64)>,
}

/// What `style` reads on the graph: the model of its tagged clips, each edge's style, and
/// per style the seconds of walk from each node to a move of that style.
#[derive(Debug)]
pub(in crate::sim) struct StylePlan {
    window: f64,
    model: Option<StyleModel>,
    edge_style: Vec<Option<usize>>,
    to_style: Vec<Vec<f64>>,
}

impl StylePlan {
    pub(in crate::sim) fn of(graph: &MotionGraph, window: f64) -> StylePlan {
        let dt = graph.frame_time;
        let mut labels: Vec<&str> = Vec::new();
        let mut features: Vec<[f64; FEATURE]> = Vec::new();
        for c in &graph.clips {
            if let Some(s) = &c.style {
                let f = crate::analysis::style::take_features(c.qualities(), dt, window, FIT_HOP);
                labels.extend(std::iter::repeat_n(s.as_str(), f.len()));
                features.extend(f);
            }
        }
        let model = StyleModel::fit(&labels, &features);
        let names: &[String] = model.as_ref().map_or(&[], StyleModel::names);
        let clip_style: Vec<Option<usize>> = graph
            .clips
            .iter()
            .map(|c| {
                c.style
                    .as_ref()
                    .and_then(|s| names.iter().position(|n| n == s))
            })
            .collect();
        let edge_style: Vec<Option<usize>> = graph
            .edges
            .iter()
            .map(|e| clip_style[e.clip as usize])
            .collect();
        let to_style = (0..names.len())
            .map(|s| seconds_to_style(graph, &edge_style, s))
            .collect();
        StylePlan {
            window,
            model,
            edge_style,
            to_style,
        }
    }

    /// The style names the model knows (empty when no clip is tagged).
    pub(in crate::sim) fn names(&self) -> &[String] {
        self.model.as_ref().map_or(&[], StyleModel::names)
    }
}

/// Per node, the least seconds of moves not of style `s` a walk from it plays before one of
/// style `s` (0 where a move of the style leaves the node; infinite where none is reachable):
/// Dijkstra on the reversed graph from every node a move of the style leaves.
fn seconds_to_style(graph: &MotionGraph, edge_style: &[Option<usize>], s: usize) -> Vec<f64> {
    let mut into = vec![Vec::new(); graph.nodes.len()];
    for e in &graph.edges {
        into[e.to as usize].push((e.from, e.annotations.duration));
    }
    let mut dist = vec![f64::INFINITY; graph.nodes.len()];
    let mut heap = BinaryHeap::new();
    for (e, st) in graph.edges.iter().zip(edge_style) {
        if *st == Some(s) && dist[e.from as usize] > 0.0 {
            dist[e.from as usize] = 0.0;
            heap.push(Reverse((Ordered(0.0), e.from)));
        }
    }
    while let Some(Reverse((Ordered(d), n))) = heap.pop() {
        if d > dist[n as usize] {
            continue;
        }
        for &(from, seconds) in &into[n as usize] {
            let nd = d + seconds;
            if nd < dist[from as usize] {
                dist[from as usize] = nd;
                heap.push(Reverse((Ordered(nd), from)));
            }
        }
    }
    dist
}

impl Sim {
    /// The `style` plan for `window` seconds, made the first time it is asked for (when the
    /// mode is set: it reads every tagged clip's qualities).
    pub(in crate::sim) fn style_plan(&mut self, window: f64) -> Arc<StylePlan> {
        match &self.memory.style.plan {
            Some(p) if (p.window - window).abs() < 1e-12 => p.clone(),
            _ => {
                let plan = Arc::new(StylePlan::of(&self.graph, window));
                self.memory.style.plan = Some(plan.clone());
                self.memory.style.recognised = None;
                plan
            }
        }
    }

    /// The style the performer is recognised dancing (in the `style` mode, once it has seen
    /// a window of their movement).
    #[must_use]
    pub fn recognised_style(&self) -> Option<Recognised> {
        let plan = self.memory.style.plan.as_ref()?;
        let r = self.memory.style.recognised?;
        Some(Recognised {
            style: plan.names()[r.style].clone(),
            confidence: r.confidence,
        })
    }

    /// Read the performer's style again from their remembered qualities (each time the
    /// memory takes a sample, in the `style` mode).
    pub(in crate::sim) fn recognise_style(&mut self) {
        let super::Mode::Style(p) = self.mode else {
            return;
        };
        let Some(plan) = self.memory.style.plan.clone() else {
            return;
        };
        let Some(model) = plan.model.as_ref() else {
            return;
        };
        let window: Vec<Qualities> = self.performer_history(p.window).map(|m| m.1).collect();
        if (window.len() as f64) < COVERED * p.window / PERFORMER_HISTORY_STEP {
            return;
        }
        let v = model.classify(&crate::analysis::style::window_feature(&window));
        let now = self.time();
        let agreed = Reading {
            style: v.style,
            confidence: v.confidence,
            other: None,
        };
        self.memory.style.recognised = Some(match self.memory.style.recognised {
            Some(r) if r.style == v.style => agreed,
            // Another style: it must be the verdict for SWITCH_AFTER seconds on end.
            Some(r) => match r.other {
                Some((o, since)) if o == v.style && now - since >= SWITCH_AFTER - 1e-9 => agreed,
                Some((o, _)) if o == v.style => Reading {
                    confidence: 0.0,
                    ..r
                },
                _ => Reading {
                    confidence: 0.0,
                    other: Some((v.style, now)),
                    ..r
                },
            },
            None => agreed,
        });
    }

    pub(in crate::sim) fn decide_style(
        &mut self,
        cands: &[Candidate],
        params: &StyleParams,
    ) -> Decision {
        let plan = self.style_plan(params.window);
        if plan.model.is_none() {
            let mut d = self.decide_clear(cands, &params.avoid, None);
            d.reason = format!("no clip of the graph has a style tag: {}", d.reason);
            return d;
        }
        let Some(Reading {
            style: s,
            confidence,
            ..
        }) = self.memory.style.recognised
        else {
            let mut d = self.decide_clear(cands, &params.avoid, None);
            d.reason = format!(
                "the performer's style is not read yet ({:.0} s of movement needed): {}",
                params.window, d.reason
            );
            return d;
        };
        // A move's cost: its own seconds outside the style, then the fewest such seconds
        // before the style from where it ends (ties, every move of the style, at random).
        let prefer: Vec<f64> = cands
            .iter()
            .map(|c| {
                let e = &self.graph.edges[c.edge as usize];
                let own = if plan.edge_style[c.edge as usize] == Some(s) {
                    0.0
                } else {
                    e.annotations.duration
                };
                -(own + plan.to_style[s][e.to as usize].min(1e6))
            })
            .collect();
        let mut d = self.decide_clear(cands, &params.avoid, Some(&prefer));
        let chosen = plan.edge_style[cands[d.chosen].edge as usize]
            .map_or("untagged", |k| plan.names()[k].as_str());
        d.reason = format!(
            "the performer dances {} ({confidence:.2} sure): a move of {chosen}; {}",
            plan.names()[s],
            d.reason
        );
        d
    }
}
