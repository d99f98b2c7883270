"""memmo.ocp builders (reach, avoid, walk, push, stairs) and the collision / locomotion residuals.

* every builder solves with FDDP from its default warm start (short horizons where the full ones
  are slow),
* avoid keeps the forearm capsule clear of the pole for a target behind it, reached from a
  memory-like warm start; the capsule distance agrees with Coal,
* avoid without the collision term and walk (with Crocoddyl's CoP barrier) give Crocoddyl 3.2.1's
  costs on problems Crocoddyl builds from the same parameters,
* walking phases have the right contacts, force and placement references; the receding-horizon
  helper appends Alg. 2's models,
* bad parameters give clear errors.
"""

import coal
import crocoddyl
import numpy as np
import pinocchio as pin
import pytest

import memmo
from conftest import pin_talos
from ocp_mirror import Lib, limits_cost

REL = 1e-6


def solve(ocp, maxiter=100, xs=None, us=None):
    s = memmo.SolverFDDP(ocp.problem)
    s.th_stop = 1e-9
    wx, wu = ocp.warm_start()
    c0 = ocp.problem.calc(xs or wx, us or wu)
    conv = s.solve(xs or wx, us or wu, maxiter, False)
    return s, conv, c0


def hand_position(model, x, frame):
    d = model.create_data()
    memmo.frames_forward_kinematics(model, d, x[: model.nq])
    return memmo.frame_placement(model, d, frame)[:3, 3]


# ------------------------------------------------------------------------------------- avoid
def test_avoid_arm6_defaults_solve_and_stay_clear():
    o = memmo.ocp.avoid()
    problem, x0, xs, us = o
    assert problem.T == 100 and len(xs) == 101 and len(us) == 100
    assert np.allclose(o.target, [0.4, 0.3, 0.0])
    # thesis Sec. 7.4.2: the cost starts 15 cm from the pole's axis; "surface": 15 cm of clearance
    assert o.collision.threshold == pytest.approx(0.15)
    assert memmo.ocp.avoid(horizon=2, collision_threshold="surface").collision.threshold == pytest.approx(0.22)
    assert memmo.ocp.avoid_scenario()["collision_threshold"] == "axis"
    with pytest.raises(ValueError, match="'axis' or 'surface', got 'centre'"):
        memmo.ocp.avoid(horizon=2, collision_threshold="centre")
    with pytest.raises(ValueError, match="would start inside the collision"):
        memmo.ocp.avoid(horizon=2, d_min=0.05)
    assert o.costs.names_at(0) == ["xreg", "ureg", "hand", "limits", "collision"]
    assert o.costs.names_at(100) == ["xreg", "hand", "collision"]
    assert o.costs.weight("collision", 0) == 10000.0 and o.costs.weight("hand", 100) == 50.0
    tau = memmo.rnea(o.model, o.model.create_data(), x0[:6], np.zeros(6), np.zeros(6))
    assert np.allclose(us[0], tau, atol=1e-8)
    s, conv, c0 = solve(o)
    assert conv and s.cost < c0
    clear = o.min_clearance(s.xs)
    assert clear > 0.1, f"forearm-pole clearance {clear}"


def test_avoid_target_behind_the_pole_from_a_memory_like_warm_start():
    target = np.array([0.65, 0.05, 0.0])  # behind the pole (x 0.6, y 0.3), on its far side
    # A memory-like warm start: the solution of a reaching problem to a via point in front of
    # the pole's far side (a trajectory that already goes around the pole).
    via = memmo.ocp.avoid(target=(0.45, 0.0, 0.0))
    sv, conv_v, _ = solve(via)
    assert conv_v
    o = memmo.ocp.avoid(target=target)
    s, conv, c0 = solve(o, 200, [np.array(x) for x in sv.xs], [np.array(u) for u in sv.us])
    assert conv
    clear = o.min_clearance(s.xs)
    err = np.linalg.norm(hand_position(o.model, s.xs[-1], o.frames["gripper_left_joint"]) - target)
    print(f"behind the pole: clearance {clear:.4f} m, hand error {err:.4f} m, {s.iter} iterations")
    # the cost starts at 8 cm of clearance (15 cm from the pole's axis) and holds the forearm
    # well clear of the surface
    assert 0.05 < clear < 0.08 + 1e-3 and err < 0.1
    # Without the collision term the forearm cuts much closer to the pole.
    free = memmo.ocp.avoid(target=target, collision=False)
    sf, _, _ = solve(free, 200, [np.array(x) for x in sv.xs], [np.array(u) for u in sv.us])
    print(f"without the collision cost: clearance {o.min_clearance(sf.xs):.4f} m")
    assert o.min_clearance(sf.xs) < clear - 0.04
    # The collision cost can also be switched off at run time.
    assert o.costs.change_cost_status("collision", False) == 101
    assert not o.costs.is_active("collision", 50)


