//! The K-D tree index against a brute-force scan.

use memmo_datasets::{DatasetError, TaskIndex};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn brute(points: &[Vec<f64>], ids: &[u64], scale: &[f64], q: &[f64]) -> Vec<(u64, f64)> {
    let mut d: Vec<(u64, f64)> = points
        .iter()
        .zip(ids)
        .map(|(p, &id)| {
            let s: f64 = p.iter().zip(q).zip(scale).map(|((a, b), s)| (a * s - b * s) * (a * s - b * s)).sum();
            (id, s.sqrt())
        })
        .collect();
    d.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    d
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * (1.0 + b.abs())
}

/// Checks `nearest` and `k_nearest` against the brute force, allowing any tie order.
fn check(index: &TaskIndex, points: &[Vec<f64>], ids: &[u64], scale: &[f64], q: &[f64], ks: &[usize]) {
    let truth = brute(points, ids, scale, q);
    let dist_of = |id: u64| truth.iter().find(|t| t.0 == id).unwrap().1;
    let (id, d) = index.nearest(q).unwrap();
    assert!(close(d, truth[0].1), "nearest distance {d} vs {}", truth[0].1);
    assert!(close(dist_of(id), truth[0].1), "nearest id {id} is not at the minimum distance");
    for &k in ks {
        let got = index.k_nearest(q, k).unwrap();
        let want = &truth[..k.min(truth.len())];
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!(close(g.1, w.1), "k={k}: distance {} vs {}", g.1, w.1);
            assert!(close(dist_of(g.0), g.1), "k={k}: id {} reported at {} but is at {}", g.0, g.1, dist_of(g.0));
        }
        assert!(got.windows(2).all(|w| w[0].1 <= w[1].1), "not sorted");
        let mut uniq: Vec<u64> = got.iter().map(|g| g.0).collect();
        uniq.sort();
        uniq.dedup();
        assert_eq!(uniq.len(), got.len(), "repeated ids");
        // Every id strictly closer than the k-th distance must be present.
        let kth = want.last().unwrap().1;
        for w in want.iter().filter(|w| w.1 < kth && !close(w.1, kth)) {
            assert!(got.iter().any(|g| g.0 == w.0), "k={k}: missing id {}", w.0);
        }
    }
}

#[test]
fn matches_brute_force_in_every_dimension() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for dim in 1..=10 {
        for scaled in [false, true] {
            let n = 1200;
            let points: Vec<Vec<f64>> = (0..n).map(|_| (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect()).collect();
            // Ids not equal to positions, to catch index/id mix-ups.
            let ids: Vec<u64> = (0..n as u64).map(|i| 1000 + 7 * i).collect();
            let scale: Vec<f64> = if scaled { (0..dim).map(|_| rng.random_range(0.1..10.0)).collect() } else { vec![1.0; dim] };
            let index = TaskIndex::build(&points, &ids, &scale).unwrap();
            assert_eq!((index.dim(), index.len()), (dim, n));
            for qi in 0..700 {
                let q: Vec<f64> = if qi % 5 == 0 {
                    points[qi % n].clone() // exact hits
                } else {
                    (0..dim).map(|_| rng.random_range(-1.5..1.5)).collect()
                };
                check(&index, &points, &ids, &scale, &q, if qi % 7 == 0 { &[1, 5, 17] } else { &[3] });
            }
        }
    }
}

#[test]
fn ties_and_duplicates() {
    // Integer grid with every point twice: queries on grid points and half-integers tie a lot.
    let mut points = Vec::new();
    for x in 0..6 {
        for y in 0..6 {
            for z in 0..6 {
                points.push(vec![x as f64, y as f64, z as f64]);
            }
        }
    }
    points.extend(points.clone());
    let ids: Vec<u64> = (0..points.len() as u64).rev().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for scale in [vec![1.0, 1.0, 1.0], vec![2.0, 0.5, 1.0]] {
        let index = TaskIndex::build(&points, &ids, &scale).unwrap();
        for _ in 0..3000 {
            let q: Vec<f64> = (0..3).map(|_| rng.random_range(-2..14) as f64 * 0.5).collect();
            check(&index, &points, &ids, &scale, &q, &[1, 2, 8, 27]);
        }
    }
}

