//! Length units of a BVH file, guessed from the figure's standing height over the whole take
//! (or, for a file with no frames, from its rest pose) against plausible human sizes.

use crate::body::fk::rest_positions;
use crate::body::skeleton::Skeleton;

/// A length unit with its factor to meters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Meters (factor 1).
    Meters,
    /// Centimeters (factor 0.01).
    Centimeters,
    /// Inches (factor 0.0254).
    Inches,
    /// Millimeters (factor 0.001).
    Millimeters,
}

impl Unit {
    /// Every unit, in the order error messages list them.
    pub const ALL: [Unit; 4] = [
        Unit::Meters,
        Unit::Centimeters,
        Unit::Millimeters,
        Unit::Inches,
    ];

    /// Multiply by this to get meters.
    #[must_use]
    pub fn to_meters(self) -> f64 {
        match self {
            Unit::Meters => 1.0,
            Unit::Centimeters => 0.01,
            Unit::Inches => 0.0254,
            Unit::Millimeters => 0.001,
        }
    }

    /// The unit's name: `m`, `cm`, `in` or `mm`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Unit::Meters => "m",
            Unit::Centimeters => "cm",
            Unit::Inches => "in",
            Unit::Millimeters => "mm",
        }
    }

    /// Parse `m`, `cm`, `in`, `mm` (or their long names, either spelling, any case).
    #[must_use]
    pub fn from_name(name: &str) -> Option<Unit> {
        match name.trim().to_ascii_lowercase().as_str() {
            "m" | "meter" | "meters" | "metre" | "metres" => Some(Unit::Meters),
            "cm" | "centimeter" | "centimeters" | "centimetre" | "centimetres" => {
                Some(Unit::Centimeters)
            }
            "in" | "inch" | "inches" => Some(Unit::Inches),
            "mm" | "millimeter" | "millimeters" | "millimetre" | "millimetres" => {
                Some(Unit::Millimeters)
            }
            _ => None,
        }
    }
}

/// The rest-pose height: extent along Y, or the largest extent if the figure lies along
/// another axis. End Sites included.
#[must_use]
pub fn rest_height(skeleton: &Skeleton) -> f64 {
    let (j, e) = rest_positions(skeleton);
    let mut lo = glam::DVec3::splat(f64::INFINITY);
    let mut hi = glam::DVec3::splat(f64::NEG_INFINITY);
    for p in j.iter().chain(&e) {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    if j.is_empty() {
        return 0.0;
    }
    let ext = hi - lo;
    if ext.y >= 0.5 * ext.max_element() {
        ext.y
    } else {
        ext.max_element()
    }
}

/// Standing heights, meters, a human figure may plausibly have (a child to a tall adult
/// reaching up): a unit is plausible when it puts the take's height in this range.
pub const PLAUSIBLE_HEIGHT: (f64, f64) = (0.8, 2.5);
/// Frames sampled for the height (evenly over the take).
const HEIGHT_SAMPLES: usize = 240;

/// What [`guess_units`] concluded, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitGuess {
    /// The one plausible unit, or None (no unit, or more than one, is plausible).
    pub unit: Option<Unit>,
    /// The figure's standing height in the file's units.
    pub height: f64,
    /// Every unit that makes that height a plausible human one.
    pub plausible: Vec<Unit>,
    /// One sentence: the height, how it was measured, and what each unit would make of it.
    pub reasoning: String,
}