def test_avoid_wb22_short_horizon_solves_with_contacts_and_com():
    o = memmo.ocp.avoid(robot="talos-wb22", horizon=30)
    assert o.costs.names_at(0) == ["xreg", "ureg", "hand", "limits", "com", "collision"]
    assert np.allclose(o.target, [0.4, 0.3, 1.0])
    a, b, r = o.collision.pole
    assert np.allclose(a, [0.6, 0.3, 0.0]) and np.allclose(b, [0.6, 0.3, 2.0]) and r == 0.02
    s, conv, c0 = solve(o, 60)
    assert s.cost < c0 and s.is_feasible
    assert o.min_clearance(s.xs) > 0.1


def test_capsule_distance_agrees_with_coal():
    model = memmo.load_model("talos-arm6")
    state = memmo.StateMultibody(model)
    elbow, hand = model.frame_id("arm_left_4_joint"), model.frame_id("gripper_left_joint")
    arm = memmo.Capsule.between_frames(model, elbow, hand, 0.05)
    pole = memmo.Capsule.vertical_pole(0.6, 0.3, -1.0, 1.0, 0.02)
    res = memmo.ResidualModelCapsulePair(state, arm, pole)
    costs = memmo.CostModelSum(state, 6)
    costs.add_cost("col", memmo.CostModelResidual(state, memmo.ActivationModel2NormBarrier(3, 0.22), res), 1.0)
    dam = memmo.DifferentialActionModelFreeFwdDynamics(state, memmo.ActuationModelFull(state), costs)
    data = dam.create_data()
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = model.reference_configurations["half_sitting"] + rng.uniform(-1.0, 1.0, 6)
        x = np.concatenate([q, np.zeros(6)])
        dam.calc(data, x, np.zeros(6))
        r, _, _ = dam.residual(data, "col")
        d = model.create_data()
        memmo.frames_forward_kinematics(model, d, q)
        pa, pb = memmo.frame_placement(model, d, elbow)[:3, 3], memmo.frame_placement(model, d, hand)[:3, 3]
        ax = pb - pa
        L = np.linalg.norm(ax)
        z = ax / L
        Rm = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), z).matrix()
        req, out = coal.DistanceRequest(), coal.DistanceResult()
        dc = coal.distance(coal.Capsule(0.05, L), coal.Transform3s(Rm, 0.5 * (pa + pb)), coal.Capsule(0.02, 2.0), coal.Transform3s(np.eye(3), np.array([0.6, 0.3, 0.0])), req, out)
        ours = np.linalg.norm(r) - 0.07
        if dc > 0:
            assert ours == pytest.approx(dc, abs=1e-6)
        else:
            assert ours <= 1e-6


