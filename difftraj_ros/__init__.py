"""difftraj_ros: 6-DoF powered-descent guidance by composed diffusion models and SCvx.

The core (this package minus its ROS adapters) imports no ROS. Conventions: :mod:`layout`.
"""

from .problem import Problem
from .sampling import ProblemDistribution
from .scvx import ScvxSettings, Solution, solve

__all__ = ["Problem", "ProblemDistribution", "ScvxSettings", "Solution", "solve"]
