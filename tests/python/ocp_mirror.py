"""The same OCP built with Crocoddyl 3.2.1 and with memmo, through one builder.

`Lib` adapts the few differences between the two APIs (Crocoddyl's camelCase methods and
pinocchio SE3 / ReferenceFrame arguments versus memmo's snake_case methods and 4x4 arrays), so
that every problem is written once and is the same problem for both libraries.
"""

import crocoddyl
import numpy as np
import pinocchio as pin

import memmo
from conftest import pin_talos


class Lib:
    def __init__(self, name):
        self.name = name
        self.m = crocoddyl if name == "croc" else memmo

    # models
    def model(self, preset):
        return pin_talos(preset) if self.name == "croc" else memmo.load_model(preset)

    def state(self, model):
        return self.m.StateMultibody(model)

    def act_full(self, state):
        return self.m.ActuationModelFull(state)

    def act_floating(self, state):
        return self.m.ActuationModelFloatingBase(state)

    # activations
    def quad(self, nr):
        return self.m.ActivationModelQuad(nr)

    def wquad(self, w):
        return self.m.ActivationModelWeightedQuad(np.asarray(w, dtype=float))

    def barrier(self, lb, ub):
        return self.m.ActivationModelQuadraticBarrier(self.m.ActivationBounds(np.asarray(lb), np.asarray(ub)))

    def flatlog(self, nr, alpha):
        return self.m.ActivationModelQuadFlatLog(nr, alpha)

    def smooth1(self, nr, eps):
        return self.m.ActivationModelSmooth1Norm(nr, eps)

    def smooth2(self, nr, eps):
        return self.m.ActivationModelSmooth2Norm(nr, eps)

    # residuals
    def r_state(self, state, xref, nu):
        return self.m.ResidualModelState(state, xref, nu)

    def r_control(self, state, uref):
        return self.m.ResidualModelControl(state, uref)

    def r_control_grav(self, state, nu):
        return self.m.ResidualModelControlGrav(state, nu)

    def r_translation(self, state, fid, target, nu):
        return self.m.ResidualModelFrameTranslation(state, fid, np.asarray(target, dtype=float), nu)

    def r_placement(self, state, fid, M, nu):
        return self.m.ResidualModelFramePlacement(state, fid, M if self.name == "croc" else M.homogeneous, nu)

    def r_rotation(self, state, fid, R, nu):
        return self.m.ResidualModelFrameRotation(state, fid, np.asarray(R), nu)

    def r_velocity(self, state, fid, v, rf, nu):
        if self.name == "croc":
            return crocoddyl.ResidualModelFrameVelocity(state, fid, pin.Motion(np.asarray(v)), {"local": pin.LOCAL, "world": pin.WORLD, "local_world_aligned": pin.LOCAL_WORLD_ALIGNED}[rf], nu)
        return memmo.ResidualModelFrameVelocity(state, fid, np.asarray(v, dtype=float), rf, nu)

    def r_com(self, state, c, nu):
        return self.m.ResidualModelCoMPosition(state, np.asarray(c, dtype=float), nu)

    def r_force(self, state, fid, f, nc, nu):
        if self.name == "croc":
            return crocoddyl.ResidualModelContactForce(state, fid, pin.Force(np.asarray(f, dtype=float)), nc, nu)
        return memmo.ResidualModelContactForce(state, fid, np.asarray(f, dtype=float), nc, nu)

    def wrench_cone(self, R, mu, box, nf, inner, fmin, fmax):
        return self.m.WrenchCone(np.asarray(R), mu, np.asarray(box, dtype=float), nf, inner, fmin, fmax)

    def r_wrench_cone(self, state, fid, cone, nu):
        return self.m.ResidualModelContactWrenchCone(state, fid, cone, nu)

    def cop_support(self, R, box):
        return self.m.CoPSupport(np.asarray(R), np.asarray(box, dtype=float))

    def r_cop(self, state, fid, cop, nu):
        return self.m.ResidualModelContactCoPPosition(state, fid, cop, nu)

    # costs
    def cost(self, state, residual, activation=None):
        if activation is None:
            return self.m.CostModelResidual(state, residual)
        return self.m.CostModelResidual(state, activation, residual)

    def cost_sum(self, state, nu):
        return self.m.CostModelSum(state, nu)

    def add_cost(self, costs, name, cost, weight):
        if self.name == "croc":
            costs.addCost(name, cost, weight)
        else:
            costs.add_cost(name, cost, weight)

    # contacts
    def contact6d(self, state, fid, M, nu, gains):
        if self.name == "croc":
            return crocoddyl.ContactModel6D(state, fid, pin.SE3(M), pin.LOCAL, nu, np.asarray(gains, dtype=float))
        return memmo.ContactModel6D(state, fid, M.homogeneous, "local", nu, np.asarray(gains, dtype=float))

    def contacts(self, state, nu):
        return self.m.ContactModelMultiple(state, nu)

    def add_contact(self, cm, name, c):
        if self.name == "croc":
            cm.addContact(name, c)
        else:
            cm.add_contact(name, c)

    # action models and problem
    def dam_free(self, state, act, costs):
        return self.m.DifferentialActionModelFreeFwdDynamics(state, act, costs)

    def dam_contact(self, state, act, contacts, costs):
        return self.m.DifferentialActionModelContactFwdDynamics(state, act, contacts, costs, 0.0, True)

    def euler(self, dam, dt):
        return self.m.IntegratedActionModelEuler(dam, dt)

    def problem(self, x0, running, terminal):
        return self.m.ShootingProblem(x0, running, terminal)

    def solver(self, problem):
        s = self.m.SolverFDDP(problem)
        s.th_stop = 1e-9
        return s


