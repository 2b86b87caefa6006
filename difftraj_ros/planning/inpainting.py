"""The planner's one inpainting: a trajectory's ends fixed exactly (numpy only, no torch).

Node 0 takes the whole state; the last node the touchdown (altitude, velocity, attitude and rate, and the
landing site x, y where the site is given); the final mass is left free. Every planner sampling
(:mod:`~difftraj_ros.planning.sampling`), the diffusion warm starts (:mod:`~difftraj_ros.planning.warm_start`)
and the evaluation's planner view inpaint through :func:`boundary_inpainting`.
"""

from difftraj_ros.composition.inpainting import Inpainting
from difftraj_ros.core import layout as L


def boundary_inpainting(initial, final, horizon, site):
    """Node 0 fixed to ``initial (14,)`` and node ``horizon − 1`` to the touchdown entries of ``final``
    (``(13,)`` ``[r, v, q, ω]`` as ``Problem.final_state()``, or a ``(17,)`` node): its altitude, velocity,
    attitude and rate, and with ``site`` also its x, y."""
    first = 0 if site else L.TOUCHDOWN.start
    touchdown = [{"node": horizon - 1, "channel": c, "value": float(final[c])} for c in range(first, L.TOUCHDOWN.stop)]
    return Inpainting.initial_state(initial, horizon).merged(Inpainting.from_entries(touchdown, horizon))


def problem_inpainting(problem, horizon, site):
    """:func:`boundary_inpainting` from ``problem``'s initial state to its touchdown (its ``landing_site`` where
    ``site``)."""
    return boundary_inpainting(problem.x0, problem.final_state(), horizon, site)
