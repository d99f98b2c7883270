//! faer 0.24 against memmo's dense kernels, on the shapes of the backward pass (Q function,
//! Cholesky of `Quu`, the gains' triangular solves) and of the contact dynamics, for talos-arm6
//! (ndx 12, nu 6), talos-legs14 (ndx 40, nu 14) and talos-wb22 (ndx 56, nu 22). Each kernel is
//! timed in batches, memmo and faer alternately, on the same inputs; the median batch per call
//! is printed in microseconds with the ratio faer / memmo (above 1: memmo's kernel is faster).
//! faer runs sequentially (`Par::Seq`) with its scratch allocated once, as memmo's kernels.
//!
//! ```text
//! cargo run --release --manifest-path bench/linalg/Cargo.toml -- [--json FILE] [--quick]
//! ```
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch, LltRegularization};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::{Accum, MatMut, MatRef, Par};
use memmo_mpc::linalg as ml;
use nalgebra::DMatrix;
use std::hint::black_box;
use std::time::Instant;

/// Deterministic pseudo-random entries in [-1, 1).
fn fill(m: &mut DMatrix<f64>, seed: u64) {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    for v in m.iter_mut() {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        *v = (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
    }
}

fn rand(r: usize, c: usize, seed: u64) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(r, c);
    fill(&mut m, seed);
    m
}

/// A well-conditioned SPD matrix.
fn spd(n: usize, seed: u64) -> DMatrix<f64> {
    let a = rand(n, n, seed);
    &a * a.transpose() + DMatrix::identity(n, n) * n as f64
}

fn fr(m: &DMatrix<f64>) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(m.as_slice(), m.nrows(), m.ncols())
}

fn fm(m: &mut DMatrix<f64>) -> MatMut<'_, f64> {
    let (r, c) = m.shape();
    MatMut::from_column_major_slice_mut(m.as_mut_slice(), r, c)
}

/// Median time per call (us) of `f`, over `rounds` batches sized to ~`batch_us`.
fn time(rounds: usize, mut f: impl FnMut()) -> f64 {
    // calibrate a batch to ~200 us
    let mut n = 1usize;
    loop {
        let t0 = Instant::now();
        for _ in 0..n {
            f();
        }
        if t0.elapsed().as_secs_f64() > 2e-4 || n > 1 << 20 {
            break;
        }
        n *= 2;
    }
    let mut ts: Vec<f64> = (0..rounds)
        .map(|_| {
            let t0 = Instant::now();
            for _ in 0..n {
                f();
            }
            t0.elapsed().as_secs_f64() * 1e6 / n as f64
        })
        .collect();
    ts.sort_by(f64::total_cmp);
    ts[ts.len() / 2]
}

struct Row {
    model: &'static str,
    kernel: String,
    memmo_us: f64,
    faer_us: f64,
    max_abs_diff: f64,
}

fn max_diff(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    a.iter().zip(b.iter()).fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
}

/// `C = op(A) op(B)` (+ `C` when `acc`), memmo's `gemm` against faer's `matmul`.
#[allow(clippy::too_many_arguments)]
fn gemm_row(model: &'static str, name: &str, m: usize, k: usize, n: usize, ta: bool, tb: bool, acc: bool, rounds: usize) -> Row {
    let a = if ta { rand(k, m, 1) } else { rand(m, k, 1) };
    let b = if tb { rand(n, k, 2) } else { rand(k, n, 2) };
    let c0 = rand(m, n, 3);
    let beta = if acc { 1.0 } else { 0.0 };
    let mut c1 = c0.clone();
    let mut c2 = c0.clone();
    let accum = if acc { Accum::Add } else { Accum::Replace };
    let run_memmo = |c: &mut DMatrix<f64>| ml::gemm(1.0, black_box(&a), ta, black_box(&b), tb, beta, c);
    let run_faer = |c: &mut DMatrix<f64>| {
        let (fa, fb) = (fr(black_box(&a)), fr(black_box(&b)));
        let fa = if ta { fa.transpose() } else { fa };
        let fb = if tb { fb.transpose() } else { fb };
        matmul(fm(c), accum, fa, fb, 1.0, Par::Seq);
    };
    run_memmo(&mut c1);
    run_faer(&mut c2);
    let diff = max_diff(&c1, &c2);
    let (tm, tf) = alternate(rounds, || run_memmo(&mut c1), || run_faer(&mut c2));
    Row {
        model,
        kernel: format!("{name} ({m}x{k} . {k}x{n}{})", if acc { ", accumulate" } else { "" }),
        memmo_us: tm,
        faer_us: tf,
        max_abs_diff: diff,
    }
}

