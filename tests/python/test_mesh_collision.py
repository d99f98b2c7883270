"""The planner's default collision model (Coal 3 on the URDF collision meshes, from Rust)
against python-fcl on the same meshes: per-pair verdicts and distances at random
configurations, and planned paths re-checked by python-fcl at a finer resolution than the
planner's. The meshes are read here from the STL files (numpy; the URDF's few primitives are
fcl primitives), the placements come from Pinocchio: neither memmo's STL reader nor its
kinematics is on the reference side."""

import os

import numpy as np
import pinocchio as pin
import pytest

import memmo
from conftest import fine_states

coal = pytest.importorskip("coal")
fcl = pytest.importorskip("fcl")

ROBOTS = memmo.robot_data_dir()
URDF = os.path.join(ROBOTS, "talos_data/robots/talos_reduced.urdf")
SRDF = os.path.join(ROBOTS, "talos_data/srdf/talos.srdf")
SHARE = os.path.normpath(os.path.join(ROBOTS, "..", ".."))
KEEP = {
    "talos-arm6": ["torso_1_joint", "torso_2_joint"] + [f"arm_left_{i}_joint" for i in range(1, 5)],
    "talos-wb22": [f"leg_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 7)]
    + ["torso_1_joint", "torso_2_joint"]
    + [f"arm_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 5)],
}
POLE_MARGIN = 0.01
# Coal and fcl traverse the same triangles with different bounding volumes and GJK
# implementations: verdicts may differ only where the meshes touch to within this
TOUCH = 1e-4


def read_stl(path, scale):
    """Triangle soup of an STL file (binary or ASCII): (3n x 3 vertices, n x 3 indices)."""
    raw = open(path, "rb").read()
    n = int.from_bytes(raw[80:84], "little") if len(raw) >= 84 else -1
    if n >= 0 and 84 + 50 * n == len(raw):
        rec = np.frombuffer(raw, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), count=n, offset=84)
        v = rec["v"].reshape(-1, 3).astype(float)
    else:
        v = np.array([[float(c) for c in ln.split()[1:4]] for ln in raw.decode(errors="replace").splitlines()
                      if ln.strip().startswith("vertex")])
    v = v * np.asarray(scale, float)
    return v, np.arange(len(v)).reshape(-1, 3)


class FclRobot:
    """python-fcl BVH models of a reduced Talos' collision meshes, placed by Pinocchio."""

    def __init__(self, model_name):
        ff = model_name != "talos-arm6"
        full = pin.buildModelFromUrdf(URDF, pin.JointModelFreeFlyer()) if ff else pin.buildModelFromUrdf(URDF)
        pin.loadReferenceConfigurations(full, SRDF, False)
        geom = pin.buildGeomFromUrdf(full, URDF, pin.GeometryType.COLLISION, package_dirs=[SHARE])
        hs = full.referenceConfigurations["half_sitting"].copy()
        lock = [j for j in range(1, full.njoints) if full.names[j] != "root_joint" and full.names[j] not in KEEP[model_name]]
        self.model, self.g = pin.buildReducedModel(full, geom, lock, hs)
        self.data, self.gd = self.model.createData(), pin.GeometryData(self.g)
        self.index = {o.name: i for i, o in enumerate(self.g.geometryObjects)}
        self.objs, self.verts = {}, {}
        for i, o in enumerate(self.g.geometryObjects):
            geo = o.geometry
            if isinstance(geo, coal.Cylinder):  # the URDF's primitives, as fcl primitives
                r, h = geo.radius, geo.halfLength
                shape, v = fcl.Cylinder(r, 2 * h), np.array([[x, y, z] for x in (-r, r) for y in (-r, r) for z in (-h, h)])
            elif isinstance(geo, coal.Box):
                e = geo.halfSide
                shape, v = fcl.Box(*(2 * e)), np.array([[x, y, z] for x in (-e[0], e[0]) for y in (-e[1], e[1]) for z in (-e[2], e[2])])
            elif isinstance(geo, coal.Sphere):
                r = geo.radius
                shape, v = fcl.Sphere(r), np.array([[x, y, z] for x in (-r, r) for y in (-r, r) for z in (-r, r)])
            else:
                v, t = read_stl(o.meshPath, o.meshScale)
                shape = fcl.BVHModel()
                shape.beginModel(len(v), len(t))
                shape.addSubModel(v, t)
                shape.endModel()
            self.objs[i] = fcl.CollisionObject(shape, fcl.Transform())
            lo, hi = v.min(axis=0), v.max(axis=0)  # the local box's corners bound the world box
            self.verts[i] = np.array([[a[0], b[1], c[2]] for a in (lo, hi) for b in (lo, hi) for c in (lo, hi)])

    def place(self, q):
        """Places every object at q and returns their world boxes (conservative)."""
        pin.updateGeometryPlacements(self.model, self.data, self.g, self.gd, q)
        boxes = {}
        for i, obj in self.objs.items():
            M = self.gd.oMg[i]
            obj.setTransform(fcl.Transform(M.rotation, M.translation))
            w = self.verts[i] @ M.rotation.T + M.translation
            boxes[i] = (w.min(axis=0), w.max(axis=0))
        return boxes

    def collide(self, a, b):
        return fcl.collide(self.objs[a], self.objs[b], fcl.CollisionRequest(), fcl.CollisionResult()) > 0

    def distance(self, a, b):
        return fcl.distance(self.objs[a], self.objs[b], fcl.DistanceRequest(), fcl.DistanceResult())


def fcl_pole(planner):
    a, b, r = planner.pole_capsule()
    d = b - a
    L = float(np.linalg.norm(d))
    R = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), d / L).toRotationMatrix()
    return fcl.CollisionObject(fcl.Capsule(r, L), fcl.Transform(R, 0.5 * (a + b)))


