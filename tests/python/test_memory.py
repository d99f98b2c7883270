"""The memory of motion from Python and the command line: a real library (planner), the K-D
tree against brute force and scipy, refinement, the cost column, `memmo query`, `memmo grid`
(files, resume after a kill) and errors."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy.spatial import cKDTree

import memmo

MEMMO = os.path.join(os.path.dirname(sys.executable), "memmo")


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    out = tmp_path_factory.mktemp("memory") / "lib.parquet"
    s = memmo.build_library("talos-arm6", str(out), n=60, seed=5, workers=2)
    assert s["ok"] >= 30
    return str(out)


@pytest.fixture(scope="module")
def mem(library):
    return memmo.Memory.open(library)


def run(*args, timeout=300):
    return subprocess.run([MEMMO, *args], capture_output=True, text=True, timeout=timeout)


def ok_rows(library):
    lib = memmo.Library.open(library)
    rows = [lib.record(i) for i in lib.ids]
    return lib, [r for r in rows if r["status"] == "ok"]


def test_lookup_matches_brute_force_and_ckdtree(library, mem):
    lib, rows = ok_rows(library)
    thetas = np.array([r["theta"] for r in rows])
    ids = np.array([r["id"] for r in rows])
    tree = cKDTree(thetas)
    rng = np.random.default_rng(0)
    for q in rng.uniform([0.5, 0.0, -0.3], [0.8, 0.6, 0.3], size=(200, 3)):
        d = np.linalg.norm(thetas - q, axis=1)
        (nid, nd), = mem.nearest(q)
        assert nid == ids[np.argmin(d)] and abs(nd - d.min()) < 1e-12
        kd, ki = tree.query(q, k=4)
        got = mem.nearest(q, k=4)
        assert [g[0] for g in got] == list(ids[ki]) and np.allclose([g[1] for g in got], kd, atol=1e-12)
        idx = lib.index()
        assert idx.nearest(q)[0] == nid


def test_query_refines_the_neighbour(mem):
    for target in ([0.65, 0.45, 0.0], [0.6, 0.15, -0.1], [0.7, 0.3, 0.15]):
        r = mem.query(target)
        assert r.xs.shape == (101, 12) and r.us.shape == (100, 6)
        assert np.array_equal(r.xs[0], mem.x0)
        assert r.iterations == 2 and r.neighbour is not None
        assert set(r.timings) == {"lookup_s", "refine_s", "total_s"}
        raw = mem.warm_start_cost(r.neighbour, target)
        assert r.cost < raw
        # refine_iters=0 is the neighbour's own cost
        assert mem.query(target, refine_iters=0).cost == raw
        # the same refinement through Memory.refine from the stored trajectory
        xs, us = mem.trajectory(r.neighbour)
        again = mem.refine(target, xs, us, iters=2)
        assert again.cost == r.cost and np.array_equal(again.xs, r.xs)
    best = mem.query([0.65, 0.35, 0.0], k=3)
    assert len(best.candidates) == 3 and best.cost == min(c[2] for c in best.candidates)


def test_cost_column_is_the_avoid_cost(library, mem):
    _, rows = ok_rows(library)
    table = pq.read_table(library).to_pydict()
    by_id = dict(zip(table["id"], table["cost"]))
    planned = memmo.Memory.open(library, trajectory="planned")  # the cost column is the plan's
    for r in rows[:10]:
        c = planned.warm_start_cost(r["id"], r["theta"])
        assert r["cost"] == c == by_id[r["id"]]
    assert all(c is None for i, c, s in zip(table["id"], table["cost"], table["status"]) if s != "ok")


def test_static_solve_and_diagnostics(mem):
    target = [0.5, 0.45, 0.0]
    s = mem.solve_static(target, maxiter=100)
    assert s.converged and s.neighbour is None
    hand = mem.hand_position(s.xs[-1])
    assert np.linalg.norm(hand - target) < 0.05
    assert mem.min_clearance(s.xs) > 0.0
    assert mem.pole == (0.6, 0.3) and mem.meta["model"] == "talos-arm6"


def test_query_cli_prints_the_refined_summary(library, mem):
    p = run("query", "--library", library, "--target", "0.65,0.4,-0.05", "--k", "2")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    r = mem.query([0.65, 0.4, -0.05], k=2)
    assert out["neighbour"] == r.neighbour and out["cost"] == r.cost and out["iterations"] == 2
    assert out["xs_shape"] == [101, 12] and len(out["candidates"]) == 2
    assert {"lookup_s", "refine_s", "total_s"} <= set(out["timings"])
    full = json.loads(run("query", "--library", library, "--target", "0.65,0.4,-0.05", "--full").stdout)
    assert np.array(full["xs"]).shape == (101, 12)


GRID = ["--x", "0.65", "--y", "0.1:0.5:3", "--z", "-0.1:0.1:2", "--max-iter", "40"]


def grid_rows(path):
    with open(path) as f:
        head, *lines = f.read().splitlines()
    cols = head.split(",")
    t = cols.index("time_s")
    return [tuple(v for k, v in enumerate(line.split(",")) if k != t) for line in lines]


def test_grid_writes_its_files(library, tmp_path):
    out = tmp_path / "grid"
    p = run("grid", "--library", library, *GRID, "--out", str(out), "--no-progress")
    assert p.returncode == 0, p.stderr
    assert "static" in p.stdout and "memory" in p.stdout and "far succ" in p.stdout
    rows = grid_rows(out / "grid.csv")
    assert len(rows) == 12
    t = pq.read_table(out / "grid.parquet").to_pydict()
    assert len(t["target"]) == 12 and set(t["method"]) == {"static", "memory"}
    s = json.loads((out / "summary.json").read_text())
    for m in ("static", "memory"):
        assert {"success_rate", "mean_iterations", "near_side_success_rate", "far_side_success_rate", "reached_rate", "far_side_mean_iterations"} <= set(s[m])
        assert 0.0 <= s[m]["success_rate"] <= 1.0 and 0 < s[m]["mean_iterations"] <= 40
    # far side: y below the pole (the hand starts at y > 0.3)
    far = list(t["far_side"])
    assert far == [y < 0.3 + 1e-9 for y in t["y"]]
    assert s["grid"]["n_far"] == 4 and s["grid"]["n_near"] == 2
    png = (out / "grid.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    # every memory row names its neighbour; static rows do not
    assert all((n is not None) == (m == "memory") for n, m in zip(t["neighbour"], t["method"]))
    # the static rows are the Python static solves
    with open(out / "grid.csv") as f:
        rows = list(csv.DictReader(f))
    mem = memmo.Memory.open(library)
    for v in rows[:4]:
        target = [float(v["x"]), float(v["y"]), float(v["z"])]
        if v["method"] == "static":
            r = mem.solve_static(target, maxiter=40)
        else:
            # the memory's 2-iteration answer, then the solver from it
            m = mem.query(target, refine_iters=2)
            r = m if m.converged else mem.refine(target, m.xs, m.us, iters=38)
            assert int(v["neighbour"]) == m.neighbour
        assert float(v["cost"]) == r.cost
        assert (v["success"] == "true") == (r.converged and float(v["min_clearance"]) >= 0)
        assert v["reached"] == str(v["success"] == "true" and float(v["hand_distance"]) <= 0.05).lower()


def test_grid_resumes_after_a_kill(library, tmp_path):
    clean = tmp_path / "clean"
    assert run("grid", "--library", library, *GRID, "--out", str(clean), "--no-progress", "--no-plot", "--threads", "1").returncode == 0
    out = tmp_path / "killed"
    proc = subprocess.Popen([MEMMO, "grid", "--library", library, *GRID, "--out", str(out), "--no-progress", "--no-plot", "--threads", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    journal = out / "journal.csv"
    deadline = time.time() + 120
    while time.time() < deadline:
        if journal.exists() and len(journal.read_text().splitlines()) >= 4:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "grid.csv").exists()
    p = run("grid", "--library", library, *GRID, "--out", str(out), "--no-progress", "--no-plot", "--threads", "1")
    assert p.returncode == 0, p.stderr
    assert "resumed" in p.stdout
    assert grid_rows(out / "grid.csv") == grid_rows(clean / "grid.csv")
    assert not journal.exists()


def test_python_run_grid(library, tmp_path):
    s = memmo.run_grid(library, str(tmp_path / "g"), y="0.45", z="0.0", max_iter=30, plot=False)
    assert s["static"]["n"] == 1 and s["memory"]["n"] == 1


@pytest.mark.parametrize(
    "args",
    [
        ["query", "--library", "LIB", "--target", "0.6,0.3"],
        ["query", "--library", "LIB", "--target", "0.6,nan,0.1"],
        ["query", "--library", "LIB", "--target", "0.6,0.3,0.1", "--k", "0"],
        ["query", "--library", "/nonexistent.parquet", "--target", "0.6,0.3,0.1"],
        ["query", "--library", "CORRUPT", "--target", "0.6,0.3,0.1"],
        ["grid", "--library", "LIB", "--y", "0.1:0.5", "--out", "OUT"],
        ["grid", "--library", "LIB", "--y", "0.5:0.1:3", "--out", "OUT"],
        ["grid", "--library", "LIB", "--max-iter", "0", "--out", "OUT"],
        ["grid", "--library", "CORRUPT", "--out", "OUT"],
        ["grid", "--library", "LIB", "--pole", "0.6", "--out", "OUT"],
    ],
)
def test_cli_errors_are_one_line(library, tmp_path, args):
    corrupt = tmp_path / "corrupt.parquet"
    corrupt.write_bytes(b"PAR1" + os.urandom(200) + b"PAR1")
    subst = {"LIB": library, "CORRUPT": str(corrupt), "OUT": str(tmp_path / "o")}
    p = run(*[subst.get(a, a) for a in args])
    assert p.returncode != 0
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("memmo:"), p.stderr


def test_python_errors(library, mem, tmp_path):
    with pytest.raises(ValueError, match="target"):
        mem.query([0.6, 0.3])
    with pytest.raises(ValueError, match="finite"):
        mem.query([0.6, np.nan, 0.0])
    with pytest.raises(ValueError):
        mem.query([0.6, 0.3, 0.0], k=0)
    with pytest.raises(ValueError, match="x0"):
        mem.query([0.6, 0.3, 0.0], x0=np.zeros(5))
    with pytest.raises(KeyError):
        mem.trajectory(10**9)
    with pytest.raises(FileNotFoundError):
        memmo.Memory.open(str(tmp_path / "missing.parquet"))
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"not a parquet file")
    with pytest.raises(ValueError):
        memmo.Memory.open(str(bad))
    with pytest.raises(ValueError):
        memmo.Memory.open(library, scaling=[1.0, 1.0])
    # still answers
    assert mem.query([0.6, 0.3, 0.0]).cost > 0


def test_memory_gets_around_the_pole_where_the_static_start_is_stuck(tmp_path):
    """The thesis' finding (Fig. 7.3): from the arm-forward start (hand left of the pole), the
    static warm start stays in front of the pole for far-side targets, the memory's goes around."""
    lib = tmp_path / "fwd.parquet"
    forward = [0.0, 0.0068, -1.07, 1.01, -1.76, -0.33]
    s = memmo.build_library("talos-arm6", str(lib), n=150, seed=0, workers=2, start=forward)
    assert s["ok"] >= 80
    out = tmp_path / "grid"
    p = run("grid", "--library", str(lib), "--y", "0.1:0.5:9", "--z", "-0.2:0.2:5", "--out", str(out), "--no-progress", "--no-plot")
    assert p.returncode == 0, p.stderr
    summary = json.loads((out / "summary.json").read_text())
    st, me = summary["static"], summary["memory"]
    assert summary["grid"]["n_far"] == 25
    assert st["far_side_around_rate"] <= 0.7, st  # the local minimum in front of the pole exists
    assert me["far_side_around_rate"] >= st["far_side_around_rate"] + 0.3, (st, me)
    assert me["far_side_mean_hand_distance"] < st["far_side_mean_hand_distance"] - 0.03, (st, me)
    with open(out / "grid.csv") as f:
        rows = list(csv.DictReader(f))
    by = {(r["target"], r["method"]): r for r in rows}
    stuck_static = [t for (t, m), r in by.items() if m == "static" and r["far_side"] == "true" and r["around"] == "false"]
    # where the memory went around and the static start did not, it mostly found the lower cost
    # (not always: some of those solves stop at the 100-iteration cap)
    better = [t for t in stuck_static if by[(t, "memory")]["around"] == "true"]
    assert len(better) >= 5
    assert sum(float(by[(t, "memory")]["cost"]) < float(by[(t, "static")]["cost"]) for t in better) > 0.5 * len(better)
    # "around" is what the final hand position says
    for r in rows:
        across = float(r["hand_y"]) < summary["grid"]["pole"][1]  # the hand starts at y > 0.3
        assert (r["around"] == "true") == (across and float(r["min_clearance"]) >= 0)


