"""difftraj_ros: 6-DoF powered-descent guidance by composed diffusion models and SCvx.

The core (this package minus its ROS adapters) imports no ROS. Conventions: :mod:`layout`.
The solver names load on first use, so commands that only sample do not import cvxpy.
"""

import os
import sys

# With ROS from pip wheels the Python prefix (the venv) is the ament prefix, but nothing sets
# AMENT_PREFIX_PATH, which ament_index_python (message definitions for MCAP) needs. A sourced ROS
# workspace sets it; then this does nothing.
if "AMENT_PREFIX_PATH" not in os.environ and os.path.isdir(os.path.join(sys.prefix, "share", "ament_index")):
    os.environ["AMENT_PREFIX_PATH"] = sys.prefix

from difftraj_ros.vehicle.distribution import ProblemDistribution  # noqa: E402
from difftraj_ros.vehicle.problem import Problem  # noqa: E402

_SOLVER_NAMES = ("ScvxSettings", "Solution", "solve")

__all__ = ["Problem", "ProblemDistribution", *_SOLVER_NAMES]


def __getattr__(name):
    if name in _SOLVER_NAMES:
        from difftraj_ros.scvx import solver as scvx
        return getattr(scvx, name)
    raise AttributeError(f"module 'difftraj_ros' has no attribute {name!r}")
