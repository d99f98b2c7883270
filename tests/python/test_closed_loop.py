"""The closed loop (`memmo mpc`, `memmo.run_mpc`, `memmo.MujocoPlant`): the MuJoCo plant against
Pinocchio, and short deterministic runs (fixed latencies) of the thesis' experiments measured on
the plant: standing through a push, Exp. A (without the Riccati gains the torques oscillate), the
obstacle MPC with and without the memory of motion (in process and from a memory-server), and
bad input.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pyarrow.parquet as pq
import pytest

import memmo
from conftest import pin_talos
from test_memory_server import Server, _server_binary

MEMMO = str(Path(sys.executable).with_name("memmo"))


def memmo_cli(*args, timeout=600):
    return subprocess.run([MEMMO, *map(str, args)], capture_output=True, text=True, timeout=timeout)


def summary_of(out):
    return json.loads((Path(out) / "summary.json").read_text())


@pytest.fixture(scope="module")
def arm_library(tmp_path_factory):
    """The main job's arm6 library around the pole (1000 tasks from half_sitting)."""
    out = tmp_path_factory.mktemp("loop-lib") / "arm6.parquet"
    r = memmo_cli("build-library", "--model", "talos-arm6", "--n", 1000, "--seed", 0, "--out", out, "--no-progress")
    assert r.returncode == 0, r.stderr
    return out


# -- the plant -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["talos-arm6", "talos-wb22", "talos-legs14"])
def test_plant_equals_pinocchio(name):
    plant = memmo.MujocoPlant(name, pole=(0.6, 0.3))
    pm = pin_talos(name)
    pd = pm.createData()
    rng = np.random.default_rng(3)
    assert abs(plant.total_mass() - pin.computeTotalMass(pm)) < 1e-9
    worst = 0.0
    for _ in range(30):
        if pm.nq != pm.nv:
            q = pin.randomConfiguration(pm, -np.ones(pm.nq), np.ones(pm.nq))
            q[3:7] /= np.linalg.norm(q[3:7])
        else:
            q = pin.randomConfiguration(pm)
        v = rng.normal(size=pm.nv)
        plant.set_state(np.concatenate([q, np.zeros(pm.nv)]))
        M = pin.crba(pm, pd, q)
        M = np.triu(M) + np.triu(M, 1).T
        g = pin.computeGeneralizedGravity(pm, pd, q)
        c = pin.centerOfMass(pm, pd, q)
        for ours, ref in ((plant.mass_matrix(), M), (plant.bias_forces(), g), (plant.center_of_mass(), c)):
            worst = max(worst, float(np.max(np.abs(ours - ref) / (1 + np.abs(ref)))))
        np.testing.assert_allclose(plant.state(), np.concatenate([q, np.zeros(pm.nv)]), atol=1e-14)
        if pm.nq == pm.nv:
            # fixed base: the bias forces at a velocity are Pinocchio's nonlinear effects
            plant.set_state(np.concatenate([q, v]))
            b = pin.nonLinearEffects(pm, pd, q, v)
            worst = max(worst, float(np.max(np.abs(plant.bias_forces() - b) / (1 + np.abs(b)))))
    assert worst < 1e-6, f"{name}: plant vs Pinocchio {worst:.2e}"


def test_plant_api_errors():
    plant = memmo.MujocoPlant("talos-arm6")
    with pytest.raises(ValueError):
        plant.set_state(np.zeros(3))
    with pytest.raises(ValueError):
        plant.step(np.zeros(2))
    with pytest.raises(KeyError):
        plant.body_position("no_such_link")
    with pytest.raises(KeyError):
        memmo.MujocoPlant("talos-nine")
    assert "<mujoco" in plant.to_xml()
    assert plant.nu == 6 and plant.nx == 12 and abs(plant.timestep - 5e-4) < 1e-15


# -- closed-loop runs (fixed latencies: deterministic) ---------------------------------------


def test_standing_through_a_lateral_push(tmp_path):
    s = memmo.run_mpc("stand", tmp_path / "stand", feedback="riccati", latency="fixed:20", duration=3.0, push=["1.0:0,50,0:0.1"], plot=False)
    assert s["completed"] and not s["fell"], s
    assert s["foot_slip_m"] < 0.01, s
    assert s["base_drop_m"] < 0.05, s


def test_exp_a_without_riccati_gains_the_torques_oscillate(tmp_path):
    out = {}
    for fb in ("riccati", "zoh"):
        out[fb] = memmo.run_mpc("reach", tmp_path / fb, feedback=fb, latency="fixed:15", duration=1.5, plot=fb == "zoh")
    r, z = out["riccati"], out["zoh"]
    assert not r["fell"], r
    assert z["fell"] or z["torque_oscillation"] > 3 * r["torque_oscillation"], (r["torque_oscillation"], z["torque_oscillation"])
    for f in ("joints.png", "tracking.png", "cost.png"):
        assert (tmp_path / "zoh" / f).stat().st_size > 10000


