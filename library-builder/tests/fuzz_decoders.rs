//! Property tests over the decoders of untrusted bytes: the worker frame decoder (also the
//! journal's) and the grid journal reader. On any input they return (an error or rows),
//! never panic or loop, and allocate at most a bound proportional to the input: every
//! allocation made while decoding is watched by a counting allocator.

use memmo_datasets::TrajectoryRecord;
use memmo_library_builder::codec::{decode, decode_all, encode, Frame, MAX_PAYLOAD};
use memmo_library_builder::grid::{read_grid_rows, MAX_LINE};
use memmo_library_builder::TaskResult;
use proptest::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, recording the bytes a thread asked for while it is watched.
struct Counting;

thread_local! {
    static WATCHED: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
    static TOTAL: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    // try_with: the allocator also runs while thread locals are torn down
    let _ = WATCHED.try_with(|w| {
        if w.get() {
            let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
            let _ = TOTAL.try_with(|t| t.set(t.get() + size));
        }
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Runs `f` and returns its result with the largest single and the total allocation.
fn watched<T>(f: impl FnOnce() -> T) -> (T, usize, usize) {
    LARGEST.with(|l| l.set(0));
    TOTAL.with(|t| t.set(0));
    WATCHED.with(|w| w.set(true));
    let r = f();
    WATCHED.with(|w| w.set(false));
    (r, LARGEST.with(|l| l.get()), TOTAL.with(|t| t.get()))
}

fn fnv(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

/// A frame around any payload, with a correct length and checksum: the decoder's field
/// parsing is then what is exercised, not just the checksum.
fn framed(payload: &[u8]) -> Vec<u8> {
    let mut f = b"MMR1".to_vec();
    f.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    f.extend_from_slice(payload);
    f.extend_from_slice(&fnv(payload).to_le_bytes());
    f
}

fn sample_frame(id: u64, rows: usize) -> Vec<u8> {
    let rec = TrajectoryRecord::ok(
        id,
        vec![0.6, 0.2, -0.1],
        vec![0.5; 4],
        vec![vec![0.25; 4]; rows + 1],
        vec![vec![0.1; 2]; rows],
    );
    encode(&TaskResult {
        record: rec,
        t_task: 0.01,
        rng_exact: true,
        base_residual: 0.0,
    })
}

/// What decoding `n` bytes may allocate: the decoded values are at most as many bytes as
/// the input, Vec headers (24 bytes) at most one per 4-byte count field, and a small
/// constant for the boxed result.
fn bound(n: usize) -> usize {
    4096 + 16 * n
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn frames_of_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let (_, largest, total) = watched(|| { let _ = decode(&bytes); let _ = decode_all(&bytes); });
        prop_assert!(largest <= bound(bytes.len()) && total <= 2 * bound(bytes.len()), "largest {largest} total {total} for {} bytes", bytes.len());
    }

    #[test]
    fn well_framed_random_payloads(payload in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let f = framed(&payload);
        let (r, largest, total) = watched(|| match decode(&f) {
            Frame::Ok(_, n) => Some(n),
            _ => None,
        });
        if let Some(n) = r {
            prop_assert_eq!(n, f.len());
        }
        prop_assert!(largest <= bound(f.len()) && total <= 2 * bound(f.len()), "largest {largest} total {total}");
    }

    #[test]
    fn huge_counts_in_a_valid_frame(id in any::<u64>(), rows in any::<u32>(), cols in any::<u32>(), at in 0usize..3) {
        // a frame whose checksum is right but whose vector or matrix sizes lie
        let mut p = id.to_le_bytes().to_vec();
        let big = |p: &mut Vec<u8>| p.extend_from_slice(&rows.to_le_bytes());
        match at {
            0 => big(&mut p), // theta length
            1 => { p.extend_from_slice(&0u32.to_le_bytes()); big(&mut p) } // x0 length
            _ => {
                p.extend_from_slice(&0u32.to_le_bytes());
                p.extend_from_slice(&0u32.to_le_bytes());
                p.extend_from_slice(&2u32.to_le_bytes());
                p.extend_from_slice(b"ok");
                p.push(1); // xs present
                p.extend_from_slice(&rows.to_le_bytes());
                p.extend_from_slice(&cols.to_le_bytes());
            }
        }
        p.extend_from_slice(&[0u8; 64]);
        let f = framed(&p);
        let (corrupt, largest, _) = watched(|| matches!(decode(&f), Frame::Corrupt));
        // more values announced than bytes follow: corrupt, found before allocating them
        if rows as usize > f.len() {
            prop_assert!(corrupt);
        }
        prop_assert!(largest <= bound(f.len()), "largest {largest}");
    }

    #[test]
    fn cut_and_flipped_journals(cut in 0usize..4000, flip in 0usize..4000, bit in 0u8..8) {
        let mut j = sample_frame(1, 3);
        j.extend(sample_frame(2, 5));
        j.extend(sample_frame(3, 1));
        let whole = decode_all(&j).0.len();
        prop_assert_eq!(whole, 3);
        let mut bad = j.clone();
        let k = flip % bad.len();
        bad[k] ^= 1 << bit;
        let c = cut % (j.len() + 1);
        for input in [&j[..c], &bad[..]] {
            let ((recs, used), largest, _) = watched(|| decode_all(input));
            // a prefix of the frames, never more than the bytes given
            prop_assert!(recs.len() <= 3 && used <= input.len());
            prop_assert!(largest <= bound(input.len()));
        }
    }

    #[test]
    fn grid_journals_of_random_lines(lines in proptest::collection::vec(
        prop_oneof![
            proptest::collection::vec(any::<u8>(), 0..200),
            "[0-9a-z.,:-]{0,120}".prop_map(|s| s.into_bytes()),
            Just(b"0,static,0.65,0.1,-0.2,12,true,true,false,3.5,0.1,0.02,false,,,0.5,0.6,0.1,-0.2,true".to_vec()),
            Just(b"1,memory,0.65,0.1,-0.2,100,false,false,false,NaN,NaN,NaN,true,4,0.1,0.5,NaN,NaN,NaN,false,diverged".to_vec()),
        ], 0..40)) {
        let mut text = Vec::new();
        for l in &lines {
            text.extend_from_slice(l);
            text.push(b'\n');
        }
        let (rows, largest, _) = watched(|| read_grid_rows(&mut std::io::Cursor::new(&text)));
        let rows = rows.expect("an in-memory journal cannot fail to read");
        prop_assert!(rows.len() <= lines.len());
        prop_assert!(largest <= 64 * 1024, "largest {largest}");
    }
}

#[test]
fn an_endless_grid_line_is_skipped_within_a_bounded_buffer() {
    // 64 MiB without a newline, then a valid row: memory stays near MAX_LINE
    struct Endless(usize);
    impl std::io::Read for Endless {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            if self.0 == 0 {
                let row = b"\n0,static,0.65,0.1,-0.2,12,true,true,false,3.5,0.1,0.02,false,,,0.5,0.6,0.1,-0.2,true\n";
                let k = row.len().min(buf.len());
                buf[..k].copy_from_slice(&row[..k]);
                self.0 = usize::MAX;
                return Ok(k);
            }
            if self.0 == usize::MAX {
                return Ok(0);
            }
            let k = buf.len().min(self.0);
            buf[..k].fill(b'x');
            self.0 -= k;
            Ok(k)
        }
    }
    let mut r = std::io::BufReader::new(Endless(64 << 20));
    let (rows, largest, _) = watched(|| read_grid_rows(&mut r));
    assert_eq!(rows.unwrap().len(), 1);
    assert!(largest <= 4 * MAX_LINE + 64 * 1024, "largest {largest}");
}

#[test]
fn a_frame_announcing_gigabytes_is_corrupt_at_once() {
    let mut f = b"MMR1".to_vec();
    f.extend_from_slice(&(MAX_PAYLOAD as u32 + 1).to_le_bytes());
    assert!(matches!(decode(&f), Frame::Corrupt));
    let mut f = b"MMR1".to_vec();
    f.extend_from_slice(&(1000u32).to_le_bytes());
    assert!(matches!(decode(&f), Frame::Incomplete));
}