/// The figure's standing heights in `motion`'s own units, each with how it was measured: over
/// frames sampled evenly through the take, the median of the vertical distance from the top of
/// the head (the head joint's End Site, else the joint) down to the lowest point of the feet,
/// when the skeleton names a head and feet; then the median of the whole figure's vertical
/// extent. The median over the take is what a crouched, scaled or lying rest pose, a jump or
/// a bow cannot move. With no frames, the rest pose's height.
#[must_use]
pub fn standing_heights(motion: &crate::Motion) -> Vec<(f64, String)> {
    let sk = &motion.skeleton;
    let n = motion.num_frames();
    let rest = || vec![(rest_height(sk), "the rest pose".to_string())];
    if n == 0 {
        return rest();
    }
    let step = n.div_ceil(HEIGHT_SAMPLES);
    let picked: Vec<usize> = (0..n).step_by(step.max(1)).collect();
    let channels: Vec<f64> = picked
        .iter()
        .flat_map(|&f| motion.frame(f).iter().copied())
        .collect();
    let Ok(sample) = crate::Motion::new(sk.clone(), motion.frame_time, channels) else {
        return rest();
    };
    let pose = crate::body::fk::forward_kinematics(&sample, false);
    let (jn, en) = (sk.num_joints(), sk.end_sites.len());
    let head = sk
        .joints
        .iter()
        .position(|j| crate::body::joints::is_head(&j.name));
    let head_end = head.and_then(|h| sk.end_sites.iter().position(|e| e.parent == h));
    let is_foot = |j: usize| crate::body::joints::is_sole(&sk.joints[j].name);
    let feet: Vec<usize> = (0..jn).filter(|&j| is_foot(j)).collect();
    let median = |mut v: Vec<f64>| {
        v.retain(|h| h.is_finite());
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied()
    };
    let frames = 0..picked.len();
    let mut out = Vec::new();
    if let (Some(h), false) = (head, feet.is_empty()) {
        let heights = frames
            .clone()
            .map(|f| {
                let joints = &pose.positions[f * jn..(f + 1) * jn];
                let ends = &pose.end_sites[f * en..(f + 1) * en];
                let top = head_end.map_or(joints[h].y, |e| ends[e].y);
                let foot_ends = sk
                    .end_sites
                    .iter()
                    .enumerate()
                    .filter(|(_, e)| is_foot(e.parent))
                    .map(|(k, _)| ends[k].y);
                let bottom = feet
                    .iter()
                    .map(|&j| joints[j].y)
                    .chain(foot_ends)
                    .fold(f32::INFINITY, f32::min);
                f64::from(top - bottom)
            })
            .collect();
        if let Some(m) = median(heights) {
            let how = format!(
                "the median head to lowest foot over {} frames",
                picked.len()
            );
            out.push((m, how));
        }
    }
    let extents = frames
        .map(|f| {
            let joints = &pose.positions[f * jn..(f + 1) * jn];
            let ends = &pose.end_sites[f * en..(f + 1) * en];
            let ys = || joints.iter().chain(ends).map(|p| p.y);
            f64::from(ys().fold(f32::NEG_INFINITY, f32::max) - ys().fold(f32::INFINITY, f32::min))
        })
        .collect();
    if let Some(m) = median(extents) {
        out.push((
            m,
            format!("the median vertical extent over {} frames", picked.len()),
        ));
    }
    if out.is_empty() { rest() } else { out }
}

/// The unit of `motion`, decided from its standing height ([`standing_height`]): the units
/// that make it a plausible human height ([`PLAUSIBLE_HEIGHT`]; every unit is tried: the
/// metre, centimetre and millimetre ranges never overlap, inches overlap centimetres from 80
/// to 98 in the file's units); exactly one is the answer, none or two is no answer (the
/// reasoning says which).
#[must_use]
pub fn guess_units(motion: &crate::Motion) -> UnitGuess {
    let (lo, hi) = PLAUSIBLE_HEIGHT;
    let guessable = Unit::ALL;
    let mut reasons = Vec::new();
    let mut answer: Option<UnitGuess> = None;
    for (height, how) in standing_heights(motion) {
        let plausible: Vec<Unit> = guessable
            .into_iter()
            .filter(|u| (lo..=hi).contains(&(height * u.to_meters())))
            .collect();
        let readings = guessable
            .iter()
            .map(|u| format!("as {} {:.2} m", u.name(), height * u.to_meters()))
            .collect::<Vec<_>>()
            .join(", ");
        let verdict = match plausible.as_slice() {
            [u] => format!("only {} is a human size", u.name()),
            [] => format!("no unit gives a human size ({lo} to {hi} m)"),
            several => format!(
                "{} all give a human size: the unit must be given",
                several
                    .iter()
                    .map(|u| u.name())
                    .collect::<Vec<_>>()
                    .join(" and ")
            ),
        };
        reasons.push(format!(
            "standing height {height:.4} ({how}): {readings}; {verdict}"
        ));
        let found = !plausible.is_empty();
        answer = Some(UnitGuess {
            unit: match plausible.as_slice() {
                [u] => Some(*u),
                _ => None,
            },
            height,
            plausible,
            reasoning: String::new(),
        });
        // The first measure any unit explains decides (the head-to-foot one when there is
        // one); a skeleton whose names mislead it falls back on the whole figure's extent.
        if found {
            break;
        }
    }
    let mut g = answer.unwrap_or(UnitGuess {
        unit: None,
        height: 0.0,
        plausible: Vec::new(),
        reasoning: String::new(),
    });
    g.reasoning = reasons.join("; then ");
    g
}