#[test]
fn extended_keys_with_scaling() {
    // Position (m) + yaw (rad) + a time-like key, with the scaling that makes 1 cm ~ 0.1 rad.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let points: Vec<Vec<f64>> = (0..1000)
        .map(|_| {
            vec![
                rng.random_range(0.55..0.75),
                rng.random_range(0.05..0.55),
                rng.random_range(-0.25..0.25),
                rng.random_range(-3.1..3.1),
                rng.random_range(0.0..1.0),
            ]
        })
        .collect();
    let ids: Vec<u64> = (0..1000).collect();
    let scale = [1.0, 1.0, 1.0, 0.1, 0.01];
    let index = TaskIndex::build(&points, &ids, &scale).unwrap();
    for _ in 0..2000 {
        let q: Vec<f64> =
            vec![rng.random_range(0.5..0.8), rng.random_range(0.0..0.6), rng.random_range(-0.3..0.3), rng.random_range(-3.2..3.2), rng.random_range(0.0..1.0)];
        check(&index, &points, &ids, &scale, &q, &[1, 4]);
    }
    // Scaling matters: along a dimension scaled by 0.01 a far point is near.
    let idx = TaskIndex::build(&[vec![0.0, 0.0], vec![0.0, 50.0], vec![0.9, 0.0]], &[0, 1, 2], &[1.0, 0.01]).unwrap();
    let (id, d) = idx.nearest(&[0.0, 49.0]).unwrap();
    assert_eq!(id, 1);
    assert!(close(d, 0.01));
}

#[test]
fn k_larger_than_the_index() {
    let idx = TaskIndex::build(&[vec![0.0], vec![2.0], vec![1.0]], &[10, 20, 30], &[1.0]).unwrap();
    assert_eq!(idx.k_nearest(&[0.1], 10).unwrap(), vec![(10, 0.1), (30, 0.9), (20, 1.9)]);
    assert_eq!(idx.nearest(&[1.6]).unwrap().0, 20);
}

#[test]
fn errors() {
    let pts = vec![vec![0.0, 0.0, 0.0], vec![1.0, 1.0, 1.0]];
    let idx = TaskIndex::build(&pts, &[0, 1], &[1.0; 3]).unwrap();
    assert!(matches!(idx.nearest(&[0.0, 0.0]), Err(DatasetError::DimensionMismatch { expected: 3, found: 2 })));
    assert!(matches!(idx.nearest(&[0.0, f64::NAN, 0.0]), Err(DatasetError::NonFinite { .. })));
    assert!(matches!(idx.k_nearest(&[0.0, 0.0, f64::INFINITY], 2), Err(DatasetError::NonFinite { .. })));
    assert!(matches!(idx.k_nearest(&[0.0; 3], 0), Err(DatasetError::ZeroK)));
    assert!(matches!(idx.nearest(&[1e200, 0.0, 0.0]), Err(DatasetError::NonFinite { .. })));
    let empty = TaskIndex::build(&[], &[], &[1.0; 3]).unwrap();
    assert!(empty.is_empty());
    assert!(matches!(empty.nearest(&[0.0; 3]), Err(DatasetError::EmptyIndex)));
    assert!(matches!(empty.k_nearest(&[0.0; 3], 3), Err(DatasetError::EmptyIndex)));
    assert!(matches!(TaskIndex::build(&pts, &[0, 1], &[]), Err(DatasetError::InvalidArgument(_))));
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(TaskIndex::build(&pts, &[0, 1], &[1.0, bad, 1.0]), Err(DatasetError::InvalidArgument(_))));
    }
    assert!(matches!(TaskIndex::build(&pts, &[0], &[1.0; 3]), Err(DatasetError::InvalidArgument(_))));
    assert!(matches!(TaskIndex::build(&pts, &[4, 4], &[1.0; 3]), Err(DatasetError::DuplicateId { id: 4, .. })));
    assert!(matches!(TaskIndex::build(&[vec![0.0, 0.0]], &[0], &[1.0; 3]), Err(DatasetError::DimensionMismatch { expected: 3, found: 2 })));
    assert!(matches!(TaskIndex::build(&[vec![0.0, f64::NAN, 0.0]], &[0], &[1.0; 3]), Err(DatasetError::NonFinite { .. })));
    // High dimensions fall back to an exact scan with the same API.
    let hi = TaskIndex::build(&[vec![0.0; 12], vec![1.0; 12]], &[5, 6], &[1.0; 12]).unwrap();
    assert_eq!(hi.nearest(&[0.9; 12]).unwrap().0, 6);
    assert!(matches!(hi.nearest(&[0.9; 11]), Err(DatasetError::DimensionMismatch { .. })));
}