def limits_cost(lib, state, model, nu):
    """Quadratic barrier on the state limits, residual x (-) neutral (as the anchors)."""
    nv = model.nv
    ff = model.joints[1].shortname() == "JointModelFreeFlyer" if lib.name == "croc" else model.joint_types[1] == "JointModelFreeFlyer"
    lo = np.asarray(model.lowerPositionLimit if lib.name == "croc" else model.lower_position_limit)
    hi = np.asarray(model.upperPositionLimit if lib.name == "croc" else model.upper_position_limit)
    vl = np.asarray(model.velocityLimit if lib.name == "croc" else model.velocity_limit)
    if ff:
        qlo = np.concatenate([np.full(6, -1e10), lo[7:]])
        qhi = np.concatenate([np.full(6, 1e10), hi[7:]])
    else:
        qlo, qhi = lo[:nv], hi[:nv]
    lb = np.concatenate([qlo, -vl])
    ub = np.concatenate([qhi, vl])
    lb = np.where(np.isfinite(lb) & (np.abs(lb) < 1e10), lb, -1e10)
    ub = np.where(np.isfinite(ub) & (np.abs(ub) < 1e10), ub, 1e10)
    neutral = np.concatenate([pin.neutral(model) if lib.name == "croc" else memmo.neutral(model), np.zeros(nv)])
    return lib.cost(state, lib.r_state(state, neutral, nu), lib.barrier(lb, ub))


def gravity_torque(model, q0, n_act):
    pm = model if isinstance(model, pin.Model) else None
    if pm is None:
        d = model.create_data()
        tau = memmo.rnea(model, d, q0, np.zeros(model.nv), np.zeros(model.nv))
    else:
        tau = pin.rnea(pm, pm.createData(), q0, np.zeros(pm.nv), np.zeros(pm.nv))
    return np.array(tau[len(tau) - n_act :])


