//! Profiling driver for the MPC-style FDDP iteration on the thesis' problems built by
//! `memmo_mpc::ocp`: `reach22` (talos-wb22, contacts), `avoid6` (talos-arm6, free dynamics,
//! capsule collision; `avoid6a`: set up as the C++ anchor croc_reach6_collision) and `walk14`
//! (talos-legs14, 150 knots).
//!
//! ```text
//! cargo run --release -p memmo-mpc --example profile_mpc -- avoid6 [nthreads] [iterations]
//! valgrind --tool=callgrind --collect-atstart=no --toggle-collect='*profile_mpc*mpc_iterations*' \
//!     target/release/examples/profile_mpc avoid6 1 20
//! ```
//! After a cold solve, each MPC iteration shifts the previous solution by one knot, sets
//! `x0 <- xs[1]` and runs one FDDP iteration (as `bench/ocp_bench.py`). Then every phase is
//! timed alone at the solution.
use memmo_mpc::ocp;
use memmo_mpc::{Result, SolverFDDP};
use nalgebra::DVector;
use std::time::Instant;

#[inline(never)]
fn mpc_iterations(s: &mut SolverFDDP, xs: &mut [DVector<f64>], us: &mut [DVector<f64>], n: usize) -> Result<Vec<f64>> {
    let mut times = Vec::with_capacity(n);
    let mut wx = xs.to_vec();
    let mut wu = us.to_vec();
    for _ in 0..n {
        let t0 = Instant::now();
        s.problem.set_x0(xs[1].as_slice())?;
        let t = us.len();
        for k in 0..t {
            wx[k].copy_from(&xs[k + 1]);
            wu[k].copy_from(&us[(k + 1).min(t - 1)]);
        }
        wx[t].copy_from(&xs[t]);
        s.solve(Some(&wx), Some(&wu), 1, false, None)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        for (a, b) in xs.iter_mut().zip(&s.xs) {
            a.copy_from(b);
        }
        for (a, b) in us.iter_mut().zip(&s.us) {
            a.copy_from(b);
        }
    }
    Ok(times)
}

fn timed(n: usize, mut f: impl FnMut()) -> f64 {
    let mut ts = Vec::with_capacity(n);
    for _ in 0..n {
        let t0 = Instant::now();
        f();
        ts.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    median(ts)
}

/// problem.calc at the solution (median ms); `--toggle-collect='*phase_calc*'` profiles it alone.
#[inline(never)]
fn phase_calc(s: &mut SolverFDDP, xs: &[DVector<f64>], us: &[DVector<f64>], n: usize) -> f64 {
    timed(n, || {
        s.problem.calc(xs, us).ok();
    })
}

/// problem.calcDiff at the solution (median ms).
#[inline(never)]
fn phase_calc_diff(s: &mut SolverFDDP, xs: &[DVector<f64>], us: &[DVector<f64>], n: usize) -> f64 {
    timed(n, || {
        s.problem.calc_diff(xs, us).ok();
    })
}

/// The backward pass (median ms).
#[inline(never)]
fn phase_backward(s: &mut SolverFDDP, n: usize) -> f64 {
    timed(n, || {
        s.backward_pass().ok();
    })
}

/// The forward pass with a full step (median ms).
#[inline(never)]
fn phase_forward(s: &mut SolverFDDP, n: usize) -> f64 {
    timed(n, || {
        s.forward_pass(1.0).ok();
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        0.0
    } else {
        v[v.len() / 2]
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map(String::as_str).unwrap_or("avoid6");
    let nthreads: usize = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(1);
    let n: usize = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(50);
    let o = match name {
        "reach22" => ocp::reach(&ocp::ReachParams::default())?.ocp,
        "avoid6" => ocp::avoid(&ocp::AvoidParams::default())?.ocp,
        "avoid6a" => {
            // the C++ anchor croc_reach6_collision: unweighted xreg, quadratic hand cost, limits
            // on every knot
            let mut p = ocp::AvoidParams::default();
            p.reach.state_weights = ocp::StateWeights { position: ocp::BodyWeights::uniform(1.0), velocity: ocp::BodyWeights::uniform(1.0) };
            p.reach.hand_alpha = None;
            p.reach.target = Some([0.4, 0.3, 0.0]);
            p.reach.weights.limits_terminal = 1000.0;
            ocp::avoid(&p)?.ocp
        }
        "avoid22" => ocp::avoid(&ocp::AvoidParams::wb22())?.ocp,
        "walk14" => ocp::walk(&ocp::WalkParams::default())?.ocp,
        other => return Err(memmo_mpc::MpcError::InvalidArgument(format!("unknown problem {other}"))),
    };
    let (xs0, us0) = (o.xs.clone(), o.us.clone());
    let mut problem = o.problem;
    problem.set_nthreads(nthreads)?;
    let mut s = SolverFDDP::new(problem);
    // `MEMMO_PROFILE_CACHE=file`: the converged solution is stored there by a first run and
    // read back by later ones (a cold solve under valgrind takes minutes).
    let cache = std::env::var("MEMMO_PROFILE_CACHE").ok();
    let cached = cache.as_ref().and_then(|f| std::fs::read_to_string(f).ok()).map(|text| {
        let rows: Vec<DVector<f64>> = text.lines().map(|l| DVector::from_vec(l.split_whitespace().filter_map(|x| x.parse().ok()).collect())).collect();
        let t = us0.len();
        (rows[..t + 1].to_vec(), rows[t + 1..].to_vec())
    });
    let (mut xs, mut us) = match cached {
        Some(sol) => sol,
        None => {
            let t0 = Instant::now();
            let conv = s.solve(Some(&xs0), Some(&us0), 200, false, None)?;
            println!("{name} nt={nthreads}: cold conv {conv} iter {} cost {:.6e} in {:.1} ms", s.iter, s.cost, t0.elapsed().as_secs_f64() * 1e3);
            if let Some(f) = &cache {
                let mut text = String::new();
                for v in s.xs.iter().chain(s.us.iter()) {
                    let row: Vec<String> = v.iter().map(|x| format!("{x:e}")).collect();
                    text.push_str(&row.join(" "));
                    text.push('\n');
                }
                std::fs::write(f, text).map_err(|e| memmo_mpc::MpcError::InvalidArgument(format!("{f}: {e}")))?;
            }
            (s.xs.clone(), s.us.clone())
        }
    };
    let times = mpc_iterations(&mut s, &mut xs, &mut us, n)?;
    println!("mpc iteration: median {:.3} ms, min {:.3} ms over {n}", median(times.clone()), times.iter().copied().fold(f64::INFINITY, f64::min));
    let (xs, us) = (s.xs.clone(), s.us.clone());
    println!("  {:>9}: {:.3} ms", "calc", phase_calc(&mut s, &xs, &us, n));
    println!("  {:>9}: {:.3} ms", "calcDiff", phase_calc_diff(&mut s, &xs, &us, n));
    println!("  {:>9}: {:.3} ms", "backward", phase_backward(&mut s, n));
    println!("  {:>9}: {:.3} ms", "forward", phase_forward(&mut s, n));
    Ok(())
}
