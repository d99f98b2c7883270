"""The scripts of examples/ (issue 17) run as a user runs them, in their short mode (--short),
from a folder outside the repository, with the venv's bin on PATH (memmo, memory-server)."""

import os
import re
import subprocess
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def run_example(name, tmp_path, *args):
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}:{os.environ['PATH']}")
    r = subprocess.run([sys.executable, EXAMPLES / name, "--short", *args], capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=900)
    assert r.returncode == 0, f"{name}: {r.stderr[-3000:]}"
    return r.stdout


def number(pattern, text):
    m = re.search(pattern, text)
    assert m, f"{pattern!r} not in {text!r}"
    return float(m.group(1))


def test_every_example_is_tested():
    tested = {"reach_fddp.py", "memory_warm_start.py", "memory_server_client.py", "closed_loop_avoid.py", "walking.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_reach_fddp(tmp_path):
    out = run_example("reach_fddp.py", tmp_path)
    assert "converged=True" in out
    assert number(r"distance ([0-9.]+) m", out) < 0.02
    assert re.search(r"Riccati gain K0: 22 x 56", out) and re.search(r"du0/dr\*: 22 x 3", out)


def test_memory_warm_start(tmp_path):
    out = run_example("memory_warm_start.py", tmp_path, "--out", tmp_path / "lib")
    assert number(r"library: (\d+) trajectories", out) == 200
    static = re.search(r"static\s+iterations\s+(\d+)\s+converged (\w+)\s+cost\s+([0-9.]+)", out)
    memory = re.search(r"memory\s+iterations\s+(\d+)\s+converged (\w+)\s+cost\s+([0-9.]+)", out)
    assert static and memory, out
    assert 0 < int(static.group(1)) <= 100 and 2 <= int(memory.group(1)) <= 100
    assert number(r"nearest library task: #\d+, ([0-9.]+) away", out) < 0.1


def test_memory_server_client(tmp_path):
    out = run_example("memory_server_client.py", tmp_path)
    assert "'status': 'SERVING'" in out and "('arm', 60)" in out
    assert "xs (101, 12)" in out
    m = re.search(r"accepted (True|False): memory cost ([0-9.]+) vs current ([0-9.]+)", out)
    assert m and (m.group(1) == "True") == (float(m.group(2)) < float(m.group(3)))


def test_closed_loop_avoid(tmp_path):
    out = run_example("closed_loop_avoid.py", tmp_path, "--out", tmp_path / "runs")
    for run in ("with-memory", "no-memory"):
        d = tmp_path / "runs" / run
        assert {"log.parquet", "summary.json", "joints.png", "tracking.png", "cost.png"} <= {p.name for p in d.iterdir()}
    assert number(r"with-memory .*memory answers (\d+)", out) > 0
    assert re.search(r"with-memory .*pole contacts 0", out) and re.search(r"no-memory .*pole contacts 0", out)


def test_walking(tmp_path):
    out = run_example("walking.py", tmp_path, "--out", tmp_path / "walk")
    assert "walked 2 of 2 steps" in out and "fell False" in out
    assert {"feet.png", "cop.png", "timing.png", "forces.png"} <= {p.name for p in (tmp_path / "walk").iterdir()}
