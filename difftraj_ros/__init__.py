"""difftraj_ros: 6-DoF powered-descent guidance by composed diffusion models and SCvx.

The core (this package minus its ROS adapters) imports no ROS. Conventions: :mod:`layout`.
The solver names load on first use, so commands that only sample do not import cvxpy.
"""

from .problem import Problem
from .sampling import ProblemDistribution

_SOLVER_NAMES = ("ScvxSettings", "Solution", "solve")

__all__ = ["Problem", "ProblemDistribution", *_SOLVER_NAMES]


def __getattr__(name):
    if name in _SOLVER_NAMES:
        from . import scvx
        return getattr(scvx, name)
    raise AttributeError(f"module 'difftraj_ros' has no attribute {name!r}")
