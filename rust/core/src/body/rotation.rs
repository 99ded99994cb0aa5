//! Euler channels <-> quaternions, per joint, in that joint's channel order.
//!
//! A joint with rotation channels `c1 c2 c3` has `R = R_c1 * R_c2 * R_c3` (intrinsic, channel
//! order). Angles here are degrees, as in BVH channels.

use glam::{DQuat, Quat};

use crate::body::skeleton::Axis;

/// 1.5 * 2^52: adding and subtracting it rounds an `f64` below 2^51 to the nearest integer,
/// which then sits in the low mantissa bits (branch-free, vectorisable).
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// `(sin x, cos x)` in `f64`, branch-free so that loops over it vectorise.
///
/// About 1e-15 absolute error near zero, growing to about 1e-12 at `|x| = 2500` (rounding in
/// the reduction): far below the `f32` the FK stores. Hand-rolled because libm's separate
/// `sin` and `cos` dominated FK from Euler channels.
#[inline]
#[must_use]
pub fn sin_cos(x: f64) -> (f64, f64) {
    use std::f64::consts::FRAC_2_PI;
    // pi/2 split in two parts, so the reduction loses little for the angles of real files.
    const PIO2_HI: f64 = std::f64::consts::FRAC_PI_2;
    const PIO2_LO: f64 = 6.123_233_995_736_766e-17;
    let shifted = x * FRAC_2_PI + ROUND_MAGIC;
    let quadrant = shifted.to_bits();
    let k = shifted - ROUND_MAGIC;
    let r = (x - k * PIO2_HI) - k * PIO2_LO;
    let r2 = r * r;
    // Taylor series on [-pi/4, pi/4]: truncation error below 1e-15.
    let sp = r
        * (1.0
            + r2 * (-1.0 / 6.0
                + r2 * (1.0 / 120.0
                    + r2 * (-1.0 / 5040.0
                        + r2 * (1.0 / 362_880.0
                            + r2 * (-1.0 / 39_916_800.0 + r2 / 6_227_020_800.0))))));
    let cp = 1.0
        + r2 * (-0.5
            + r2 * (1.0 / 24.0
                + r2 * (-1.0 / 720.0
                    + r2 * (1.0 / 40_320.0
                        + r2 * (-1.0 / 3_628_800.0
                            + r2 * (1.0 / 479_001_600.0 - r2 / 87_178_291_200.0))))));
    // Quadrant q: swap sin and cos when q is odd; negate sin when q & 2; cos when (q + 1) & 2.
    let swap = 0u64.wrapping_sub(quadrant & 1);
    let (sb, cb) = (sp.to_bits(), cp.to_bits());
    let s = (sb & !swap) | (cb & swap);
    let c = (cb & !swap) | (sb & swap);
    let s = s ^ ((quadrant & 2) << 62);
    let c = c ^ ((quadrant.wrapping_add(1) & 2) << 62);
    (f64::from_bits(s), f64::from_bits(c))
}

/// Sines and cosines of half of each angle in `degrees` (the quaternion half-angles), in a
/// loop the compiler vectorises.
pub fn half_angle_sin_cos(degrees: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    const HALF_RAD: f64 = std::f64::consts::PI / 360.0;
    for ((d, s), c) in degrees.iter().zip(sin.iter_mut()).zip(cos.iter_mut()) {
        (*s, *c) = sin_cos(d * HALF_RAD);
    }
}

/// The rotation of `axes` (channel order) from precomputed half-angle sines and cosines
/// (`sin[idx[k]]`, `cos[idx[k]]` for axis `k`).
#[inline]
#[must_use]
pub fn quat_from_half_sin_cos(axes: &[Axis], idx: &[usize], sin: &[f64], cos: &[f64]) -> Quat {
    let mut q = Quat::IDENTITY;
    for (&axis, &i) in axes.iter().zip(idx) {
        let (s, c) = (sin[i] as f32, cos[i] as f32);
        q *= match axis {
            Axis::X => Quat::from_xyzw(s, 0.0, 0.0, c),
            Axis::Y => Quat::from_xyzw(0.0, s, 0.0, c),
            Axis::Z => Quat::from_xyzw(0.0, 0.0, s, c),
        };
    }
    q
}