def _croc_avoid(lib, preset, o, T):
    """Crocoddyl's version of memmo.ocp.avoid(collision=False) from the same parameters."""
    m = lib.model(preset)
    pm = pin_talos(preset)
    pd = pm.createData()
    q0 = pm.referenceConfigurations["half_sitting"].copy()
    x0 = np.concatenate([q0, np.zeros(pm.nv)])
    pin.framesForwardKinematics(pm, pd, q0)
    state = lib.state(m)
    wb = preset == "talos-wb22"
    act = lib.act_floating(state) if wb else lib.act_full(state)
    nu = act.nu
    hand = pm.getFrameId("gripper_left_joint")
    if wb:
        wq = [100] * 3 + [500] * 3 + [500] * 12 + [10000] * 2 + [20] * 4 + [500] * 4
        wv = [100] * 6 + [100] * 12 + [100] * 2 + [1000] * 4 + [100] * 4
    else:
        wq, wv = [10000] * 2 + [20] * 4, [100] * 2 + [1000] * 4
    wx = np.array(wq + wv, dtype=float)
    com0 = pin.centerOfMass(pm, pd, q0)

    def costs(terminal):
        c = lib.cost_sum(state, nu)
        lib.add_cost(c, "xreg", lib.cost(state, lib.r_state(state, x0, nu), lib.wquad(wx)), 0.02)
        lib.add_cost(c, "hand", lib.cost(state, lib.r_translation(state, hand, o.target, nu), lib.flatlog(3, 0.04)), 50.0 if terminal else 5.0)
        if wb:
            lib.add_cost(c, "com", lib.cost(state, lib.r_com(state, com0, nu)), 500.0)
        if not terminal:
            ures = lib.r_control(state, o.u_ref) if wb else lib.r_control_grav(state, nu)
            lib.add_cost(c, "ureg", lib.cost(state, ures), 0.01)
            lib.add_cost(c, "limits", limits_cost(lib, state, m, nu), 1000.0)
        return c

    if wb:
        def contacts():
            cm = lib.contacts(state, nu)
            for f in ("left_sole_link", "right_sole_link"):
                fi = pm.getFrameId(f)
                lib.add_contact(cm, f, lib.contact6d(state, fi, pd.oMf[fi], nu, [0.0, 50.0]))
            return cm
        run = [lib.euler(lib.dam_contact(state, act, contacts(), costs(False)), 0.01) for _ in range(T)]
        ter = lib.euler(lib.dam_contact(state, act, contacts(), costs(True)), 0.0)
    else:
        run = [lib.euler(lib.dam_free(state, act, costs(False)), 0.01) for _ in range(T)]
        ter = lib.euler(lib.dam_free(state, act, costs(True)), 0.0)
    return lib.problem(x0, run, ter)


def _same_iterates(croc_problem, ocp, iters=(1, 2, 3)):
    croc_problem.nthreads = 1
    cs = crocoddyl.SolverFDDP(croc_problem)
    cs.th_stop = 1e-9
    xs, us = ocp.warm_start()
    c0 = croc_problem.calc(xs, us)
    m0 = ocp.problem.calc(xs, us)
    assert abs(m0 - c0) <= REL * abs(c0), f"cost at the warm start {m0} vs {c0}"
    ms = memmo.SolverFDDP(ocp.problem)
    ms.th_stop = 1e-9
    for it in iters:
        cs.solve(xs, us, it, False)
        ms.solve(xs, us, it, False)
        assert abs(ms.cost - cs.cost) <= REL * abs(cs.cost), f"cost after {it} iterations {ms.cost} vs {cs.cost}"


@pytest.mark.parametrize("preset,T", [("talos-arm6", 100), ("talos-wb22", 30)])
def test_avoid_without_collision_matches_crocoddyl(preset, T):
    o = memmo.ocp.avoid(robot=preset, collision=False, horizon=T, target=(0.45, 0.15, 0.05) if preset == "talos-arm6" else (0.35, 0.4, 0.95))
    _same_iterates(_croc_avoid(Lib("croc"), preset, o, T), o)


# ------------------------------------------------------------------------------------- reach
def test_reach_wb22_short_horizon():
    o = memmo.ocp.reach(horizon=30)
    hand = o.frames["gripper_left_joint"]
    h0 = hand_position(o.model, o.x0, hand)
    assert np.allclose(o.target, h0 + [0.2, 0.1, 0.1])
    assert o.costs.weight("hand", 0) == 25.0 and o.costs.weight("hand", 30) == 250.0
    assert o.costs.weight("ureg", 0) == 0.001 and o.costs.weight("com", 30) == 500.0
    s, conv, c0 = solve(o, 100)
    assert conv and s.cost < c0
    e = np.linalg.norm(hand_position(o.model, s.xs[-1], hand) - o.target)
    assert e < 0.5 * np.linalg.norm(h0 - o.target)


