"""The constrained planner: capsule distances vs Coal and python-fcl, planned paths re-checked
with Coal's meshes at fine resolution, constraints (soles, CoM), quasi-static torques vs
Pinocchio, determinism and failure reasons."""

import os
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

import memmo
from conftest import fine_states

coal = pytest.importorskip("coal")

ROBOTS = memmo.robot_data_dir()
URDF = os.path.join(ROBOTS, "talos_data/robots/talos_reduced.urdf")
SRDF = os.path.join(ROBOTS, "talos_data/srdf/talos.srdf")
SHARE = os.path.normpath(os.path.join(ROBOTS, "..", ".."))
LEFT_ARM = ("arm_left", "wrist_left", "gripper_left")
KEEP = {
    "talos-arm6": ["torso_1_joint", "torso_2_joint"] + [f"arm_left_{i}_joint" for i in range(1, 5)],
    "talos-wb22": [f"leg_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 7)]
    + ["torso_1_joint", "torso_2_joint"]
    + [f"arm_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 5)],
}


def _z_capsule_placement(a, b):
    """SE3 of a Coal capsule (axis z, centred) spanning the segment a-b."""
    d = b - a
    L = float(np.linalg.norm(d))
    z = d / L if L > 1e-12 else np.array([0.0, 0.0, 1.0])
    R = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), z).toRotationMatrix()
    return pin.SE3(R, 0.5 * (a + b)), L


def coal_capsule_distance(a1, b1, r1, a2, b2, r2):
    M1, L1 = _z_capsule_placement(a1, b1)
    M2, L2 = _z_capsule_placement(a2, b2)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    return coal.distance(coal.Capsule(r1, L1), coal.Transform3s(M1.rotation, M1.translation),
                         coal.Capsule(r2, L2), coal.Transform3s(M2.rotation, M2.translation), req, res)


def random_capsule(rng):
    a = rng.uniform(-0.5, 0.5, 3)
    b = a + rng.normal(size=3) * rng.uniform(0.0, 0.4)
    return a, b, float(rng.uniform(0.005, 0.1))


def test_capsule_distance_matches_coal():
    rng = np.random.default_rng(0)
    worst = 0.0
    for k in range(2000):
        a1, b1, r1 = random_capsule(rng)
        a2, b2, r2 = random_capsule(rng)
        if k % 10 == 0:  # parallel
            b2 = a2 + (b1 - a1) * 0.5
        d, p1, p2 = memmo.capsule_distance(a1, b1, r1, a2, b2, r2)
        dc = coal_capsule_distance(a1, b1, r1, a2, b2, r2)
        if dc > 1e-9:  # separated: Coal's distance; overlapping: both negative
            worst = max(worst, abs(d - dc))
            assert np.linalg.norm(p1 - p2) == pytest.approx(d, abs=1e-9)
        else:
            assert d <= 1e-9
    assert worst < 1e-8


def test_fcl_matches_coal_on_capsules():
    fcl = pytest.importorskip("fcl")
    rng = np.random.default_rng(1)
    n_sep = 0
    for _ in range(500):
        a1, b1, r1 = random_capsule(rng)
        a2, b2, r2 = random_capsule(rng)
        M1, L1 = _z_capsule_placement(a1, b1)
        M2, L2 = _z_capsule_placement(a2, b2)
        o1 = fcl.CollisionObject(fcl.Capsule(r1, L1), fcl.Transform(M1.rotation, M1.translation))
        o2 = fcl.CollisionObject(fcl.Capsule(r2, L2), fcl.Transform(M2.rotation, M2.translation))
        df = fcl.distance(o1, o2, fcl.DistanceRequest(), fcl.DistanceResult())
        dc = coal_capsule_distance(a1, b1, r1, a2, b2, r2)
        d, _, _ = memmo.capsule_distance(a1, b1, r1, a2, b2, r2)
        if dc > 1e-6:
            n_sep += 1
            assert df == pytest.approx(dc, abs=1e-6)
            assert d == pytest.approx(dc, abs=1e-8)
        else:
            assert df <= 1e-6 and d <= 1e-9
    assert n_sep > 100


