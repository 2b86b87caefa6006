"""The landing problem: its parameters and validation, the 6-DoF dynamics, independent feasibility
checks and the Table 2 problem distribution. Depends on :mod:`difftraj_ros.core` only.
"""
