//! The one floor placement: a turn about +Y and a move on the floor. An edge's alignment, a
//! walk's start, the stage transform and Python's `Placement(x, z, heading)` are all one.

use glam::{DVec3, Quat};

/// A rigid motion of the floor: rotation `theta` about +Y, then translation `(x0, z0)`;
/// `T(x, y, z) = (x cosθ + z sinθ + x0, y, −x sinθ + z cosθ + z0)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Floor {
    /// Rotation about +Y, radians.
    pub theta: f64,
    /// Translation along x.
    pub x0: f64,
    /// Translation along z.
    pub z0: f64,
}

impl Floor {
    /// The identity.
    pub const IDENTITY: Floor = Floor {
        theta: 0.0,
        x0: 0.0,
        z0: 0.0,
    };

    /// The rotation by `theta` about the floor point `(x, z)` (which it leaves in place).
    #[must_use]
    pub fn about(theta: f64, x: f64, z: f64) -> Floor {
        let (s, c) = theta.sin_cos();
        Floor {
            theta,
            x0: x - (x * c + z * s),
            z0: z - (-x * s + z * c),
        }
    }

    /// Apply to a point.
    #[must_use]
    pub fn apply(&self, p: DVec3) -> DVec3 {
        let (s, c) = self.theta.sin_cos();
        DVec3::new(
            p.x * c + p.z * s + self.x0,
            p.y,
            -p.x * s + p.z * c + self.z0,
        )
    }

    /// The rotation as a quaternion.
    #[must_use]
    pub fn rotation(&self) -> Quat {
        Quat::from_rotation_y(self.theta as f32)
    }

    /// `self ∘ other`: apply `other` first.
    #[must_use]
    pub fn then_after(&self, other: &Floor) -> Floor {
        let t = self.apply(DVec3::new(other.x0, 0.0, other.z0));
        Floor {
            theta: wrap_angle(self.theta + other.theta),
            x0: t.x,
            z0: t.z,
        }
    }
}

/// An angle wrapped to `(-π, π]`.
#[must_use]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let r = a.rem_euclid(TAU);
    if r > PI { r - TAU } else { r }
}
