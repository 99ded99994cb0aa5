//! What a joint is, guessed from its name: the one set of keyword lists that the distance
//! weights and the edge annotations share, so they never disagree about a skeleton.
//!
//! Names are matched case-insensitively by substring, which covers the common exports
//! (CMU's `lThumb1`, Mixamo's `LeftHandIndex1`, Motive's `LFArm`).

/// Small joints whose motion matters little to the eye: fingers, toes, eyes, jaw, end joints.
pub const FINE: &[&str] = &[
    "thumb", "index", "mid", "ring", "pinky", "finger", "toe", "eye", "jaw", "end",
];
/// Joints of the pelvis and the legs, which carry the balance of a pose.
pub const LEG: &[&str] = &[
    "hip", "pelvis", "buttock", "upleg", "thigh", "leg", "shin", "knee", "calf", "foot", "ankle",
];
/// Feet and ankles: the joints foot locking holds (toes are fine joints).
pub const FOOT: &[&str] = &["foot", "ankle"];
/// Joints of the hips and the shoulders, which turn with the body's front (hands and
/// fingers turn on their own).
pub const GIRDLE: &[&str] = &[
    "upleg", "thigh", "buttock", "hip", "collar", "clavicle", "shoulder", "shldr",
];
/// The body's extremities: hands, feet and the head.
pub const EFFECTOR: &[&str] = &["hand", "foot", "head"];

/// Limb words: what a lower-case `l` or `r` must be followed by to mark a side (CMU's
/// `lhumerus`, `rfoot`; not `lowerback` or `root`).
pub const LIMB: &[&str] = &[
    "clavicle", "collar", "shoulder", "shldr", "humerus", "upperarm", "arm", "forearm", "radius",
    "elbow", "wrist", "hand", "finger", "thumb", "hip", "femur", "thigh", "upleg", "leg", "tibia",
    "shin", "knee", "foot", "ankle", "toe",
];

/// The side a joint is on (`true`: left) and the rest of its name in lower case, the one rule
/// both dancers' qualities and the outputs' humanoid bones read: `Left…`/`Right…` (any case,
/// then `_`, ` ` or `-`), `L…`/`R…` before a capital or `_` (`LHand`, `R_Foot`), and CMU's
/// lower case `l…`/`r…` before a limb word ([`LIMB`]). Not `Ribs`, `Look` or `lowerback`.
#[must_use]
pub fn side(name: &str) -> Option<(bool, String)> {
    let lower = name.to_ascii_lowercase();
    for (prefix, left) in [("left", true), ("right", false)] {
        if let Some(rest) = lower.strip_prefix(prefix) {
            return Some((left, rest.trim_start_matches(['_', ' ', '-']).to_string()));
        }
    }
    let mut chars = name.chars();
    let first = chars.next()?;
    let second = chars.next()?;
    let left = match first {
        'L' | 'l' => true,
        'R' | 'r' => false,
        _ => return None,
    };
    let rest = lower[first.len_utf8()..].trim_start_matches('_');
    let marked = second.is_ascii_uppercase()
        || second == '_'
        || (first.is_ascii_lowercase()
            && name == lower
            && LIMB.iter().any(|w| rest.starts_with(w)));
    marked.then(|| (left, rest.to_string()))
}

fn has(name: &str, keys: &[&str]) -> bool {
    let n = name.to_ascii_lowercase();
    keys.iter().any(|k| n.contains(k))
}

/// A finger, toe, eye, jaw or end joint.
#[must_use]
pub fn is_fine(name: &str) -> bool {
    has(name, FINE)
}

/// A pelvis or leg joint (and not a fine one).
#[must_use]
pub fn is_leg(name: &str) -> bool {
    !is_fine(name) && has(name, LEG)
}

/// A hand, foot or head (and not a finger or toe of one).
#[must_use]
pub fn is_effector(name: &str) -> bool {
    !is_fine(name) && has(name, EFFECTOR)
}

/// A hand (and not a finger of one).
#[must_use]
pub fn is_hand(name: &str) -> bool {
    !is_fine(name) && has(name, &["hand"])
}

/// A foot or ankle (and not a toe of one).
#[must_use]
pub fn is_foot(name: &str) -> bool {
    !is_fine(name) && has(name, FOOT)
}

/// Any joint of a foot, its toes included: the joints a foot's lowest point is among (the
/// figure's standing height is measured down to it).
#[must_use]
pub fn is_sole(name: &str) -> bool {
    has(name, &["foot", "toe", "ankle"])
}

/// A hip or shoulder joint (and not a fine one).
#[must_use]
pub fn is_girdle(name: &str) -> bool {
    !is_fine(name) && has(name, GIRDLE)
}

/// The head (and not an eye or the jaw on it).
#[must_use]
pub fn is_head(name: &str) -> bool {
    !is_fine(name) && has(name, &["head"])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_classification_per_name() {
        for (name, fine, leg, effector) in [
            ("LeftHandIndex1", true, false, false),
            ("lThumb2", true, false, false),
            ("LeftToeBase", true, false, false),
            ("leftEye", true, false, false),
            ("HeadEnd", true, false, false),
            ("LeftUpLeg", false, true, false),
            ("rShin", false, true, false),
            ("LeftFoot", false, true, true),
            ("RightHand", false, false, true),
            ("head", false, false, true),
            ("Spine1", false, false, false),
        ] {
            assert_eq!(
                (is_fine(name), is_leg(name), is_effector(name)),
                (fine, leg, effector),
                "{name}"
            );
        }
        assert!(is_head("Head") && !is_head("HeadTop_End") && !is_head("LeftHand"));
        assert!(is_foot("rFoot") && is_foot("LeftAnkle") && !is_foot("LeftToeBase"));
        assert!(!is_foot("LeftFootIndex1") && !is_foot("LeftLeg"));
    }

    #[test]
    fn sides_are_read_from_the_common_names() {
        for (name, want) in [
            ("LeftUpLeg", Some((true, "upleg"))),
            ("Right_Hand", Some((false, "hand"))),
            ("right hand", Some((false, "hand"))),
            ("LHand", Some((true, "hand"))),
            ("R_Foot", Some((false, "foot"))),
            ("RFArm", Some((false, "farm"))),
            ("lfemur", Some((true, "femur"))),
            ("rhipjoint", Some((false, "hipjoint"))),
            ("lfingers", Some((true, "fingers"))),
            ("lowerback", None),
            ("lowerneck", None),
            ("root", None),
            ("Ribs", None),
            ("Look", None),
            ("Hips", None),
            ("L", None),
        ] {
            let got = side(name);
            assert_eq!(got.as_ref().map(|(l, k)| (*l, k.as_str())), want, "{name}");
        }
    }
}