#[inline]
fn axis_quat_f64(axis: Axis, radians: f64) -> DQuat {
    let (s, c) = (radians * 0.5).sin_cos();
    match axis {
        Axis::X => DQuat::from_xyzw(s, 0.0, 0.0, c),
        Axis::Y => DQuat::from_xyzw(0.0, s, 0.0, c),
        Axis::Z => DQuat::from_xyzw(0.0, 0.0, s, c),
    }
}

/// The rotation of `axes` (channel order) by `degrees`, in `f64`.
#[must_use]
pub fn dquat_from_channels(axes: &[Axis], degrees: &[f64]) -> DQuat {
    let mut q = DQuat::IDENTITY;
    for (&axis, &deg) in axes.iter().zip(degrees) {
        q *= axis_quat_f64(axis, deg.to_radians());
    }
    q
}

/// `v + 360 k` closest to `reference`.
#[must_use]
pub fn unwrap_degrees(v: f64, reference: f64) -> f64 {
    v + 360.0 * ((reference - v) / 360.0).round()
}

fn euler_rot(a: Axis, b: Axis, c: Axis) -> Option<glam::EulerRot> {
    use glam::EulerRot as E;
    Some(match (a, b, c) {
        (Axis::X, Axis::Y, Axis::Z) => E::XYZ,
        (Axis::X, Axis::Z, Axis::Y) => E::XZY,
        (Axis::Y, Axis::X, Axis::Z) => E::YXZ,
        (Axis::Y, Axis::Z, Axis::X) => E::YZX,
        (Axis::Z, Axis::X, Axis::Y) => E::ZXY,
        (Axis::Z, Axis::Y, Axis::X) => E::ZYX,
        _ => return None,
    })
}

fn third_axis(a: Axis, b: Axis) -> Axis {
    match (a, b) {
        (Axis::X, Axis::Y) | (Axis::Y, Axis::X) => Axis::Z,
        (Axis::X, Axis::Z) | (Axis::Z, Axis::X) => Axis::Y,
        _ => Axis::X,
    }
}

