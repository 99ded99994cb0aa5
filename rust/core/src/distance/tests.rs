//! The distance against its definition and the all-pairs pass against the direct one.

use super::*;

fn wave(frames: usize, points: usize, phase: f32, shift: Vec3, yaw: f32) -> Vec<Vec3> {
    let rot = glam::Quat::from_rotation_y(yaw);
    (0..frames)
        .flat_map(|f| {
            (0..points).map(move |m| {
                let t = f as f32 * 0.05 + phase;
                let p = Vec3::new(
                    (t + m as f32).sin() * 0.3 + t * 0.2,
                    1.0 + (t * 1.3 + m as f32 * 0.7).cos() * 0.4,
                    (t * 0.7 - m as f32).cos() * 0.3,
                );
                rot * p + shift
            })
        })
        .collect()
}

#[test]
fn matrix_matches_direct_evaluation() {
    let p = 5;
    let w: Vec<f64> = (0..p).map(|m| 0.5 + m as f64 * 0.3).collect();
    let a = wave(70, p, 0.0, Vec3::new(3.0, 0.0, -2.0), 0.4);
    let b = wave(90, p, 1.0, Vec3::new(-1.0, 0.0, 4.0), -1.1);
    let k = 7;
    let (nr, nc, m) = distance_matrix(&a, &b, p, &w, k, &Progress::default()).unwrap();
    assert_eq!((nr, nc), (64, 84));
    // B is A rotated, moved and delayed by 20 frames, so D vanishes on one diagonal: the
    // absolute part of the tolerance is relative to the matrix's typical value.
    let scale = m.iter().sum::<f64>() / m.len() as f64;
    let mut zeros = 0;
    for i in 0..nr {
        for c in 0..nc {
            let want = frame_distance(&a, i, &b, c + k - 1, p, &w, k)
                .unwrap()
                .distance;
            let got = m[i * nc + c];
            zeros += usize::from(want < 1e-9 * scale);
            assert!(
                (got - want).abs() <= 1e-4 * want + 1e-7 * scale,
                "({i}, {c}): {got} vs {want}"
            );
        }
    }
    assert!(
        zeros > 20,
        "the delayed copy should match on a diagonal ({zeros})"
    );
}

#[test]
fn minima_are_local_minima_of_the_matrix() {
    let p = 4;
    let w = vec![1.0; p];
    let a = wave(150, p, 0.0, Vec3::ZERO, 0.0);
    let k = 5;
    let band = 6;
    let found = transition_candidates(&[&a], p, &w, k, band, &Progress::default()).unwrap();
    let (nr, nc, m) = distance_matrix(&a, &a, p, &w, k, &Progress::default()).unwrap();
    let at = |i: isize, c: isize| -> f64 {
        if i < 0 || c < 0 || i >= nr as isize || c >= nc as isize {
            f64::INFINITY
        } else {
            m[i as usize * nc + c as usize]
        }
    };
    let mut want = Vec::new();
    for i in 0..nr as isize {
        for c in 0..nc as isize {
            let j = c + k as isize - 1;
            if (j - (i + k as isize - 1)).abs() < band as isize {
                continue;
            }
            let v = at(i, c);
            let ok = [(-1, -1), (-1, 0), (0, -1)]
                .iter()
                .all(|(di, dc)| v < at(i + di, c + dc))
                && [(-1, 1), (0, 1), (1, -1), (1, 0), (1, 1)]
                    .iter()
                    .all(|(di, dc)| v <= at(i + di, c + dc));
            if ok {
                want.push((i as u32, j as u32));
            }
        }
    }
    let got: Vec<_> = found.minima.iter().map(|m| (m.from, m.to)).collect();
    assert!(!want.is_empty());
    assert_eq!(got, want);
}

