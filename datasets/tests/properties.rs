//! Property tests: any valid library survives a write/read round trip bit for bit.

use memmo_datasets::{write_library, Library, LibraryMeta, TrajectoryRecord};
use proptest::prelude::*;

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1e6f64..1e6,
        Just(0.0),
        Just(-0.0),
        Just(f64::MIN_POSITIVE / 4.0), // subnormal
        Just(f64::MAX),
        Just(f64::MIN),
        Just(f64::EPSILON),
    ]
}

fn status() -> impl Strategy<Value = String> {
    prop_oneof![Just("goal_in_collision".to_string()), Just("dense_invalid:collision@37".to_string()), "error:[a-zA-Z0-9 _./é→]{1,30}",]
}

fn record(nx: usize, nu: usize, horizon: usize, dim: usize) -> impl Strategy<Value = (bool, TrajectoryRecord)> {
    (
        any::<bool>(),
        prop::collection::vec(any_f64(), dim),
        prop::collection::vec(any_f64(), nx),
        prop::collection::vec(prop::collection::vec(any_f64(), nx), horizon + 1),
        prop::collection::vec(prop::collection::vec(any_f64(), nu), horizon),
        status(),
        prop::option::of(any_f64()),
        prop::option::of(any_f64()),
        prop::option::of(any::<u64>()),
        prop::option::of(any_f64()),
    )
        .prop_map(move |(ok, theta, x0, xs, us, st, cost, t, nodes, clearance)| {
            let mut r = if ok {
                let mut r = TrajectoryRecord::ok(0, theta, x0, xs, us);
                r.cost = cost;
                r
            } else {
                TrajectoryRecord::failed(0, theta, x0, st)
            };
            r.planner_time_s = t;
            r.tree_nodes = nodes;
            r.min_clearance = clearance;
            r.path_length = if ok { None } else { Some(f64::NAN) }; // NaN statistics are allowed on failures
            (ok, r)
        })
}

fn library() -> impl Strategy<Value = (LibraryMeta, Vec<TrajectoryRecord>)> {
    (1usize..5, 0usize..3, 1usize..4, 1usize..9).prop_flat_map(|(nx, nu, horizon, dim)| {
        let mut m = LibraryMeta::new("prop-model", nx, nu, dim);
        m.horizon = horizon;
        (Just(m), prop::collection::vec(record(nx, nu, horizon, dim), 0..12), prop::collection::vec(any::<u64>(), 12)).prop_map(|(m, recs, ids)| {
            let mut seen = std::collections::HashSet::new();
            let recs = recs
                .into_iter()
                .zip(ids)
                .filter(|(_, id)| seen.insert(*id))
                .map(|((_, mut r), id)| {
                    r.id = id;
                    r
                })
                .collect();
            (m, recs)
        })
    })
}

fn bits_equal(a: &TrajectoryRecord, b: &TrajectoryRecord) -> bool {
    let v = |x: &[f64]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
    let m = |x: &Option<Vec<Vec<f64>>>| x.as_ref().map(|rows| rows.iter().map(|r| v(r)).collect::<Vec<_>>());
    let o = |x: Option<f64>| x.map(f64::to_bits);
    a.id == b.id
        && v(&a.theta) == v(&b.theta)
        && v(&a.x0) == v(&b.x0)
        && m(&a.xs) == m(&b.xs)
        && m(&a.us) == m(&b.us)
        && o(a.cost) == o(b.cost)
        && a.status == b.status
        && o(a.planner_time_s) == o(b.planner_time_s)
        && a.tree_nodes == b.tree_nodes
        && o(a.path_length) == o(b.path_length)
        && o(a.min_clearance) == o(b.min_clearance)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn round_trip((meta, recs) in library()) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("p.parquet");
        write_library(&p, &meta, &recs).unwrap();
        let lib = Library::open(&p, None).unwrap();
        prop_assert_eq!(&lib.meta, &meta);
        prop_assert_eq!(lib.records.len(), recs.len());
        for (a, b) in lib.records.iter().zip(&recs) {
            prop_assert!(bits_equal(a, b), "{:?} != {:?}", a, b);
        }
    }
}
