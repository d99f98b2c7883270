"""memmo's OCP layer and FDDP against Crocoddyl 3.2.1 on the same problems.

Residuals, action models and integrated models agree in value and derivatives; FDDP gives the
same iterates (costs after 1, 2, 3, 5 iterations to 1e-6 relative), converges in the same
number of iterations (within 1), to the same xs/us (1e-6) and K_0 (1e-5).
"""

import numpy as np
import pinocchio as pin
import pytest

import memmo
from conftest import pin_talos, random_state
from ocp_mirror import Lib, build_reach6, build_reach22, build_walk, gravity_torque, limits_cost

REL = 1e-6


def close_rel(a, b, tol, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, f"{what}: shape {a.shape} vs {b.shape}"
    scale = 1.0 + np.abs(b).max() if b.size else 1.0
    err = np.abs(a - b).max() / scale if a.size else 0.0
    assert err <= tol, f"{what}: relative error {err:.3e} > {tol:.0e}"


# ------------------------------------------------------------------------- residuals and models
def _residual_cases(lib, state, model, nu, contact):
    fid = (lambda n: model.getFrameId(n)) if lib.name == "croc" else (lambda n: model.frame_id(n))
    hand = fid("gripper_left_joint")
    rng = np.random.default_rng(3)
    R = pin.exp3(rng.normal(size=3))
    M = pin.SE3(R, rng.normal(size=3))
    zero = np.concatenate([pin.neutral(pin_talos("talos-legs14" if contact else "talos-arm6")), np.zeros(model.nv)])
    cases = {
        "state": (lib.r_state(state, zero, nu), None),
        "state_w": (lib.r_state(state, zero, nu), lib.wquad(np.linspace(0.5, 3.0, state.ndx))),
        "control": (lib.r_control(state, np.linspace(-1, 1, nu)), None),
        "translation": (lib.r_translation(state, hand, [0.3, 0.2, 0.1], nu), lib.flatlog(3, 0.04)),
        "placement": (lib.r_placement(state, hand, M, nu), None),
        "rotation": (lib.r_rotation(state, hand, R, nu), lib.smooth1(3, 0.01)),
        "velocity_local": (lib.r_velocity(state, hand, np.linspace(-1, 1, 6), "local", nu), None),
        "velocity_world": (lib.r_velocity(state, hand, np.zeros(6), "world", nu), lib.smooth2(6, 0.1)),
        "velocity_lwa": (lib.r_velocity(state, hand, np.zeros(6), "local_world_aligned", nu), None),
        "limits": (None, None),
    }
    if not contact:
        cases["control_grav"] = (lib.r_control_grav(state, nu), None)
    if contact:
        lf = fid("left_sole_link")
        cases["com"] = (lib.r_com(state, [0.01, 0.02, 0.8], nu), None)
        cases["force"] = (lib.r_force(state, lf, np.linspace(-3, 3, 6), 6, nu), None)
        cone = lib.wrench_cone(np.eye(3), 0.7, [0.2, 0.1], 4, True, 0.0, 2000.0)
        cases["wrench_cone"] = (lib.r_wrench_cone(state, lf, cone, nu), lib.barrier(np.asarray(cone.lb), np.asarray(cone.ub)))
        cop = lib.cop_support(np.eye(3), [0.2, 0.1])
        cases["cop"] = (lib.r_cop(state, lf, cop, nu), lib.barrier(np.asarray(cop.lb), np.asarray(cop.ub)))
    return cases


def _build_single_cost_models(lib, contact):
    preset = "talos-legs14" if contact else "talos-arm6"
    model = lib.model(preset)
    state = lib.state(model)
    act = lib.act_floating(state) if contact else lib.act_full(state)
    nu = act.nu
    cases = _residual_cases(lib, state, model, nu, contact)
    out = {}
    pm = pin_talos(preset)
    q0 = pm.referenceConfigurations["half_sitting"].copy()
    pd = pm.createData()
    pin.framesForwardKinematics(pm, pd, q0)
    for name, (r, a) in cases.items():
        c = lib.cost_sum(state, nu)
        cost = limits_cost(lib, state, model, nu) if name == "limits" else lib.cost(state, r, a)
        lib.add_cost(c, name, cost, 2.0)
        if contact:
            cm = lib.contacts(state, nu)
            for f in ("left_sole_link", "right_sole_link"):
                fi = pm.getFrameId(f)
                lib.add_contact(cm, f, lib.contact6d(state, fi, pin.SE3(pd.oMf[fi]), nu, [5.0, 50.0]))
            dam = lib.dam_contact(state, act, cm, c)
        else:
            dam = lib.dam_free(state, act, c)
        out[name] = (dam, lib.euler(dam, 0.01))
    return out, nu


@pytest.mark.parametrize("contact", [False, True], ids=["free-arm6", "contact-legs14"])
def test_residuals_and_action_models_match_crocoddyl(contact):
    croc, _ = _build_single_cost_models(Lib("croc"), contact)
    ours, nu = _build_single_cost_models(Lib("memmo"), contact)
    pm = pin_talos("talos-legs14" if contact else "talos-arm6")
    rng = np.random.default_rng(17)
    for trial in range(12):
        q, v, _, _ = random_state(pm, rng)
        if contact:  # stay near the standing posture so that the contact solve is well posed
            q = pin.integrate(pm, pm.referenceConfigurations["half_sitting"], 0.1 * rng.normal(size=pm.nv))
        x = np.concatenate([q, v])
        u = rng.normal(size=nu) * 5
        for name in croc:
            (cdam, ciam), (mdam, miam) = croc[name], ours[name]
            cd, md = cdam.createData(), mdam.create_data()
            cdam.calc(cd, x, u)
            cdam.calcDiff(cd, x, u)
            mdam.calc(md, x, u)
            mdam.calc_diff(md, x, u)
            cr = cd.costs.costs[name].residual
            r, Rx, Ru = mdam.residual(md, name)
            close_rel(r, cr.r, 1e-9, f"{name} r")
            close_rel(Rx, cr.Rx, 1e-8, f"{name} Rx")
            if Ru.size and np.abs(np.asarray(cr.Ru)).max() > 0:
                close_rel(Ru, cr.Ru, 1e-8, f"{name} Ru")
            close_rel(md.cost, cd.cost, 1e-9, f"{name} cost")
            for attr in ("xout", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
                close_rel(getattr(md, attr), getattr(cd, attr), 1e-8, f"{name} DAM {attr}")
            # integrated model
            cid, mid = ciam.createData(), miam.create_data()
            ciam.calc(cid, x, u)
            ciam.calcDiff(cid, x, u)
            miam.calc(mid, x, u)
            miam.calc_diff(mid, x, u)
            for attr in ("xnext", "cost", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
                close_rel(getattr(mid, attr), getattr(cid, attr), 1e-8, f"{name} IAM {attr}")


@pytest.mark.parametrize("case", ["free-arm6", "floating-wb22-free", "contact-legs14-both", "contact-wb22-left"])
def test_quasi_static_matches_crocoddyl(case):
    """IntegratedActionModelEuler.quasi_static = Crocoddyl's quasiStatic: the head of the
    least-norm (u, lambda) balancing gravity, on random configurations."""
    preset = {"free-arm6": "talos-arm6", "floating-wb22-free": "talos-wb22", "contact-legs14-both": "talos-legs14", "contact-wb22-left": "talos-wb22"}[case]
    pm = pin_talos(preset)
    feet = {"both": ("left_sole_link", "right_sole_link"), "left": ("left_sole_link",)}.get(case.split("-")[-1], ())
    rng = np.random.default_rng(11)
    models = {}
    for lib in (Lib("croc"), Lib("memmo")):
        m = lib.model(preset)
        state = lib.state(m)
        act = lib.act_full(state) if preset == "talos-arm6" else lib.act_floating(state)
        costs = lib.cost_sum(state, act.nu)
        if feet:
            pd = pm.createData()
            pin.framesForwardKinematics(pm, pd, pm.referenceConfigurations["half_sitting"])
            cm = lib.contacts(state, act.nu)
            for f in feet:
                fi = pm.getFrameId(f)
                lib.add_contact(cm, f, lib.contact6d(state, fi, pin.SE3(pd.oMf[fi]), act.nu, [0.0, 50.0]))
            dam = lib.dam_contact(state, act, cm, costs)
        else:
            dam = lib.dam_free(state, act, costs)
        models[lib.name] = lib.euler(dam, 0.01)
    ciam, miam = models["croc"], models["memmo"]
    cd, md = ciam.createData(), miam.create_data()
    for trial in range(40):
        q, v, _, _ = random_state(pm, rng)
        x = np.concatenate([q, v * 0.0])
        uc = ciam.quasiStatic(cd, x, 100, 1e-9)
        um = miam.quasi_static(md, x, 100, 1e-9)
        close_rel(um, uc, 1e-9, f"{case} trial {trial} quasi-static u")
        if not feet:  # without contacts: the actuated rows of g(q)
            g = pin.computeGeneralizedGravity(pm, pm.createData(), q)
            close_rel(um, g[pm.nv - len(um):], 1e-9, "gravity")
    # ShootingProblem.quasiStatic: every running knot at its own state.
    xs = [np.concatenate([random_state(pm, rng)[0], np.zeros(pm.nv)]) for _ in range(3)]
    uc = Lib("croc").problem(xs[0], [ciam] * 3, ciam).quasiStatic(xs)
    um = Lib("memmo").problem(xs[0], [miam] * 3, miam).quasi_static(xs)
    for t in range(3):
        close_rel(um[t], uc[t], 1e-9, f"{case} problem quasi-static u[{t}]")


# ------------------------------------------------------------------------- FDDP iterates
def _avoid_no_collision(lib, preset):
    """The thesis' avoid OCP (Table 7.2) without the collision term."""
    m = lib.model(preset)
    fid = (lambda n: m.getFrameId(n)) if lib.name == "croc" else (lambda n: m.frame_id(n))
    pm = pin_talos(preset)
    q0 = pm.referenceConfigurations["half_sitting"].copy()
    x0 = np.concatenate([q0, np.zeros(pm.nv)])
    state = lib.state(m)
    wb = preset == "talos-wb22"
    act = lib.act_floating(state) if wb else lib.act_full(state)
    nu = act.nu
    hand = fid("gripper_left_joint")
    pd = pm.createData()
    pin.framesForwardKinematics(pm, pd, q0)
    if wb:
        wq = [100] * 3 + [500] * 3 + [500] * 12 + [10000] * 2 + [20] * 4 + [500] * 4
        wv = [100] * 6 + [100] * 12 + [100] * 2 + [1000] * 4 + [100] * 4
        target = pd.oMf[hand].translation + np.array([0.25, -0.05, 0.15])
    else:
        wq = [10000] * 2 + [20] * 4
        wv = [100] * 2 + [1000] * 4
        target = np.array([0.45, 0.15, 0.05])
    wx = np.array(wq + wv, dtype=float)
    com0 = pin.centerOfMass(pm, pd, q0)
    ug = gravity_torque(pm, q0, nu)

    def costs(terminal):
        c = lib.cost_sum(state, nu)
        lib.add_cost(c, "xreg", lib.cost(state, lib.r_state(state, x0, nu), lib.wquad(wx)), 0.02)
        lib.add_cost(c, "hand", lib.cost(state, lib.r_translation(state, hand, target, nu), lib.flatlog(3, 0.04)), 50.0 if terminal else 5.0)
        if wb:
            lib.add_cost(c, "com", lib.cost(state, lib.r_com(state, com0, nu)), 500.0)
        if not terminal:
            ures = lib.r_control(state, ug) if wb else lib.r_control_grav(state, nu)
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
        run = lib.euler(lib.dam_contact(state, act, contacts(), costs(False)), 0.01)
        ter = lib.euler(lib.dam_contact(state, act, contacts(), costs(True)), 0.0)
    else:
        run = lib.euler(lib.dam_free(state, act, costs(False)), 0.01)
        ter = lib.euler(lib.dam_free(state, act, costs(True)), 0.0)
    T = 60 if wb else 100
    return lib.problem(x0, [run] * T, ter), x0, ug


PROBLEMS = {
    "reach6": lambda lib: build_reach6(lib),
    "reach22": lambda lib: build_reach22(lib),
    "avoid-arm6": lambda lib: _avoid_no_collision(lib, "talos-arm6"),
    "avoid-wb22": lambda lib: _avoid_no_collision(lib, "talos-wb22"),
    "walk-legs14": lambda lib: build_walk(lib, phases=(("DS", 4), ("SS_L", 10), ("DS", 4), ("SS_R", 10), ("DS", 4)), step=0.05, height=0.03),
}


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_fddp_iterates_match_crocoddyl(name):
    results = {}
    for ln in ("croc", "memmo"):
        lib = Lib(ln)
        prob, x0, ug = PROBLEMS[name](lib)
        if ln == "croc":
            prob.nthreads = 1
        s = lib.solver(prob)
        T = prob.T
        xs = [x0.copy() for _ in range(T + 1)]
        us = [ug.copy() for _ in range(T)]
        costs = []
        for it in (1, 2, 3, 5):
            s.solve(xs, us, it, False)
            costs.append(s.cost)
        conv = s.solve(xs, us, 200, False)
        results[ln] = dict(costs=costs, conv=conv, iter=s.iter, xs=[np.array(x) for x in s.xs], us=[np.array(u) for u in s.us], K0=np.array(s.K[0]), cost=s.cost)
    c, m = results["croc"], results["memmo"]
    for k, (a, b) in enumerate(zip(m["costs"], c["costs"])):
        assert abs(a - b) <= REL * abs(b), f"{name}: cost after {(1, 2, 3, 5)[k]} iterations {a} vs {b}"
    assert m["conv"] == c["conv"], f"{name}: converged {m['conv']} vs {c['conv']}"
    assert abs(m["iter"] - c["iter"]) <= 1, f"{name}: iterations {m['iter']} vs {c['iter']}"
    if c["conv"]:
        assert max(np.abs(a - b).max() for a, b in zip(m["xs"], c["xs"])) <= 1e-6, f"{name}: xs"
        assert max(np.abs(a - b).max() for a, b in zip(m["us"], c["us"])) <= 1e-6, f"{name}: us"
        assert np.abs(m["K0"] - c["K0"]).max() <= 1e-5, f"{name}: K0"


# ------------------------------------------------------------------------- solver behaviour
def test_infeasible_warm_start_and_mpc_shift():
    """A random (gap-riddled) warm start converges to the same optimum as the static one, and an
    MPC-style iteration (shifted guess, new x0, one iteration) matches Crocoddyl."""
    lib = Lib("memmo")
    prob, x0, ug = build_reach6(lib, T=50)
    s = lib.solver(prob)
    rng = np.random.default_rng(0)
    xs = [x0 + 0.05 * rng.normal(size=x0.size) for _ in range(51)]
    us = [ug + rng.normal(size=ug.size) for _ in range(50)]
    assert s.solve(xs, us, 300, False)
    ref = memmo.SolverFDDP(build_reach6(lib, T=50)[0])
    ref.th_stop = 1e-9
    assert ref.solve([x0] * 51, [ug] * 50, 300, False)
    assert abs(s.cost - ref.cost) <= 1e-6 * ref.cost
    # MPC step against Crocoddyl
    out = {}
    for ln in ("croc", "memmo"):
        L = Lib(ln)
        p, x0_, ug_ = build_reach6(L, T=50)
        if ln == "croc":
            p.nthreads = 1
        sv = L.solver(p)
        sv.solve([x0_] * 51, [ug_] * 50, 5, False)
        xs_, us_ = [np.array(x) for x in sv.xs], [np.array(u) for u in sv.us]
        p.x0 = xs_[1]
        sv.solve(xs_[1:] + [xs_[-1]], us_[1:] + [us_[-1]], 1, False)
        out[ln] = (sv.cost, np.array(sv.us[0]))
    assert abs(out["memmo"][0] - out["croc"][0]) <= REL * abs(out["croc"][0])
    assert np.abs(out["memmo"][1] - out["croc"][1]).max() <= 1e-6 * (1 + np.abs(out["croc"][1]).max())


def _shared_reach6(lib, T=30):
    """The arm reaching problem without limits, and its hand residual (shared by every knot)."""
    h = {}
    p, x0, ug = build_reach6(lib, T=T, with_limits=False, handles=h)
    if lib.name == "croc":
        p.nthreads = 1
    return p, h["hand"], x0, ug


def test_several_solvers_share_one_problem_as_in_crocoddyl():
    """One problem, two solvers (Crocoddyl's shared problem): each keeps its own iterate, and
    both see a new x0 and a new target set on the problem; every cost equals Crocoddyl's."""
    out = {}
    for ln in ("croc", "memmo"):
        L = Lib(ln)
        p, hand, x0, ug = _shared_reach6(L)
        s1, s2 = L.solver(p), L.solver(p)
        assert s1.problem is p and s2.problem is p
        rows = []
        s1.solve([x0] * 31, [ug] * 30, 3, False)
        rows.append(s1.cost)
        s2.solve([x0] * 31, [ug] * 30, 100, False)
        rows += [s2.cost, s1.cost]  # s1 keeps its 3-iteration iterate
        x0b = x0.copy()
        x0b[0] += 0.05
        p.x0 = x0b
        hand.reference = np.array([0.35, 0.35, 0.1])
        xs2, us2 = [np.array(x) for x in s2.xs], [np.array(u) for u in s2.us]
        s1.solve(xs2, us2, 2, False)
        s2.solve(xs2, us2, 100, False)
        assert np.array_equal(np.array(s1.xs[0]), x0b) and np.array_equal(np.array(s2.xs[0]), x0b)
        rows += [s1.cost, s2.cost, s2.iter]
        out[ln] = rows
    m, c = out["memmo"], out["croc"]
    assert m[-1] == c[-1] or abs(m[-1] - c[-1]) <= 1, f"iterations {m[-1]} vs {c[-1]}"
    for k, (a, b) in enumerate(zip(m[:-1], c[:-1])):
        assert abs(a - b) <= REL * abs(b), f"cost {k}: {a} vs {b}"


def test_a_problem_is_busy_while_a_solver_has_it_and_usable_after():
    lib = Lib("memmo")
    p, _, x0, ug = _shared_reach6(lib, T=10)
    s = lib.solver(p)
    seen = []
    s.set_callbacks([lambda info: seen.append(_try(lambda: p.T))])
    s.solve([x0] * 11, [ug] * 10, 2, False)
    assert seen and all(isinstance(e, RuntimeError) and "being solved" in str(e) for e in seen)
    assert p.T == 10 and p.calc(s.xs, s.us) == pytest.approx(s.cost, rel=1e-12)


def _try(f):
    try:
        return f()
    except Exception as e:  # noqa: BLE001 - the test inspects it
        return e


def test_thread_count_does_not_change_results():
    res = []
    for nt in (1, 2):
        lib = Lib("memmo")
        prob, x0, ug = build_reach22(lib, T=30)
        prob.nthreads = nt
        s = lib.solver(prob)
        s.solve([x0] * 31, [ug] * 30, 8, False)
        res.append(([np.array(x) for x in s.xs], s.cost))
    assert res[0][1] == res[1][1]
    assert all(np.array_equal(a, b) for a, b in zip(res[0][0], res[1][0]))


def test_bad_warm_starts_are_rejected():
    lib = Lib("memmo")
    prob, x0, ug = build_reach6(lib, T=10)
    s = lib.solver(prob)
    with pytest.raises(ValueError, match="entries"):
        s.solve([x0] * 10, [ug] * 10, 5)
    with pytest.raises(ValueError, match="length"):
        s.solve([x0] * 11, [ug[:-1]] * 10, 5)
    bad = x0.copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        s.solve([x0] * 10 + [bad], [ug] * 10, 5)
    with pytest.raises(ValueError):
        s.solve([x0] * 11, [ug] * 10, 5, init_reg=-1.0)


def test_divergence_is_reported_not_a_panic():
    """Controls so large that the rollout overflows: the line search rejects every step, the
    regularisation grows, and solve() returns False (no crash, finite current iterate)."""
    lib = Lib("memmo")
    prob, x0, ug = build_reach6(lib, T=20)
    s = lib.solver(prob)
    conv = s.solve([x0] * 21, [ug + 1e200] * 20, 50, False)
    assert conv is False
    assert all(np.all(np.isfinite(x)) for x in s.xs)


def test_regularisation_grows_on_a_non_convex_step():
    """From a warm start far in a non-convex region the first steps are short and the
    regularisation increases before the solver recovers."""
    lib = Lib("memmo")
    prob, x0, ug = build_reach22(lib, T=40)
    s = lib.solver(prob)
    regs = []
    s.set_callbacks([lambda info: regs.append(info["preg"])])
    s.solve([x0] * 41, [ug] * 40, 30, False)
    assert max(regs) > s.reg_min, "the regularisation never increased"