def compare(planner, robot, pole, q, stats):
    """memmo's verdict and distance for every pair it checks at q, against python-fcl's."""
    rep = planner.collision_report(q)
    boxes = robot.place(q)
    for name, hit, d in rep["pole"]:
        i = robot.index[name]
        df = fcl.distance(robot.objs[i], pole, fcl.DistanceRequest(), fcl.DistanceResult())
        if df > TOUCH and d > TOUCH:
            assert abs(df - d) < 1e-4 * (1 + df), (name, d, df)
        if abs(df - POLE_MARGIN) > TOUCH:
            assert hit == (df < POLE_MARGIN), (name, hit, d, df)
        stats["pole"] += 1
        stats["pole_hit"] += hit
    for a, b, hit, d in rep["self"]:
        ia, ib = robot.index[a], robot.index[b]
        (lo_a, hi_a), (lo_b, hi_b) = boxes[ia], boxes[ib]
        if np.any(hi_a < lo_b) or np.any(hi_b < lo_a):
            assert not hit, (a, b, d)  # separated boxes: no collision
            continue
        hf = robot.collide(ia, ib)
        if hf != hit:
            df = robot.distance(ia, ib)
            assert abs(df) < TOUCH, (a, b, hit, d, hf, df)
        stats["self"] += 1
        stats["self_hit"] += hit


@pytest.mark.parametrize("model", ["talos-arm6", "talos-wb22"])
def test_the_mesh_model_agrees_with_python_fcl_pair_by_pair(model):
    planner = memmo.ReachPlanner(model)
    assert planner.collision == "meshes"
    robot = FclRobot(model)
    pole = fcl_pole(planner)
    lo, hi = planner.bounds
    x0 = planner.x_start
    rng = np.random.default_rng(5)
    stats = dict(pole=0, pole_hit=0, self=0, self_hit=0)
    n_bad = 0
    for _ in range(40 if model == "talos-arm6" else 20):
        x = rng.uniform(lo, hi) if model == "talos-arm6" else x0 + 0.3 * (rng.uniform(lo, hi) - x0)
        q = planner.x_to_q(x)
        n_bad += planner.check(x) is not None
        compare(planner, robot, pole, q, stats)
    # the sample must exercise both verdicts on both kinds of pair
    assert stats["self_hit"] > 0 and stats["self"] > stats["self_hit"], stats
    assert n_bad > 0, stats
    if model == "talos-arm6":
        assert stats["pole_hit"] > 0, stats
    print(model, stats)


def test_mesh_plans_are_collision_free_for_python_fcl_at_a_finer_resolution():
    planner = memmo.ReachPlanner("talos-arm6", seed=2)
    robot = FclRobot("talos-arm6")
    pole = fcl_pole(planner)
    pairs, pole_bodies, _ = planner.collision_pairs()
    pairs = [(robot.index[a], robot.index[b]) for a, b in pairs]
    arm = [robot.index[n] for n in pole_bodies]
    targets = [[0.65, 0.45, 0.0], [0.6, 0.5, -0.2], [0.72, 0.42, 0.15], [0.7, 0.5, -0.1]]
    n_ok = 0
    for i, t in enumerate(targets):
        r = planner.plan(t, task_id=i)
        if not r["ok"]:
            continue
        n_ok += 1
        Q = r["xs"][:, :6]
        for q in fine_states(robot.model, Q, 4):
            boxes = robot.place(q)
            for a, b in pairs:
                (la, ha), (lb, hb) = boxes[a], boxes[b]
                if np.any(ha < lb) or np.any(hb < la):
                    continue
                assert not robot.collide(a, b), (t, robot.g.geometryObjects[a].name, robot.g.geometryObjects[b].name)
            for k in arm:
                assert fcl.collide(robot.objs[k], pole, fcl.CollisionRequest(), fcl.CollisionResult()) == 0, (t, robot.g.geometryObjects[k].name)
        # the stored clearance (the meshes' convex hulls) bounds the mesh clearance of the
        # stored states from below, and keeps the 1 cm margin
        clearance = np.inf
        for q in Q:
            robot.place(q)
            clearance = min(clearance, min(fcl.distance(robot.objs[k], pole, fcl.DistanceRequest(), fcl.DistanceResult()) for k in arm))
        assert r["min_clearance"] <= clearance + 1e-6
        assert r["min_clearance"] >= POLE_MARGIN - 1e-6
    assert n_ok >= 3
