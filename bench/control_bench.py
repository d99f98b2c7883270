"""The closed loop, memmo against Crocoddyl 3.2.1, on the same MuJoCo plant in one session.

memmo's loops are `memmo.run_mpc` (the Rust MPC, policy and low level, the plant stepped from
Rust). Crocoddyl's loop is written here in Python around `crocoddyl.SolverFDDP` on the same OCP
built through Crocoddyl's Python API (checked first: same cost at the warm start and after one
and three iterations as memmo's problem, to 1e-9), on the same plant (`memmo.MujocoPlant`, the
plant memmo's loop steps), with the same latency model (the previous policy runs for
ceil(L / dt) plant steps, L the measured wall time of the MPC cycle, at least one) and the same
low level (u = u_0 - K_0 (x (-) x_0), clipped to the effort limits). Every closed-loop figure is
measured on the plant with the same definitions (`memmo.run_mpc`'s summary).

Rows:
* `reach` on talos-wb22 (thesis Exp. A, the Chap. 4 OCP, target hand + (0.2, 0.1, 0.1) m):
  memmo and Crocoddyl, both with 2 threads for the knots;
* `avoid` on talos-arm6 (Sec. 7.4.2, the moving target): memmo with the memory of motion in the
  loop; Crocoddyl without memory, once with the forearm-pole collision cost as a Python residual
  (Crocoddyl 3.2.1 has no pair-collision residual in Python, as in bench-memory) and once
  without the term (all C++: the fastest Crocoddyl loop, used for the ratio).
* the walking MPC (`memmo.run_walk`, thesis Ch. 5): gait 1 with foot references, 6 steps, on
  talos-legs14 and talos-wb22, measured latency (memmo only);
* the shipped anchors `../shared/anchors/croc_mujoco_loop{,_wb22}.py` (their own plant and OCPs),
  for reference.

Ends with the lines
`mpc rate reach wb22: X Hz, avoid arm6: Y Hz, real-time factor avoid arm6: Z`,
`worst closed-loop rate ratio crocoddyl/memmo: R` (the target is R <= 0.5) and
`walk rate legs14: X Hz, wb22: Y Hz` (targets 100 and 60 Hz).
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "2")
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(ROOT, "tests", "python"))

import crocoddyl  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

import memmo  # noqa: E402
import memory_bench  # noqa: E402  (CrocAvoid: the library's avoid OCP in Crocoddyl, the Python collision residual)

TABLE_4_2 = {
    "base_position": (100.0, 10.0),
    "base_orientation": (10000.0, 10.0),
    "legs": (500.0, 10.0),
    "torso": (500.0, 10.0),
    "left_arm": (50.0, 1.0),
    "right_arm": (500.0, 10.0),
    "other": (500.0, 10.0),
}


class CrocReach:
    """memmo.ocp.reach() (talos-wb22, Tables 4.1 and 4.2) in Crocoddyl."""

    def __init__(self, o, nthreads):
        pm = self.pm = memory_bench.pin_talos("talos-wb22")
        pd = pm.createData()
        x0 = self.x0 = np.asarray(o.x0, float)
        q0 = x0[: pm.nq]
        pin.framesForwardKinematics(pm, pd, q0)
        state = self.state = crocoddyl.StateMultibody(pm)
        act = crocoddyl.ActuationModelFloatingBase(state)
        nu = act.nu
        hand = pm.getFrameId("gripper_left_joint")
        self.hand = crocoddyl.ResidualModelFrameTranslation(state, hand, np.asarray(o.target, float), nu)
        xreg = crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(memory_bench.state_weights(pm, TABLE_4_2)), crocoddyl.ResidualModelState(state, x0, nu))
        ureg = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, np.asarray(o.u_ref, float)))
        handc = crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelQuadFlatLog(3, 0.04), self.hand)
        com = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelCoMPosition(state, pin.centerOfMass(pm, pd, q0), nu))
        limits = memory_bench.limits_cost(state, pm, nu)

        def contacts():
            cm = crocoddyl.ContactModelMultiple(state, nu)
            for f in ("left_sole_link", "right_sole_link"):
                fid = pm.getFrameId(f)
                cm.addContact(f, crocoddyl.ContactModel6D(state, fid, pin.SE3(pd.oMf[fid]), pin.LOCAL, nu, np.array([0.0, 50.0])))
            return cm

        def costs(terminal):
            cs = crocoddyl.CostModelSum(state, nu)
            cs.addCost("xreg", xreg, 0.02)
            cs.addCost("hand", handc, 250.0 if terminal else 25.0)
            cs.addCost("com", com, 500.0)
            if not terminal:
                cs.addCost("ureg", ureg, 0.001)
                cs.addCost("limits", limits, 1000.0)
            return cs

        T = len(o.us)
        run = [crocoddyl.IntegratedActionModelEuler(crocoddyl.DifferentialActionModelContactFwdDynamics(state, act, contacts(), costs(False), 0.0, True), 0.01) for _ in range(T)]
        ter = crocoddyl.IntegratedActionModelEuler(crocoddyl.DifferentialActionModelContactFwdDynamics(state, act, contacts(), costs(True), 0.0, True), 0.0)
        self.problem = crocoddyl.ShootingProblem(x0, run, ter)
        self.problem.nthreads = nthreads
        self.xs0 = [x0.copy() for _ in range(T + 1)]
        self.us0 = [np.asarray(o.u_ref, float).copy() for _ in range(T)]

    def set_target(self, r):
        self.hand.reference = np.asarray(r, float)


def check_same_ocp(croc_problem, memmo_problem, xs, us, what):
    """The two problems have the same cost at the warm start and the same iterates."""
    c, m = croc_problem.calc(xs, us), memmo_problem.calc(xs, us)
    assert abs(c - m) <= 1e-9 * (1 + abs(c)), f"{what}: cost at the warm start {m} (memmo) vs {c} (Crocoddyl)"
    cs, ms = crocoddyl.SolverFDDP(croc_problem), memmo.SolverFDDP(memmo_problem)
    worst = abs(c - m) / (1 + abs(c))
    for it in (1, 3):
        cs.solve(xs, us, it, False)
        ms.solve(xs, us, it, False)
        worst = max(worst, abs(cs.cost - ms.cost) / (1 + abs(cs.cost)))
        assert worst <= 1e-9, f"{what}: cost after {it} iterations {ms.cost} (memmo) vs {cs.cost} (Crocoddyl)"
    return worst


def croc_loop(problem, state, set_target, target_at, xs0, us0, plant, x_init, duration, hand_frame, clearance=None, initial_iters=100, fixed_latency=None):
    """The closed loop of `memmo.run_mpc` with Crocoddyl's FDDP (see the module doc); returns the
    figures of memmo's summary for the keys compared."""
    dt = plant.timestep
    steps = int(round(duration / dt))
    solver = crocoddyl.SolverFDDP(problem)
    solver.th_stop = 1e-9
    plant.set_state(x_init)
    set_target(target_at(0.0))
    problem.x0 = x_init
    solver.solve(xs0, us0, initial_iters, False)
    xs, us = list(solver.xs), list(solver.us)
    pol = (np.array(solver.us[0]), np.array(solver.K[0]), x_init.copy())
    effort = plant.effort_limits
    taus, errs, cycle_s, clear = [], [], [], []
    clipped = 0
    z0, zmin, touched, pole_steps = float(x_init[2]), float(x_init[2]), False, 0
    free_flyer = len(x_init) > 2 * len(plant.effort_limits)
    plant_s = 0.0
    k = 0
    t_wall = time.perf_counter()
    while k < steps:
        t = k * dt
        x = plant.state()
        c0 = time.perf_counter()
        set_target(target_at(t))
        problem.x0 = x
        xs = [x] + xs[2:] + [xs[-1]]
        us = us[1:] + [us[-1]]
        solver.solve(xs, us, 1, False)
        xs, us = list(solver.xs), list(solver.us)
        new = (np.array(solver.us[0]), np.array(solver.K[0]), x.copy())
        lat = time.perf_counter() - c0
        cycle_s.append(lat)
        delay = max(1, math.ceil(lat / dt - 1e-9)) if fixed_latency is None else math.ceil(fixed_latency / dt - 1e-9)
        for _ in range(delay):
            if k >= steps:
                break
            u, K, x0 = pol
            xm = plant.state()
            tau = u - K @ state.diff(x0, xm)
            c = np.clip(tau, -effort, effort)
            clipped += bool(np.any(c != tau))
            p0 = time.perf_counter()
            plant.step(c)
            plant_s += time.perf_counter() - p0
            hand = plant.body_position(hand_frame)
            con = plant.contacts()
            touched |= con["body_floor"] > 0
            pole_steps += con["robot_pole"] > 0
            if free_flyer:
                zmin = min(zmin, float(xm[2]))
            errs.append(np.linalg.norm(hand - target_at(k * dt)))
            if clearance is not None:
                clear.append(clearance(plant))
            taus.append(c)
            k += 1
        pol = new
    wall = time.perf_counter() - t_wall
    taus = np.array(taus)
    cyc = np.array(cycle_s) * 1e3
    out = dict(
        hand_rms_error_m=float(np.sqrt(np.mean(np.square(errs)))),
        torque_oscillation=float(np.sqrt(np.mean(np.sum(np.diff(taus, axis=0) ** 2, axis=1)))),
        torque_clipped_fraction=clipped / len(taus),
        mpc_rate_hz=1e3 / float(np.mean(cyc)),
        solve_ms_p50=float(np.median(cyc)),
        solve_ms_p99=float(np.percentile(cyc, 99)),
        real_time_factor=duration / wall,
        plant_share=plant_s / wall,
        fell=bool(touched or (free_flyer and z0 - zmin > 0.2)),
        arm_pole_contacts=pole_steps,
    )
    if free_flyer:
        out["base_drop_m"] = z0 - zmin
    if clear:
        out["min_clearance_m"] = float(np.min(clear))
    return out


