//! Shared helpers for the core's integration tests.
#![allow(
    dead_code,
    missing_docs,
    reason = "helpers shared by several test binaries, each using some"
)]

/// Row-major 3x3 matrix.
pub type M3 = [[f64; 3]; 3];

pub fn rot(axis: char, deg: f64) -> M3 {
    let (s, c) = deg.to_radians().sin_cos();
    match axis {
        'X' => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        'Y' => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        'Z' => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
        _ => panic!("axis"),
    }
}

pub fn mul(a: &M3, b: &M3) -> M3 {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}

pub fn apply(a: &M3, v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| (0..3).map(|k| a[i][k] * v[k]).sum())
}

pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn assert_close(a: [f64; 3], b: glam::Vec3, tol: f64, what: &str) {
    let d = ((a[0] - f64::from(b.x)).powi(2)
        + (a[1] - f64::from(b.y)).powi(2)
        + (a[2] - f64::from(b.z)).powi(2))
    .sqrt();
    assert!(d < tol, "{what}: expected {a:?}, got {b:?} (distance {d})");
}
