"""The thesis' optimal control problems as builders (E. Dantec 2023, SPEC section 7).

Each builder takes keyword arguments whose defaults are the thesis' values and returns an
:class:`Ocp` holding the problem (a ``memmo.ShootingProblem``), the initial state ``x0`` and the
default warm start ``xs`` (``x0`` repeated) and ``us`` (the gravity / quasi-static torque
repeated). An :class:`Ocp` unpacks as ``problem, x0, xs, us``::

    import memmo
    problem, x0, xs, us = memmo.ocp.avoid(robot="talos-arm6", target=(0.65, 0.05, 0.0))
    solver = memmo.SolverFDDP(problem)
    solver.solve(xs, us, 100)

It also carries ``costs`` (:class:`memmo.OcpCosts`: switch terms on/off, change weights and
references at every knot or one), ``frames`` (name -> frame id), ``model``, ``u_ref`` and ``dt``;
avoid adds ``collision`` (:class:`memmo.OcpCollision`: ``clearances(xs)``, ``min_clearance(xs)``)
and ``target``; the walking builders add ``horizon`` (:class:`memmo.LocomotionHorizon`, the
receding-horizon helper of Alg. 2: ``knot(k)``, ``running_model(k)``, ``recede(problem)``,
``stop()``) and ``knots`` (the phase, contacts, references and force references of knots 0..T).

Common keywords: ``model`` (a ``memmo.Model`` instead of the preset), ``x0``, ``horizon``, ``dt``,
``weights`` (dict: a term's running weight under its name, terminal under ``<name>_terminal``;
0 leaves the term out), ``state_weights`` (``{"position": {...}, "velocity": {...}}`` with keys
``base_position``, ``base_orientation``, ``legs``, ``torso``, ``left_arm``, ``right_arm``,
``other``), ``feet``, ``contact_gains`` (Baumgarte ``[Kp, Kd]``, default ``[0, 50]``),
``limits_margin``. Unknown keywords raise ``TypeError``; bad values raise ``ValueError``. The
dict keywords (``weights``, ``state_weights``, ``gait``, ``staircase``) and the contact keywords
are read through the serde form of the Rust parameter types (``memmo_mpc::ocp::WalkWeights``,
...): a dict overrides only the keys it names, and an unknown key or a wrong type is a
``ValueError`` naming its path (``state_weights['position']['lgs']: unknown field ...``).
"""

from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from . import _core

__all__ = ["Ocp", "reach", "avoid", "avoid_scenario", "walk", "push", "stairs", "sigmoid_height", "bezier_swing"]


@dataclass
class Ocp:
    """A built OCP; unpacks as ``problem, x0, xs, us``."""

    problem: Any
    x0: np.ndarray
    xs: list
    us: list
    u_ref: np.ndarray
    dt: float
    costs: Any
    frames: dict
    model: Any
    target: Optional[np.ndarray] = None
    collision: Any = None
    horizon: Any = None
    knots: list = field(default_factory=list)

    def __iter__(self):
        return iter((self.problem, self.x0, self.xs, self.us))

    def warm_start(self):
        """Fresh copies of the default warm start ``(xs, us)``."""
        return [x.copy() for x in self.xs], [u.copy() for u in self.us]

    def set_target(self, target):
        """Moves the hand target of reach/avoid at every knot."""
        self.costs.set_reference("hand", np.asarray(target, dtype=float))
        self.target = np.asarray(target, dtype=float).copy()

    def clearances(self, xs):
        """Signed forearm-pole surface distances along ``xs`` (avoid)."""
        if self.collision is None:
            raise ValueError("this problem has no collision pair (avoid with collision=True)")
        return self.collision.clearances(xs)

    def min_clearance(self, xs):
        """Minimum signed forearm-pole surface distance along ``xs`` (avoid)."""
        if self.collision is None:
            raise ValueError("this problem has no collision pair (avoid with collision=True)")
        return self.collision.min_clearance(xs)


def _build(fn, kwargs):
    d = fn(kwargs)
    return Ocp(**d)


def reach(**kwargs) -> Ocp:
    """Whole-body hand reaching (thesis Sec. 4.3; Tables 4.1, 4.2).

    Defaults: ``robot="talos-wb22"`` (both soles in 6D contact), ``horizon=100``, ``dt=0.01``,
    ``target`` = hand at x0 + (0.2, 0.1, 0.1) (world), ``hand_frame="gripper_left_joint"``,
    ``hand_activation="log"`` with ``hand_alpha=0.04`` (``"quad"`` for 0.5 |r|^2), weights
    xreg 0.02/0.02, ureg 0.001, hand 25/250, limits 1000, com 500/500, ``control="auto"``
    (``u - u_qs(x0)`` with a free flyer, ``S^T u - g(q)`` for the fixed-base arm;
    ``"quasi_static"``, ``"gravity"``).
    """
    return _build(_core.ocp_reach, kwargs)


