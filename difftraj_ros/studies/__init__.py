"""Paper reproductions and benchmarks: distribution, composition, warm-start and homotopy studies,
their figures and the SCvx benchmark. May import any layer except :mod:`difftraj_ros.ros`.
"""
