"""Memory of motion benchmark (issue 4 section 8, second bullet): K-D tree query + 2-iteration
FDDP refinement of the `avoid` OCP, memmo against a pure-Python baseline, in one session.

* memmo: `memmo.Memory.open(path).query(target, k=1, refine_iters=2)` (Rust K-D tree + FDDP,
  the GIL released during the query), sequentially (1 thread) and from 2 Python threads.
* baseline: what a Python user of Crocoddyl 3.2.1 writes: the library read with pyarrow, a scipy
  `cKDTree` over theta, the same `avoid` OCP (thesis Sec. 7.3, weights from the library's
  `ocp_params`) built with Crocoddyl, the capsule-pole collision residual as a Python
  `crocoddyl.ResidualModelAbstract` subclass (Crocoddyl 3.2.1 Python has no
  ResidualModelPairCollision), then per query: `cKDTree.query`, set the hand target, `xs[0] = x0`,
  `SolverFDDP.solve(xs, us, 2, False)`. A second baseline row leaves the collision term out: the
  whole solve then runs in C++ (a lower bound of the baseline's time).
* wb22's control regularisation is u - u_qs(x0) with the quasi-static torque on both soles,
  Crocoddyl's `quasiStatic` (the head of the least-norm (u, lambda) balancing gravity), which is
  memmo's definition too.
* cross-check (before timing): for a few targets both sides must pick the same neighbour and
  give the same cost of the warm start and after the 2 iterations; the Crocoddyl problem is also
  compared term by term with `memmo.ocp.avoid(...)` built from the same parameters.

The machine is shared and noisy, so the tools run interleaved, round by round, on the same
targets, and the ratios are medians of per-round ratios. Prints a table and ends with
`arm6 memory rate: X Hz` and `wb22 memory rate: Y Hz` (memmo, 1 thread); writes
target/bench/memory_bench.json.
"""

import argparse
import json
import os
import subprocess
import sys
import threading
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

import crocoddyl  # noqa: E402
import example_robot_data  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
import pyarrow.compute as pc  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

import memmo  # noqa: E402

THESIS_HZ = 10.0
BOX_LO = np.array([0.55, 0.05, -0.25])
BOX_HI = np.array([0.75, 0.55, 0.25])
TARGET_HZ = {"talos-arm6": 500.0, "talos-wb22": 30.0}
SHORT = {"talos-arm6": "arm6", "talos-wb22": "wb22"}

# ------------------------------------------------------------------------------------------
# Baseline: pure Python + pinocchio 4.0.0 + Crocoddyl 3.2.1
# ------------------------------------------------------------------------------------------
LEGS = [f"leg_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 7)]
TORSO = ["torso_1_joint", "torso_2_joint"]
ARM_L4 = [f"arm_left_{i}_joint" for i in range(1, 5)]
ARM_R4 = [f"arm_right_{i}_joint" for i in range(1, 5)]
KEEP = {"talos-arm6": TORSO + ARM_L4, "talos-wb22": LEGS + TORSO + ARM_L4 + ARM_R4}

# Thesis Table 7.2 (B_x of the avoid OCP), by body part: (position, velocity).
TABLE_7_2 = {
    "base_position": (100.0, 100.0),
    "base_orientation": (500.0, 100.0),
    "legs": (500.0, 100.0),
    "torso": (10000.0, 100.0),
    "left_arm": (20.0, 1000.0),
    "right_arm": (500.0, 100.0),
    "other": (500.0, 100.0),
}


def pin_talos(preset):
    """The reduced Talos model as the anchors build it (SRDF half_sitting, rotor armature,
    free-flyer bounds +-1, the other joints locked at half_sitting)."""
    robots = example_robot_data.getModelPath("talos_data/robots/talos_reduced.urdf")
    urdf = os.path.join(robots, "talos_data/robots/talos_reduced.urdf")
    srdf = os.path.join(robots, "talos_data/srdf/talos.srdf")
    ff = preset == "talos-wb22"
    m = pin.buildModelFromUrdf(urdf, pin.JointModelFreeFlyer()) if ff else pin.buildModelFromUrdf(urdf)
    pin.loadReferenceConfigurations(m, srdf, False)
    pin.loadRotorParameters(m, srdf, False)
    m.armature = np.multiply(m.rotorInertia.flat, np.square(m.rotorGearRatio.flat))
    if ff:
        lb, ub = m.lowerPositionLimit.copy(), m.upperPositionLimit.copy()
        lb[:7], ub[:7] = -1.0, 1.0
        m.lowerPositionLimit, m.upperPositionLimit = lb, ub
    hs = m.referenceConfigurations["half_sitting"].copy()
    lock = [j for j in range(1, m.njoints) if m.names[j] != "root_joint" and m.names[j] not in KEEP[preset]]
    return pin.buildReducedModel(m, lock, hs)


def state_weights(pm, table=None):
    """The 2 nv diagonal of B_x (Table 7.2 unless another `{part: (position, velocity)}` table is
    given), joints classified by name as memmo's StateWeights::vector does."""
    table = table or TABLE_7_2
    nv = pm.nv
    w = np.zeros(2 * nv)
    for j in range(1, pm.njoints):
        jm, name = pm.joints[j], pm.names[j]
        for half, k in ((0, 0), (nv, 1)):
            if jm.shortname() == "JointModelFreeFlyer":
                w[half + jm.idx_v : half + jm.idx_v + 3] = table["base_position"][k]
                w[half + jm.idx_v + 3 : half + jm.idx_v + 6] = table["base_orientation"][k]
                continue
            part = "legs" if name.startswith("leg_") else "torso" if name.startswith("torso_") else "left_arm" if name.startswith("arm_left_") else "right_arm" if name.startswith("arm_right_") else "other"
            w[half + jm.idx_v : half + jm.idx_v + jm.nv] = table[part][k]
    return w


def limits_cost(state, pm, nu):
    """Quadratic barrier on the position and velocity limits, residual x (-) (neutral, 0);
    free-flyer and unbounded entries +-1e10."""
    nv = pm.nv
    ff = pm.joints[1].shortname() == "JointModelFreeFlyer"
    lo, hi, vl = np.asarray(pm.lowerPositionLimit), np.asarray(pm.upperPositionLimit), np.asarray(pm.velocityLimit)
    if ff:
        qlo, qhi = np.concatenate([np.full(6, -1e10), lo[7:]]), np.concatenate([np.full(6, 1e10), hi[7:]])
    else:
        qlo, qhi = lo[:nv], hi[:nv]
    lb, ub = np.concatenate([qlo, -vl]), np.concatenate([qhi, vl])
    lb = np.where(np.isfinite(lb) & (np.abs(lb) < 1e10), lb, -1e10)
    ub = np.where(np.isfinite(ub) & (np.abs(ub) < 1e10), ub, 1e10)
    xn = np.concatenate([pin.neutral(pm), np.zeros(nv)])
    act = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(lb, ub))
    return crocoddyl.CostModelResidual(state, act, crocoddyl.ResidualModelState(state, xn, nu))


