"""The translational dynamics defect of trajectories without a final time: how far from feasible a
diffusion sample is (numpy only, no torch: the one-command warm start ranks with it)."""

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.quaternion import to_dcm
from difftraj_ros.scvx.solver import estimate_t_f


def translational_defect(trajectories, gravity=(0.0, 0.0, -1.0)):
    """Max translational dynamics defect per trajectory, ``(N, K, 17) -> (N,)`` (vectorized, cheap).

    With ``Δt = t̂_f / (K − 1)`` from :func:`~difftraj_ros.scvx.solver.estimate_t_f`, the trapezoidal
    residuals ``r_{k+1} − r_k − Δt (v_k + v_{k+1}) / 2`` and ``v_{k+1} − v_k − Δt (a_k + a_{k+1}) / 2``
    with ``a = R(q) T_B / m + g``; the larger max-norm of the two. NaN where t̂_f ≤ 0.
    """
    z = np.asarray(trajectories, dtype=float)
    dt = np.array([estimate_t_f(traj) for traj in z]) / (z.shape[1] - 1)
    r, v, q, m, thrust = z[..., L.R], z[..., L.V], z[..., L.Q], z[..., L.M], z[..., L.T]
    accel = np.einsum("nkij,nkj->nki", to_dcm(q / np.linalg.norm(q, axis=-1, keepdims=True)), thrust)
    accel = accel / m[..., None] + np.asarray(gravity, dtype=float)
    dt_ = dt[:, None, None]
    position = r[:, 1:] - r[:, :-1] - dt_ * 0.5 * (v[:, 1:] + v[:, :-1])
    velocity = v[:, 1:] - v[:, :-1] - dt_ * 0.5 * (accel[:, 1:] + accel[:, :-1])
    defect = np.maximum(np.abs(position).max(axis=(1, 2)), np.abs(velocity).max(axis=(1, 2)))
    return np.where(dt > 0, defect, np.nan)
