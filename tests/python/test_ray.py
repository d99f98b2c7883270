"""`memmo build-library --ray` (issue 14 section 2): the same rows as the process pool for the
same seed, a Ray worker killed mid-task has its task retried (the row is the pool's), a Ray
build whose driver is killed resumes without losing or redoing a task, and an unreachable
address is a one-line error within seconds. Short: one local Ray instance per build."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import psutil
import pyarrow.parquet as pq
import pytest
import ray  # noqa: F401  (pinned in requirements.txt: missing, the module fails, no skip)


MEMMO = os.path.join(os.path.dirname(sys.executable), "memmo")
N, SEED = 5, 7
BASE = ["build-library", "--model", "talos-arm6", "--n", str(N), "--seed", str(SEED), "--no-progress", "--json"]


def cli(*args, env=None, timeout=180):
    e = dict(os.environ, **(env or {}))
    return subprocess.run([MEMMO, *args], capture_output=True, text=True, timeout=timeout, env=e)


def rows(path):
    t = pq.read_table(path).to_pydict()
    return {i: (s, None if x is None else np.array(x)) for i, s, x in zip(t["id"], t["status"], t["xs"])}


def same_rows(a, b):
    ra, rb = rows(a), rows(b)
    assert sorted(ra) == list(range(len(ra))), "ids are 0..rows, each once"
    assert ra.keys() == rb.keys()
    for i in ra:
        assert ra[i][0] == rb[i][0], (i, ra[i][0], rb[i][0])
        assert (ra[i][1] is None) == (rb[i][1] is None) and (ra[i][1] is None or np.array_equal(ra[i][1], rb[i][1])), i


@pytest.fixture(scope="module")
def pool_library(tmp_path_factory):
    out = tmp_path_factory.mktemp("pool") / "pool.parquet"
    r = cli(*BASE, "--workers", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


def test_ray_rows_equal_the_pool_and_a_crashed_worker_is_retried(tmp_path, pool_library):
    out = tmp_path / "ray.parquet"
    marker = tmp_path / "crashed"
    # task 1 (planned: arm6 targets of this seed are reachable) kills its Ray worker once
    r = cli(*BASE, "--ray", "--workers", "2", "--out", str(out), env={"MEMMO_RAY_FAULT": f"crash:1:{marker}"})
    assert r.returncode == 0, r.stderr
    assert marker.exists(), "the fault did not fire: the retry is untested"
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["ok"] == N and s["inexact_rng"] == 0
    same_rows(out, pool_library)
    assert not any(st.startswith("error:worker_died") for st, _ in rows(out).values())


def test_ray_build_killed_and_resumed_loses_and_redoes_nothing(tmp_path):
    # enough tasks that the driver can be killed between its first frames and the end
    base = ["build-library", "--model", "talos-arm6", "--n", "60", "--seed", str(SEED), "--no-progress", "--json"]
    pool = tmp_path / "pool.parquet"
    r = cli(*base, "--workers", "2", "--out", str(pool))
    assert r.returncode == 0, r.stderr
    out = tmp_path / "ray.parquet"
    shards = tmp_path / "ray.parquet.shards"
    args = [*base, "--ray", "--workers", "2", "--out", str(out)]
    p = subprocess.Popen([MEMMO, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    journal = shards / "journal.bin"
    t0 = time.time()
    while time.time() - t0 < 90 and p.poll() is None:
        if journal.exists() and journal.stat().st_size > 40_000:  # a few whole arm6 frames
            break
        time.sleep(0.01)
    assert p.poll() is None, "the run finished before it could be killed: " + p.stderr.read().decode()[-500:]
    kids = psutil.Process(p.pid).children(recursive=True)
    assert kids, "no bridge process"
    p.send_signal(signal.SIGKILL)  # the driver only: the bridge and its Ray instance must follow
    p.wait()
    # the bridge and the local instance's core (GCS, raylet, workers) stop with it; Ray's
    # dashboard and runtime-env agents outlive the raylet by a while and are not waited for
    core = [k for k in kids if not k.name().startswith(("ray::DashboardAgent", "ray::RuntimeEnvAgent"))]
    _, alive = psutil.wait_procs(core, timeout=30)
    assert not alive, f"left running after the driver was killed: {[k.name() for k in alive]}"
    assert not out.exists()
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["resumed"] > 0 and s["resumed"] + s["ran"] == s["attempts"] and s["ok"] == 60
    same_rows(out, pool)


def test_unreachable_address_is_a_one_line_error_at_once(tmp_path):
    # a loopback port nothing listens on (never any other address: the network rules)
    import socket

    with socket.socket() as sk:
        sk.bind(("127.0.0.1", 0))
        port = sk.getsockname()[1]
    t = time.time()
    r = cli(*BASE, "--ray", f"127.0.0.1:{port}", "--out", str(tmp_path / "x.parquet"), timeout=30)
    dt = time.time() - t
    assert r.returncode != 0 and dt < 10, (r.returncode, dt)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("memmo: ") and "cannot reach a Ray cluster" in lines[0], r.stderr
    assert not (tmp_path / "x.parquet.shards").exists()
    r = cli(*BASE, "--ray", "http://head:1", "--out", str(tmp_path / "x.parquet"), timeout=30)
    assert r.returncode != 0 and "expected HOST:PORT" in r.stderr, r.stderr