# ----------------------------------------------------------------------------- Coal mesh re-check
class MeshWorld:
    """Pinocchio + Coal collision meshes of a preset: the left arm (meshes) against the pole
    (no margin) and, for arm6, against the rest of the robot (SRDF pairs) — the baseline's pairs."""

    def __init__(self, model_name, base):
        ff = model_name != "talos-arm6"
        full = pin.buildModelFromUrdf(URDF, pin.JointModelFreeFlyer()) if ff else pin.buildModelFromUrdf(URDF)
        pin.loadReferenceConfigurations(full, SRDF, False)
        geom = pin.buildGeomFromUrdf(full, URDF, pin.GeometryType.COLLISION, package_dirs=[SHARE])
        hs = full.referenceConfigurations["half_sitting"].copy()
        keep = KEEP[model_name]
        lock = [j for j in range(1, full.njoints) if full.names[j] != "root_joint" and full.names[j] not in keep]
        self.model, g = pin.buildReducedModel(full, geom, lock, hs)
        self.data = self.model.createData()
        names = [o.name for o in g.geometryObjects]
        arm = [i for i, n in enumerate(names) if n.startswith(LEFT_ARM)]
        body = [i for i in range(len(names)) if i not in arm]
        g2 = g.copy()
        g2.addAllCollisionPairs()
        pin.removeCollisionPairs(self.model, g2, SRDF)
        allowed = {(cp.first, cp.second) for cp in g2.collisionPairs}
        self.pid = g.addGeometryObject(pin.GeometryObject("pole", 0, 0, base * pin.SE3(np.eye(3), np.array([0.6, 0.3, 0.0])), coal.Capsule(0.02, 2.0)))
        self.pole_pairs = [(a, self.pid) for a in arm]
        self.self_pairs = [] if ff else [(a, b) for a in arm for b in body if (min(a, b), max(a, b)) in allowed
                                         and g.geometryObjects[a].parentJoint != g.geometryObjects[b].parentJoint]
        for a, b in self.pole_pairs + self.self_pairs:
            g.addCollisionPair(pin.CollisionPair(a, b))
        self.g, self.gd = g, pin.GeometryData(g)
        self.names = names
        gp = g.copy()
        gp.removeAllCollisionPairs()
        for a, b in self.pole_pairs:
            gp.addCollisionPair(pin.CollisionPair(a, b))
        self.gp, self.gpd = gp, pin.GeometryData(gp)
        # broad phase (honours the pair list, as in the baseline)
        self.gd_bp = pin.GeometryData(g)
        self.bp = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(self.model, g, self.gd_bp)

    def collisions(self, q):
        if not pin.computeCollisions(self.model, self.data, self.bp, q, True):
            return []
        pin.computeCollisions(self.model, self.data, self.g, self.gd, q, False)
        return [k for k in range(len(self.g.collisionPairs)) if self.gd.collisionResults[k].isCollision()] or ["broadphase"]

    def pole_distance(self, q):
        pin.computeDistances(self.model, self.data, self.gp, self.gpd, q)
        return min(self.gpd.distanceResults[k].min_distance for k in range(len(self.pole_pairs)))


ARM_TARGETS = [[0.65, 0.1, 0.0], [0.65, 0.45, 0.0], [0.6, 0.5, -0.2], [0.72, 0.42, 0.15], [0.58, 0.2, 0.2],
               [0.7, 0.5, -0.1], [0.62, 0.45, 0.1], [0.74, 0.12, -0.2]]


@pytest.fixture(scope="module")
def arm6_plans():
    p = memmo.ReachPlanner("talos-arm6", seed=3)
    return p, [p.plan(t, task_id=i) for i, t in enumerate(ARM_TARGETS)]


def test_arm6_paths_collision_free_with_coal_meshes(arm6_plans):
    p, plans = arm6_plans
    ok = [r for r in plans if r["ok"]]
    assert len(ok) >= 5, [r["status"] for r in plans]
    world = MeshWorld("talos-arm6", pin.SE3.Identity())
    assert len(world.self_pairs) > 500
    for r in ok:
        Q = r["xs"][:, :6]
        for q in fine_states(world.model, Q, 10):
            hits = world.collisions(q)
            assert not hits, [(world.names[world.g.collisionPairs[k].first], world.names[world.g.collisionPairs[k].second]) for k in hits]
        # the stored clearance (the meshes' convex hulls) is a lower bound of the mesh clearance
        dmesh = min(world.pole_distance(q) for q in Q)
        assert r["min_clearance"] <= dmesh + 1e-9
        assert r["min_clearance"] >= 0.01 - 1e-9  # the 1 cm margin


