"""A contact planner for stairs (thesis Sec. 6.2.2, 6.3.2): the next contacts towards a goal over
the terrain's convex surfaces, as a mixed-integer program solved by HiGHS (``highspy``, in place
of the thesis' Gurobi).

Each contact ``j = 1..n`` alternates the feet (starting with the swing foot) and has a position
``p_j = (x_j, y_j, z_j)`` and one binary ``a_js`` per surface ``s``:

* ``sum_s a_js = 1``: every contact is on exactly one surface;
* the whole sole (a ``2 L x 2 W`` rectangle, not rotated) inside the surface it is on:
  ``n_i . (x_j, y_j) <= b_i - L |n_ix| - W |n_iy| + M (1 - a_js)`` for each edge ``i`` of ``s``
  (big-M, ``M`` = 100 m), and ``z_j = sum_s z_s a_js``;
* reachability from the previous contact (the other foot): ``dx`` in ``[dx_min, dx_max]``,
  ``side * dy`` in ``[dy_min, dy_max]`` (``side`` +1 when the left foot lands), ``|dz| <= dz_max``;
  and at most ``stride_max`` from the same foot's previous contact along x;
* minimise ``sum_j |x_j - g_x| + |y_j - (g_y + side_j w / 2)|`` (L1, with auxiliary
  variables): every contact as close to the goal as the steps allow.

An infeasible program (no surface within reach of the feet) is a ``ContactPlanError``, and so is
a plan that cannot make progress towards a goal it has not reached (a gap too long, a step too
high: the best sequence then marks time).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ContactPlanError", "Surface", "StepLimits", "rectangle", "staircase", "plan_contacts"]

BIG_M = 100.0


class ContactPlanError(ValueError):
    """The terrain admits no contact sequence (or the request is malformed)."""


@dataclass(frozen=True)
class Surface:
    """A horizontal convex polygon: ``vertices`` (x, y) counter-clockwise, at height ``z``."""

    vertices: tuple
    z: float
    name: str = ""

    def halfplanes(self):
        """``(A, b)`` with ``A p <= b`` inside (unit outward normals)."""
        v = np.asarray(self.vertices, float)
        A, b = [], []
        for i in range(len(v)):
            p, q = v[i], v[(i + 1) % len(v)]
            e = q - p
            n = np.array([e[1], -e[0]])
            norm = np.linalg.norm(n)
            if norm == 0:
                continue
            n /= norm
            A.append(n)
            b.append(n @ p)
        return np.array(A), np.array(b)

    def contains(self, x: float, y: float, margin=(0.0, 0.0), tol=1e-7) -> bool:
        A, b = self.halfplanes()
        shrink = np.abs(A[:, 0]) * margin[0] + np.abs(A[:, 1]) * margin[1]
        return bool(np.all(A @ np.array([x, y]) <= b - shrink + tol))


def rectangle(x0, x1, y0, y1, z, name="") -> Surface:
    """An axis-aligned rectangle ``[x0, x1] x [y0, y1]`` at height ``z``."""
    if not (x1 > x0 and y1 > y0) or not np.all(np.isfinite([x0, x1, y0, y1, z])):
        raise ContactPlanError(f"bad rectangle [{x0}, {x1}] x [{y0}, {y1}] at z {z}")
    return Surface(((x0, y0), (x1, y0), (x1, y1), (x0, y1)), float(z), name)


def staircase(n_stairs=6, height=0.10, first_height=0.06, depth=0.30, start_x=0.15, width=1.0, floor_length=1.0, landing_length=1.0):
    """The floor before ``start_x``, ``n_stairs`` treads of ``depth`` rising ``first_height`` then
    ``height`` each, and a landing at the top (the thesis' staircase: six stairs of 10 cm, the
    first 6 cm, 30 cm deep). Surfaces in order along x."""
    first_height = height if first_height is None else first_height
    if n_stairs < 0 or not (depth > 0 and width > 0):
        raise ContactPlanError(f"bad staircase: {n_stairs} stairs of depth {depth}, width {width}")
    y = (-width / 2, width / 2)
    out = [rectangle(start_x - floor_length, start_x, *y, 0.0, "floor")]
    z = 0.0
    for k in range(n_stairs):
        z += first_height if k == 0 else height
        out.append(rectangle(start_x + k * depth, start_x + (k + 1) * depth, *y, z, f"stair {k + 1}"))
    if n_stairs > 0:
        x = start_x + n_stairs * depth
        out.append(rectangle(x, x + landing_length, *y, z, "landing"))
    return out


@dataclass(frozen=True)
class StepLimits:
    """Reachability of a contact from the previous one (the other foot) and the sole size."""

    dx: tuple = (-0.15, 0.40)
    dy: tuple = (0.15, 0.30)
    dz_max: float = 0.25
    stride_max: float = 0.70
    sole: tuple = (0.10, 0.05)
    width: float = field(default=0.20)


def plan_contacts(feet, first_swing, goal, surfaces, n_contacts=8, limits: StepLimits | None = None, time_limit=2.0, goal_tolerance=0.1, min_progress=0.05):
    """The next ``n_contacts`` contacts from the current ``feet`` (``{"left": (x, y, z), "right":
    (x, y, z)}``) towards ``goal`` (x, y), the ``first_swing`` foot first, over ``surfaces``.

    Returns a list of ``{"foot", "position", "surface"}`` dicts (surface: index into
    ``surfaces``). Raises ``ContactPlanError`` when no sequence exists, or when the best one ends
    marking time (its last two contacts bring the feet less than ``min_progress`` closer) farther
    than ``goal_tolerance`` from the goal."""
    import highspy

    lim = limits or StepLimits()
    if not surfaces:
        raise ContactPlanError("empty terrain: no surface to step on")
    if first_swing not in ("left", "right"):
        raise ContactPlanError(f"unknown foot '{first_swing}' (left or right)")
    for k in ("left", "right"):
        if k not in feet or len(feet[k]) != 3 or not np.all(np.isfinite(feet[k])):
            raise ContactPlanError(f"feet['{k}'] must be a finite (x, y, z)")
    if len(goal) < 2 or not np.all(np.isfinite(goal[:2])):
        raise ContactPlanError(f"the goal must be a finite (x, y), got {goal}")
    if n_contacts < 1:
        raise ContactPlanError("plan at least one contact")
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("time_limit", float(time_limit))
    inf = highspy.kHighsInf
    S = len(surfaces)
    planes = [s.halfplanes() for s in surfaces]
    L, W = lim.sole
    feet_of = [first_swing if j % 2 == 0 else ("left" if first_swing == "right" else "right") for j in range(n_contacts)]
    X, Y, Z, A = [], [], [], []
    objective = 0
    prev = {k: np.asarray(feet[k], float) for k in ("left", "right")}
    prev_vars = {k: None for k in ("left", "right")}
    for j, foot in enumerate(feet_of):
        x = h.addVariable(lb=-inf, ub=inf)
        y = h.addVariable(lb=-inf, ub=inf)
        z = h.addVariable(lb=-inf, ub=inf)
        a = [h.addBinary() for _ in range(S)]
        h.addConstr(sum(a) == 1)
        for s, (An, bn) in enumerate(planes):
            for n, bb in zip(An, bn):
                shrink = abs(n[0]) * L + abs(n[1]) * W
                h.addConstr(n[0] * x + n[1] * y + BIG_M * a[s] <= bb - shrink + BIG_M)
        h.addConstr(z - sum(surfaces[s].z * a[s] for s in range(S)) == 0)
        other = "right" if foot == "left" else "left"
        side = 1.0 if foot == "left" else -1.0
        if prev_vars[other] is None:
            ox, oy, oz = prev[other]
        else:
            ox, oy, oz = prev_vars[other]
        h.addConstr(x - ox >= lim.dx[0])
        h.addConstr(x - ox <= lim.dx[1])
        h.addConstr(side * (y - oy) >= lim.dy[0])
        h.addConstr(side * (y - oy) <= lim.dy[1])
        h.addConstr(z - oz <= lim.dz_max)
        h.addConstr(oz - z <= lim.dz_max)
        sx = prev[foot][0] if prev_vars[foot] is None else prev_vars[foot][0]
        h.addConstr(x - sx <= lim.stride_max)
        h.addConstr(sx - x <= lim.stride_max)
        ex = h.addVariable(lb=0, ub=inf)
        ey = h.addVariable(lb=0, ub=inf)
        gy = goal[1] + side * lim.width / 2
        h.addConstr(ex >= x - goal[0])
        h.addConstr(ex >= goal[0] - x)
        h.addConstr(ey >= y - gy)
        h.addConstr(ey >= gy - y)
        objective = objective + ex + ey
        prev_vars[foot] = (x, y, z)
        X.append(x)
        Y.append(y)
        Z.append(z)
        A.append(a)
    h.minimize(objective)
    status = h.getModelStatus()
    if status != highspy.HighsModelStatus.kOptimal:
        raise ContactPlanError(f"no contact sequence of {n_contacts} steps over these {S} surfaces ({h.modelStatusToString(status)})")
    out = []
    for j, foot in enumerate(feet_of):
        s = int(np.argmax([h.val(v) for v in A[j]]))
        out.append({"foot": foot, "position": (float(h.val(X[j])), float(h.val(Y[j])), float(h.val(Z[j]))), "surface": s})
    # marking time at the end of the sequence with the goal not reached: the way is blocked
    g = np.asarray(goal[:2], float)
    pts = [np.asarray(feet[feet_of[0]][:2], float), np.asarray(feet[feet_of[1 % 2] if n_contacts > 1 else feet_of[0]][:2], float)]
    pts += [np.asarray(c["position"][:2]) for c in out]
    mid = [0.5 * (pts[k] + pts[k + 1]) for k in range(len(pts) - 1)]
    d_end = np.linalg.norm(g - mid[-1])
    last = np.linalg.norm(g - mid[-3]) - d_end if len(mid) >= 3 else np.linalg.norm(g - mid[0]) - d_end
    if d_end > goal_tolerance and last < min_progress:
        raise ContactPlanError(f"the terrain blocks the way to the goal: the best {n_contacts} contacts mark time {d_end:.2f} m from it")
    return out