#[test]
fn recovers_a_known_alignment() {
    let p = 6;
    let w = vec![1.0; p];
    let a = wave(40, p, 0.3, Vec3::ZERO, 0.0);
    let (theta, x0, z0) = (0.9f64, 1.5f64, -0.7f64);
    // b = T^-1(a): then T(b) = a exactly, D = 0.
    let b: Vec<Vec3> = a
        .iter()
        .map(|q| {
            let (x, z) = (f64::from(q.x) - x0, f64::from(q.z) - z0);
            let (s, c) = theta.sin_cos();
            Vec3::new((x * c - z * s) as f32, q.y, (x * s + z * c) as f32)
        })
        .collect();
    let al = frame_distance(&a, 10, &b, 19, p, &w, 10).unwrap();
    assert!(al.distance < 1e-8, "{al:?}");
    assert!((al.floor.theta - theta).abs() < 1e-5, "{al:?}");
    assert!(
        (al.floor.x0 - x0).abs() < 1e-5 && (al.floor.z0 - z0).abs() < 1e-5,
        "{al:?}"
    );
}

#[test]
fn histogram_quantiles() {
    let mut h = Histogram::default();
    for v in 1..=1000u16 {
        h.add(f32::from(v));
    }
    let q = h.quantile(0.5).unwrap();
    assert!((q - 500.0).abs() < 20.0, "{q}");
    assert!(h.quantile(0.0).unwrap() <= 1.1);
}

/// Three clips of different lengths, so blocks cross clip boundaries at odd places.
fn three_clips(p: usize) -> Vec<Vec<Vec3>> {
    vec![
        wave(130, p, 0.0, Vec3::new(1.0, 0.0, 2.0), 0.3),
        wave(77, p, 2.0, Vec3::new(-3.0, 0.0, 0.5), -0.8),
        wave(151, p, 4.5, Vec3::new(0.2, 0.0, -1.0), 1.9),
    ]
}

fn same_candidates(a: &Candidates, b: &Candidates) {
    assert_eq!(a.minima.len(), b.minima.len());
    for (x, y) in a.minima.iter().zip(&b.minima) {
        assert_eq!((x.from, x.to), (y.from, y.to));
        assert_eq!(x.distance.to_bits(), y.distance.to_bits(), "{x:?} vs {y:?}");
    }
    assert_eq!(a.pairs, b.pairs);
    assert_eq!(a.histogram.samples, b.histogram.samples);
    for q in [0.001, 0.01, 0.1, 0.5, 0.9] {
        assert_eq!(a.histogram.quantile(q), b.histogram.quantile(q));
    }
}

#[test]
fn any_tiling_of_the_matrix_finds_the_same_candidates_bit_for_bit() {
    let p = 5;
    let w: Vec<f64> = (0..p).map(|m| 0.4 + m as f64 * 0.25).collect();
    let clips = three_clips(p);
    let views: Vec<&[Vec3]> = clips.iter().map(Vec::as_slice).collect();
    let (k, band) = (6, 6);
    let whole = transition_candidates(&views, p, &w, k, band, &Progress::default()).unwrap();
    assert!(whole.minima.len() > 50, "{}", whole.minima.len());
    let search = PairSearch::new(&views, p, &w, k, band).unwrap();
    let n = search.frames();
    // Cuts inside clips and on their boundaries, rows and columns cut differently.
    for (row_cuts, col_cuts) in [
        (vec![0, n], vec![0, 1, 2, 3, n]),
        (vec![0, 41, 130, 131, 250, n], vec![0, 100, 207, n]),
        (vec![0, 7, 8, 9, n], vec![0, 64, 65, 300, n]),
    ] {
        let mut merged = Candidates::default();
        for r in row_cuts.windows(2) {
            for c in col_cuts.windows(2) {
                let part = search
                    .candidates(r[0]..r[1], c[0]..c[1], &Progress::default())
                    .unwrap();
                // The refinement's search without the histogram finds the same minima.
                let none = Progress::default();
                let bare = search.strip_minima(r[0]..r[1], c[0]..c[1], &none).unwrap();
                let full = search
                    .strip_candidates(r[0]..r[1], c[0]..c[1], &none)
                    .unwrap();
                assert_eq!(bare, full.minima.to_vec());
                merged.merge(&part);
            }
        }
        same_candidates(&whole, &merged.mirrored(k));
    }
    // The strips' widths follow the thread count: one thread cuts the columns otherwise.
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let alone = one
        .install(|| transition_candidates(&views, p, &w, k, band, &Progress::default()).unwrap());
    same_candidates(&whole, &alone);
}

