"""`memmo build-library` hardening seen from the CLI: one builder per run folder (the second
fails at once naming the holder's pid), shard folders it must not own, and a kill at an exact
point (``MEMMO_BUILDER_FAULT``, read by the builder only) followed by a resume equal to a clean
build. The Rust tests (library-builder/tests/hardening.rs) cover the other faults."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pq = pytest.importorskip("pyarrow.parquet")

MEMMO = os.path.join(os.path.dirname(sys.executable), "memmo")


def cli(*args, env=None, timeout=600):
    e = dict(os.environ)
    e.pop("MEMMO_BUILDER_FAULT", None)
    e.update(env or {})
    return subprocess.run([MEMMO, *args], capture_output=True, text=True, timeout=timeout, env=e)


def rows(path):
    t = pq.read_table(path).to_pydict()
    return [(i, s, None if x is None else np.array(x)) for i, s, x in zip(t["id"], t["status"], t["xs"])]


def same_rows(a, b):
    ra, rb = rows(a), rows(b)
    return len(ra) == len(rb) and all(
        x[0] == y[0] and x[1] == y[1] and ((x[2] is None and y[2] is None) or (x[2] is not None and y[2] is not None and np.array_equal(x[2], y[2])))
        for x, y in zip(ra, rb))


def test_second_builder_fails_at_once_naming_the_holder(tmp_path):
    out = tmp_path / "lib.parquet"
    args = ["build-library", "--model", "talos-arm6", "--n", "400", "--seed", "1", "--workers", "1", "--out", str(out), "--no-progress"]
    p = subprocess.Popen([MEMMO, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    lock = tmp_path / "lib.parquet.shards" / "builder.lock"
    try:
        deadline = time.time() + 120
        while time.time() < deadline and p.poll() is None:
            if lock.exists() and lock.read_text().strip() == str(p.pid) and (lock.parent / "run.json").exists():
                break
            time.sleep(0.02)
        assert p.poll() is None, "the first builder ended before the second started"
        r = cli(*args, timeout=60)
        assert r.returncode != 0
        lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
        assert len(lines) == 1 and f"pid {p.pid}" in lines[0], r.stderr
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def test_shard_folders_it_cannot_own_are_refused(tmp_path):
    out = tmp_path / "x.parquet"
    r = cli("build-library", "--model", "talos-arm6", "--n", "4", "--out", str(out), "--shard-dir", str(tmp_path), timeout=60)
    assert r.returncode != 0 and "holds the output" in r.stderr, r.stderr
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "data.parquet").write_bytes(b"somebody else's")
    r = cli("build-library", "--model", "talos-arm6", "--n", "4", "--out", str(out), "--shard-dir", str(foreign), timeout=60)
    assert r.returncode != 0 and "not a run folder" in r.stderr, r.stderr
    assert (foreign / "data.parquet").read_bytes() == b"somebody else's"
    assert not out.exists()


@pytest.mark.parametrize("fault", ["shard-renamed:1", "merge-written"])
def test_kill_at_an_exact_point_then_resume_equals_a_clean_build(tmp_path, fault):
    n = 9
    out = tmp_path / "lib.parquet"
    args = ["build-library", "--model", "talos-arm6", "--n", str(n), "--seed", "6", "--workers", "2", "--out", str(out), "--no-progress", "--json"]
    r = cli(*args, env={"MEMMO_BUILDER_FAULT": fault})
    assert r.returncode == -signal.SIGABRT, (r.returncode, r.stderr)
    assert not out.exists()
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["resumed"] > 0 and s["resumed"] + s["ran"] == s["attempts"] and s["ok"] == n
    clean = tmp_path / "clean.parquet"
    r = cli("build-library", "--model", "talos-arm6", "--n", str(n), "--seed", "6", "--workers", "2", "--out", str(clean), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert same_rows(out, clean)


def test_a_leftover_merge_file_is_removed_by_the_next_run(tmp_path):
    out = tmp_path / "lib.parquet"
    merging = tmp_path / "lib.parquet.merging"
    args = ["build-library", "--model", "talos-arm6", "--n", "4", "--seed", "6", "--workers", "2", "--out", str(out), "--no-progress"]
    r = cli(*args, env={"MEMMO_BUILDER_FAULT": "merge-written"})
    assert r.returncode == -signal.SIGABRT, (r.returncode, r.stderr)
    assert merging.is_file() and not out.exists()
    r = cli(*args, env={"MEMMO_BUILDER_FAULT": "run-locked"})
    assert r.returncode == -signal.SIGABRT, (r.returncode, r.stderr)
    assert not merging.exists() and not out.exists()
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    assert not merging.exists() and out.is_file()
