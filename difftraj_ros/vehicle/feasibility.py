"""Independent checks of a trajectory: nonlinear propagation and constraint margins at the nodes.

The propagation integrates the continuous 6-DoF dynamics under the trajectory's first-order-hold
thrust from the initial state over ``[0, t_f]`` with the fifth-order Dormand–Prince formula at a fixed
step, :data:`STEPS_PER_INTERVAL` steps per node interval. It shares nothing with the solver's own
discretization (classical RK4 substeps on the FOH dynamics and their Jacobians, ``scvx/discretization.py``):
another formula of another order, and its own right-hand side written out in scalar products
(:func:`single_state_dynamics`).

Keep-out volumes are checked twice: at the nodes (:func:`constraint_violations`, ``keep_out``) and on
the densely propagated flight between them (:func:`keep_out_intrusion`), :data:`DENSE_STEPS_PER_INTERVAL`
positions per interval, so a plan whose nodes lie outside but whose flight cuts a volume between two nodes
is caught.
"""

import math

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.geometry import glideslope_excess

# Dormand & Prince (1980), the fifth-order solution of RK5(4)7M (b_7 = 0: six stages a step).
# Nodes c_i, stage matrix a_ij (row i: stage i from stages 1..i−1) and weights b_i.
DOPRI5_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0)
DOPRI5_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0.0],
])
DOPRI5_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])

# Fixed steps per node interval, by measurement (docs/measurements.md#the-propagation-check-issue-26): the miss
# against SciPy's DOP853 at 1e-12 is at most ~5e-7 at 5 steps (1.2e-6 at 4, 8e-6 at 3) on the Table 2 test
# problems, a two-thousandth of the 1e-3 verdict threshold, at ~4 ms per K = 20 plan.
STEPS_PER_INTERVAL = 5
# Positions per node interval for the keep-out check: at a node spacing of ~0.3 (t_f ≈ 5, K = 20, speed ~1)
# one every ~0.03, a tenth of the smallest Table-2-scale dome radius in this package's benchmarks (0.5).
DENSE_STEPS_PER_INTERVAL = 10


def propagate(problem, trajectory, t_f, steps=STEPS_PER_INTERVAL):
    """States ``(K, 14)`` at the node times from the nonlinear model, started at node 0.

    ``steps`` fixed Dormand–Prince steps per node interval: the FOH thrust is smooth inside an
    interval and kinks at the nodes, so no step straddles a kink. Raises ``RuntimeError`` when the
    state stops being finite (a mass through zero, a diverging rate).
    """
    f = single_state_dynamics(problem)
    thrust = np.asarray(trajectory[:, L.T], dtype=float)
    times = np.linspace(0.0, t_f, trajectory.shape[0])
    states = [np.asarray(trajectory[0, :L.STATE_DIM], dtype=float)]
    for k in range(len(times) - 1):
        states.append(_fly(f, states[-1], thrust[k], thrust[k + 1], times[k + 1] - times[k], steps, k))
    return np.array(states)


def state_at(problem, trajectory, t_f, time, steps=STEPS_PER_INTERVAL):
    """The state ``(14,)`` at ``time`` in ``[0, t_f]`` from the nonlinear model flown from node 0 with the
    trajectory's FOH thrust: where the vehicle is after following the plan for ``time``. Whole intervals
    are flown exactly as :func:`propagate` flies them (so at a node time it returns that node's
    propagated state); the last, partial one in ``steps`` steps of its own length."""
    f = single_state_dynamics(problem)
    thrust = np.asarray(trajectory[:, L.T], dtype=float)
    times = np.linspace(0.0, t_f, trajectory.shape[0])
    time = float(np.clip(time, 0.0, t_f))
    state = np.asarray(trajectory[0, :L.STATE_DIM], dtype=float)
    for k in range(len(times) - 1):
        if times[k] >= time:
            break
        if times[k + 1] <= time:
            state = _fly(f, state, thrust[k], thrust[k + 1], times[k + 1] - times[k], steps, k)
        else:   # part of interval k: the FOH thrust from u_k to its value at ``time``
            share = (time - times[k]) / (times[k + 1] - times[k])
            u_end = thrust[k] + share * (thrust[k + 1] - thrust[k])
            state = _fly(f, state, thrust[k], u_end, time - times[k], steps, k)
    return state


def propagate_dense(problem, trajectory, t_f, steps=DENSE_STEPS_PER_INTERVAL):
    """``(times (M,), states (M, 14))``, ``M = (K − 1) steps + 1``: the nonlinear flight of :func:`propagate`
    recorded after every one of its ``steps`` Dormand–Prince steps per interval (the nodes included)."""
    f = single_state_dynamics(problem)
    thrust = np.asarray(trajectory[:, L.T], dtype=float)
    K = trajectory.shape[0]
    states = [np.asarray(trajectory[0, :L.STATE_DIM], dtype=float)]
    for k in range(K - 1):
        _fly(f, states[-1], thrust[k], thrust[k + 1], t_f / (K - 1), steps, k, record=states)
    return np.linspace(0.0, t_f, len(states)), np.array(states)


