"""Selectable collision backends of the planner (``ReachPlanner(collision_backend=...)``).

The default backend is Rust's analytic capsule distance (segment-segment). ``"coal"`` and
``"fcl"`` evaluate the same capsule pairs with Coal 3 or python-fcl through their Python
bindings (slower; for cross-checks). A backend is called with the world capsules of the current
configuration, an ``(n_bodies, 7)`` array of rows ``[a (3), b (3), radius]``, and returns True
when a pair is in collision (pole pairs closer than the pole margin, self pairs overlapping).
"""

import numpy as np


def _frame(a, b):
    d = b - a
    L = float(np.linalg.norm(d))
    z = d / L if L > 1e-12 else np.array([0.0, 0.0, 1.0])
    # rotation taking e_z to z (Rodrigues)
    c = float(z[2])
    if c < -1.0 + 1e-12:
        R = np.diag([1.0, -1.0, -1.0])
    else:
        v = np.array([-z[1], z[0], 0.0])
        vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        R = np.eye(3) + vx + vx @ vx / (1.0 + c)
    return R, 0.5 * (a + b), L


class _Backend:
    def __init__(self, self_pairs, pole_bodies, pole, pole_margin, self_margin):
        self.self_pairs = [tuple(p) for p in self_pairs]
        self.pole_bodies = list(pole_bodies)
        self.pole = None if pole is None else (np.asarray(pole[0], float), np.asarray(pole[1], float), float(pole[2]))
        self.pole_margin, self.self_margin = float(pole_margin), float(self_margin)
        self.calls = 0

    def __call__(self, caps):
        self.calls += 1
        caps = np.asarray(caps)
        objs = {}

        def obj(i):
            if i not in objs:
                a, b, r = caps[i, :3], caps[i, 3:6], caps[i, 6]
                objs[i] = self.make(a, b, r)
            return objs[i]

        if self.pole is not None:
            p = self.make(*self.pole)
            for i in self.pole_bodies:
                if self.distance(obj(i), p) <= self.pole_margin:
                    return True
        for i, j in self.self_pairs:
            if self.distance(obj(i), obj(j)) <= self.self_margin:
                return True
        return False


class CoalBackend(_Backend):
    """Capsule pairs through Coal's distance queries."""

    def __init__(self, *args):
        super().__init__(*args)
        import coal

        self.coal = coal
        self.req = coal.DistanceRequest()

    def make(self, a, b, r):
        R, c, L = _frame(np.asarray(a, float), np.asarray(b, float))
        return self.coal.Capsule(float(r), L), self.coal.Transform3s(R, c)

    def distance(self, o1, o2):
        res = self.coal.DistanceResult()
        return self.coal.distance(o1[0], o1[1], o2[0], o2[1], self.req, res)


class FclBackend(_Backend):
    """Capsule pairs through python-fcl's distance queries."""

    def __init__(self, *args):
        super().__init__(*args)
        import fcl

        self.fcl = fcl
        self.req = fcl.DistanceRequest()

    def make(self, a, b, r):
        R, c, L = _frame(np.asarray(a, float), np.asarray(b, float))
        return self.fcl.CollisionObject(self.fcl.Capsule(float(r), L), self.fcl.Transform(R, c))

    def distance(self, o1, o2):
        return self.fcl.distance(o1, o2, self.req, self.fcl.DistanceResult())


def make_backend(name, self_pairs, pole_bodies, pole, pole_margin, self_margin):
    if name == "coal":
        return CoalBackend(self_pairs, pole_bodies, pole, pole_margin, self_margin)
    if name == "fcl":
        return FclBackend(self_pairs, pole_bodies, pole, pole_margin, self_margin)
    raise ValueError(f"unknown collision backend '{name}' (capsule, coal or fcl)")
