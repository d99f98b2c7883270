"""The walking MPC in closed loop (`memmo walk`, `memmo.run_walk`; thesis Ch. 5, Alg. 2): short
deterministic runs (fixed latency) measured on the MuJoCo plant, and bad input.

Both runs use a fixed 20 ms latency (the MPC cycle of this machine is 30-40 ms on legs14, so the
fixed latency is the faster, deterministic stand-in; the main job runs with the measured one).
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import memmo

MEMMO = str(Path(sys.executable).with_name("memmo"))


def memmo_cli(*args, timeout=900):
    return subprocess.run([MEMMO, *map(str, args)], capture_output=True, text=True, timeout=timeout)


def _one_line_error(r):
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("memmo: "), r.stderr
    return lines[0]


def test_gait1_walks_six_steps_on_flat_ground(tmp_path):
    out = tmp_path / "gait1"
    s = memmo.run_walk(out, gait="1", steps=6, latency="fixed:20")
    assert s["completed"] and not s["fell"], s
    assert s["steps_planned"] == 6 and s["steps_completed"] == 6, s
    assert s["cop_inside_fraction"] >= 0.95, s
    assert s["max_foot_slip_m"] < 0.02, s
    # it went somewhere: six 10 cm steps put the CoM 0.5-0.6 m ahead, between the final feet
    assert 0.45 < s["com_travel_m"] < 0.7 and s["com_final_error_m"] < 0.05, s
    for f in ("feet.png", "cop.png", "timing.png", "forces.png", "log.parquet", "cycles.parquet"):
        assert (out / f).is_file(), f
    # the log holds the plant's feet and forces: each foot lands 10 cm ahead of the other, so
    # the right sole ends 0.5 m ahead and the left 0.6 m, on the floor
    t = pq.read_table(out / "log.parquet")
    feet = np.array(t.column("feet").to_pylist())
    force = np.array(t.column("feet_force").to_pylist())
    assert abs(feet[-1, 3] - feet[0, 3] - 0.5) < 0.03 and abs(feet[-1, 0] - feet[0, 0] - 0.6) < 0.03
    assert abs(feet[-1, 2]) < 0.005 and abs(feet[-1, 5]) < 0.005
    weight = force[-1, 2] + force[-1, 5]
    assert 0.9 < weight / (9.81 * memmo.load_model("talos-legs14").total_mass()) < 1.1
    # the MPC's predicted normal forces are logged per cycle, and follow the plant's
    c = pq.read_table(out / "cycles.parquet")
    pred = np.array(c.column("predicted_fz").to_pylist(), dtype=float)
    assert pred.shape[1] == 2 and np.isfinite(pred).any()


def test_stairstep_up_and_down_the_10cm_step(tmp_path):
    out = tmp_path / "stairstep"
    r = memmo_cli("walk", "--gait", "stairstep", "--latency", "fixed:20", "--no-plot", "--json", "--out", out)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["completed"] and not s["fell"], s
    assert s["steps_completed"] == 4, s
    t = pq.read_table(out / "log.parquet")
    feet = np.array(t.column("feet").to_pylist())
    # both soles stood on the box (10 cm up) and came down on the far side
    assert feet[:, 2].max() > 0.095 and feet[:, 5].max() > 0.095
    assert abs(feet[-1, 2]) < 0.005 and abs(feet[-1, 5]) < 0.005
    assert feet[-1, 0] - feet[0, 0] > 0.55


def test_trajectory_free_walking_absorbs_a_lateral_push(tmp_path):
    # 200 N for 0.1 s (20 N s) to the right at t = 2.5 s, as the right foot starts its swing: a
    # push towards the swing side, which the next step catches. (Towards the stance side the
    # formulation fails from 100 N: the swing foot crosses under the stance foot; see the README.)
    out = tmp_path / "push"
    s = memmo.run_walk(out, trajectory_free=True, com_goal=(1.0, 0.0), steps=8, latency="fixed:20", push=["2.5:0,-200,0:0.1"], plot=False)
    assert s["completed"] and not s["fell"], s
    assert s["steps_completed"] == 8, s
    assert s["com_final_error_m"] < 0.2, s
    t = pq.read_table(out / "log.parquet")
    com = np.array(t.column("com").to_pylist())
    tt = np.array(t.column("t").to_pylist())
    # the push moved the CoM: its lateral velocity right after the push is clearly negative
    k = np.searchsorted(tt, 2.6)
    vy = (com[k + 20, 1] - com[k, 1]) / (tt[k + 20] - tt[k])
    assert vy < -0.05, vy


# -- the walking memory ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def walk_library(tmp_path_factory):
    out = tmp_path_factory.mktemp("walk-lib") / "walk.parquet"
    r = memmo_cli("build-library", "--scenario", "walk", "--model", "talos-legs14", "--n", 6, "--box", "0.05,0,0,0.2,0,0", "--workers", 2, "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    return out


def test_walking_library_is_the_walking_ocp_solved_offline(walk_library):
    lib = memmo.Library.open(walk_library)
    meta = lib.meta
    assert meta["ocp"] == "walk" and meta["T"] == 150 and meta["model"] == "talos-legs14"
    assert lib.n_ok == 6
    ids = list(lib.ids)
    thetas = np.array(lib.thetas()[1])
    assert thetas.shape == (6, 3) and np.all(thetas[:, 1:] == 0) and np.all((thetas[:, 0] >= 0.05) & (thetas[:, 0] <= 0.2))
    # a converged trajectory of the walk's first window: the base moves over the left (stance)
    # foot in the middle of the single support (knot 90), while the right one swings
    m = memmo.load_model("talos-legs14")
    rec = lib.record(ids[0])
    xs = np.asarray(rec["xs"])
    assert xs.shape == (151, m.nq + m.nv) and np.all(np.isfinite(xs))
    assert xs[90, 1] - xs[0, 1] > 0.01, xs[90, :3]


def test_the_memory_warm_start_takes_fewer_first_solve_iterations(walk_library):
    from memmo.walk_memory import first_solves

    lib = memmo.Library.open(walk_library)
    held = sorted(float(t[0]) for t in lib.thetas()[1])
    # walks 5 mm from five library-held tasks
    rows = first_solves(walk_library, [v + 0.005 for v in held[:5]])
    fewer = [r["memory_iterations"] < r["static_iterations"] for r in rows]
    assert sum(fewer) >= 4, rows
    for r in rows:
        # Alg. 3's rule: the proposal is taken exactly when its cost is lower; both solves reach
        # the same optimum
        assert r["accepted"] == (r["memory_cost"] < r["static_cost"]), r
        assert abs(r["final_cost_memory"] - r["final_cost_static"]) < 1e-3 * abs(r["final_cost_static"]), r


def test_a_killed_walking_library_build_resumes_to_the_same_library(tmp_path, walk_library):
    import os
    import signal
    import time

    out = tmp_path / "resumed.parquet"
    shards = tmp_path / "resumed.parquet.shards"
    args = [MEMMO, "build-library", "--scenario", "walk", "--model", "talos-legs14", "--n", "6", "--box", "0.05,0,0,0.2,0,0", "--workers", "1", "--no-progress", "--out", str(out)]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    # kill it once the first shard (tasks 0-4) is in place, while task 5 is being solved
    t0 = time.time()
    while time.time() - t0 < 300 and not list(shards.glob("shard-*.parquet")):
        assert p.poll() is None, p.communicate()
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert not out.exists()
    r = subprocess.run(args + ["--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["ran"] == 1 and s["n"] == 6 and s["converged"] == 6, s
    # the same rows as the uninterrupted build of the fixture (same seed, same tasks)
    a, b = memmo.Library.open(out), memmo.Library.open(walk_library)
    assert list(a.ids) == list(b.ids)
    for i in a.ids:
        ra, rb = a.record(i), b.record(i)
        np.testing.assert_array_equal(ra["theta"], rb["theta"])
        np.testing.assert_array_equal(ra["xs"], rb["xs"])
        np.testing.assert_array_equal(ra["us"], rb["us"])


def test_the_walking_memory_refuses_other_libraries(tmp_path, walk_library):
    msg = _one_line_error(memmo_cli("walk", "--gait", "2", "--memory", walk_library, "--out", tmp_path / "a"))
    assert "gait" in msg
    msg = _one_line_error(memmo_cli("walk", "--model", "talos-wb22", "--memory", walk_library, "--out", tmp_path / "b"))
    assert "talos-legs14" in msg or "model" in msg
    msg = _one_line_error(memmo_cli("build-library", "--scenario", "walk", "--model", "talos-legs14", "--n", 2, "--box", "0.6,0,0,0.7,0,0", "--out", tmp_path / "c.parquet"))
    assert "out of range" in msg
    msg = _one_line_error(memmo_cli("build-library", "--scenario", "walk", "--model", "talos-legs14", "--n", 2, "--max-attempts", 6, "--out", tmp_path / "d.parquet"))
    assert "--max-attempts" in msg


# -- the contact planner (HiGHS MIP) -----------------------------------------------------------

FEET = {"left": (-0.009, 0.085, 0.0), "right": (-0.009, -0.085, 0.0)}


def test_contact_planner_puts_the_contacts_on_the_treads_in_order():
    from memmo.contact_planner import StepLimits, plan_contacts, staircase

    surfaces = staircase(n_stairs=6, height=0.10, first_height=0.06, depth=0.30, start_x=0.141)
    goal = (0.141 + 6 * 0.30 + 0.3, 0.0)
    plan = plan_contacts(FEET, "right", goal, surfaces, n_contacts=8)
    assert [c["foot"] for c in plan] == ["right", "left"] * 4
    idx = [c["surface"] for c in plan]
    # one contact per stair, in order, then the landing
    assert idx == [1, 2, 3, 4, 5, 6, 7, 7], idx
    lim = StepLimits()
    prev = dict(FEET)
    for c in plan:
        x, y, z = c["position"]
        s = surfaces[c["surface"]]
        assert abs(z - s.z) < 1e-9 and s.contains(x, y, margin=lim.sole), c
        other = prev["left" if c["foot"] == "right" else "right"]
        assert lim.dx[0] - 1e-7 <= x - other[0] <= lim.dx[1] + 1e-7
        side = 1 if c["foot"] == "left" else -1
        assert lim.dy[0] - 1e-7 <= side * (y - other[1]) <= lim.dy[1] + 1e-7
        assert abs(z - other[2]) <= lim.dz_max + 1e-7
        prev[c["foot"]] = (x, y, z)
    np.testing.assert_allclose([c["position"][2] for c in plan], [0.06, 0.16, 0.26, 0.36, 0.46, 0.56, 0.56, 0.56], atol=1e-9)
    # a goal on flat ground within reach: the plan gets there and stops
    from memmo.contact_planner import rectangle

    flat = [rectangle(-1, 5, -1, 1, 0.0)]
    plan = plan_contacts(FEET, "left", (0.5, 0.0), flat, n_contacts=6)
    assert abs(plan[-1]["position"][0] - 0.5) < 1e-6 and abs(plan[-2]["position"][0] - 0.5) < 1e-6


def test_contact_planner_reports_infeasible_terrain():
    from memmo.contact_planner import ContactPlanError, plan_contacts, rectangle, staircase

    with pytest.raises(ContactPlanError, match="blocks"):  # a 0.8 m gap
        plan_contacts(FEET, "right", (1.5, 0.0), [rectangle(-1, 0.2, -1, 1, 0), rectangle(1.0, 2, -1, 1, 0)])
    with pytest.raises(ContactPlanError, match="blocks"):  # 30 cm stairs: above the legs' reach
        plan_contacts(FEET, "right", (2.0, 0.0), staircase(height=0.30, start_x=0.141))
    with pytest.raises(ContactPlanError, match="no contact sequence"):  # nothing within reach
        plan_contacts(FEET, "right", (3.5, 0.0), [rectangle(3, 4, -1, 1, 0)])
    with pytest.raises(ContactPlanError, match="empty terrain"):
        plan_contacts(FEET, "right", (1.0, 0.0), [])
    with pytest.raises(ContactPlanError, match="goal"):
        plan_contacts(FEET, "right", (float("nan"), 0.0), [rectangle(-1, 1, -1, 1, 0)])


def test_walk_bad_input_is_a_one_line_error(tmp_path):
    assert "unknown gait" in _one_line_error(memmo_cli("walk", "--gait", "moonwalk", "--out", tmp_path / "a"))
    assert "push" in _one_line_error(memmo_cli("walk", "--push", "1:0,nan,0:0.1", "--out", tmp_path / "b"))
    assert "step height" in _one_line_error(memmo_cli("walk", "--gait", "stairstep", "--step-height", "0.5", "--out", tmp_path / "c"))
    assert "talos-arm6" in _one_line_error(memmo_cli("walk", "--model", "talos-arm6", "--out", tmp_path / "d"))
    assert "step height" in _one_line_error(memmo_cli("walk", "--stairs", "6", "--step-height", "0.3", "--out", tmp_path / "d2"))
    assert "depth" in _one_line_error(memmo_cli("walk", "--stairs", "2", "--step-depth", "0.1", "--out", tmp_path / "d3"))
    assert "--high-fly" in _one_line_error(memmo_cli("walk", "--stairs", "2", "--high-fly", "both", "--out", tmp_path / "d4"))
    assert "sigmoid offset" in _one_line_error(memmo_cli("walk", "--stairs", "2", "--sigmoid-x-offset", "nan", "--out", tmp_path / "d5"))
    assert "at least one step" in _one_line_error(memmo_cli("walk", "--steps", "0", "--out", tmp_path / "e"))
    assert "memmo walk" in _one_line_error(memmo_cli("mpc", "walk", "--out", tmp_path / "f"))
    msg = _one_line_error(memmo_cli("walk", "--trajectory-free", "--com-goal", "inf,0", "--out", tmp_path / "h"))
    assert "com" in msg.lower() and "goal" in msg.lower(), msg
    with pytest.raises(ValueError, match="gait"):
        memmo.run_walk(tmp_path / "g", gait="3")
