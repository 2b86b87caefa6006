"""Independent checks of a trajectory: nonlinear propagation and constraint margins at the nodes.

The propagation uses SciPy's adaptive DOP853 integrator on the continuous dynamics with the
trajectory's first-order-hold thrust, from the initial state over ``[0, t_f]``; it shares nothing
with the solver's own discretization.
"""

import numpy as np
from scipy.integrate import solve_ivp

from . import layout as L
from .dynamics import LanderDynamics


def foh_thrust(trajectory, t_f):
    """Callable ``t -> T_B(t)``: linear interpolation of the nodes' thrust over ``[0, t_f]``."""
    times = np.linspace(0.0, t_f, trajectory.shape[0])
    thrust = trajectory[:, L.T]
    return lambda t: np.array([np.interp(t, times, thrust[:, i]) for i in range(3)])


def propagate(problem, trajectory, t_f, rtol=1e-10, atol=1e-10):
    """States ``(K, 14)`` at the node times from the nonlinear model, started at node 0."""
    dynamics = LanderDynamics(problem)
    thrust = foh_thrust(trajectory, t_f)
    times = np.linspace(0.0, t_f, trajectory.shape[0])
    result = solve_ivp(lambda t, x: dynamics.f(x, thrust(t)), (0.0, t_f), trajectory[0, :L.STATE_DIM],
                       method="DOP853", t_eval=times, rtol=rtol, atol=atol)
    if not result.success:
        raise RuntimeError(f"propagation failed: {result.message}")
    return result.y.T


def final_error(problem, trajectory, t_f):
    """Max-norm miss of the propagated final position and velocity against the targets."""
    x_end = propagate(problem, trajectory, t_f)[-1]
    target = problem.final_state(trajectory[-1, 0:2] if problem.landing_site is None else None)
    return float(np.abs(x_end[:6] - target[:6]).max())  # position and velocity


def constraint_violations(problem, trajectory):
    """Largest violation of each path and boundary constraint at the nodes (0 when satisfied)."""
    r, v, q, w = (trajectory[:, s] for s in (L.R, L.V, L.Q, L.W))
    m, T = trajectory[:, L.M], trajectory[:, L.T]
    thrust = np.linalg.norm(T, axis=1)
    pos = lambda a: float(max(np.max(a), 0.0))  # noqa: E731
    fixed = problem.constrained_initial_state
    checks = {
        "initial_state": float(np.abs(trajectory[0, fixed] - problem.x0[fixed]).max()),
        "final_velocity": float(np.abs(v[-1] - np.array(problem.v_f)).max()),
        "final_attitude": float(np.abs(q[-1] - np.array(problem.q_f)).max()),
        "final_rate": float(np.abs(w[-1]).max()),
        "final_altitude": float(abs(r[-1, 2])),
        "final_thrust_direction": float(np.abs(T[-1, 0:2]).max()),
        "mass": pos(problem.m_dry - m),
        "thrust_max": pos(thrust - problem.T_max),
        "thrust_min": pos(problem.T_min - thrust),
        "gimbal": pos(problem.cos_gimbal_max * thrust - T[:, 2]),
        "tilt": pos(np.linalg.norm(q[:, 1:3], axis=1) - problem.tilt_bound),
        "angular_rate": pos(np.linalg.norm(w, axis=1) - problem.w_max),
    }
    if problem.landing_site is not None:
        checks["landing_site"] = float(np.abs(r[-1, 0:2] - np.array(problem.landing_site)).max())
    else:
        x_min, x_max, y_min, y_max = problem.landing_box
        checks["landing_box"] = pos(np.array([x_min - r[-1, 0], r[-1, 0] - x_max,
                                              y_min - r[-1, 1], r[-1, 1] - y_max]))
    if problem.tan_glideslope is not None:
        horizontal = np.linalg.norm(r[:, 0:2] - r[-1, 0:2], axis=1)
        checks["glideslope"] = pos(problem.tan_glideslope * horizontal - r[:, 2])
    return checks
