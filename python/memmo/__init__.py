"""memmo: whole-body optimal control of humanoid robots with a memory of motion.

The numerical core is Rust (``memmo._core``); this package re-exports it with Pinocchio's and
Crocoddyl's names in snake_case, numpy float64 arrays in and out.
"""

from . import _core
from ._core import *  # noqa: F401,F403
from ._core import __version__  # noqa: F401

ARG0 = 0
ARG1 = 1

from . import ocp  # noqa: E402,F401  (the thesis' OCP builders: memmo.ocp.reach/avoid/walk/push/stairs)
