"""memmo: whole-body optimal control of humanoid robots with a memory of motion.

The numerical core is Rust (``memmo._core``); this package re-exports it with Pinocchio's and
Crocoddyl's names in snake_case, numpy float64 arrays in and out.
"""

import os as _os
import sysconfig as _sysconfig


def _locate_robot_data():
    """Points the Rust core at this interpreter's example-robot-data when the user has not: the
    core looks for a `.venv` next to the working directory, which misses environments run from
    elsewhere (and the planner's worker processes inherit the variable)."""
    if "MEMMO_ROBOT_DATA" in _os.environ:
        return
    robots = _os.path.join(_sysconfig.get_paths()["purelib"], "cmeel.prefix", "share", "example-robot-data", "robots")
    if _os.path.isfile(_os.path.join(robots, "talos_data", "robots", "talos_reduced.urdf")):
        _os.environ["MEMMO_ROBOT_DATA"] = robots


_locate_robot_data()

from . import _core  # noqa: E402,F401
from ._core import *  # noqa: E402,F401,F403
from ._core import __version__  # noqa: E402,F401

ARG0 = 0
ARG1 = 1

from . import ocp  # noqa: E402,F401  (the thesis' OCP builders: memmo.ocp.reach/avoid/walk/push/stairs)
