"""memmo's FDDP against Crocoddyl 3.2.1 on the same problems, in one session.

For each problem and thread count: the cold solve (iterations, time) from the static warm start
(x0 repeated, gravity / quasi-static torque), and one MPC-style iteration (shift the previous
solution by one knot, x0 <- xs[1], one FDDP iteration), median over repetitions; the two sides
alternate --rounds times per row and each keeps its best median (the same treatment on both
sides: a shared machine only ever slows a run down). Both
libraries build the same problem through tests/python/ocp_mirror.py; Crocoddyl's whole solve
runs in C++ as in the anchors (shared/anchors/croc_ocp_bench.py). The arm avoid problem with
the capsule/pole collision cost is compared with the C++ anchor croc_reach6_collision.
With --callgrind (under `valgrind --tool=callgrind --instr-atstart=no`), only the MPC iterations
of one library are instrumented, for instruction-count ratios on a noisy machine.

Prints a table of times and ratios memmo/Crocoddyl and ends with exactly
`worst ratio memmo/crocoddyl: X`, the worst MPC-iteration ratio (the target is <= 0.5).
"""

import argparse
import os
import re
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tests", "python"))

import numpy as np  # noqa: E402

import memmo  # noqa: E402
from ocp_mirror import Lib, build_reach22, build_reach6, build_walk  # noqa: E402


def callgrind(on):
    """Switches callgrind's instrumentation of this process (under `valgrind --tool=callgrind
    --instr-atstart=no`, with `--callgrind`): only the MPC iterations are counted."""
    subprocess.run(["callgrind_control", "-i", "on" if on else "off", str(os.getpid())], check=False, capture_output=True)


def timed(f, reps):
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)) * 1e3


def bench_problem(lib_name, builder, nthreads, cold_reps, mpc_reps, instr=False):
    lib = Lib(lib_name)
    prob, x0, ug = builder(lib)
    prob.nthreads = nthreads
    s = lib.solver(prob)
    T = prob.T
    xs0, us0 = [x0.copy() for _ in range(T + 1)], [ug.copy() for _ in range(T)]
    conv = None

    def cold():
        nonlocal conv
        conv = s.solve(xs0, us0, 200, False)

    t_cold = timed(cold, cold_reps)
    iters = s.iter
    xs, us = [np.array(x) for x in s.xs], [np.array(u) for u in s.us]
    ts = []
    if instr:
        callgrind(True)
    for _ in range(mpc_reps):
        prob.x0 = xs[1].copy()
        ws_x, ws_u = xs[1:] + [xs[-1]], us[1:] + [us[-1]]
        t = time.perf_counter()
        s.solve(ws_x, ws_u, 1, False)
        ts.append(time.perf_counter() - t)
        xs, us = [np.array(x) for x in s.xs], [np.array(u) for u in s.us]
    if instr:
        callgrind(False)
    prob.x0 = x0
    return dict(cold_ms=t_cold, iters=iters, conv=conv, mpc_ms=float(np.median(ts)) * 1e3)


def croc_reach6_collision(nthreads, models):
    exe = os.path.join(ROOT, "target", "anchors", "croc_reach6_collision")
    if not os.path.exists(exe):
        return None
    out = subprocess.run(
        [exe, "--models", models, "--nthreads", str(nthreads), "--collision", "analytic"],
        capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS=str(nthreads)), timeout=600,
    ).stdout
    cold = re.search(r"cold: .*?iters=(\d+).*?median=([\d.]+) ms", out)
    mpc = re.search(r"mpc-shift 1-iter: median=([\d.]+) ms", out)
    if not (cold and mpc):
        return None
    return dict(cold_ms=float(cold.group(2)), iters=int(cold.group(1)), conv=True, mpc_ms=float(mpc.group(1)))


