"""The 2-D homotopy problem of the paper's Fig. 2: geometry, per-class convex programs, datasets.

Problem. A unit-mass 2-D double integrator, state ``s = (x, z, vx, vz)``, thrust ``T = (Tx, Tz)``,
gravity ``g = (0, −1)`` (non-dimensional units), ``K`` nodes on a fixed horizon ``t_f``
(``dt = t_f / (K − 1)``), trapezoidal discretization::

    a_k     = T_k + g
    v_{k+1} = v_k + dt/2 (a_k + a_{k+1})
    p_{k+1} = p_k + dt/2 (v_k + v_{k+1})

with ``‖T_k‖ ≤ T_max`` (second-order cone), ``z_k ≥ 0``, the start state fixed at node 0 and a
landing at the origin with zero velocity at node ``K − 1``. A circular obstacle (center ``c``,
radius ``r``) sits between the start box (above it) and the pad (below it), so a trajectory
passes it on the left or on the right: two homotopy classes, each optimal for part of the starts.

Keep-out margin. The programs plan around the obstacle inflated by ``margin`` (radius
``r + margin``), as a guidance designer would; a trajectory *crosses* when it enters the true
obstacle (radius ``r``). Without a margin every optimal path touches the circle (median clearance
0.01 for r = 0.6), so any learned model's sub-percent position error reads as a crossing.

Convexification per class. The outward normal angle ``φ_k`` of a tangent half-plane sweeps
linearly in ``k`` from the start's bearing ``φ_s = atan2(z_0 − z_c, x_0 − x_c)`` to the pad's,
counter-clockwise (left, through ``π``) or clockwise (right, through ``0``). Both ends of segment
``k`` must lie in its half-plane, ``n_k · (p_j − c) ≥ r + margin`` for ``j ∈ {k, k + 1}``, so the
whole polyline is collision-free. The energy ``dt Σ ‖T_k‖²`` is minimized per class (one DPP cvxpy
problem, CLARABEL); the cheaper class is the optimal label.
"""

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

CLASSES = ("left", "right")
CHANNELS = 6          # x, z, vx, vz, Tx, Tz
STATE = 4             # x, z, vx, vz


@dataclass(frozen=True)
class HomotopyProblem:
    """Constants of the 2-D powered descent (non-dimensional: g = 1, unit mass)."""

    nodes: int = 20
    final_time: float = 4.0
    gravity: float = 1.0
    max_thrust: float = 2.0
    center: tuple = (0.0, 1.5)
    radius: float = 0.6
    start_x: tuple = (-2.0, 2.0)
    start_z: tuple = (3.0, 4.0)
    start_speed: float = 0.3          # |vx|, |vz| ≤ start_speed
    margin: float = 0.1               # keep-out margin of the programs (module docstring)

    @property
    def dt(self):
        return self.final_time / (self.nodes - 1)


PROBLEM = HomotopyProblem()


def sample_starts(count, rng, problem=PROBLEM):
    """``count`` uniform start states ``(count, 4)`` in the start box."""
    low = [problem.start_x[0], problem.start_z[0], -problem.start_speed, -problem.start_speed]
    high = [problem.start_x[1], problem.start_z[1], problem.start_speed, problem.start_speed]
    return rng.uniform(low, high, size=(count, STATE))


def sweep_normals(start, side, problem=PROBLEM):
    """Unit normals ``(K − 1, 2)`` of the per-segment tangent half-planes for class ``side``."""
    cx, cz = problem.center
    phi_start = math.atan2(start[1] - cz, start[0] - cx)
    phi_pad = math.atan2(-cz, -cx)
    if side == "left":
        phi_end = phi_pad + 2 * math.pi if phi_pad < phi_start else phi_pad
    elif side == "right":
        phi_end = phi_pad if phi_pad < phi_start else phi_pad - 2 * math.pi
    else:
        raise ValueError(f"unknown class {side!r}; expected one of {CLASSES}")
    phi = np.linspace(phi_start, phi_end, problem.nodes - 1)
    return np.stack([np.cos(phi), np.sin(phi)], axis=1)