def build_reach6(lib, T=100, dt=0.01, target=(0.4, 0.3, 0.0), with_limits=True, handles=None):
    """Chap. 7 arm reaching without the collision term (the anchors' reach6). One hand residual
    serves every knot; `handles` (a dict), when given, receives it as "hand"."""
    m = lib.model("talos-arm6")
    q0 = (m.referenceConfigurations["half_sitting"] if lib.name == "croc" else m.reference_configurations["half_sitting"]).copy()
    x0 = np.concatenate([q0, np.zeros(m.nv)])
    state = lib.state(m)
    act = lib.act_full(state)
    nu = act.nu
    hand_id = m.getFrameId("gripper_left_joint") if lib.name == "croc" else m.frame_id("gripper_left_joint")
    hand = lib.r_translation(state, hand_id, target, nu)
    if handles is not None:
        handles["hand"] = hand

    def costs(terminal):
        c = lib.cost_sum(state, nu)
        lib.add_cost(c, "xreg", lib.cost(state, lib.r_state(state, x0, nu)), 0.02)
        lib.add_cost(c, "hand", lib.cost(state, hand), 50.0 if terminal else 5.0)
        if with_limits:
            lib.add_cost(c, "limits", limits_cost(lib, state, m, nu), 1000.0)
        if not terminal:
            lib.add_cost(c, "ureg", lib.cost(state, lib.r_control_grav(state, nu)), 0.01)
        return c

    run = lib.euler(lib.dam_free(state, act, costs(False)), dt)
    ter = lib.euler(lib.dam_free(state, act, costs(True)), 0.0)
    return lib.problem(x0, [run] * T, ter), x0, gravity_torque(m, q0, nu)


def build_reach22(lib, T=100, dt=0.01):
    """Chap. 4 whole-body reaching with two 6D sole contacts (the anchors' reach22)."""
    m = lib.model("talos-wb22")
    q0 = (m.referenceConfigurations["half_sitting"] if lib.name == "croc" else m.reference_configurations["half_sitting"]).copy()
    x0 = np.concatenate([q0, np.zeros(m.nv)])
    state = lib.state(m)
    act = lib.act_floating(state)
    nu = act.nu
    fid = (lambda n: m.getFrameId(n)) if lib.name == "croc" else (lambda n: m.frame_id(n))
    lf, rf, hand = fid("left_sole_link"), fid("right_sole_link"), fid("gripper_left_joint")
    pm = pin_talos("talos-wb22")
    pd = pm.createData()
    pin.framesForwardKinematics(pm, pd, q0)
    com0 = pin.centerOfMass(pm, pd, q0)
    target = pd.oMf[hand].translation.copy() + np.array([0.2, 0.1, 0.1])
    feet = {lf: pin.SE3(pd.oMf[lf]), rf: pin.SE3(pd.oMf[rf])}
    wx = np.array([0] * 3 + [10000] * 3 + [500] * 12 + [500] * 2 + [50] * 4 + [500] * 4 + [10] * 6 + [10] * 12 + [10] * 2 + [1] * 4 + [10] * 4, dtype=float)

    def costs(terminal):
        c = lib.cost_sum(state, nu)
        lib.add_cost(c, "xreg", lib.cost(state, lib.r_state(state, x0, nu), lib.wquad(wx)), 0.02)
        lib.add_cost(c, "hand", lib.cost(state, lib.r_translation(state, hand, target, nu), lib.flatlog(3, 0.2**2)), 250.0 if terminal else 25.0)
        lib.add_cost(c, "com", lib.cost(state, lib.r_com(state, com0, nu)), 500.0)
        if not terminal:
            lib.add_cost(c, "ureg", lib.cost(state, lib.r_control(state, nu)), 0.001)
            lib.add_cost(c, "limits", limits_cost(lib, state, m, nu), 1000.0)
        return c

    def contacts():
        cm = lib.contacts(state, nu)
        for f in (lf, rf):
            lib.add_contact(cm, f"c{f}", lib.contact6d(state, f, feet[f], nu, [0.0, 50.0]))
        return cm

    run = lib.euler(lib.dam_contact(state, act, contacts(), costs(False)), dt)
    ter = lib.euler(lib.dam_contact(state, act, contacts(), costs(True)), 0.0)
    return lib.problem(x0, [run] * T, ter), x0, gravity_torque(pm, q0, nu)


