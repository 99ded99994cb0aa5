//! Length units of a BVH file, guessed from the height of the rest pose.

use crate::fk::rest_positions;
use crate::skeleton::Skeleton;

/// A length unit with its factor to meters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Meters (factor 1).
    Meters,
    /// Centimeters (factor 0.01).
    Centimeters,
    /// Inches (factor 0.0254).
    Inches,
    /// Millimeters (factor 0.001); never guessed, only given.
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

/// Guess the unit from the rest-pose height `h`: 0.5-2.5 meters, 40-100 inches,
/// 100-250 centimeters; `None` outside those ranges.
#[must_use]
pub fn detect_units(skeleton: &Skeleton) -> Option<Unit> {
    let h = rest_height(skeleton);
    if (0.5..=2.5).contains(&h) {
        Some(Unit::Meters)
    } else if (40.0..100.0).contains(&h) {
        Some(Unit::Inches)
    } else if (100.0..=250.0).contains(&h) {
        Some(Unit::Centimeters)
    } else {
        None
    }
}