def closest_segment_params(p0, p1, q0, q1):
    """Closest points of segments [p0, p1] and [q0, q1] (Ericson 5.1.9), parameters (s, t)."""
    eps = 1e-12
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    if a <= eps and e <= eps:
        return 0.0, 0.0
    if a <= eps:
        return 0.0, min(max(f / e, 0.0), 1.0)
    c = d1 @ r
    if e <= eps:
        return min(max(-c / a, 0.0), 1.0), 0.0
    b = d1 @ d2
    den = a * e - b * b
    s = min(max((b * f - c * e) / den, 0.0), 1.0) if den > eps * a * e else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t, s = 0.0, min(max(-c / a, 0.0), 1.0)
    elif t > 1.0:
        t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    return s, t


class ResidualCapsulePole(crocoddyl.ResidualModelAbstract):
    """r = p1 - p2 between the closest points of the forearm segment (a and b fixed on one
    joint) and the pole axis (fixed in the world); Rx = [J_p1, 0] with J_p1 the
    LOCAL_WORLD_ALIGNED translation Jacobian of the closest forearm point."""

    def __init__(self, state, nu, joint, a_local, b_local, pole_a, pole_b):
        crocoddyl.ResidualModelAbstract.__init__(self, state, 3, nu, True, False, False)
        self.pm = state.pinocchio
        self.joint = joint
        self.a_local, self.b_local = np.asarray(a_local, float), np.asarray(b_local, float)
        self.pole_a, self.pole_b = np.asarray(pole_a, float), np.asarray(pole_b, float)

    def calc(self, data, x, u=None):
        M = data.pinocchio.oMi[self.joint]
        a, b = M.act(self.a_local), M.act(self.b_local)
        s, t = closest_segment_params(a, b, self.pole_a, self.pole_b)
        data.p1 = a + s * (b - a)
        data.r = data.p1 - (self.pole_a + t * (self.pole_b - self.pole_a))

    def calcDiff(self, data, x, u=None):
        J = pin.getJointJacobian(self.pm, data.pinocchio, self.joint, pin.LOCAL_WORLD_ALIGNED)
        o = data.pinocchio.oMi[self.joint].translation
        Rx = np.zeros((3, self.state.ndx))
        Rx[:, : self.pm.nv] = J[:3] - pin.skew(data.p1 - o) @ J[3:]
        data.Rx = Rx

    def createData(self, collector):
        return ResidualDataCapsulePole(self, collector)


class ResidualDataCapsulePole(crocoddyl.ResidualDataAbstract):
    def __init__(self, model, collector):
        crocoddyl.ResidualDataAbstract.__init__(self, model, collector)
        self.pinocchio = collector.pinocchio
        self.p1 = np.zeros(3)


def base_frame(pm, x0):
    """Rotation and origin of the task-key frame (the base at x0; identity for a fixed base)."""
    if pm.joints[1].shortname() != "JointModelFreeFlyer":
        return np.eye(3), np.zeros(3)
    return pin.Quaternion(x0[6], x0[3], x0[4], x0[5]).matrix(), np.asarray(x0[:3], float)