/// Three alternating timings of each side; the fastest of each (a shared machine only slows a
/// run down).
fn alternate(rounds: usize, mut memmo: impl FnMut(), mut faer: impl FnMut()) -> (f64, f64) {
    let (mut tm, mut tf) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..3 {
        tm = tm.min(time(rounds, &mut memmo));
        tf = tf.min(time(rounds, &mut faer));
    }
    (tm, tf)
}

/// Cholesky of an `n x n` SPD matrix, memmo's (mpc wrapper of the dynamics kernel) against faer.
fn llt_row(model: &'static str, what: &str, n: usize, rounds: usize) -> Row {
    let a = spd(n, 4);
    let mut w1 = a.clone();
    let mut w2 = a.clone();
    let mut buf = MemBuffer::new(cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default()));
    let run_memmo = |w: &mut DMatrix<f64>| {
        ml::copy_into(w, black_box(&a));
        assert!(ml::llt_in_place(w));
    };
    let mut run_faer = |w: &mut DMatrix<f64>| {
        ml::copy_into(w, black_box(&a));
        cholesky_in_place(fm(w), LltRegularization::default(), Par::Seq, MemStack::new(&mut buf), Default::default()).unwrap();
    };
    run_memmo(&mut w1);
    run_faer(&mut w2);
    // compare the strict lower triangles (memmo keeps 1 / L_ii on the diagonal)
    let mut diff = 0.0_f64;
    for j in 0..n {
        diff = diff.max((1.0 / w1[(j, j)] - w2[(j, j)]).abs());
        for i in j + 1..n {
            diff = diff.max((w1[(i, j)] - w2[(i, j)]).abs());
        }
    }
    let (tm, tf) = alternate(rounds, || run_memmo(&mut w1), || run_faer(&mut w2));
    Row { model, kernel: format!("Cholesky {what} ({n}x{n}, with the copy in)"), memmo_us: tm, faer_us: tf, max_abs_diff: diff }
}

/// The gains' two right solves `H^T = Qxu L^-T`, `K^T = H^T L^-1` (`rows x n`).
fn trsm_row(model: &'static str, rows: usize, n: usize, rounds: usize) -> Row {
    let a = spd(n, 5);
    let mut lm = a.clone();
    assert!(ml::llt_in_place(&mut lm));
    // faer's factor: the same L with L_ii on the diagonal, zero above
    let mut lf = lm.clone();
    for j in 0..n {
        lf[(j, j)] = 1.0 / lm[(j, j)];
        for i in 0..j {
            lf[(i, j)] = 0.0;
        }
    }
    let x0 = rand(rows, n, 6);
    let mut x1 = x0.clone();
    let mut x2 = x0.clone();
    let run_memmo = |x: &mut DMatrix<f64>| {
        ml::copy_into(x, black_box(&x0));
        ml::solve_right_lower(black_box(&lm), x, true);
        ml::solve_right_lower(black_box(&lm), x, false);
    };
    let run_faer = |x: &mut DMatrix<f64>| {
        ml::copy_into(x, black_box(&x0));
        let l = fr(black_box(&lf));
        // X L^-T = (L^-1 X^T)^T and X L^-1 = (L^-T X^T)^T
        solve_lower_triangular_in_place(l, fm(x).transpose_mut(), Par::Seq);
        solve_upper_triangular_in_place(l.transpose(), fm(x).transpose_mut(), Par::Seq);
    };
    run_memmo(&mut x1);
    run_faer(&mut x2);
    let diff = max_diff(&x1, &x2);
    let (tm, tf) = alternate(rounds, || run_memmo(&mut x1), || run_faer(&mut x2));
    Row { model, kernel: format!("gain solves X L^-T L^-1 ({rows}x{n})"), memmo_us: tm, faer_us: tf, max_abs_diff: diff }
}

