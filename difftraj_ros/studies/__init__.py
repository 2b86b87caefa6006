"""Paper reproductions: distribution, composition, warm-start and homotopy studies, their figures, and the
SCvx timing loop the benchmarks share (:mod:`~difftraj_ros.studies.scvx_timing`; the benchmarks themselves
are :mod:`difftraj_ros.bench`). May import any layer except :mod:`difftraj_ros.ros`.
"""