class CrocAvoid:
    """The library's `avoid` OCP in Crocoddyl, from its metadata (`ocp_params`, `obstacle`)."""

    def __init__(self, meta, x0, collision=True):
        preset = meta["model"]
        op, ob = meta["ocp_params"], meta["obstacle"]
        pm = self.pm = pin_talos(preset)
        pd = pm.createData()
        self.x0 = np.asarray(x0, float)
        q0 = self.x0[: pm.nq]
        pin.framesForwardKinematics(pm, pd, q0)
        self.R, self.o = base_frame(pm, self.x0)
        ff = preset == "talos-wb22"
        state = self.state = crocoddyl.StateMultibody(pm)
        act = crocoddyl.ActuationModelFloatingBase(state) if ff else crocoddyl.ActuationModelFull(state)
        nu = act.nu
        pair = lambda v: (float(v[0]), float(v[1])) if isinstance(v, list) else (float(v), float(v))  # noqa: E731
        w_x, w_h, w_c = pair(op["xreg"]), pair(op["hand"]), pair(op.get("com", 500.0))
        w_col = pair(op["collision"])
        hand = pm.getFrameId(op["hand_frame"])

        contacts = None
        if ff:
            gains = np.array([0.0, 50.0])
            feet = op.get("contacts", ["left_sole_link", "right_sole_link"])

            def contacts():
                cm = crocoddyl.ContactModelMultiple(state, nu)
                for f in feet:
                    fid = pm.getFrameId(f)
                    cm.addContact(f, crocoddyl.ContactModel6D(state, fid, pin.SE3(pd.oMf[fid]), pin.LOCAL, nu, gains))
                return cm

            # The quasi-static torque at x0 with both soles in contact (Crocoddyl's quasiStatic).
            dam0 = crocoddyl.DifferentialActionModelContactFwdDynamics(state, act, contacts(), crocoddyl.CostModelSum(state, nu), 0.0, True)
            iam0 = crocoddyl.IntegratedActionModelEuler(dam0, 0.01)
            self.u_qs = np.asarray(iam0.quasiStatic(iam0.createData(), self.x0))
            ureg = self.ureg = crocoddyl.ResidualModelControl(state, self.u_qs)
            com0 = pin.centerOfMass(pm, pd, q0)
            com = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelCoMPosition(state, com0, nu))
        else:
            self.u_qs = pin.rnea(pm, pd, q0, np.zeros(pm.nv), np.zeros(pm.nv)).copy()
            ureg = self.ureg = crocoddyl.ResidualModelControlGrav(state, nu)
            com = None
        xreg = crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(state_weights(pm)), crocoddyl.ResidualModelState(state, self.x0, nu))
        uregc = crocoddyl.CostModelResidual(state, ureg)
        self.hand = crocoddyl.ResidualModelFrameTranslation(state, hand, np.zeros(3), nu)
        handc = crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelQuadFlatLog(3, float(op.get("alpha", 0.04))), self.hand)
        limits = limits_cost(state, pm, nu)

        colc = None
        self.pole = None
        if collision:
            cap = op.get("capsule", {})
            fa, fb = pm.getFrameId(cap.get("from", "arm_left_4_joint")), pm.getFrameId(cap.get("to", op["hand_frame"]))
            joint = pm.frames[fa].parentJoint
            assert pm.frames[fb].parentJoint == joint, "the forearm capsule must be rigid"
            # The pole: a vertical segment of the obstacle's length centred at (x, y, z) in the
            # base frame of x0 (the library's task frame), mapped to the world.
            half = 0.5 * float(ob.get("length", 2.0))
            c = np.array([ob["x"], ob["y"], ob.get("z", 0.0)], float)
            pa, pb = self.R @ (c - [0, 0, half]) + self.o, self.R @ (c + [0, 0, half]) + self.o
            self.pole = (pa, pb)
            res = ResidualCapsulePole(state, nu, joint, pm.frames[fa].placement.translation, pm.frames[fb].placement.translation, pa, pb)
            # the library's threshold: d_min from the pole's axis, or of surface clearance (a
            # library without the key predates it and was built with the surface one)
            alpha = float(op["d_min"])
            if op.get("collision_threshold", "surface") == "surface":
                alpha += float(cap.get("radius", 0.05)) + float(ob.get("radius", 0.02))
            self.collision_alpha = alpha
            colc = crocoddyl.CostModelResidual(state, crocoddyl.ActivationModel2NormBarrier(3, alpha), res)

        def costs(terminal):
            cs = crocoddyl.CostModelSum(state, nu)
            cs.addCost("xreg", xreg, w_x[1] if terminal else w_x[0])
            if not terminal:
                cs.addCost("ureg", uregc, float(op["ureg"]))
                cs.addCost("limits", limits, float(op["limits"]))
            cs.addCost("hand", handc, w_h[1] if terminal else w_h[0])
            if com is not None:
                cs.addCost("com", com, w_c[1] if terminal else w_c[0])
            if colc is not None:
                cs.addCost("collision", colc, w_col[1] if terminal else w_col[0])
            return cs

        def dam(cs):
            if ff:
                return crocoddyl.DifferentialActionModelContactFwdDynamics(state, act, contacts(), cs, 0.0, True)
            return crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, cs)

        T, dt = int(meta["T"]), float(meta["dt"])
        self.run_sum, self.ter_sum = costs(False), costs(True)
        run = crocoddyl.IntegratedActionModelEuler(dam(self.run_sum), dt)
        ter = crocoddyl.IntegratedActionModelEuler(dam(self.ter_sum), 0.0)
        self.problem = crocoddyl.ShootingProblem(self.x0, [run] * T, ter)
        self.solver = crocoddyl.SolverFDDP(self.problem)
        self.solver.th_stop = 1e-9

    def world_target(self, theta):
        return self.R @ np.asarray(theta[:3], float) + self.o

    def set_target(self, theta):
        self.hand.reference = self.world_target(theta)

    def names(self):
        return list(self.run_sum.costs.todict().keys())

    def per_term_costs(self, xs, us):
        """Cost of (xs, us) split by term: the problem's cost with one term active at a time."""
        out = {}
        for keep in self.names():
            for cs in (self.run_sum, self.ter_sum):
                for n in cs.costs.todict().keys():
                    cs.changeCostStatus(n, n == keep)
            out[keep] = self.problem.calc(xs, us)
        for cs in (self.run_sum, self.ter_sum):
            for n in cs.costs.todict().keys():
                cs.changeCostStatus(n, True)
        return out