def test_arm6_trajectory_layout_and_torques(arm6_plans):
    p, plans = arm6_plans
    r = next(r for r in plans if r["ok"])
    xs, us = r["xs"], r["us"]
    assert xs.shape == (101, 12) and us.shape == (100, 6)
    assert np.all(xs[0, 6:] == 0.0)
    np.testing.assert_allclose(xs[0, :6], p.x_start, atol=1e-12)
    for t in range(1, 101):  # v_t = (q_t - q_{t-1}) / dt
        np.testing.assert_allclose(xs[t, 6:], (xs[t, :6] - xs[t - 1, :6]) / 0.01, atol=1e-9)
    # quasi-static torques = Pinocchio's RNEA(q, 0, 0) on the same reduced model
    from conftest import pin_talos

    pm = pin_talos("talos-arm6")
    pd = pm.createData()
    for t in range(0, 100, 7):
        tau = pin.rnea(pm, pd, xs[t, :6], np.zeros(6), np.zeros(6))
        np.testing.assert_allclose(us[t], tau, atol=1e-9 * (1 + np.abs(tau).max()))
    # the hand reaches the target
    pin.framesForwardKinematics(pm, pd, xs[-1, :6])
    hand = pm.getFrameId("gripper_left_joint")
    assert np.linalg.norm(pd.oMf[hand].translation - r["theta"]) < 1e-4


WB_TARGETS = [[0.65, 0.45, 0.0], [0.6, 0.5, -0.2], [0.7, 0.15, 0.2]]


@pytest.fixture(scope="module")
def wb22_plans():
    p = memmo.ReachPlanner("talos-wb22", seed=1)
    return p, [p.plan(t, task_id=i) for i, t in enumerate(WB_TARGETS)]


def test_wb22_paths_meet_constraints_and_avoid_the_pole(wb22_plans):
    p, plans = wb22_plans
    ok = [r for r in plans if r["ok"]]
    assert len(ok) >= 2, [r["status"] for r in plans]
    base = pin.SE3(p.base_reference[:3, :3], p.base_reference[:3, 3])
    world = MeshWorld("talos-wb22", base)
    m, d = world.model, world.data
    feet = [m.getFrameId(f) for f in ("left_sole_link", "right_sole_link")]
    ref = [pin.SE3(M[:3, :3], M[:3, 3]) for M in p.feet_reference]
    x0, x1, y0, y1 = p.com_box
    for r in ok:
        xs, us = r["xs"], r["us"]
        assert xs.shape == (101, 57) and us.shape == (100, 22)
        Q = xs[:, :29]
        for q in Q:
            pin.framesForwardKinematics(m, d, q)
            for f, M in zip(feet, ref):
                err = pin.log6(M.inverse() * d.oMf[f]).vector
                assert np.abs(err).max() < 1e-4
            c = pin.centerOfMass(m, d, q)
            assert x0 < c[0] < x1 and y0 < c[1] < y1
        for q in fine_states(m, Q, 5):
            assert not world.collisions(q)
        for t in range(1, 101):
            np.testing.assert_allclose(xs[t, 29:], pin.difference(m, Q[t - 1], Q[t]) / 0.01, atol=1e-8)
        # quasi-static torques: Pinocchio's RNEA(q, 0, 0) minus min-norm sole wrenches
        for t in range(0, 100, 11):
            q = Q[t]
            g = pin.rnea(m, d, q, np.zeros(28), np.zeros(28))
            pin.computeJointJacobians(m, d, q)
            Jc = np.vstack([pin.getFrameJacobian(m, d, f, pin.LOCAL) for f in feet])
            lam = np.linalg.lstsq(Jc[:, :6].T, g[:6], rcond=None)[0]
            tau = g - Jc.T @ lam
            assert np.abs(tau[:6]).max() < 1e-8
            np.testing.assert_allclose(us[t], tau[6:], atol=1e-7 * (1 + np.abs(tau).max()))
        hand = m.getFrameId("gripper_left_joint")
        pin.framesForwardKinematics(m, d, Q[-1])
        assert np.linalg.norm(d.oMf[hand].translation - base.act(r["theta"])) < 1e-3