def test_threads_per_refinement_give_the_same_answer(library, mem):
    two = memmo.Memory.open(library, threads=2)
    for target in ([0.65, 0.4, -0.05], [0.62, 0.15, 0.1], [0.7, 0.3, 0.0]):
        a, b = mem.query(target), two.query(target)
        assert a.neighbour == b.neighbour and a.cost == b.cost
        assert np.array_equal(a.xs, b.xs) and np.array_equal(a.us, b.us)


def _solve_with_threads(nt, target, xs, us, lib_x0, alphas=None):
    o = memmo.ocp.avoid(target=target, x0=lib_x0)
    o.problem.nthreads = nt
    s = memmo.SolverFDDP(o.problem)
    if alphas is not None:
        s.alphas = alphas
    steps = []
    s.set_callbacks([lambda d: steps.append(d["step"])])
    conv = s.solve(xs, us, 4, False)
    return dict(conv=conv, iter=s.iter, cost=s.cost, stop=s.stop, step=s.step_length, ffeas=s.ffeas, steps=steps,
                xs=np.array(s.xs), us=np.array(s.us), K=s.riccati_gain(), Kr=s.target_sensitivity("hand"))


def test_thread_count_changes_nothing_along_the_line_search(mem):
    """The knots evaluated on 1, 2 or 3 threads: iterates, counters, step lengths, gains and
    the target sensitivity (which reads the knots' derivatives) are the same, on short and long
    backtracks and when every step is rejected."""
    steps = set()
    cases = [([0.65, 0.2, 0.05], 0.0, None), ([0.6, 0.45, 0.1], 0.0, None), ([0.7, 0.15, -0.1], 0.0, None),
             ([0.65, 0.2, 0.05], 1e5, None), ([0.6, 0.45, 0.1], 1e5, None),
             ([0.65, 0.3, 0.0], 1e5, [1.0, 0.5, 0.25, 0.125, 0.0625])]  # every step rejected
    for target, offset, alphas in cases:
        target = np.array(target)
        i, _ = mem.nearest(target, 1)[0]
        xs, us = (list(map(np.array, v)) for v in mem.trajectory(i))
        xs[0] = mem.x0.copy()
        us = [u + offset for u in us]
        runs = [_solve_with_threads(nt, mem.world_target(target), xs, us, mem.x0, alphas) for nt in (1, 2, 3)]
        steps.update(runs[0]["steps"])
        for r in runs[1:]:
            for k in ("conv", "iter", "cost", "stop", "step", "ffeas", "steps"):
                assert r[k] == runs[0][k], (k, target, offset)
            for k in ("xs", "us", "K", "Kr"):
                assert np.array_equal(r[k], runs[0][k]), (k, target, offset)
    # full steps, backtracks and a line search that takes no step (1/16: the last alpha)
    assert {1.0, 0.5, 0.0625} <= steps and steps & {0.25, 0.03125, 0.015625}, steps


