//! Duet's pure Rust core: BVH in and out, forward kinematics and the motion primitives that
//! the motion database and (later) the motion graph are built from.
//!
//! # Conventions (stated once, used everywhere)
//!
//! - **Axes**: right-handed, **Y up**, as in BVH files. The stage floor is the XZ plane.
//! - **Units**: a [`Motion`] keeps the units of its file (meters, centimeters, inches);
//!   [`units::guess_units`] decides them from the figure's standing height over the take and
//!   [`Motion::scaled`] converts. The database works in meters.
//! - **Angles**: BVH channels are degrees, kept as `f64` from the parser. Everything computed
//!   from them uses radians.
//! - **Rotation order**: per joint, the order of that joint's rotation channels, applied
//!   **intrinsically in channel order**: channels `Zrotation Xrotation Yrotation` give
//!   `R = Rz(z) * Rx(x) * Ry(y)` acting on column vectors (glam's `EulerRot::ZXY`).
//!   One or two rotation axes are allowed.
//! - **Translation**: position channels **replace** the OFFSET component they name, on any
//!   joint; the translation is applied before the rotation: `M_local = T(t) * R`.
//! - **Hierarchy**: `W_child = W_parent * M_local`; an End Site sits at
//!   `W_parent * offset`. Joints are stored parent-before-child (file order), so FK is one
//!   forward loop.
//! - **Quaternions**: stored **xyzw** (glam's layout, and the numpy layout of the binding),
//!   canonicalised so that `w >= 0` where a sign must be chosen.
//! - **Arrays**: frame-major. Positions are `(frames, joints, 3)`, rotations
//!   `(frames, joints, 4)`, channel values `(frames, channels)` in file order.

pub mod analysis;
pub mod body;
pub mod distance;
pub mod error;
mod gemm;
pub mod graph;
pub mod io;
pub mod sim;
pub mod store;

// The file formats keep their short paths (`duet_core::bvh`, ...).
pub use io::{bvh, graph_file, units, write_atomic};

pub use body::motion::Motion;
pub use body::skeleton::{Axis, Channel, EndSite, Joint, Skeleton};
pub use error::{BvhError, CoreError};