# ------------------------------------------------------------------------------------- walk
def test_walk_phases_contacts_and_references():
    o = memmo.ocp.walk()
    sch = o.horizon.schedule
    assert (sch["n_double"], sch["n_single"], sch["n_steps"]) == (30, 110, None)
    mg, fmin = sch["weight"], sch["f_min"]
    assert mg == pytest.approx(o.model.total_mass() * 9.81)
    k = o.knots
    assert len(k) == 151
    assert [k[i]["phase"] for i in (0, 29, 30, 139, 140)] == ["double", "double", "single", "single", "double"]
    assert k[0]["contacts"] == (True, True) and k[30]["contacts"] == (True, False) and k[140]["contacts"] == (True, True)
    assert k[30]["swing"] == "right"
    assert k[0]["force"] == pytest.approx((mg / 2, mg / 2))
    assert k[29]["force"] == pytest.approx((mg - fmin, fmin))
    assert k[60]["force"] == pytest.approx((mg, 0.0))
    assert k[140]["force"] == pytest.approx((mg - fmin, fmin))  # previous stance, landed foot
    lf0, rf0 = sch["initial_feet"]
    land = k[30]["step_reference"][:3, 3]
    assert np.allclose(land, lf0[:3, 3] + [0.1, -0.2, 0.01])  # other foot + (dx, -dy, 1 cm)
    assert np.allclose(k[30]["references"][1], rf0)
    mid = k[85]["references"][1][:3, 3]
    assert mid[2] - 0.5 * (rf0[2, 3] + land[2]) == pytest.approx(0.05)
    assert np.allclose(k[140]["feet"][1][:3, 3], lf0[:3, 3] + [0.1, -0.2, 0.0])
    assert o.costs.names_at(40) == ["xreg", "ureg", "limits", "foot_right", "wrench_left", "cop_left"]
    assert np.allclose(o.costs.reference("wrench_left", 40), [0, 0, mg, 0, 0, 0])
    assert o.costs.weight("foot_right", 40) == 1000.0 and o.costs.weight("wrench_left", 40) == 0.001
    # Bezier helper: zero velocity at the ends, apex at the middle.
    p0, p1 = np.zeros(3), np.array([0.2, 0.0, 0.0])
    assert np.allclose(memmo.ocp.bezier_swing(p0, p1, 0.05, 0.5), [0.1, 0.0, 0.05])
    assert np.linalg.norm(memmo.ocp.bezier_swing(p0, p1, 0.05, 1e-3)) < 1e-8


def test_walk_solves_and_recedes():
    o = memmo.ocp.walk()
    s, conv, c0 = solve(o, 60)
    assert conv and s.cost < c0
    rf = o.frames["right_sole_link"]
    assert hand_position(o.model, s.xs[85], rf)[2] > 0.02  # the swing foot lifts
    # MPC: shift by one knot with Alg. 2's next model, new x0, one iteration.
    h = o.horizon
    assert h.next_knot == 150
    xs, us = [np.array(x) for x in s.xs], [np.array(u) for u in s.us]
    for _ in range(3):
        info = h.recede(o.problem)
        o.problem.x0 = xs[1]
        xs, us = xs[1:] + [xs[-1]], us[1:] + [us[-1]]
        s.solve(xs, us, 1, False)
        xs, us = [np.array(x) for x in s.xs], [np.array(u) for u in s.us]
        assert np.isfinite(s.cost)
    assert info["knot"] == 152 and h.next_knot == 153
    assert h.knot(152)["phase"] == "double" and h.knot(152)["step"] == 1  # before the second step
    h.stop()  # the second step has not lifted yet: it is cancelled
    assert h.schedule["n_steps"] == 1
    assert h.knot(153)["phase"] == "final_double"
    assert h.knot(10_000)["phase"] == "standing"


