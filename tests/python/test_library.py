"""`memmo build-library` / `memmo.build_library`: the library file, determinism across worker
counts and resume, resume after a kill without redoing finished tasks, CLI error paths; `--n`
counts successful trajectories (issue 13 section 1): the failed attempts stay recorded, targets
no plan can reach are rejected before planning, `--max-attempts` bounds the draw."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import memmo

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

MEMMO = os.path.join(os.path.dirname(sys.executable), "memmo")


def cli(*args, timeout=600):
    return subprocess.run([MEMMO, *args], capture_output=True, text=True, timeout=timeout)


def read(path):
    t = pq.read_table(path)
    return t.to_pydict(), {k.decode(): v.decode() for k, v in (t.schema.metadata or {}).items()}


def test_build_library_file_and_metadata(tmp_path):
    out = tmp_path / "lib.parquet"
    r = cli("build-library", "--model", "talos-arm6", "--n", "10", "--seed", "3", "--workers", "2", "--out", str(out), "--json", "--no-progress")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    # --n counts successful trajectories; the failed attempts are rows too
    m = s["attempts"]
    assert s["n"] == 10 and s["ok"] == 10 and s["ran"] == m and s["ok"] + sum(s["failed"].values()) == m
    assert 10 < m <= 30 and s["max_attempts"] == 30
    assert not (tmp_path / "lib.parquet.shards").exists()
    cols, meta = read(out)
    assert cols["id"] == list(range(m))
    assert cols["status"][-1] == "ok" and cols["status"].count("ok") == 10
    assert json.loads(meta["n"]) == 10 and json.loads(meta["attempts"]) == m and json.loads(meta["ok"]) == 10
    # the memory uses the successful rows only
    assert len(memmo.Memory.open(str(out))) == 10
    for k in ("model", "model_hash", "ocp", "dt", "T", "nx", "nu", "obstacle", "generator", "seed"):
        assert any(k in key for key in meta), (k, list(meta))
    assert "talos-arm6" in json.dumps(meta)
    for i in range(m):
        if cols["status"][i] == "ok":
            xs = np.array(cols["xs"][i])
            us = np.array(cols["us"][i])
            assert xs.shape == (101, 12) and us.shape == (100, 6)
            # the cost of (xs, us) under the avoid OCP the library was planned for
            assert cols["cost"][i] is not None and np.isfinite(cols["cost"][i]) and cols["cost"][i] > 0
            assert cols["min_clearance"][i] >= 0.01 - 1e-9
        else:
            assert cols["xs"][i] is None and cols["status"][i]
    # theta inside the default box
    th = np.array(cols["theta"])
    assert np.all(th >= [0.55, 0.05, -0.25]) and np.all(th <= [0.75, 0.55, 0.25])


def _ok_rows(path):
    cols, _ = read(path)
    return {i: (s, None if x is None else np.array(x)) for i, s, x in zip(cols["id"], cols["status"], cols["xs"])}


def test_same_library_for_any_worker_count(tmp_path):
    a = memmo.build_library("talos-arm6", str(tmp_path / "a.parquet"), n=9, seed=5, workers=1)
    b = memmo.build_library("talos-arm6", str(tmp_path / "b.parquet"), n=9, seed=5, workers=2)
    assert a["ok"] == b["ok"] == 9 and a["attempts"] == b["attempts"]
    assert a["inexact_rng"] == 0 and b["inexact_rng"] == 0
    ra, rb = _ok_rows(tmp_path / "a.parquet"), _ok_rows(tmp_path / "b.parquet")
    assert ra.keys() == rb.keys()
    for i in ra:
        assert ra[i][0] == rb[i][0]
        if ra[i][1] is not None:
            assert np.array_equal(ra[i][1], rb[i][1])


def test_resume_after_kill(tmp_path):
    n = 180
    out = tmp_path / "lib.parquet"
    shards = tmp_path / "lib.parquet.shards"
    args = ["build-library", "--model", "talos-arm6", "--n", str(n), "--seed", "2", "--workers", "2", "--out", str(out), "--no-progress", "--json"]
    p = subprocess.Popen([MEMMO, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    journal = shards / "journal.bin"
    t0 = time.time()
    while time.time() - t0 < 120:
        size = journal.stat().st_size if journal.exists() else 0
        n_shards = len(list(shards.glob("shard-*.parquet"))) if shards.exists() else 0
        if size > 200_000 or n_shards > 0:
            break
        if p.poll() is not None:
            break
        time.sleep(0.05)
    assert p.poll() is None, "the run finished before it could be killed"
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    assert not out.exists()
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    m = s["attempts"]
    assert s["resumed"] > 0 and s["ran"] < m and s["ok"] == n
    assert s["resumed"] + s["ran"] == m  # nothing done twice
    cols, _ = read(out)
    assert cols["id"] == list(range(m))
    # the resumed library equals a clean one (per-task seeds)
    clean = tmp_path / "clean.parquet"
    r2 = cli("build-library", "--model", "talos-arm6", "--n", str(n), "--seed", "2", "--workers", "2", "--out", str(clean), "--no-progress")
    assert r2.returncode == 0, r2.stderr
    ra, rb = _ok_rows(out), _ok_rows(clean)
    assert ra.keys() == rb.keys()
    same = sum(ra[i][0] == rb[i][0] and (ra[i][1] is None or np.array_equal(ra[i][1], rb[i][1])) for i in ra)
    assert same == m


def test_the_collision_threshold_is_recorded_and_used_by_the_cost_column(tmp_path):
    """Issue 13 section 5: the library OCP's collision cost starts 0.15 m from the pole's axis
    by default (thesis Sec. 7.4.2), 0.15 m of clearance with "surface"; the metadata records
    it and the cost column, the memory and the OCP rebuilt from the metadata use it."""
    axis, surface = tmp_path / "axis.parquet", tmp_path / "surface.parquet"
    memmo.build_library("talos-arm6", str(axis), n=6, seed=7, workers=2)
    memmo.build_library("talos-arm6", str(surface), n=6, seed=7, workers=2, collision_threshold="surface")
    (ca, ma), (cs, ms) = read(axis), read(surface)
    pa_, ps_ = json.loads(ma["ocp_params"]), json.loads(ms["ocp_params"])
    assert (pa_["collision_threshold"], ps_["collision_threshold"]) == ("axis", "surface")
    assert memmo.ocp.avoid(horizon=2, scenario=pa_).collision.threshold == pytest.approx(0.15)
    assert memmo.ocp.avoid(horizon=2, scenario=ps_).collision.threshold == pytest.approx(0.22)
    # the same plans (the threshold is the OCP's, not the planner's) ...
    assert ca["status"] == cs["status"] and ca["xs"] == cs["xs"]
    # ... costed with the wider barrier: never cheaper, dearer where the forearm comes within 0.22 m
    ok = [i for i, st in enumerate(ca["status"]) if st == "ok"]
    assert all(cs["cost"][i] >= ca["cost"][i] - 1e-9 * ca["cost"][i] for i in ok)
    assert any(cs["cost"][i] > ca["cost"][i] * (1 + 1e-6) for i in ok)
    for path, alpha in ((axis, 0.15), (surface, 0.22)):
        mem = memmo.Memory.open(str(path))
        assert mem.collision_alpha == pytest.approx(alpha)
    # the same output with the other threshold is another library
    with pytest.raises(RuntimeError, match="another run"):
        memmo.build_library("talos-arm6", str(axis), n=6, seed=7, workers=2, collision_threshold="surface")
    with pytest.raises(ValueError, match="'axis' or 'surface'"):
        memmo.build_library("talos-arm6", str(tmp_path / "x.parquet"), n=2, collision_threshold="centre")


def test_rerun_of_a_complete_library_does_nothing(tmp_path):
    out = tmp_path / "lib.parquet"
    a = memmo.build_library("talos-arm6", str(out), n=5, seed=1, workers=1)
    b = memmo.build_library("talos-arm6", str(out), n=5, seed=1, workers=1)
    assert b["ran"] == 0 and b["ok"] == a["ok"] == 5 and b["attempts"] == a["attempts"]


@pytest.mark.parametrize("args,needle", [
    (["--model", "talos-nope"], "unknown model"),
    (["--model", "talos-arm6", "--pole", "0.6"], "X,Y"),
    (["--model", "talos-arm6", "--n", "0"], "--n"),
    (["--model", "talos-arm6", "--n", "4", "--max-attempts", "3"], "--max-attempts 3 is below --n 4"),
    (["--model", "talos-arm6", "--workers", "0"], "workers"),
    (["--model", "talos-arm6", "--scenario", "dance"], "scenario"),
    (["--model", "talos-arm6", "--time-limit=-1"], "time limit"),
    (["--model", "talos-arm6", "--grid", "3,0,2"], "grid"),
    (["--model", "talos-arm6", "--pole", "0.05,0.25"], "half_sitting"),  # through the upper arm
    (["--model", "talos-arm6", "--simplify", "magic"], "simplify"),
    (["--model", "talos-arm6", "--collision-threshold", "centre"], "'axis' or 'surface'"),
    (["--model", "talos-arm6", "--start", "0,0,0"], "nq = 6"),
    (["--model", "talos-arm6", "--start", "0,0.0068,-1.07,1.01,-1.76,x"], "not a number"),
    # the forearm through the pole
    (["--model", "talos-arm6", "--start", "0,0.0068,-1.07,1.01,-1.76,-0.33", "--pole", "0.5,0.45"], "start configuration is not valid"),
    (["--model", "talos-wb22", "--start", ",".join(["0"] * 29)], "start configuration"),
])
def test_cli_bad_arguments(tmp_path, args, needle):
    r = cli("build-library", *args, "--out", str(tmp_path / "x.parquet"), timeout=60)
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]


def test_cli_corrupt_run_folder_and_output(tmp_path):
    out = tmp_path / "x.parquet"
    d = tmp_path / "x.parquet.shards"
    d.mkdir()
    (d / "run.json").write_text("{not json")
    r = cli("build-library", "--model", "talos-arm6", "--n", "4", "--out", str(out), timeout=60)
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1 and "run" in r.stderr
    r = cli("build-library", "--model", "talos-arm6", "--n", "4", "--out", str(tmp_path), timeout=60)
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1
    # a corrupt shard is set aside and its tasks are run again
    out2 = tmp_path / "y.parquet"
    d2 = tmp_path / "y.parquet.shards"
    r = cli("build-library", "--model", "talos-arm6", "--n", "4", "--out", str(out2), "--keep-shards", "--no-progress", timeout=120)
    assert r.returncode == 0, r.stderr
    shard = next(d2.glob("shard-*.parquet"))
    shard.write_bytes(b"garbage")
    out2.unlink()
    r = cli("build-library", "--model", "talos-arm6", "--n", "4", "--out", str(out2), "--no-progress", "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["ran"] == s["attempts"] and s["ok"] == 4


def test_interrupt_records_no_failure_and_resumes(tmp_path):
    n = 150
    out = tmp_path / "lib.parquet"
    shards = tmp_path / "lib.parquet.shards"
    args = ["build-library", "--model", "talos-arm6", "--n", str(n), "--seed", "4", "--workers", "2", "--out", str(out), "--no-progress", "--json"]
    p = subprocess.Popen([MEMMO, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    journal = shards / "journal.bin"
    t0 = time.time()
    while time.time() - t0 < 120 and p.poll() is None:
        if journal.exists() and journal.stat().st_size > 100_000:
            break
        time.sleep(0.02)
    assert p.poll() is None
    os.killpg(p.pid, signal.SIGINT)
    p.communicate(timeout=60)
    assert p.returncode != 0
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["resumed"] > 0 and s["resumed"] + s["ran"] == s["attempts"] and s["ok"] == n
    assert not any(k.startswith("error") for k in s["failed"]), s["failed"]


FORWARD = [0.0, 0.0068, -1.07, 1.01, -1.76, -0.33]  # arm forward, hand left of the pole


def test_library_from_a_start_configuration(tmp_path):
    out = tmp_path / "fwd.parquet"
    s = memmo.build_library("talos-arm6", str(out), n=8, seed=2, workers=2, start=FORWARD)
    assert s["ok"] == 8
    cols, meta = read(out)
    assert json.loads(meta["start"]) == FORWARD
    planner = memmo.ReachPlanner("talos-arm6", start=FORWARD)
    for i in range(s["attempts"]):
        if cols["status"][i] == "ok":
            xs = np.array(cols["xs"][i])
            # every path starts at rest at the start configuration and stays valid
            assert np.array_equal(xs[0], FORWARD + [0.0] * 6)
            assert all(planner.check(x[:6]) is None for x in xs[::10])
            assert np.array(cols["x0"][i]).tolist() == FORWARD + [0.0] * 6
    # the same command again does nothing; another start (or pole) is another library, refused
    again = memmo.build_library("talos-arm6", str(out), n=8, seed=2, workers=2, start=FORWARD)
    assert again["ran"] == 0 and again["ok"] == s["ok"]
    for other in ([], ["--pole", "0.6,0.25", "--start", ",".join(map(str, FORWARD))]):
        r = cli("build-library", "--model", "talos-arm6", "--n", "8", "--seed", "2", *other, "--out", str(out), "--no-progress")
        assert r.returncode != 0 and "another run" in r.stderr, r.stderr
    assert read(out)[0]["xs"] == cols["xs"]  # nothing lost


def test_max_attempts_exhausted_says_how_many_succeeded(tmp_path):
    out = tmp_path / "lib.parquet"
    # a box inside the pole: no target can be reached, none is planned
    r = cli("build-library", "--model", "talos-arm6", "--n", "3", "--max-attempts", "7", "--box", "0.59,0.29,-0.1,0.61,0.31,0.1", "--out", str(out), "--no-progress", timeout=120)
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "only 0 of the 3 trajectories asked for succeeded in 7 attempts (--max-attempts 7)" in lines[0], lines[0]
    cols, meta = read(out)
    assert cols["id"] == list(range(7)) and set(cols["status"]) == {"rejected:inside_pole"}
    assert json.loads(meta["rejected"]) == {"inside_pole": 7}


def test_targets_rejected_before_planning_are_those_the_planner_cannot_reach(tmp_path):
    out = tmp_path / "lib.parquet"
    # a box around the pole (the mesh model rejects targets within 5.4 cm of its axis)
    s = memmo.build_library("talos-arm6", str(out), n=2, seed=3, workers=2, box=[0.53, 0.23, -0.1, 0.67, 0.37, 0.1], max_attempts=80)
    cols, meta = read(out)
    rejected = [i for i, st in enumerate(cols["status"]) if st.startswith("rejected:")]
    assert rejected and s["rejected"] == len(rejected) and s["failed"]["rejected:inside_pole"] == len(rejected)
    assert json.loads(meta["rejected"]) == {"inside_pole": len(rejected)}
    assert all(cols["planner_time_s"][i] is None for i in rejected)  # never planned
    # the planner itself finds no valid goal for them (the test is a necessary condition)
    planner = memmo.ReachPlanner("talos-arm6")
    for i in rejected[:4]:
        assert planner.plan(cols["theta"][i])["status"] in ("goal_in_collision", "ik_failed"), cols["theta"][i]
