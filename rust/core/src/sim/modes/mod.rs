//! The built-in modes and their parameters: names, units, defaults, valid ranges, meaning.
//!
//! This table is the one owner of every built-in parameter: the simulation's defaults are
//! read from it, [`Mode::from_params`] validates against it, and the binding hands it to
//! Python (the registry, the command line and the docs list it, none repeats it). Every range
//! is bounded so that a decision's cost is bounded whatever the parameters.

use crate::error::{CoreError, shown};

mod avoid;
mod echo;
mod mirror;
mod music;
mod partner;
pub(super) mod random;
mod seek;
mod style;
pub use style::{Recognised, SWITCH_AFTER};

/// What the built-in modes remember, each mode's in its own file's type. A plan is made from
/// the graph the first time its mode is set and kept across switches (a value iteration or a
/// model fit is not redone when the choreographer switches back).
#[derive(Debug, Clone)]
pub(in crate::sim) struct Memories {
    pub music: music::Memory,
    pub mirror: mirror::Memory,
    pub echo: echo::EchoState,
    pub style: style::Memory,
}

impl Memories {
    pub(in crate::sim) fn new(graph: &crate::graph::MotionGraph) -> Memories {
        Memories {
            music: music::Memory::new(graph),
            mirror: mirror::Memory::default(),
            echo: echo::EchoState::default(),
            style: style::Memory::default(),
        }
    }
}

/// One parameter of a built-in mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSpec {
    /// The name given to `set_mode`.
    pub name: &'static str,
    /// Its unit: `m`, `s` or `count`.
    pub unit: &'static str,
    /// The value used when it is not given.
    pub default: f64,
    /// Smallest valid value.
    pub min: f64,
    /// Largest valid value.
    pub max: f64,
    /// Whether only whole numbers are valid.
    pub integer: bool,
    /// What it does, in one line.
    pub doc: &'static str,
}

/// A built-in mode: its name, what it does and its parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeSpec {
    /// The registry name.
    pub name: &'static str,
    /// What it does, in one line.
    pub doc: &'static str,
    /// Its parameters, in the order they are reported.
    pub params: &'static [ParamSpec],
}

const MIN_DISTANCE: ParamSpec = ParamSpec {
    name: "min_distance",
    unit: "m",
    default: 1.0,
    min: 0.0,
    max: 10.0,
    integer: false,
    doc: "closest the dancer may come to the performer",
};
const HORIZON: ParamSpec = ParamSpec {
    name: "horizon",
    unit: "s",
    default: 2.0,
    min: 0.0,
    max: 10.0,
    integer: false,
    doc: "how far ahead the performer is extrapolated and walks are judged",
};
const STALE_AFTER: ParamSpec = ParamSpec {
    name: "stale_after",
    unit: "s",
    default: 1.0,
    min: 0.0,
    max: 3600.0,
    integer: false,
    doc: "a performer measurement older than this is stale: avoid its last position",
};
const STEER: ParamSpec = ParamSpec {
    name: "steer",
    unit: "m/s",
    default: 0.8,
    min: 0.0,
    max: 2.0,
    integer: false,
    doc: "fastest the dancer's path slides, on top of its moves, out of another body's way \
          (0: by choosing moves alone)",
};
const RADIUS: ParamSpec = ParamSpec {
    name: "radius",
    unit: "m",
    default: 0.5,
    min: 0.01,
    max: 10.0,
    integer: false,
    doc: "distance from the target that counts as arrived",
};
const LOOKAHEAD: ParamSpec = ParamSpec {
    name: "lookahead",
    unit: "s",
    default: 4.0,
    min: 0.0,
    max: 30.0,
    integer: false,
    doc: "seconds of motion the seek search looks ahead",
};
const MAX_EXPANSIONS: ParamSpec = ParamSpec {
    name: "max_expansions",
    unit: "count",
    default: 50.0,
    min: 1.0,
    max: 10_000.0,
    integer: true,
    doc: "partial walks the seek search may expand per decision (bounds its cost)",
};

const SMOOTHING: ParamSpec = ParamSpec {
    name: "smoothing",
    unit: "s",
    default: 4.0,
    min: 0.0,
    max: 120.0,
    integer: false,
    doc: "seconds over which the music's energy is smoothed before moves are matched to it",
};