/// The contact derivatives' dense products (`S G`: `nc x nc . nc x nv`, and
/// `ddq/dtau -= M^-1 J^T (S G)`: `nv x nc . nc x nv`), `memmo_dynamics`' contiguous kernel
/// against faer.
fn dyn_gemm_row(model: &'static str, m: usize, k: usize, n: usize, acc: bool, rounds: usize) -> Row {
    let a = rand(m, k, 7);
    let b = rand(k, n, 8);
    let mut c1 = rand(m, n, 9);
    let mut c2 = c1.clone();
    let (beta, accum) = if acc { (1.0, Accum::Add) } else { (0.0, Accum::Replace) };
    let run_memmo = |c: &mut DMatrix<f64>| memmo_dynamics::linalg::gemm(m, k, n, 1.0, black_box(a.as_slice()), black_box(b.as_slice()), beta, c.as_mut_slice());
    let run_faer = |c: &mut DMatrix<f64>| matmul(fm(c), accum, fr(black_box(&a)), fr(black_box(&b)), 1.0, Par::Seq);
    run_memmo(&mut c1);
    run_faer(&mut c2);
    let diff = max_diff(&c1, &c2);
    let (tm, tf) = alternate(rounds, || run_memmo(&mut c1), || run_faer(&mut c2));
    Row { model, kernel: format!("dynamics gemm ({m}x{k} . {k}x{n})"), memmo_us: tm, faer_us: tf, max_abs_diff: diff }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--quick");
    let json = args.iter().position(|a| a == "--json").and_then(|i| args.get(i + 1)).cloned();
    let rounds = if quick { 5 } else { 31 };
    let mut rows = Vec::new();
    // (model, ndx, nu, nv, contact rows)
    for (model, ndx, nu, nv, nc) in [("talos-arm6", 12, 6, 6, 0), ("talos-legs14", 40, 14, 20, 12), ("talos-wb22", 56, 22, 28, 12)] {
        rows.push(gemm_row(model, "Fx^T Vxx", ndx, ndx, ndx, true, false, false, rounds));
        rows.push(gemm_row(model, "(Fx^T Vxx) Fx", ndx, ndx, ndx, false, false, true, rounds));
        rows.push(gemm_row(model, "(Fx^T Vxx) Fu", ndx, ndx, nu, false, false, true, rounds));
        rows.push(gemm_row(model, "Fu^T (Vxx Fu)", nu, ndx, nu, true, false, true, rounds));
        rows.push(gemm_row(model, "Vxx - H^T H", ndx, nu, ndx, false, true, true, rounds));
        rows.push(llt_row(model, "of Quu", nu, rounds));
        rows.push(trsm_row(model, ndx, nu, rounds));
        if nc > 0 {
            rows.push(dyn_gemm_row(model, nc, nc, nv, false, rounds));
            rows.push(dyn_gemm_row(model, nv, nc, nv, true, rounds));
            rows.push(llt_row(model, "of the contact Schur complement", nc, rounds));
        }
    }
    // where faer starts to pay on square products
    for n in [8, 12, 16, 20, 24, 28, 32] {
        rows.push(gemm_row("square", "C += A B", n, n, n, false, false, true, rounds));
        rows.push(gemm_row("square", "C += A^T B", n, n, n, true, false, true, rounds));
    }
    println!("| model | kernel | memmo us | faer us | faer / memmo | max abs diff |");
    println!("|---|---|---:|---:|---:|---:|");
    for r in &rows {
        println!("| {} | {} | {:.3} | {:.3} | {:.2} | {:.1e} |", r.model, r.kernel, r.memmo_us, r.faer_us, r.faer_us / r.memmo_us, r.max_abs_diff);
    }
    let within = rows.iter().filter(|r| r.faer_us <= 1.1 * r.memmo_us).count();
    let best = rows.iter().map(|r| r.faer_us / r.memmo_us).fold(f64::INFINITY, f64::min);
    println!("faer within 10 % of memmo on {within} of {} kernels; smallest ratio faer/memmo: {best:.2}", rows.len());
    if let Some(path) = json {
        let v: Vec<_> = rows
            .iter()
            .map(|r| serde_json::json!({"model": r.model, "kernel": r.kernel, "memmo_us": r.memmo_us, "faer_us": r.faer_us, "ratio": r.faer_us / r.memmo_us, "max_abs_diff": r.max_abs_diff}))
            .collect();
        std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    }
}