/// Euler angles (degrees, channel order of `axes`) of `q`, choosing among the equivalent
/// solutions the one closest to `reference` (for example the previous frame), so curves stay
/// continuous across frames.
///
/// With one or two axes the rotation is projected onto those axes: exact when `q` is such a
/// rotation, the nearest one of that family otherwise. `out` receives `axes.len()` angles.
pub fn channels_from_dquat(axes: &[Axis], q: DQuat, reference: &[f64], out: &mut [f64]) {
    match axes.len() {
        0 => {}
        1 => {
            let v = match axes[0] {
                Axis::X => q.x,
                Axis::Y => q.y,
                Axis::Z => q.z,
            };
            let ang = (2.0 * v.atan2(q.w)).to_degrees();
            out[0] = unwrap_degrees(ang, reference[0]);
        }
        2 => {
            let c = third_axis(axes[0], axes[1]);
            let mut full = [0.0; 3];
            channels_from_dquat(
                &[axes[0], axes[1], c],
                q,
                &[reference[0], reference[1], 0.0],
                &mut full,
            );
            out[0] = full[0];
            out[1] = full[1];
        }
        _ => {
            let Some(order) = euler_rot(axes[0], axes[1], axes[2]) else {
                // Repeated axes are rejected by the parser; keep the input unchanged if reached.
                out[..3].copy_from_slice(&reference[..3]);
                return;
            };
            let (a, b, c) = q.to_euler(order);
            let s1 = [a.to_degrees(), b.to_degrees(), c.to_degrees()];
            // The other Tait-Bryan solution: (a + 180, 180 - b, c + 180).
            let s2 = [s1[0] + 180.0, 180.0 - s1[1], s1[2] + 180.0];
            let mut best = [0.0; 3];
            let mut best_cost = f64::INFINITY;
            for s in [s1, s2] {
                let u = [
                    unwrap_degrees(s[0], reference[0]),
                    unwrap_degrees(s[1], reference[1]),
                    unwrap_degrees(s[2], reference[2]),
                ];
                let cost: f64 = (0..3).map(|k| (u[k] - reference[k]).abs()).sum();
                if cost < best_cost {
                    best_cost = cost;
                    best = u;
                }
            }
            out[..3].copy_from_slice(&best);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ORDERS: [[Axis; 3]; 6] = [
        [Axis::X, Axis::Y, Axis::Z],
        [Axis::X, Axis::Z, Axis::Y],
        [Axis::Y, Axis::X, Axis::Z],
        [Axis::Y, Axis::Z, Axis::X],
        [Axis::Z, Axis::X, Axis::Y],
        [Axis::Z, Axis::Y, Axis::X],
    ];

    fn close(a: DQuat, b: DQuat) -> bool {
        a.dot(b).abs() > 1.0 - 1e-12
    }

    #[test]
    fn glam_from_euler_is_intrinsic_product_in_channel_order() {
        let ang = [31.0_f64, -47.0, 113.0];
        for order in ORDERS {
            let er = euler_rot(order[0], order[1], order[2]).unwrap();
            let g = DQuat::from_euler(
                er,
                ang[0].to_radians(),
                ang[1].to_radians(),
                ang[2].to_radians(),
            );
            let p = dquat_from_channels(&order, &ang);
            assert!(close(g, p), "{order:?}");
        }
    }

    #[test]
    fn euler_roundtrip_all_orders_and_both_branches() {
        let samples = [
            [10.0, 20.0, 30.0],
            [-170.0, 80.0, 5.0],
            [400.0, -100.0, 200.0],
            [0.0, 89.9, 0.0],
        ];
        for order in ORDERS {
            for ang in samples {
                let q = dquat_from_channels(&order, &ang);
                let mut out = [0.0; 3];
                channels_from_dquat(&order, q, &ang, &mut out);
                assert!(
                    close(dquat_from_channels(&order, &out), q),
                    "{order:?} {ang:?}"
                );
                // Angles in the middle range come back as they were.
                if ang[1].abs() < 90.0 {
                    for k in 0..3 {
                        assert!(
                            (out[k] - ang[k]).abs() < 1e-7,
                            "{order:?} {ang:?} -> {out:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn one_and_two_axis_roundtrip() {
        let q = dquat_from_channels(&[Axis::Y], &[725.0]);
        let mut out = [0.0];
        channels_from_dquat(&[Axis::Y], q, &[700.0], &mut out);
        assert!((out[0] - 725.0).abs() < 1e-9);
        let axes = [Axis::X, Axis::Z];
        let q = dquat_from_channels(&axes, &[33.0, -12.0]);
        let mut out2 = [0.0; 2];
        channels_from_dquat(&axes, q, &[30.0, -10.0], &mut out2);
        assert!(
            (out2[0] - 33.0).abs() < 1e-9 && (out2[1] + 12.0).abs() < 1e-9,
            "{out2:?}"
        );
    }

    #[test]
    fn sin_cos_matches_libm() {
        let mut worst: f64 = 0.0;
        for i in -200_000..=200_000 {
            let x = f64::from(i) * 0.012_345_678_9;
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        for x in [
            0.0,
            std::f64::consts::FRAC_PI_4,
            std::f64::consts::PI,
            -1e5,
            31_415.926,
        ] {
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < 1e-11, "worst error {worst}");
    }

    #[test]
    fn f32_and_f64_agree_for_large_angles() {
        let axes = [Axis::Z, Axis::X, Axis::Y];
        let ang = [7200.5, -3600.25, 1080.125];
        let (mut sin, mut cos) = ([0.0; 3], [0.0; 3]);
        half_angle_sin_cos(&ang, &mut sin, &mut cos);
        let a = quat_from_half_sin_cos(&axes, &[0, 1, 2], &sin, &cos).as_dquat();
        let b = dquat_from_channels(&axes, &ang);
        assert!(a.dot(b).abs() > 1.0 - 1e-6);
    }
}
