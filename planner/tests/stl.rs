//! Fuzzing the STL readers (the vertices for the capsule fit, the welded triangle mesh for
//! Coal): mutated binary and ASCII meshes, and binary headers declaring huge triangle counts,
//! give a mesh or an error: never a panic, a hang, or an allocation beyond a bound (measured by
//! a counting global allocator).

use memmo_dynamics::spatial::Vec3;
use memmo_planner::mesh::{read_stl_mesh, read_stl_vertices};
use proptest::prelude::*;
use std::sync::Mutex;

static SERIAL: Mutex<()> = Mutex::new(());

#[path = "../../tests/rust/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::{peak_since, start};

fn binary_stl(n: u32) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&n.to_le_bytes());
    for t in 0..n {
        b.extend_from_slice(&[0u8; 12]);
        for k in 0..9u32 {
            b.extend_from_slice(&((t * 9 + k) as f32 * 0.01).to_le_bytes());
        }
        b.extend_from_slice(&[0u8; 2]);
    }
    b
}

fn ascii_stl() -> Vec<u8> {
    let mut s = String::from("solid s\n");
    for t in 0..6 {
        s += "facet normal 0 0 1\n outer loop\n";
        for k in 0..3 {
            s += &format!("  vertex {} {} {}\n", t, k, 0.5 * t as f64);
        }
        s += " endloop\nendfacet\n";
    }
    s += "endsolid s\n";
    s.into_bytes()
}

/// Reads `bytes` as an STL file; returns the result's vertex count (None: error) and the peak
/// bytes allocated by the read.
fn read(bytes: &[u8]) -> (Option<usize>, usize) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.stl");
    std::fs::write(&p, bytes).unwrap();
    let base = start();
    let r = read_stl_vertices(&p, Vec3::new(1.0, 1.0, 1.0));
    if let Ok(v) = &r {
        assert!(!v.is_empty() && v.iter().all(|p| p.iter().all(|x| x.is_finite())));
    }
    let m = read_stl_mesh(&p, Vec3::new(1.0, 1.0, 1.0));
    if let Ok((v, t)) = &m {
        assert!(t.iter().flatten().all(|&i| (i as usize) < v.len()), "a triangle indexes past the vertices");
        // the same welding as the vertex reader's
        assert_eq!(Some(v.len()), r.as_ref().ok().map(|r| r.len()));
    }
    assert_eq!(m.is_ok(), r.is_ok(), "the two readers agree on what is an STL file");
    (r.ok().map(|v| v.len()), peak_since(base))
}

/// Bound of one read: a fixed allowance plus a multiple of the file size.
fn bound(len: usize) -> usize {
    (1 << 20) + 64 * len
}

#[test]
fn binary_headers_declaring_huge_counts_are_errors_within_bounds() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let good = binary_stl(12);
    let (n, peak) = read(&good);
    assert!(n == Some(36) && peak > 0, "read {n:?} vertices, {peak} bytes counted");
    for count in [u32::MAX, u32::MAX / 50, 1 << 28, 13, 11, 0] {
        let mut b = good.clone();
        b[80..84].copy_from_slice(&count.to_le_bytes());
        let (n, peak) = read(&b);
        assert!(n.is_none(), "count {count} read as {n:?}");
        assert!(peak <= bound(b.len()), "count {count}: {peak} bytes");
    }
    // Truncated files and a header alone.
    for len in [0, 10, 80, 84, 84 + 49, good.len() - 1] {
        let (_, peak) = read(&good[..len]);
        assert!(peak <= bound(len));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]
    #[test]
    fn mutated_meshes_never_panic_or_over_allocate(ascii in any::<bool>(), edits in prop::collection::vec((any::<u16>(), any::<u8>(), 0u8..3), 1..10)) {
        let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let mut b = if ascii { ascii_stl() } else { binary_stl(8) };
        for (pos, val, kind) in edits {
            if b.is_empty() {
                break;
            }
            let i = pos as usize % b.len();
            match kind {
                0 => b[i] = val,
                1 => {
                    b.remove(i);
                }
                _ => b.insert(i, val),
            }
        }
        let (_, peak) = read(&b);
        prop_assert!(peak <= bound(b.len()), "{} bytes", peak);
    }
}