def avoid(**kwargs) -> Ocp:
    """Reaching around a pole (thesis Sec. 7.3; Tables 7.1, 7.2; capsule-pole collision (7.1)).

    Defaults: ``robot="talos-arm6"`` (``"talos-wb22"``: free flyer, soles in contact, CoM cost),
    ``target=(0.4, 0.3, 0.0)`` for the arm (base frame = world, the base is fixed at the origin) or
    ``(0.4, 0.3, 1.0)`` for wb22 (world), ``collision=True``, ``pole_xy=(0.6, 0.3)``,
    ``pole_radius=0.02``, ``pole_z`` = ``(-1, 1)`` (arm6) / ``(0, 2)`` (wb22), forearm capsule
    ``elbow_frame="arm_left_4_joint"`` to the hand, ``capsule_radius=0.05``, ``d_min=0.15``,
    ``collision_threshold="axis"``: the NormBarrier threshold on the forearm-pole axis distance is
    ``d_min`` (the cost starts 15 cm from the pole's centre, thesis Sec. 7.4.2); ``"surface"``
    makes it ``d_min + 0.05 + 0.02`` (``d_min`` of surface clearance, the Crocoddyl anchor's), weights xreg 0.02/0.02,
    ureg 0.01, hand 5/50, limits 1000, com 500/500 (wb22), collision 10000/10000; Table 7.2 B_x.

    ``scenario=`` takes a library's ``ocp_params`` (``Memory.meta["ocp_params"]``, or
    :func:`avoid_scenario`): the grid, weights, forearm capsule and hand cost as the scenario crate
    reads them (an unknown key is a ``ValueError`` naming it); the other keywords override it.
    """
    return _build(_core.ocp_avoid, kwargs)


def avoid_scenario(robot: str = "talos-arm6") -> dict:
    """The ``avoid`` OCP's parameters as ``memmo build-library`` writes them into a library's
    ``ocp_params`` (``T``, ``dt``, ``xreg``, ``ureg``, ``hand``, ``limits``, ``collision``,
    ``d_min``, ``collision_threshold``, ``capsule``, ``hand_frame``, ``hand_activation``, ``alpha``; ``com`` and
    ``contacts`` for talos-wb22). Pass it (edited) to :func:`avoid` as ``scenario=``."""
    return _core.ocp_avoid_scenario(robot)


def walk(**kwargs) -> Ocp:
    """Walking with foot references (thesis Sec. 5.2; Tables 5.1-5.3; Alg. 2) on talos-legs14.

    Defaults: ``horizon=150``, ``dt=0.01``, ``gait="gait1"`` (or ``"gait2"``, ``"stairstep"``, or a
    dict ``step_length, step_width, t_single, t_double``), ``n_steps=None`` (walk on),
    ``footsteps=None`` (or ``[(foot, 4x4 or xyz), ...]``), ``first_swing="right"``,
    ``initial_standing_knots=0``, ``swing_apex=0.05``, ``landing_height=0.01``, weights xreg
    0.1/0.1, ureg 0.005, foot 1000/1000, limits 1000, wrench 0.001, cop 10, ``foot_alpha=0.04``,
    ``foot_cost_in_double_support=True``, ``mu=0.7``, ``f_min=50``, ``half_length=0.1``,
    ``half_width=0.05``, ``cop="ratio"`` (thesis (5.5); ``"barrier"``: Crocoddyl's CoP box).
    """
    return _build(_core.ocp_walk, kwargs)


def push(**kwargs) -> Ocp:
    """Trajectory-free walking for push recovery (thesis Sec. 6.2.1; Table 6.1) on talos-legs14.

    Defaults: ``horizon=150``, ``t_single=0.8``, ``t_double=0.2``, ``com_offset=(1, 0, 0)`` (or
    ``com_target``), ``gamma=300``, ``feet_distance=0.2``, ``height_alpha=0.04``,
    ``com_eps=0.01``, weights height/rotation/high_fly 1000/1000, wrench 0.001, cop 10,
    feet_collision 3000/3000, com_terminal 100, com_velocity 500/500 (and walk's xreg, ureg,
    limits).
    """
    return _build(_core.ocp_push, kwargs)


def stairs(**kwargs) -> Ocp:
    """Climbing stairs from a contact plan (thesis Sec. 6.2.2; Table 6.2) on talos-legs14.

    Defaults: ``horizon=150``, ``t_single=1.5``, ``t_double=1.0``, ``footsteps`` = one per stair of
    ``staircase={"n_stairs": 6, "first_height": 0.06, "height": 0.1, "length": 0.3,
    "first_swing": "right"}``, weights foot 200/200, wrench 0.001, cop 10, high_fly 1000/1000,
    sigmoid ``h = r_z + 0.03`` (``sigmoid_height_offset``), ``x_h = r_x - 0.16``
    (``sigmoid_x_offset``), ``sigmoid_width=0.01``, ``gamma=300``.
    """
    return _build(_core.ocp_stairs, kwargs)


def sigmoid_height(x, h, x_h, w):
    """The sigmoid height map of thesis (6.8): ``(s(x), s'(x))``."""
    return _core.sigmoid_height(x, h, x_h, w)


def bezier_swing(p0, p1, apex, tau):
    """The minimum-jerk Bezier swing position at ``tau`` in [0, 1] (apex above the chord)."""
    return _core.bezier_swing(p0, p1, apex, tau)
