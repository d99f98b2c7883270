//! Memory query rate (lookup + 2 FDDP iterations) at 1 and 2 threads per refinement, the two
//! sides alternated over rounds (best rate of each kept):
//! `cargo run --release -p memmo-memory --example query_rate -- LIBRARY [QUERIES] [ROUNDS]`.
use memmo_memory::{Memory, MemoryOptions, Query};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or("usage: query_rate LIBRARY [QUERIES] [ROUNDS]")?;
    let n: usize = args.get(2).map_or(Ok(1000), |s| s.parse())?;
    let rounds: usize = args.get(3).map_or(Ok(5), |s| s.parse())?;
    let mems = [Memory::open(path, &MemoryOptions::default())?, Memory::open(path, &MemoryOptions { threads: 2, ..Default::default() })?];
    let wb = mems[0].meta().model.contains("wb22");
    // targets in the library's box, a fixed low-discrepancy sequence
    let (lo, hi) = if wb { ([0.3, 0.0, -0.2], [0.5, 0.5, 0.1]) } else { ([0.6, 0.1, -0.2], [0.7, 0.5, 0.2]) };
    let targets: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let f = [(i as f64 * 0.618_034) % 1.0, (i as f64 * 0.754_878) % 1.0, (i as f64 * 0.569_840) % 1.0];
            (0..3).map(|k| lo[k] + f[k] * (hi[k] - lo[k])).collect()
        })
        .collect();
    let mut best = [0.0f64; 2];
    for _ in 0..rounds {
        for (k, m) in mems.iter().enumerate() {
            let t0 = Instant::now();
            for t in &targets {
                m.query(&Query::new(t))?;
            }
            best[k] = best[k].max(n as f64 / t0.elapsed().as_secs_f64());
        }
    }
    println!("{}: 1 thread {:.1} Hz, 2 threads {:.1} Hz ({:.2}x)", mems[0].meta().model, best[0], best[1], best[1] / best[0]);
    Ok(())
}