def _croc_walk(lib, o):
    """Crocoddyl's walk from the knots of memmo.ocp.walk(cop='barrier', weights={'wrench': 0})."""
    m = lib.model("talos-legs14")
    pm = pin_talos("talos-legs14")
    state = lib.state(m)
    act = lib.act_floating(state)
    nu = act.nu
    lf, rf = pm.getFrameId("left_sole_link"), pm.getFrameId("right_sole_link")
    x0 = o.x0
    wx = np.array([0.0] * 3 + [10000.0] * 3 + [10.0] * 12 + [100.0] * 2 + [10.0] * 20)
    cop = lib.cop_support(np.eye(3), [0.2, 0.1])

    def node(k, terminal):
        cm = lib.contacts(state, nu)
        for i, f in enumerate((lf, rf)):
            if k["contacts"][i] and not terminal:
                lib.add_contact(cm, pm.frames[f].name, lib.contact6d(state, f, pin.SE3(k["feet"][i]), nu, [0.0, 50.0]))
        c = lib.cost_sum(state, nu)
        lib.add_cost(c, "xreg", lib.cost(state, lib.r_state(state, x0, nu), lib.wquad(wx)), 0.1)
        if not terminal:
            lib.add_cost(c, "ureg", lib.cost(state, lib.r_control(state, o.u_ref)), 0.005)
            lib.add_cost(c, "limits", limits_cost(lib, state, m, nu), 1000.0)
        for i, (f, name) in enumerate(((lf, "left"), (rf, "right"))):
            if terminal or k["swing"] == name or k["contacts"] == (True, True):
                ref = pin.SE3(k["references"][i])
                lib.add_cost(c, f"foot_{name}", lib.cost(state, lib.r_placement(state, f, ref, nu), lib.flatlog(6, 0.04)), 1000.0)
            if k["contacts"][i] and not terminal:
                lib.add_cost(c, f"cop_{name}", lib.cost(state, lib.r_cop(state, f, cop, nu), lib.barrier(np.asarray(cop.lb), np.asarray(cop.ub))), 10.0)
        if terminal:
            return lib.euler(lib.dam_free(state, act, c), 0.0)
        return lib.euler(lib.dam_contact(state, act, cm, c), 0.01)

    T = len(o.knots) - 1
    return lib.problem(x0, [node(k, False) for k in o.knots[:T]], node(o.knots[T], True))


def test_walk_matches_crocoddyl_on_every_phase():
    gait = {"step_length": 0.05, "step_width": 0.2, "t_single": 0.15, "t_double": 0.05}
    o = memmo.ocp.walk(horizon=45, gait=gait, cop="barrier", weights={"wrench": 0.0})
    assert [k["phase"] for k in o.knots[::5]] == ["double", "single", "single", "single", "double", "single", "single", "single", "double", "single"]
    _same_iterates(_croc_walk(Lib("croc"), o), o)


# ------------------------------------------------------------------------------------- push, stairs
def test_push_builds_trajectory_free_costs_and_improves():
    o = memmo.ocp.push(horizon=40)
    sch = o.horizon.schedule
    assert (sch["n_double"], sch["n_single"]) == (20, 80)
    assert o.costs.names_at(30) == ["xreg", "ureg", "limits", "rotation_right", "high_fly_right", "wrench_left", "cop_left", "feet_collision", "com_velocity"]
    assert "height_left" in o.costs.names_at(0) and "com" in o.costs.names_at(40)
    assert o.costs.weight("com", 40) == 100.0 and o.costs.weight("feet_collision", 0) == 3000.0
    c0 = memmo.center_of_mass(o.model, o.model.create_data(), o.x0[: o.model.nq])
    assert np.allclose(o.costs.reference("com", 40), c0 + [1.0, 0.0, 0.0])
    s, _, cost0 = solve(o, 15)
    assert s.cost < cost0 and np.isfinite(s.cost)


