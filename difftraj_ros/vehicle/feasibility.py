"""Independent checks of a trajectory: nonlinear propagation and constraint margins at the nodes.

The propagation uses SciPy's adaptive DOP853 integrator on the continuous dynamics with the
trajectory's first-order-hold thrust, from the initial state over ``[0, t_f]``; it shares nothing
with the solver's own discretization.
"""

import numpy as np
from scipy.integrate import solve_ivp

from difftraj_ros.core import layout as L
from difftraj_ros.core.geometry import glideslope_excess


def propagate(problem, trajectory, t_f, rtol=1e-10, atol=1e-10):
    """States ``(K, 14)`` at the node times from the nonlinear model, started at node 0.

    Integrated interval by interval: the FOH thrust has a kink at every node, and an adaptive
    step across a kink costs many rejected steps.
    """
    f = single_state_dynamics(problem)
    thrust = trajectory[:, L.T]
    times = np.linspace(0.0, t_f, trajectory.shape[0])
    states = [np.asarray(trajectory[0, :L.STATE_DIM], dtype=float)]
    for k in range(len(times) - 1):
        t0, dt, u0, du = times[k], times[k + 1] - times[k], thrust[k], thrust[k + 1] - thrust[k]
        result = solve_ivp(lambda t, x: f(x, u0 + du * ((t - t0) / dt)), (t0, times[k + 1]), states[-1],
                           method="DOP853", rtol=rtol, atol=atol)
        if not result.success:
            raise RuntimeError(f"propagation failed on interval {k}: {result.message}")
        states.append(result.y[:, -1])
    return np.array(states)


def state_at(problem, trajectory, t_f, time, rtol=1e-10, atol=1e-10):
    """The state ``(14,)`` at ``time`` in ``[0, t_f]`` from the nonlinear model flown from node 0 with the
    trajectory's FOH thrust: where the vehicle is after following the plan for ``time`` (as :func:`propagate`,
    interval by interval)."""
    f = single_state_dynamics(problem)
    thrust = trajectory[:, L.T]
    times = np.linspace(0.0, t_f, trajectory.shape[0])
    time = float(np.clip(time, 0.0, t_f))
    state = np.asarray(trajectory[0, :L.STATE_DIM], dtype=float)
    for k in range(len(times) - 1):
        if times[k] >= time:
            break
        t0, dt, u0, du = times[k], times[k + 1] - times[k], thrust[k], thrust[k + 1] - thrust[k]
        end = min(times[k + 1], time)
        result = solve_ivp(lambda t, x: f(x, u0 + du * ((t - t0) / dt)), (t0, end), state,
                           method="DOP853", rtol=rtol, atol=atol)
        if not result.success:
            raise RuntimeError(f"propagation failed on interval {k}: {result.message}")
        state = result.y[:, -1]
    return state


def single_state_dynamics(problem):
    """``f(x (14,), u (3,)) -> ẋ (14,)``: the 6-DoF model written out for one state.

    The same equations as :class:`~dynamics.LanderDynamics` (which is batched and also gives
    Jacobians) in plain per-component form: ~20x faster for the integrator's one-state calls,
    and an independent implementation for the check.
    """
    J, r_T, g = (np.array(v, dtype=float) for v in (problem.J, problem.r_T, problem.g))
    alpha_m = problem.alpha_m

    def f(x, u):
        qw, qx, qy, qz = x[L.Q]
        wx, wy, wz = x[L.W]
        rotation = np.array([
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
            [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
            [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
        ])
        w, Jw = x[L.W], J * x[L.W]
        out = np.empty(L.STATE_DIM)
        out[L.R] = x[L.V]
        out[L.V] = rotation @ u / x[L.M] + g
        out[L.Q] = 0.5 * np.array([-qx * wx - qy * wy - qz * wz, qw * wx + qy * wz - qz * wy,
                                    qw * wy - qx * wz + qz * wx, qw * wz + qx * wy - qy * wx])
        out[L.W] = (np.cross(r_T, u) - np.cross(w, Jw)) / J
        out[L.M] = -alpha_m * np.sqrt(u @ u)
        return out

    return f


def final_error(problem, trajectory, t_f):
    """Max-norm miss of the propagated final position and velocity against the targets."""
    x_end = propagate(problem, trajectory, t_f)[-1]
    target = problem.final_state(trajectory[-1, L.R_XY] if problem.landing_site is None else None)
    motion = slice(L.R.start, L.V.stop)  # position and velocity
    return float(np.abs(x_end[motion] - target[motion]).max())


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
        "final_altitude": float(abs(trajectory[-1, L.R_Z])),
        "final_thrust_direction": float(np.abs(trajectory[-1, L.T_XY]).max()),
        "mass": pos(problem.m_dry - m),
        "thrust_max": pos(thrust - problem.T_max),
        "thrust_min": pos(problem.T_min - thrust),
        "gimbal": pos(problem.cos_gimbal_max * thrust - T[:, 2]),
        "tilt": pos(np.linalg.norm(trajectory[:, L.Q_XY], axis=1) - problem.tilt_bound),
        "angular_rate": pos(np.linalg.norm(w, axis=1) - problem.w_max),
    }
    if problem.landing_site is not None:
        checks["landing_site"] = float(np.abs(trajectory[-1, L.R_XY] - np.array(problem.landing_site)).max())
    else:
        checks["landing_box"] = float(problem.box.excess(trajectory[-1, L.R_XY]))
    if problem.tan_glideslope is not None:
        checks["glideslope"] = pos(glideslope_excess(r, r[-1], problem.tan_glideslope))
    return checks
