//! The built-in modes and their parameters: names, units, defaults, valid ranges, meaning.
//!
//! This table is the one owner of every built-in parameter: the simulation's defaults are
//! read from it, [`Mode::from_params`] validates against it, and the binding hands it to
//! Python (the registry, the command line and the docs list it, none repeats it). Every range
//! is bounded so that a decision's cost is bounded whatever the parameters.

use crate::error::{CoreError, shown};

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
    default: crate::echo::DEFAULT_WINDOW,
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
    default: crate::style::DEFAULT_WINDOW,
    min: 1.0,
    max: 30.0,
    integer: false,
    doc: "seconds of the performer's movement their style is read from",
};

/// Every built-in mode, in the order the registry lists them.
pub const MODES: &[ModeSpec] = &[
    ModeSpec {
        name: "random",
        doc: "a seeded random walk that stays on stage when it can",
        params: &[],
    },
    ModeSpec {
        name: "avoid",
        doc: "random among the candidates that keep min_distance from the performer",
        params: &[MIN_DISTANCE, HORIZON, STALE_AFTER, STEER],
    },
    ModeSpec {
        name: "seek",
        doc: "reach the target (branch and bound lookahead), keeping clear of the performer",
        params: &[
            RADIUS,
            LOOKAHEAD,
            MAX_EXPANSIONS,
            MIN_DISTANCE,
            HORIZON,
            STALE_AFTER,
            STEER,
        ],
    },
    ModeSpec {
        name: "music",
        doc: "moves whose energy matches the music's (loudness and onsets), keeping clear",
        params: &[SMOOTHING, MIN_DISTANCE, HORIZON, STALE_AFTER, STEER],
    },
    ModeSpec {
        name: "mirror",
        doc: "moves matching the performer's energy, expansion and height, keeping clear",
        params: &[MIN_DISTANCE, HORIZON, STALE_AFTER, STEER],
    },
    ModeSpec {
        name: "contrast",
        doc: "moves opposite the performer's energy, expansion and height, keeping clear",
        params: &[MIN_DISTANCE, HORIZON, STALE_AFTER, STEER],
    },
    ModeSpec {
        name: "partner",
        doc: "keeps within near..far of the performer facing them, closer when they are still",
        params: &[NEAR, FAR, TURN, MIN_DISTANCE, HORIZON, STALE_AFTER, STEER],
    },
    ModeSpec {
        name: "echo",
        doc: "answers the performer's phrase with the nearest one in the database, keeping clear",
        params: &[WINDOW, PAUSE, MIN_DISTANCE, HORIZON, STALE_AFTER, STEER],
    },
    ModeSpec {
        name: "style",
        doc: "recognises the performer's dance style and prefers moves of it, keeping clear",
        params: &[STYLE_WINDOW, MIN_DISTANCE, HORIZON, STALE_AFTER, STEER],
    },
];

/// Parameters of the `avoid` rule, also used by `seek` to keep clear of the performer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AvoidParams {
    /// Closest the dancer may come to the performer, meters.
    pub min_distance: f64,
    /// Seconds ahead the performer's position is extrapolated from its velocity, at most.
    pub horizon: f64,
    /// A measurement older than this (seconds) makes the performer stale: the dancer then
    /// avoids the last known position, standing still, and says so in its decisions.
    pub stale_after: f64,
    /// Fastest the path slides out of another body's way, m/s (see `steer.rs`).
    pub steer: f64,
}

impl Default for AvoidParams {
    fn default() -> Self {
        AvoidParams {
            min_distance: MIN_DISTANCE.default,
            horizon: HORIZON.default,
            stale_after: STALE_AFTER.default,
            steer: STEER.default,
        }
    }
}

/// Parameters of `seek`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeekParams {
    /// Distance from the target that counts as arrived, meters.
    pub radius: f64,
    /// Seconds of motion the search looks ahead.
    pub lookahead: f64,
    /// Partial paths the branch and bound may expand per decision (bounds its cost).
    pub max_expansions: usize,
    /// Keeping clear of the performer while seeking.
    pub avoid: AvoidParams,
}

