"""The Python API and the CLI reject bad input with clear exceptions / exit codes."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import memmo

MEMMO = os.path.join(os.path.dirname(sys.executable), "memmo")


@pytest.fixture(scope="module")
def arm():
    m = memmo.load_model("talos-arm6")
    return m, m.create_data()


def test_wrong_shapes_and_non_finite(arm):
    m, d = arm
    q = memmo.neutral(m)
    z = np.zeros(m.nv)
    with pytest.raises(ValueError, match="length"):
        memmo.rnea(m, d, q[:-1], z, z)
    with pytest.raises(ValueError, match="1-D"):
        memmo.rnea(m, d, np.zeros((2, 3)), z, z)
    bad = q.copy()
    bad[1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        memmo.aba(m, d, bad, z, z)
    with pytest.raises(ValueError, match="non-finite"):
        memmo.crba(m, d, np.full(m.nq, np.inf))
    with pytest.raises(ValueError):
        memmo.rnea(m, d, ["a"] * m.nq, z, z)
    with pytest.raises(ValueError, match="shape"):
        memmo.rnea(m, d, q, z, z, fext=np.zeros((2, 6)))
    with pytest.raises(ValueError):
        memmo.frame_jacobian(m, d, q, 0, "sideways")
    with pytest.raises(ValueError):
        memmo.d_integrate(m, q, z, 2)
    # lists of numbers are accepted like arrays
    tau = memmo.rnea(m, d, list(q), list(z), list(z))
    assert np.allclose(tau, memmo.compute_generalized_gravity(m, d, q))


def test_unknown_names_and_indices(arm):
    m, d = arm
    with pytest.raises(KeyError):
        m.frame_id("no_such_frame")
    with pytest.raises(KeyError):
        m.joint_id("no_such_joint")
    with pytest.raises(KeyError):
        memmo.load_model("talos-arm7")
    with pytest.raises(ValueError, match="out of range"):
        memmo.frame_placement(m, d, 10_000)
    with pytest.raises(KeyError):
        m.reduced(["no_such_joint"])


def test_data_of_another_model_is_rejected(arm):
    m, _ = arm
    other = memmo.load_model("talos-legs14").create_data()
    with pytest.raises(ValueError, match="another model"):
        memmo.rnea(m, other, memmo.neutral(m), np.zeros(m.nv), np.zeros(m.nv))


def test_files(tmp_path):
    with pytest.raises(OSError):
        memmo.Model.from_urdf(str(tmp_path / "missing.urdf"))
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ValueError, match="URDF"):
        memmo.Model.from_urdf(str(bad))
    with pytest.raises(ValueError):
        memmo.Model.from_urdf_string("<robot name='r'/>")
    with pytest.raises(ValueError):
        memmo.load_model("talos-arm6", urdf=str(bad))


def test_contact_arguments(arm):
    m, d = arm
    with pytest.raises(ValueError):
        memmo.RigidContact(0, "7d")
    with pytest.raises(ValueError, match="rotation"):
        memmo.RigidContact(0, "6d", np.ones((4, 4)))
    q, z = memmo.neutral(m), np.zeros(m.nv)
    with pytest.raises(ValueError):
        memmo.contact_dynamics(m, d, q, z, z, [memmo.RigidContact(10_000, "3d")])
    with pytest.raises(ValueError):
        memmo.contact_dynamics(m, d, q, z, z, [])


def test_random_configuration_seeded(arm):
    m, _ = arm
    a = memmo.random_configuration(m, seed=3)
    b = memmo.random_configuration(m, seed=3)
    assert np.array_equal(a, b)
    assert np.all(a >= m.lower_position_limit) and np.all(a <= m.upper_position_limit)


def run(*args):
    return subprocess.run([MEMMO, *args], capture_output=True, text=True, timeout=120)


def test_cli_model_summary():
    r = run("model", "talos-wb22")
    assert r.returncode == 0, r.stderr
    assert "nq / nv / nu     29 / 28 / 22" in r.stdout
    r = run("model", "talos-arm6", "--json")
    assert r.returncode == 0
    s = json.loads(r.stdout)
    assert (s["nq"], s["nv"]) == (6, 6) and len(s["joints"]) == 6
    m = memmo.load_model("talos-arm6")
    assert abs(s["total_mass"] - m.total_mass()) < 1e-12


def test_cli_errors_are_one_line_and_non_zero():
    r = run("model", "talos-arm7")
    assert r.returncode != 0 and r.stderr.strip().count("\n") == 0 and "unknown model preset" in r.stderr
    r = run("model", "talos-arm6", "--urdf", "/nope.urdf", "--srdf", "/nope.srdf")
    assert r.returncode != 0 and r.stderr.strip().count("\n") == 0
    r = run("frobnicate")
    assert r.returncode == 2
