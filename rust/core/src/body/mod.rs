//! The body: skeletons and their channel layouts, motion data, rotations, forward kinematics
//! and the rules that read what a joint is from its name.

pub mod fk;
pub mod floor;
pub mod joints;
pub mod motion;
pub mod rotation;
pub mod skeleton;