def test_push_solves_a_step_the_foot_lifts_lands_ahead_and_the_com_moves():
    """The trajectory-free step solved over a whole step (20 + 80 + 10 knots): the right foot
    lifts, lands ahead (no footstep is prescribed) and stays; the CoM moves toward the target."""
    o = memmo.ocp.push(horizon=110)
    s, _, cost0 = solve(o, 100)
    assert s.cost < 0.5 * cost0
    m, d = o.model, o.model.create_data()
    rf = m.frame_id("right_sole_link")

    def foot(k):
        memmo.frames_forward_kinematics(m, d, np.asarray(s.xs[k])[: m.nq])
        return memmo.frame_placement(m, d, rf)[:3, 3].copy()

    start, end = foot(0), foot(110)
    apex = max(foot(k)[2] for k in range(20, 100)) - start[2]
    assert apex > 0.005 and abs(end[2] - start[2]) < 0.003
    assert end[0] - start[0] > 0.08 and np.linalg.norm(foot(100) - end) < 0.01
    com = [memmo.center_of_mass(m, d, np.asarray(s.xs[k])[: m.nq]) for k in (0, 110)]
    assert com[1][0] - com[0][0] > 0.02


def test_stairs_follow_the_contact_plan():
    o = memmo.ocp.stairs(horizon=60)
    h = o.horizon
    assert h.schedule["n_steps"] == 6
    foot, M = h.footstep(0)
    assert foot == "right" and M[2, 3] == pytest.approx(0.06, abs=1e-5)
    _, M6 = h.footstep(5)
    assert M6[2, 3] == pytest.approx(0.56, abs=1e-5)
    k = h.knot(120)
    assert k["phase"] == "single" and k["swing"] == "right"
    sig = np.asarray(memmo.ocp.stairs(horizon=130).costs.reference("high_fly_right", 120))
    ground = 0.5 * (h.schedule["initial_feet"][0][2, 3] + h.schedule["initial_feet"][1][2, 3])
    assert sig == pytest.approx([M[2, 3] - ground + 0.03, M[0, 3] - 0.16, 0.01])
    # The default warm start: x0 with each knot's quasi-static control (Crocoddyl's quasiStatic).
    assert np.allclose(o.us, o.problem.quasi_static(o.xs[:-1]))
    # A given contact plan.
    plan = [("right", (0.3, -0.085, 0.1)), ("left", (0.6, 0.085, 0.2))]
    p = memmo.ocp.stairs(horizon=20, footsteps=plan)
    assert p.horizon.schedule["n_steps"] == 2 and p.horizon.footstep(1)[0] == "left"


def test_stairs_solve_a_step_the_foot_lands_on_the_stair_and_the_com_rises():
    """One whole step onto the first stair (1 s double support, 1.5 s single, 0.1 s of the next
    double support) from the default warm start: FDDP converges; the right foot lands on the
    stair's footstep and stays; the CoM rises with it."""
    o = memmo.ocp.stairs(horizon=260)
    _, target = o.horizon.footstep(0)
    s, conv, c0 = solve(o, 200)
    assert conv and s.is_feasible and s.cost < 0.2 * c0
    m, d = o.model, o.model.create_data()
    rf = m.frame_id("right_sole_link")

    def foot(k):
        memmo.frames_forward_kinematics(m, d, np.asarray(s.xs[k])[: m.nq])
        return memmo.frame_placement(m, d, rf)[:3, 3].copy()

    start, end = foot(0), foot(260)
    assert np.linalg.norm(end - target[:3, 3]) < 0.01
    assert np.linalg.norm(foot(250) - end) < 0.005 and end[0] - start[0] > 0.25
    com = [memmo.center_of_mass(m, d, np.asarray(s.xs[k])[: m.nq]) for k in (0, 260)]
    assert com[1][2] - com[0][2] > 0.02