def _avoid(out, **kw):
    return memmo.run_mpc("avoid", out, model="talos-arm6", latency="fixed:3", memory_latency="fixed:10", duration=4.0, plot=False, **kw)


def test_avoid_with_memory_goes_around_the_pole_sooner(tmp_path, arm_library):
    without = _avoid(tmp_path / "without")
    with_mem = _avoid(tmp_path / "with", memory=str(arm_library))
    # without memory the hand stays in front of the pole for a clear part of the period
    assert without["stuck_fraction"] > 0.3, without
    # with it the MPC takes the memory's way around when the target crosses the pole
    assert with_mem["memory_accepted"] >= 1, with_mem
    assert with_mem["stuck_fraction"] < without["stuck_fraction"] - 0.1, (without["stuck_fraction"], with_mem["stuck_fraction"])
    for s in (without, with_mem):
        assert s["arm_pole_contacts"] == 0 and s["min_clearance_m"] > 0, s
        assert not s["fell"] and s["completed"]
    # the log is per plant step, with the memory's decisions on the steps they happened at
    t = pq.read_table(tmp_path / "with" / "log.parquet")
    assert t.num_rows == 8000
    for c in ("t", "q", "v", "tau", "target", "hand", "mpc_cost", "memory_cost", "accepted", "solve_ms"):
        assert c in t.column_names
    acc = [a for a in t.column("accepted").to_pylist() if a is not None]
    assert len(acc) == with_mem["memory_answers"] and sum(acc) == with_mem["memory_accepted"]
    mem = pq.read_table(tmp_path / "with" / "memory.parquet").to_pydict()
    assert len(mem["t_ask"]) == with_mem["memory_answers"]
    for a, m, c in zip(mem["accepted"], mem["memory_cost"], mem["current_cost"]):
        assert a == (m < c)


def test_avoid_with_a_memory_server(tmp_path, arm_library):
    srv = Server(_server_binary(), [f"arm={arm_library}"], "--workers", "1")
    try:
        s = memmo.run_mpc("avoid", tmp_path / "remote", model="talos-arm6", latency="fixed:3", memory_latency="fixed:10", duration=1.0,
                          memory_server=srv.addr, plot=False)
    finally:
        assert srv.terminate() == 0
    assert s["memory_queries"] == 10 and s["memory_answers"] == 10 and s["memory_errors"] == 0, s
    assert "memory-server" in s["memory"]


def test_an_unreachable_memory_server_is_reported_and_the_run_goes_on(tmp_path):
    r = memmo_cli("mpc", "avoid", "--model", "talos-arm6", "--latency", "fixed:3", "--duration", 0.3, "--memory-server", "127.0.0.1:1",
                  "--out", tmp_path / "u", "--no-plot")
    assert r.returncode == 0, r.stderr
    assert "unreachable" in r.stdout
    s = summary_of(tmp_path / "u")
    assert s["completed"] and s["memory"] is None and any("unreachable" in n for n in s["notes"])


# -- bad input --------------------------------------------------------------------------------


def _one_line_error(r):
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("memmo: "), r.stderr
    return lines[0]


def test_bad_input_is_a_one_line_error(tmp_path, arm_library):
    assert "unknown scenario" in _one_line_error(memmo_cli("mpc", "dance", "--out", tmp_path / "a"))
    assert "talos-nine" in _one_line_error(memmo_cli("mpc", "reach", "--model", "talos-nine", "--out", tmp_path / "b"))
    assert "latency" in _one_line_error(memmo_cli("mpc", "reach", "--latency", "soon", "--out", tmp_path / "c"))
    # a library of another model, or of another pole
    msg = _one_line_error(memmo_cli("mpc", "avoid", "--model", "talos-wb22", "--memory", arm_library, "--duration", 0.1, "--out", tmp_path / "d"))
    assert "talos-arm6" in msg
    msg = _one_line_error(memmo_cli("mpc", "avoid", "--model", "talos-arm6", "--pole", "0.5,0.2", "--memory", arm_library, "--duration", 0.1,
                                    "--out", tmp_path / "e"))
    assert "pole" in msg
    with pytest.raises(ValueError, match="scenario"):
        memmo.run_mpc("dance", tmp_path / "f")


def test_a_diverged_simulation_is_an_error_with_the_log_written(tmp_path):
    out = tmp_path / "diverged"
    r = memmo_cli("mpc", "stand", "--latency", "fixed:20", "--duration", 1.0, "--push", "0.2:0,1e14,0:0.05", "--out", out, "--no-plot")
    msg = _one_line_error(r)
    assert "diverged" in msg
    s = summary_of(out)
    assert not s["completed"] and "diverged" in s["error"]
    t = pq.read_table(out / "log.parquet")
    # the log holds the steps up to the failure (0.2 s at 2 kHz, and the step that failed)
    assert 400 <= t.num_rows < 2000
    assert np.all(np.isfinite(np.array(t.column("q").to_pylist()[:400])))