class ClassProgram:
    """The convex program of one homotopy class, compiled once (DPP) and re-solved per start."""

    def __init__(self, problem=PROBLEM):
        self.problem = problem
        K, dt = problem.nodes, problem.dt
        self.start = cp.Parameter(STATE)
        self.normals = (cp.Parameter(K - 1), cp.Parameter(K - 1))
        p, v, T = cp.Variable((K, 2)), cp.Variable((K, 2)), cp.Variable((K, 2))
        a = T + np.array([0.0, -problem.gravity])
        constraints = [
            p[0] == self.start[:2], v[0] == self.start[2:], p[K - 1] == 0, v[K - 1] == 0,
            v[1:] == v[:-1] + dt / 2 * (a[:-1] + a[1:]),
            p[1:] == p[:-1] + dt / 2 * (v[:-1] + v[1:]),
            cp.norm(T, axis=1) <= problem.max_thrust,
            p[:, 1] >= 0,
            self._clearance(p[:-1]) >= problem.radius + problem.margin,
            self._clearance(p[1:]) >= problem.radius + problem.margin,
        ]
        self.variables = (p, v, T)
        self.program = cp.Problem(cp.Minimize(dt * cp.sum_squares(T)), constraints)

    def _clearance(self, points):
        """``n_k · (points_k − c)`` for points (K − 1, 2), one per segment half-plane."""
        (nx, nz), (cx, cz) = self.normals, self.problem.center
        return cp.multiply(nx, points[:, 0] - cx) + cp.multiply(nz, points[:, 1] - cz)

    def solve(self, start, side):
        """``(trajectory (K, 6), cost)`` for ``start`` (4,) in class ``side``; ``(None, inf)`` if infeasible."""
        self.start.value = np.asarray(start, float)
        normals = sweep_normals(start, side, self.problem)
        self.normals[0].value, self.normals[1].value = normals[:, 0], normals[:, 1]
        self.program.solve(solver=cp.CLARABEL, canon_backend=cp.SCIPY_CANON_BACKEND)
        if self.program.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return None, math.inf
        p, v, T = (var.value for var in self.variables)
        return np.concatenate([p, v, T], axis=1), float(self.program.value)


def build_dataset(starts, problem=PROBLEM, program=None):
    """Optimal trajectories ``(N, K, 6)``, labels ``(N,)`` (0 left, 1 right), costs ``(N, 2)``.

    Both classes are solved for every start; the cheaper one is kept.
    """
    program = program or ClassProgram(problem)
    trajectories, labels, costs = [], [], []
    for start in starts:
        solutions = [program.solve(start, side) for side in CLASSES]
        cost = [c for _, c in solutions]
        best = int(np.argmin(cost))
        if not math.isfinite(cost[best]):
            raise RuntimeError(f"both homotopy classes infeasible for start {start}")
        trajectories.append(solutions[best][0])
        labels.append(best)
        costs.append(cost)
    return np.array(trajectories), np.array(labels), np.array(costs)


def segment_distances(positions, center):
    """Distance of ``center`` (2,) to each segment of the polylines ``(N, K, 2)`` → ``(N, K − 1)``."""
    a, b = positions[:, :-1], positions[:, 1:]
    ab, ac = b - a, np.asarray(center) - a
    length2 = np.maximum((ab ** 2).sum(-1), 1e-12)
    u = np.clip((ac * ab).sum(-1) / length2, 0.0, 1.0)
    return np.linalg.norm(a + u[..., None] * ab - center, axis=-1)


def penetration(positions, problem=PROBLEM):
    """How deep each polyline ``(N, K, 2)`` enters the true obstacle, ``r − min distance`` → ``(N,)``
    (negative: its clearance). Non-finite positions count as infinitely deep."""
    positions = np.asarray(positions, float)
    depth = problem.radius - segment_distances(positions, problem.center).min(axis=1)
    return np.where(np.isfinite(positions).all(axis=(1, 2)), depth, np.inf)


def crosses_obstacle(positions, problem=PROBLEM):
    """Whether each polyline ``(N, K, 2)`` enters the obstacle (a node or a segment within ``r``) → ``(N,)``."""
    return penetration(positions, problem) > 0


def homotopy_labels(positions, problem=PROBLEM):
    """Class of each polyline ``(N, K, 2)``: 0 left, 1 right → ``(N,)``.

    The winding angle ``Σ wrap(φ_{k+1} − φ_k)`` of ``p_k − c`` about the obstacle center is
    positive (counter-clockwise) for a descent passing left of it.
    """
    rel = np.asarray(positions, float) - np.asarray(problem.center)
    phi = np.arctan2(rel[..., 1], rel[..., 0])
    winding = (np.angle(np.exp(1j * np.diff(phi, axis=1)))).sum(axis=1)
    return (winding < 0).astype(int)




def boundary_starts(count, rng, problem=PROBLEM, program=None, pool=5):
    """``count`` starts ``(count, 4)`` near the class boundary with their dataset ``(trajectories, labels, costs)``.

    Draws ``pool · count`` starts like ``sample_starts`` and keeps the ``count`` whose two class
    costs are closest relative to the cheaper one, ``|c_left − c_right| / min(c)``.
    """
    candidates = sample_starts(pool * count, rng, problem)
    trajectories, labels, costs = build_dataset(candidates, problem, program)
    gap = np.abs(costs[:, 0] - costs[:, 1]) / costs.min(axis=1)
    keep = np.argsort(np.where(np.isfinite(gap), gap, np.inf))[:count]
    return candidates[keep], trajectories[keep], labels[keep], costs[keep]