#[test]
fn a_pair_does_not_depend_on_the_other_clips() {
    // Adding a clip (far away on the floor, at another height) changes no existing pair.
    let p = 4;
    let w = vec![1.0; p];
    let clips = three_clips(p);
    let far = wave(90, p, 1.0, Vec3::new(40.0, 3.0, -25.0), 0.1);
    let before: Vec<&[Vec3]> = clips[..2].iter().map(Vec::as_slice).collect();
    let mut after = before.clone();
    after.push(&far);
    let a = transition_candidates(&before, p, &w, 5, 5, &Progress::default()).unwrap();
    let s = PairSearch::new(&after, p, &w, 5, 5).unwrap();
    let old = 0..clips[0].len() / p + clips[1].len() / p;
    let b = s
        .candidates(old.clone(), old, &Progress::default())
        .unwrap();
    same_candidates(&a, &b.mirrored(5));
}

#[test]
fn positions_beyond_the_fixed_point_range_are_refused() {
    let p = 3;
    let huge = wave(40, p, 0.0, Vec3::ZERO, 0.0)
        .into_iter()
        .map(|v| v * 1.0e5)
        .collect::<Vec<_>>();
    let err = PairSearch::new(&[&huge], p, &[1.0; 3], 5, 5).err().unwrap();
    assert!(err.to_string().contains("meters"), "{err}");
}

/// Every row of a block, as the search sees it.
struct Collect(Vec<(usize, usize, Vec<f32>)>);

impl super::pass::RowSink<f32> for Collect {
    fn row(&mut self, i: usize, c_lo: usize, d: &mut Vec<f32>, _band: std::ops::Range<usize>) {
        self.0.push((i, c_lo, d.clone()));
    }
    fn finish(&mut self, _c_lo: usize) {}
}

#[test]
fn the_matrix_is_exactly_symmetric_and_the_halves_give_every_minimum() {
    // D(A_i, B_j) = D(A_{j-k+1}, B_{i+k-1}) bit for bit, the ground for searching half.
    let p = 6;
    let w: Vec<f64> = (0..p).map(|m| 0.3 + m as f64 * 0.4).collect();
    let clips = three_clips(p);
    let views: Vec<&[Vec3]> = clips.iter().map(Vec::as_slice).collect();
    let k = 7;
    let prep = super::pass::Prepared::new(&views, p, &w, k).unwrap();
    let n = prep.frames;
    let mut sink = Collect(Vec::new());
    super::pass::strip::<f32, _>(
        &prep,
        &prep,
        0,
        true,
        0..n,
        0..n,
        &mut sink,
        &Progress::default(),
    )
    .unwrap();
    let mut d = vec![f32::NAN; n * n];
    for (i, c_lo, row) in &sink.0 {
        for (h, v) in row[1..row.len() - 1].iter().enumerate() {
            d[i * n + c_lo + h] = *v;
        }
    }
    let mut finite = 0;
    for i in 0..=n - k {
        for j in k - 1..n {
            let (a, b) = (d[i * n + j], d[(j + 1 - k) * n + i + k - 1]);
            assert_eq!(a.to_bits(), b.to_bits(), "({i}, {j}): {a} vs {b}");
            finite += usize::from(a.is_finite());
        }
    }
    assert!(finite > 50_000, "{finite}");
}