# ------------------------------------------------------------------------------------- residuals
def test_new_residual_classes():
    model = memmo.load_model("talos-legs14")
    state = memmo.StateMultibody(model)
    lf, rf = model.frame_id("left_sole_link"), model.frame_id("right_sole_link")
    rs = {
        "feet": memmo.ResidualModelFeetCollision(state, lf, rf, 0.1),
        "pts": memmo.ResidualModelPointDistances(state, [(lf, [0.1, 0, 0])], [(rf, [0, 0, 0]), (rf, [0.1, 0, 0])]),
        "height": memmo.ResidualModelFootHeight(state, rf, 0.0),
        "fly": memmo.ResidualModelHighFly(state, rf, 300.0, 0.0),
        "sig": memmo.ResidualModelHighFlySigmoid(state, rf, 0.1, 0.2, 0.01),
    }
    assert [r.nr for r in rs.values()] == [9, 2, 1, 2, 2]
    assert rs["sig"].kind == "high_fly_sigmoid" and np.allclose(rs["sig"].reference, [0.1, 0.2, 0.01])
    rs["sig"].reference = np.array([0.2, 0.3, 0.02])
    with pytest.raises(ValueError):
        rs["sig"].reference = np.array([0.2, 0.3, 0.0])
    costs = memmo.CostModelSum(state, 14)
    for n, r in rs.items():
        costs.add_cost(n, memmo.CostModelResidual(state, r), 1.0)
    dam = memmo.DifferentialActionModelFreeFwdDynamics(state, memmo.ActuationModelFloatingBase(state), costs)
    data = dam.create_data()
    x = np.concatenate([model.reference_configurations["half_sitting"], np.zeros(model.nv)])
    dam.calc(data, x, np.zeros(14))
    dam.calc_diff(data, x, np.zeros(14))
    r, rx, _ = dam.residual(data, "feet")
    assert r[4] == pytest.approx(0.17, abs=2e-3) and rx.shape == (9, 40)
    assert dam.residual(data, "height")[0][0] == pytest.approx(0.0, abs=1e-5)
    cop = memmo.ResidualModelContactCoPRatio(state, lf, 0.05, 1.0)
    assert cop.nr == 2 and cop.kind == "contact_cop_ratio"
    s, ds = memmo.ocp.sigmoid_height(0.2, 0.1, 0.2, 0.01)
    assert s == pytest.approx(0.05) and ds == pytest.approx(0.1 * 0.25 / 0.01)


# ------------------------------------------------------------------------------------- errors
def test_bad_parameters_give_clear_errors():
    with pytest.raises(TypeError, match="unexpected keyword"):
        memmo.ocp.avoid(horizn=10)
    with pytest.raises(ValueError, match="horizon"):
        memmo.ocp.avoid(horizon=0)
    with pytest.raises(ValueError, match="robot"):
        memmo.ocp.avoid(robot="talos-legs14")
    with pytest.raises(ValueError, match="weights.*unknown field `hnd`"):
        memmo.ocp.reach(weights={"hnd": 1.0})
    with pytest.raises(ValueError, match="hand"):
        memmo.ocp.avoid(weights={"hand": -1.0})
    with pytest.raises(ValueError, match="x0"):
        memmo.ocp.avoid(x0=np.zeros(3))
    with pytest.raises(ValueError, match="target"):
        memmo.ocp.avoid(target=(0.0, 1.0))
    with pytest.raises(KeyError):
        memmo.ocp.avoid(hand_frame="no_such_frame")
    with pytest.raises(ValueError, match="fixed-base"):
        memmo.ocp.reach(control="gravity")
    with pytest.raises(ValueError, match="gait"):
        memmo.ocp.walk(gait="gait7")
    with pytest.raises(ValueError, match="shorter than one knot"):
        memmo.ocp.walk(gait={"t_double": 0.001})
    with pytest.raises(ValueError, match="f_min"):
        memmo.ocp.walk(f_min=1e6)
    with pytest.raises(ValueError, match="cop"):
        memmo.ocp.walk(cop="square")
    with pytest.raises(TypeError, match="footsteps"):
        memmo.ocp.stairs(footsteps=[1, 2])
    with pytest.raises(ValueError, match="foot"):
        memmo.ocp.stairs(footsteps=[("middle", (0.3, 0.0, 0.1))])
    with pytest.raises(ValueError, match="sigmoid_width"):
        memmo.ocp.stairs(sigmoid_width=0.0)
    with pytest.raises(ValueError, match="feet_distance"):
        memmo.ocp.push(feet_distance=-1.0)
    with pytest.raises(ValueError, match="state_weights"):
        memmo.ocp.walk(state_weights={"positions": {}})
    o = memmo.ocp.avoid(horizon=5)
    with pytest.raises(KeyError):
        o.costs.change_cost_status("nope", False)
    with pytest.raises(ValueError):
        o.costs.weight("hand", 7)
    with pytest.raises(ValueError):
        o.clearances([np.zeros(5)])
    with pytest.raises(ValueError):
        memmo.ocp.avoid(collision=False).min_clearance([])


