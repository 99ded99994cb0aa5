//! The tuning constants more than one part of the simulation reads (each file keeps its own
//! private ones): one owner, so no mode borrows another's.

/// Seconds a walk looks ahead for the stage (the random walk's lookahead, the least horizon of
/// every avoiding mode's, and how far ahead an ensemble's neighbours are looked for).
pub const STAGE_HORIZON: f64 = 6.0;
/// Seconds of walk within which playing an edge again counts as a repeat.
pub const RECENT: f64 = 8.0;
/// Clearance, in minimum distances, beyond which the avoid lookahead stops telling walks apart
/// (and from which the slide and the ensemble start to sense another body).
pub const SAFE_MARGIN: f64 = 1.5;
/// Seconds the others' slides are extrapolated when they plan against a commitment: about
/// how long a slide lasts before the threat has passed.
pub const SLIDE_AHEAD: f64 = 0.5;
/// How far past the edge the root may ever be, meters: the last resort, should the slide
/// not have stopped it (the path is moved back on the frame it would cross).
pub const STAGE_TOLERANCE: f64 = 0.05;
/// Seconds of the performer's qualities remembered (the ranges `mirror` and `contrast` read
/// them against, and the history plugins are given).
pub const PERFORMER_MEMORY: f64 = 60.0;
/// Seconds between the performer's qualities remembered.
pub const PERFORMER_HISTORY_STEP: f64 = 0.1;
/// Seconds of the performer's landmarks kept: the longest window, its pause and a margin.
pub const PHRASE_MEMORY: f64 = 25.0;
