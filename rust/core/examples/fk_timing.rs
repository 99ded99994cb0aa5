//! Times parse and FK on one BVH file: `cargo run --release --example fk_timing -- FILE`.
#![allow(
    missing_docs,
    clippy::print_stdout,
    reason = "a timing example: it prints its figures"
)]

use std::time::Instant;

fn main() {
    let path = std::env::args().nth(1).expect("usage: fk_timing FILE.bvh");
    let bytes = std::fs::read(&path).expect("readable file");
    let best = |f: &mut dyn FnMut()| {
        (0..20)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let m = duet_core::bvh::parse(&bytes, &path).expect("valid BVH");
    let joints = m.num_frames() * m.skeleton.num_joints();
    let parse = best(&mut || {
        std::hint::black_box(duet_core::bvh::parse_with(&bytes, &path, false).unwrap());
    });
    let rot = best(&mut || {
        std::hint::black_box(m.local_rotations());
    });
    let fk = best(&mut || {
        std::hint::black_box(duet_core::body::fk::forward_kinematics(&m, false));
    });
    let j = joints as f64;
    println!(
        "parse (1 thread) {:.2} ms = {:.0} MB/s; euler->quat {:.1} ns/joint; fk from channels {:.1} ns/joint ({:.1} M/s)",
        parse * 1e3,
        bytes.len() as f64 / parse / 1e6,
        rot / j * 1e9,
        fk / j * 1e9,
        j / fk / 1e6
    );
}