def test_dict_keywords_are_read_through_the_parameter_types_serde_form():
    """weights, state_weights, gait, staircase and the contact keywords are laid over the
    defaults through the mpc parameter types' serde form: what a dict leaves out keeps its
    default, an unknown key or a wrong type is a ValueError naming its path."""
    only_xreg = {"ureg": 0.0, "foot": 0.0, "foot_terminal": 0.0, "limits": 0.0, "wrench": 0.0, "cop": 0.0}
    base = memmo.ocp.walk(horizon=30, weights=only_xreg)
    # one nested key changes one entry of the state-regularisation diagonal, nothing else:
    # with xreg the only term, a leg perturbation costs 77/10 times more, a torso one the same
    o = memmo.ocp.walk(horizon=30, weights=only_xreg, state_weights={"position": {"legs": 77.0}})
    xs, us = base.warm_start()
    assert base.problem.calc(xs, us) == pytest.approx(0.0, abs=1e-12)
    for joint, ratio in [(7, 7.7), (19, 1.0)]:  # leg_left_1, torso_1 in legs14's configuration
        dx = [np.array(x, copy=True) for x in xs]
        for x in dx:
            x[joint] += 0.01
        assert o.problem.calc(dx, us) == pytest.approx(ratio * base.problem.calc(dx, us), rel=1e-9)
    for bad, where in [
        ({"state_weights": {"position": {"lgs": 1.0}}}, r"state_weights\['position'\]\['lgs'\]|state_weights\['position'\].*lgs"),
        ({"state_weights": {"position": {"legs": "heavy"}}}, r"state_weights\['position'\]\['legs'\]"),
        ({"weights": {"cop": [1.0]}}, r"weights\['cop'\]"),
        ({"gait": {"t_singel": 1.0}}, r"gait.*t_singel"),
        ({"cop": "square"}, r"walk\['cop'\].*ratio"),
        ({"weights": 3.0}, r"weights must be a dict"),
    ]:
        with pytest.raises((ValueError, TypeError), match=where):
            memmo.ocp.walk(horizon=30, **bad)
    # the staircase's first swing foot in the serde form Foot::parse reads
    s = memmo.ocp.stairs(horizon=20, staircase={"first_swing": "l", "n_stairs": 2})
    assert s.horizon.schedule["n_steps"] == 2 and s.horizon.footstep(0)[0] == "left"
    with pytest.raises(ValueError, match=r"staircase\['n_stairs'\]"):
        memmo.ocp.stairs(horizon=20, staircase={"n_stairs": 2.5})
    with pytest.raises(ValueError, match=r"staircase.*unknown field `heigth`"):
        memmo.ocp.stairs(horizon=20, staircase={"heigth": 0.1})
    # avoid's collision weights sit beside the reaching ones in one dict
    c = memmo.ocp.avoid(horizon=5, weights={"collision": 3.0, "hand": 2.0})
    assert c.costs.weight("collision", 0) == pytest.approx(3.0) and c.costs.weight("hand", 0) == pytest.approx(2.0)
    with pytest.raises(ValueError, match=r"control.*quasi_static"):
        memmo.ocp.reach(control="grav")
