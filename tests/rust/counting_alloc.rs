//! A global allocator that counts, per thread, the live bytes and their peak, for the decoder
//! fuzz tests (included by `#[path]` from each crate's test; the harness and proptest allocate
//! on other threads meanwhile, and the decoders under test run on the caller's thread).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;
thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

fn add(n: isize) {
    let _ = LIVE.try_with(|l| {
        let now = l.get() + n;
        l.set(now);
        let _ = PEAK.try_with(|p| p.set(p.get().max(now)));
    });
}

/// Starts a measurement; returns the live bytes it is relative to.
pub fn start() -> isize {
    let base = LIVE.with(Cell::get);
    PEAK.with(|p| p.set(base));
    base
}

/// Peak bytes allocated on this thread since `start` returned `base`.
pub fn peak_since(base: isize) -> usize {
    (PEAK.with(Cell::get) - base).max(0) as usize
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            add(l.size() as isize);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        add(-(l.size() as isize));
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;
