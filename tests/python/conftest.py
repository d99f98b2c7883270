"""Shared fixtures: the same models built by memmo and by Pinocchio 4.0.0, and comparisons."""

import os

import numpy as np
import pinocchio as pin
import pytest

import memmo

# in CI a skipped test fails the run (see ci_no_skip.py)
pytest_plugins = ["ci_no_skip"]

ROBOTS = memmo.robot_data_dir()
TALOS_URDF = os.path.join(ROBOTS, "talos_data/robots/talos_reduced.urdf")
TALOS_SRDF = os.path.join(ROBOTS, "talos_data/srdf/talos.srdf")

LEGS = [f"leg_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 7)]
TORSO = ["torso_1_joint", "torso_2_joint"]
ARM_L4 = [f"arm_left_{i}_joint" for i in range(1, 5)]
ARM_R4 = [f"arm_right_{i}_joint" for i in range(1, 5)]
TALOS_KEEP = {
    "talos-arm6": (TORSO + ARM_L4, False),
    "talos-wb22": (LEGS + TORSO + ARM_L4 + ARM_R4, True),
    "talos-legs14": (LEGS + TORSO, True),
}


def pin_talos(name):
    """Pinocchio model of a preset, built as the anchors build it (talos_models.py)."""
    ff = name != "talos-arm6"
    m = pin.buildModelFromUrdf(TALOS_URDF, pin.JointModelFreeFlyer()) if ff else pin.buildModelFromUrdf(TALOS_URDF)
    pin.loadReferenceConfigurations(m, TALOS_SRDF, False)
    pin.loadRotorParameters(m, TALOS_SRDF, False)
    m.armature = np.multiply(m.rotorInertia.flat, np.square(m.rotorGearRatio.flat))
    if ff:
        lb, ub = m.lowerPositionLimit.copy(), m.upperPositionLimit.copy()
        lb[:7], ub[:7] = -1.0, 1.0
        m.lowerPositionLimit, m.upperPositionLimit = lb, ub
    if name == "talos-full":
        return m
    keep, _ = TALOS_KEEP[name]
    hs = m.referenceConfigurations["half_sitting"].copy()
    lock = [j for j in range(1, m.njoints) if m.names[j] != "root_joint" and m.names[j] not in keep]
    return pin.buildReducedModel(m, lock, hs)


# Other example-robot-data robots with other joint types (prismatic, continuous, unaligned axes).
OTHER = {
    "panda": ("panda_description/urdf/panda.urdf", False),
    "kinova": ("kinova_description/robots/kinova.urdf", False),
    "tiago": ("tiago_description/robots/tiago_no_hand.urdf", True),
    "double_pendulum": ("double_pendulum_description/urdf/double_pendulum_continuous.urdf", False),
}

MODEL_NAMES = ["talos-arm6", "talos-wb22", "talos-legs14", "talos-full"] + list(OTHER)


def build_pair(name):
    if name.startswith("talos"):
        return memmo.load_model(name), pin_talos(name)
    rel, ff = OTHER[name]
    path = os.path.join(ROBOTS, rel)
    pm = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer()) if ff else pin.buildModelFromUrdf(path)
    return memmo.Model.from_urdf(path, free_flyer=ff), pm


_CACHE = {}


@pytest.fixture(params=MODEL_NAMES)
def pair(request):
    """(name, memmo model, pinocchio model)."""
    name = request.param
    if name not in _CACHE:
        _CACHE[name] = build_pair(name)
    mm, pm = _CACHE[name]
    return name, mm, pm


def random_state(pm, rng):
    """A random configuration within finite bounds (free flyer translation in [-1, 1],
    uniform rotation; unbounded joints uniform angle), and N(0, 1) velocity/acceleration/torque."""
    q = np.zeros(pm.nq)
    for j in range(1, pm.njoints):
        jm = pm.joints[j]
        iq = jm.idx_q
        sn = jm.shortname()
        if sn == "JointModelFreeFlyer":
            q[iq : iq + 3] = rng.uniform(-1, 1, 3)
            quat = rng.normal(size=4)
            q[iq + 3 : iq + 7] = quat / np.linalg.norm(quat)
        elif "RUB" in sn or "Unbounded" in sn:
            a = rng.uniform(-np.pi, np.pi)
            q[iq : iq + 2] = [np.cos(a), np.sin(a)]
        else:
            lo, hi = pm.lowerPositionLimit[iq], pm.upperPositionLimit[iq]
            lo = max(lo, -np.pi) if np.isfinite(lo) and lo > -1e10 else -np.pi
            hi = min(hi, np.pi) if np.isfinite(hi) and hi < 1e10 else np.pi
            q[iq] = rng.uniform(lo, hi)
    return q, rng.normal(size=pm.nv), rng.normal(size=pm.nv), rng.normal(size=pm.nv)


def assert_close(ours, ref, tol, what):
    ours = np.asarray(ours, dtype=float)
    ref = np.asarray(ref, dtype=float)
    assert ours.shape == ref.shape, f"{what}: shape {ours.shape} vs {ref.shape}"
    err = np.abs(ours - ref) / (1.0 + np.abs(ref))
    worst = float(err.max()) if err.size else 0.0
    assert worst <= tol, f"{what}: max relative error {worst:.3e} > {tol:.0e}"
    return worst


def sym_upper(m):
    m = np.array(m)
    return np.triu(m) + np.triu(m, 1).T


def se3_to_h(M):
    return np.asarray(M.homogeneous)


def refined_inverse(M):
    """M^-1 refined in extended precision (three Newton steps on a float64 inverse)."""
    Ml = np.asarray(M, dtype=np.longdouble)
    X = np.asarray(np.linalg.inv(np.asarray(M, dtype=float)), dtype=np.longdouble)
    eye = np.eye(len(M), dtype=np.longdouble)
    for _ in range(3):
        X = X + X @ (eye - Ml @ X)
    return X


def assert_close_or_better(ours, ref, exact, tol, what):
    """Agreement with Pinocchio to `tol`; where the problem is ill-conditioned and the two differ
    by more (Pinocchio's own rounding), memmo must be at least as close as Pinocchio to an
    extended-precision reference `exact()` computed from Pinocchio's inputs."""
    ours = np.asarray(ours, dtype=float)
    ref = np.asarray(ref, dtype=float)
    err = np.abs(ours - ref) / (1.0 + np.abs(ref))
    if err.size == 0 or err.max() <= tol:
        return
    x = np.asarray(exact(), dtype=np.longdouble)
    ours_err = float((np.abs(ours - x) / (1.0 + np.abs(x))).max())
    pin_err = float((np.abs(ref - x) / (1.0 + np.abs(x))).max())
    assert ours_err <= pin_err, (
        f"{what}: differs from Pinocchio by {err.max():.3e}; error to the exact value: memmo {ours_err:.3e}, Pinocchio {pin_err:.3e}"
    )


def fine_states(model, Q, sub):
    """The configurations Q and `sub - 1` interpolated ones between each two (Pinocchio's
    `interpolate`): a path re-checked at `sub` times its stored resolution."""
    out = [Q[0]]
    for a, b in zip(Q[:-1], Q[1:]):
        for s in range(1, sub + 1):
            out.append(pin.interpolate(model, a, b, s / sub))
    return out