class Baseline:
    """The pure-Python memory: pyarrow + scipy cKDTree + Crocoddyl."""

    def __init__(self, path, collision=True):
        t = pq.read_table(path)
        self.meta = {k.decode(): json.loads(v) for k, v in t.schema.metadata.items() if k != b"ARROW:schema"}
        T, nx, nu = self.meta["T"], self.meta["nx"], self.meta["nu"]
        ok = t.filter(pc.equal(t["status"], "ok"))
        n = ok.num_rows
        self.ids = ok["id"].to_numpy()
        self.theta = ok["theta"].combine_chunks().flatten().to_numpy().reshape(n, -1)
        self.xs = ok["xs"].combine_chunks().flatten().flatten().to_numpy().reshape(n, T + 1, nx)
        self.us = ok["us"].combine_chunks().flatten().flatten().to_numpy().reshape(n, T, nu)
        if "opt_status" in ok.column_names:
            # the trajectory memmo's memory returns: the optimised one where the row has it
            cols = ok.select(["opt_status", "xs_opt", "us_opt"]).to_pydict()
            for i, (st, xo, uo) in enumerate(zip(cols["opt_status"], cols["xs_opt"], cols["us_opt"])):
                if st == "ok":
                    self.xs[i], self.us[i] = np.array(xo), np.array(uo)
        x0 = ok["x0"].combine_chunks().flatten().to_numpy().reshape(n, nx)[0]
        self.tree = cKDTree(self.theta)
        self.ocp = CrocAvoid(self.meta, x0, collision=collision)
        self.x0 = self.ocp.x0

    def warm_start(self, i):
        xs = list(self.xs[i])
        xs[0] = self.x0
        return xs, list(self.us[i])

    def query(self, theta):
        d, i = self.tree.query(theta)
        self.ocp.set_target(theta)
        xs, us = self.warm_start(i)
        s = self.ocp.solver
        s.solve(xs, us, 2, False)
        return dict(neighbour=int(self.ids[i]), distance=float(d), cost=s.cost, xs=np.array(s.xs), us=np.array(s.us), iterations=s.iter)


# ------------------------------------------------------------------------------------------
# Cross-check: same neighbour, same OCP (term by term), same cost after 2 iterations
# ------------------------------------------------------------------------------------------
def rel(a, b):
    return abs(a - b) / max(abs(b), 1e-300)


def memmo_ocp(mem, base, theta, collision):
    """memmo.ocp.avoid with the Memory's refinement parameters (world target, pole, x0)."""
    kw = dict(robot=base.meta["model"], target=base.ocp.world_target(theta), x0=base.x0, collision=collision, pole_xy=mem.pole)
    return memmo.ocp.avoid(**kw)


def cross_check(mem, base, base_nc, targets):
    out = []
    for k, theta in enumerate(targets):
        r = mem.query(theta, k=1, refine_iters=2)
        b = base.query(theta)
        bn = base_nc.query(theta)
        i = int(np.flatnonzero(base.ids == b["neighbour"])[0])
        xs, us = base.warm_start(i)
        ws_croc = base.ocp.problem.calc(xs, us)
        ws_memmo = mem.warm_start_cost(r.neighbour, theta)
        # memmo without the collision term: memmo.ocp.avoid(collision=False), 2 FDDP iterations
        o = memmo_ocp(mem, base, theta, collision=False)
        s = memmo.SolverFDDP(o.problem)
        s.th_stop = 1e-9
        s.solve(xs, us, 2, False)
        row = dict(
            theta=list(map(float, theta)), neighbour_memmo=int(r.neighbour), neighbour_baseline=b["neighbour"],
            distance_memmo=float(r.distance), distance_baseline=b["distance"],
            warm_cost_memmo=float(ws_memmo), warm_cost_crocoddyl=float(ws_croc), warm_rel=rel(ws_memmo, ws_croc),
            cost_memmo=float(r.cost), cost_crocoddyl=float(b["cost"]), cost_rel=rel(r.cost, b["cost"]),
            xs_max_abs_diff=float(np.abs(np.asarray(r.xs) - b["xs"]).max()),
            nocol_cost_memmo=float(s.cost), nocol_cost_crocoddyl=float(bn["cost"]), nocol_rel=rel(s.cost, bn["cost"]),
        )
        if k == 0:
            # Term by term at the warm start: memmo.ocp.avoid(collision=True) vs the Crocoddyl
            # build, one term active at a time.
            base.ocp.set_target(theta)
            ct = base.ocp.per_term_costs(xs, us)
            o = memmo_ocp(mem, base, theta, collision=True)
            names = o.costs.names
            terms = {}
            for keep in names:
                for n in names:
                    o.costs.change_cost_status(n, n == keep)
                mc = o.problem.calc(xs, us)
                terms[keep] = dict(memmo=mc, crocoddyl=ct.get(keep), rel=abs(mc - ct[keep]) / max(abs(ct[keep]), 1e-9))
            row["terms_at_warm_start"] = terms
            if base.meta["model"] == "talos-wb22":
                row["u_ref_max_abs_diff"] = float(np.abs(np.asarray(o.u_ref) - base.ocp.u_qs).max())
        out.append(row)
    return out


