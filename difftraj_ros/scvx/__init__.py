"""The successive-convexification solver: FOH discretization, variable scaling, the convex sub-problem
(Clarabel with directly assembled matrices, or cvxpy), the PTR loop and the reference optimum.

Depends on :mod:`difftraj_ros.core` and :mod:`difftraj_ros.vehicle`.
"""