const NEAR: ParamSpec = ParamSpec {
    name: "near",
    unit: "m",
    default: 1.2,
    min: 0.0,
    max: 10.0,
    integer: false,
    doc: "the partner's band starts this far from the performer",
};
const FAR: ParamSpec = ParamSpec {
    name: "far",
    unit: "m",
    default: 2.5,
    min: 0.1,
    max: 20.0,
    integer: false,
    doc: "the partner's band ends this far from the performer",
};
const TURN: ParamSpec = ParamSpec {
    name: "turn",
    unit: "deg/s",
    default: 60.0,
    min: 0.0,
    max: 360.0,
    integer: false,
    doc: "the partner turns its body toward the performer this fast, on top of its moves \
          (0: only by choosing moves)",
};

const WINDOW: ParamSpec = ParamSpec {
    name: "window",
    unit: "s",
    default: crate::analysis::phrases::DEFAULT_WINDOW,
    min: 0.25,
    max: 10.0,
    integer: false,
    doc: "seconds of the performer's phrase (its end) matched in the database",
};
const PAUSE: ParamSpec = ParamSpec {
    name: "pause",
    unit: "s",
    default: 0.5,
    min: 0.1,
    max: 10.0,
    integer: false,
    doc: "seconds the performer stands still before the dancer answers their phrase",
};

const STYLE_WINDOW: ParamSpec = ParamSpec {
    name: "window",
    unit: "s",
    default: crate::analysis::style::DEFAULT_WINDOW,
    min: 1.0,
    max: 30.0,
    integer: false,
    doc: "seconds of the performer's movement their style is read from",
};

/// A mode's parameters as one record. [`params!`] declares each record once, field by field
/// with its [`ParamSpec`]: the table, the defaults and the construction are all read from that.
pub trait Params: Sized + Copy {
    /// The parameters in order (the avoid rule's last, where the mode keeps clear).
    const SPECS: &'static [ParamSpec];
    /// The record from `values`, one per [`Params::SPECS`] entry, already checked.
    fn from_values(values: &mut std::slice::Iter<'_, f64>) -> Self;
    /// Its values, in [`Params::SPECS`] order.
    fn values(&self, out: &mut Vec<f64>);
    /// The performer rule it keeps, if any.
    fn keeps_clear(&self) -> Option<&AvoidParams>;
    /// The record with every parameter at its default.
    #[must_use]
    fn defaults() -> Self {
        let values: Vec<f64> = Self::SPECS.iter().map(|p| p.default).collect();
        Self::from_values(&mut values.iter())
    }
}

/// How a field holds its value: every parameter crosses as an `f64`, whole ones checked.
trait Value: Copy {
    fn from_value(v: f64) -> Self;
    fn value(self) -> f64;
}
impl Value for f64 {
    fn from_value(v: f64) -> Self {
        v
    }
    fn value(self) -> f64 {
        self
    }
}
impl Value for usize {
    #[allow(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        reason = "checked whole and within the table's range"
    )]
    fn from_value(v: f64) -> Self {
        v as usize
    }
    #[allow(
        clippy::cast_precision_loss,
        reason = "table ranges are far below 2^52"
    )]
    fn value(self) -> f64 {
        self as f64
    }
}

/// The next checked value. [`Mode::from_params`] hands exactly one per spec, so running out is
/// a bug of this file, not of any input.
fn next(values: &mut std::slice::Iter<'_, f64>) -> f64 {
    *values
        .next()
        .expect("one value per parameter of the table (modes.rs)")
}

/// `a` then `b`, as one array (the specs of a mode that keeps clear: its own, then avoid's).
const fn join<const N: usize>(a: &[ParamSpec], b: &[ParamSpec]) -> [ParamSpec; N] {
    assert!(a.len() + b.len() == N);
    let mut out = [MIN_DISTANCE; N];
    let mut i = 0;
    while i < N {
        out[i] = if i < a.len() { a[i] } else { b[i - a.len()] };
        i += 1;
    }
    out
}