def test_a_forked_child_can_use_a_threaded_memory(library):
    """The knot workers do not survive fork(): a child runs the knots on its calling thread."""
    two = memmo.Memory.open(library, threads=2)
    expected = two.query([0.65, 0.4, -0.05]).cost
    pid = os.fork()
    if pid == 0:
        ok = False
        try:
            ok = two.query([0.65, 0.4, -0.05]).cost == expected
        finally:
            os._exit(0 if ok else 3)
    deadline = time.time() + 60
    while time.time() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, status
            return
        time.sleep(0.05)
    os.kill(pid, signal.SIGKILL)
    pytest.fail("the forked child hung")


def opt_rows(library):
    t = pq.read_table(library).to_pydict()
    return [{k: t[k][i] for k in t} for i in range(len(t["id"])) if t["status"][i] == "ok"]


def test_optimised_trajectories_converged_collision_free_and_cheaper(library, mem):
    """`--optimize` (default): each plan solved to convergence with the library's OCP for its own
    target; stored next to the plan, collision-free, cheaper, and what the memory returns."""
    rows = opt_rows(library)
    meta = memmo.Library.open(library).meta
    assert meta["ocp_params"]["collision_threshold"] == "axis" and meta["extra"]["optimization"]["max_iter"] == 500
    done = [r for r in rows if r["opt_status"] == "ok"]
    # the rest converged too, but with the fingertips on the pole (the OCP's forearm capsule
    # ends at the wrist): measured 65 % kept on seed 3, README
    assert len(done) >= 0.5 * len(rows), [r["opt_status"] for r in rows]
    assert mem.stored_trajectory == "optimized" and mem.optimized_count == len(done)
    planned = memmo.Memory.open(library, trajectory="planned")
    assert planned.optimized_count == 0
    for r in done:
        xs, us = np.array(r["xs_opt"]), np.array(r["us_opt"])
        assert xs.shape == (101, 12) and us.shape == (100, 6) and 1 <= r["opt_iterations"] <= 500
        assert r["cost_opt"] < r["cost"], r  # lower cost than the plan under the library's OCP
        assert r["opt_min_clearance"] >= 0.01 - 1e-9 and mem.min_clearance(xs) > 0.0  # collision-free
        mx, mu = mem.trajectory(r["id"])
        assert np.array_equal(mx, xs) and np.array_equal(mu, us)
        px, _ = planned.trajectory(r["id"])
        assert np.array_equal(px, np.array(r["xs"]))  # the plan is kept too
    for r in done[:5]:
        # the solver's stopping test holds at once from the stored optimum, at its cost
        again = mem.refine(r["theta"], np.array(r["xs_opt"]), np.array(r["us_opt"]), iters=3)
        assert again.converged and again.iterations <= 2, (again.iterations, again.stop)
        assert abs(again.cost - r["cost_opt"]) <= 1e-6 * r["cost_opt"]
        assert abs(mem.warm_start_cost(r["id"], r["theta"]) - r["cost_opt"]) <= 1e-9 * r["cost_opt"]
    for r in rows:
        if r["opt_status"] != "ok":  # a failed optimisation keeps the plan and says why
            why = r["opt_status"].split(":")[0].split("@")[0]
            assert r["xs_opt"] is None and why in ("not_converged", "collision", "self_collision", "error"), r["opt_status"]
            assert np.array_equal(mem.trajectory(r["id"])[0], np.array(r["xs"]))


