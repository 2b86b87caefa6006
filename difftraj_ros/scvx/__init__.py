"""The successive-convexification solver: FOH discretization, the DPP sub-problem, the SCvx loop.

Depends on :mod:`difftraj_ros.core` and :mod:`difftraj_ros.vehicle`.
"""
