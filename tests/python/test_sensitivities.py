"""Riccati gain K_0 = du_0/dx_0 and target sensitivity K_r = du_0/dr* (thesis (4.14), (4.18)-(4.19)).

Two checks each: (a) exactness of the modified backward pass: K_r equals the central difference
of the LQ step -k_0 computed at the same trajectory with the perturbed target (1e-8); (b) the
re-solved OCP: perturb r* (or x_0), solve to convergence again, compare du_0. FDDP's
Gauss-Newton model neglects the residual and dynamics curvature, so (b) holds to a few percent on
well-regularised problems (it degrades on aggressive weakly-regularised tracking, see README).
"""

import numpy as np
import pytest

import memmo


def _reach(offset, T=40, flatlog=False, w_hand=5.0, w_x=0.02, w_u=1.0):
    m = memmo.load_model("talos-arm6")
    d = m.create_data()
    q0 = m.reference_configurations["half_sitting"]
    memmo.frames_forward_kinematics(m, d, q0)
    hand = m.frame_id("gripper_left_joint")
    target = memmo.frame_placement(m, d, hand)[:3, 3] + np.asarray(offset, dtype=float)
    x0 = np.concatenate([q0, np.zeros(m.nv)])
    st = memmo.StateMultibody(m)
    act = memmo.ActuationModelFull(st)
    sums = []

    def costs(terminal):
        c = memmo.CostModelSum(st, act.nu)
        c.add_cost("xreg", memmo.CostModelResidual(st, memmo.ResidualModelState(st, x0, act.nu)), w_x)
        r = memmo.ResidualModelFrameTranslation(st, hand, target, act.nu)
        cost = memmo.CostModelResidual(st, memmo.ActivationModelQuadFlatLog(3, 0.04), r) if flatlog else memmo.CostModelResidual(st, r)
        c.add_cost("hand", cost, w_hand * (10 if terminal else 1))
        if not terminal:
            c.add_cost("ureg", memmo.CostModelResidual(st, memmo.ResidualModelControlGrav(st, act.nu)), w_u)
        sums.append(c)
        return c

    run = memmo.IntegratedActionModelEuler(memmo.DifferentialActionModelFreeFwdDynamics(st, act, costs(False)), 0.01)
    ter = memmo.IntegratedActionModelEuler(memmo.DifferentialActionModelFreeFwdDynamics(st, act, costs(True)), 0.0)
    s = memmo.SolverFDDP(memmo.ShootingProblem(x0, [run] * T, ter))
    s.th_stop = 1e-14
    ug = memmo.compute_generalized_gravity(m, d, q0)
    assert s.solve([x0] * (T + 1), [ug] * T, 500, False) or s.stop < 1e-10
    return s, sums, target, x0, st


def _set_target(sums, r):
    for c in sums:
        c.set_reference("hand", r)


@pytest.mark.parametrize("flatlog", [False, True])
def test_target_sensitivity_is_the_exact_lq_sensitivity(flatlog):
    s, sums, r0, _, _ = _reach([0.1, 0.05, -0.05], flatlog=flatlog, w_u=0.01)
    xs, us = [np.array(x) for x in s.xs], [np.array(u) for u in s.us]
    kr = s.target_sensitivity("hand")
    assert kr.shape == (6, 3)
    h = 1e-5
    fd = np.zeros((6, 3))
    for i in range(3):
        k = []
        for sign in (1, -1):
            r = r0.copy()
            r[i] += sign * h
            _set_target(sums, r)
            s.set_candidate(xs, us, True)
            s.problem.calc(xs, us)
            s.calc_diff()
            s.backward_pass()
            k.append(-np.array(s.k[0]))
        fd[:, i] = (k[0] - k[1]) / (2 * h)
    _set_target(sums, r0)
    err = np.linalg.norm(kr - fd) / np.linalg.norm(fd)
    # QuadFlatLog: its Hessian (hence Quu) also moves with r*, a term weighted by Qu ~ 0 at the
    # optimum that the thesis neglects
    assert err < (1e-6 if flatlog else 1e-8), f"K_r vs the LQ finite difference: {err:.2e}"


@pytest.mark.parametrize("offset", [[0.02, 0.01, -0.01], [0.05, 0.025, -0.025]])
def test_target_sensitivity_matches_re_solved_ocps(offset):
    s, sums, r0, _, _ = _reach(offset)
    xs, us = [np.array(x) for x in s.xs], [np.array(u) for u in s.us]
    kr = s.target_sensitivity("hand")
    h = 1e-5
    fd = np.zeros((6, 3))
    for i in range(3):
        u = []
        for sign in (1, -1):
            r = r0.copy()
            r[i] += sign * h
            _set_target(sums, r)
            s.solve(xs, us, 500, False)
            u.append(np.array(s.us[0]))
        fd[:, i] = (u[0] - u[1]) / (2 * h)
    _set_target(sums, r0)
    err = np.linalg.norm(kr - fd) / np.linalg.norm(fd)
    assert err < 0.1, f"K_r vs re-solved OCPs: relative error {err:.3f}"


def test_riccati_gain_matches_re_solved_ocps():
    s, sums, r0, x0, st = _reach([0.02, 0.01, -0.01])
    xs, us = [np.array(x) for x in s.xs], [np.array(u) for u in s.us]
    k0 = s.riccati_gain()
    h = 1e-5
    fd = np.zeros_like(k0)
    prob = s.problem
    for i in range(st.ndx):
        u = []
        for sign in (1, -1):
            dx = np.zeros(st.ndx)
            dx[i] = sign * h
            prob.x0 = st.integrate(x0, dx)
            s.solve(xs, us, 500, False)
            u.append(np.array(s.us[0]))
        fd[:, i] = (u[0] - u[1]) / (2 * h)
    prob.x0 = x0
    err = np.linalg.norm(k0 - fd) / np.linalg.norm(fd)
    assert err < 0.1, f"K_0 vs re-solved OCPs: relative error {err:.3f}"


def test_sensitivity_of_an_unknown_cost_is_an_error():
    s, _, _, _, _ = _reach([0.02, 0.0, 0.0], T=10)
    with pytest.raises(KeyError):
        s.target_sensitivity("no_such_cost")
    with pytest.raises(ValueError, match="frame-translation"):
        s.target_sensitivity("xreg")