def test_the_optimised_memory_beats_the_planned_one_on_a_small_grid(library, tmp_path):
    grid = ["--x", "0.65", "--y", "0.1:0.5:5", "--z", "-0.1:0.1:3", "--max-iter", "100", "--no-progress", "--no-plot"]
    means = {}
    for t in ("planned", "optimized"):
        p = run("grid", "--library", library, *grid, "--trajectory", t, "--out", str(tmp_path / t))
        assert p.returncode == 0, p.stderr
        s = json.loads((tmp_path / t / "summary.json").read_text())
        assert s["grid"]["memory_trajectory"] == t
        means[t] = s["memory"]["mean_iterations"]
    assert means["optimized"] < means["planned"], means


def test_an_optimisation_that_cannot_converge_keeps_the_plan(tmp_path):
    """Bad input: an iteration cap no solve can converge in; every row records the failed
    optimisation with its reason and keeps its planned trajectory, which the memory returns."""
    lib = tmp_path / "cap.parquet"
    s = memmo.build_library("talos-arm6", str(lib), n=4, seed=5, workers=1, optimize_max_iter=1)
    assert s["optimized"] == 0 and s["optimization_failed"] == {"not_converged": s["ok"]}, s
    rows = opt_rows(str(lib))
    assert all(r["opt_status"] == "not_converged:1" and r["xs_opt"] is None and r["xs"] is not None for r in rows)
    m = memmo.Memory.open(str(lib))
    assert m.optimized_count == 0 and len(m) == len(rows)
    none = tmp_path / "none.parquet"
    s = memmo.build_library("talos-arm6", str(none), n=4, seed=5, workers=1, optimize=False)
    assert s["optimized"] == 0 and s["optimization_failed"] == {}
    assert all(r["opt_status"] is None for r in opt_rows(str(none)))
    for cap in (0, 1001):
        with pytest.raises(ValueError, match="--optimize-max-iter must be in 1..=1000"):
            memmo.build_library("talos-arm6", str(tmp_path / "x.parquet"), n=2, optimize_max_iter=cap)
    assert not (tmp_path / "x.parquet").exists()
    p = run("build-library", "--model", "talos-legs14", "--scenario", "walk", "--optimize", "--out", str(tmp_path / "w.parquet"))
    assert p.returncode != 0 and "--optimize is for the planned scenarios" in p.stderr, p.stderr

