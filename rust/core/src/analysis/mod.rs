//! What a take or a live pose says about the dance: capture glitches, count-in claps, foot
//! contacts, the qualities of movement, phrases, styles and gestures.

pub mod claps;
pub mod contacts;
pub mod gesture;
pub mod glitch;
pub mod phrases;
pub mod qualities;
pub mod style;
