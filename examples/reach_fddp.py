"""Whole-body reaching with FDDP, then the Riccati gain of the first control (thesis Sec. 4.3).

    python examples/reach_fddp.py            # talos-wb22, 100 knots
    python examples/reach_fddp.py --short    # the same on a 30-knot horizon (what the tests run)
"""

import os
import sys

import numpy as np

import memmo

short = "--short" in sys.argv or bool(os.environ.get("MEMMO_EXAMPLES_SHORT"))

# The thesis' reaching OCP (Tables 4.1, 4.2) on Talos' legs, torso and arms, both soles in contact.
# The builder returns the problem, the initial state and the default warm start (x0 repeated and
# the quasi-static torque repeated); every weight can be overridden with weights={...}.
ocp = memmo.ocp.reach(robot="talos-wb22", horizon=30 if short else 100)
problem, x0, xs, us = ocp

solver = memmo.SolverFDDP(problem)
converged = solver.solve(xs, us, 100, False)       # warm start, max iterations, is_feasible
print(f"FDDP: converged={converged} in {solver.iter} iterations, cost {solver.cost:.4f}")

# Where the hand ends, against the target of the hand cost.
model, data = ocp.model, ocp.model.create_data()
memmo.frames_forward_kinematics(model, data, np.asarray(solver.xs[-1])[: model.nq])
end = memmo.frame_placement(model, data, model.frame_id("gripper_left_joint"))[:3, 3]
print(f"hand at the end {np.round(end, 3)}, target {np.round(ocp.target, 3)}, distance {np.linalg.norm(end - ocp.target):.3f} m")

# The Riccati gain K0 = du0/dx0 (nu x ndx): how the first torque reacts to a state error; an MPC's
# low level applies u0 + K0 (x (-) x0) between solves (memmo mpc --feedback riccati).
K0 = solver.riccati_gain()
print(f"Riccati gain K0: {K0.shape[0]} x {K0.shape[1]}, largest entry {np.abs(K0).max():.1f}")
# ... and the target sensitivity du0/dr* of the hand cost (thesis (4.18)-(4.19)).
Kr = solver.target_sensitivity("hand")
print(f"target sensitivity du0/dr*: {Kr.shape[0]} x {Kr.shape[1]}")