# ------------------------------------------------------------------------------------------
# Timing
# ------------------------------------------------------------------------------------------
def med_time(f, reps, clock=time.thread_time):
    ts = []
    for _ in range(reps):
        t = clock()
        f()
        ts.append(clock() - t)
    return float(np.median(ts))


def time_breakdown(mem, base, base_nc, targets, reps):
    """Where a query's time goes, without a profiler, in CPU time of the calling thread
    (time.thread_time: robust to the preemption of an oversubscribed machine): memmo's own
    timings (lookup / refine / total, Rust side, wall) against the Python wall and CPU time of
    the query; the refinement split by Memory.refine with 0, 1 and 2 iterations (0 = one
    problem.calc of the warm start); the line-search step of each iteration; and one
    problem.calc / calcDiff of both libraries (called from Python with the warm start, list
    conversion included)."""
    rows = []
    for theta in targets:
        d, i = base.tree.query(theta)
        nid = int(base.ids[i])
        xs_l, us_l = base.warm_start(i)
        xs, us = np.array(xs_l), np.array(us_l)
        wall, cpu, tot, look, ref = [], [], [], [], []
        for _ in range(reps):
            t, c = time.perf_counter(), time.thread_time()
            r = mem.query(theta)
            cpu.append(time.thread_time() - c)
            wall.append(time.perf_counter() - t)
            tot.append(r.timings["total_s"]), look.append(r.timings["lookup_s"]), ref.append(r.timings["refine_s"])
        it = {n: med_time(lambda: mem.refine(theta, xs, us, iters=n), reps) for n in (0, 1, 2)}
        o = memmo_ocp(mem, base, theta, collision=True)
        ms = memmo.SolverFDDP(o.problem)
        steps = []
        for n in (1, 2):
            ms.solve(xs_l, us_l, n, False)
            steps.append(ms.step_length)
        base.ocp.set_target(theta)
        base_nc.ocp.set_target(theta)
        cs = base.ocp.solver
        csteps = []
        for n in (1, 2):
            cs.solve(xs_l, us_l, n, False)
            csteps.append(cs.stepLength)
        cn = base_nc.ocp.solver
        rows.append(dict(
            neighbour=nid, query_wall_s=float(np.median(wall)), query_cpu_s=float(np.median(cpu)), total_s=float(np.median(tot)),
            lookup_s=float(np.median(look)), refine_s=float(np.median(ref)),
            refine_0_s=it[0], refine_1_s=it[1], refine_2_s=it[2], memmo_step_lengths=steps, crocoddyl_step_lengths=csteps,
            memmo_calc_s=med_time(lambda: o.problem.calc(xs, us), reps), memmo_calc_diff_s=med_time(lambda: o.problem.calc_diff(xs, us), reps),
            croc_calc_s=med_time(lambda: base.ocp.problem.calc(xs_l, us_l), reps), croc_calc_diff_s=med_time(lambda: base.ocp.problem.calcDiff(xs_l, us_l), reps),
            croc_nocol_calc_s=med_time(lambda: base_nc.ocp.problem.calc(xs_l, us_l), reps), croc_nocol_calc_diff_s=med_time(lambda: base_nc.ocp.problem.calcDiff(xs_l, us_l), reps),
            croc_solve2_s=med_time(lambda: cs.solve(xs_l, us_l, 2, False), reps), croc_nocol_solve2_s=med_time(lambda: cn.solve(xs_l, us_l, 2, False), reps),
        ))
    keys = [k for k in rows[0] if k.endswith("_s")]
    med = {k: float(np.median([r[k] for r in rows])) for k in keys}
    return dict(per_target=rows, median=med)


def print_breakdown(name, b):
    m = b["median"]
    us = lambda k: m[k] * 1e6  # noqa: E731
    print(f"   where memmo's query time goes (medians over {len(b['per_target'])} targets; CPU time of the calling thread unless 'wall'):")
    print(f"     query: wall {us('query_wall_s'):.0f} us (Rust total {us('total_s'):.0f} wall: lookup {us('lookup_s'):.1f}, refine {us('refine_s'):.0f}; "
          f"binding {us('query_wall_s') - us('total_s'):.0f}), CPU {us('query_cpu_s'):.0f} us")
    print(f"     Memory.refine with 0 / 1 / 2 iterations: {us('refine_0_s'):.0f} / {us('refine_1_s'):.0f} / {us('refine_2_s'):.0f} us CPU "
          f"(0 = one problem.calc + copies)")
    print(f"     one problem.calc / calcDiff from Python: memmo {us('memmo_calc_s'):.0f} / {us('memmo_calc_diff_s'):.0f} us, "
          f"Crocoddyl {us('croc_calc_s'):.0f} / {us('croc_calc_diff_s'):.0f} us, Crocoddyl without collision {us('croc_nocol_calc_s'):.0f} / {us('croc_nocol_calc_diff_s'):.0f} us")
    print(f"     2-iteration solve: Crocoddyl {us('croc_solve2_s'):.0f} us, without collision {us('croc_nocol_solve2_s'):.0f} us (memmo {us('refine_2_s'):.0f})")
    steps = [r["memmo_step_lengths"] for r in b["per_target"]]
    csteps = [r["crocoddyl_step_lengths"] for r in b["per_target"]]
    print(f"     line-search steps of iterations 1, 2: memmo {steps}, Crocoddyl {csteps}")