/// Declares a parameter record: its fields, each with its spec, and `keeping avoid` for a
/// mode that keeps clear of the performer (an `avoid` field, its specs after the mode's own).
macro_rules! params {
    ($(#[$doc:meta])* $name:ident { $($(#[$fdoc:meta])* $field:ident: $ty:ty = $spec:ident,)* }) => {
        params!(@own $(#[$doc])* $name { $($(#[$fdoc])* $field: $ty = $spec,)* } |_r| None);
    };
    // The avoid rule itself: the record is the rule it keeps.
    ($(#[$doc:meta])* $name:ident { $($(#[$fdoc:meta])* $field:ident: $ty:ty = $spec:ident,)* } is avoid) => {
        params!(@own $(#[$doc])* $name { $($(#[$fdoc])* $field: $ty = $spec,)* } |r| Some(r));
    };
    (@own $(#[$doc:meta])* $name:ident { $($(#[$fdoc:meta])* $field:ident: $ty:ty = $spec:ident,)* } |$r:ident| $keeps:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $name {
            $($(#[$fdoc])* pub $field: $ty,)*
        }
        impl Params for $name {
            const SPECS: &'static [ParamSpec] = &[$($spec),*];
            fn from_values(values: &mut std::slice::Iter<'_, f64>) -> Self {
                $name { $($field: Value::from_value(next(values)),)* }
            }
            fn values(&self, out: &mut Vec<f64>) {
                $(out.push(self.$field.value());)*
            }
            fn keeps_clear(&self) -> Option<&AvoidParams> {
                let $r = self;
                $keeps
            }
        }
    };
    ($(#[$doc:meta])* $name:ident { $($(#[$fdoc:meta])* $field:ident: $ty:ty = $spec:ident,)* } keeping avoid) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $name {
            $($(#[$fdoc])* pub $field: $ty,)*
            /// Keeping clear of the performer.
            pub avoid: AvoidParams,
        }
        impl Params for $name {
            const SPECS: &'static [ParamSpec] = &join::<
                { [$(stringify!($field)),*].len() + <AvoidParams as Params>::SPECS.len() },
            >(&[$($spec),*], <AvoidParams as Params>::SPECS);
            fn from_values(values: &mut std::slice::Iter<'_, f64>) -> Self {
                $name {
                    $($field: Value::from_value(next(values)),)*
                    avoid: AvoidParams::from_values(values),
                }
            }
            fn values(&self, out: &mut Vec<f64>) {
                $(out.push(self.$field.value());)*
                self.avoid.values(out);
            }
            fn keeps_clear(&self) -> Option<&AvoidParams> {
                Some(&self.avoid)
            }
        }
    };
}

params! {
    /// Parameters of the `avoid` rule, which every mode that keeps clear of the performer keeps.
    AvoidParams {
        /// Closest the dancer may come to the performer, meters.
        min_distance: f64 = MIN_DISTANCE,
        /// Seconds ahead the performer's position is extrapolated from its velocity, at most.
        horizon: f64 = HORIZON,
        /// A measurement older than this (seconds) makes the performer stale: the dancer then
        /// avoids the last known position, standing still, and says so in its decisions.
        stale_after: f64 = STALE_AFTER,
        /// Fastest the path slides out of another body's way, m/s (see `steer.rs`).
        steer: f64 = STEER,
    } is avoid
}

params! {
    /// Parameters of `seek`.
    SeekParams {
        /// Distance from the target that counts as arrived, meters.
        radius: f64 = RADIUS,
        /// Seconds of motion the search looks ahead.
        lookahead: f64 = LOOKAHEAD,
        /// Partial paths the branch and bound may expand per decision (bounds its cost).
        max_expansions: usize = MAX_EXPANSIONS,
    } keeping avoid
}

params! {
    /// Parameters of `music`.
    MusicParams {
        /// Seconds over which the music's energy is smoothed.
        smoothing: f64 = SMOOTHING,
    } keeping avoid
}

params! {
    /// Parameters of `partner`.
    PartnerParams {
        /// The band's inner edge, meters from the performer.
        near: f64 = NEAR,
        /// The band's outer edge, meters.
        far: f64 = FAR,
        /// Degrees a second the body turns about its root toward facing the performer.
        turn: f64 = TURN,
    } keeping avoid
}

params! {
    /// Parameters of `echo`.
    EchoParams {
        /// Seconds of the performer's phrase matched.
        window: f64 = WINDOW,
        /// Seconds of stillness that end a phrase.
        pause: f64 = PAUSE,
    } keeping avoid
}

params! {
    /// Parameters of `style`.
    StyleParams {
        /// Seconds of the performer's movement their style is read from.
        window: f64 = STYLE_WINDOW,
    } keeping avoid
}

macro_rules! default_from_table {
    ($($name:ident),*) => {$(
        impl Default for $name {
            fn default() -> Self {
                Self::defaults()
            }
        }
    )*};
}
default_from_table!(
    AvoidParams,
    SeekParams,
    MusicParams,
    PartnerParams,
    EchoParams,
    StyleParams
);

/// Declares the built-in modes once: each variant with its registry name, its line of help and
/// its parameter record. [`MODES`], [`Mode::name`], [`Mode::from_params`], [`Mode::params`] and
/// [`Mode::avoid`] are all read from this one list; `random` (no parameters) and `external` (the
/// caller decides) are the two written out.
macro_rules! modes {
    ($($(#[$doc:meta])* $variant:ident($record:ty) = $name:literal, $help:literal;)*) => {
        /// The active behaviour.
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub enum Mode {
            /// A seeded random walk that stays on the stage when it can.
            Random,
            $($(#[$doc])* $variant($record),)*
            /// The caller decides (a Python plugin): `step` stops at decision points. With
            /// avoid parameters the path slides out of other bodies' way as the built-in modes'
            /// does (`steer.rs`); the decisions stay the caller's.
            External(Option<AvoidParams>),
        }

        /// Every built-in mode, in the order the registry lists them.
        pub const MODES: &[ModeSpec] = &[
            ModeSpec {
                name: "random",
                doc: "a seeded random walk that stays on stage when it can",
                params: &[],
            },
            $(ModeSpec { name: $name, doc: $help, params: <$record as Params>::SPECS },)*
        ];

        impl Mode {
            /// The mode's name as the registry knows it.
            #[must_use]
            pub fn name(&self) -> &'static str {
                match self {
                    Mode::Random => "random",
                    $(Mode::$variant(_) => $name,)*
                    Mode::External(_) => "external",
                }
            }

            /// The mode `name` from `values`, one per parameter of its table, checked.
            fn build(name: &str, values: &[f64]) -> Option<Mode> {
                let values = &mut values.iter();
                match name {
                    "random" => Some(Mode::Random),
                    $($name => Some(Mode::$variant(<$record as Params>::from_values(values))),)*
                    _ => None,
                }
            }

            /// Every parameter of the mode with its value, in the table's order.
            #[must_use]
            pub fn params(&self) -> Vec<(&'static str, f64)> {
                let mut values = Vec::new();
                let specs: &[ParamSpec] = match self {
                    Mode::Random | Mode::External(None) => &[],
                    Mode::External(Some(a)) => {
                        a.values(&mut values);
                        <AvoidParams as Params>::SPECS
                    }
                    $(Mode::$variant(p) => {
                        p.values(&mut values);
                        <$record as Params>::SPECS
                    })*
                };
                specs.iter().map(|s| s.name).zip(values).collect()
            }

            /// The performer rule the mode keeps, if any.
            #[must_use]
            pub fn avoid(&self) -> Option<&AvoidParams> {
                match self {
                    Mode::Random => None,
                    Mode::External(a) => a.as_ref(),
                    $(Mode::$variant(p) => Params::keeps_clear(p),)*
                }
            }
        }
    };
}

modes! {
    /// Random among the candidates that keep clear of the performer.
    Avoid(AvoidParams) = "avoid",
        "random among the candidates that keep min_distance from the performer";
    /// Reach the target, looking ahead with branch and bound.
    Seek(SeekParams) = "seek",
        "reach the target (branch and bound lookahead), keeping clear of the performer";
    /// Moves matched to the music's energy, keeping clear of the performer.
    Music(MusicParams) = "music",
        "moves whose energy matches the music's (loudness and onsets), keeping clear";
    /// Moves matched to the performer's qualities, keeping clear of them.
    Mirror(AvoidParams) = "mirror",
        "moves matching the performer's energy, expansion and height, keeping clear";
    /// Moves of the opposite qualities to the performer's, keeping clear of them.
    Contrast(AvoidParams) = "contrast",
        "moves opposite the performer's energy, expansion and height, keeping clear";
    /// Keep within a band of distances from the performer, facing them.
    Partner(PartnerParams) = "partner",
        "keeps within near..far of the performer facing them, closer when they are still";
    /// Answer the performer's phrases with the nearest ones in the database.
    Echo(EchoParams) = "echo",
        "answers the performer's phrase with the nearest one in the database, keeping clear";
    /// Moves of the dance style the performer is recognised dancing.
    Style(StyleParams) = "style",
        "recognises the performer's dance style and prefers moves of it, keeping clear";
}

impl Mode {
    /// The built-in mode `name` with the parameters `given` (the rest at their defaults),
    /// each checked against its [`ParamSpec`].
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] naming the mode and the parameter for an unknown mode,
    /// an unknown parameter, or a value outside its range.
    pub fn from_params(name: &str, given: &[(&str, f64)]) -> Result<Mode, CoreError> {
        let spec = MODES.iter().find(|m| m.name == name).ok_or_else(|| {
            let known: Vec<&str> = MODES.iter().map(|m| m.name).collect();
            CoreError::InvalidArgument(format!(
                "unknown built-in mode '{name}'; built in: {}",
                known.join(", ")
            ))
        })?;
        let mut values: Vec<f64> = spec.params.iter().map(|p| p.default).collect();
        for &(key, value) in given {
            let Some(i) = spec.params.iter().position(|p| p.name == key) else {
                let known: Vec<&str> = spec.params.iter().map(|p| p.name).collect();
                return Err(CoreError::InvalidArgument(format!(
                    "mode '{name}' has no parameter '{key}'; it takes {}",
                    if known.is_empty() {
                        "none".to_string()
                    } else {
                        known.join(", ")
                    }
                )));
            };
            values[i] = check(spec.name, &spec.params[i], value)?;
        }
        let mode = Mode::build(spec.name, &values).ok_or_else(|| {
            CoreError::InvalidArgument(format!("mode '{name}' is listed but not built"))
        })?;
        if let Mode::Partner(p) = mode
            && p.near >= p.far
        {
            return Err(CoreError::InvalidArgument(format!(
                "mode 'partner': near = {} m must be less than far = {} m",
                p.near, p.far
            )));
        }
        Ok(mode)
    }

    /// The external mode, keeping clear with the `avoid` mode's parameters `keep_clear`
    /// (the rest at their defaults, each checked against its [`ParamSpec`]), or not at all.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] naming the parameter, as [`Mode::from_params`].
    pub fn external(keep_clear: Option<&[(&str, f64)]>) -> Result<Mode, CoreError> {
        let Some(given) = keep_clear else {
            return Ok(Mode::External(None));
        };
        let avoid = Mode::from_params("avoid", given).map_err(|e| match e {
            CoreError::InvalidArgument(why) => {
                CoreError::InvalidArgument(why.replacen("mode 'avoid'", "keep_clear", 1))
            }
            other => other,
        })?;
        Ok(Mode::External(avoid.avoid().copied()))
    }
}

fn check(mode: &str, p: &ParamSpec, value: f64) -> Result<f64, CoreError> {
    let unit = if p.unit == "count" {
        String::new()
    } else {
        format!(" {}", p.unit)
    };
    if !value.is_finite() || value < p.min || value > p.max {
        return Err(CoreError::InvalidArgument(format!(
            "mode '{mode}': {} = {}{unit} is outside its range {} to {}{unit}",
            p.name,
            shown(value),
            p.min,
            p.max
        )));
    }
    if p.integer && value.fract() != 0.0 {
        return Err(CoreError::InvalidArgument(format!(
            "mode '{mode}': {} = {value} must be a whole number",
            p.name
        )));
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::float_cmp, reason = "the table's defaults are exact literals")]
    fn defaults_come_from_the_table() {
        let a = AvoidParams::default();
        assert_eq!(
            Mode::from_params("avoid", &[]).unwrap(),
            Mode::Avoid(a),
            "an avoid built with no parameters is the default one"
        );
        assert_eq!(a.min_distance, 1.0);
        assert_eq!(SeekParams::default().max_expansions, 50);
        let s = Mode::from_params("seek", &[("radius", 0.25)]).unwrap();
        let names: Vec<&str> = s.params().iter().map(|p| p.0).collect();
        let table: Vec<&str> = MODES[2].params.iter().map(|p| p.name).collect();
        assert_eq!(names, table);
        assert_eq!(s.params()[0], ("radius", 0.25));
    }

    #[test]
    fn every_mode_of_the_table_is_built_with_its_defaults() {
        // The construction once read a key the table lacked as NaN, and built an unmatched
        // mode as random: now either is an error, and this walks the whole table.
        for spec in MODES {
            let mode = Mode::from_params(spec.name, &[]).unwrap();
            assert_eq!(mode.name(), spec.name);
            let got: Vec<(&str, f64)> = mode.params();
            let want: Vec<(&str, f64)> = spec.params.iter().map(|p| (p.name, p.default)).collect();
            assert_eq!(got, want, "{}", spec.name);
            assert!(got.iter().all(|(_, v)| v.is_finite()), "{}", spec.name);
        }
    }

    #[test]
    fn out_of_range_and_unknown_values_are_refused() {
        for (mode, key, v) in [
            ("avoid", "horizon", 1e300),
            ("avoid", "min_distance", -1.0),
            ("avoid", "steer", -0.1),
            ("partner", "steer", 2.5),
            ("seek", "max_expansions", 2.5),
            ("seek", "lookahead", f64::NAN),
            ("seek", "radius", 0.0),
        ] {
            let e = Mode::from_params(mode, &[(key, v)])
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{e}");
        }
        let e = Mode::from_params("avoid", &[("radius", 1.0)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("min_distance, horizon, stale_after"), "{e}");
        assert!(Mode::from_params("dance", &[]).is_err());
        let e = Mode::from_params("partner", &[("near", 2.0), ("far", 1.5)])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("near = 2 m must be less than far = 1.5 m"),
            "{e}"
        );
    }

    #[test]
    fn the_declared_records_are_the_table() {
        // Written out here, apart from the declarations, so a field dropped or reordered there
        // fails.
        let names = |mode: &str| -> Vec<&str> {
            let spec = MODES.iter().find(|m| m.name == mode).unwrap();
            spec.params.iter().map(|p| p.name).collect()
        };
        let keep = ["min_distance", "horizon", "stale_after", "steer"];
        let with = |own: &[&'static str]| -> Vec<&'static str> {
            own.iter().chain(keep.iter()).copied().collect()
        };
        assert!(names("random").is_empty());
        assert_eq!(names("avoid"), keep);
        assert_eq!(
            names("seek"),
            with(&["radius", "lookahead", "max_expansions"])
        );
        assert_eq!(names("music"), with(&["smoothing"]));
        assert_eq!(names("partner"), with(&["near", "far", "turn"]));
        assert_eq!(names("echo"), with(&["window", "pause"]));
        assert_eq!(names("style"), with(&["window"]));
        let seek = Mode::from_params("seek", &[("max_expansions", 7.0), ("steer", 0.3)]).unwrap();
        let Mode::Seek(p) = seek else {
            panic!("{seek:?}")
        };
        assert_eq!(p.max_expansions, 7);
        assert!((p.avoid.steer - 0.3).abs() < 1e-12);
        assert!((p.radius - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_external_mode_keeps_clear_with_the_avoid_modes_table() {
        assert_eq!(Mode::external(None).unwrap(), Mode::External(None));
        assert!(Mode::External(None).params().is_empty());
        let kept = Mode::external(Some(&[("min_distance", 0.8)])).unwrap();
        let want = AvoidParams {
            min_distance: 0.8,
            ..AvoidParams::default()
        };
        assert_eq!(kept, Mode::External(Some(want)));
        assert_eq!(kept.avoid(), Some(&want));
        assert_eq!(kept.params(), Mode::Avoid(want).params());
        assert_eq!(kept.name(), "external");
        for (key, v, says) in [
            ("steer", 3.0, "keep_clear: steer = 3 m/s is outside"),
            ("radius", 1.0, "keep_clear has no parameter 'radius'"),
        ] {
            let e = Mode::external(Some(&[(key, v)])).unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
    }
}