def build_walk(lib, phases=(("DS", 10), ("SS_L", 55), ("DS", 10), ("SS_R", 55), ("DS", 20)), step=0.15, height=0.05):
    """Walking on legs14 (the anchors' walk14 by default: DS 10 | SS left stance 55 | DS 10 |
    SS right stance 55 | DS 20): swing-foot placement tracking (linear + sine bump), wrench-cone and
    CoP barriers, weighted xreg, ureg around the double-support quasi-static torque (computed by
    Crocoddyl and used by both libraries)."""
    m = lib.model("talos-legs14")
    pm = pin_talos("talos-legs14")
    pd = pm.createData()
    q0 = pm.referenceConfigurations["half_sitting"].copy()
    x0 = np.concatenate([q0, np.zeros(pm.nv)])
    pin.framesForwardKinematics(pm, pd, q0)
    state = lib.state(m)
    act = lib.act_floating(state)
    nu = act.nu
    lf, rf = pm.getFrameId("left_sole_link"), pm.getFrameId("right_sole_link")
    feet0 = {lf: pin.SE3(pd.oMf[lf]), rf: pin.SE3(pd.oMf[rf])}
    mass = sum(i.mass for i in pm.inertias)
    cone = lib.wrench_cone(np.eye(3), 0.7, [0.2, 0.1], 4, True, 0.0, 2.0 * mass * 9.81)
    cop = lib.cop_support(np.eye(3), [0.2, 0.1])
    wx = np.array([0.0, 100.0, 100.0] + [50.0] * 3 + [1.0] * 12 + [10.0] * 2 + [1.0] * 6 + [0.1] * 12 + [1.0] * 2)
    # quasi-static double-support torque, by Crocoddyl, shared by both libraries
    cs = crocoddyl.StateMultibody(pm)
    ca = crocoddyl.ActuationModelFloatingBase(cs)
    cm = crocoddyl.ContactModelMultiple(cs, ca.nu)
    for f in (lf, rf):
        cm.addContact(pm.frames[f].name, crocoddyl.ContactModel6D(cs, f, feet0[f], pin.LOCAL, ca.nu, np.array([0.0, 50.0])))
    am = crocoddyl.IntegratedActionModelEuler(crocoddyl.DifferentialActionModelContactFwdDynamics(cs, ca, cm, crocoddyl.CostModelSum(cs, ca.nu)), 0.01)
    ug = am.quasiStatic(am.createData(), x0)

    def node(stance, swing, terminal=False):
        cmm = lib.contacts(state, nu)
        for f in stance:
            lib.add_contact(cmm, pm.frames[f].name, lib.contact6d(state, f, feet0[f], nu, [0.0, 50.0]))
        c = lib.cost_sum(state, nu)
        lib.add_cost(c, "xreg", lib.cost(state, lib.r_state(state, x0, nu), lib.wquad(wx)), 0.1)
        lib.add_cost(c, "limits", limits_cost(lib, state, m, nu), 1000.0)
        if not terminal:
            lib.add_cost(c, "ureg", lib.cost(state, lib.r_control(state, ug)), 0.005)
            for f in stance:
                lib.add_cost(c, f"wrench_{f}", lib.cost(state, lib.r_wrench_cone(state, f, cone, nu), lib.barrier(np.asarray(cone.lb), np.asarray(cone.ub))), 0.001)
                lib.add_cost(c, f"cop_{f}", lib.cost(state, lib.r_cop(state, f, cop, nu), lib.barrier(np.asarray(cop.lb), np.asarray(cop.ub))), 10.0)
        for f, ref in swing:
            lib.add_cost(c, f"foot_{f}", lib.cost(state, lib.r_placement(state, f, ref, nu)), 1000.0)
        return lib.euler(lib.dam_contact(state, act, cmm, c), 0.0 if terminal else 0.01)

    running = []
    for kind, n in phases:
        if kind == "DS":
            running += [node((lf, rf), [])] * n
        else:
            stance, swing = (lf, rf) if kind == "SS_L" else (rf, lf)
            p0 = feet0[swing].translation.copy()
            for k in range(n):
                s = (k + 1) / n
                ref = pin.SE3(feet0[swing].rotation, p0 + np.array([step * s, 0.0, height * np.sin(np.pi * s)]))
                running.append(node((stance,), [(swing, ref)]))
            feet0[swing] = pin.SE3(feet0[swing].rotation, p0 + np.array([step, 0.0, 0.0]))
    return lib.problem(x0, running, node((lf, rf), [], terminal=True)), x0, np.asarray(ug)
