"""A cold start's final time: per-axis minimum times of a point mass, from the problem alone.

Vertically, ``z̈ = a ∈ [T_min / m_wet − g, T_max / m_wet − g]``, from ``(r0_z, v0_z)`` to
``(0, v_f,z)``; horizontally, ``|ẍ| ≤ a_lat = (T_max / m_wet) sin(min(θ_max, 45°))`` per axis, from
``(r0 − site, v0)`` to rest. Each is a bang-bang double integrator (:func:`minimum_time_1d`).
The estimate is the *sum* of the vertical and the larger lateral time: one thrust vector cannot
brake and translate at full authority at once, and the attitude has to turn in between. On the
80 converged draws of ``difftraj bench scvx --n 100`` (seed 12345) the optimum is 0.86 (median;
IQR 0.80–0.96, range 0.68–2.11) times this sum; the constant ``problem.t_f_guess`` = 3 was 0.74–2.79
times it (median 1.61). A start above the optimum costs fewer iterations than one below it (t_f
grows at most ×(1 + t_f_step) per iteration), so the sum is used as it is.
"""

import math

import numpy as np

LATERAL_TILT_DEG = 45.0   # the tilt used for the lateral authority (the thrust must also hold the weight)


def minimum_time_1d(p, v, a_low, a_high, v_end=0.0):
    """Least time from ``(p, v)`` to ``(0, v_end)`` with ``ẍ ∈ [a_low, a_high]``, ``a_low < 0 < a_high``.

    One switch: ``a₁`` for ``t₁`` then ``a₂`` for ``t₂`` (both orders tried); from the distances
    ``(w² − v²) / 2a₁ + (v_end² − w²) / 2a₂ = −p``, the switching speed ``w``, then
    ``t₁ = (w − v) / a₁``, ``t₂ = (v_end − w) / a₂``. ``math.inf`` when no such pair exists.
    """
    best = math.inf
    for a1, a2 in ((a_low, a_high), (a_high, a_low)):
        w_squared = (-p + v * v / (2 * a1) - v_end * v_end / (2 * a2)) / (1 / (2 * a1) - 1 / (2 * a2))
        if w_squared < 0:
            continue
        for w in (math.sqrt(w_squared), -math.sqrt(w_squared)):
            t1, t2 = (w - v) / a1, (v_end - w) / a2
            if t1 >= -1e-12 and t2 >= -1e-12:
                best = min(best, max(t1, 0.0) + max(t2, 0.0))
    return best


def initial_t_f(problem):
    """The module's estimate of the optimal ``t_f``, or ``problem.t_f_guess`` where a point mass
    could not land (thrust-to-weight ≤ 1, or no bang-bang solution)."""
    g = float(np.linalg.norm(problem.g))
    accel = problem.T_max / problem.m_wet
    if accel <= g:
        return problem.t_f_guess
    site = problem.box.clip(problem.r0[:2]) if problem.landing_site is None else np.asarray(problem.landing_site)
    vertical = minimum_time_1d(problem.r0[2], problem.v0[2], problem.T_min / problem.m_wet - g, accel - g,
                               problem.v_f[2])
    a_lat = accel * math.sin(math.radians(min(problem.tilt_max_deg, LATERAL_TILT_DEG)))
    lateral = max(minimum_time_1d(problem.r0[i] - site[i], problem.v0[i], -a_lat, a_lat) for i in range(2))
    estimate = vertical + lateral
    return estimate if math.isfinite(estimate) and estimate > 0 else problem.t_f_guess
