//! `nearest` / `k_nearest` on 1000 random 3-D keys (the thesis library size), plus building.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use memmo_datasets::TaskIndex;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn keys(rng: &mut ChaCha8Rng, n: usize, dim: usize) -> Vec<Vec<f64>> {
    (0..n).map(|_| (0..dim).map(|_| rng.random_range(0.0..1.0)).collect()).collect()
}

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let points = keys(&mut rng, 1000, 3);
    let ids: Vec<u64> = (0..1000).collect();
    let queries = keys(&mut rng, 1024, 3);
    let index = TaskIndex::build(&points, &ids, &[1.0; 3]).unwrap();
    let mut i = 0;
    c.bench_function("index nearest 1000x3D", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(index.nearest(black_box(&queries[i])).unwrap())
        })
    });
    // The same query on a bare kiddo tree, to show the wrapper's overhead.
    let raw: Vec<[f64; 3]> = points.iter().map(|p| [p[0], p[1], p[2]]).collect();
    let rawq: Vec<[f64; 3]> = queries.iter().map(|p| [p[0], p[1], p[2]]).collect();
    let kd = kiddo::ImmutableKdTree::<f64, 3>::new_from_slice(&raw).unwrap();
    c.bench_function("bare kiddo nearest_one 1000x3D", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(kd.query(black_box(&rawq[i])).nearest_one::<kiddo::SquaredEuclidean<f64>>().execute())
        })
    });
    c.bench_function("index k_nearest(5) 1000x3D", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(index.k_nearest(black_box(&queries[i]), 5).unwrap())
        })
    });
    c.bench_function("index build 1000x3D", |b| b.iter(|| black_box(TaskIndex::build(black_box(&points), &ids, &[1.0; 3]).unwrap())));
    let points6 = keys(&mut rng, 1000, 5);
    let queries6 = keys(&mut rng, 1024, 5);
    let index6 = TaskIndex::build(&points6, &ids, &[1.0, 1.0, 1.0, 0.1, 0.1]).unwrap();
    c.bench_function("index nearest 1000x5D (padded to 6)", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(index6.nearest(black_box(&queries6[i])).unwrap())
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
criterion_main!(benches);
