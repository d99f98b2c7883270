//! Fuzzing the library decoder: a Parquet file with mutated bytes, and files whose footer or page
//! headers declare huge lengths, give an error or a valid library: never a panic reaching the
//! caller, a hang, or an allocation beyond a bound (measured by a counting global allocator).

use memmo_datasets::{write_library, Library, LibraryMeta, TrajectoryRecord};
use proptest::prelude::*;
use std::sync::Mutex;

static SERIAL: Mutex<()> = Mutex::new(());

#[path = "../../tests/rust/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::{peak_since, start};

/// The allocation bound of one open: a fixed allowance plus a multiple of the file size (the
/// decoded rows of a valid file are a few times its size).
const ALLOWANCE: usize = 64 << 20;

fn library_bytes() -> Vec<u8> {
    let (nx, nu, t) = (4, 2, 10);
    let mut meta = LibraryMeta::new("fuzz-model", nx, nu, 3);
    meta.horizon = t;
    let recs: Vec<TrajectoryRecord> = (0..6u64)
        .map(|i| {
            let f = i as f64;
            if i % 3 == 2 {
                TrajectoryRecord::failed(i, vec![f, 0.5, -f], vec![0.1; nx], "goal_in_collision")
            } else {
                let xs = (0..=t).map(|k| vec![f + k as f64 * 0.01; nx]).collect();
                let us = (0..t).map(|k| vec![k as f64; nu]).collect();
                TrajectoryRecord::ok(i, vec![f, 0.5, -f], vec![0.1; nx], xs, us)
            }
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("l.parquet");
    write_library(&p, &meta, &recs).unwrap();
    std::fs::read(p).unwrap()
}

/// Opens `bytes` as a library, returning whether it opened and the peak bytes allocated.
fn open_bytes(bytes: &[u8]) -> (bool, usize) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.parquet");
    std::fs::write(&p, bytes).unwrap();
    let base = start();
    let ok = Library::open(&p, None).is_ok();
    let meta_ok = Library::read_meta(&p).is_ok();
    assert!(!ok || meta_ok, "a file that opens has readable metadata");
    (ok, peak_since(base))
}

fn bound(len: usize) -> usize {
    ALLOWANCE + 16 * len
}

/// The footer length (the 4 bytes before the closing magic) set to huge or wrong values.
#[test]
fn a_footer_declaring_a_huge_length_is_an_error() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let good = library_bytes();
    let (ok, peak) = open_bytes(&good);
    assert!(ok && peak > 0, "the counting allocator sees the decoder ({peak} bytes)");
    let n = good.len();
    for len in [u32::MAX, u32::MAX / 2, (n as u32) - 8, (n as u32) + 1, 0, 1] {
        let mut b = good.clone();
        b[n - 8..n - 4].copy_from_slice(&len.to_le_bytes());
        let (ok, peak) = open_bytes(&b);
        assert!(!ok, "footer length {len} opened");
        assert!(peak <= bound(n), "footer length {len}: {peak} bytes allocated");
    }
}

/// Thrift varints inside the footer (where page sizes, value counts and list lengths are
/// declared) replaced by the largest 64-bit varint: a huge declared length.
#[test]
fn huge_declared_lengths_in_the_metadata_are_errors_within_bounds() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let good = library_bytes();
    let n = good.len();
    let meta_len = u32::from_le_bytes(good[n - 8..n - 4].try_into().unwrap()) as usize;
    let start = n - 8 - meta_len;
    let huge = [0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01];
    let mut checked = 0;
    for at in (start..n - 8 - huge.len()).step_by(3) {
        let mut b = good.clone();
        b[at..at + huge.len()].copy_from_slice(&huge);
        let (_, peak) = open_bytes(&b);
        assert!(peak <= bound(n), "huge varint at {at}: {peak} bytes allocated");
        checked += 1;
    }
    assert!(checked > 50);
    // The same in the data pages (page headers declare compressed and uncompressed sizes).
    for at in (4..start.saturating_sub(huge.len())).step_by(7) {
        let mut b = good.clone();
        b[at..at + huge.len()].copy_from_slice(&huge);
        let (_, peak) = open_bytes(&b);
        assert!(peak <= bound(n), "huge varint in the pages at {at}: {peak} bytes allocated");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]
    /// Random byte edits anywhere, biased to the footer: an error or a valid library.
    #[test]
    fn mutated_files_never_panic_or_over_allocate(edits in prop::collection::vec((any::<u16>(), any::<u8>(), any::<bool>()), 1..8)) {
        let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let good = library_bytes();
        let n = good.len();
        let mut b = good.clone();
        for (pos, val, footer) in edits {
            let i = if footer { n - 1 - (pos as usize % 600.min(n)) } else { pos as usize % n };
            b[i] = val;
        }
        let (_, peak) = open_bytes(&b);
        prop_assert!(peak <= bound(n), "{} bytes allocated", peak);
    }
}