impl Default for SeekParams {
    fn default() -> Self {
        SeekParams {
            radius: RADIUS.default,
            lookahead: LOOKAHEAD.default,
            max_expansions: MAX_EXPANSIONS.default as usize,
            avoid: AvoidParams::default(),
        }
    }
}

/// Parameters of `music`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MusicParams {
    /// Seconds over which the music's energy is smoothed.
    pub smoothing: f64,
    /// Keeping clear of the performer.
    pub avoid: AvoidParams,
}

impl Default for MusicParams {
    fn default() -> Self {
        MusicParams {
            smoothing: SMOOTHING.default,
            avoid: AvoidParams::default(),
        }
    }
}

/// Parameters of `partner`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartnerParams {
    /// The band's inner edge, meters from the performer.
    pub near: f64,
    /// The band's outer edge, meters.
    pub far: f64,
    /// Degrees a second the body turns about its root toward facing the performer.
    pub turn: f64,
    /// The performer rule (never closer than `min_distance`).
    pub avoid: AvoidParams,
}

impl Default for PartnerParams {
    fn default() -> Self {
        PartnerParams {
            near: NEAR.default,
            far: FAR.default,
            turn: TURN.default,
            avoid: AvoidParams::default(),
        }
    }
}

/// Parameters of `echo`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EchoParams {
    /// Seconds of the performer's phrase matched.
    pub window: f64,
    /// Seconds of stillness that end a phrase.
    pub pause: f64,
    /// Keeping clear of the performer.
    pub avoid: AvoidParams,
}

impl Default for EchoParams {
    fn default() -> Self {
        EchoParams {
            window: WINDOW.default,
            pause: PAUSE.default,
            avoid: AvoidParams::default(),
        }
    }
}

/// Parameters of `style`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StyleParams {
    /// Seconds of the performer's movement their style is read from.
    pub window: f64,
    /// Keeping clear of the performer.
    pub avoid: AvoidParams,
}

impl Default for StyleParams {
    fn default() -> Self {
        StyleParams {
            window: STYLE_WINDOW.default,
            avoid: AvoidParams::default(),
        }
    }
}

/// The active behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// A seeded random walk that stays on the stage when it can.
    Random,
    /// Random among the candidates that keep clear of the performer.
    Avoid(AvoidParams),
    /// Reach the target, looking ahead with branch and bound.
    Seek(SeekParams),
    /// Moves matched to the music's energy, keeping clear of the performer.
    Music(MusicParams),
    /// Moves matched to the performer's qualities, keeping clear of them.
    Mirror(AvoidParams),
    /// Moves of the opposite qualities to the performer's, keeping clear of them.
    Contrast(AvoidParams),
    /// Keep within a band of distances from the performer, facing them.
    Partner(PartnerParams),
    /// Answer the performer's phrases with the nearest ones in the database.
    Echo(EchoParams),
    /// Moves of the dance style the performer is recognised dancing.
    Style(StyleParams),
    /// The caller decides (a Python plugin): `step` stops at decision points. With avoid
    /// parameters the path slides out of other bodies' way as the built-in modes' does
    /// (`steer.rs`); the decisions stay the caller's.
    External(Option<AvoidParams>),
}