def time_memmo(mem, targets):
    lat = []
    c = time.process_time()
    for th in targets:
        t = time.perf_counter()
        r = mem.query(th, k=1, refine_iters=2)
        lat.append(time.perf_counter() - t)
        _ = r.xs
    return lat, time.process_time() - c


def time_memmo_threads(mem, targets, nthreads=2):
    chunks = [targets[k::nthreads] for k in range(nthreads)]
    lats = [[] for _ in range(nthreads)]
    barrier = threading.Barrier(nthreads + 1)

    def work(k):
        barrier.wait()
        for th in chunks[k]:
            t = time.perf_counter()
            mem.query(th, k=1, refine_iters=2)
            lats[k].append(time.perf_counter() - t)

    ts = [threading.Thread(target=work, args=(k,)) for k in range(nthreads)]
    for t in ts:
        t.start()
    barrier.wait()
    t0, c = time.perf_counter(), time.process_time()
    for t in ts:
        t.join()
    return time.perf_counter() - t0, [x for lat in lats for x in lat], time.process_time() - c


def control_scaling(n=24, size=160):
    """Thread scaling available right now: the throughput of a GIL-free numpy workload (matrix
    products, 1 BLAS thread) on 2 threads over 1 thread. With the kernel's autogroup scheduling
    on a loaded machine, a process gets a fixed CPU share however many threads it runs, and
    this is about 1.0 too."""
    a = np.random.default_rng(0).random((size, size))

    def work(m):
        for _ in range(m):
            a @ a

    out = []
    for nt in (1, 2):
        ts = [threading.Thread(target=work, args=(n // nt,)) for _ in range(nt)]
        t = time.perf_counter()
        for x in ts:
            x.start()
        for x in ts:
            x.join()
        out.append(time.perf_counter() - t)
    return out[0] / out[1]


def time_baseline(base, targets):
    lat = []
    c = time.process_time()
    for th in targets:
        t = time.perf_counter()
        base.query(th)
        lat.append(time.perf_counter() - t)
    return lat, time.process_time() - c


def stats(lat, wall, cpu):
    lat = np.asarray(lat)
    return dict(n=int(lat.size), rate_hz=lat.size / wall, cpu_rate_hz=lat.size / cpu, cpu_share=cpu / wall, median_ms=float(np.median(lat)) * 1e3,
                p99_ms=float(np.percentile(lat, 99)) * 1e3, min_ms=float(lat.min()) * 1e3, mean_ms=float(lat.mean()) * 1e3)


def bench_model(name, path, rounds, n_memmo, n_base, n_check, seed):
    print(f"\n== {name}: {path}", flush=True)
    t = time.perf_counter()
    mem = memmo.Memory.open(path)
    t_open_memmo = time.perf_counter() - t
    memq2 = memmo.Memory.open(path, threads=2)  # one query's knots on 2 cores
    t = time.perf_counter()
    base = Baseline(path, collision=True)
    t_open_base = time.perf_counter() - t
    base_nc = Baseline(path, collision=False)
    print(f"   {len(mem)} trajectories; open: memmo {t_open_memmo:.2f} s, baseline (pyarrow + cKDTree + Crocoddyl build) {t_open_base:.2f} s", flush=True)
    rng = np.random.default_rng(seed)
    check_targets = rng.uniform(BOX_LO, BOX_HI, size=(n_check, 3))
    checks = cross_check(mem, base, base_nc, check_targets)
    for c in checks:
        print(f"   check theta={np.round(c['theta'], 3).tolist()}: neighbour {c['neighbour_memmo']}/{c['neighbour_baseline']}, "
              f"warm-start cost rel {c['warm_rel']:.1e}, refined cost {c['cost_memmo']:.6f} vs {c['cost_crocoddyl']:.6f} (rel {c['cost_rel']:.1e}), "
              f"no-collision rel {c['nocol_rel']:.1e}, max |xs diff| {c['xs_max_abs_diff']:.1e}", flush=True)
    terms = checks[0]["terms_at_warm_start"]
    print("   terms at the warm start (memmo.ocp.avoid vs Crocoddyl build): " + ", ".join(f"{k} rel {v['rel']:.1e}" for k, v in terms.items()))
    if "u_ref_max_abs_diff" in checks[0]:
        print(f"   quasi-static u_ref: memmo vs Crocoddyl quasiStatic max |diff| {checks[0]['u_ref_max_abs_diff']:.1e} N m")

    bd = time_breakdown(mem, base, base_nc, check_targets, reps=7)
    print_breakdown(name, bd)

    # warm-up (the second thread builds the memory's second refiner)
    warm = rng.uniform(BOX_LO, BOX_HI, size=(6, 3))
    time_memmo(mem, warm)
    time_memmo(memq2, warm)
    time_memmo_threads(mem, list(warm))
    time_baseline(base, warm[:2])
    time_baseline(base_nc, warm[:2])

    rows = {k: dict(lat=[], wall=0.0, cpu=0.0) for k in ("memmo", "memmoq2", "memmo2", "croc_col", "croc_nocol")}
    round_ratio = {k: [] for k in ("memmoq2", "memmo2", "croc_col", "croc_nocol")}
    round_rate = {k: [] for k in rows}
    scaling = []
    timings = []
    for r in range(rounds):
        tg = rng.uniform(BOX_LO, BOX_HI, size=(n_memmo, 3))
        lm, cm = time_memmo(mem, tg)
        t_m = sum(lm) / len(lm)
        lq, cq = time_memmo(memq2, tg)
        wall2, l2, c2 = time_memmo_threads(mem, list(tg))
        scaling.append(control_scaling())
        lc, cc = time_baseline(base, tg[:n_base])
        ln, cn = time_baseline(base_nc, tg[:n_base])
        for th in tg[: max(2, n_memmo // 4)]:
            timings.append(mem.query(th).timings)
        for k, lat, c in (("memmo", lm, cm), ("memmoq2", lq, cq), ("croc_col", lc, cc), ("croc_nocol", ln, cn)):
            rows[k]["lat"] += lat
            rows[k]["wall"] += sum(lat)
            rows[k]["cpu"] += c
            round_rate[k].append(len(lat) / sum(lat))
        round_rate["memmo2"].append(len(l2) / wall2)
        rows["memmo2"]["lat"] += l2
        rows["memmo2"]["wall"] += wall2
        rows["memmo2"]["cpu"] += c2
        round_ratio["memmo2"].append((len(l2) / wall2) * t_m)
        round_ratio["memmoq2"].append(t_m / (sum(lq) / len(lq)))
        round_ratio["croc_col"].append((sum(lc) / len(lc)) / t_m)
        round_ratio["croc_nocol"].append((sum(ln) / len(ln)) / t_m)
        print(f"   round {r + 1}/{rounds}: memmo {1e3 * t_m:.2f} ms (CPU share {cm / sum(lm):.2f}), threads=2 {1e3 * sum(lq) / len(lq):.2f} ms, 2 threads {len(l2) / wall2:.0f} Hz "
              f"(numpy control 2-thread scaling {scaling[-1]:.2f}), baseline {1e3 * sum(lc) / len(lc):.1f} ms, without collision {1e3 * sum(ln) / len(ln):.1f} ms", flush=True)
    res = {}
    for k, v in rows.items():
        res[k] = stats(v["lat"], v["wall"], v["cpu"])
        # the best round: a shared machine only ever slows a round down (as bench-ocp/-server)
        res[k]["best_round_hz"] = float(max(round_rate[k]))
        res[k]["round_hz"] = [float(x) for x in round_rate[k]]
    res["memmo"]["ratio_vs_memmo"] = 1.0
    res["memmo2"]["ratio_vs_memmo"] = float(np.median(round_ratio["memmo2"]))  # throughput gain
    res["memmoq2"]["ratio_vs_memmo"] = float(np.median(round_ratio["memmoq2"]))  # one stream, 2 cores
    res["memmo2"]["control_numpy_2thread_scaling"] = float(np.median(scaling))
    for k in ("croc_col", "croc_nocol"):
        res[k]["ratio_vs_memmo"] = float(np.median(round_ratio[k]))  # memmo is this many times faster
        res[k]["ratio_rounds"] = [float(x) for x in round_ratio[k]]
    tm = {k: np.array([t[k] for t in timings]) for k in ("lookup_s", "refine_s", "total_s")}
    breakdown = {k: dict(median_us=float(np.median(v)) * 1e6, mean_us=float(v.mean()) * 1e6) for k, v in tm.items()}
    return dict(model=name, library=path, trajectories=len(mem), open_s=dict(memmo=t_open_memmo, baseline=t_open_base), checks=checks, breakdown=bd,
                results=res, timings_breakdown=breakdown, n_timing_samples=len(timings))


LABEL = {
    "memmo": "memmo Memory.query (1 thread)",
    "memmoq2": "memmo Memory.open(threads=2).query (1 stream, 2 cores)",
    "memmo2": "memmo Memory.query (2 threads)",
    "croc_col": "Python: cKDTree + Crocoddyl (Python collision residual)",
    "croc_nocol": "Python: cKDTree + Crocoddyl, no collision term (C++ only)",
}


def print_table(reports):
    print()
    hdr = f"{'model':<11} {'tool':<58} {'rate Hz':>9} {'best round':>10} {'median ms':>10} {'p99 ms':>9} {'ratio vs memmo':>15} {'vs thesis 10 Hz':>16} {'per CPU-s Hz':>13}"
    print(hdr)
    print("-" * len(hdr))
    for rep in reports:
        for k in ("memmo", "memmoq2", "memmo2", "croc_col", "croc_nocol"):
            r = rep["results"][k]
            if k == "memmo":
                ratio = "1.00"
            elif k in ("memmo2", "memmoq2"):
                ratio = f"{r['ratio_vs_memmo']:.2f}x thr."
            else:
                ratio = f"memmo {r['ratio_vs_memmo']:.1f}x"
            print(f"{rep['model']:<11} {LABEL[k]:<58} {r['rate_hz']:>9.1f} {r['best_round_hz']:>10.1f} {r['median_ms']:>10.2f} {r['p99_ms']:>9.2f} {ratio:>15} {r['rate_hz'] / THESIS_HZ:>15.1f}x {r['cpu_rate_hz']:>13.1f}")
    print()
    print("rate = queries / wall time over all rounds; best round = the fastest round's rate (a shared machine only slows a round down).")
    print("ratio vs memmo: baseline rows = memmo's speed-up over them (median of per-round time ratios, interleaved);")
    print("memmo 2 threads = throughput gain over 1 thread. vs thesis = rate / 10 Hz. per CPU-s = queries per second of")
    print("process CPU time (what a dedicated core would give, when the machine is oversubscribed).")
    for rep in reports:
        r = rep["results"]
        print(f"{rep['model']}: CPU share of this process {r['memmo']['cpu_share']:.2f} (1 thread) / {r['memmo2']['cpu_share']:.2f} (2 threads); "
              f"2-thread scaling available to any GIL-free workload at the same time (numpy control): {r['memmo2']['control_numpy_2thread_scaling']:.2f}")
    for rep in reports:
        b = rep["timings_breakdown"]
        print(f"{rep['model']}: memmo timings (median of {rep['n_timing_samples']}): lookup {b['lookup_s']['median_us']:.1f} us, "
              f"refine {b['refine_s']['median_us'] / 1e3:.3f} ms, total {b['total_s']['median_us'] / 1e3:.3f} ms (Rust side)")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arm6", default=None, help="arm6 library (default: out/library/talos-arm6-avoid.parquet or target/bench/talos-arm6-avoid.parquet)")
    ap.add_argument("--wb22", default=os.path.join(ROOT, "target/bench/talos-wb22-avoid-n200.parquet"))
    ap.add_argument("--models", default="talos-arm6,talos-wb22")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--arm6-queries", type=int, default=60, help="memmo queries per round (arm6)")
    ap.add_argument("--arm6-baseline", type=int, default=15, help="baseline queries per round (arm6)")
    ap.add_argument("--wb22-queries", type=int, default=8)
    ap.add_argument("--wb22-baseline", type=int, default=3)
    ap.add_argument("--checks", type=int, default=5, help="cross-checked targets per model")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=os.path.join(ROOT, "target/bench/memory_bench.json"))
    a = ap.parse_args()
    if a.arm6 is None:
        out = os.path.join(ROOT, "out/library/talos-arm6-avoid.parquet")
        a.arm6 = out if os.path.exists(out) else os.path.join(ROOT, "target/bench/talos-arm6-avoid.parquet")
    load0 = os.getloadavg()
    t0 = time.time()
    so_mtime0 = os.path.getmtime(memmo._core.__file__)
    reports = []
    for name in a.models.split(","):
        if name == "talos-arm6":
            reports.append(bench_model(name, a.arm6, a.rounds, a.arm6_queries, a.arm6_baseline, a.checks, a.seed))
        elif name == "talos-wb22":
            reports.append(bench_model(name, a.wb22, a.rounds, a.wb22_queries, a.wb22_baseline, a.checks, a.seed + 1))
        else:
            sys.exit(f"unknown model {name}")
    print_table(reports)
    so = memmo._core.__file__
    env = dict(
        date_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), wall_s=time.time() - t0, loadavg_start=load0, loadavg_end=os.getloadavg(),
        nproc=os.cpu_count(), crocoddyl=crocoddyl.__version__, pinocchio=pin.__version__, numpy=np.__version__,
        memmo_core=so, memmo_core_mtime=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(so_mtime0)),
        memmo_core_rebuilt_during_run=os.path.getmtime(so) != so_mtime0,
        git_head=subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip(),
        args=vars(a),
    )
    if env["memmo_core_rebuilt_during_run"]:
        print("warning: the memmo extension module was rebuilt during the run (this process kept the old one loaded)")
    print(f"memmo module built {env['memmo_core_mtime']}; load average {load0[0]:.2f} at the start, {env['loadavg_end'][0]:.2f} at the end ({os.cpu_count()} cores); wall {env['wall_s']:.0f} s")
    os.makedirs(os.path.dirname(a.json), exist_ok=True)
    with open(a.json, "w") as f:
        json.dump(dict(env=env, models=reports), f, indent=1)
    print(f"results: {os.path.relpath(a.json, ROOT)}")
    for rep in reports:
        r = rep["results"]["memmo"]
        tgt = TARGET_HZ[rep["model"]]
        ok = "met" if r["rate_hz"] >= tgt else ("met by the best round only" if r["best_round_hz"] >= tgt else "NOT met")
        print(f"target {SHORT[rep['model']]} >= {tgt:.0f} Hz (one stream): {ok}")
    for rep in reports:
        r = rep["results"]["memmo"]
        print(f"{SHORT[rep['model']]} memory rate: {r['rate_hz']:.1f} Hz (best round {r['best_round_hz']:.1f} Hz)")


if __name__ == "__main__":
    main()