def forearm_clearance(pole):
    """Surface distance of the forearm capsule (radius 5 cm, elbow to hand) to the pole on the
    plant, as memmo's summary measures it."""
    pa, pb = (np.asarray(p, float) for p in pole)

    def f(plant):
        a, b = plant.body_position("arm_left_4_joint"), plant.body_position("gripper_left_joint")
        s, t = memory_bench.closest_segment_params(a, b, pa, pb)
        return float(np.linalg.norm((a + s * (b - a)) - (pa + t * (pb - pa)))) - 0.05 - 0.02

    return f


def avoid_target(period):
    """The avoid scenario's target for talos-arm6 (base frame): y = 0.3 + 0.4 cos(2 pi t / P)."""
    wb = memmo.load_model("talos-wb22")
    z = 1.0 - wb.reference_configurations["half_sitting"][2]
    return lambda t: np.array([0.65, 0.3 + 0.4 * math.cos(2 * math.pi * t / period), z])


def run_shipped_anchor(script, args):
    path = os.path.join(ROOT, "..", "shared", "anchors", script)
    if not os.path.exists(path):
        return None
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, path, *args], capture_output=True, text=True, timeout=1800, env=env, cwd=os.path.dirname(path))
    return r.stdout.strip().splitlines()[-1] if r.returncode == 0 and r.stdout.strip() else f"failed: {r.stderr.strip()[-300:]}"