def keep_out_intrusion(problem, trajectory, t_f, steps=DENSE_STEPS_PER_INTERVAL):
    """``(depth, time, index)`` of the deepest intrusion of the propagated flight (:func:`propagate_dense`)
    into the problem's keep-out volumes: ``depth = max(0, 1 − ‖H (r − c)‖)`` (0 when outside all of them),
    at ``time`` into volume ``index`` (None without an intrusion). Raises ``RuntimeError`` as
    :func:`propagate`."""
    if not problem.keep_outs:
        return 0.0, None, None
    times, states = propagate_dense(problem, trajectory, t_f, steps)
    depth = np.array([1.0 - volume.level(states[:, L.R]) for volume in problem.keep_outs])
    index, sample = np.unravel_index(int(np.argmax(depth)), depth.shape)
    if depth[index, sample] <= 0.0:
        return 0.0, None, None
    return float(depth[index, sample]), float(times[sample]), int(index)


def _fly(f, x, u_start, u_end, duration, steps, interval, record=None):
    """The state ``(14,)`` after ``duration`` from ``x (14,)`` under the thrust linear from ``u_start (3,)``
    to ``u_end (3,)``: ``steps`` Dormand–Prince steps, stage i of step n at thrust ``u(τ)``,
    ``τ = (n + c_i) / steps``. ``interval`` names the node interval in an error; ``record`` (a list), when
    given, receives the state after every step."""
    h = duration / steps
    h_a, h_b = h * DOPRI5_A, h * DOPRI5_B
    u0, du = u_start.tolist(), (u_end - u_start).tolist()
    stages = np.empty((len(DOPRI5_C), L.STATE_DIM))
    try:
        for n in range(steps):
            for i, c in enumerate(DOPRI5_C):
                tau = (n + c) / steps
                y = x if i == 0 else x + h_a[i, :i] @ stages[:i]
                stages[i] = f(y.tolist(), [u0[0] + du[0] * tau, u0[1] + du[1] * tau, u0[2] + du[2] * tau])
            x = x + h_b @ stages
            if record is not None:
                record.append(x)
    except ZeroDivisionError:
        raise RuntimeError(f"propagation failed on interval {interval}: the mass reached zero") from None
    if not np.all(np.isfinite(x)):
        raise RuntimeError(f"propagation failed on interval {interval}: the state is not finite")
    return x


def single_state_dynamics(problem):
    """``f(x, u) -> ẋ``: the 6-DoF model written out for one state, ``x`` 14 and ``u`` 3 floats
    (lists are fastest), ``ẋ`` a list of 14 floats.

    The same equations as :class:`~dynamics.LanderDynamics` (which is batched and also gives
    Jacobians) in plain scalar products, an independent implementation for the check:
    ``ṙ = v``, ``v̇ = R(q) u / m + g``, ``q̇ = ½ q ⊗ (0, ω)``, ``ω̇ = J⁻¹ (r_T × u − ω × Jω)``,
    ``ṁ = −α_m ‖u‖``, with ``J`` diagonal.
    """
    Jx, Jy, Jz = (float(v) for v in problem.J)
    rTx, rTy, rTz = (float(v) for v in problem.r_T)
    gx, gy, gz = (float(v) for v in problem.g)
    alpha_m = float(problem.alpha_m)

    def f(x, u):
        _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, m = x
        ux, uy, uz = u
        # body thrust u rotated to the inertial frame by R(q), divided by the mass
        a = 1.0 / m
        ax = ((1 - 2 * (qy * qy + qz * qz)) * ux + 2 * (qx * qy - qw * qz) * uy + 2 * (qx * qz + qw * qy) * uz) * a
        ay = (2 * (qx * qy + qw * qz) * ux + (1 - 2 * (qx * qx + qz * qz)) * uy + 2 * (qy * qz - qw * qx) * uz) * a
        az = (2 * (qx * qz - qw * qy) * ux + 2 * (qy * qz + qw * qx) * uy + (1 - 2 * (qx * qx + qy * qy)) * uz) * a
        hx, hy, hz = Jx * wx, Jy * wy, Jz * wz   # angular momentum Jω
        return [vx, vy, vz, ax + gx, ay + gy, az + gz,
                0.5 * (-qx * wx - qy * wy - qz * wz), 0.5 * (qw * wx + qy * wz - qz * wy),
                0.5 * (qw * wy - qx * wz + qz * wx), 0.5 * (qw * wz + qx * wy - qy * wx),
                ((rTy * uz - rTz * uy) - (wy * hz - wz * hy)) / Jx,
                ((rTz * ux - rTx * uz) - (wz * hx - wx * hz)) / Jy,
                ((rTx * uy - rTy * ux) - (wx * hy - wy * hx)) / Jz,
                -alpha_m * math.sqrt(ux * ux + uy * uy + uz * uz)]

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
    if problem.keep_outs:
        checks["keep_out"] = max(pos(1.0 - volume.level(r)) for volume in problem.keep_outs)
    return checks