impl Mode {
    /// The mode's name as the registry knows it.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Random => "random",
            Mode::Avoid(_) => "avoid",
            Mode::Seek(_) => "seek",
            Mode::Music(_) => "music",
            Mode::Mirror(_) => "mirror",
            Mode::Contrast(_) => "contrast",
            Mode::Partner(_) => "partner",
            Mode::Echo(_) => "echo",
            Mode::Style(_) => "style",
            Mode::External(_) => "external",
        }
    }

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
        // A key the construction reads that the table lacks is the core's own mistake: an
        // error naming it, never a NaN parameter.
        let get = |key: &str| -> Result<f64, CoreError> {
            spec.params
                .iter()
                .position(|p| p.name == key)
                .map(|i| values[i])
                .ok_or_else(|| {
                    CoreError::InvalidArgument(format!(
                        "mode '{name}': its table has no parameter '{key}'"
                    ))
                })
        };
        let avoid = || -> Result<AvoidParams, CoreError> {
            Ok(AvoidParams {
                min_distance: get("min_distance")?,
                horizon: get("horizon")?,
                stale_after: get("stale_after")?,
                steer: get("steer")?,
            })
        };
        Ok(match spec.name {
            "avoid" => Mode::Avoid(avoid()?),
            "seek" => Mode::Seek(SeekParams {
                radius: get("radius")?,
                lookahead: get("lookahead")?,
                max_expansions: get("max_expansions")? as usize,
                avoid: avoid()?,
            }),
            "music" => Mode::Music(MusicParams {
                smoothing: get("smoothing")?,
                avoid: avoid()?,
            }),
            "mirror" => Mode::Mirror(avoid()?),
            "contrast" => Mode::Contrast(avoid()?),
            "partner" => {
                let (near, far) = (get("near")?, get("far")?);
                if near >= far {
                    return Err(CoreError::InvalidArgument(format!(
                        "mode 'partner': near = {near} m must be less than far = {far} m"
                    )));
                }
                Mode::Partner(PartnerParams {
                    near,
                    far,
                    turn: get("turn")?,
                    avoid: avoid()?,
                })
            }
            "echo" => Mode::Echo(EchoParams {
                window: get("window")?,
                pause: get("pause")?,
                avoid: avoid()?,
            }),
            "style" => Mode::Style(StyleParams {
                window: get("window")?,
                avoid: avoid()?,
            }),
            "random" => Mode::Random,
            other => {
                return Err(CoreError::InvalidArgument(format!(
                    "mode '{other}' is in the table but not built (a core bug)"
                )));
            }
        })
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
        match avoid {
            Mode::Avoid(a) => Ok(Mode::External(Some(a))),
            other => Err(CoreError::InvalidArgument(format!(
                "the avoid mode's table made a '{}' mode",
                other.name()
            ))),
        }
    }

    /// Every parameter of the mode with its value, in the table's order.
    #[must_use]
    pub fn params(&self) -> Vec<(&'static str, f64)> {
        let avoid = |a: &AvoidParams| {
            [
                ("min_distance", a.min_distance),
                ("horizon", a.horizon),
                ("stale_after", a.stale_after),
                ("steer", a.steer),
            ]
        };
        match self {
            Mode::Random | Mode::External(None) => Vec::new(),
            Mode::Avoid(a) | Mode::Mirror(a) | Mode::Contrast(a) | Mode::External(Some(a)) => {
                avoid(a).to_vec()
            }
            Mode::Seek(s) => {
                let mut v = vec![
                    ("radius", s.radius),
                    ("lookahead", s.lookahead),
                    ("max_expansions", s.max_expansions as f64),
                ];
                v.extend(avoid(&s.avoid));
                v
            }
            Mode::Music(m) => {
                let mut v = vec![("smoothing", m.smoothing)];
                v.extend(avoid(&m.avoid));
                v
            }
            Mode::Partner(p) => {
                let mut v = vec![("near", p.near), ("far", p.far), ("turn", p.turn)];
                v.extend(avoid(&p.avoid));
                v
            }
            Mode::Echo(e) => {
                let mut v = vec![("window", e.window), ("pause", e.pause)];
                v.extend(avoid(&e.avoid));
                v
            }
            Mode::Style(s) => {
                let mut v = vec![("window", s.window)];
                v.extend(avoid(&s.avoid));
                v
            }
        }
    }

    /// The performer rule the mode keeps, if any.
    #[must_use]
    pub fn avoid(&self) -> Option<&AvoidParams> {
        match self {
            Mode::Seek(s) => Some(&s.avoid),
            Mode::Music(m) => Some(&m.avoid),
            Mode::Partner(p) => Some(&p.avoid),
            Mode::Echo(e) => Some(&e.avoid),
            Mode::Style(s) => Some(&s.avoid),
            Mode::Avoid(a) | Mode::Mirror(a) | Mode::Contrast(a) => Some(a),
            Mode::External(a) => a.as_ref(),
            Mode::Random => None,
        }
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
