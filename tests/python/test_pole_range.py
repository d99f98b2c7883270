"""A library over a range of pole positions (issue 14 section 1): each task draws its own pole,
the task key is (target, pole x, pole y), the memory is queried with the current pole and
refines with it, the grid runs at a pole no task had; bad ranges and mismatched queries are
one-line errors."""

import json
import os
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

import memmo

MEMMO = os.path.join(os.path.dirname(sys.executable), "memmo")
RANGE = ((0.5, 0.7), (0.2, 0.4))


PLAN_WITH_POLE = """
import sys, json, os, memmo
key, task = json.loads(sys.argv[1]), int(sys.argv[2])
r = memmo.ReachPlanner("talos-arm6", pole=tuple(key[3:]), seed=4).plan(key[:3], task_id=task)
print(json.dumps([r["status"], r["stats"]["rng_exact"], None if r["xs"] is None else r["xs"].tolist()]))
sys.stdout.flush(); os._exit(0)
"""


def run(*args, timeout=600):
    return subprocess.run([MEMMO, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def libs(tmp_path_factory):
    d = tmp_path_factory.mktemp("pole_range")
    ranged, plain = d / "ranged.parquet", d / "plain.parquet"
    s = memmo.build_library("talos-arm6", str(ranged), n=16, seed=4, workers=2, pole_range=RANGE)
    assert s["ok"] == 16 and s["inexact_rng"] == 0
    p = memmo.build_library("talos-arm6", str(plain), n=4, seed=4, workers=2)
    assert p["ok"] == 4
    return str(ranged), str(plain)


def test_each_task_draws_its_pole_and_plans_around_it(libs):
    ranged, plain = libs
    t = pq.read_table(ranged)
    cols = t.to_pydict()
    meta = {k.decode(): v.decode() for k, v in t.schema.metadata.items()}
    assert json.loads(meta["theta_dim"]) == 5
    obstacle = json.loads(meta["obstacle"])
    assert obstacle["range"] == {"x": list(RANGE[0]), "y": list(RANGE[1])}
    assert (obstacle["x"], obstacle["y"]) == pytest.approx((0.6, 0.3))
    th = np.array(cols["theta"])
    assert th.shape[1] == 5
    assert np.all((th[:, 3] >= 0.5) & (th[:, 3] <= 0.7) & (th[:, 4] >= 0.2) & (th[:, 4] <= 0.4))
    assert len({(a, b) for a, b in th[:, 3:]}) == len(th)  # one pole per task
    # the targets are the plain library's (the poles come from their own stream of the seed)
    pt = np.array(pq.read_table(plain).to_pydict()["theta"])
    k = min(len(pt), len(th))
    np.testing.assert_array_equal(th[:k, :3], pt[:k])
    # each path was planned around its own pole: the planner with that pole gives the same row
    # (in a fresh process, where the task's OMPL random stream is exact, as in a worker)
    mem = memmo.Memory.open(ranged)
    ok = [i for i, st in enumerate(cols["status"]) if st == "ok"]
    for i in ok[:3]:
        r = subprocess.run([sys.executable, "-c", PLAN_WITH_POLE, json.dumps(list(th[i])), str(cols["id"][i])],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        status, exact, xs = json.loads(r.stdout.strip().splitlines()[-1])
        assert status == "ok" and exact, status
        np.testing.assert_array_equal(np.array(xs), np.array(cols["xs"][i]))
    # and its cost column is under that pole (not the range's centre: the two differ where the
    # forearm comes within the collision threshold of either pole)
    differ = 0
    planned = memmo.Memory.open(ranged, trajectory="planned")  # the cost column is the plan's
    for i in ok[:6]:
        c = planned.warm_start_cost(cols["id"][i], th[i, :3], pole=tuple(th[i, 3:]))
        assert cols["cost"][i] == c
        centre = planned.warm_start_cost(cols["id"][i], list(th[i, :3]) + [0.6, 0.3])
        differ += centre != c
    assert differ >= 1
    # the offline optimisation solved each row's OCP with the row's own pole: from the stored
    # optimum the solver stops at once under that pole, at the stored cost
    done = [i for i in ok if cols["opt_status"][i] == "ok"]
    assert len(done) >= 4, [cols["opt_status"][i] for i in ok]
    for i in done[:4]:
        xs, us = np.array(cols["xs_opt"][i]), np.array(cols["us_opt"][i])
        again = mem.refine(th[i, :3], xs, us, iters=3, pole=tuple(th[i, 3:]))
        assert again.converged and again.iterations <= 2, (again.iterations, again.stop)
        assert abs(again.cost - cols["cost_opt"][i]) <= 1e-6 * cols["cost_opt"][i]


def test_the_memory_is_queried_with_the_current_pole(libs):
    ranged, plain = libs
    mem = memmo.Memory.open(ranged)
    assert mem.pole_range == RANGE
    lib = memmo.Library.open(ranged)
    keys = {i: np.array(lib.record(i)["theta"]) for i in lib.ids if lib.record(i)["status"] == "ok"}
    rng = np.random.default_rng(1)
    for w in (1.0, 4.0):
        m = memmo.Memory.open(ranged, scaling=[1, 1, 1, w, w])
        for _ in range(20):
            q = np.concatenate([rng.uniform([0.55, 0.05, -0.25], [0.75, 0.55, 0.25]), rng.uniform([0.5, 0.2], [0.7, 0.4])])
            scale = np.array([1, 1, 1, w, w])
            best = min(keys, key=lambda i: np.linalg.norm(scale * (keys[i] - q)))
            assert m.nearest(q[:3], pole=tuple(q[3:]))[0][0] == best
            assert m.nearest(q)[0][0] == best
    # pole= and the 5-D key are the same query; the refinement has the query's pole
    target, pole = [0.62, 0.15, 0.05], (0.52, 0.33)
    a = mem.query(target, pole=pole)
    b = mem.query(target + list(pole))
    assert a.cost == b.cost and a.neighbour == b.neighbour
    xs, us = mem.trajectory(a.neighbour)
    at = memmo.Memory.open(ranged, pole=pole)
    assert at.query(target, pole=pole).cost == a.cost
    other = mem.refine(target, xs, us, iters=2, pole=(0.68, 0.22))
    same = mem.refine(target, xs, us, iters=2, pole=pole)
    assert same.cost == a.cost and other.cost != a.cost
    assert mem.pole == pytest.approx((0.6, 0.3))  # the memory's own pole is unchanged
    # the query CLI takes the pole
    p = run("query", "--library", ranged, "--target", "0.62,0.15,0.05", "--pole", "0.52,0.33")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["cost"] == a.cost and len(out["neighbour_theta"]) == 5


def test_mismatched_queries_are_errors(libs):
    ranged, plain = libs
    with pytest.raises(ValueError, match="needs the current pole position"):
        memmo.Memory.open(ranged).query([0.6, 0.3, 0.0])
    with pytest.raises(ValueError, match="no obstacle position"):
        memmo.Memory.open(plain).query([0.6, 0.3, 0.0], pole=(0.55, 0.3))
    p = run("query", "--library", plain, "--target", "0.6,0.3,0.0", "--pole", "0.55,0.3")
    assert p.returncode != 0 and "no obstacle position" in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("value,needle", [
    ("0.7:0.5,0.2:0.4", "the pole range is empty"),
    ("0.5:0.7,0.4:0.2", "the pole range is empty"),
    ("-0.1:0.7,-0.1:0.4", "overlaps the robot base"),
    ("0.5:0.7", "expected XMIN:XMAX,YMIN:YMAX"),
    ("a:b,0.2:0.4", "expected XMIN:XMAX,YMIN:YMAX"),
])
def test_bad_pole_ranges_are_one_line_errors(tmp_path, value, needle):
    p = run("build-library", "--model", "talos-arm6", "--pole-range", value, "--out", str(tmp_path / "x.parquet"), timeout=60)
    lines = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
    assert p.returncode != 0 and len(lines) == 1 and needle in lines[0], p.stderr
    assert not (tmp_path / "x.parquet").exists()
    with pytest.raises(ValueError, match="pole_range"):
        memmo.build_library("talos-arm6", str(tmp_path / "y.parquet"), n=2, pole_range=value)


def test_the_grid_runs_at_a_pole_no_task_had(libs, tmp_path):
    ranged, _ = libs
    summaries = {}
    for pole in ("0.55,0.25", "0.65,0.35"):
        out = tmp_path / pole
        p = run("grid", "--library", ranged, "--pole", pole, "--y", "0.15:0.45:3", "--z", "0.0", "--max-iter", "20",
                "--out", str(out), "--no-progress", "--no-plot")
        assert p.returncode == 0, p.stderr
        summaries[pole] = json.loads((out / "summary.json").read_text())
        assert summaries[pole]["grid"]["pole"] == pytest.approx([float(v) for v in pole.split(",")])
        rows = pq.read_table(out / "grid.parquet").to_pydict()
        # the memory's rows are the Python queries at that pole
        mem = memmo.Memory.open(ranged, pole=tuple(float(v) for v in pole.split(",")))
        for i, m in enumerate(rows["method"]):
            if m == "memory":
                target = [rows["x"][i], rows["y"][i], rows["z"][i]]
                q = mem.query(target, pole=tuple(float(v) for v in pole.split(",")))
                assert rows["neighbour"][i] == q.neighbour
    a, b = (summaries[k]["static"] for k in summaries)
    assert a != b  # the pole moved the OCP


def test_the_closed_loop_queries_a_pole_range_library_with_the_scenario_pole(libs, tmp_path):
    ranged, _ = libs
    s = memmo.run_mpc("avoid", tmp_path / "loop", model="talos-arm6", pole=(0.55, 0.3), latency="fixed:3", memory_latency="fixed:10",
                      duration=1.0, memory=ranged, plot=False)
    assert s["memory_queries"] == 10 and s["memory_answers"] == 10 and s["memory_errors"] == 0, s
    assert s["completed"] and s["arm_pole_contacts"] == 0, s
    # the keys the loop asked with carry the scenario's pole
    mem = pq.read_table(tmp_path / "loop" / "memory.parquet").to_pydict()
    assert len(mem["t_ask"]) == 10
    keys = np.array(mem["theta"])
    assert keys.shape == (10, 5)
    # arm6: the task frame is the base frame, the pole's world position
    assert np.allclose(keys[:, 3:], [0.55, 0.3], atol=1e-12), keys[:, 3:]
    # the target part follows the moving target (the y sinusoid of Sec. 7.4.2)
    assert np.ptp(keys[:, 1]) > 0.1 and np.allclose(keys[:, 0], keys[0, 0])
    # a pole outside the library's range is refused in one line
    r = run("mpc", "avoid", "--model", "talos-arm6", "--pole", "0.75,0.3", "--memory", ranged, "--duration", "0.1", "--out", str(tmp_path / "out"))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode != 0 and len(lines) == 1 and "outside the library's pole range" in lines[0], r.stderr