def test_failures_are_recorded_with_a_reason():
    p = memmo.ReachPlanner("talos-arm6")
    assert p.plan([0.6, 0.3, 0.0])["status"] == "goal_in_collision"  # inside the pole
    r = p.plan([1.5, 0.3, 0.0])
    assert r["status"] == "ik_failed" and r["xs"] is None
    with pytest.raises(ValueError):
        p.plan([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError):
        p.plan([0.6, 0.3])
    with pytest.raises(KeyError):
        memmo.ReachPlanner("talos-legs14")
    with pytest.raises(ValueError):
        memmo.ReachPlanner("talos-arm6", time_limit=-1.0)
    # a budget too small to plan in (1 us: the planner's termination condition is met before
    # its first tree extension) for targets beyond the pole, which no direct connection reaches
    q = memmo.ReachPlanner("talos-arm6", time_limit=1e-6)
    for target in ([0.7, 0.5, -0.1], [0.7, 0.45, 0.1], [0.65, 0.4, 0.0]):
        r = q.plan(target)
        assert r["status"] == "plan_timeout" and r["xs"] is None, (target, r["status"])


PLAN_SCRIPT = """
import sys, json, numpy as np, memmo
p = memmo.ReachPlanner(sys.argv[1], seed=7)
out = []
for i, t in enumerate(json.loads(sys.argv[2])):
    r = p.plan(t, task_id=int(sys.argv[3]) + i)
    out.append([r["status"], None if r["xs"] is None else float(np.abs(r["xs"]).sum()), r["stats"]["rng_exact"]])
print(json.dumps(out))
import os; sys.stdout.flush(); os._exit(0)
"""


def _plan_in_subprocess(model, targets, first_id):
    import json
    r = subprocess.run([sys.executable, "-c", PLAN_SCRIPT, model, json.dumps(targets), str(first_id)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_deterministic_per_task_in_fresh_processes():
    targets = ARM_TARGETS[:5]
    a = _plan_in_subprocess("talos-arm6", targets, 0)
    b = _plan_in_subprocess("talos-arm6", targets, 0)
    assert a == b
    # task 3 alone (its OMPL slot is reached directly) gives the same result as in sequence
    c = _plan_in_subprocess("talos-arm6", targets[3:4], 3)
    assert c[0][:2] == a[3][:2]
    assert all(x[2] for x in a if x[0] == "ok")


@pytest.mark.parametrize("backend", ["coal", "fcl"])
def test_selectable_collision_backends_agree_with_the_capsule_hot_path(backend):
    if backend == "fcl":
        pytest.importorskip("fcl")
    rust = memmo.ReachPlanner("talos-arm6", collision="capsules")
    other = memmo.ReachPlanner("talos-arm6", collision_backend=backend, collision="capsules")
    lo, hi = rust.bounds
    rng = np.random.default_rng(4)
    n_bad = 0
    for _ in range(150):
        x = rng.uniform(lo, hi)
        a, b = rust.check(x), other.backend_check(x)
        assert (a is None) == (b is None), (a, b)
        n_bad += a is not None
    assert 0 < n_bad < 150
    r = other.plan([0.65, 0.45, 0.0])
    assert r["ok"], r["status"]
    with pytest.raises(ValueError):
        memmo.ReachPlanner("talos-arm6", collision_backend="bullet", collision="capsules")
    # the external backends check capsules: with the (default) mesh model they are refused
    with pytest.raises(ValueError, match="collision='capsules'"):
        memmo.ReachPlanner("talos-arm6", collision_backend=backend)
    with pytest.raises(ValueError, match="meshes, hulls or capsules"):
        memmo.ReachPlanner("talos-arm6", collision="mesh")