def memmo_avoid_arm6(lib):
    """memmo's avoid OCP on talos-arm6 (`memmo.ocp.avoid`) set up like the C++ anchor
    croc_reach6_collision: Table 7.1 weights, unweighted x - x0 regularisation, quadratic hand
    cost, limits on every knot, capsule of radius 5 cm from the elbow to the hand, pole at
    (0.6, 0.3), NormBarrier on the axis distance with d_min + 0.07."""
    if not hasattr(memmo, "ocp") or not hasattr(memmo.ocp, "avoid"):
        raise RuntimeError("memmo.ocp.avoid is not available")
    ones = {k: 1.0 for k in ("base_position", "base_orientation", "legs", "torso", "left_arm", "right_arm", "other")}
    o = memmo.ocp.avoid(
        robot="talos-arm6",
        target=(0.4, 0.3, 0.0),
        hand_activation="quad",
        state_weights={"position": ones, "velocity": ones},
        weights={"limits_terminal": 1000.0},
        collision_threshold="surface",
    )
    return o.problem, np.array(o.x0), np.array(o.us[0])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--cold-reps", type=int, default=3)
    ap.add_argument("--mpc-reps", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=3, help="alternate the two sides this many times per row and keep each side's best median (a shared machine only slows a run down)")
    ap.add_argument("--problems", default="reach22,walk14,avoid6")
    ap.add_argument("--libs", default="croc,memmo", help="run only these sides (with --callgrind)")
    ap.add_argument("--callgrind", action="store_true", help="count instructions of the MPC iterations only: run under valgrind --tool=callgrind --instr-atstart=no, one lib at a time")
    a = ap.parse_args()
    if a.callgrind:
        libs = a.libs.split(",")
        for key in a.problems.split(","):
            for nt in [int(t) for t in a.threads.split(",")]:
                for lib in libs:
                    builder = memmo_avoid_arm6 if key == "avoid6" else {"reach22": build_reach22, "walk14": build_walk, "reach6": build_reach6}[key]
                    if key == "avoid6" and lib == "croc":
                        print("avoid6: Crocoddyl's side is the C++ anchor; run it under valgrind directly")
                        continue
                    r = bench_problem(lib, builder, nt, 1, a.mpc_reps, instr=True)
                    print(f"{key} {lib} nt={nt}: {a.mpc_reps} MPC iterations instrumented ({r['mpc_ms']:.1f} ms median under valgrind)")
        return 0
    threads = [int(t) for t in a.threads.split(",")]
    problems = {
        "reach22": ("reach (talos-wb22, 100 knots)", build_reach22),
        "walk14": ("walk (talos-legs14, 150 knots)", build_walk),
        "reach6": ("reach6 no collision (talos-arm6, 100 knots)", build_reach6),
    }
    models = os.path.join(ROOT, "target", "anchors", "models")
    rows = []
    print(f"crocoddyl vs memmo {memmo.__version__}; load average {os.getloadavg()[0]:.2f}")
    print(f"{'problem':46} {'nt':>2} {'croc cold ms (it)':>18} {'memmo cold ms (it)':>19} {'ratio':>6} {'croc mpc ms':>11} {'memmo mpc ms':>12} {'ratio':>6}")
    for key in a.problems.split(","):
        for nt in threads:
            best = lambda runs: min(runs, key=lambda r: r["mpc_ms"]) | {"cold_ms": min(r["cold_ms"] for r in runs)}  # noqa: E731
            cs, ms = [], []
            skipped = None
            for _ in range(max(1, a.rounds)):
                if key == "avoid6":
                    label = "avoid with collision (talos-arm6, 100 knots)"
                    c = croc_reach6_collision(nt, models)
                    try:
                        m = bench_problem("memmo", memmo_avoid_arm6, nt, a.cold_reps, a.mpc_reps)
                    except RuntimeError as e:
                        skipped = f"skipped: {e}"
                        break
                    if c is None:
                        skipped = "skipped: build the anchor (bash ../shared/anchors/build_croc_reach6.sh)"
                        break
                else:
                    label, builder = problems[key]
                    c = bench_problem("croc", builder, nt, a.cold_reps, a.mpc_reps)
                    m = bench_problem("memmo", builder, nt, a.cold_reps, a.mpc_reps)
                cs.append(c)
                ms.append(m)
            if skipped:
                print(f"{label:46} {nt:>2}  {skipped}")
                continue
            c, m = best(cs), best(ms)
            rc, rm = m["cold_ms"] / c["cold_ms"], m["mpc_ms"] / c["mpc_ms"]
            rows.append((label, nt, rc, rm))
            print(
                f"{label:46} {nt:>2} {c['cold_ms']:>12.1f} ({c['iters']:>3}) {m['cold_ms']:>13.1f} ({m['iters']:>3}) {rc:>6.2f} "
                f"{c['mpc_ms']:>11.2f} {m['mpc_ms']:>12.2f} {rm:>6.2f}"
            )
            sys.stdout.flush()
    if not rows:
        print("no problem could be benchmarked")
        return 1
    print(f"worst cold-solve ratio memmo/crocoddyl: {max(r[2] for r in rows):.2f}")
    print(f"worst ratio memmo/crocoddyl: {max(r[3] for r in rows):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