KEYS = ["mpc_rate_hz", "solve_ms_p50", "solve_ms_p99", "real_time_factor", "plant_share", "hand_rms_error_m", "torque_oscillation", "torque_clipped_fraction", "fell", "min_clearance_m", "arm_pole_contacts"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reach-duration", type=float, default=3.0)
    ap.add_argument("--avoid-duration", type=float, default=12.0)
    ap.add_argument("--library", default=os.path.join(ROOT, "out", "library", "talos-arm6-avoid.parquet"))
    ap.add_argument("--threads", type=int, default=2, help="knot threads of the wb22 MPC, both sides")
    ap.add_argument("--no-shipped-anchors", action="store_true")
    ap.add_argument("--json", help="also write the rows to this file")
    ap.add_argument("--walk-steps", type=int, default=6, help="footsteps of the gait 1 walks (0: no walking rows)")
    a = ap.parse_args()
    if not os.path.exists(a.library):
        print(f"no library {a.library}: build it with scripts/run (or memmo build-library --model talos-arm6 --n 1000)", file=sys.stderr)
        return 2
    print(f"closed loops on the MuJoCo plant, memmo {memmo.__version__} vs crocoddyl {crocoddyl.__version__}; load average {os.getloadavg()[0]:.2f}")
    rows = {}
    tmp = tempfile.mkdtemp(prefix="memmo-bench-control-")

    # reach on talos-wb22
    o = memmo.ocp.reach()
    cr = CrocReach(o, a.threads)
    err = check_same_ocp(cr.problem, o.problem, *o.warm_start(), "reach wb22")
    print(f"reach wb22: Crocoddyl's and memmo's OCPs agree to {err:.1e} (cost at the warm start and after 1 and 3 iterations)")
    rows["memmo reach wb22"] = memmo.run_mpc("reach", os.path.join(tmp, "reach"), model="talos-wb22", duration=a.reach_duration, threads=a.threads, plot=False)
    plant = memmo.MujocoPlant("talos-wb22")
    target = np.asarray(o.target, float)
    rows["crocoddyl reach wb22"] = croc_loop(cr.problem, cr.state, cr.set_target, lambda t: target, cr.xs0, cr.us0, plant, cr.x0, a.reach_duration, "gripper_left_joint")

    # the same loop at a fixed latency: the two controllers should then drive the plant alike
    xc = dict(duration=1.5, latency_ms=40.0)
    m = memmo.run_mpc("reach", os.path.join(tmp, "reach-fixed"), model="talos-wb22", duration=xc["duration"], threads=a.threads, latency=f"fixed:{xc['latency_ms']:g}", plot=False)
    c = croc_loop(cr.problem, cr.state, cr.set_target, lambda t: target, cr.xs0, cr.us0, memmo.MujocoPlant("talos-wb22"), cr.x0, xc["duration"], "gripper_left_joint",
                  fixed_latency=xc["latency_ms"] * 1e-3)
    cross = {k: (m[k], c[k]) for k in ("hand_rms_error_m", "torque_oscillation", "torque_clipped_fraction")}

    # avoid on talos-arm6
    rows["memmo avoid arm6 (memory)"] = memmo.run_mpc("avoid", os.path.join(tmp, "avoid"), model="talos-arm6", duration=a.avoid_duration, memory=a.library, plot=False)
    lib = memmo.Library.open(a.library)
    meta = lib.meta
    x0 = np.array(memmo.Memory.open(a.library).x0)
    tgt = avoid_target(4.0)
    for collision, name in ((True, "crocoddyl avoid arm6 (Python collision residual)"), (False, "crocoddyl avoid arm6 (no collision term)")):
        ca = memory_bench.CrocAvoid(meta, x0, collision=collision)
        ca.problem.nthreads = 1
        mo = memmo.ocp.avoid(robot="talos-arm6", collision=collision, target=tgt(0.0))
        ca.hand.reference = tgt(0.0)
        err = check_same_ocp(ca.problem, mo.problem, *mo.warm_start(), name)
        print(f"{name}: the OCPs agree to {err:.1e}")
        plant = memmo.MujocoPlant("talos-arm6", pole=(0.6, 0.3))
        T = ca.problem.T
        setter = lambda r, ca=ca: setattr(ca.hand, "reference", np.asarray(r, float))  # noqa: E731
        rows[name] = croc_loop(ca.problem, ca.state, setter, tgt, [x0.copy() for _ in range(T + 1)], [ca.u_qs.copy() for _ in range(T)], plant, x0,
                               a.avoid_duration, "gripper_left_joint", clearance=forearm_clearance(((0.6, 0.3, -1.0), (0.6, 0.3, 1.0))))
        rows[name]["min_clearance_m"] = rows[name].get("min_clearance_m")

    # the walking MPC (issue 12): gait 1 with foot references, measured latency (no Crocoddyl
    # counterpart: the rate is the figure)
    if a.walk_steps > 0:
        for model in ("talos-legs14", "talos-wb22"):
            rows[f"memmo walk {model[6:]} gait 1"] = memmo.run_walk(os.path.join(tmp, f"walk-{model}"), gait="1", steps=a.walk_steps, model=model, plot=False)
    names = list(rows)
    print()
    print(f"{'':52}" + "".join(f"{k:>14}" for k in ["rate Hz", "cycle p50 ms", "cycle p99 ms", "RT factor", "plant share", "hand RMS m", "torque osc", "clipped", "fell", "clearance m", "pole steps"]))
    for n in names:
        r = rows[n]
        cells = []
        for k in KEYS:
            v = r.get(k)
            cells.append(f"{'-':>14}" if v is None else f"{('yes' if v else 'no'):>14}" if isinstance(v, bool) else f"{v:>14.4g}")
        print(f"{n:52}" + "".join(cells))
    if not a.no_shipped_anchors:
        print()
        for script, args in (("croc_mujoco_loop_wb22.py", ["--feedback", "riccati", "--duration", "2"]), ("croc_mujoco_loop.py", ["--feedback", "riccati", "--duration", "2"])):
            line = run_shipped_anchor(script, args)
            if line:
                print(f"shipped anchor {script}: {line}")
    print()
    print(f"cross-check, reach wb22 with a fixed {xc['latency_ms']:g} ms latency for {xc['duration']:g} s (memmo / Crocoddyl): "
          + ", ".join(f"{k} {mv:.6g} / {cv:.6g}" for k, (mv, cv) in cross.items()))
    reach_m, reach_c = rows["memmo reach wb22"]["mpc_rate_hz"], rows["crocoddyl reach wb22"]["mpc_rate_hz"]
    avoid_m = rows["memmo avoid arm6 (memory)"]["mpc_rate_hz"]
    avoid_c = max(rows["crocoddyl avoid arm6 (Python collision residual)"]["mpc_rate_hz"], rows["crocoddyl avoid arm6 (no collision term)"]["mpc_rate_hz"])
    print()
    print(f"rate ratios crocoddyl/memmo: reach wb22 {reach_c / reach_m:.2f}, avoid arm6 {avoid_c / avoid_m:.2f} (against Crocoddyl's faster avoid loop)")
    print(f"mpc rate reach wb22: {reach_m:.1f} Hz, avoid arm6: {avoid_m:.1f} Hz, real-time factor avoid arm6: {rows['memmo avoid arm6 (memory)']['real_time_factor']:.2f}")
    print(f"worst closed-loop rate ratio crocoddyl/memmo: {max(reach_c / reach_m, avoid_c / avoid_m):.2f}")
    if a.walk_steps > 0:
        wl, wb = rows["memmo walk legs14 gait 1"], rows["memmo walk wb22 gait 1"]
        for n, r in (("legs14", wl), ("wb22", wb)):
            print(f"walk gait 1 {n}: {r['steps_completed']}/{r['steps_planned']} steps, fell {'yes' if r['fell'] else 'no'}, real-time factor {r['real_time_factor']:.2f}")
        print(f"walk rate legs14: {wl['mpc_rate_hz']:.1f} Hz, wb22: {wb['mpc_rate_hz']:.1f} Hz")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({k: {kk: v for kk, v in r.items() if isinstance(v, (int, float, str, bool)) or v is None} for k, r in rows.items()}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
